//! Synthetic ground truth for the register / compare tests: an egocentric-like walk (camera
//! centres, head yaw/pitch), cut into segments that become COLMAP "sub-models", each in its own
//! random similarity frame, plus Ego4D-like reference poses (coverage in runs, noise, gross
//! outliers). No COLMAP involved: the geometry is exact, so errors are the estimator's.
#![allow(dead_code)]

use std::collections::BTreeMap;

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use vq3d_colmap::colmap::camera_models::CameraModel;
use vq3d_colmap::colmap::model::{Camera, Image, Point3D, Reconstruction};
use vq3d_colmap::geometry::ransac::SplitMix64;
use vq3d_colmap::geometry::{Rigid3, Sim3};
use vq3d_colmap::poses::{FramePose, PoseTable};

/// Ground-truth `cam_from_world` for `n` frames of a walk around a 6 m × 4 m room (1.3 laps).
pub fn trajectory(n: usize, seed: u64) -> Vec<Rigid3> {
    trajectory_laps(n, seed, 1.3)
}

/// The same walk with `laps` laps (about 16 m each).
pub fn trajectory_laps(n: usize, seed: u64, laps: f64) -> Vec<Rigid3> {
    let mut rng = SplitMix64::new(seed);
    let phase = rng.unit() * 6.0;
    (0..n)
        .map(|i| {
            let t = i as f64 / n as f64 * std::f64::consts::TAU * laps + phase;
            let c = Vector3::new(3.0 * t.cos() + 0.4 * (2.7 * t).sin(), 2.0 * t.sin(), 1.6 + 0.05 * (9.0 * t).sin());
            let fwd_dir = Vector3::new(-3.0 * t.sin(), 2.0 * t.cos(), 0.0).normalize();
            let yaw = 0.5 * (3.1 * t).sin();
            let pitch = -0.2 + 0.15 * (1.7 * t).cos();
            let up = Vector3::z();
            let fwd = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(up), yaw) * fwd_dir;
            let right0 = fwd.cross(&up).normalize();
            let fwd = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(right0), pitch) * fwd;
            let right = fwd.cross(&up).normalize();
            let down = fwd.cross(&right).normalize();
            // world_from_cam columns: camera x (right), y (down), z (forward).
            let r_wc = Matrix3::from_columns(&[right, down, fwd]);
            let q_wc = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r_wc));
            let q_cw = q_wc.inverse();
            Rigid3::new(q_cw, -(q_cw * c))
        })
        .collect()
}

pub fn random_sim3(rng: &mut SplitMix64, scale: f64) -> Sim3 {
    let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal());
    Sim3 {
        scale,
        rotation: UnitQuaternion::from_scaled_axis(axis.normalize() * (rng.unit() * 3.0)),
        translation: Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 10.0,
    }
}

/// Perturbs a pose: centre by an isotropic Gaussian (σ per axis), rotation by a random axis
/// and a Gaussian angle (σ in degrees).
pub fn perturb(p: &Rigid3, rng: &mut SplitMix64, sigma_m: f64, sigma_deg: f64) -> Rigid3 {
    let c = p.center() + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * sigma_m;
    let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
    let q = UnitQuaternion::from_scaled_axis(axis * (rng.normal() * sigma_deg).to_radians()) * p.rotation;
    Rigid3::new(q, -(q * c))
}

/// One sub-model: the frames `range`, moved into `model_from_world`; images named
/// `frame_%06d.jpg`; a few 3D points so that the model is not empty.
pub fn submodel(gt: &[Rigid3], range: std::ops::Range<usize>, model_from_world: &Sim3) -> Reconstruction {
    let mut rec = Reconstruction::default();
    rec.cameras.insert(
        1,
        Camera {
            id: 1,
            model: CameraModel::Pinhole,
            width: 320,
            height: 240,
            params: vec![250.0, 250.0, 160.0, 120.0],
        },
    );
    for (k, f) in range.enumerate() {
        let id = k as u32 + 1;
        rec.images.insert(
            id,
            Image {
                id,
                cam_from_world: model_from_world.transform_cam_from(&gt[f]),
                camera_id: 1,
                name: format!("frame_{f:06}.jpg"),
                points2d: vec![],
            },
        );
    }
    for i in 0..20u64 {
        let w = Vector3::new((i as f64 * 0.7).sin() * 3.0, (i as f64 * 1.1).cos() * 2.0, (i % 3) as f64);
        rec.points3d.insert(
            i + 1,
            Point3D { id: i + 1, xyz: model_from_world.transform_point(&w), rgb: [1, 2, 3], error: 0.5, track: vec![] },
        );
    }
    rec
}

/// Sub-models for consecutive segments of `gt` split at `cuts`, each with its own random
/// similarity (`scales[k]`). Returns the models and each segment's `model_from_world`.
pub fn submodels(
    gt: &[Rigid3],
    cuts: &[usize],
    scales: &[f64],
    seed: u64,
) -> (Vec<(String, Reconstruction)>, Vec<Sim3>) {
    let mut rng = SplitMix64::new(seed);
    let mut bounds = vec![0];
    bounds.extend_from_slice(cuts);
    bounds.push(gt.len());
    let mut models = Vec::new();
    let mut sims = Vec::new();
    for k in 0..bounds.len() - 1 {
        let s = random_sim3(&mut rng, scales[k]);
        models.push((k.to_string(), submodel(gt, bounds[k]..bounds[k + 1], &s)));
        sims.push(s);
    }
    (models, sims)
}

pub struct RefSpec {
    pub coverage: f64,
    pub run_len: (usize, usize),
    pub noise_m: f64,
    pub noise_deg: f64,
    pub outliers: f64,
}

/// Reference poses: posed in runs covering `coverage` of the frames, perturbed, with a
/// fraction of gross outliers (1–4 m off, any orientation). Returns the table and which
/// frames are outliers.
pub fn reference(gt: &[Rigid3], spec: &RefSpec, seed: u64) -> (PoseTable, BTreeMap<usize, bool>) {
    let mut rng = SplitMix64::new(seed);
    let n = gt.len();
    let mut table = PoseTable::with_len(n);
    let mut kinds = BTreeMap::new();
    let target = (spec.coverage * n as f64).round() as usize;
    let mut posed = vec![false; n];
    let mut count = 0;
    let mut guard = 0;
    while count < target && guard < 100_000 {
        guard += 1;
        let len = spec.run_len.0 + rng.below(spec.run_len.1 - spec.run_len.0 + 1);
        let start = rng.below(n);
        for p in posed.iter_mut().take((start + len).min(n)).skip(start) {
            if count < target && !*p {
                *p = true;
                count += 1;
            }
        }
    }
    for f in (0..n).filter(|&f| posed[f]) {
        let outlier = rng.unit() < spec.outliers;
        let p = if outlier {
            let dir = Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
            let c = gt[f].center() + dir * (1.0 + 3.0 * rng.unit());
            let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
            let q = UnitQuaternion::from_scaled_axis(axis * rng.unit() * 3.0) * gt[f].rotation;
            Rigid3::new(q, -(q * c))
        } else {
            perturb(&gt[f], &mut rng, spec.noise_m, spec.noise_deg)
        };
        table.set(f, FramePose { cam_from_world: p, good: true, source: "reference".into() });
        kinds.insert(f, outlier);
    }
    (table, kinds)
}

/// Centre error (m) and rotation error (deg) of `p` against `gt`.
pub fn pose_error(p: &Rigid3, gt: &Rigid3) -> (f64, f64) {
    ((p.center() - gt.center()).norm(), p.rotation.angle_to(&gt.rotation).to_degrees())
}

pub fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}
