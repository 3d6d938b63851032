//! One side of a comparison: the poses of any pose file ([`crate::poses::PoseSource`]) that
//! passed its filter, with their names, frames and sub-model groups, and the COLMAP models when
//! there are any. A `sparse/` folder is every sub-model, each a group aligned on its own.

use std::path::Path;

use super::CompareError;
use crate::poses::{PoseFormat, PoseRecord, PoseSource, ReadOptions};

/// One side: a pose source holding only good records.
pub type Side = PoseSource;

/// What a side was read from.
pub type SideKind = PoseFormat;

/// One posed image / frame of a side (its rotation is `None` for centre lists, and rotation
/// errors and RPE then skip it).
pub type Entry = PoseRecord;

#[derive(Clone, Debug, Default)]
pub struct LoadOptions {
    /// Frames per second for TUM timestamps (frame = round(t·fps)); without it, integral
    /// timestamps are frame indices and others are matched by their text.
    pub tum_fps: Option<f64>,
}

/// Reads a side from any pose file (docs/poses.md), keeping the poses that passed its filter.
pub fn read_side(path: &Path, opts: &LoadOptions) -> Result<Side, CompareError> {
    let ro = ReadOptions { tum_fps: opts.tum_fps, ..Default::default() };
    let mut side = PoseSource::read(path, &ro)?;
    side.records.retain(|r| r.good);
    Ok(side)
}
