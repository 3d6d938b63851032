//! Matching the two sides' frames (by image name or by video frame), aligning each group pair
//! (`a_from_b`: similarity, rigid or none; RANSAC when a threshold is given) and the relative
//! pose error over a frame delta.

use std::collections::HashMap;

use nalgebra::Vector3;

use super::{Align, CompareOptions, Side};
use crate::geometry::ransac::{RansacOptions, ransac_sim3};
use crate::geometry::{Sim3, umeyama};

fn basename(s: &str) -> &str {
    s.rsplit(['/', '\\']).next().unwrap_or(s)
}

/// Matched pairs `(index in A, index in B)` and how they were matched.
pub fn match_entries(a: &Side, b: &Side) -> (Vec<(usize, usize)>, &'static str) {
    let names = |s: &Side| -> HashMap<String, usize> {
        s.records
            .iter()
            .enumerate()
            .filter_map(|(i, e)| e.name.as_ref().map(|n| (basename(n).to_string(), i)))
            .collect()
    };
    let (na, nb) = (names(a), names(b));
    let by_name: Vec<(usize, usize)> = na.iter().filter_map(|(n, &i)| nb.get(n).map(|&j| (i, j))).collect::<Vec<_>>();
    let frames = |s: &Side| -> HashMap<usize, usize> {
        s.records.iter().enumerate().filter_map(|(i, e)| e.frame.map(|f| (f, i))).collect()
    };
    let (fa, fb) = (frames(a), frames(b));
    let by_frame: Vec<(usize, usize)> = fa.iter().filter_map(|(f, &i)| fb.get(f).map(|&j| (i, j))).collect();
    let (mut pairs, how) =
        if by_name.len() >= by_frame.len() && !by_name.is_empty() { (by_name, "name") } else { (by_frame, "frame") };
    pairs.sort();
    (pairs, how)
}

pub(super) fn align_pairs(
    a: &[Vector3<f64>],
    b: &[Vector3<f64>],
    opts: &CompareOptions,
) -> Result<(Sim3, Vec<bool>), String> {
    if opts.align == Align::None {
        return Ok((Sim3::identity(), vec![true; a.len()]));
    }
    let with_scale = opts.align == Align::Sim3;
    if a.len() < 3 {
        return Err(format!("only {} common frame(s); at least 3 are needed to align", a.len()));
    }
    match opts.max_error {
        None => umeyama(b, a, with_scale)
            .map(|s| (s, vec![true; a.len()]))
            .ok_or_else(|| "degenerate geometry: the common camera centres are collinear".to_string()),
        Some(t) => {
            let ro = RansacOptions { max_error: t, with_scale, seed: opts.seed, ..Default::default() };
            let r = ransac_sim3(b, a, &ro)
                .ok_or_else(|| "degenerate geometry: no non-collinear triple of common frames".to_string())?;
            if r.num_inliers < 3 {
                return Err(format!("only {} inlier(s) within {t}", r.num_inliers));
            }
            let idx: Vec<usize> = (0..a.len()).filter(|&i| r.inliers[i]).collect();
            let pa: Vec<_> = idx.iter().map(|&i| a[i]).collect();
            let pb: Vec<_> = idx.iter().map(|&i| b[i]).collect();
            let s = umeyama(&pb, &pa, with_scale).unwrap_or(r.model);
            let inl = a.iter().zip(b).map(|(x, y)| (s.transform_point(y) - x).norm() <= t).collect();
            Ok((s, inl))
        }
    }
}

pub(super) fn rpe(pairs: &[(usize, usize)], a: &Side, b: &Side, s: &Sim3, delta: usize) -> (Vec<f64>, Vec<f64>) {
    // Order by frame index when every pair has one, else by position in the list.
    let with_frames = pairs.iter().all(|&(i, _)| a.records[i].frame.is_some());
    let mut trans = Vec::new();
    let mut rots = Vec::new();
    let pose_a = |i: usize| a.records[i].cam_from_world;
    let moved = |j: usize| b.records[j].cam_from_world.map(|p| s.transform_cam_from(&p));
    // Pairs where a side has only centres (no rotation) have no relative pose.
    let mut push = |p: (usize, usize), q: (usize, usize)| {
        let (Some(ap), Some(aq), Some(bp), Some(bq)) = (pose_a(p.0), pose_a(q.0), moved(p.1), moved(q.1)) else {
            return;
        };
        let a_rel = aq.compose(&ap.inverse());
        let b_rel = bq.compose(&bp.inverse());
        trans.push((a_rel.translation - b_rel.translation).norm());
        rots.push(a_rel.rotation.angle_to(&b_rel.rotation).to_degrees());
    };
    if with_frames {
        let by_frame: HashMap<usize, (usize, usize)> =
            pairs.iter().map(|&(i, j)| (a.records[i].frame.unwrap(), (i, j))).collect();
        let mut frames: Vec<usize> = by_frame.keys().copied().collect();
        frames.sort();
        for f in frames {
            if let Some(&q) = by_frame.get(&(f + delta)) {
                push(by_frame[&f], q);
            }
        }
    } else {
        for k in 0..pairs.len().saturating_sub(delta) {
            push(pairs[k], pairs[k + delta]);
        }
    }
    (trans, rots)
}
