//! The space check of a reconstruction: which stages remain (the manifest's), the features per
//! image (the database's once extracted, else the profile's cap), the matching pairs and the
//! workspace's free space, handed to [`crate::pipeline::space`].

use std::path::Path;

use super::manifest::Manifest;
use super::plan::{Planned, StageOptions};
use crate::colmap::profile::Matcher;
use crate::pipeline::space::{self, NotEnoughSpace, Remaining, SpaceEstimate};

/// COLMAP's defaults where a profile leaves an option unset.
const DEFAULT_MAX_FEATURES: usize = 8192;
const DEFAULT_OVERLAP: usize = 10;

/// The value of the first option whose name ends with `suffix` (COLMAP's names, or an engine's
/// translation of them).
fn option<T: std::str::FromStr>(list: &[(String, String)], suffix: &str) -> Option<T> {
    list.iter().find(|(k, _)| k == suffix || k.ends_with(&format!(".{suffix}"))).and_then(|(_, v)| v.parse().ok())
}

/// Estimates what the stages not yet finished will write and refuses when the workspace's
/// filesystem has less free; `None` when nothing remains to run.
pub(super) fn check(
    stages: &StageOptions,
    plan: &[Planned],
    manifest: &Manifest,
    ws: &Path,
    frames: usize,
) -> Result<Option<SpaceEstimate>, NotEnoughSpace> {
    let Some(first) = plan.iter().find(|p| !manifest.is_done(p.name, &p.fingerprint)) else {
        return Ok(None);
    };
    let remaining = match first.name {
        "feature_extractor" => Remaining::All,
        "mapper" => Remaining::Mapping,
        _ => Remaining::Matching,
    };
    // Extracted already: the database says how many features there are; else the cap.
    let extracted = (remaining != Remaining::All).then(|| mean_features(&ws.join(super::DATABASE))).flatten();
    let features = extracted
        .unwrap_or_else(|| option(&stages.feature_extractor, "max_num_features").unwrap_or(DEFAULT_MAX_FEATURES));
    let pairs = match stages.matcher {
        Matcher::Exhaustive => space::exhaustive_pairs(frames),
        Matcher::Sequential => {
            let overlap = option(&stages.matching, "overlap").unwrap_or(DEFAULT_OVERLAP);
            let quadratic = option::<String>(&stages.matching, "quadratic_overlap").is_none_or(|v| v != "0");
            space::sequential_pairs(frames, overlap, quadratic)
        }
    };
    let est = space::estimate(frames, features, pairs, remaining, stages.chunking.is_some());
    let Some(free) = crate::pipeline::failure::free_bytes(ws) else {
        tracing::warn!("space check: cannot read the free space of {}; not checked", ws.display());
        return Ok(Some(est));
    };
    tracing::info!(
        "space check: {} free, the remaining stages are estimated to need {}",
        crate::process::memory::human_bytes(free),
        crate::process::memory::human_bytes(est.need_bytes)
    );
    space::check(ws, free, est).map(Some)
}

/// The mean keypoints per image of an extracted database (read-only), rounded up.
fn mean_features(db: &Path) -> Option<usize> {
    let c = rusqlite::Connection::open_with_flags(db, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY).ok()?;
    let mean: Option<f64> = c.query_row("SELECT AVG(rows) FROM keypoints", [], |r| r.get(0)).ok()?;
    mean.filter(|m| m.is_finite() && *m >= 0.0).map(|m| m.ceil() as usize)
}
