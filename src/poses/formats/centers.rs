//! Camera centres only: `name X Y Z` per line (the file `colmap model_aligner
//! --ref_images_path` takes), `#` comments. Records have no rotation, so commands that need one
//! say so (`register --method se3`, `localize`), and `compare` skips rotation errors.

use std::collections::HashSet;
use std::path::Path;

use nalgebra::Vector3;

use super::data_lines;
use crate::poses::{PoseError, PoseRecord, fmt_err, io_err};

pub fn read(path: &Path) -> Result<Vec<PoseRecord>, PoseError> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    let mut out = Vec::new();
    let mut seen = HashSet::new();
    for (line, raw, parts) in data_lines(&text) {
        let bad =
            || fmt_err(path, format!("line {line}: expected `name X Y Z` (camera centre in metres), found {raw:?}"));
        if parts.len() != 4 {
            return Err(bad());
        }
        let xyz: Vec<f64> = parts[1..].iter().map(|p| p.parse::<f64>()).collect::<Result<_, _>>().map_err(|_| bad())?;
        if xyz.iter().any(|v| !v.is_finite()) {
            return Err(bad());
        }
        if !seen.insert(parts[0]) {
            return Err(fmt_err(path, format!("line {line}: image {} is listed twice", parts[0])));
        }
        out.push(PoseRecord::named(parts[0], Vector3::new(xyz[0], xyz[1], xyz[2]), None, "centers"));
    }
    if out.is_empty() {
        return Err(fmt_err(path, "no `name X Y Z` lines (not a pose file this tool knows)"));
    }
    Ok(out)
}
