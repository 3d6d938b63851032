//! Robust similarity (or rigid) fitting between corresponding 3D points: RANSAC over minimal
//! sets of three correspondences with Umeyama, MSAC scoring (truncated squared residuals),
//! local optimisation (Umeyama refits on the inliers whenever a better hypothesis appears) and
//! adaptive stopping. Deterministic: the sampler is a seeded SplitMix64, and small problems
//! enumerate every triple instead of sampling.

use nalgebra::Vector3;

use super::{Sim3, umeyama};

#[derive(Clone, Copy, Debug)]
pub struct RansacOptions {
    /// Inlier threshold on `|dst - T(src)|` (units of `dst`).
    pub max_error: f64,
    /// Stop when the probability of having drawn an all-inlier sample reaches this.
    pub confidence: f64,
    pub min_iterations: usize,
    pub max_iterations: usize,
    /// Estimate the scale (similarity) or keep it at 1 (rigid).
    pub with_scale: bool,
    pub seed: u64,
}

impl Default for RansacOptions {
    fn default() -> Self {
        Self {
            max_error: 0.25,
            confidence: 0.9999,
            min_iterations: 50,
            max_iterations: 5000,
            with_scale: true,
            seed: 0,
        }
    }
}

#[derive(Clone, Debug)]
pub struct RansacResult {
    /// `dst_from_src`.
    pub model: Sim3,
    pub inliers: Vec<bool>,
    pub num_inliers: usize,
    pub iterations: usize,
}

/// A small deterministic generator (SplitMix64).
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }
    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.unit().max(1e-300);
        let u2 = self.unit();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

fn residuals_sq(model: &Sim3, src: &[Vector3<f64>], dst: &[Vector3<f64>], out: &mut [f64]) {
    for ((s, d), o) in src.iter().zip(dst).zip(out.iter_mut()) {
        *o = (model.transform_point(s) - d).norm_squared();
    }
}

fn valid(model: &Sim3) -> bool {
    model.scale.is_finite()
        && model.scale > 0.0
        && model.translation.iter().all(|v| v.is_finite())
        && model.rotation.coords.iter().all(|v| v.is_finite())
}

fn fit(src: &[Vector3<f64>], dst: &[Vector3<f64>], idx: &[usize], with_scale: bool) -> Option<Sim3> {
    let s: Vec<_> = idx.iter().map(|&i| src[i]).collect();
    let d: Vec<_> = idx.iter().map(|&i| dst[i]).collect();
    umeyama(&s, &d, with_scale).filter(valid)
}

struct Scored {
    model: Sim3,
    cost: f64,
    inliers: Vec<usize>,
}

fn score(model: Sim3, src: &[Vector3<f64>], dst: &[Vector3<f64>], t2: f64, buf: &mut [f64]) -> Scored {
    residuals_sq(&model, src, dst, buf);
    let mut cost = 0.0;
    let mut inliers = Vec::new();
    for (i, r) in buf.iter().enumerate() {
        if *r <= t2 {
            cost += r;
            inliers.push(i);
        } else {
            cost += t2;
        }
    }
    Scored { model, cost, inliers }
}

/// Iterated Umeyama refits on the inliers while the MSAC cost improves.
fn local_optimise(
    mut best: Scored,
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    t2: f64,
    with_scale: bool,
    buf: &mut [f64],
) -> Scored {
    for _ in 0..10 {
        if best.inliers.len() < 3 {
            break;
        }
        let Some(m) = fit(src, dst, &best.inliers, with_scale) else { break };
        let s = score(m, src, dst, t2, buf);
        if s.cost < best.cost - 1e-15 * best.cost.abs().max(1.0) || s.inliers.len() > best.inliers.len() {
            let same = s.inliers == best.inliers;
            best = s;
            if same {
                break;
            }
        } else {
            break;
        }
    }
    best
}

fn needed_iterations(inlier_ratio: f64, confidence: f64) -> f64 {
    let w3 = inlier_ratio.powi(3);
    if w3 >= 1.0 - 1e-12 {
        return 0.0;
    }
    if w3 <= 1e-12 {
        return f64::INFINITY;
    }
    (1.0 - confidence).ln() / (1.0 - w3).ln()
}

/// Robustly fits `dst ≈ T(src)`. `None` with fewer than 3 pairs or when no non-degenerate
/// minimal sample exists (e.g. all sources collinear).
pub fn ransac_sim3(src: &[Vector3<f64>], dst: &[Vector3<f64>], opts: &RansacOptions) -> Option<RansacResult> {
    let n = src.len();
    if n < 3 || n != dst.len() || (opts.max_error.is_nan() || opts.max_error <= 0.0) {
        return None;
    }
    let t2 = opts.max_error * opts.max_error;
    let mut buf = vec![0.0; n];
    let mut best: Option<Scored> = None;
    let mut iterations = 0usize;
    let consider = |sample: [usize; 3], best: &mut Option<Scored>, buf: &mut [f64]| {
        if let Some(m) = fit(src, dst, &sample, opts.with_scale) {
            let s = score(m, src, dst, t2, buf);
            if best.as_ref().is_none_or(|b| s.cost < b.cost) {
                *best = Some(local_optimise(s, src, dst, t2, opts.with_scale, buf));
            }
        }
    };
    let triples = (n as u128) * (n as u128 - 1) * (n as u128 - 2) / 6;
    if triples <= opts.max_iterations as u128 {
        for a in 0..n {
            for b in a + 1..n {
                for c in b + 1..n {
                    consider([a, b, c], &mut best, &mut buf);
                    iterations += 1;
                }
            }
        }
    } else {
        let mut rng = SplitMix64::new(opts.seed ^ 0x005E_ED0F_AA11_u64);
        let mut limit = opts.max_iterations as f64;
        while (iterations as f64) < limit.max(opts.min_iterations as f64) && iterations < opts.max_iterations {
            let a = rng.below(n);
            let mut b = rng.below(n - 1);
            if b >= a {
                b += 1;
            }
            let mut c = rng.below(n - 2);
            let (lo, hi) = (a.min(b), a.max(b));
            if c >= lo {
                c += 1;
            }
            if c >= hi {
                c += 1;
            }
            consider([a, b, c], &mut best, &mut buf);
            iterations += 1;
            if let Some(b) = &best {
                limit = needed_iterations(b.inliers.len() as f64 / n as f64, opts.confidence);
            }
        }
    }
    let best = best?;
    let mut inliers = vec![false; n];
    for &i in &best.inliers {
        inliers[i] = true;
    }
    Some(RansacResult { model: best.model, num_inliers: best.inliers.len(), inliers, iterations })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn truth() -> Sim3 {
        Sim3 {
            scale: 0.37,
            rotation: UnitQuaternion::from_euler_angles(1.0, -0.4, 2.2),
            translation: Vector3::new(4.0, -1.0, 0.3),
        }
    }

    fn cloud(n: usize, rng: &mut SplitMix64) -> Vec<Vector3<f64>> {
        (0..n).map(|_| Vector3::new(rng.normal() * 3.0, rng.normal() * 2.0, rng.normal())).collect()
    }

    #[test]
    fn recovers_similarity_with_half_outliers() {
        let mut rng = SplitMix64::new(7);
        let src = cloud(200, &mut rng);
        let t = truth();
        let mut dst: Vec<_> = src.iter().map(|p| t.transform_point(p)).collect();
        for d in dst.iter_mut().step_by(2) {
            *d += Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 5.0;
        }
        let r = ransac_sim3(&src, &dst, &RansacOptions { max_error: 0.05, ..Default::default() }).unwrap();
        assert!((r.model.scale - t.scale).abs() < 1e-9);
        assert!(r.model.rotation.angle_to(&t.rotation) < 1e-9);
        assert!((r.model.translation - t.translation).norm() < 1e-9);
        assert!(r.num_inliers >= 100 && r.num_inliers <= 102, "{}", r.num_inliers);
        assert!((1..200).step_by(2).all(|i| r.inliers[i]));
    }

    #[test]
    fn small_problems_enumerate_and_reject_collinear() {
        let src: Vec<_> = (0..6).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        assert!(ransac_sim3(&src, &src, &RansacOptions::default()).is_none());
        let mut rng = SplitMix64::new(1);
        let src = cloud(5, &mut rng);
        let t = truth();
        let dst: Vec<_> = src.iter().map(|p| t.transform_point(p)).collect();
        let r = ransac_sim3(&src, &dst, &RansacOptions::default()).unwrap();
        assert_eq!(r.iterations, 10);
        assert_eq!(r.num_inliers, 5);
    }
}

// ---- with orientations ---------------------------------------------------------------------

/// Procrustes: the rotation maximising `tr(Rᵀ M)`.
pub fn nearest_rotation(m: &nalgebra::Matrix3<f64>) -> Option<nalgebra::UnitQuaternion<f64>> {
    let svd = m.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut d = nalgebra::Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        // Flip the direction of the smallest singular value.
        let k = (0..3).min_by(|&a, &b| svd.singular_values[a].total_cmp(&svd.singular_values[b])).unwrap_or(2);
        d[(k, k)] = -1.0;
    }
    let r = u * d * v_t;
    r.iter()
        .all(|v| v.is_finite())
        .then(|| nalgebra::UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(r)))
}

/// Least-squares similarity `dst ≈ s·R·src + t` that also agrees with per-point estimates
/// `rots[i]` of `R` (for cameras: `R_i = R_ref,i⁻¹ · R_model,i`). Minimises
/// `Σ |dst_i − s·R·src_i − t|² / σ_p² + Σ θ(R, R_i)² / σ_θ²` (chordal approximation, solved by
/// alternating Procrustes and the closed-form scale). With coincident sources the scale is not
/// determined and `None` is returned; collinear sources are fine (the rotations fix the axis).
pub fn fit_sim3_oriented(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    rots: &[nalgebra::UnitQuaternion<f64>],
    sigma_p: f64,
    sigma_theta_rad: f64,
) -> Option<Sim3> {
    let n = src.len();
    if n < 2 || dst.len() != n || rots.len() != n {
        return None;
    }
    let nf = n as f64;
    let mu_s = src.iter().sum::<Vector3<f64>>() / nf;
    let mu_d = dst.iter().sum::<Vector3<f64>>() / nf;
    let mut c = nalgebra::Matrix3::zeros();
    let mut var_s = 0.0;
    for (s, d) in src.iter().zip(dst) {
        let ds = s - mu_s;
        c += (d - mu_d) * ds.transpose();
        var_s += ds.norm_squared();
    }
    c /= nf;
    var_s /= nf;
    if var_s.is_nan() || var_s <= 1e-18 {
        return None;
    }
    let r_bar: nalgebra::Matrix3<f64> =
        rots.iter().map(|q| q.to_rotation_matrix().into_inner()).sum::<nalgebra::Matrix3<f64>>() / nf;
    let wp = 1.0 / (sigma_p * sigma_p);
    let wr = 1.0 / (2.0 * sigma_theta_rad * sigma_theta_rad);
    let mut rot = nearest_rotation(&r_bar)?;
    for _ in 0..50 {
        let rm = rot.to_rotation_matrix().into_inner();
        let scale = ((rm.transpose() * c).trace() / var_s).max(1e-12);
        let next = nearest_rotation(&(c * (scale * wp) + r_bar * wr))?;
        let done = next.angle_to(&rot) < 1e-13;
        rot = next;
        if done {
            break;
        }
    }
    let rm = rot.to_rotation_matrix().into_inner();
    let scale = (rm.transpose() * c).trace() / var_s;
    let s = Sim3 { scale, rotation: rot, translation: mu_d - scale * (rot * mu_s) };
    valid(&s).then_some(s)
}

/// RANSAC for `dst ≈ T(src)` when each correspondence also carries an estimate `rots[i]` of
/// `T`'s rotation: minimal sets of *two* correspondences (rotation from their mean, scale from
/// their distance), a correspondence counts as an inlier when its position is within
/// `max_error` and its rotation within `max_rotation_rad`, MSAC scoring, and local
/// optimisation with [`fit_sim3_oriented`]. Works where centres are nearly collinear.
pub fn ransac_sim3_oriented(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    rots: &[nalgebra::UnitQuaternion<f64>],
    opts: &RansacOptions,
    max_rotation_rad: f64,
) -> Option<RansacResult> {
    let n = src.len();
    if n < 2 || n != dst.len() || n != rots.len() || (opts.max_error.is_nan() || opts.max_error <= 0.0) {
        return None;
    }
    let t2 = opts.max_error * opts.max_error;
    let (sp, sr) = (opts.max_error / 3.0, max_rotation_rad / 3.0);
    let eval = |m: &Sim3| -> (f64, Vec<usize>) {
        let mut cost = 0.0;
        let mut inl = Vec::new();
        for i in 0..n {
            let r2 = (m.transform_point(&src[i]) - dst[i]).norm_squared();
            if r2 <= t2 && m.rotation.angle_to(&rots[i]) <= max_rotation_rad {
                cost += r2;
                inl.push(i);
            } else {
                cost += t2;
            }
        }
        (cost, inl)
    };
    let lo = |mut best: (Sim3, f64, Vec<usize>)| {
        for _ in 0..10 {
            if best.2.len() < 2 {
                break;
            }
            let ps: Vec<_> = best.2.iter().map(|&i| src[i]).collect();
            let pd: Vec<_> = best.2.iter().map(|&i| dst[i]).collect();
            let pr: Vec<_> = best.2.iter().map(|&i| rots[i]).collect();
            let Some(m) = fit_sim3_oriented(&ps, &pd, &pr, sp, sr) else { break };
            let (cost, inl) = eval(&m);
            if cost < best.1 - 1e-15 * best.1.abs().max(1.0) {
                let same = inl == best.2;
                best = (m, cost, inl);
                if same {
                    break;
                }
            } else {
                break;
            }
        }
        best
    };
    let hypothesis = |a: usize, b: usize| -> Option<Sim3> {
        let ds = src[a] - src[b];
        let dd = dst[a] - dst[b];
        if ds.norm() <= 1e-12 {
            return None;
        }
        let m = rots[a].to_rotation_matrix().into_inner() + rots[b].to_rotation_matrix().into_inner();
        let rot = nearest_rotation(&m)?;
        let scale = dd.norm() / ds.norm();
        let mid_s = (src[a] + src[b]) * 0.5;
        let mid_d = (dst[a] + dst[b]) * 0.5;
        let s = Sim3 { scale, rotation: rot, translation: mid_d - scale * (rot * mid_s) };
        valid(&s).then_some(s)
    };
    let mut best: Option<(Sim3, f64, Vec<usize>)> = None;
    let mut iterations = 0usize;
    let consider = |a: usize, b: usize, best: &mut Option<(Sim3, f64, Vec<usize>)>| {
        if let Some(m) = hypothesis(a, b) {
            let (cost, inl) = eval(&m);
            if best.as_ref().is_none_or(|b| cost < b.1) {
                *best = Some(lo((m, cost, inl)));
            }
        }
    };
    let pairs = n * (n - 1) / 2;
    if pairs <= opts.max_iterations {
        for a in 0..n {
            for b in a + 1..n {
                consider(a, b, &mut best);
                iterations += 1;
            }
        }
    } else {
        let mut rng = SplitMix64::new(opts.seed ^ 0x012E_A7ED_u64);
        let mut limit = opts.max_iterations as f64;
        while (iterations as f64) < limit.max(opts.min_iterations as f64) && iterations < opts.max_iterations {
            let a = rng.below(n);
            let mut b = rng.below(n - 1);
            if b >= a {
                b += 1;
            }
            consider(a, b, &mut best);
            iterations += 1;
            if let Some(b) = &best {
                let w2 = (b.2.len() as f64 / n as f64).powi(2);
                limit = if w2 >= 1.0 - 1e-12 {
                    0.0
                } else if w2 <= 1e-12 {
                    f64::INFINITY
                } else {
                    (1.0 - opts.confidence).ln() / (1.0 - w2).ln()
                };
            }
        }
    }
    let (model, _, inl) = best?;
    let mut inliers = vec![false; n];
    for &i in &inl {
        inliers[i] = true;
    }
    Some(RansacResult { model, num_inliers: inl.len(), inliers, iterations })
}

#[cfg(test)]
mod oriented_tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    #[test]
    fn oriented_fit_is_exact_on_exact_data_even_when_collinear() {
        let t = Sim3 {
            scale: 2.0,
            rotation: UnitQuaternion::from_euler_angles(0.3, 0.2, -1.0),
            translation: Vector3::new(1.0, 2.0, 3.0),
        };
        let src: Vec<_> = (0..10).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        let dst: Vec<_> = src.iter().map(|p| t.transform_point(p)).collect();
        let rots = vec![t.rotation; 10];
        let m = fit_sim3_oriented(&src, &dst, &rots, 0.05, 0.02).unwrap();
        assert!((m.scale - 2.0).abs() < 1e-9 && m.rotation.angle_to(&t.rotation) < 1e-9);
        assert!((m.translation - t.translation).norm() < 1e-9);
        let r = ransac_sim3_oriented(&src, &dst, &rots, &RansacOptions::default(), 0.1).unwrap();
        assert_eq!(r.num_inliers, 10);
        assert!((r.model.scale - 2.0).abs() < 1e-9);
    }
}
