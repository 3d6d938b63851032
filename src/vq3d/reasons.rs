//! Why a VQ3D query has no full answer: the codes `localize` writes into `localize_reasons`
//! ([`QueryUnposed::code`] for the query frame, [`Unanswered::code`] for the world answer) and
//! the lookup of the query frame's pose that says which one applies (docs/vq3d.md has the
//! table of codes and what to fix for each).

use serde::Serialize;

use super::localize::{Options, Unanswered};
use crate::geometry::Rigid3;
use crate::poses::PoseTable;

/// Why a query frame has no pose to answer in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
pub enum QueryUnposed {
    /// Neither the query set nor the VQ2D join gives a query frame.
    NoQueryFrame,
    /// COLMAP did not register the frame's image (and gap filling was not asked for).
    Unregistered,
    /// The frame is in a sub-model that `register` could not register.
    SubmodelUnregistered,
    /// Gap filling ran, but the frame's gap was too long, at the clip's ends, across a
    /// sub-model boundary or at a scale break.
    OutsideGaps,
    /// The frame's pose is interpolated and `--no-interpolated` excludes those.
    InterpolatedExcluded,
    /// The frame's pose failed the producer's filter (`good` false; `--all-poses` uses it).
    Filtered,
    /// The pose file has no pose for the frame and does not say why.
    Unposed,
}

impl QueryUnposed {
    pub fn code(self) -> &'static str {
        match self {
            QueryUnposed::NoQueryFrame => "query_frame_missing",
            QueryUnposed::Unregistered => "query_frame_unregistered",
            QueryUnposed::SubmodelUnregistered => "query_frame_submodel_unregistered",
            QueryUnposed::OutsideGaps => "query_frame_outside_gaps",
            QueryUnposed::InterpolatedExcluded => "query_frame_interpolated_excluded",
            QueryUnposed::Filtered => "query_frame_pose_filtered",
            QueryUnposed::Unposed => "query_frame_unposed",
        }
    }
}

/// The query frame's pose, or why there is none.
pub fn query_pose(poses: &PoseTable, query_frame: Option<i64>, opts: &Options) -> Result<Rigid3, QueryUnposed> {
    let Some(f) = query_frame.filter(|&q| q >= 0).map(|q| q as usize) else { return Err(QueryUnposed::NoQueryFrame) };
    match poses.get(f) {
        Some(p) if p.source == crate::poses::INTERPOLATED && !opts.use_interpolated => {
            Err(QueryUnposed::InterpolatedExcluded)
        }
        Some(p) if opts.good_only && !p.good => Err(QueryUnposed::Filtered),
        Some(p) => Ok(p.cam_from_world),
        None => Err(match poses.unposed.get(&f) {
            Some(crate::poses::Unposed::Unregistered) => QueryUnposed::Unregistered,
            Some(crate::poses::Unposed::SubmodelUnregistered) => QueryUnposed::SubmodelUnregistered,
            Some(crate::poses::Unposed::OutsideGaps) => QueryUnposed::OutsideGaps,
            None => QueryUnposed::Unposed,
        }),
    }
}

impl Unanswered {
    /// The short name in `localize_reasons`.
    pub fn code(&self) -> &'static str {
        match self {
            Unanswered::NoTrack => "no_track",
            Unanswered::EmptyTrack => "empty_track",
            Unanswered::NoPosedTrackFrame => "no_posed_track_frame",
            Unanswered::NoDepth => "no_depth",
            Unanswered::NoSfmPoints => "no_sfm_points",
            Unanswered::TooFewRays => "too_few_rays",
            Unanswered::DegenerateRays => "degenerate_rays",
            Unanswered::BehindCamera => "behind_camera",
            Unanswered::Unprojection => "unprojection",
            Unanswered::NoClipInputs(_) => "clip_inputs_missing",
        }
    }
}
