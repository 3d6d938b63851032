//! The data model of a COLMAP reconstruction. Ids are COLMAP's own; maps are ordered so that
//! writing is deterministic.

use std::collections::BTreeMap;

use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::colmap::camera_models::CameraModel;
use crate::geometry::Rigid3;

/// COLMAP's "no 3D point" marker for a 2D point (`-1` in text files, `u64::MAX` in binary).
pub const INVALID_POINT3D_ID: u64 = u64::MAX;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    pub id: u32,
    pub model: CameraModel,
    pub width: u64,
    pub height: u64,
    pub params: Vec<f64>,
}

/// One 2D observation of an image. Stored the way COLMAP stores it (24 bytes, like a record of
/// `images.bin`): the 3D point id is [`INVALID_POINT3D_ID`] for "no 3D point"; use
/// [`Point2D::new`] / [`Point2D::point3d`] to work with it as an `Option`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Point2D {
    pub xy: Vector2<f64>,
    /// The 3D point this observation belongs to, [`INVALID_POINT3D_ID`] for none (serialized as
    /// `null`).
    #[serde(with = "optional_point3d_id")]
    pub point3d_id: u64,
}

impl Point2D {
    /// An observation at `xy` of 3D point `point3d` (`None`: not triangulated).
    pub fn new(xy: Vector2<f64>, point3d: Option<u64>) -> Self {
        Point2D { xy, point3d_id: point3d.unwrap_or(INVALID_POINT3D_ID) }
    }

    /// The 3D point id, `None` for an observation without a 3D point.
    #[inline]
    pub fn point3d(&self) -> Option<u64> {
        (self.point3d_id != INVALID_POINT3D_ID).then_some(self.point3d_id)
    }

    /// Whether this observation belongs to a 3D point.
    #[inline]
    pub fn has_point3d(&self) -> bool {
        self.point3d_id != INVALID_POINT3D_ID
    }
}

/// Serde for [`Point2D::point3d_id`]: `null` for [`INVALID_POINT3D_ID`], else the number.
mod optional_point3d_id {
    use super::INVALID_POINT3D_ID;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(id: &u64, s: S) -> Result<S::Ok, S::Error> {
        (*id != INVALID_POINT3D_ID).then_some(*id).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<u64, D::Error> {
        Ok(Option::<u64>::deserialize(d)?.unwrap_or(INVALID_POINT3D_ID))
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Image {
    pub id: u32,
    /// Maps world points into this camera (COLMAP's qvec/tvec).
    pub cam_from_world: Rigid3,
    pub camera_id: u32,
    pub name: String,
    pub points2d: Vec<Point2D>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TrackElement {
    pub image_id: u32,
    pub point2d_idx: u32,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Point3D {
    pub id: u64,
    pub xyz: Vector3<f64>,
    pub rgb: [u8; 3],
    pub error: f64,
    pub track: Vec<TrackElement>,
}

/// One COLMAP reconstruction (one sub-model).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Reconstruction {
    pub cameras: BTreeMap<u32, Camera>,
    pub images: BTreeMap<u32, Image>,
    pub points3d: BTreeMap<u64, Point3D>,
}
