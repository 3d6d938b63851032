//! Scale breaks inside a window's sub-model. After a head turn or a pause, COLMAP 3.8's mapper
//! can carry on at another scale: the frames after it are registered and their points
//! triangulated as a miniature (or a blow-up) of the true scene, each frame consistent with its
//! neighbours, so the continuity check ([`super::continuity`]) sees nothing. Seen on the
//! 1,920-frame bench clip in two of 21 windows of 60 keyframes: in one, the median depth of the
//! frames' 3D points was 3e-5 for 33 frames and 10–15 for the 27 after (the ground truth walks
//! the whole time); in the other, 4–9 until a pause and 0.02–0.1 after it. Joined as one
//! piece, such a sub-model bends the merged model by metres (1.1 m and 0.8 m centre RMSE, 88%
//! of the clip's squared error), and the merge took similarities of scale 3e5 and 0.003 from it.
//!
//! The measure is each frame's median depth (along its optical axis) of the 3D points it
//! observes: in a real scene it changes gradually from one keyframe to the next (4–19 over a
//! healthy window there, never 3× from one frame to the next), in a scale break by the break's
//! factor at once. A sub-model is cut where the depth jumps by more than [`MAX_DEPTH_RATIO`]
//! and the frames after confirm it; each run becomes its own piece, which the merge joins to
//! the other windows' pieces by its own similarity. Runs shorter than [`MIN_RUN`] frames are
//! dropped (the leftover registration may place their frames).

use std::collections::{HashMap, VecDeque};

use serde::{Deserialize, Serialize};

use super::heuristics::{CONFIRM, MIN_POINTS, RECENT};
pub use super::heuristics::{MAX_DEPTH_RATIO, MIN_RUN};
use crate::colmap::model::Reconstruction;
use crate::geometry::robust::{median, median_in_place};

/// One sub-model cut at its scale breaks (`report.json`'s `chunked.scale_splits`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScaleSplit {
    pub window: usize,
    pub sub_model: String,
    /// Each run kept: first and last frame name, frames, median depth.
    pub runs: Vec<ScaleRun>,
    /// Frames of runs shorter than [`MIN_RUN`], removed.
    pub dropped: Vec<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScaleRun {
    pub first: String,
    pub last: String,
    pub frames: usize,
    pub median_depth: Option<f64>,
}

fn ratio(a: f64, b: f64) -> f64 {
    (a / b).max(b / a)
}

/// The median depth of the 3D points `model`'s image `id` observes, along its optical axis;
/// `None` with fewer than [`MIN_POINTS`] in front of it.
pub fn median_depth(model: &Reconstruction, id: u32) -> Option<f64> {
    let im = model.images.get(&id)?;
    let mut z: Vec<f64> = im
        .points2d
        .iter()
        .filter_map(|q| q.point3d().and_then(|p| model.points3d.get(&p)))
        .map(|p| im.cam_from_world.transform_point(&p.xyz).z)
        .filter(|z| *z > 0.0 && z.is_finite())
        .collect();
    if z.len() < MIN_POINTS {
        return None;
    }
    median_in_place(&mut z)
}

/// Cuts a sequence of frames' depths (in clip order; `None`: no depth) into runs of one scale:
/// returns each run's positions in `depths`. A frame starts a new run when its depth and the
/// median of the next [`CONFIRM`] depths from it both differ from the current run's recent
/// depth by more than [`MAX_DEPTH_RATIO`].
pub fn runs(depths: &[Option<f64>]) -> Vec<Vec<usize>> {
    let mut out: Vec<Vec<usize>> = Vec::new();
    let mut current: Vec<usize> = Vec::new();
    // The current run's last RECENT depths, oldest first.
    let mut recent: VecDeque<f64> = VecDeque::with_capacity(RECENT + 1);
    for (i, d) in depths.iter().enumerate() {
        if let (Some(d), Some(r)) = (d, median(recent.make_contiguous())) {
            let ahead: Vec<f64> = depths[i..].iter().flatten().take(CONFIRM).copied().collect();
            // (Near the end, the depths there are.)
            let confirmed = median(&ahead).is_some_and(|a| ratio(a, r) > MAX_DEPTH_RATIO);
            if ratio(*d, r) > MAX_DEPTH_RATIO && confirmed {
                out.push(std::mem::take(&mut current));
                recent.clear();
            }
        }
        current.push(i);
        if let Some(d) = d {
            recent.push_back(*d);
            if recent.len() > RECENT {
                recent.pop_front();
            }
        }
    }
    if !current.is_empty() {
        out.push(current);
    }
    out
}

/// Cuts `model` at its scale breaks: `None` when it has none; else the models of the runs kept
/// (each without the other runs' frames and their observations) and the report.
pub fn split(
    model: &Reconstruction,
    frame_of: &HashMap<&str, usize>,
    window: usize,
    sub_model: &str,
) -> Option<(Vec<Reconstruction>, ScaleSplit)> {
    let mut seq: Vec<(usize, u32)> =
        model.images.values().filter_map(|im| frame_of.get(im.name.as_str()).map(|&f| (f, im.id))).collect();
    seq.sort();
    let depths: Vec<Option<f64>> = seq.iter().map(|&(_, id)| median_depth(model, id)).collect();
    let cut = runs(&depths);
    if cut.len() < 2 {
        return None;
    }
    let name = |p: usize| model.images[&seq[p].1].name.clone();
    let mut report = ScaleSplit { window, sub_model: sub_model.to_string(), runs: Vec::new(), dropped: Vec::new() };
    let mut models = Vec::new();
    for run in &cut {
        if run.len() < MIN_RUN {
            report.dropped.extend(run.iter().map(|&p| name(p)));
            continue;
        }
        let keep: std::collections::HashSet<u32> = run.iter().map(|&p| seq[p].1).collect();
        let others: Vec<u32> = model.images.keys().filter(|id| !keep.contains(id)).copied().collect();
        let mut m = model.clone();
        super::continuity::remove_images(&mut m, &others);
        let d: Vec<f64> = run.iter().filter_map(|&p| depths[p]).collect();
        report.runs.push(ScaleRun {
            first: name(run[0]),
            last: name(run[run.len() - 1]),
            frames: run.len(),
            median_depth: median(&d),
        });
        models.push(m);
    }
    Some((models, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::colmap::model::{INVALID_POINT3D_ID, Image, Point2D, Point3D, TrackElement};
    use crate::geometry::Rigid3;
    use nalgebra::{UnitQuaternion, Vector2, Vector3};

    #[test]
    fn a_jump_that_holds_starts_a_run_and_one_odd_frame_does_not() {
        let d = |v: &[f64]| v.iter().map(|&x| Some(x)).collect::<Vec<_>>();
        // A healthy window: depths wander between 5 and 19 (the bench clip's), one run.
        let healthy = d(&[19.0, 18.0, 16.0, 14.0, 11.0, 9.4, 7.4, 6.1, 5.7, 5.9, 7.4, 8.8, 10.0, 12.0, 10.0]);
        assert_eq!(runs(&healthy).len(), 1);
        // One frame facing a near wall (0.23 among 4s) stays.
        let odd = d(&[4.4, 3.9, 0.23, 3.6, 4.0, 4.3, 4.4]);
        assert_eq!(runs(&odd), vec![(0..7).collect::<Vec<_>>()]);
        // The bench's break: 5 until a pause, then 0.05 (100× smaller) for good.
        let brk = d(&[5.4, 5.6, 5.5, 4.8, 4.4, 3.9, 0.11, 0.077, 0.067, 0.054, 0.045]);
        assert_eq!(runs(&brk), vec![(0..6).collect::<Vec<_>>(), (6..11).collect()]);
        // And a miniature before a true scale: 3e-5, then 14.
        let mut mini = vec![Some(3e-5); 5];
        mini.extend(d(&[14.0, 15.0, 14.0, 13.0]));
        assert_eq!(runs(&mini), vec![(0..5).collect::<Vec<_>>(), (5..9).collect()]);
        // Frames without a depth stay where they fall; a jump in the last frame alone holds
        // (nothing after it to deny it).
        let gaps = vec![Some(5.0), None, Some(5.5), None, Some(5.2), Some(0.05)];
        assert_eq!(runs(&gaps), vec![(0..5).collect::<Vec<_>>(), vec![5]]);
        assert!(runs(&[]).is_empty());
    }

    /// Frames 0..n along x, 0.1 apart, looking along z at points `depth(i)` in front of them,
    /// each point seen by frames i and i + 1.
    fn walk(n: usize, depth: impl Fn(usize) -> f64) -> (Reconstruction, Vec<String>) {
        let mut m = Reconstruction::default();
        let names: Vec<String> = (0..n).map(|i| format!("frame_{i:06}.jpg")).collect();
        let per = MIN_POINTS + 2;
        for (i, name) in names.iter().enumerate() {
            let c = Vector3::new(i as f64 * 0.1, 0.0, 0.0);
            let rot = UnitQuaternion::identity();
            let points2d = vec![Point2D { xy: Vector2::zeros(), point3d_id: INVALID_POINT3D_ID }; 2 * per];
            let id = i as u32 + 1;
            m.images.insert(
                id,
                Image { id, cam_from_world: Rigid3::new(rot, -(rot * c)), camera_id: 1, name: name.clone(), points2d },
            );
        }
        // Point (i, k) lies in front of frame i; frames i and i + 1 observe it (keypoint k in
        // frame i, per + k in frame i + 1).
        for i in 0..n - 1 {
            for k in 0..per {
                let id = (i * per + k) as u64 + 1;
                let xyz = Vector3::new(i as f64 * 0.1 + 0.01 * k as f64, 0.0, depth(i));
                let track = vec![
                    TrackElement { image_id: i as u32 + 1, point2d_idx: k as u32 },
                    TrackElement { image_id: i as u32 + 2, point2d_idx: (per + k) as u32 },
                ];
                for t in &track {
                    m.images.get_mut(&t.image_id).unwrap().points2d[t.point2d_idx as usize].point3d_id = id;
                }
                m.points3d.insert(id, Point3D { id, xyz, rgb: [0; 3], error: 0.5, track });
            }
        }
        (m, names)
    }

    #[test]
    fn a_sub_model_is_cut_at_its_scale_break_into_pieces_of_its_own() {
        let order = |names: &[String]| -> HashMap<String, usize> {
            names.iter().enumerate().map(|(i, n)| (n.clone(), i)).collect()
        };
        let (m, names) = walk(12, |i| if i < 6 { 5.0 } else { 0.05 });
        let o = order(&names);
        let frame_of: HashMap<&str, usize> = o.iter().map(|(k, v)| (k.as_str(), *v)).collect();
        let (models, report) = split(&m, &frame_of, 3, "0").expect("a break");
        assert_eq!(models.len(), 2);
        // Frame 6 observes points of depth 5 (from frame 5) and 0.05 (its own), half each: its
        // median (2.5) is within 8× of the run's 5, so it stays with the first run; frame 7
        // starts the second.
        let frames = |m: &Reconstruction| {
            let mut v: Vec<usize> = m.images.values().map(|im| o[&im.name]).collect();
            v.sort();
            v
        };
        assert_eq!(frames(&models[0]), (0..7).collect::<Vec<_>>());
        assert_eq!(frames(&models[1]), (7..12).collect::<Vec<_>>());
        assert_eq!(report.runs.len(), 2);
        assert_eq!((report.runs[1].first.as_str(), report.runs[1].frames), ("frame_000007.jpg", 5));
        // No observation of a frame of the other run is left behind.
        for m in &models {
            for p in m.points3d.values() {
                assert!(p.track.len() >= 2 && p.track.iter().all(|t| m.images.contains_key(&t.image_id)));
            }
        }
        // One scale throughout: no split.
        let (m, names) = walk(12, |i| 4.0 + (i as f64 * 0.7).sin());
        let o = order(&names);
        let frame_of: HashMap<&str, usize> = o.iter().map(|(k, v)| (k.as_str(), *v)).collect();
        assert!(split(&m, &frame_of, 3, "0").is_none());
    }
}
