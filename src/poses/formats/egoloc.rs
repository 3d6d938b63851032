//! The method authors' pose JSON (Wayne-Mai/EgoLoc): `{clip_uid: {good_poses: [bool],
//! camera_poses: [3×4 | null], interpolated_gap?: [int]}}`, one entry per clip; a zero matrix
//! is no pose. `interpolated_gap` (ours, only when `register --fill-gaps` interpolated some
//! poses) is per frame 0 for a real pose or none, else the length of the gap it filled.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{matrix_to_rows, rows_to_matrix};
use crate::geometry::Rigid3;
use crate::io_util;
use crate::poses::{FramePose, PoseError, PoseTable, fmt_err, io_err};

#[derive(Serialize, Deserialize)]
struct EgolocPoses {
    good_poses: Vec<bool>,
    camera_poses: Vec<Option<Vec<Vec<f64>>>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    interpolated_gap: Option<Vec<usize>>,
}

impl PoseTable {
    /// Reads `{clip_uid: {good_poses, camera_poses}}`; `clip` picks one when the file has several.
    pub fn read_egoloc_json(path: &Path, clip: Option<&str>) -> Result<Self, PoseError> {
        read(path, clip).map(|(t, _)| t)
    }

    pub fn write_egoloc_json(&self, path: &Path, clip_uid: &str) -> Result<(), PoseError> {
        let mut good_poses = Vec::with_capacity(self.len());
        let mut camera_poses = Vec::with_capacity(self.len());
        for f in &self.frames {
            good_poses.push(f.as_ref().is_some_and(|p| p.good));
            camera_poses.push(Some(match f {
                Some(p) => matrix_to_rows(&p.cam_from_world.to_matrix3x4()),
                None => vec![vec![0.0; 4]; 3],
            }));
        }
        let mut map = BTreeMap::new();
        let interpolated_gap = (self.num_interpolated() > 0)
            .then(|| (0..self.len()).map(|f| self.gap_of(f).map_or(0, |g| g.max(1))).collect());
        map.insert(clip_uid.to_string(), EgolocPoses { good_poses, camera_poses, interpolated_gap });
        io_util::write_json_atomic(path, &map).map_err(io_err(path))
    }
}

/// The table of one clip and that clip's uid.
pub fn read(path: &Path, clip: Option<&str>) -> Result<(PoseTable, String), PoseError> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    let map: BTreeMap<String, EgolocPoses> = serde_json::from_str(&text)
        .map_err(|e| fmt_err(path, format!("expected {{clip_uid: {{good_poses, camera_poses}}}}: {e}")))?;
    let (uid, entry) = match clip {
        Some(c) => map
            .get_key_value(c)
            .ok_or_else(|| fmt_err(path, format!("no clip '{c}' (has: {:?})", map.keys().collect::<Vec<_>>())))?,
        None if map.len() == 1 => map.iter().next().unwrap(),
        None => return Err(fmt_err(path, format!("{} clips in the file: name one", map.len()))),
    };
    if entry.good_poses.len() != entry.camera_poses.len() {
        return Err(fmt_err(
            path,
            format!("{} good_poses flags for {} camera_poses", entry.good_poses.len(), entry.camera_poses.len()),
        ));
    }
    let mut table = PoseTable::with_len(entry.camera_poses.len());
    for (i, (m, good)) in entry.camera_poses.iter().zip(&entry.good_poses).enumerate() {
        let Some(m) = m else { continue };
        let mat = rows_to_matrix(m).ok_or_else(|| {
            fmt_err(path, format!("camera_poses[{i}]: expected a 3×4 (or 4×4) matrix of finite numbers"))
        })?;
        if mat.iter().all(|v| *v == 0.0) {
            continue;
        }
        table.frames[i] =
            Some(FramePose { cam_from_world: Rigid3::from_matrix3x4(&mat), good: *good, source: "egoloc-json".into() });
    }
    if let Some(gaps) = &entry.interpolated_gap {
        if gaps.len() != table.len() {
            return Err(fmt_err(path, format!("{} interpolated_gap entries for {} frames", gaps.len(), table.len())));
        }
        for (f, &g) in gaps.iter().enumerate() {
            if let (true, Some(p)) = (g > 0, table.frames[f].as_mut()) {
                p.source = crate::poses::INTERPOLATED.into();
                table.interpolated_gap.insert(f, g);
            }
        }
    }
    Ok((table, uid.clone()))
}
