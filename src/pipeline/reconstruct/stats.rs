//! Database and model statistics for `WS/report.json`.

use std::collections::BTreeSet;
use std::path::Path;

use serde::{Deserialize, Serialize};

/// What feature extraction and matching put into `database.db`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DatabaseStats {
    pub images: u64,
    pub cameras: u64,
    pub keypoints: u64,
    pub mean_keypoints_per_image: f64,
    /// Image pairs with raw matches.
    pub matched_pairs: u64,
    /// Image pairs with geometrically verified inlier matches.
    pub verified_pairs: u64,
    pub verified_matches: u64,
}

/// One sub-model in `WS/sparse/<name>`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SubModelStats {
    pub name: String,
    pub registered: usize,
    pub points3d: usize,
}

/// The mapper's result.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ModelStats {
    pub sub_models: Vec<SubModelStats>,
    /// Frames with a pose in at least one sub-model.
    pub registered_total: usize,
    /// Registered frames of the largest sub-model.
    pub registered_largest: usize,
    pub num_frames: usize,
    /// `registered_total / num_frames`.
    pub fraction_posed: f64,
}

/// Counts from `database.db` (read-only).
pub fn database_stats(path: &Path) -> Result<DatabaseStats, String> {
    let err = |e: rusqlite::Error| format!("database {}: {e}", path.display());
    let db = rusqlite::Connection::open_with_flags(path, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY).map_err(err)?;
    let count = |sql: &str| -> Result<u64, String> {
        db.query_row(sql, [], |r| r.get::<_, Option<i64>>(0)).map(|v| v.unwrap_or(0).max(0) as u64).map_err(err)
    };
    let images = count("SELECT COUNT(*) FROM images")?;
    let keypoints = count("SELECT SUM(rows) FROM keypoints")?;
    Ok(DatabaseStats {
        images,
        cameras: count("SELECT COUNT(*) FROM cameras")?,
        keypoints,
        mean_keypoints_per_image: if images > 0 { keypoints as f64 / images as f64 } else { 0.0 },
        matched_pairs: count("SELECT COUNT(*) FROM matches WHERE rows > 0")?,
        verified_pairs: count("SELECT COUNT(*) FROM two_view_geometries WHERE rows > 0")?,
        verified_matches: count("SELECT SUM(rows) FROM two_view_geometries")?,
    })
}

/// Per-sub-model counts of a `sparse/` folder.
pub fn model_stats(sparse: &Path, num_frames: usize) -> Result<ModelStats, String> {
    let models = read_sparse_names(sparse)?;
    let mut all = BTreeSet::new();
    let mut subs = Vec::new();
    for (name, images, points3d) in &models {
        all.extend(images.iter().cloned());
        subs.push(SubModelStats { name: name.clone(), registered: images.len(), points3d: *points3d });
    }
    let registered_total = all.len();
    Ok(ModelStats {
        registered_largest: subs.iter().map(|s| s.registered).max().unwrap_or(0),
        sub_models: subs,
        registered_total,
        num_frames,
        fraction_posed: if num_frames > 0 { registered_total as f64 / num_frames as f64 } else { 0.0 },
    })
}

/// Sub-model folders of `sparse/` in numeric order with their registered image names and
/// 3D point counts (binary models, as the mapper writes them).
// TODO: switch to `colmap::model::read_sparse` once the foundation readers are on main.
fn read_sparse_names(sparse: &Path) -> Result<Vec<(String, Vec<String>, usize)>, String> {
    let mut dirs: Vec<(u64, String)> = Vec::new();
    for e in std::fs::read_dir(sparse).map_err(|e| format!("{}: {e}", sparse.display()))? {
        let e = e.map_err(|e| format!("{}: {e}", sparse.display()))?;
        let n = e.file_name().to_string_lossy().into_owned();
        if let Ok(i) = n.parse::<u64>()
            && e.path().is_dir()
        {
            dirs.push((i, n));
        }
    }
    dirs.sort();
    let mut out = Vec::new();
    for (_, n) in dirs {
        let d = sparse.join(&n);
        let images = read_image_names(&d.join("images.bin"))?;
        let pts =
            std::fs::read(d.join("points3D.bin")).map_err(|e| format!("{}: {e}", d.join("points3D.bin").display()))?;
        let points = pts
            .get(..8)
            .map(|b| u64::from_le_bytes(b.try_into().unwrap()) as usize)
            .ok_or_else(|| format!("{}: truncated", d.join("points3D.bin").display()))?;
        out.push((n, images, points));
    }
    Ok(out)
}

fn read_image_names(path: &Path) -> Result<Vec<String>, String> {
    let b = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let trunc = |at: usize| format!("{}: truncated at byte {at}", path.display());
    let u64_at = |o: usize| b.get(o..o + 8).map(|s| u64::from_le_bytes(s.try_into().unwrap())).ok_or_else(|| trunc(o));
    let n = u64_at(0)?;
    let mut off = 8usize;
    let mut names = Vec::new();
    for _ in 0..n {
        off += 4 + 7 * 8 + 4;
        let rest = b.get(off..).ok_or_else(|| trunc(off))?;
        let end = rest.iter().position(|c| *c == 0).ok_or_else(|| trunc(off))?;
        names.push(String::from_utf8_lossy(&rest[..end]).into_owned());
        off += end + 1;
        let np = u64_at(off)?;
        off = np
            .checked_mul(24)
            .and_then(|x| (off as u64 + 8).checked_add(x))
            .filter(|x| *x <= b.len() as u64)
            .ok_or_else(|| trunc(off))? as usize;
    }
    Ok(names)
}
