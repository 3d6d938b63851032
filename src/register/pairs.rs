//! Poses from verified image pairs for frames inside a fast head turn (`register --fill-gaps N
//! --database DB`): a frame that gap filling could not pose, because the turn left more than
//! `N` frames between posed ones, often still shares a verified pair (COLMAP's
//! `two_view_geometries`) with a registered frame of a sub-model a few frames away — the
//! frames where the head whips back — although the mapper did not register it (too few
//! inliers for its PnP thresholds). Its centre moves smoothly while the head turns, so it is
//! interpolated in time between the sub-model's frames around the turn, as gap filling does;
//! its rotation is what SLERP gets wrong by tens of degrees, so it comes from the images: the
//! pair's inliers whose keypoint in the registered frame has a 3D point give world directions
//! from the interpolated centre, and the rotation that maps them onto the frame's own viewing
//! rays (Kabsch, outliers rejected) is the frame's rotation.
//!
//! The poses are marked like interpolated ones (`source: "interpolated"`, the gap between the
//! sub-model's frames around them as `gap`), so every output flags them and `localize
//! --no-interpolated` leaves them out; `registration.json`'s `gaps.from_pairs` counts them.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Matrix3, UnitQuaternion, Vector2, Vector3};

use super::gaps::{RunPose, is_break, submodel_ends};
use crate::colmap::database::{Database, DatabaseError};
use crate::geometry::Rigid3;
use crate::poses::{FrameIndex, FramePose, INTERPOLATED, PoseTable};

/// Pairs at most this many frames apart are read (a whip back is one or two frames; farther
/// pairs see the scene from too far off for a few verified matches to mean much).
pub const PAIR_MAX_APART: usize = 3;
/// Fewer verified inliers than this and the pair is not read.
pub const PAIR_MIN_INLIERS: usize = 15;
/// At least this many inliers with a 3D point must agree on the rotation.
pub const PAIR_MIN_POINTS: usize = 12;
/// A correspondence whose ray is farther than this from the rotated direction is an outlier.
pub const PAIR_MAX_RESIDUAL_DEG: f64 = 3.0;
/// The sub-model's frames around the turn, between which the centre is interpolated, may be
/// at most this many frames apart (the longest fast turn of the hard preset is 11 frames at
/// 5 fps: 0.45 + 1.4 + 0.45 s).
pub const PAIR_CENTRE_GAP: usize = 12;

/// One verified pair seen from frame `f`: the other frame, and per inlier the viewing ray in
/// `f` (unit, camera frame) and the keypoint's index in the other frame.
#[derive(Clone, Debug)]
pub struct PairMatch {
    pub other: usize,
    pub rays: Vec<Vector3<f64>>,
    pub other_keypoints: Vec<u32>,
}

/// The verified pairs of a database between frames at most [`PAIR_MAX_APART`] apart, by frame.
#[derive(Clone, Debug, Default)]
pub struct PairMatches {
    pub by_frame: HashMap<usize, Vec<PairMatch>>,
}

impl PairMatches {
    /// Reads the pairs of `db` whose images `frames` places (by name, else the number in it).
    pub fn read(db: &Path, frames: &FrameIndex) -> Result<Self, DatabaseError> {
        let db = Database::open(db)?;
        let cameras = db.cameras()?;
        let mut image_of: HashMap<usize, (u32, u32)> = HashMap::new();
        for im in db.images()? {
            if let Some(f) = frames.frame_of(&im.name) {
                image_of.insert(f, (im.id, im.camera_id));
            }
        }
        // The viewing rays of an image's keypoints (only read for a frame that has a pair).
        let rays_of = |id: u32, camera: u32| -> Result<Vec<Option<Vector3<f64>>>, DatabaseError> {
            Ok(match (db.keypoints(id)?, cameras.get(&camera)) {
                (Some(kp), Some(cam)) => (0..kp.len())
                    .map(|i| {
                        let (x, y) = kp.xy(i);
                        cam.unproject(&Vector2::new(x as f64, y as f64)).map(|v| v.normalize())
                    })
                    .collect(),
                _ => Vec::new(),
            })
        };
        let mut out = PairMatches::default();
        let mut frame_list: Vec<usize> = image_of.keys().copied().collect();
        frame_list.sort_unstable();
        for &f in &frame_list {
            let (id_f, cam_f) = image_of[&f];
            let mut rays_f: Option<Vec<Option<Vector3<f64>>>> = None;
            for g in f.saturating_sub(PAIR_MAX_APART)..=f + PAIR_MAX_APART {
                let Some(&(id_g, _)) = image_of.get(&g).filter(|_| g != f) else { continue };
                let Some(tvg) = db.two_view_geometry(id_f, id_g)? else { continue };
                if tvg.inliers.len() < PAIR_MIN_INLIERS {
                    continue;
                }
                let rays_f = match &mut rays_f {
                    Some(r) => r,
                    None => rays_f.insert(rays_of(id_f, cam_f)?),
                };
                let (rays, other_keypoints): (Vec<_>, Vec<_>) = tvg
                    .inliers
                    .iter()
                    .filter_map(|&[i, j]| Some((rays_f.get(i as usize).copied().flatten()?, j)))
                    .unzip();
                out.by_frame.entry(f).or_default().push(PairMatch { other: g, rays, other_keypoints });
            }
        }
        Ok(out)
    }
}

/// The rotation `R` (camera from world) with `rays[i] ≈ R · dirs[i]`: the two-point rotation
/// (Kabsch on two pairs, deterministic samples) that the most pairs agree with within
/// [`PAIR_MAX_RESIDUAL_DEG`], refitted on those; `None` with fewer than [`PAIR_MIN_POINTS`]
/// agreeing.
pub fn rotation_from_rays(dirs: &[Vector3<f64>], rays: &[Vector3<f64>]) -> Option<UnitQuaternion<f64>> {
    let n = dirs.len().min(rays.len());
    if n < PAIR_MIN_POINTS {
        return None;
    }
    let fit = |keep: &[usize]| -> Option<UnitQuaternion<f64>> {
        let h: Matrix3<f64> = keep.iter().map(|&i| dirs[i] * rays[i].transpose()).sum();
        let svd = h.svd(true, true);
        let (u, v_t) = (svd.u?, svd.v_t?);
        let v = v_t.transpose();
        let d = (v * u.transpose()).determinant().signum();
        let r = v * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose();
        Some(UnitQuaternion::from_matrix(&r))
    };
    let limit = PAIR_MAX_RESIDUAL_DEG.to_radians();
    let agreeing = |r: &UnitQuaternion<f64>| -> Vec<usize> {
        (0..n).filter(|&i| (r * dirs[i]).angle(&rays[i]) <= limit).collect()
    };
    // Up to 200 pairs (i, j): every i with a partner spread over the list by a fixed
    // arithmetic pattern, so that the result is the same on every run.
    let mut best: Vec<usize> = Vec::new();
    for s in 0..n.min(200) {
        let (i, j) = (s, (s + 1 + (s * 61 + n / 2) % (n - 1)) % n);
        if i == j || dirs[i].cross(&dirs[j]).norm() < 1e-3 {
            continue;
        }
        let Some(r) = fit(&[i, j]) else { continue };
        let a = agreeing(&r);
        if a.len() > best.len() {
            best = a;
        }
    }
    if best.len() < PAIR_MIN_POINTS {
        return None;
    }
    let r = fit(&best)?;
    let keep = agreeing(&r);
    (keep.len() >= PAIR_MIN_POINTS).then(|| fit(&keep)).flatten()
}

/// Poses every frame still unposed whose sub-model frames around it are at most
/// [`PAIR_CENTRE_GAP`] apart (only unposed or reference frames between, no scale break) and
/// which has a verified pair with one of that sub-model's frames within [`PAIR_MAX_APART`]:
/// the centre interpolated in time, the rotation from the pair's 3D points
/// ([`rotation_from_rays`]; the pair with most agreeing points wins). `point_of(g, k)` is the
/// world position of the 3D point of keypoint `k` in frame `g`'s sub-model image. Returns the
/// frames posed.
pub fn pose_from_pairs(
    poses: &mut PoseTable,
    runs: &[Option<RunPose>],
    pairs: &PairMatches,
    point_of: impl Fn(usize, u32) -> Option<Vector3<f64>>,
) -> usize {
    let n = poses.len().min(runs.len());
    let mut posed = Vec::new();
    for f in (0..n).filter(|&f| poses.get(f).is_none()) {
        let Some(matches) = pairs.by_frame.get(&f) else { continue };
        let Some((l, r)) = f.checked_sub(1).and_then(|a| submodel_ends(poses, runs, a, f + 1, PAIR_CENTRE_GAP)) else {
            continue;
        };
        let (Some(rl), Some(rr)) = (runs[l], runs[r]) else { continue };
        if is_break(runs, rl.segment, l, r) {
            continue;
        }
        let t = (f - l) as f64 / (r - l) as f64;
        let centre = rl.cam_from_world.center().lerp(&rr.cam_from_world.center(), t);
        let best = matches
            .iter()
            .filter(|m| runs.get(m.other).copied().flatten().is_some_and(|p| p.segment == rl.segment))
            .filter_map(|m| {
                let (dirs, rays): (Vec<Vector3<f64>>, Vec<Vector3<f64>>) = m
                    .other_keypoints
                    .iter()
                    .zip(&m.rays)
                    .filter_map(|(&k, ray)| Some(((point_of(m.other, k)? - centre).try_normalize(1e-9)?, *ray)))
                    .unzip();
                rotation_from_rays(&dirs, &rays).map(|q| (dirs.len(), q))
            })
            .max_by_key(|(count, _)| *count);
        if let Some((_, rotation)) = best {
            posed.push((f, Rigid3::new(rotation, -(rotation * centre)), r - l - 1));
        }
    }
    for &(f, p, gap) in &posed {
        poses.set(f, FramePose { cam_from_world: p, good: true, source: INTERPOLATED.into() });
        poses.interpolated_gap.insert(f, gap);
    }
    posed.len()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::register::gaps::Segment;

    #[test]
    fn kabsch_recovers_a_rotation_and_drops_outliers() {
        let truth = UnitQuaternion::from_scaled_axis(Vector3::new(0.1, 1.2, -0.05));
        let dirs: Vec<Vector3<f64>> = (0..40)
            .map(|i| Vector3::new((i as f64 * 0.37).sin(), (i as f64 * 0.91).cos(), 1.0 + 0.1 * i as f64).normalize())
            .collect();
        let mut rays: Vec<Vector3<f64>> = dirs.iter().map(|d| truth * d).collect();
        for r in rays.iter_mut().take(8) {
            *r = Vector3::new(-r.y, r.x, r.z); // 8 wrong matches
        }
        let est = rotation_from_rays(&dirs, &rays).unwrap();
        assert!(est.angle_to(&truth) < 1e-9, "{}", est.angle_to(&truth));
        assert!(rotation_from_rays(&dirs[..10], &rays[..10]).is_none(), "too few points");
    }

    #[test]
    fn a_frame_in_a_turn_gets_the_rotation_its_pair_shows() {
        // Sub-model frames 0..=2 and 9..=11 face +z and walk along x; frame 5 looks 80° aside
        // and shares a pair with frame 2, whose keypoints see the points `pts`.
        let face = |f: usize| {
            let c = Vector3::new(0.1 * f as f64, 0.0, 0.0);
            Rigid3::new(UnitQuaternion::identity(), -c)
        };
        let mut t = PoseTable::with_len(12);
        let mut runs = vec![None; 12];
        for f in (0..3).chain(9..12) {
            t.set(f, FramePose { cam_from_world: face(f), good: true, source: "submodel:0".into() });
            runs[f] = Some(RunPose { segment: Segment::Submodel(0), cam_from_world: face(f) });
        }
        let turned = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 80f64.to_radians(), 0.0));
        let c5 = Vector3::new(0.5, 0.0, 0.0);
        let pts: Vec<Vector3<f64>> = (0..30)
            .map(|i| Vector3::new(3.0 + (i as f64).sin(), (i as f64 * 0.7).cos(), 2.0 + 0.1 * i as f64))
            .collect();
        let rays = pts.iter().map(|p| (turned * (p - c5)).normalize()).collect();
        let m = PairMatch { other: 2, rays, other_keypoints: (0..30).collect() };
        let pairs = PairMatches { by_frame: HashMap::from([(5, vec![m])]) };
        let n = pose_from_pairs(&mut t, &runs, &pairs, |g, k| (g == 2).then(|| pts[k as usize]));
        assert_eq!(n, 1);
        let p = t.pose(5, true).unwrap();
        assert!(p.rotation.angle_to(&turned) < 1e-6 && (p.center() - c5).norm() < 1e-9);
        assert_eq!((t.gap_of(5), t.get(4).is_none()), (Some(6), true), "only the frame with a pair");
        // Without a sub-model frame on the far side within reach: nothing.
        let mut cut = runs.clone();
        cut[9..].iter_mut().for_each(|r| *r = None);
        let mut t2 = PoseTable::with_len(12);
        (0..3).for_each(|f| t2.set(f, t.get(f).unwrap().clone()));
        assert_eq!(pose_from_pairs(&mut t2, &cut, &pairs, |g, k| (g == 2).then(|| pts[k as usize])), 0);
    }
}
