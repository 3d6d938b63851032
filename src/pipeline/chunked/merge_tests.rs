//! Unit tests of `merge.rs` (its helpers are shared with the other chunked tests).

use super::*;
use crate::colmap::camera_models::CameraModel;
use crate::colmap::model::{Camera, Image, Point2D};
use crate::geometry::Rigid3;
use nalgebra::Vector2;

/// A walk along x past a wall of points at z = 6: `n` frames looking down +z, every point
/// seen by every frame that projects it into the 320×240 image.
pub(crate) fn scene(n: usize) -> Reconstruction {
    scene_with(n, |i| (Vector3::new(0.1 * i as f64, 0.02 * (i as f64 * 0.5).sin(), 0.0), 0.05 * (i as f64 * 0.3).sin()))
}

/// [`scene`] with frame `i`'s centre and yaw from `pose(i)`.
fn scene_with(n: usize, pose: impl Fn(usize) -> (Vector3<f64>, f64)) -> Reconstruction {
    let cam = Camera {
        id: 1,
        model: CameraModel::Pinhole,
        width: 320,
        height: 240,
        params: vec![300.0, 300.0, 160.0, 120.0],
    };
    let mut rec = Reconstruction::default();
    rec.cameras.insert(1, cam.clone());
    let pts: Vec<Vector3<f64>> = (0..40 * n)
        .map(|k| {
            Vector3::new(
                -2.0 + 0.05 * k as f64 / 2.0,
                ((k * 37) % 17) as f64 * 0.2 - 1.6,
                6.0 + ((k * 13) % 7) as f64 * 0.3,
            )
        })
        .collect();
    let mut tracks: Vec<Vec<TrackElement>> = vec![Vec::new(); pts.len()];
    for i in 0..n {
        let id = i as u32 + 1;
        let (centre, yaw) = pose(i);
        let rotation = UnitQuaternion::from_euler_angles(0.0, yaw, 0.0);
        let cam_from_world = Rigid3 { rotation, translation: -(rotation * centre) };
        let mut points2d = Vec::new();
        for (k, p) in pts.iter().enumerate() {
            if let Some(uv) = cam.project(&cam_from_world.transform_point(p))
                && (0.0..320.0).contains(&uv.x)
                && (0.0..240.0).contains(&uv.y)
            {
                tracks[k].push(TrackElement { image_id: id, point2d_idx: points2d.len() as u32 });
                points2d.push(Point2D::new(uv + Vector2::new(0.1, -0.1), Some(k as u64 + 1)));
            }
            // A keypoint without a point, as real images have.
            if k % 50 == 0 {
                points2d.push(Point2D::new(Vector2::new(5.0, 5.0), None));
            }
        }
        rec.images.insert(id, Image { id, cam_from_world, camera_id: 1, name: format!("{i:04}.jpg"), points2d });
    }
    for (k, track) in tracks.into_iter().enumerate() {
        if track.len() >= 2 {
            let id = k as u64 + 1;
            rec.points3d.insert(id, Point3D { id, xyz: pts[k], rgb: [1, 2, 3], error: 0.1, track });
        }
    }
    // Keypoints of dropped points keep no id.
    let ids: BTreeSet<u64> = rec.points3d.keys().copied().collect();
    for im in rec.images.values_mut() {
        for q in im.points2d.iter_mut() {
            if q.point3d().is_some_and(|p| !ids.contains(&p)) {
                q.point3d_id = INVALID_POINT3D_ID;
            }
        }
    }
    rec
}

/// The part of `rec` that images `ids` see, in a frame moved by `piece_from_world`, with
/// point ids offset (each mapper numbers its own points).
fn piece(rec: &Reconstruction, ids: std::ops::RangeInclusive<u32>, piece_from_world: &Sim3, window: usize) -> Piece {
    let mut m = rec.clone();
    m.images.retain(|id, _| ids.contains(id));
    let offset = 100_000 * (window as u64 + 1);
    let mut points = BTreeMap::new();
    for p in rec.points3d.values() {
        let track: Vec<TrackElement> = p.track.iter().filter(|t| ids.contains(&t.image_id)).copied().collect();
        if track.len() >= 2 {
            points.insert(p.id + offset, Point3D { id: p.id + offset, track, ..p.clone() });
        }
    }
    m.points3d = points;
    for im in m.images.values_mut() {
        for q in im.points2d.iter_mut() {
            q.point3d_id = match q.point3d() {
                Some(p) if m.points3d.contains_key(&(p + offset)) => p + offset,
                _ => INVALID_POINT3D_ID,
            };
        }
    }
    Piece { window, sub: "0".into(), model: m.transformed(piece_from_world) }
}

fn sim(scale: f64, yaw: f64, t: [f64; 3]) -> Sim3 {
    Sim3 { scale, rotation: UnitQuaternion::from_euler_angles(0.1, yaw, -0.2), translation: Vector3::from(t) }
}

#[test]
fn overlapping_windows_merge_into_one_model_without_duplicated_tracks() {
    let truth = scene(60);
    let pieces = vec![
        piece(&truth, 1..=25, &sim(1.0, 0.0, [0.0; 3]), 0),
        piece(&truth, 21..=45, &sim(2.5, 1.0, [3.0, -1.0, 4.0]), 1),
        piece(&truth, 41..=60, &sim(0.3, -2.0, [-5.0, 2.0, 0.5]), 2),
    ];
    let (models, report) = merge_pieces(&pieces, &MergeOptions::default());
    assert_eq!(models.len(), 1, "{report:#?}");
    let m = &models[0];
    assert_eq!(m.images.len(), 60);
    assert_eq!(report.frames_shared, 10);
    assert_eq!(keypoints_in_two_tracks(m), 0);
    assert!(report.tracks_merged > 0, "{report:#?}");
    // Every truth point that some piece triangulated is there, and it is one merged point
    // unless its observations split into parts that share no frame (then no observation
    // tells the pieces' points apart from different points).
    let covered = truth
        .points3d
        .values()
        .filter(|p| pieces.iter().any(|pc| pc.model.points3d.contains_key(&(p.id + 100_000 * (pc.window as u64 + 1)))))
        .count();
    let mut by_truth: BTreeMap<u64, Vec<BTreeSet<u32>>> = BTreeMap::new();
    for p in m.points3d.values() {
        let t = &p.track[0];
        let id = truth.images[&t.image_id].points2d[t.point2d_idx as usize].point3d().unwrap();
        by_truth.entry(id).or_default().push(p.track.iter().map(|t| t.image_id).collect());
    }
    assert_eq!(by_truth.len(), covered);
    for parts in by_truth.values().filter(|v| v.len() > 1) {
        assert!(parts[0].is_disjoint(&parts[1]), "{parts:?}");
    }
    assert!(m.points3d.len() <= covered + covered / 100, "{} points for {covered}", m.points3d.len());
    assert!(max_reprojection_error(m).unwrap() < 0.5);
    // The merged centres are the truth's up to one similarity.
    let ids: Vec<u32> = m.images.keys().copied().collect();
    let src: Vec<_> = ids.iter().map(|i| m.images[i].cam_from_world.center()).collect();
    let dst: Vec<_> = ids.iter().map(|i| truth.images[i].cam_from_world.center()).collect();
    let s = crate::geometry::umeyama(&src, &dst, true).unwrap();
    let rmse =
        (src.iter().zip(&dst).map(|(a, b)| (s.transform_point(a) - b).norm_squared()).sum::<f64>() / 60.0).sqrt();
    assert!(rmse < 1e-6, "{rmse}");
}

#[test]
fn pieces_whose_scales_differ_beyond_the_ratio_are_not_joined() {
    let truth = scene(45);
    // Piece 1 at 2,000× piece 0's scale: a_from_b's scale is 1/2,000.
    let pieces = vec![
        piece(&truth, 1..=25, &sim(1.0, 0.0, [0.0; 3]), 0),
        piece(&truth, 21..=45, &sim(2000.0, 1.0, [3.0, -1.0, 4.0]), 1),
    ];
    let (models, report) = merge_pieces(&pieces, &MergeOptions::default());
    assert_eq!(models.len(), 2, "{report:#?}");
    let e = &report.edges[0];
    assert!(!e.accepted);
    assert!((e.scale.unwrap() * 2000.0 - 1.0).abs() < 1e-3, "{e:#?}");
    assert!(e.reason.as_deref().unwrap().contains("one piece has collapsed"), "{e:#?}");
    // At 500× they join.
    let pieces = vec![
        piece(&truth, 1..=25, &sim(1.0, 0.0, [0.0; 3]), 0),
        piece(&truth, 21..=45, &sim(500.0, 1.0, [3.0, -1.0, 4.0]), 1),
    ];
    assert_eq!(merge_pieces(&pieces, &MergeOptions::default()).0.len(), 1);
}

#[test]
fn a_head_turning_in_place_gets_its_scale_from_the_shared_points() {
    // Frames 21-30 (the overlap) turn the head on the spot: their centres lie within 2 mm,
    // so any scale keeps them together and only the points can tell the true one.
    let truth = scene_with(50, |i| {
        let x = match i {
            0..=20 => 0.1 * i as f64,
            21..=29 => 2.0 + 0.0002 * (i - 20) as f64,
            _ => 2.0 + 0.1 * (i - 29) as f64,
        };
        let yaw = if (21..=29).contains(&i) { 0.04 * (i as f64 - 25.0) } else { 0.0 };
        (Vector3::new(x, 0.0, 0.0), yaw)
    });
    let a_from_world = sim(1.0, 0.0, [0.0; 3]);
    let mut pieces =
        vec![piece(&truth, 1..=30, &a_from_world, 0), piece(&truth, 21..=50, &sim(0.4, 0.7, [1.0, 2.0, -3.0]), 1)];
    // Each mapper places the turning frames a millimetre apart from the other's (0.4 mm
    // in piece 1's units): a fit on those centres alone gets the scale wrong.
    for (k, im) in pieces[1].model.images.iter_mut().filter(|(id, _)| (21..=30).contains(*id)) {
        let c = im.cam_from_world.center();
        let d = 0.0004 * Vector3::new(((k * 7) % 5) as f64 - 2.0, ((k * 3) % 5) as f64 - 2.0, 0.0) / 2.0;
        im.cam_from_world.translation = -(im.cam_from_world.rotation * (c + d));
    }
    let (models, report) = merge_pieces(&pieces, &MergeOptions::default());
    assert_eq!(models.len(), 1, "{report:#?}");
    let e = &report.edges[0];
    assert!((e.scale.unwrap() - 1.0 / 0.4).abs() < 1e-3, "{e:#?}");
    // Every frame where the truth has it, in piece 0's frame.
    for im in models[0].images.values() {
        let want = a_from_world.transform_point(&truth.images[&im.id].cam_from_world.center());
        assert!((im.cam_from_world.center() - want).norm() < 5e-3, "frame {}", im.id);
    }
}

#[test]
fn pieces_without_enough_shared_frames_stay_apart_with_the_reason() {
    let truth = scene(40);
    let pieces =
        vec![piece(&truth, 1..=22, &Sim3::identity(), 0), piece(&truth, 20..=40, &sim(2.0, 0.5, [1.0, 1.0, 1.0]), 1)];
    let (models, report) = merge_pieces(&pieces, &MergeOptions::default());
    assert_eq!(models.len(), 2);
    assert_eq!(report.edges.len(), 1);
    assert!(!report.edges[0].accepted);
    assert!(report.edges[0].reason.as_deref().unwrap().contains("3 shared frames, fewer than 5"));
    // Each frame belongs to one model only, the one where it observes the most points.
    let mut seen = BTreeSet::new();
    for m in &models {
        for id in m.images.keys() {
            assert!(seen.insert(*id), "frame {id} in two models");
        }
    }
    assert_eq!(models.iter().map(|m| m.images.len()).sum::<usize>(), 40);
    assert!(models.iter().all(|m| keypoints_in_two_tracks(m) == 0 && max_reprojection_error(m).unwrap() < 0.5));
}

#[test]
fn a_piece_whose_frames_disagree_is_not_joined() {
    let truth = scene(40);
    let mut bad = piece(&truth, 15..=40, &sim(1.5, 0.3, [0.0, 2.0, 0.0]), 1);
    // Scramble the shared frames' poses in the second piece: no similarity explains them.
    for (k, id) in (15..=25).enumerate() {
        let im = bad.model.images.get_mut(&id).unwrap();
        im.cam_from_world.rotation = UnitQuaternion::from_euler_angles(k as f64, 0.7 * k as f64, 0.0);
        im.cam_from_world.translation = Vector3::new(k as f64 * 3.0, -(k as f64), 2.0 * k as f64);
    }
    let pieces = vec![piece(&truth, 1..=25, &Sim3::identity(), 0), bad];
    let (models, report) = merge_pieces(&pieces, &MergeOptions::default());
    assert_eq!(models.len(), 2, "{report:#?}");
    assert!(!report.edges[0].accepted);
}

#[test]
fn the_filter_drops_far_observations_and_thin_points() {
    let mut m = scene(10);
    let before = m.points3d.len();
    let (id, p) = m.points3d.iter_mut().next().unwrap();
    let id = *id;
    p.xyz += Vector3::new(0.5, 0.0, 0.0);
    let (obs, pts) = filter_observations(&mut m, 2.0);
    assert!(obs >= 2 && pts == 1, "{obs} {pts}");
    assert_eq!(m.points3d.len(), before - 1);
    assert!(m.images.values().all(|im| im.points2d.iter().all(|q| q.point3d() != Some(id))));
    assert!(max_reprojection_error(&m).unwrap() <= 2.0);
}
