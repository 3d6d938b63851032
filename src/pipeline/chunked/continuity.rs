//! Video continuity: a camera moves little from one frame of a clip to the next, so a frame
//! whose centre lies far from its two neighbours' midpoint, while they stay close to each other,
//! is misplaced. Seen in a window of the 240-frame test clip: the second image of COLMAP 3.8's
//! starting pair (held partly fixed in every global adjustment) ended 0.80 m off, its
//! neighbours within 3 cm. Such frames are dropped from a piece before the merge, where one
//! wrong pose would otherwise be carried into the merged model and its final adjustment.

use std::collections::HashMap;

use super::heuristics::{MAX_JUMP_RATIO, MAX_NEIGHBOUR_GAP, MIN_JUMP_OF_EXTENT};
use crate::colmap::model::{INVALID_POINT3D_ID, Reconstruction};

/// Image ids of `model`'s frames that jump; `frame_of` gives each image name's place in the
/// clip (names it lacks are left out); `stride` is the step between the frames mapped (1: every
/// frame, [`super::ChunkOptions::stride`] for a window's keyframes).
pub fn jumping_frames(model: &Reconstruction, frame_of: &HashMap<&str, usize>, stride: usize) -> Vec<u32> {
    let max_gap = MAX_NEIGHBOUR_GAP * stride.max(1);
    let mut seq: Vec<_> = model
        .images
        .values()
        .filter_map(|im| frame_of.get(im.name.as_str()).map(|&f| (f, im.id, im.cam_from_world.center())))
        .collect();
    if seq.len() < 3 {
        return Vec::new();
    }
    seq.sort_by_key(|s| s.0);
    let (mut lo, mut hi) = (seq[0].2, seq[0].2);
    for s in &seq {
        lo = lo.inf(&s.2);
        hi = hi.sup(&s.2);
    }
    let extent = (hi - lo).norm();
    let mut out = Vec::new();
    for w in seq.windows(3) {
        let (p, i, n) = (&w[0], &w[1], &w[2]);
        if i.0 - p.0 > max_gap || n.0 - i.0 > max_gap {
            continue;
        }
        let d = (i.2 - (p.2 + n.2) / 2.0).norm();
        if d > MAX_JUMP_RATIO * (n.2 - p.2).norm() && d > MIN_JUMP_OF_EXTENT * extent {
            out.push(i.1);
        }
    }
    out
}

/// Removes the images `ids` from `model` with their observations; a 3D point left with fewer
/// than two observations goes too. Returns the 3D points removed.
pub fn remove_images(model: &mut Reconstruction, ids: &[u32]) -> usize {
    for id in ids {
        let Some(im) = model.images.remove(id) else { continue };
        for p2 in im.points2d.iter().filter(|p| p.point3d_id != INVALID_POINT3D_ID) {
            if let Some(p) = model.points3d.get_mut(&p2.point3d_id) {
                p.track.retain(|t| t.image_id != *id);
            }
        }
    }
    // A model read in COLMAP >= 3.12's layout (pycolmap's) also lists the images in frames.
    model.drop_frames_of_removed_images();
    let short: Vec<u64> = model.points3d.iter().filter(|(_, p)| p.track.len() < 2).map(|(k, _)| *k).collect();
    for k in &short {
        let p = model.points3d.remove(k).expect("listed above");
        super::merge::unlink_keypoints(model, &p.track);
    }
    short.len()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::colmap::model::{Image, Point2D, Point3D, TrackElement};
    use crate::geometry::Rigid3;
    use nalgebra::{UnitQuaternion, Vector2, Vector3};

    /// Frames 0..n along x, `step` apart, with centres changed by `moved`; one 3D point seen by
    /// frames 4 and 5, another by 4, 5 and 6.
    fn walk(n: usize, step: f64, moved: &[(usize, Vector3<f64>)]) -> (Reconstruction, Vec<String>) {
        let mut m = Reconstruction::default();
        let names: Vec<String> = (0..n).map(|i| format!("frame_{i:06}.jpg")).collect();
        for (i, name) in names.iter().enumerate() {
            let mut c = Vector3::new(i as f64 * step, 0.0, 0.0);
            if let Some((_, d)) = moved.iter().find(|(k, _)| *k == i) {
                c += d;
            }
            let rot = UnitQuaternion::identity();
            let points2d = vec![Point2D { xy: Vector2::zeros(), point3d_id: INVALID_POINT3D_ID }; 2];
            let id = i as u32 + 1;
            m.images.insert(
                id,
                Image { id, cam_from_world: Rigid3::new(rot, -(rot * c)), camera_id: 1, name: name.clone(), points2d },
            );
        }
        for (pid, frames) in [(1u64, vec![4usize, 5]), (2, vec![4, 5, 6])] {
            let track: Vec<TrackElement> =
                frames.iter().map(|&f| TrackElement { image_id: f as u32 + 1, point2d_idx: pid as u32 - 1 }).collect();
            for t in &track {
                m.images.get_mut(&t.image_id).unwrap().points2d[t.point2d_idx as usize].point3d_id = pid;
            }
            m.points3d.insert(pid, Point3D { id: pid, xyz: Vector3::zeros(), rgb: [0; 3], error: 0.5, track });
        }
        (m, names)
    }

    fn order(names: &[String]) -> HashMap<&str, usize> {
        names.iter().enumerate().map(|(i, n)| (n.as_str(), i)).collect()
    }

    #[test]
    fn a_frame_far_off_its_neighbours_jumps_and_a_walk_or_a_pause_does_not() {
        // A walk with a little sway, and frame 5 thrown 0.8 off (steps of 0.12, as a 5 fps walk).
        let sway: Vec<(usize, Vector3<f64>)> =
            (0..20).map(|i| (i, Vector3::new(0.0, 0.02 * (i as f64).sin(), 0.0))).collect();
        let (m, names) = walk(20, 0.12, &sway);
        assert!(jumping_frames(&m, &order(&names), 1).is_empty());
        let (m, names) = walk(20, 0.12, &[(5, Vector3::new(0.0, 0.8, 0.0))]);
        assert_eq!(jumping_frames(&m, &order(&names), 1), vec![6]);
        // A pause: all frames within a millimetre, with some noise of their own.
        let noise: Vec<(usize, Vector3<f64>)> =
            (0..20).map(|i| (i, Vector3::new(1e-3 * ((i * 7) % 5) as f64, 0.0, 0.0))).collect();
        let (mut m, names) = walk(20, 0.0, &noise);
        // A piece with some extent elsewhere, so that the pause is not the whole piece.
        m.images.get_mut(&20).unwrap().cam_from_world =
            Rigid3::new(UnitQuaternion::identity(), Vector3::new(-5.0, 0.0, 0.0));
        assert!(jumping_frames(&m, &order(&names), 1).is_empty());
        // A neighbour more than two frames away does not count.
        let (mut m, names) = walk(20, 0.12, &[(5, Vector3::new(0.0, 0.8, 0.0))]);
        m.images.remove(&5);
        m.images.remove(&4);
        assert!(jumping_frames(&m, &order(&names), 1).is_empty());
        // Keyframes every second frame: neighbours two frames away count (frame 6, image 7,
        // between frames 4 and 8), six do not (between frames 0 and 12), where with every frame
        // mapped (stride 1) four would not have either.
        // (Thrown 1.5 off: the neighbours are 0.48 apart now.)
        let (mut m, names) = walk(20, 0.12, &[(6, Vector3::new(0.0, 1.5, 0.0))]);
        for odd in (1..20).step_by(2) {
            m.images.remove(&(odd as u32 + 1));
        }
        assert_eq!(jumping_frames(&m, &order(&names), 2), vec![7]);
        for id in [3, 5, 9, 11] {
            m.images.remove(&id);
        }
        assert!(jumping_frames(&m, &order(&names), 2).is_empty());
    }

    #[test]
    fn removing_images_of_a_4x_layout_model_removes_their_frames() {
        // pycolmap's models come in COLMAP >= 3.12's layout: every image is in a frame, and a
        // model whose frame names a removed image cannot be written.
        let (mut m, _) = walk(8, 0.1, &[]);
        let model = crate::colmap::camera_models::CameraModel::Pinhole;
        let camera =
            crate::colmap::model::Camera { id: 1, model, width: 64, height: 48, params: vec![50.0, 50.0, 32.0, 24.0] };
        m.cameras.insert(1, camera);
        let mut m = m.to_layout(crate::colmap::model::ModelLayout::Colmap312);
        assert_eq!(m.frames.len(), 8);
        remove_images(&mut m, &[3, 6]);
        assert_eq!(m.frames.len(), 6);
        assert!(m.frames.values().all(|f| f.image_ids().all(|i| m.images.contains_key(&i))));
        let dir = tempfile::tempdir().unwrap();
        crate::colmap::model::write_model_bin(&m, dir.path()).unwrap();
        let back = crate::colmap::model::read_model(dir.path()).unwrap();
        assert_eq!(back.images.len(), 6);
    }

    #[test]
    fn removing_a_frame_removes_its_observations_and_the_points_left_alone() {
        let (mut m, _) = walk(10, 0.1, &[]);
        // Frame 5 is image 6: point 1 (frames 4, 5) goes, point 2 keeps frames 4 and 6.
        assert_eq!(remove_images(&mut m, &[6]), 1);
        assert!(!m.images.contains_key(&6));
        assert!(!m.points3d.contains_key(&1));
        assert_eq!(m.points3d[&2].track.iter().map(|t| t.image_id).collect::<Vec<_>>(), vec![5, 7]);
        assert_eq!(m.images[&5].points2d[0].point3d_id, INVALID_POINT3D_ID, "point 1's other observation is cleared");
        assert_eq!(m.images[&5].points2d[1].point3d_id, 2);
    }
}
