//! Database and model statistics for `WS/report.json`.

use std::collections::BTreeSet;
use std::path::Path;

use serde::{Deserialize, Serialize};

/// What feature extraction and matching put into `database.db` (from
/// [`crate::colmap::database::Database::stats`], under the report's field names).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DatabaseStats {
    pub images: u64,
    pub cameras: u64,
    pub keypoints: u64,
    pub mean_keypoints_per_image: f64,
    /// Fewest keypoints of an image (an image without a keypoints row counts as 0).
    #[serde(default)]
    pub min_keypoints_per_image: u64,
    /// Image pairs with raw matches.
    pub matched_pairs: u64,
    /// Image pairs with geometrically verified inlier matches.
    pub verified_pairs: u64,
    pub verified_matches: u64,
    /// Images in no verified pair (they cannot be registered).
    #[serde(default)]
    pub images_without_verified_pair: u64,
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

/// Counts from `database.db` (read-only, through [`crate::colmap::database`]).
pub fn database_stats(path: &Path) -> Result<DatabaseStats, String> {
    let db = crate::colmap::database::Database::open(path).map_err(|e| e.to_string())?;
    let s = db.stats().map_err(|e| e.to_string())?;
    let verified_matches =
        db.two_view_geometry_counts().map_err(|e| e.to_string())?.iter().map(|p| p.rows as u64).sum();
    Ok(DatabaseStats {
        images: s.images as u64,
        cameras: s.cameras as u64,
        keypoints: s.keypoints_total,
        mean_keypoints_per_image: s.keypoints_mean,
        min_keypoints_per_image: s.keypoints_min,
        matched_pairs: s.matched_pairs as u64,
        verified_pairs: s.verified_pairs as u64,
        verified_matches,
        images_without_verified_pair: s.images_without_verified_pair as u64,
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
