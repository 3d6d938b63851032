//! The three ways to estimate one sub-model's `world_from_model`, from its common frames
//! (model images that also have a reference pose).

use nalgebra::{UnitQuaternion, Vector3};

use super::{Method, RegisterOptions};
use crate::geometry::ransac::{RansacOptions, fit_sim3_oriented, ransac_sim3, ransac_sim3_oriented};
use crate::geometry::robust::median;
use crate::geometry::rotavg::karcher_mean;
use crate::geometry::{Rigid3, Sim3, planarity_ratio, umeyama};

/// Below this `sqrt(λ2/λ1)` a set of centres counts as collinear.
pub const COLLINEAR_RATIO: f64 = 1e-3;

/// One common frame.
#[derive(Clone, Debug)]
pub struct Correspondence {
    pub image_id: u32,
    pub name: String,
    pub frame: Option<usize>,
    pub cam_from_model: Rigid3,
    pub ref_center: Vector3<f64>,
    pub ref_cam_from_world: Option<Rigid3>,
}

/// What an estimator found.
#[derive(Clone, Debug)]
pub struct Estimate {
    pub world_from_model: Option<Sim3>,
    /// Why there is no (usable) transform.
    pub failure: Option<String>,
    pub iterations: usize,
}

/// Position error (world units) of one common frame under `s`.
pub fn position_error(s: &Sim3, c: &Correspondence) -> f64 {
    (s.transform_point(&c.cam_from_model.center()) - c.ref_center).norm()
}

/// Rotation error (degrees) of one common frame under `s`; `None` without a reference rotation.
pub fn rotation_error_deg(s: &Sim3, c: &Correspondence) -> Option<f64> {
    let r = c.ref_cam_from_world?;
    let reg: UnitQuaternion<f64> = c.cam_from_model.rotation * s.rotation.inverse();
    Some(r.rotation.angle_to(&reg).to_degrees())
}

/// Inlier test shared by every method: position within `max_error` and (when the reference has
/// rotations) rotation within `max_rotation_error_deg`.
pub fn is_inlier(s: &Sim3, c: &Correspondence, opts: &RegisterOptions) -> bool {
    position_error(s, c) <= opts.max_error && rotation_error_deg(s, c).is_none_or(|e| e <= opts.max_rotation_error_deg)
}

pub fn estimate(corr: &[Correspondence], opts: &RegisterOptions) -> Estimate {
    match opts.method {
        Method::Sim3 => sim3(corr, opts),
        Method::RigidRotavg => rigid_rotavg(corr),
        Method::BestFrame => best_frame(corr),
    }
}

fn fail(msg: String, iterations: usize) -> Estimate {
    Estimate { world_from_model: None, failure: Some(msg), iterations }
}

fn sim3(corr: &[Correspondence], opts: &RegisterOptions) -> Estimate {
    let src: Vec<_> = corr.iter().map(|c| c.cam_from_model.center()).collect();
    let dst: Vec<_> = corr.iter().map(|c| c.ref_center).collect();
    // world_from_model rotation implied by each common frame: R_ref⁻¹ · R_model.
    let rots: Option<Vec<UnitQuaternion<f64>>> =
        corr.iter().map(|c| c.ref_cam_from_world.map(|r| r.rotation.inverse() * c.cam_from_model.rotation)).collect();
    let ro = RansacOptions { max_error: opts.max_error, seed: opts.seed, with_scale: true, ..Default::default() };
    let max_rot = opts.max_rotation_error_deg.to_radians();
    let r = match &rots {
        Some(rots) => ransac_sim3_oriented(&src, &dst, rots, &ro, max_rot),
        None => {
            // Centres only: three non-collinear centres are needed.
            let ratio = planarity_ratio(&src).min(planarity_ratio(&dst));
            if ratio < COLLINEAR_RATIO {
                return fail(
                    format!(
                        "degenerate geometry: the {} common camera centres are collinear (spread ratio {ratio:.1e}) and the reference has no rotations",
                        corr.len()
                    ),
                    0,
                );
            }
            ransac_sim3(&src, &dst, &ro)
        }
    };
    let Some(r) = r else {
        return fail("degenerate geometry: the common camera centres coincide or are collinear".into(), 0);
    };
    let mut s = r.model;
    // Local refinement with the rotation check: refit on the frames that agree in position and
    // rotation (weights from their residuals) until the set stops changing.
    let mut current: Vec<bool> = r.inliers.clone();
    for _ in 0..20 {
        let ok: Vec<bool> = corr.iter().map(|c| is_inlier(&s, c, opts)).collect();
        let idx: Vec<usize> = (0..corr.len()).filter(|&i| ok[i]).collect();
        if idx.len() < 3 {
            break;
        }
        let ps: Vec<_> = idx.iter().map(|&i| src[i]).collect();
        let pd: Vec<_> = idx.iter().map(|&i| dst[i]).collect();
        let refit = match &rots {
            Some(rots) => {
                let pr: Vec<_> = idx.iter().map(|&i| rots[i]).collect();
                let pe: Vec<f64> = idx.iter().map(|&i| position_error(&s, &corr[i])).collect();
                let re: Vec<f64> = idx.iter().map(|&i| s.rotation.angle_to(&rots[i])).collect();
                let sp = rms(&pe).max(1e-6);
                let sr = rms(&re).max(1e-5);
                fit_sim3_oriented(&ps, &pd, &pr, sp, sr)
            }
            None => {
                if planarity_ratio(&ps) < COLLINEAR_RATIO {
                    return fail(
                        format!("degenerate geometry: the {} inlier camera centres are collinear", idx.len()),
                        r.iterations,
                    );
                }
                umeyama(&ps, &pd, true)
            }
        };
        let Some(refit) = refit else { break };
        s = refit;
        if ok == current {
            break;
        }
        current = ok;
    }
    if rots.is_none() {
        // Centres only: the least-squares fit minimises the squared errors, so one badly placed
        // inlier pulls every other centre; polish to the sum of distances instead.
        let idx: Vec<usize> = (0..corr.len()).filter(|&i| is_inlier(&s, &corr[i], opts)).collect();
        let ps: Vec<_> = idx.iter().map(|&i| src[i]).collect();
        let pd: Vec<_> = idx.iter().map(|&i| dst[i]).collect();
        s = l1_polish(&ps, &pd, s);
    }
    Estimate { world_from_model: Some(s), failure: None, iterations: r.iterations }
}

/// The similarity that minimises the *sum* of centre distances `Σ |dst − T(src)|` (so their
/// mean), by iteratively reweighted least squares from `start` (weighted Umeyama with weights
/// `1 / residual`: each step is a majorise–minimise step, so the sum never increases; a step
/// that would increase it is not taken). Never worse than `start` in that sum.
pub fn l1_polish(src: &[Vector3<f64>], dst: &[Vector3<f64>], start: Sim3) -> Sim3 {
    let cost = |s: &Sim3| -> f64 { src.iter().zip(dst).map(|(a, b)| (s.transform_point(a) - b).norm()).sum() };
    let mut best = start;
    let mut best_cost = cost(&best);
    if src.len() < 3 || !best_cost.is_finite() {
        return best;
    }
    for _ in 0..100 {
        let res: Vec<f64> = src.iter().zip(dst).map(|(a, b)| (best.transform_point(a) - b).norm()).collect();
        // Floor the residuals so that an exactly fitted centre does not take all the weight.
        let floor = (best_cost / src.len() as f64 * 1e-6).max(1e-15);
        let w: Vec<f64> = res.iter().map(|r| 1.0 / r.max(floor)).collect();
        let Some(next) = weighted_umeyama(src, dst, &w) else { break };
        let c = cost(&next);
        if c.is_nan() || c >= best_cost {
            break;
        }
        let gain = best_cost - c;
        best = next;
        best_cost = c;
        if gain <= 1e-12 * best_cost {
            break;
        }
    }
    best
}

/// The weighted Umeyama fit lives with the unweighted one in `geometry`.
pub use crate::geometry::umeyama_weighted as weighted_umeyama;

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

/// `T_i = P_colmap_i⁻¹ · P_ref_i` (model_from_world) per common frame.
fn per_frame_transforms(corr: &[Correspondence]) -> Option<Vec<Rigid3>> {
    corr.iter().map(|c| c.ref_cam_from_world.map(|r| c.cam_from_model.inverse().compose(&r))).collect()
}

fn rigid_to_world_from_model(model_from_world: &Rigid3) -> Sim3 {
    let w = model_from_world.inverse();
    Sim3 { scale: 1.0, rotation: w.rotation, translation: w.translation }
}

fn rigid_rotavg(corr: &[Correspondence]) -> Estimate {
    let Some(ts) = per_frame_transforms(corr) else {
        return fail("rigid-rotavg needs reference rotations".into(), 0);
    };
    let rots: Vec<_> = ts.iter().map(|t| t.rotation).collect();
    let Some(mean) = karcher_mean(&rots, 1e-10, 100) else {
        return fail("rotation average failed (non-finite rotations)".into(), 0);
    };
    let comp = |k: usize| median(&ts.iter().map(|t| t.translation[k]).collect::<Vec<_>>()).unwrap_or(f64::NAN);
    let t = Vector3::new(comp(0), comp(1), comp(2));
    let s = rigid_to_world_from_model(&Rigid3::new(mean.rotation, t));
    Estimate { world_from_model: Some(s), failure: None, iterations: mean.iterations }
}

fn best_frame(corr: &[Correspondence]) -> Estimate {
    let Some(ts) = per_frame_transforms(corr) else {
        return fail("best-frame needs reference rotations".into(), 0);
    };
    let mut best: Option<(f64, Sim3)> = None;
    for t in &ts {
        let s = rigid_to_world_from_model(t);
        let total: f64 = corr.iter().map(|c| position_error(&s, c)).sum();
        if total.is_finite() && best.as_ref().is_none_or(|(b, _)| total < *b) {
            best = Some((total, s));
        }
    }
    match best {
        Some((_, s)) => Estimate { world_from_model: Some(s), failure: None, iterations: ts.len() },
        None => fail("no finite hypothesis".into(), ts.len()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sim(scale: f64) -> Sim3 {
        Sim3 {
            scale,
            rotation: UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1),
            translation: Vector3::new(1.0, -2.0, 0.5),
        }
    }

    fn cloud() -> Vec<Vector3<f64>> {
        (0..12).map(|i| Vector3::new((i % 4) as f64, (i / 4) as f64 * 0.7, ((i * 7) % 5) as f64 * 0.3)).collect()
    }

    #[test]
    fn weighted_umeyama_recovers_an_exact_similarity_and_ignores_zero_weights() {
        let t = sim(2.5);
        let src = cloud();
        let mut dst: Vec<_> = src.iter().map(|p| t.transform_point(p)).collect();
        dst[3] += Vector3::new(5.0, 0.0, 0.0);
        let mut w = vec![1.0; src.len()];
        w[3] = 0.0;
        let s = weighted_umeyama(&src, &dst, &w).unwrap();
        assert!((s.scale - 2.5).abs() < 1e-9, "{}", s.scale);
        assert!(s.rotation.angle_to(&t.rotation) < 1e-9);
        assert!((s.translation - t.translation).norm() < 1e-9);
        assert!(weighted_umeyama(&src, &dst, &vec![0.0; src.len()]).is_none());
    }

    #[test]
    fn l1_polish_lowers_the_mean_error_of_a_fit_pulled_by_one_bad_centre() {
        let t = sim(0.5);
        let src = cloud();
        let mut dst: Vec<_> = src.iter().map(|p| t.transform_point(p)).collect();
        // Small noise everywhere, one centre off by far more.
        for (i, d) in dst.iter_mut().enumerate() {
            *d +=
                Vector3::new(((i * 3) % 5) as f64 - 2.0, ((i * 5) % 7) as f64 - 3.0, ((i * 2) % 3) as f64 - 1.0) * 1e-3;
        }
        dst[5] += Vector3::new(0.05, -0.03, 0.02);
        let mean = |s: &Sim3| src.iter().zip(&dst).map(|(a, b)| (s.transform_point(a) - b).norm()).sum::<f64>() / 12.0;
        let ls = umeyama(&src, &dst, true).unwrap();
        let l1 = l1_polish(&src, &dst, ls);
        assert!(mean(&l1) < 0.8 * mean(&ls), "L1 {} vs least squares {}", mean(&l1), mean(&ls));
        // The bad centre keeps (most of) its own error instead of spreading it.
        assert!((l1.transform_point(&src[5]) - dst[5]).norm() > 0.05);
    }
}
