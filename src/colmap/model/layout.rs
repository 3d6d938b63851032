//! COLMAP ≥ 3.12's rigs and frames beside the images: the checks its readers and writers make
//! (every image in exactly one frame, under its own camera; every frame's rig and every rig's
//! cameras present), image poses derived from frames, conversion between the two layouts
//! (the 3.8 → 3.12 direction exactly as COLMAP converts a legacy model on reading: one rig per
//! camera, one frame per image, ids kept), and moving a model by a similarity with its frames.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use super::{DataId, Frame, Image, ModelError, ModelLayout, Reconstruction, Rig, SensorId, SensorType};
use crate::geometry::{Rigid3, Sim3};

/// How close an image's stored pose must be to the one its frame and rig give for the stored
/// bits to be kept (COLMAP writes the product itself; its rounding need not equal ours).
const POSE_TOLERANCE: f64 = 1e-9;

fn close(a: &Rigid3, b: &Rigid3) -> bool {
    let (qa, qb) = (a.rotation.coords, b.rotation.coords);
    let dq = (qa - qb).amax().min((qa + qb).amax());
    let scale = 1.0 + a.translation.amax().max(b.translation.amax());
    dq <= POSE_TOLERANCE && (a.translation - b.translation).amax() <= POSE_TOLERANCE * scale
}

/// `c_from_b ∘ b_from_a` computed as COLMAP's `Rigid3d operator*` computes it with Eigen
/// (x86-64: the SSE2 quaternion product, `normalized()`, `_transformVector`), operation for
/// operation, so that a pose derived here has the bits COLMAP writes.
pub fn colmap_compose(c_from_b: &Rigid3, b_from_a: &Rigid3) -> Rigid3 {
    let a = c_from_b.rotation.quaternion();
    let b = b_from_a.rotation.quaternion();
    let (ax, ay, az, aw) = (a.i, a.j, a.k, a.w);
    let (bx, by, bz, bw) = (b.i, b.j, b.k, b.w);
    // Eigen's `quat_product` for double on SSE2, in its order of operations.
    let x = (aw * bx + ay * bz) - (az * by - ax * bw);
    let y = (aw * by + ay * bw) + (az * bx - ax * bz);
    let z = (aw * bz - ay * bx) + (az * bw + ax * by);
    let w = (aw * bw - ay * by) - (az * bz + ax * bx);
    // `normalized()`: the packet sum (x² + z²) + (y² + w²), then one division per coefficient.
    let q = match super::normalize_qvec([w, x, y, z]) {
        Some([w, x, y, z]) => nalgebra::Quaternion::new(w, x, y, z),
        None => nalgebra::Quaternion::new(w, x, y, z),
    };
    // `q * v` = v + w·uv + vec × uv with uv = 2 (vec × v), for the unnormalized product's
    // left factor `c_from_b.rotation`.
    let v = b_from_a.translation;
    let cross =
        |p: [f64; 3], q: [f64; 3]| [p[1] * q[2] - p[2] * q[1], p[2] * q[0] - p[0] * q[2], p[0] * q[1] - p[1] * q[0]];
    let vec = [ax, ay, az];
    let mut uv = cross(vec, [v.x, v.y, v.z]);
    for u in &mut uv {
        *u += *u;
    }
    let c2 = cross(vec, uv);
    let t = c_from_b.translation;
    let rotated = [0, 1, 2].map(|i| (v[i] + aw * uv[i]) + c2[i]);
    Rigid3 {
        rotation: nalgebra::UnitQuaternion::new_unchecked(q),
        translation: nalgebra::Vector3::new(t.x + rotated[0], t.y + rotated[1], t.z + rotated[2]),
    }
}

/// The pose COLMAP ≥ 3.12 gives `im`: its frame's `rig_from_world`, preceded by the camera's
/// `sensor_from_rig` unless the camera is the rig's reference sensor. `None` when the frame,
/// the rig or a needed `sensor_from_rig` is missing.
fn pose_from_frame(rig: &Rig, frame: &Frame, camera_id: u32) -> Option<Rigid3> {
    let sensor = SensorId::camera(camera_id);
    if rig.ref_sensor == Some(sensor) {
        return Some(frame.rig_from_world);
    }
    let sensor_from_rig = rig.sensors.get(&sensor)?.as_ref()?;
    Some(colmap_compose(sensor_from_rig, &frame.rig_from_world))
}

/// Image id → frame id, for frames that list the image as a camera's data. `Err` names an
/// image listed by two frames.
fn image_frames(frames: &BTreeMap<u32, Frame>) -> Result<BTreeMap<u32, u32>, (u32, u32, u32)> {
    let mut of = BTreeMap::new();
    for f in frames.values() {
        for image_id in f.image_ids() {
            if let Some(other) = of.insert(image_id, f.id) {
                return Err((image_id, other, f.id));
            }
        }
    }
    Ok(of)
}

/// The consistency COLMAP ≥ 3.12 requires, as messages naming the file and record. Used by the
/// reader (paths of the files read) and the writer.
fn check(rec: &Reconstruction, rigs_path: &Path, frames_path: &Path, images_path: &Path) -> Result<(), ModelError> {
    let invalid = |path: &Path, record: String, message: String| ModelError::Invalid {
        path: path.to_path_buf(),
        location: "after reading".into(),
        record,
        message,
    };
    for rig in rec.rigs.values() {
        for s in rig.ref_sensor.iter().chain(rig.sensors.keys()) {
            if s.kind == SensorType::Camera && !rec.cameras.contains_key(&s.id) {
                return Err(invalid(
                    rigs_path,
                    format!("rig id {}", rig.id),
                    format!("sensor CAMERA {} is not in the cameras file", s.id),
                ));
            }
        }
    }
    for f in rec.frames.values() {
        let record = || format!("frame id {}", f.id);
        let Some(rig) = rec.rigs.get(&f.rig_id) else {
            return Err(invalid(frames_path, record(), format!("rig id {} is not in the rigs file", f.rig_id)));
        };
        for d in &f.data_ids {
            match d.sensor.kind {
                SensorType::Camera => {
                    if !rig.has_sensor(&d.sensor) {
                        return Err(invalid(
                            frames_path,
                            record(),
                            format!("data of CAMERA {}, which is not a sensor of rig {}", d.sensor.id, rig.id),
                        ));
                    }
                    let Some(im) = u32::try_from(d.id).ok().and_then(|id| rec.images.get(&id)) else {
                        return Err(invalid(
                            frames_path,
                            record(),
                            format!("image id {} is not in the images file", d.id),
                        ));
                    };
                    if im.camera_id != d.sensor.id {
                        return Err(invalid(
                            frames_path,
                            record(),
                            format!(
                                "lists image {} ({}) as data of CAMERA {}, but the image's camera is {}",
                                im.id, im.name, d.sensor.id, im.camera_id
                            ),
                        ));
                    }
                }
                SensorType::Imu => {}
                SensorType::Invalid => {
                    return Err(invalid(frames_path, record(), "data of an INVALID sensor".into()));
                }
            }
        }
    }
    let of = image_frames(&rec.frames).map_err(|(image, a, b)| {
        invalid(frames_path, format!("frame id {b}"), format!("image {image} is already in frame {a}"))
    })?;
    if let Some(im) = rec.images.values().find(|im| !of.contains_key(&im.id)) {
        return Err(invalid(
            images_path,
            format!("image id {} ({})", im.id, im.name),
            "is in no frame of the frames file (COLMAP ≥ 3.12 poses every image through a frame)".into(),
        ));
    }
    Ok(())
}

/// Reader's check of a COLMAP ≥ 3.12 model, and the image poses made what COLMAP reads: the
/// frame's, when the stored one differs from it by more than rounding.
pub(super) fn check_rigs_and_frames(
    rec: &mut Reconstruction,
    rigs_path: &Path,
    frames_path: &Path,
    images_path: &Path,
) -> Result<(), ModelError> {
    if rec.layout != ModelLayout::Colmap312 {
        return Ok(());
    }
    check(rec, rigs_path, frames_path, images_path)?;
    let of = image_frames(&rec.frames).unwrap_or_default();
    for im in rec.images.values_mut() {
        let frame = &rec.frames[&of[&im.id]];
        if let Some(p) = pose_from_frame(&rec.rigs[&frame.rig_id], frame, im.camera_id)
            && !close(&p, &im.cam_from_world)
        {
            im.cam_from_world = p;
        }
    }
    Ok(())
}

/// Writer's check of a model in COLMAP ≥ 3.12's layout: consistent rigs and frames, and image
/// poses equal to their frames' (else COLMAP would read other poses than the images file says).
pub(super) fn check_for_write(rec: &Reconstruction, dir: &Path, ext: &str) -> Result<(), ModelError> {
    let path = |n: &str| dir.join(format!("{n}.{ext}"));
    let unwritable = |e: ModelError| match e {
        ModelError::Invalid { path, record, message, .. } => ModelError::Unwritable {
            path,
            record,
            message: format!("{message} (Reconstruction::to_layout(3.12) adds trivial rigs and frames)"),
        },
        e => e,
    };
    check(rec, &path("rigs"), &path("frames"), &path("images")).map_err(unwritable)?;
    let of = image_frames(&rec.frames).unwrap_or_default();
    for im in rec.images.values() {
        let frame = &rec.frames[&of[&im.id]];
        if let Some(p) = pose_from_frame(&rec.rigs[&frame.rig_id], frame, im.camera_id)
            && !close(&p, &im.cam_from_world)
        {
            return Err(ModelError::Unwritable {
                path: path("images"),
                record: format!("image id {} ({})", im.id, im.name),
                message: format!("its pose differs from the one frame {} and rig {} give", frame.id, frame.rig_id),
            });
        }
    }
    Ok(())
}

impl Reconstruction {
    /// After images were removed: in COLMAP ≥ 3.12's layout, each frame loses the data of
    /// images no longer in the model, and a frame left without an image is removed (a frame
    /// naming a missing image is an invalid model that neither COLMAP nor this tool writes).
    /// Returns the frames removed.
    pub fn drop_frames_of_removed_images(&mut self) -> usize {
        let images = &self.images;
        for f in self.frames.values_mut() {
            f.data_ids.retain(|d| d.sensor.kind != SensorType::Camera || images.contains_key(&(d.id as u32)));
        }
        let before = self.frames.len();
        self.frames.retain(|_, f| f.image_ids().next().is_some());
        before - self.frames.len()
    }

    /// This model in `layout`. To COLMAP ≥ 3.12's: a 3.8 model gets what COLMAP gives it on
    /// reading (rig `c` with camera `c` as reference sensor for each camera, frame `i` of that
    /// rig with image `i` and its pose for each image). To 3.8's: rigs and frames are dropped,
    /// images keep their poses. A model already in `layout` is returned unchanged.
    pub fn to_layout(&self, layout: ModelLayout) -> Reconstruction {
        let mut out = self.clone();
        if layout == self.layout {
            return out;
        }
        out.layout = layout;
        match layout {
            ModelLayout::Colmap38 => {
                out.rigs.clear();
                out.frames.clear();
            }
            ModelLayout::Colmap312 => {
                out.rigs = self
                    .cameras
                    .keys()
                    .map(|&c| (c, Rig { id: c, ref_sensor: Some(SensorId::camera(c)), sensors: BTreeMap::new() }))
                    .collect();
                out.frames = self.images.values().map(|im| (im.id, trivial_frame(im))).collect();
            }
        }
        out
    }

    /// A copy moved into another frame of reference, `world_from_model` (images, points, and
    /// for COLMAP ≥ 3.12's layout frames and the rigs' `sensor_from_rig`, whose translations
    /// scale). Image poses of such a model are then taken from their frames, so that they stay
    /// consistent with them bit for bit.
    pub fn transformed(&self, world_from_model: &Sim3) -> Reconstruction {
        let mut out = self.clone();
        for im in out.images.values_mut() {
            im.cam_from_world = world_from_model.transform_cam_from(&im.cam_from_world);
        }
        for p in out.points3d.values_mut() {
            p.xyz = world_from_model.transform_point(&p.xyz);
        }
        for f in out.frames.values_mut() {
            f.rig_from_world = world_from_model.transform_cam_from(&f.rig_from_world);
        }
        for rig in out.rigs.values_mut() {
            for p in rig.sensors.values_mut().flatten() {
                p.translation *= world_from_model.scale;
            }
        }
        if let Ok(of) = image_frames(&out.frames) {
            for im in out.images.values_mut() {
                let Some(frame) = of.get(&im.id).map(|f| &out.frames[f]) else { continue };
                if let Some(p) = out.rigs.get(&frame.rig_id).and_then(|r| pose_from_frame(r, frame, im.camera_id)) {
                    im.cam_from_world = p;
                }
            }
        }
        out
    }
}

fn trivial_frame(im: &Image) -> Frame {
    Frame {
        id: im.id,
        rig_id: im.camera_id,
        rig_from_world: im.cam_from_world,
        data_ids: BTreeSet::from([DataId { sensor: SensorId::camera(im.camera_id), id: im.id as u64 }]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colmap_compose_is_the_rigid_product_up_to_rounding() {
        let a = Rigid3 {
            rotation: nalgebra::UnitQuaternion::from_euler_angles(0.4, -1.2, 2.0),
            translation: nalgebra::Vector3::new(0.1, -0.3, 0.2),
        };
        let b = Rigid3 {
            rotation: nalgebra::UnitQuaternion::from_euler_angles(-0.7, 0.2, 0.9),
            translation: nalgebra::Vector3::new(3.0, 1.0, -2.0),
        };
        let (ours, exact) = (colmap_compose(&a, &b), a.compose(&b));
        assert!((ours.rotation.coords - exact.rotation.coords).amax() < 1e-15);
        assert!((ours.translation - exact.translation).amax() < 1e-14);
        // Exactly normalized in COLMAP's sense (a second normalization changes nothing much).
        assert!((ours.rotation.coords.norm() - 1.0).abs() < 1e-15);
    }
}
