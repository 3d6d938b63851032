//! A simulated Matterport-matching baseline (Ego4D's VQ3D camera poses): only a fraction of
//! the frames posed, in clustered runs spread over the parts between breaks, each pose with
//! Gaussian noise, and some gross outliers of which some still pass the quality mask (as real
//! ones do).

use nalgebra::{Unit, UnitQuaternion, Vector3};

use super::rng::Rng;
use crate::geometry::Rigid3;
use crate::poses::{FramePose, PoseTable};

pub struct BaselineOptions {
    pub coverage: f64,
    pub noise_m: f64,
    pub noise_deg: f64,
    pub outliers: f64,
}

fn random_axis(rng: &mut Rng) -> Unit<Vector3<f64>> {
    loop {
        let v = Vector3::new(rng.normal(), rng.normal(), rng.normal());
        if v.norm() > 1e-6 {
            return Unit::new_normalize(v);
        }
    }
}

/// Perturbs a cam_from_world pose: camera centre moved by `dt` metres, orientation turned by
/// `angle` radians about a random axis.
fn perturb(pose: &Rigid3, dt: Vector3<f64>, angle: f64, rng: &mut Rng) -> Rigid3 {
    let rot = UnitQuaternion::from_axis_angle(&random_axis(rng), angle) * pose.rotation;
    let c = pose.center() + dt;
    Rigid3::new(rot, -(rot * c))
}

/// The baseline's poses for `truth` (all frames of the clip); `eligible[f]` is false for
/// frames a matcher could never pose (the bare close-ups of breaks).
pub fn simulate(seed: u64, truth: &[Rigid3], eligible: &[bool], o: &BaselineOptions) -> PoseTable {
    let mut rng = Rng::stream(seed, "baseline");
    let n = truth.len();
    let target = (o.coverage * n as f64).round() as usize;
    // The coverage is shared among the clip's parts between breaks in proportion to their
    // length, so that every part has some posed frames (a scan-matching baseline poses frames
    // wherever the view matches the scan, not only in one room); within a part, runs of 2–10
    // frames at random places.
    let mut parts: Vec<(usize, usize)> = Vec::new();
    for (f, &ok) in eligible.iter().enumerate().take(n) {
        if ok {
            match parts.last_mut() {
                Some((_, e)) if *e == f => *e = f + 1,
                _ => parts.push((f, f + 1)),
            }
        }
    }
    let num_eligible: usize = parts.iter().map(|(s, e)| e - s).sum();
    let mut posed = vec![false; n];
    let mut assigned = 0;
    for (k, &(s, e)) in parts.iter().enumerate() {
        let quota = if k + 1 == parts.len() {
            target.saturating_sub(assigned)
        } else {
            ((target * (e - s)) as f64 / num_eligible.max(1) as f64).round() as usize
        }
        .min(e - s);
        assigned += quota;
        let mut count = 0;
        let mut guard = 0;
        while count < quota && guard < 100 * (e - s) + 100 {
            guard += 1;
            let len = 2 + rng.below(9);
            let start = s + rng.below(e - s);
            for p in &mut posed[start..(start + len).min(e)] {
                if count >= quota {
                    break;
                }
                if !*p {
                    *p = true;
                    count += 1;
                }
            }
        }
    }
    let mut table = PoseTable::with_len(n);
    for f in 0..n {
        if !posed[f] {
            continue;
        }
        let (pose, good) = if rng.chance(o.outliers) {
            let dir = random_axis(&mut rng).into_inner();
            let dt = dir * rng.range(0.5, 2.0);
            let angle = rng.range(10.0, 60.0).to_radians();
            (perturb(&truth[f], dt, angle, &mut rng), rng.chance(0.5))
        } else {
            let dt = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * o.noise_m;
            let angle = o.noise_deg.to_radians() * rng.normal();
            (perturb(&truth[f], dt, angle, &mut rng), true)
        };
        table.frames[f] = Some(FramePose { cam_from_world: pose, good, source: "baseline".into() });
    }
    table
}
