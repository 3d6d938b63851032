//! What `compare` reports: per side, per group pair (A sub-model × B sub-model) and per matched
//! frame, serialised as the JSON report.

use std::path::PathBuf;

use serde::Serialize;

use super::{Align, Side, SideKind};
use crate::geometry::Sim3;
use crate::geometry::robust::ErrorStats;
use crate::register::TransformJson;

/// The alignment of one group pair.
#[derive(Clone, Debug, Serialize)]
pub struct AlignmentJson {
    /// Maps B's frame into A's.
    pub a_from_b: TransformJson,
    pub pairs: usize,
    pub inliers: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct RpeStats {
    pub delta: usize,
    pub pairs: usize,
    pub translation: ErrorStats,
    pub rotation_deg: ErrorStats,
}

/// One A sub-model × B sub-model with common frames.
#[derive(Clone, Debug, Serialize)]
pub struct GroupReport {
    pub a_submodel: String,
    pub b_submodel: String,
    pub pairs: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub alignment: Option<AlignmentJson>,
    #[serde(skip)]
    pub a_from_b: Option<Sim3>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    pub ate: ErrorStats,
    pub rotation_error_deg: ErrorStats,
    pub rpe: RpeStats,
}

#[derive(Clone, Debug, Serialize)]
pub struct SideSummary {
    pub path: PathBuf,
    pub kind: SideKind,
    pub posed: usize,
    pub submodels: Vec<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub points3d: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_reprojection_error_px: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub observations: Option<usize>,
}

/// Every matched frame with its errors (for `--per-frame` and the plot).
#[derive(Clone, Debug, Serialize)]
pub struct FrameRow {
    pub name: String,
    pub frame: Option<usize>,
    pub a_submodel: String,
    pub b_submodel: String,
    pub aligned: bool,
    pub inlier: bool,
    pub position_error: Option<f64>,
    pub rotation_error_deg: Option<f64>,
    pub a_center: [f64; 3],
    /// B's centre after alignment (in A's frame).
    pub b_center: Option<[f64; 3]>,
}

#[derive(Clone, Debug, Serialize)]
pub struct CompareReport {
    pub a: SideSummary,
    pub b: SideSummary,
    /// `name` or `frame`.
    pub matched_by: String,
    pub posed_in_both: usize,
    pub only_in_a: usize,
    pub only_in_b: usize,
    pub align: Align,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_error: Option<f64>,
    /// The alignment when there is a single group pair.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub alignment: Option<AlignmentJson>,
    /// Over every aligned pair (units of A).
    pub ate: ErrorStats,
    /// Over the alignment inliers only (equals `ate` without `max_error`).
    pub ate_inliers: ErrorStats,
    pub rotation_error_deg: ErrorStats,
    pub rpe: RpeStats,
    /// Pairs in groups too small to align (fewer than 3 common frames).
    pub unaligned_pairs: usize,
    pub groups: Vec<GroupReport>,
    #[serde(skip)]
    pub rows: Vec<FrameRow>,
    /// Every posed centre of A, per A group, for the plot.
    #[serde(skip)]
    pub a_tracks: Vec<(String, Vec<[f64; 3]>)>,
}

pub(super) fn summary(side: &Side) -> SideSummary {
    let (mut points, mut reproj, mut obs) = (None, None, None);
    if let Some(models) = &side.models {
        let n: usize = models.iter().map(|(_, r)| r.points3d.len()).sum();
        let (mut sum, mut count) = (0.0, 0usize);
        for (_, r) in models {
            for p in r.points3d.values() {
                if p.error.is_finite() {
                    sum += p.error * p.track.len() as f64;
                    count += p.track.len();
                }
            }
        }
        points = Some(n);
        obs = Some(count);
        reproj = (count > 0).then(|| sum / count as f64);
    }
    SideSummary {
        path: side.path.clone(),
        kind: side.format,
        posed: side.records.len(),
        submodels: side.groups.clone(),
        points3d: points,
        mean_reprojection_error_px: reproj,
        observations: obs,
    }
}
