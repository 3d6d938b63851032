//! COLMAP's camera models: ids, names, parameter counts, and projection / unprojection.
//! Projection follows COLMAP: `(u, v) = f·distort(x/z, y/z) + c`, pixel centres at +0.5.

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::colmap::model::Camera;

/// Every camera model COLMAP knows, with its numeric id as stored in `cameras.bin`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum CameraModel {
    SimplePinhole,
    Pinhole,
    SimpleRadial,
    Radial,
    Opencv,
    OpencvFisheye,
    FullOpencv,
    Fov,
    SimpleRadialFisheye,
    RadialFisheye,
    ThinPrismFisheye,
    RadTanThinPrismFisheye,
}

impl CameraModel {
    pub const ALL: [CameraModel; 12] = [
        CameraModel::SimplePinhole,
        CameraModel::Pinhole,
        CameraModel::SimpleRadial,
        CameraModel::Radial,
        CameraModel::Opencv,
        CameraModel::OpencvFisheye,
        CameraModel::FullOpencv,
        CameraModel::Fov,
        CameraModel::SimpleRadialFisheye,
        CameraModel::RadialFisheye,
        CameraModel::ThinPrismFisheye,
        CameraModel::RadTanThinPrismFisheye,
    ];

    pub fn id(self) -> i32 {
        Self::ALL.iter().position(|m| *m == self).unwrap() as i32
    }

    pub fn from_id(id: i32) -> Option<Self> {
        usize::try_from(id).ok().and_then(|i| Self::ALL.get(i).copied())
    }

    pub fn name(self) -> &'static str {
        match self {
            CameraModel::SimplePinhole => "SIMPLE_PINHOLE",
            CameraModel::Pinhole => "PINHOLE",
            CameraModel::SimpleRadial => "SIMPLE_RADIAL",
            CameraModel::Radial => "RADIAL",
            CameraModel::Opencv => "OPENCV",
            CameraModel::OpencvFisheye => "OPENCV_FISHEYE",
            CameraModel::FullOpencv => "FULL_OPENCV",
            CameraModel::Fov => "FOV",
            CameraModel::SimpleRadialFisheye => "SIMPLE_RADIAL_FISHEYE",
            CameraModel::RadialFisheye => "RADIAL_FISHEYE",
            CameraModel::ThinPrismFisheye => "THIN_PRISM_FISHEYE",
            CameraModel::RadTanThinPrismFisheye => "RAD_TAN_THIN_PRISM_FISHEYE",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|m| m.name().eq_ignore_ascii_case(name))
    }

    pub fn num_params(self) -> usize {
        match self {
            CameraModel::SimplePinhole => 3,
            CameraModel::Pinhole => 4,
            CameraModel::SimpleRadial => 4,
            CameraModel::Radial => 5,
            CameraModel::Opencv => 8,
            CameraModel::OpencvFisheye => 8,
            CameraModel::FullOpencv => 12,
            CameraModel::Fov => 5,
            CameraModel::SimpleRadialFisheye => 4,
            CameraModel::RadialFisheye => 5,
            CameraModel::ThinPrismFisheye => 12,
            CameraModel::RadTanThinPrismFisheye => 16,
        }
    }
}

impl std::fmt::Display for CameraModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl CameraModel {
    /// Indices of the focal length parameter(s) in `params` (one for `SIMPLE_*`/`*RADIAL*` models
    /// with a single focal length, two for the `fx, fy` models).
    pub fn focal_idxs(self) -> &'static [usize] {
        match self {
            CameraModel::SimplePinhole
            | CameraModel::SimpleRadial
            | CameraModel::Radial
            | CameraModel::SimpleRadialFisheye
            | CameraModel::RadialFisheye => &[0],
            _ => &[0, 1],
        }
    }

    /// Indices of `cx, cy` in `params`.
    pub fn principal_point_idxs(self) -> [usize; 2] {
        match self.focal_idxs().len() {
            1 => [1, 2],
            _ => [2, 3],
        }
    }

    /// The parameter names in COLMAP's order (`fx, fy, cx, cy, k1, …`).
    pub fn params_info(self) -> &'static str {
        match self {
            CameraModel::SimplePinhole => "f, cx, cy",
            CameraModel::Pinhole => "fx, fy, cx, cy",
            CameraModel::SimpleRadial => "f, cx, cy, k",
            CameraModel::Radial => "f, cx, cy, k1, k2",
            CameraModel::Opencv => "fx, fy, cx, cy, k1, k2, p1, p2",
            CameraModel::OpencvFisheye => "fx, fy, cx, cy, k1, k2, k3, k4",
            CameraModel::FullOpencv => "fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6",
            CameraModel::Fov => "fx, fy, cx, cy, omega",
            CameraModel::SimpleRadialFisheye => "f, cx, cy, k",
            CameraModel::RadialFisheye => "f, cx, cy, k1, k2",
            CameraModel::ThinPrismFisheye => "fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, sx1, sy1",
            CameraModel::RadTanThinPrismFisheye => "fx, fy, cx, cy, k0, k1, k2, k3, k4, k5, p0, p1, s0, s1, s2, s3",
        }
    }

    /// Whether [`Camera::project`] / [`Camera::unproject`] are implemented for this model
    /// (all but `RAD_TAN_THIN_PRISM_FISHEYE`, which COLMAP 3.8 does not know either).
    pub fn supports_projection(self) -> bool {
        self != CameraModel::RadTanThinPrismFisheye
    }

    /// True for the models whose distortion is a function of the angle to the optical axis.
    pub fn is_fisheye(self) -> bool {
        matches!(
            self,
            CameraModel::OpencvFisheye
                | CameraModel::Fov
                | CameraModel::SimpleRadialFisheye
                | CameraModel::RadialFisheye
                | CameraModel::ThinPrismFisheye
                | CameraModel::RadTanThinPrismFisheye
        )
    }
}

/// The distortion offset `(du, dv)` that COLMAP adds to normalized coordinates `(u, v)` for the
/// models that are inverted iteratively (`extra` = the parameters after focal and principal point).
fn distortion(model: CameraModel, extra: &[f64], u: f64, v: f64) -> (f64, f64) {
    // Angle-based radial term shared by the fisheye models: thetad(theta)·(u, v)/r − (u, v).
    let fisheye = |poly: &dyn Fn(f64) -> f64| {
        let r = (u * u + v * v).sqrt();
        if r > f64::EPSILON {
            let theta = r.atan();
            let thetad = theta * poly(theta * theta);
            (u * thetad / r - u, v * thetad / r - v)
        } else {
            (0.0, 0.0)
        }
    };
    match model {
        CameraModel::SimplePinhole | CameraModel::Pinhole => (0.0, 0.0),
        CameraModel::SimpleRadial => {
            let radial = extra[0] * (u * u + v * v);
            (u * radial, v * radial)
        }
        CameraModel::Radial => {
            let r2 = u * u + v * v;
            let radial = extra[0] * r2 + extra[1] * r2 * r2;
            (u * radial, v * radial)
        }
        CameraModel::Opencv => {
            let (k1, k2, p1, p2) = (extra[0], extra[1], extra[2], extra[3]);
            let (u2, uv, v2) = (u * u, u * v, v * v);
            let r2 = u2 + v2;
            let radial = k1 * r2 + k2 * r2 * r2;
            (u * radial + 2.0 * p1 * uv + p2 * (r2 + 2.0 * u2), v * radial + 2.0 * p2 * uv + p1 * (r2 + 2.0 * v2))
        }
        CameraModel::FullOpencv => {
            let (k1, k2, p1, p2, k3, k4, k5, k6) =
                (extra[0], extra[1], extra[2], extra[3], extra[4], extra[5], extra[6], extra[7]);
            let (u2, uv, v2) = (u * u, u * v, v * v);
            let r2 = u2 + v2;
            let r4 = r2 * r2;
            let r6 = r4 * r2;
            let radial = (1.0 + k1 * r2 + k2 * r4 + k3 * r6) / (1.0 + k4 * r2 + k5 * r4 + k6 * r6);
            (
                u * radial + 2.0 * p1 * uv + p2 * (r2 + 2.0 * u2) - u,
                v * radial + 2.0 * p2 * uv + p1 * (r2 + 2.0 * v2) - v,
            )
        }
        CameraModel::OpencvFisheye => {
            let (k1, k2, k3, k4) = (extra[0], extra[1], extra[2], extra[3]);
            fisheye(&|t2| 1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
        }
        CameraModel::SimpleRadialFisheye => {
            let k = extra[0];
            fisheye(&|t2| 1.0 + k * t2)
        }
        CameraModel::RadialFisheye => {
            let (k1, k2) = (extra[0], extra[1]);
            fisheye(&|t2| 1.0 + k1 * t2 + k2 * t2 * t2)
        }
        CameraModel::ThinPrismFisheye => {
            // Applied to the angle-scaled coordinates (see `project`).
            let (k1, k2, p1, p2, k3, k4, sx1, sy1) =
                (extra[0], extra[1], extra[2], extra[3], extra[4], extra[5], extra[6], extra[7]);
            let (u2, uv, v2) = (u * u, u * v, v * v);
            let r2 = u2 + v2;
            let r4 = r2 * r2;
            let r6 = r4 * r2;
            let r8 = r6 * r2;
            let radial = k1 * r2 + k2 * r4 + k3 * r6 + k4 * r8;
            (
                u * radial + 2.0 * p1 * uv + p2 * (r2 + 2.0 * u2) + sx1 * r2,
                v * radial + 2.0 * p2 * uv + p1 * (r2 + 2.0 * v2) + sy1 * r2,
            )
        }
        CameraModel::Fov | CameraModel::RadTanThinPrismFisheye => (0.0, 0.0),
    }
}

/// Inverts `x ↦ x + distortion(x)` by Newton's method with a central-difference Jacobian, as
/// COLMAP's `IterativeUndistortion` does, but iterated to full double precision. Returns `None`
/// when it does not converge (outside the invertible part of the model).
fn iterative_undistortion(model: CameraModel, extra: &[f64], x0: Vector2<f64>) -> Option<Vector2<f64>> {
    const MAX_ITERATIONS: usize = 100;
    const REL_STEP: f64 = 1e-6;
    let mut x = x0;
    let mut converged = false;
    for _ in 0..MAX_ITERATIONS {
        let s0 = (REL_STEP * x.x).abs().max(f64::EPSILON);
        let s1 = (REL_STEP * x.y).abs().max(f64::EPSILON);
        let d = distortion(model, extra, x.x, x.y);
        let d0b = distortion(model, extra, x.x - s0, x.y);
        let d0f = distortion(model, extra, x.x + s0, x.y);
        let d1b = distortion(model, extra, x.x, x.y - s1);
        let d1f = distortion(model, extra, x.x, x.y + s1);
        let j = Matrix2::new(
            1.0 + (d0f.0 - d0b.0) / (2.0 * s0),
            (d1f.0 - d1b.0) / (2.0 * s1),
            (d0f.1 - d0b.1) / (2.0 * s0),
            1.0 + (d1f.1 - d1b.1) / (2.0 * s1),
        );
        let residual = Vector2::new(x.x + d.0 - x0.x, x.y + d.1 - x0.y);
        let step = j.try_inverse()? * residual;
        x -= step;
        if !(x.x.is_finite() && x.y.is_finite()) {
            return None;
        }
        if step.norm() <= 1e-15 * x.norm().max(1.0) {
            converged = true;
            break;
        }
    }
    let d = distortion(model, extra, x.x, x.y);
    let residual = ((x.x + d.0 - x0.x).powi(2) + (x.y + d.1 - x0.y).powi(2)).sqrt();
    (converged || residual <= 1e-13 * x0.norm().max(1.0)).then_some(x)
}

/// COLMAP's FOV model: distort (`inverse = false`) or undistort normalized coordinates; closed form.
fn fov_map(omega: f64, u: f64, v: f64, inverse: bool) -> (f64, f64) {
    const EPS: f64 = 1e-4;
    let radius2 = u * u + v * v;
    let omega2 = omega * omega;
    let factor = if omega2 < EPS {
        (omega2 * radius2) / 3.0 - omega2 / 12.0 + 1.0
    } else if radius2 < EPS {
        let tan_half = (omega / 2.0).tan();
        if inverse {
            (omega * (omega * omega * radius2 + 3.0)) / (6.0 * tan_half)
        } else {
            (-2.0 * tan_half * (4.0 * radius2 * tan_half * tan_half - 3.0)) / (3.0 * omega)
        }
    } else {
        let radius = radius2.sqrt();
        if inverse {
            (radius * omega).tan() / (radius * 2.0 * (omega / 2.0).tan())
        } else {
            (radius * 2.0 * (omega / 2.0).tan()).atan() / (radius * omega)
        }
    };
    (u * factor, v * factor)
}

impl Camera {
    /// Focal length(s) `(fx, fy)`; equal for single-focal models.
    pub fn focal(&self) -> Vector2<f64> {
        let idx = self.model.focal_idxs();
        let fx = self.params.get(idx[0]).copied().unwrap_or(f64::NAN);
        let fy = self.params.get(*idx.last().unwrap()).copied().unwrap_or(f64::NAN);
        Vector2::new(fx, fy)
    }

    /// Principal point `(cx, cy)` in COLMAP's pixel convention.
    pub fn principal_point(&self) -> Vector2<f64> {
        let [i, j] = self.model.principal_point_idxs();
        Vector2::new(self.params.get(i).copied().unwrap_or(f64::NAN), self.params.get(j).copied().unwrap_or(f64::NAN))
    }

    /// The parameters after focal length and principal point (distortion coefficients).
    pub fn extra_params(&self) -> &[f64] {
        let start = self.model.principal_point_idxs()[1] + 1;
        self.params.get(start..).unwrap_or(&[])
    }

    /// The pinhole part `K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]` (distortion not included).
    pub fn calibration_matrix(&self) -> Matrix3<f64> {
        let f = self.focal();
        let c = self.principal_point();
        Matrix3::new(f.x, 0.0, c.x, 0.0, f.y, c.y, 0.0, 0.0, 1.0)
    }

    /// Whether `params` has the length the model needs.
    pub fn params_valid(&self) -> bool {
        self.params.len() == self.model.num_params()
    }

    /// Projects a point in camera coordinates to pixels (COLMAP's `ImgFromCam`). `None` for points
    /// at or behind the camera plane (`z <= 0`), a wrong parameter count, a model without
    /// projection, or a non-finite result.
    pub fn project(&self, p_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
        if !self.params_valid() || !self.model.supports_projection() || p_cam.z.is_nan() || p_cam.z <= 0.0 {
            return None;
        }
        let u = p_cam.x / p_cam.z;
        let v = p_cam.y / p_cam.z;
        let f = self.focal();
        let c = self.principal_point();
        let extra = self.extra_params();
        let (xd, yd) = match self.model {
            CameraModel::Fov => fov_map(extra[0], u, v, false),
            CameraModel::ThinPrismFisheye => {
                let r = (u * u + v * v).sqrt();
                let (uu, vv) = if r > f64::EPSILON {
                    let theta = r.atan();
                    (theta * u / r, theta * v / r)
                } else {
                    (u, v)
                };
                let (du, dv) = distortion(self.model, extra, uu, vv);
                (uu + du, vv + dv)
            }
            m => {
                let (du, dv) = distortion(m, extra, u, v);
                (u + du, v + dv)
            }
        };
        let px = Vector2::new(f.x * xd + c.x, f.y * yd + c.y);
        (px.x.is_finite() && px.y.is_finite()).then_some(px)
    }

    /// The viewing ray of pixel `uv`, scaled to `z = 1` (COLMAP's `CamFromImg`). `None` when the
    /// distortion cannot be inverted there, or as for [`Camera::project`].
    pub fn unproject(&self, uv: &Vector2<f64>) -> Option<Vector3<f64>> {
        if !self.params_valid() || !self.model.supports_projection() {
            return None;
        }
        let f = self.focal();
        let c = self.principal_point();
        let x0 = Vector2::new((uv.x - c.x) / f.x, (uv.y - c.y) / f.y);
        if !(x0.x.is_finite() && x0.y.is_finite()) {
            return None;
        }
        let extra = self.extra_params();
        let x = match self.model {
            CameraModel::SimplePinhole | CameraModel::Pinhole => x0,
            CameraModel::Fov => {
                let (u, v) = fov_map(extra[0], x0.x, x0.y, true);
                Vector2::new(u, v)
            }
            CameraModel::ThinPrismFisheye => {
                let mut x = iterative_undistortion(self.model, extra, x0)?;
                let theta = x.norm();
                if theta >= std::f64::consts::FRAC_PI_2 {
                    return None;
                }
                let theta_cos_theta = theta * theta.cos();
                if theta_cos_theta > f64::EPSILON {
                    x *= theta.sin() / theta_cos_theta;
                }
                x
            }
            m => iterative_undistortion(m, extra, x0)?,
        };
        let ray = Vector3::new(x.x, x.y, 1.0);
        (ray.x.is_finite() && ray.y.is_finite()).then_some(ray)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam(model: CameraModel, params: &[f64]) -> Camera {
        Camera { id: 1, model, width: 640, height: 480, params: params.to_vec() }
    }

    /// Realistic parameters per model (fisheye values like Ego4D's RADIAL_FISHEYE intrinsics).
    fn cameras() -> Vec<Camera> {
        vec![
            cam(CameraModel::SimplePinhole, &[500.0, 320.0, 240.0]),
            cam(CameraModel::Pinhole, &[500.0, 510.0, 321.0, 239.0]),
            cam(CameraModel::SimpleRadial, &[500.0, 320.0, 240.0, -0.1]),
            cam(CameraModel::Radial, &[500.0, 320.0, 240.0, -0.1, 0.02]),
            cam(CameraModel::Opencv, &[500.0, 505.0, 320.0, 240.0, -0.1, 0.02, 0.001, -0.002]),
            cam(CameraModel::OpencvFisheye, &[300.0, 305.0, 320.0, 240.0, 0.05, 0.01, -0.002, 0.0005]),
            cam(
                CameraModel::FullOpencv,
                &[500.0, 505.0, 320.0, 240.0, -0.1, 0.02, 0.001, -0.002, 0.001, 0.01, 0.001, 0.0001],
            ),
            cam(CameraModel::Fov, &[300.0, 305.0, 320.0, 240.0, 0.9]),
            cam(CameraModel::SimpleRadialFisheye, &[300.0, 320.0, 240.0, 0.1]),
            cam(CameraModel::RadialFisheye, &[356.757, 320.0, 240.0, 0.0591923, 0.00218839]),
            cam(
                CameraModel::ThinPrismFisheye,
                &[300.0, 305.0, 320.0, 240.0, 0.05, 0.01, 0.001, -0.001, -0.002, 0.0005, 0.001, -0.001],
            ),
        ]
    }

    #[test]
    fn ids_and_names_round_trip() {
        for m in CameraModel::ALL {
            assert_eq!(CameraModel::from_id(m.id()), Some(m));
            assert_eq!(CameraModel::from_name(m.name()), Some(m));
            assert_eq!(m.params_info().split(", ").count(), m.num_params(), "{m}");
        }
        assert_eq!(CameraModel::RadialFisheye.id(), 9);
        assert_eq!(CameraModel::from_id(12), None);
        assert_eq!(CameraModel::from_id(-1), None);
    }

    #[test]
    fn unproject_then_project_is_identity_over_the_image() {
        for c in cameras() {
            let mut worst: f64 = 0.0;
            for i in 0..=32 {
                for j in 0..=24 {
                    let px = Vector2::new(c.width as f64 * i as f64 / 32.0, c.height as f64 * j as f64 / 24.0);
                    let ray = c.unproject(&px).unwrap_or_else(|| panic!("{}: unproject {px:?}", c.model));
                    assert_eq!(ray.z, 1.0);
                    // Scale the ray: projection must not depend on depth.
                    let back = c.project(&(ray * 3.7)).unwrap_or_else(|| panic!("{}: project", c.model));
                    worst = worst.max((back - px).norm());
                }
            }
            assert!(worst < 1e-9, "{}: worst round-trip error {worst:e} px", c.model);
        }
    }

    #[test]
    fn project_then_unproject_recovers_the_ray() {
        for c in cameras() {
            for k in 0..200 {
                let a = k as f64 * 0.37;
                let p = Vector3::new(0.4 * a.sin(), 0.3 * (1.3 * a).cos(), 1.0 + 0.01 * k as f64);
                let px = c.project(&p).unwrap();
                let ray = c.unproject(&px).unwrap();
                let expect = p / p.z;
                assert!((ray - expect).norm() < 1e-10, "{}: {ray:?} vs {expect:?}", c.model);
            }
        }
    }

    #[test]
    fn known_values_follow_colmap_formulas() {
        // RADIAL_FISHEYE: r = |(u, v)|, theta = atan r, thetad = theta (1 + k1 θ² + k2 θ⁴).
        let c = cam(CameraModel::RadialFisheye, &[100.0, 50.0, 40.0, 0.1, 0.01]);
        let (u, v) = (0.3_f64, -0.4_f64);
        let theta = 0.5_f64.atan();
        let thetad = theta * (1.0 + 0.1 * theta.powi(2) + 0.01 * theta.powi(4));
        let px = c.project(&Vector3::new(u, v, 1.0)).unwrap();
        assert!((px.x - (100.0 * u * thetad / 0.5 + 50.0)).abs() < 1e-12);
        assert!((px.y - (100.0 * v * thetad / 0.5 + 40.0)).abs() < 1e-12);
        // SIMPLE_RADIAL: f (1 + k r²) u + c.
        let c = cam(CameraModel::SimpleRadial, &[100.0, 50.0, 40.0, 0.2]);
        let px = c.project(&Vector3::new(0.6, 0.8, 2.0)).unwrap();
        assert!((px.x - (100.0 * 0.3 * (1.0 + 0.2 * 0.25) + 50.0)).abs() < 1e-12);
        // Principal point maps to the optical axis.
        for c in cameras() {
            let ray = c.unproject(&c.principal_point()).unwrap();
            assert!(ray.x.abs() < 1e-15 && ray.y.abs() < 1e-15, "{}", c.model);
        }
    }

    #[test]
    fn accessors_and_invalid_inputs() {
        let c = cam(CameraModel::Pinhole, &[500.0, 510.0, 321.0, 239.0]);
        assert_eq!(c.calibration_matrix(), Matrix3::new(500.0, 0.0, 321.0, 0.0, 510.0, 239.0, 0.0, 0.0, 1.0));
        let c = cam(CameraModel::RadialFisheye, &[356.0, 320.0, 240.0, 0.1, 0.2]);
        assert_eq!(c.focal(), Vector2::new(356.0, 356.0));
        assert_eq!(c.principal_point(), Vector2::new(320.0, 240.0));
        assert_eq!(c.extra_params(), &[0.1, 0.2]);
        assert_eq!(c.project(&Vector3::new(0.0, 0.0, -1.0)), None);
        assert_eq!(c.project(&Vector3::new(0.0, 0.0, 0.0)), None);
        assert_eq!(c.project(&Vector3::new(f64::NAN, 0.0, 1.0)), None);
        let short = cam(CameraModel::Opencv, &[1.0, 2.0]);
        assert_eq!(short.project(&Vector3::new(0.0, 0.0, 1.0)), None);
        assert_eq!(short.unproject(&Vector2::new(0.0, 0.0)), None);
        assert!(short.focal().x == 1.0 && short.principal_point().x.is_nan());
    }
}
