//! Seeded random reconstructions with consistent tracks, for tests and benchmarks; also one in
//! COLMAP ≥ 3.12's layout with a real multi-camera rig.

use std::collections::{BTreeMap, BTreeSet};

use nalgebra::{Quaternion, Vector2, Vector3};

use super::{
    Camera, DataId, Frame, Image, ModelLayout, Point2D, Point3D, Reconstruction, Rig, SensorId, SensorType,
    TrackElement, qvec_to_rigid,
};
use crate::colmap::camera_models::CameraModel;

/// A small deterministic generator (SplitMix64).
#[derive(Clone, Debug)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.f64()
    }
    pub fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n.max(1)
    }
}

/// Shape of a [`random_reconstruction`].
#[derive(Clone, Debug)]
pub struct RandomModel {
    pub seed: u64,
    pub cameras: usize,
    pub images: usize,
    pub points2d_per_image: usize,
    pub points3d: usize,
    /// Fraction of 2D points without a 3D point.
    pub unmatched_fraction: f64,
    /// Use every camera model in turn (else PINHOLE / RADIAL_FISHEYE only).
    pub all_camera_models: bool,
}

impl Default for RandomModel {
    fn default() -> Self {
        RandomModel {
            seed: 1,
            cameras: 3,
            images: 20,
            points2d_per_image: 50,
            points3d: 300,
            unmatched_fraction: 0.2,
            all_camera_models: true,
        }
    }
}

/// A random, internally consistent reconstruction: ids are sparse and not contiguous, every
/// observation is in its point's track, a few points have error −1 and empty tracks.
pub fn random_reconstruction(opts: &RandomModel) -> Reconstruction {
    let mut rng = SplitMix64(opts.seed);
    let mut rec = Reconstruction::default();
    let mut cam_ids = Vec::new();
    for k in 0..opts.cameras {
        let id = (k as u32) * 3 + 1 + rng.below(3) as u32;
        let model = if opts.all_camera_models {
            CameraModel::ALL[k % 11]
        } else if k % 2 == 0 {
            CameraModel::Pinhole
        } else {
            CameraModel::RadialFisheye
        };
        let (w, h) = (320 + 2 * rng.below(800), 240 + 2 * rng.below(600));
        let mut params: Vec<f64> = (0..model.num_params()).map(|_| rng.range(-0.05, 0.05)).collect();
        for &i in model.focal_idxs() {
            params[i] = rng.range(200.0, 1500.0);
        }
        let [cx, cy] = model.principal_point_idxs();
        params[cx] = w as f64 / 2.0 + rng.range(-5.0, 5.0);
        params[cy] = h as f64 / 2.0 + rng.range(-5.0, 5.0);
        rec.cameras.insert(id, Camera { id, model, width: w, height: h, params });
        cam_ids.push(id);
    }
    let point_ids: Vec<u64> = (0..opts.points3d as u64).map(|k| k * 2 + 1 + rng.below(2)).collect();
    let mut tracks: Vec<Vec<TrackElement>> = vec![Vec::new(); opts.points3d];
    for k in 0..opts.images {
        let id = (k as u32) * 2 + 1 + rng.below(2) as u32;
        let q = Quaternion::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0));
        let cam_from_world = qvec_to_rigid(
            [q.w, q.i, q.j, q.k],
            [rng.range(-10.0, 10.0), rng.range(-10.0, 10.0), rng.range(-10.0, 10.0)],
        )
        .expect("random quaternion");
        let camera_id = cam_ids[k % cam_ids.len().max(1)];
        let (w, h) = rec.cameras.get(&camera_id).map(|c| (c.width as f64, c.height as f64)).unwrap_or((640.0, 480.0));
        let mut points2d = Vec::with_capacity(opts.points2d_per_image);
        for j in 0..opts.points2d_per_image {
            let point3d_id = if opts.points3d == 0 || rng.f64() < opts.unmatched_fraction {
                None
            } else {
                let p = rng.below(opts.points3d as u64) as usize;
                tracks[p].push(TrackElement { image_id: id, point2d_idx: j as u32 });
                Some(point_ids[p])
            };
            points2d.push(Point2D::new(Vector2::new(rng.range(0.0, w), rng.range(0.0, h)), point3d_id));
        }
        rec.images
            .insert(id, Image { id, cam_from_world, camera_id, name: format!("frame_{:06}.jpg", k * 3), points2d });
    }
    for (k, track) in tracks.into_iter().enumerate() {
        let id = point_ids[k];
        let error = if track.is_empty() || rng.below(50) == 0 { -1.0 } else { rng.range(0.0, 2.0) };
        let xyz = Vector3::new(rng.range(-50.0, 50.0), rng.range(-50.0, 50.0), rng.range(-5.0, 50.0));
        let rgb = [rng.below(256) as u8, rng.below(256) as u8, rng.below(256) as u8];
        rec.points3d.insert(id, Point3D { id, xyz, rgb, error, track });
    }
    rec
}

/// A [`random_reconstruction`] in COLMAP ≥ 3.12's layout whose cameras form one rig: the
/// first camera is the reference sensor, each other camera has a random `sensor_from_rig`, and
/// an IMU without a pose rides along. Images are grouped into frames of one image per camera
/// (in id order); each non-reference image's pose is its camera's `sensor_from_rig` times the
/// frame's `rig_from_world`, as COLMAP computes it.
pub fn random_rig_reconstruction(opts: &RandomModel) -> Reconstruction {
    let mut rec = random_reconstruction(opts).to_layout(ModelLayout::Colmap312);
    let mut rng = SplitMix64(opts.seed ^ 0x51_6d_7a);
    let cams: Vec<u32> = rec.cameras.keys().copied().collect();
    let Some(&ref_cam) = cams.first() else { return rec };
    let mut sensors = BTreeMap::new();
    for &c in &cams[1..] {
        let q = [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)];
        let pose = qvec_to_rigid(q, [rng.range(-0.2, 0.2), rng.range(-0.2, 0.2), rng.range(-0.2, 0.2)])
            .expect("random quaternion");
        sensors.insert(SensorId::camera(c), Some(pose));
    }
    sensors.insert(SensorId { kind: SensorType::Imu, id: 1 }, None);
    let rig = Rig { id: ref_cam, ref_sensor: Some(SensorId::camera(ref_cam)), sensors };
    let ids: Vec<u32> = rec.images.keys().copied().collect();
    let mut frames = BTreeMap::new();
    // `random_reconstruction` gives image k camera k mod n, so each chunk has distinct cameras.
    for chunk in ids.chunks(cams.len()) {
        let head = &rec.images[&chunk[0]];
        if head.camera_id != ref_cam {
            continue;
        }
        let rig_from_world = head.cam_from_world;
        let mut data_ids = BTreeSet::new();
        for id in chunk {
            let im = rec.images.get_mut(id).unwrap();
            if let Some(Some(sensor_from_rig)) = rig.sensors.get(&SensorId::camera(im.camera_id)) {
                im.cam_from_world = super::colmap_compose(sensor_from_rig, &rig_from_world);
            }
            data_ids.insert(DataId { sensor: SensorId::camera(im.camera_id), id: *id as u64 });
        }
        frames.insert(chunk[0], Frame { id: chunk[0], rig_id: rig.id, rig_from_world, data_ids });
    }
    rec.rigs = BTreeMap::from([(rig.id, rig)]);
    rec.frames = frames;
    rec
}
