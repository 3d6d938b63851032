//! The synthetic camera: PINHOLE or RADIAL_FISHEYE intrinsics scaled to the frame size, with
//! COLMAP's projection and unprojection (pixel centres at +0.5).

use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::colmap::camera_models::CameraModel;
use crate::colmap::model::Camera;

/// The camera models the generator renders.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum SynthCameraModel {
    #[value(name = "PINHOLE", alias = "pinhole")]
    Pinhole,
    #[value(name = "RADIAL_FISHEYE", alias = "radial_fisheye", alias = "fisheye")]
    RadialFisheye,
}

impl SynthCameraModel {
    pub fn colmap(self) -> CameraModel {
        match self {
            SynthCameraModel::Pinhole => CameraModel::Pinhole,
            SynthCameraModel::RadialFisheye => CameraModel::RadialFisheye,
        }
    }
}

/// Intrinsics in COLMAP's parameter order (PINHOLE: fx fy cx cy; RADIAL_FISHEYE: f cx cy k1 k2).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Intrinsics {
    pub model: SynthCameraModel,
    pub width: usize,
    pub height: usize,
    pub params: Vec<f64>,
    #[serde(skip)]
    camera: Camera,
}

impl Intrinsics {
    /// Ego4D-like intrinsics for a frame size: PINHOLE with a horizontal field of view of
    /// about 80°; RADIAL_FISHEYE with the focal length relative to the width and the k1/k2 of
    /// Ego4D's 1440×1080 scans (f ≈ 0.5·W, k1 ≈ 0.06, k2 ≈ 0.002).
    pub fn for_size(model: SynthCameraModel, width: usize, height: usize) -> Intrinsics {
        let (w, h) = (width as f64, height as f64);
        let params = match model {
            SynthCameraModel::Pinhole => vec![0.6 * w, 0.6 * w, w / 2.0, h / 2.0],
            SynthCameraModel::RadialFisheye => vec![0.4955 * w, w / 2.0, h / 2.0, 0.0591923, 0.00218839],
        };
        let camera =
            Camera { id: 1, model: model.colmap(), width: width as u64, height: height as u64, params: params.clone() };
        Intrinsics { model, width, height, params, camera }
    }

    pub fn focal(&self) -> f64 {
        self.params[0]
    }

    /// The COLMAP camera (id 1) of these intrinsics.
    pub fn colmap_camera(&self) -> Camera {
        Camera {
            id: 1,
            model: self.model.colmap(),
            width: self.width as u64,
            height: self.height as u64,
            params: self.params.clone(),
        }
    }

    /// Pixel of a point in camera coordinates (None behind the camera), with the shared
    /// COLMAP camera model code.
    pub fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        if p.z <= 1e-12 {
            return None;
        }
        self.camera.project(p)
    }

    /// Ray (x, y, 1) in camera coordinates through a pixel, with the shared COLMAP camera
    /// model code.
    pub fn unproject(&self, uv: &Vector2<f64>) -> Option<Vector3<f64>> {
        self.camera.unproject(uv)
    }

    /// Closed-form projection (used to cross-check the shared camera code).
    pub fn analytic_project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        if p.z <= 1e-12 {
            return None;
        }
        let (x, y) = (p.x / p.z, p.y / p.z);
        match self.model {
            SynthCameraModel::Pinhole => {
                let [fx, fy, cx, cy] = [self.params[0], self.params[1], self.params[2], self.params[3]];
                Some(Vector2::new(fx * x + cx, fy * y + cy))
            }
            SynthCameraModel::RadialFisheye => {
                let [f, cx, cy, k1, k2] =
                    [self.params[0], self.params[1], self.params[2], self.params[3], self.params[4]];
                let r = (x * x + y * y).sqrt();
                let (dx, dy) = if r > 1e-12 {
                    let th = r.atan();
                    let th2 = th * th;
                    let thd = th * (1.0 + k1 * th2 + k2 * th2 * th2);
                    (x * thd / r, y * thd / r)
                } else {
                    (x, y)
                };
                Some(Vector2::new(f * dx + cx, f * dy + cy))
            }
        }
    }

    /// Closed-form unprojection (Newton on the angle).
    pub fn analytic_unproject(&self, uv: &Vector2<f64>) -> Option<Vector3<f64>> {
        match self.model {
            SynthCameraModel::Pinhole => {
                let [fx, fy, cx, cy] = [self.params[0], self.params[1], self.params[2], self.params[3]];
                Some(Vector3::new((uv.x - cx) / fx, (uv.y - cy) / fy, 1.0))
            }
            SynthCameraModel::RadialFisheye => {
                let [f, cx, cy, k1, k2] =
                    [self.params[0], self.params[1], self.params[2], self.params[3], self.params[4]];
                let (dx, dy) = ((uv.x - cx) / f, (uv.y - cy) / f);
                let thd = (dx * dx + dy * dy).sqrt();
                if thd < 1e-12 {
                    return Some(Vector3::new(dx, dy, 1.0));
                }
                // Newton on th·(1 + k1 th² + k2 th⁴) = thd.
                let mut th = thd;
                for _ in 0..50 {
                    let th2 = th * th;
                    let g = th * (1.0 + k1 * th2 + k2 * th2 * th2) - thd;
                    let dg = 1.0 + 3.0 * k1 * th2 + 5.0 * k2 * th2 * th2;
                    let step = g / dg;
                    th -= step;
                    if step.abs() < 1e-15 {
                        break;
                    }
                }
                if !(0.0..std::f64::consts::FRAC_PI_2 - 1e-6).contains(&th) {
                    return None;
                }
                let r = th.tan();
                Some(Vector3::new(dx * r / thd, dy * r / thd, 1.0))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unproject_inverts_project() {
        for model in [SynthCameraModel::Pinhole, SynthCameraModel::RadialFisheye] {
            let cam = Intrinsics::for_size(model, 320, 240);
            for (u, v) in [(0.0, 0.0), (160.0, 120.0), (319.5, 10.25), (3.0, 239.0)] {
                let uv = Vector2::new(u, v);
                let ray = cam.unproject(&uv).unwrap();
                let back = cam.project(&ray).unwrap();
                assert!((back - uv).norm() < 1e-9, "{model:?} {uv:?} -> {back:?}");
                let ray2 = cam.analytic_unproject(&uv).unwrap();
                assert!((ray2 - ray).norm() < 1e-9, "{model:?} {uv:?}: {ray2:?} vs {ray:?}");
                let back2 = cam.analytic_project(&ray).unwrap();
                assert!((back2 - uv).norm() < 1e-9);
            }
        }
    }
}
