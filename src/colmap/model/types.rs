//! The data model of a COLMAP reconstruction. Ids are COLMAP's own; maps are ordered so that
//! writing is deterministic. COLMAP ≥ 3.12's rigs and frames are carried alongside the cameras,
//! images and points of COLMAP 3.8–3.11, so a model of either layout survives a round trip.

use std::collections::{BTreeMap, BTreeSet};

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

/// Which generation of COLMAP's sparse-model files a model is in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ModelLayout {
    /// COLMAP 3.8–3.11: `cameras`, `images`, `points3D`; each image has its own pose.
    #[default]
    #[serde(rename = "3.8")]
    Colmap38,
    /// COLMAP ≥ 3.12 (and 4.x, pycolmap): also `rigs` and `frames`; a frame holds the pose of a
    /// rig of sensors, and an image's pose is its camera's `sensor_from_rig` times its frame's
    /// `rig_from_world` (also written, redundantly, into `images`).
    #[serde(rename = "3.12")]
    Colmap312,
}

impl ModelLayout {
    /// The name used on the command line and in reports (`3.8`, `3.12`).
    pub fn name(self) -> &'static str {
        match self {
            ModelLayout::Colmap38 => "3.8",
            ModelLayout::Colmap312 => "3.12",
        }
    }

    /// Parses `3.8` / `3.12` (also `3.11`, `4`, … mapped to the layout those versions write).
    pub fn parse(s: &str) -> Option<Self> {
        match s.trim() {
            "3.8" | "3.9" | "3.10" | "3.11" | "legacy" => Some(ModelLayout::Colmap38),
            "3.12" | "3.13" | "4" | "4.0" | "4.1" | "4.2" | "rigs" => Some(ModelLayout::Colmap312),
            _ => None,
        }
    }
}

impl std::fmt::Display for ModelLayout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// COLMAP's `SensorType` (stored as `i32`: −1, 0, 1; written as its name in text files).
/// The order is COLMAP's (by value), which orders sensors within a rig and data within a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum SensorType {
    Invalid,
    Camera,
    Imu,
}

impl SensorType {
    pub fn from_i32(v: i32) -> Option<Self> {
        match v {
            -1 => Some(SensorType::Invalid),
            0 => Some(SensorType::Camera),
            1 => Some(SensorType::Imu),
            _ => None,
        }
    }
    pub fn to_i32(self) -> i32 {
        match self {
            SensorType::Invalid => -1,
            SensorType::Camera => 0,
            SensorType::Imu => 1,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            SensorType::Invalid => "INVALID",
            SensorType::Camera => "CAMERA",
            SensorType::Imu => "IMU",
        }
    }
    pub fn from_name(s: &str) -> Option<Self> {
        [SensorType::Invalid, SensorType::Camera, SensorType::Imu].into_iter().find(|t| t.name() == s)
    }
}

/// A sensor of a rig: a camera (its camera id) or an IMU. Ordered as COLMAP orders them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct SensorId {
    pub kind: SensorType,
    pub id: u32,
}

impl SensorId {
    pub fn camera(id: u32) -> Self {
        SensorId { kind: SensorType::Camera, id }
    }
}

/// A rig (`rigs.bin`): a reference sensor, whose frame is the rig's, and other sensors with
/// their `sensor_from_rig` when known.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rig {
    pub id: u32,
    /// `None` only for a rig without sensors.
    pub ref_sensor: Option<SensorId>,
    pub sensors: BTreeMap<SensorId, Option<Rigid3>>,
}

impl Rig {
    /// Whether `s` is one of this rig's sensors.
    pub fn has_sensor(&self, s: &SensorId) -> bool {
        self.ref_sensor.as_ref() == Some(s) || self.sensors.contains_key(s)
    }
    pub fn num_sensors(&self) -> usize {
        self.ref_sensor.is_some() as usize + self.sensors.len()
    }
}

/// One piece of data of a frame: an image (`id` = image id) of a camera, or an IMU sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct DataId {
    pub sensor: SensorId,
    pub id: u64,
}

/// A frame (`frames.bin`): one pose of a rig and the data taken at it. COLMAP writes only
/// frames that have a pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    pub id: u32,
    pub rig_id: u32,
    pub rig_from_world: Rigid3,
    pub data_ids: BTreeSet<DataId>,
}

impl Frame {
    /// The image ids of this frame, in COLMAP's order.
    pub fn image_ids(&self) -> impl Iterator<Item = u32> + '_ {
        self.data_ids.iter().filter(|d| d.sensor.kind == SensorType::Camera).map(|d| d.id as u32)
    }
}

/// One COLMAP reconstruction (one sub-model).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Reconstruction {
    pub cameras: BTreeMap<u32, Camera>,
    pub images: BTreeMap<u32, Image>,
    pub points3d: BTreeMap<u64, Point3D>,
    /// The layout the model was read from (and is written in unless asked otherwise).
    #[serde(default)]
    pub layout: ModelLayout,
    /// COLMAP ≥ 3.12's rigs (empty in the 3.8 layout).
    #[serde(default)]
    pub rigs: BTreeMap<u32, Rig>,
    /// COLMAP ≥ 3.12's frames, all with a pose (empty in the 3.8 layout).
    #[serde(default)]
    pub frames: BTreeMap<u32, Frame>,
}
