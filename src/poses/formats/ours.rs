//! Our `poses.json`: `{convention: "cam_from_world", num_frames, frames: [{frame,
//! cam_from_world, center, good, source}]}`, which also records where each pose came from.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{matrix_to_rows, rows_to_matrix};
use crate::geometry::Rigid3;
use crate::io_util;
use crate::poses::{FramePose, PoseError, PoseTable, fmt_err, io_err};

#[derive(Serialize, Deserialize)]
struct PosesFile {
    convention: String,
    num_frames: usize,
    frames: Vec<JsonFrame>,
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
            table.frames[f.frame] =
                Some(FramePose { cam_from_world: Rigid3::from_matrix3x4(&mat), good: f.good, source: f.source });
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
            })
            .collect();
        let file = PosesFile { convention: "cam_from_world".into(), num_frames: self.len(), frames };
        io_util::write_json_atomic(path, &file).map_err(io_err(path))
    }
}
