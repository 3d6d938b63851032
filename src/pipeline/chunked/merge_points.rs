//! The shared 3D points of two merge pieces, and the similarities they support: when two
//! pieces share too few or too close frames to fix their relative scale, the points both
//! triangulated (the same observation in both, as every piece comes from one database) do.

use std::collections::BTreeSet;

use nalgebra::Vector3;

use super::heuristics::{OBSERVATIONS_PER_POINT, POINT_HYPOTHESES};
use super::merge::observation_error;
use crate::colmap::model::{Reconstruction, TrackElement};
use crate::geometry::Sim3;

pub(super) fn centroid_of(v: &[Vector3<f64>]) -> Vector3<f64> {
    v.iter().sum::<Vector3<f64>>() / v.len().max(1) as f64
}

/// A 3D point both pieces triangulated: its position and a few observations in each.
pub(super) struct SharedPoint {
    in_a: Vector3<f64>,
    in_b: Vector3<f64>,
    obs_a: Vec<TrackElement>,
    obs_b: Vec<TrackElement>,
}

/// The 3D points that hold one same observation in both pieces.
pub(super) fn shared_points(a: &Reconstruction, b: &Reconstruction) -> Vec<SharedPoint> {
    let mut pairs: BTreeSet<(u64, u64)> = BTreeSet::new();
    for pb in b.points3d.values() {
        for t in &pb.track {
            let Some(q) = a.images.get(&t.image_id).and_then(|im| im.points2d.get(t.point2d_idx as usize)) else {
                continue;
            };
            if let Some(pa) = q.point3d().filter(|id| a.points3d.contains_key(id)) {
                pairs.insert((pa, pb.id));
            }
        }
    }
    pairs
        .iter()
        .map(|(pa, pb)| {
            let (pa, pb) = (&a.points3d[pa], &b.points3d[pb]);
            SharedPoint {
                in_a: pa.xyz,
                in_b: pb.xyz,
                obs_a: pa.track.iter().take(OBSERVATIONS_PER_POINT).copied().collect(),
                obs_b: pb.track.iter().take(OBSERVATIONS_PER_POINT).copied().collect(),
            }
        })
        .collect()
}

/// Whether `a_from_b` carries the shared point onto itself: `b`'s position reprojects within
/// `max_px` in `a`'s images of it, and `a`'s in `b`'s.
fn point_agrees(
    a: &Reconstruction,
    b: &Reconstruction,
    a_from_b: &Sim3,
    b_from_a: &Sim3,
    p: &SharedPoint,
    max_px: f64,
) -> bool {
    let in_a = a_from_b.transform_point(&p.in_b);
    let in_b = b_from_a.transform_point(&p.in_a);
    p.obs_a.iter().all(|t| observation_error(a, &in_a, t).is_some_and(|e| e <= max_px))
        && p.obs_b.iter().all(|t| observation_error(b, &in_b, t).is_some_and(|e| e <= max_px))
}

/// Indices of the shared points `a_from_b` carries within `max_px`.
pub(super) fn agreeing_points(
    a: &Reconstruction,
    b: &Reconstruction,
    a_from_b: &Sim3,
    points: &[SharedPoint],
    max_px: f64,
) -> Vec<usize> {
    let b_from_a = a_from_b.inverse();
    (0..points.len()).filter(|&i| point_agrees(a, b, a_from_b, &b_from_a, &points[i], max_px)).collect()
}

/// The hypothesis (the frames' similarity, or one of minimal point sets, each refitted on the
/// points it carries) that carries the most shared points within `max_px`.
pub(super) fn best_by_points(
    a: &Reconstruction,
    b: &Reconstruction,
    points: &[SharedPoint],
    frames_fit: Option<Sim3>,
    max_px: f64,
) -> Option<(Sim3, usize)> {
    let src: Vec<Vector3<f64>> = points.iter().map(|p| p.in_b).collect();
    let dst: Vec<Vector3<f64>> = points.iter().map(|p| p.in_a).collect();
    // Refits weigh a point by its inverse squared distance from the camera that saw it first,
    // so that a metre of depth error far away counts like a centimetre near.
    let weight: Vec<f64> = points
        .iter()
        .map(|p| {
            let d = p
                .obs_a
                .first()
                .and_then(|t| a.images.get(&t.image_id))
                .map(|im| (im.cam_from_world.center() - p.in_a).norm())
                .unwrap_or(1.0);
            1.0 / d.max(1e-9).powi(2)
        })
        .collect();
    let refit = |inl: &[usize]| {
        let s: Vec<_> = inl.iter().map(|&i| src[i]).collect();
        let d: Vec<_> = inl.iter().map(|&i| dst[i]).collect();
        let w: Vec<_> = inl.iter().map(|&i| weight[i]).collect();
        crate::geometry::umeyama_weighted(&s, &d, &w)
    };
    let mut best: Option<(usize, Sim3)> = None;
    let consider = |m: Sim3, best: &mut Option<(usize, Sim3)>| {
        let mut m = m;
        let mut inl = agreeing_points(a, b, &m, points, max_px);
        // Local optimisation: refit on the agreeing points while that carries more of them.
        for _ in 0..3 {
            let Some(r) = (inl.len() >= 3).then(|| refit(&inl)).flatten() else { break };
            let more = agreeing_points(a, b, &r, points, max_px);
            if more.len() <= inl.len() {
                break;
            }
            (m, inl) = (r, more);
        }
        if best.as_ref().is_none_or(|(n, _)| inl.len() > *n) {
            *best = Some((inl.len(), m));
        }
    };
    if let Some(m) = frames_fit {
        consider(m, &mut best);
    }
    let mut rng = crate::geometry::ransac::SplitMix64::new(0x005E_ED0F_9017);
    let n = points.len();
    for _ in 0..POINT_HYPOTHESES {
        let (i, j, k) = (rng.below(n), rng.below(n), rng.below(n));
        if i == j || j == k || i == k {
            continue;
        }
        if let Some(m) = crate::geometry::umeyama(&[src[i], src[j], src[k]], &[dst[i], dst[j], dst[k]], true) {
            consider(m, &mut best);
        }
    }
    best.filter(|(n, _)| *n >= 3).map(|(n, m)| (m, n))
}
