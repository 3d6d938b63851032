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
    let models = crate::colmap::model::read_sparse(sparse).map_err(|e| e.to_string())?;
    let mut all = BTreeSet::new();
    let mut subs = Vec::new();
    for (name, rec) in &models {
        all.extend(rec.images.values().map(|im| im.name.clone()));
        subs.push(SubModelStats { name: name.clone(), registered: rec.images.len(), points3d: rec.points3d.len() });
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
