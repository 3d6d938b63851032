//! Rigid and similarity transforms on nalgebra, named `a_from_b` (maps points in frame b into
//! frame a), plus closed-form Umeyama alignment. Robust estimators built on these live in
//! `geometry::ransac` and friends.

use nalgebra::{Matrix3, Matrix3x4, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

pub mod ransac;
pub mod robust;
pub mod rotavg;

/// A rigid transform `x_a = R · x_b + t`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rigid3 {
    pub rotation: UnitQuaternion<f64>,
    pub translation: Vector3<f64>,
}

impl Rigid3 {
    pub fn identity() -> Self {
        Self { rotation: UnitQuaternion::identity(), translation: Vector3::zeros() }
    }

    pub fn new(rotation: UnitQuaternion<f64>, translation: Vector3<f64>) -> Self {
        Self { rotation, translation }
    }

    /// From a 3×4 `[R | t]` matrix; the rotation part is re-orthonormalised.
    pub fn from_matrix3x4(m: &Matrix3x4<f64>) -> Self {
        let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let rot = Rotation3::from_matrix(&r);
        Self { rotation: UnitQuaternion::from_rotation_matrix(&rot), translation: m.column(3).into_owned() }
    }

    pub fn to_matrix3x4(&self) -> Matrix3x4<f64> {
        let mut m = Matrix3x4::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(self.rotation.to_rotation_matrix().matrix());
        m.set_column(3, &self.translation);
        m
    }

    pub fn transform_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }

    pub fn inverse(&self) -> Self {
        let rinv = self.rotation.inverse();
        Self { rotation: rinv, translation: -(rinv * self.translation) }
    }

    /// `self ∘ other`: first `other`, then `self` (a_from_c = a_from_b ∘ b_from_c).
    pub fn compose(&self, other: &Rigid3) -> Self {
        Self {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }

    /// For a `cam_from_world` transform: the camera centre in world coordinates.
    pub fn center(&self) -> Vector3<f64> {
        -(self.rotation.inverse() * self.translation)
    }
}

/// A similarity `x_a = s · R · x_b + t`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sim3 {
    pub scale: f64,
    pub rotation: UnitQuaternion<f64>,
    pub translation: Vector3<f64>,
}

impl Sim3 {
    pub fn identity() -> Self {
        Self { scale: 1.0, rotation: UnitQuaternion::identity(), translation: Vector3::zeros() }
    }

    pub fn transform_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.scale * (self.rotation * p) + self.translation
    }

    pub fn inverse(&self) -> Self {
        let rinv = self.rotation.inverse();
        Self { scale: 1.0 / self.scale, rotation: rinv, translation: -(rinv * self.translation) / self.scale }
    }

    /// `self ∘ other`.
    pub fn compose(&self, other: &Sim3) -> Self {
        Self {
            scale: self.scale * other.scale,
            rotation: self.rotation * other.rotation,
            translation: self.scale * (self.rotation * other.translation) + self.translation,
        }
    }

    /// Moves a `cam_from_model` pose into the target frame: with `self = world_from_model`,
    /// returns `cam_from_world` (the camera keeps its orientation; metric scale is applied to
    /// the translation).
    pub fn transform_cam_from(&self, cam_from_model: &Rigid3) -> Rigid3 {
        let rotation = cam_from_model.rotation * self.rotation.inverse();
        let center = self.transform_point(&cam_from_model.center());
        Rigid3 { rotation, translation: -(rotation * center) }
    }

    /// 4×4 row-major matrix.
    pub fn to_matrix4(&self) -> nalgebra::Matrix4<f64> {
        let mut m = nalgebra::Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&(self.rotation.to_rotation_matrix().matrix() * self.scale));
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }
}

/// Closed-form least-squares similarity (Umeyama 1991) with `dst ≈ s·R·src + t`.
/// With `with_scale = false` the scale is fixed at 1 (a rigid fit).
/// Returns `None` with fewer than 3 pairs or degenerate (collinear / coincident) sources.
pub fn umeyama(src: &[Vector3<f64>], dst: &[Vector3<f64>], with_scale: bool) -> Option<Sim3> {
    let n = src.len();
    if n < 3 || n != dst.len() {
        return None;
    }
    let nf = n as f64;
    let mu_s = src.iter().sum::<Vector3<f64>>() / nf;
    let mu_d = dst.iter().sum::<Vector3<f64>>() / nf;
    let mut cov = Matrix3::zeros();
    let mut var_s = 0.0;
    for (s, d) in src.iter().zip(dst) {
        let ds = s - mu_s;
        cov += (d - mu_d) * ds.transpose();
        var_s += ds.norm_squared();
    }
    cov /= nf;
    var_s /= nf;
    similarity_from_moments(&mu_s, &mu_d, &cov, var_s, with_scale)
}

/// Closed-form weighted least-squares similarity `dst ≈ s·R·src + t` minimising
/// `Σ w_i |dst_i − T(src_i)|²` (Umeyama with weighted means and covariance). `None` for fewer
/// than 3 pairs, negative or NaN weights, non-positive total weight, degenerate (collinear)
/// sources or a non-finite result.
pub fn umeyama_weighted(src: &[Vector3<f64>], dst: &[Vector3<f64>], w: &[f64]) -> Option<Sim3> {
    if src.len() < 3 || src.len() != dst.len() || src.len() != w.len() {
        return None;
    }
    let wsum: f64 = w.iter().sum();
    if !(wsum > 0.0 && wsum.is_finite()) || w.iter().any(|x| x.is_nan() || *x < 0.0) {
        return None;
    }
    let mu_s = src.iter().zip(w).map(|(p, wi)| p * *wi).sum::<Vector3<f64>>() / wsum;
    let mu_d = dst.iter().zip(w).map(|(p, wi)| p * *wi).sum::<Vector3<f64>>() / wsum;
    let mut cov = Matrix3::zeros();
    let mut var_s = 0.0;
    for ((s, d), wi) in src.iter().zip(dst).zip(w) {
        let ds = s - mu_s;
        cov += (d - mu_d) * ds.transpose() * *wi;
        var_s += wi * ds.norm_squared();
    }
    cov /= wsum;
    var_s /= wsum;
    let s = similarity_from_moments(&mu_s, &mu_d, &cov, var_s, true)?;
    (s.scale.is_finite() && s.scale > 0.0 && s.translation.iter().all(|v| v.is_finite())).then_some(s)
}

/// The similarity from the means, the cross-covariance `Σ (d − μd)(s − μs)ᵀ / n` and the source
/// variance (the shared second half of [`umeyama`] and [`umeyama_weighted`]).
fn similarity_from_moments(
    mu_s: &Vector3<f64>,
    mu_d: &Vector3<f64>,
    cov: &Matrix3<f64>,
    var_s: f64,
    with_scale: bool,
) -> Option<Sim3> {
    if var_s.is_nan() || var_s <= 1e-18 {
        return None;
    }
    let svd = cov.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut sv = svd.singular_values;
    // Collinear sources: the second singular value vanishes and the rotation about the line
    // is not determined.
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| sv[b].partial_cmp(&sv[a]).unwrap_or(std::cmp::Ordering::Equal));
    if sv[order[1]] <= 1e-9 * sv[order[0]].max(1e-300) {
        return None;
    }
    let mut s_mat = Matrix3::identity();
    if (u.determinant() * v_t.determinant()) < 0.0 {
        // Flip the smallest singular direction to get a proper rotation.
        let k = order[2];
        s_mat[(k, k)] = -1.0;
        sv[k] = -sv[k];
    }
    let r = u * s_mat * v_t;
    let scale = if with_scale { sv.sum() / var_s } else { 1.0 };
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let translation = mu_d - scale * (rotation * mu_s);
    Some(Sim3 { scale, rotation, translation })
}

/// How far from a line a point set is: `sqrt(λ2 / λ1)` of its scatter matrix (0 for collinear
/// or coincident points, 1 for an isotropic spread in at least two directions). `0` with fewer
/// than 2 points.
pub fn planarity_ratio(points: &[Vector3<f64>]) -> f64 {
    if points.len() < 2 {
        return 0.0;
    }
    let mu = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
    let mut c = Matrix3::zeros();
    for p in points {
        let d = p - mu;
        c += d * d.transpose();
    }
    let mut ev: Vec<f64> = c.symmetric_eigenvalues().iter().copied().collect();
    ev.sort_by(|a, b| b.total_cmp(a));
    if (ev[0].is_nan() || ev[0] <= 0.0) || !ev[0].is_finite() {
        return 0.0;
    }
    (ev[1].max(0.0) / ev[0]).sqrt()
}

/// Angle of a rotation in degrees.
pub fn rotation_angle_deg(q: &UnitQuaternion<f64>) -> f64 {
    q.angle().to_degrees()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn umeyama_recovers_known_similarity() {
        let truth = Sim3 {
            scale: 2.5,
            rotation: UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1),
            translation: Vector3::new(1.0, -2.0, 0.5),
        };
        let src: Vec<_> = (0..10)
            .map(|i| {
                let f = i as f64;
                Vector3::new(f.sin() * 3.0, (f * 0.7).cos(), f * 0.1 + (f * 1.3).sin())
            })
            .collect();
        let dst: Vec<_> = src.iter().map(|p| truth.transform_point(p)).collect();
        let est = umeyama(&src, &dst, true).unwrap();
        assert!((est.scale - truth.scale).abs() < 1e-9);
        assert!(est.rotation.angle_to(&truth.rotation) < 1e-9);
        assert!((est.translation - truth.translation).norm() < 1e-9);
    }

    #[test]
    fn umeyama_rejects_collinear() {
        let src: Vec<_> = (0..5).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        assert!(umeyama(&src, &src, true).is_none());
    }

    #[test]
    fn sim3_moves_camera_pose() {
        let cam = Rigid3::new(UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3), Vector3::new(1.0, 2.0, 3.0));
        let s = Sim3 {
            scale: 3.0,
            rotation: UnitQuaternion::from_euler_angles(-0.4, 0.0, 0.9),
            translation: Vector3::new(5.0, 0.0, -1.0),
        };
        let moved = s.transform_cam_from(&cam);
        // A model point seen by the camera must project along the same ray after the move.
        let p = Vector3::new(0.3, -0.7, 4.0);
        let a = cam.transform_point(&p);
        let b = moved.transform_point(&s.transform_point(&p));
        assert!((b - a * 3.0).norm() < 1e-9);
        assert!((moved.center() - s.transform_point(&cam.center())).norm() < 1e-9);
    }
}
