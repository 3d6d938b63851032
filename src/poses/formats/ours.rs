//! Our `poses.json`: `{convention: "cam_from_world", num_frames, frames: [{frame,
//! cam_from_world, center, good, source, gap?}], unposed?: [{frame, reason}]}`, which also
//! records where each pose came from: `gap` is the length of the gap an `interpolated` pose
//! filled, `unposed` says why a frame of a registration has no pose.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{matrix_to_rows, rows_to_matrix};
use crate::geometry::Rigid3;
use crate::io_util;
use crate::poses::{FramePose, INTERPOLATED, PoseError, PoseTable, Unposed, fmt_err, io_err};

#[derive(Serialize, Deserialize)]
struct PosesFile {
    convention: String,
    num_frames: usize,
    frames: Vec<JsonFrame>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    unposed: Vec<UnposedFrame>,
}

#[derive(Serialize, Deserialize)]
struct UnposedFrame {
    frame: usize,
    reason: Unposed,
}

#[derive(Serialize, Deserialize)]
struct JsonFrame {
    frame: usize,
    cam_from_world: Vec<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    center: Option<Vec<f64>>,
    #[serde(default = "yes")]
    good: bool,
    #[serde(default)]
    source: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    gap: Option<usize>,
}

fn yes() -> bool {
    true
}

impl PoseTable {
    pub fn read_json(path: &Path) -> Result<Self, PoseError> {
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        let file: PosesFile =
            serde_json::from_str(&text).map_err(|e| fmt_err(path, format!("not a vq3d-colmap poses file: {e}")))?;
        if file.convention != "cam_from_world" {
            return Err(fmt_err(
                path,
                format!("convention '{}' is not supported (expected cam_from_world)", file.convention),
            ));
        }
        let mut table = PoseTable::with_len(file.num_frames);
        for (k, f) in file.frames.into_iter().enumerate() {
            if f.frame >= file.num_frames {
                return Err(fmt_err(
                    path,
                    format!("frames[{k}]: frame {} is not below num_frames {}", f.frame, file.num_frames),
                ));
            }
            let mat = rows_to_matrix(&f.cam_from_world).ok_or_else(|| {
                fmt_err(path, format!("frames[{k}]: cam_from_world must be 3×4 (or 4×4) finite numbers"))
            })?;
            if f.source == INTERPOLATED {
                table.interpolated_gap.insert(f.frame, f.gap.unwrap_or(0));
            }
            table.frames[f.frame] =
                Some(FramePose { cam_from_world: Rigid3::from_matrix3x4(&mat), good: f.good, source: f.source });
        }
        for (k, u) in file.unposed.into_iter().enumerate() {
            if u.frame >= file.num_frames || table.frames[u.frame].is_some() {
                return Err(fmt_err(path, format!("unposed[{k}]: frame {} is posed or not below num_frames", u.frame)));
            }
            table.unposed.insert(u.frame, u.reason);
        }
        Ok(table)
    }

    pub fn write_json(&self, path: &Path) -> Result<(), PoseError> {
        let frames = self
            .frames
            .iter()
            .enumerate()
            .filter_map(|(i, f)| f.as_ref().map(|p| (i, p)))
            .map(|(i, p)| JsonFrame {
                frame: i,
                cam_from_world: matrix_to_rows(&p.cam_from_world.to_matrix3x4()),
                center: Some(p.cam_from_world.center().as_slice().to_vec()),
                good: p.good,
                source: p.source.clone(),
                gap: self.gap_of(i),
            })
            .collect();
        let unposed = self
            .unposed
            .iter()
            .filter(|(f, _)| self.get(**f).is_none() && **f < self.len())
            .map(|(&frame, &reason)| UnposedFrame { frame, reason })
            .collect();
        let file = PosesFile { convention: "cam_from_world".into(), num_frames: self.len(), frames, unposed };
        io_util::write_json_atomic(path, &file).map_err(io_err(path))
    }
}
