//! Disk space: a check before a long run, and the reserve that lets a run that filled the disk
//! still write its `report.json`.
//!
//! **The check** estimates what the remaining stages will write from the frame count and the
//! profile — features per image (`SiftExtraction.max_num_features`, an upper bound), matching
//! pairs per image (the sequential matcher's overlap, or every other image for exhaustive
//! matching) — and refuses to start when the workspace's filesystem has less free, naming both
//! numbers (`reconstruct --no-space-check` skips it). The peak is during matching, which works
//! on a copy of the extracted database in staging while the committed one stays.
//!
//! **The reserve** is a file of [`RESERVE_BYTES`] written when the run starts and deleted
//! just before the final `report.json` is written, so that a run stopped by a full disk frees
//! the blocks its record needs (the staging folder is removed first, too).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::process::memory::human_bytes;

/// The reserve's name in the workspace.
pub const RESERVE: &str = ".report-reserve";
/// Room for the failure's `report.json` (a chunked run's report with dozens of windows is
/// tens of kB).
pub const RESERVE_BYTES: usize = 256 * 1024;

// Calibration (COLMAP 3.8 from Debian 12, the `fast` profile, 2 cores):
//   vq3d-colmap synth --out /tmp/cal/clip --frames 16 --width 240 --height 180 --seed 5
//   vq3d-colmap reconstruct --images /tmp/cal/clip/images --workspace /tmp/cal/ws --profile fast \
//       --camera-model PINHOLE --threads 1 --no-progress
//   sqlite3 /tmp/cal/ws/database.db 'SELECT SUM(rows) FROM keypoints; SELECT COUNT(*), SUM(rows)
//       FROM matches; SELECT SUM(rows) FROM two_view_geometries'; du -sb /tmp/cal/ws/sparse
// gave 8,627 features (539 per image against the profile's cap of 1,536), keypoint and
// descriptor blobs of 1,311,304 B (152 B per feature), a 1,716,224 B database holding 13,972
// matches in 62 pairs (225 per pair = 0.42 of the features per image) and 13,922 verified
// ones, so 1,716,224 - 8 * 27,894 = 1.49 MB of features = 173 B per feature; the model
// 306,395 B = 35.5 B per feature. COLMAP-NOTES' 150-frame clip (≈ 3.5k features, 117 MB)
// comes out at 780 kB per frame, which these constants overestimate by about a third (their
// figures are upper bounds, and the features per image are the profile's cap).

/// Bytes of the database per stored feature: a keypoint row (6 float32) and a descriptor row
/// (128 uint8) plus SQLite's page overhead.
pub const DB_BYTES_PER_FEATURE: f64 = 175.0;
/// Matches kept per image pair as a fraction of the features per image (raw matches; the
/// verified ones in `two_view_geometries` are fewer), each 2 uint32 in each table.
pub const MATCHES_PER_PAIR_FRACTION: f64 = 0.5;
/// Bytes of a sparse model per feature of a registered image (`images.bin`'s 2D points at
/// 24 bytes and `points3D.bin`'s tracks).
pub const MODEL_BYTES_PER_FEATURE: f64 = 40.0;
/// Logs, lists, reports and SQLite's journal.
pub const FIXED_BYTES: u64 = 4_000_000;

/// What a run is estimated to write, and how it was estimated.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SpaceEstimate {
    pub frames: usize,
    pub features_per_image: usize,
    pub pairs: u64,
    /// The database after extraction and after matching.
    pub features_db_bytes: u64,
    pub matched_db_bytes: u64,
    pub model_bytes: u64,
    /// The most the remaining stages hold at once beyond what the workspace holds now.
    pub need_bytes: u64,
}

/// Which stages remain.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Remaining {
    /// Extraction onwards.
    All,
    /// Matching onwards (the extracted database is there).
    Matching,
    /// Mapping only.
    Mapping,
}

/// Image pairs a sequential matcher forms among `frames` images: offsets 1..=overlap, plus with
/// quadratic overlap the offsets 2^k beyond it (k < overlap).
pub fn sequential_pairs(frames: usize, overlap: usize, quadratic: bool) -> u64 {
    let mut offsets: Vec<usize> = (1..=overlap).collect();
    if quadratic {
        offsets.extend((0..overlap.min(40)).map(|k| 1usize << k).filter(|&o| o > overlap));
    }
    offsets.iter().filter(|&&o| o < frames).map(|&o| (frames - o) as u64).sum()
}

/// Exhaustive matching's pairs.
pub fn exhaustive_pairs(frames: usize) -> u64 {
    let n = frames as u64;
    n * n.saturating_sub(1) / 2
}

/// The estimate for `frames` images of at most `features` features each and `pairs` pairs;
/// `windows` adds the chunked mapper's per-window database copies and models.
pub fn estimate(frames: usize, features: usize, pairs: u64, remaining: Remaining, windows: bool) -> SpaceEstimate {
    let feats = frames as f64 * features as f64;
    let features_db = (feats * DB_BYTES_PER_FEATURE) as u64;
    let matches = pairs as f64 * features as f64 * MATCHES_PER_PAIR_FRACTION * 2.0 * 8.0;
    let matched_db = features_db + matches as u64;
    let mut model = (feats * MODEL_BYTES_PER_FEATURE) as u64;
    if windows {
        // Each window maps over its own copy of its part of the database and keeps its models;
        // overlapping windows hold some frames twice.
        model = model * 2 + matched_db + matched_db / 4;
    }
    let need = match remaining {
        // Matching copies the extracted database into staging and grows the copy.
        Remaining::All => (features_db + matched_db).max(matched_db + model),
        Remaining::Matching => matched_db.max(model + matched_db - features_db),
        Remaining::Mapping => model,
    } + FIXED_BYTES;
    SpaceEstimate {
        frames,
        features_per_image: features,
        pairs,
        features_db_bytes: features_db,
        matched_db_bytes: matched_db,
        model_bytes: model,
        need_bytes: need,
    }
}

/// The check refused: the filesystem has less free than the estimate.
#[derive(Debug, thiserror::Error)]
#[error(
    "not enough disk space for this run: the workspace {} has {} free, and {} frames at up to {} features each are estimated to need {} (database {} after matching, {} image pairs; models {}); free space, choose a workspace on a larger filesystem, or pass --no-space-check to start anyway",
    workspace.display(),
    human_bytes(*free_bytes),
    estimate.frames,
    estimate.features_per_image,
    human_bytes(estimate.need_bytes),
    human_bytes(estimate.matched_db_bytes),
    estimate.pairs,
    human_bytes(estimate.model_bytes)
)]
pub struct NotEnoughSpace {
    pub workspace: PathBuf,
    pub free_bytes: u64,
    pub estimate: SpaceEstimate,
}

/// Refuses when `free` is below the estimate's need.
pub fn check(ws: &Path, free: u64, estimate: SpaceEstimate) -> Result<SpaceEstimate, NotEnoughSpace> {
    if free < estimate.need_bytes {
        return Err(NotEnoughSpace { workspace: ws.to_path_buf(), free_bytes: free, estimate });
    }
    Ok(estimate)
}

/// Writes the reserve (real blocks, not a sparse file).
pub fn reserve(ws: &Path) -> std::io::Result<()> {
    use std::io::Write;
    let mut f = std::fs::File::create(ws.join(RESERVE))?;
    f.write_all(&vec![0u8; RESERVE_BYTES])?;
    f.sync_all()
}

/// Deletes the reserve (if there is one).
pub fn release(ws: &Path) {
    let _ = std::fs::remove_file(ws.join(RESERVE));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_follow_the_sequential_offsets() {
        // overlap 10 with quadratic overlap: offsets 1..=10, 16, 32, 64, 128, 256, 512.
        assert_eq!(sequential_pairs(100, 10, true), (1..=10).map(|o| 100 - o).sum::<u64>() + 84 + 68 + 36);
        assert_eq!(sequential_pairs(3, 5, false), 2 + 1);
        assert_eq!(exhaustive_pairs(35), 595);
    }

    #[test]
    fn a_long_clip_is_refused_on_a_small_filesystem_with_both_numbers() {
        let e = estimate(2400, 1536, sequential_pairs(2400, 5, true), Remaining::All, false);
        assert!(e.need_bytes > 1_000_000_000, "{e:?}");
        let err = check(Path::new("/ws"), 50_000_000, e.clone()).unwrap_err().to_string();
        assert!(err.contains("has 50.0 MB free") && err.contains(&human_bytes(e.need_bytes)), "{err}");
        assert!(err.contains("--no-space-check"), "{err}");
        assert!(check(Path::new("/ws"), e.need_bytes, e.clone()).is_ok());
        let m = estimate(2400, 1536, sequential_pairs(2400, 5, true), Remaining::Mapping, false);
        assert!(m.need_bytes < e.need_bytes);
    }
}
