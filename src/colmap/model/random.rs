//! Seeded random reconstructions with consistent tracks, for tests and benchmarks.

use nalgebra::{Quaternion, Vector2, Vector3};

use super::{Camera, Image, Point2D, Point3D, Reconstruction, TrackElement, qvec_to_rigid};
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
