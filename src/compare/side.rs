//! One side of a comparison: the good poses of any pose file ([`crate::poses::PoseSource`]),
//! with their names, frames and sub-model groups, and the COLMAP models when there are any.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use super::CompareError;
use crate::colmap::model::Reconstruction;
use crate::geometry::Rigid3;
use crate::poses::{PoseFormat, PoseSource, ReadOptions};

/// What a side was read from.
pub type SideKind = PoseFormat;

/// One posed image / frame of a side.
#[derive(Clone, Debug)]
pub struct Entry {
    pub name: Option<String>,
    pub frame: Option<usize>,
    /// `None` for centre lists (rotation errors and RPE then skip the entry).
    pub cam_from_world: Option<Rigid3>,
    pub center: Vector3<f64>,
    /// Index into the side's `groups` (sub-models).
    pub group: usize,
}

/// One side of the comparison.
#[derive(Clone, Debug)]
pub struct Side {
    pub path: PathBuf,
    pub kind: SideKind,
    pub groups: Vec<String>,
    pub entries: Vec<Entry>,
    /// The models, when the side is COLMAP.
    pub models: Option<Vec<(String, Reconstruction)>>,
}

#[derive(Clone, Debug, Default)]
pub struct LoadOptions {
    /// Frames per second for TUM timestamps (frame = round(t·fps)); without it, integral
    /// timestamps are frame indices and others are matched by their text.
    pub tum_fps: Option<f64>,
}

impl Side {
    /// Reads a side from any pose file (docs/poses.md); a `sparse/` folder is every sub-model,
    /// each a group aligned on its own.
    pub fn read(path: &Path, opts: &LoadOptions) -> Result<Self, CompareError> {
        let ro = ReadOptions { tum_fps: opts.tum_fps, ..Default::default() };
        Ok(Self::from_source(PoseSource::read(path, &ro)?))
    }

    /// The poses of a source that passed its filter.
    pub fn from_source(source: PoseSource) -> Self {
        let entries = source
            .records
            .into_iter()
            .filter(|r| r.good)
            .map(|r| Entry {
                name: r.name,
                frame: r.frame,
                cam_from_world: r.cam_from_world,
                center: r.center,
                group: r.group,
            })
            .collect();
        Self { path: source.path, kind: source.format, groups: source.groups, entries, models: source.models }
    }
}
