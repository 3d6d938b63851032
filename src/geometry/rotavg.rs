//! Rotation averaging on SO(3): the Karcher (geodesic L2) mean, iterated in the tangent space
//! as the method's published code does (start at the first rotation, step by the mean of the
//! logarithms until the step is below a tolerance).

use nalgebra::{UnitQuaternion, Vector3};

/// Result of [`karcher_mean`].
#[derive(Clone, Copy, Debug)]
pub struct KarcherMean {
    pub rotation: UnitQuaternion<f64>,
    /// Norm of the last tangent step (radians).
    pub last_step: f64,
    pub iterations: usize,
}

/// Karcher mean of `rotations`; `None` when empty or not finite.
pub fn karcher_mean(rotations: &[UnitQuaternion<f64>], tolerance: f64, max_iter: usize) -> Option<KarcherMean> {
    let first = *rotations.first()?;
    if rotations.iter().any(|q| !q.coords.iter().all(|v| v.is_finite())) {
        return None;
    }
    let mut mean = first;
    let mut last_step = f64::INFINITY;
    let mut iterations = 0;
    while iterations < max_iter {
        let step: Vector3<f64> =
            rotations.iter().map(|q| (mean.inverse() * q).scaled_axis()).sum::<Vector3<f64>>() / rotations.len() as f64;
        last_step = step.norm();
        if last_step < tolerance {
            break;
        }
        mean *= UnitQuaternion::from_scaled_axis(step);
        iterations += 1;
    }
    Some(KarcherMean { rotation: mean, last_step, iterations })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_of_symmetric_perturbations_is_the_centre() {
        let centre = UnitQuaternion::from_euler_angles(0.4, -0.3, 2.0);
        let mut qs = Vec::new();
        for axis in [Vector3::x(), Vector3::y(), Vector3::z()] {
            for s in [-0.2, 0.2] {
                qs.push(centre * UnitQuaternion::from_scaled_axis(axis * s));
            }
        }
        let m = karcher_mean(&qs, 1e-12, 100).unwrap();
        assert!(m.rotation.angle_to(&centre) < 1e-9, "{}", m.rotation.angle_to(&centre));
        assert!(m.last_step < 1e-12);
    }

    #[test]
    fn single_rotation() {
        let q = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        assert!(karcher_mean(&[q], 1e-12, 10).unwrap().rotation.angle_to(&q) < 1e-12);
        assert!(karcher_mean(&[], 1e-12, 10).is_none());
    }
}
