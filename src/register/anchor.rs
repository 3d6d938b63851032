//! Sub-models anchored on one common frame and its depth map (`register --depth DIR`).
//!
//! A similarity from camera centres needs three common frames that are not on one line, and
//! an egocentric clip often has sub-models that share only one or two frames with the
//! baseline, or a few frames of one short straight walk. One common frame with a reference
//! rotation fixes rotation and translation (`world_from_model = world_from_cam_ref ·
//! scale(s) · cam_from_model`); what it cannot give is the scale, and the frame's metric depth
//! map can: `s` is the median over the image's observations of 3D points of the depth map's
//! value at the keypoint over the point's depth in the model's camera.
//!
//! Every common frame with enough such observations is a hypothesis, the most observations
//! first; the first whose transform puts more than half of the common frames (itself
//! included) within `--max-error` and `--max-rotation-error` wins: one frame alone, both of
//! two, two of three. A hypothesis whose ratios spread too widely (the depth map
//! disagrees with the model's structure) is not used. Sub-models that the similarity
//! registered are never touched.

use serde::Serialize;

use super::RegisterOptions;
use super::estimate::{self, Correspondence};
use crate::colmap::model::Reconstruction;
use crate::geometry::Sim3;
use crate::geometry::robust::median_in_place as median;
use crate::vq3d::depth::{DepthError, DepthStore};

/// The fewest observations with a depth whose ratio may set a sub-model's scale.
pub const MIN_ANCHOR_POINTS: usize = 20;
/// The largest median `|ln(ratio / scale)|` of an anchor's observations (about 15%).
pub const MAX_LOG_SPREAD: f64 = 0.15;

/// How a sub-model was anchored (`registration.json`'s `submodels[].depth_anchor`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DepthAnchor {
    /// The common frame whose reference pose and depth map place the sub-model.
    pub image: String,
    pub frame: Option<usize>,
    /// Observations whose depth ratio gave the scale.
    pub points: usize,
    pub scale: f64,
    /// Median `|ln(ratio / scale)|` over those observations.
    pub log_spread: f64,
}

/// The scale `metres / model unit` of `c`'s image from its depth map, with the number of
/// observations and their spread; `None` without a map or with too few observations.
fn depth_scale(
    rec: &Reconstruction,
    c: &Correspondence,
    depth: &mut DepthStore,
) -> Result<Option<(f64, usize, f64)>, DepthError> {
    let (Some(frame), Some(im)) = (c.frame, rec.images.get(&c.image_id)) else { return Ok(None) };
    let Some(cam) = rec.cameras.get(&im.camera_id) else { return Ok(None) };
    let Some(map) = depth.get(frame, cam.width as usize, cam.height as usize)? else { return Ok(None) };
    let mut ratios: Vec<f64> = im
        .points2d
        .iter()
        .filter_map(|p| {
            let x = rec.points3d.get(&p.point3d()?)?.xyz;
            let z = im.cam_from_world.transform_point(&x).z;
            let (u, v) = (p.xy.x.floor(), p.xy.y.floor());
            if z <= 0.0 || u < 0.0 || v < 0.0 || u >= map.width as f64 || v >= map.height as f64 {
                return None;
            }
            let d = map.at(u as usize, v as usize) as f64;
            (d.is_finite() && d > 0.0).then(|| d / z)
        })
        .collect();
    if ratios.len() < MIN_ANCHOR_POINTS {
        return Ok(None);
    }
    let n = ratios.len();
    let Some(scale) = median(&mut ratios) else { return Ok(None) };
    let mut spread: Vec<f64> = ratios.iter().map(|r| (r / scale).ln().abs()).collect();
    Ok(Some((scale, n, median(&mut spread).unwrap_or(f64::INFINITY))))
}

/// The similarity anchored on one common frame: its reference pose, `scale` metres per model
/// unit. `None` without a reference rotation.
pub fn anchored(c: &Correspondence, scale: f64) -> Option<Sim3> {
    let world_from_cam = c.ref_cam_from_world?.inverse();
    let rigid = |r: crate::geometry::Rigid3| Sim3 { scale: 1.0, rotation: r.rotation, translation: r.translation };
    let scaled = Sim3 { scale, ..Sim3::identity() };
    Some(rigid(world_from_cam).compose(&scaled).compose(&rigid(c.cam_from_model)))
}

/// The depth-anchored transform of the anchor with most observations that more than half of
/// the sub-model's common frames agree with, or `Ok(None)`.
pub fn anchor(
    rec: &Reconstruction,
    corr: &[Correspondence],
    depth: &mut DepthStore,
    opts: &RegisterOptions,
) -> Result<Option<(Sim3, DepthAnchor)>, DepthError> {
    let mut candidates = Vec::new();
    for c in corr.iter().filter(|c| c.ref_cam_from_world.is_some()) {
        match depth_scale(rec, c, depth)? {
            Some((scale, points, log_spread)) if log_spread <= MAX_LOG_SPREAD => {
                candidates.push((c, DepthAnchor { image: c.name.clone(), frame: c.frame, points, scale, log_spread }));
            }
            _ => {}
        }
    }
    candidates.sort_by_key(|a| std::cmp::Reverse(a.1.points));
    Ok(candidates.into_iter().find_map(|(c, a)| {
        let s = anchored(c, a.scale)?;
        let agree = corr.iter().filter(|o| estimate::is_inlier(&s, o, opts)).count();
        (2 * agree > corr.len()).then_some((s, a))
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Rigid3;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn one_frame_and_the_true_scale_give_the_true_transform() {
        // A model 0.25× the world's size, rotated and shifted.
        let truth = Sim3 {
            scale: 4.0,
            rotation: UnitQuaternion::from_scaled_axis(Vector3::new(0.1, 0.7, -0.2)),
            translation: Vector3::new(1.0, -2.0, 0.5),
        };
        let r = UnitQuaternion::from_scaled_axis(Vector3::new(-0.3, 0.2, 0.4));
        let cam_from_model = Rigid3::new(r, Vector3::new(0.1, 0.2, -0.3));
        // The camera's world pose: its model pose moved by the similarity.
        let ref_pose = truth.transform_cam_from(&cam_from_model);
        let c = Correspondence {
            image_id: 1,
            name: "frame_0.jpg".into(),
            frame: Some(0),
            cam_from_model,
            ref_center: ref_pose.center(),
            ref_cam_from_world: Some(ref_pose),
        };
        let s = anchored(&c, 4.0).unwrap();
        let x = Vector3::new(0.3, -1.2, 2.0);
        assert!((s.transform_point(&x) - truth.transform_point(&x)).norm() < 1e-9, "{s:?} vs {truth:?}");
        assert!(estimate::position_error(&s, &c) < 1e-9);
        assert!(estimate::rotation_error_deg(&s, &c).unwrap() < 1e-6);
    }
}
