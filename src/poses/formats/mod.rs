//! The pose file formats, one reader each, and the one place that tells them apart by looking
//! at a path ([`PoseFormat::detect`]): a folder with the npy pair, a COLMAP model or a `sparse/`
//! folder of sub-models; a `.npy`; a `.json` (ours when it has `"convention"`, else the
//! authors' `{clip_uid: …}`); any other file is text: eight fields a line is a TUM trajectory,
//! four is a `name X Y Z` centre list.

pub mod centers;
pub mod colmap;
pub mod egoloc;
pub mod npy;
pub mod ours;
pub mod tum;

use std::path::Path;

use nalgebra::Matrix3x4;
use serde::Serialize;

use super::{PoseError, fmt_err, io_err};

/// Which format a pose file is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PoseFormat {
    /// `cameras_pnp_triangulation.npy` + `good_pose_reprojection.npy`.
    Npy,
    /// The authors' `{clip_uid: {good_poses, camera_poses}}`.
    EgolocJson,
    /// Our `poses.json` (`"convention": "cam_from_world"`).
    PosesJson,
    /// A COLMAP model folder or a `sparse/` folder of sub-models (bin or txt).
    Colmap,
    /// `timestamp tx ty tz qx qy qz qw` lines.
    Tum,
    /// `name X Y Z` lines (camera centres only).
    Centers,
}

impl PoseFormat {
    /// Whether the format gives a pose per video frame (rather than per image name).
    pub fn is_table(self) -> bool {
        matches!(self, PoseFormat::Npy | PoseFormat::EgolocJson | PoseFormat::PosesJson)
    }

    /// The format of `path` (see the module docs); an error names what was expected.
    pub fn detect(path: &Path) -> Result<Self, PoseError> {
        if path.is_dir() {
            if path.join(npy::NPY_POSES).exists() {
                return Ok(PoseFormat::Npy);
            }
            if colmap::is_model_or_sparse(path) {
                return Ok(PoseFormat::Colmap);
            }
            return Err(fmt_err(
                path,
                format!(
                    "folder has neither {} nor a COLMAP model (cameras/images .bin or .txt) nor numbered \
                     sub-models (0/, 1/, …)",
                    npy::NPY_POSES
                ),
            ));
        }
        if !path.exists() {
            return Err(PoseError::Io {
                path: path.to_path_buf(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or folder"),
            });
        }
        match path.extension().and_then(|e| e.to_str()) {
            Some("npy") => Ok(PoseFormat::Npy),
            Some("json") => {
                let text = std::fs::read_to_string(path).map_err(io_err(path))?;
                let v: serde_json::Value =
                    serde_json::from_str(&text).map_err(|e| fmt_err(path, format!("not JSON: {e}")))?;
                Ok(if v.get("convention").is_some() { PoseFormat::PosesJson } else { PoseFormat::EgolocJson })
            }
            _ => text_format(path),
        }
    }
}

/// A text file: TUM when its first data line has eight fields, centres when it has four.
fn text_format(path: &Path) -> Result<PoseFormat, PoseError> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    let first =
        text.lines().enumerate().map(|(i, l)| (i, l.trim())).find(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    match first.map(|(i, l)| (i, l.split_whitespace().count())) {
        Some((_, 8)) => Ok(PoseFormat::Tum),
        Some((_, 4)) => Ok(PoseFormat::Centers),
        Some((i, n)) => Err(fmt_err(
            path,
            format!(
                "line {}: {n} fields; expected a TUM line `timestamp tx ty tz qx qy qz qw` or a centre line \
                 `name X Y Z`",
                i + 1
            ),
        )),
        None => {
            Err(fmt_err(path, "no poses: neither TUM lines nor `name X Y Z` lines (not a pose file this tool knows)"))
        }
    }
}

/// The text lines of a file that hold data (blank lines and `#` comments skipped), with their
/// 1-based line numbers, split on white space.
pub(crate) fn data_lines(text: &str) -> impl Iterator<Item = (usize, &str, Vec<&str>)> {
    text.lines().enumerate().filter_map(|(i, l)| {
        let l = l.trim();
        (!l.is_empty() && !l.starts_with('#')).then(|| (i + 1, l, l.split_whitespace().collect()))
    })
}

/// A 3×4 (or 4×4, last row ignored) matrix of finite numbers.
pub(crate) fn rows_to_matrix(rows: &[Vec<f64>]) -> Option<Matrix3x4<f64>> {
    if !(rows.len() == 3 || rows.len() == 4) || rows.iter().take(3).any(|r| r.len() != 4) {
        return None;
    }
    let flat: Vec<f64> = rows.iter().take(3).flatten().copied().collect();
    flat.iter().all(|v| v.is_finite()).then(|| Matrix3x4::from_row_slice(&flat))
}

pub(crate) fn matrix_to_rows(m: &Matrix3x4<f64>) -> Vec<Vec<f64>> {
    (0..3).map(|r| (0..4).map(|c| m[(r, c)]).collect()).collect()
}
