//! Camera poses: one per-frame table ([`PoseTable`]) and one way to read every pose file this
//! tool meets ([`PoseSource`]). Each file format has its own reader in [`formats`] (the Ego4D
//! npy pair, the authors' JSON, our `poses.json`, COLMAP models and `sparse/` folders, TUM
//! trajectories, `name X Y Z` centre lists); [`PoseSource::read`] recognises the format once and
//! gives `compare`, `register --reference`, `reconstruct --ground-truth`, `localize --poses` and
//! the batch summary the same records, so that each command accepts every format (the table is
//! in docs/poses.md).

pub mod formats;
pub mod frame_map;
mod source;

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::geometry::Rigid3;

pub use formats::PoseFormat;
pub use formats::npy::{NPY_GOOD, NPY_INTERPOLATED, NPY_POSES, npy_bytes};
pub use frame_map::{FrameIndex, frame_index_from_name};
pub use source::{PoseRecord, PoseSource, ReadOptions};

/// Reading a pose file failed (which file, which record, what was expected).
pub type PoseError = crate::io_util::FileError;

pub(crate) use crate::io_util::FileError;

pub(crate) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> PoseError + '_ {
    FileError::io(path)
}

pub(crate) fn fmt_err(path: &Path, msg: impl Into<String>) -> PoseError {
    FileError::format(path, msg)
}

/// One frame's pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FramePose {
    pub cam_from_world: Rigid3,
    /// Passed the producer's quality filter (Ego4D's `good_pose_reprojection`).
    pub good: bool,
    /// Where the pose came from: `reference`, `submodel:k`, `ground_truth`, …
    pub source: String,
}

/// The `source` of a pose that `register --fill-gaps` interpolated between two real poses.
pub const INTERPOLATED: &str = "interpolated";

/// Why a frame of a registration has no pose (`poses.json`'s `unposed`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Unposed {
    /// No registered sub-model holds the frame (COLMAP did not register its image) and no gap
    /// filling was asked for.
    Unregistered,
    /// The frame is an image of a sub-model that could not be registered.
    SubmodelUnregistered,
    /// Gap filling was on, but the frame lies in a gap longer than its limit, at either end of
    /// the clip, across a sub-model boundary or at a scale break.
    OutsideGaps,
}

/// Poses indexed by video frame; `None` where a frame has no pose at all.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PoseTable {
    pub frames: Vec<Option<FramePose>>,
    /// Frames whose pose is [`INTERPOLATED`] → the length (in frames) of the gap they filled.
    pub interpolated_gap: BTreeMap<usize, usize>,
    /// Why a frame has no pose, where the producer said (a registration does).
    pub unposed: BTreeMap<usize, Unposed>,
}

impl PoseTable {
    pub fn with_len(n: usize) -> Self {
        Self { frames: vec![None; n], ..Default::default() }
    }

    /// The length of the gap an interpolated pose of `frame` filled (`None` for a real pose).
    pub fn gap_of(&self, frame: usize) -> Option<usize> {
        self.get(frame).filter(|p| p.source == INTERPOLATED)?;
        Some(self.interpolated_gap.get(&frame).copied().unwrap_or(0))
    }

    /// Whether `frame`'s pose was interpolated.
    pub fn is_interpolated(&self, frame: usize) -> bool {
        self.get(frame).is_some_and(|p| p.source == INTERPOLATED)
    }

    pub fn num_interpolated(&self) -> usize {
        self.frames.iter().flatten().filter(|p| p.source == INTERPOLATED).count()
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    pub fn get(&self, frame: usize) -> Option<&FramePose> {
        self.frames.get(frame).and_then(|p| p.as_ref())
    }

    /// The pose of `frame` if it exists and (when `good_only`) passed the filter.
    pub fn pose(&self, frame: usize, good_only: bool) -> Option<&Rigid3> {
        self.get(frame).filter(|p| p.good || !good_only).map(|p| &p.cam_from_world)
    }

    /// Poses `frame` (a real pose: any gap length or unposed reason of the frame is dropped).
    pub fn set(&mut self, frame: usize, pose: FramePose) {
        if frame >= self.frames.len() {
            self.frames.resize(frame + 1, None);
        }
        self.frames[frame] = Some(pose);
        self.interpolated_gap.remove(&frame);
        self.unposed.remove(&frame);
    }

    pub fn num_posed(&self, good_only: bool) -> usize {
        (0..self.len()).filter(|&i| self.pose(i, good_only).is_some()).count()
    }

    /// Reads any pose file [`PoseSource`] reads as a per-frame table (`clip` picks a clip from
    /// a multi-clip authors' JSON). Every record needs a rotation and a frame index, and a
    /// `sparse/` folder must hold a single sub-model (one world frame).
    /// The per-frame formats (npy pair, ours, the authors' JSON) are read as tables directly,
    /// keeping what they say about interpolated and unposed frames.
    pub fn read_any(path: &Path, clip: Option<&str>) -> Result<Self, PoseError> {
        match PoseFormat::detect(path)? {
            PoseFormat::Npy => return Self::read_npy(path),
            PoseFormat::PosesJson => return Self::read_json(path),
            PoseFormat::EgolocJson => return formats::egoloc::read(path, clip).map(|(t, _)| t),
            _ => {}
        }
        let opts = ReadOptions { clip: clip.map(str::to_string), ..Default::default() };
        PoseSource::read(path, &opts)?.into_table()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn table() -> PoseTable {
        let mut t = PoseTable::with_len(5);
        t.set(
            1,
            FramePose {
                cam_from_world: Rigid3::new(
                    UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
                    Vector3::new(1.0, 2.0, 3.0),
                ),
                good: true,
                source: "reference".into(),
            },
        );
        t.set(
            3,
            FramePose {
                cam_from_world: Rigid3::new(
                    UnitQuaternion::from_euler_angles(-0.5, 0.0, 1.0),
                    Vector3::new(0.0, -2.0, 0.5),
                ),
                good: false,
                source: "submodel:0".into(),
            },
        );
        t
    }

    fn close(a: &PoseTable, b: &PoseTable) -> bool {
        a.len() == b.len()
            && a.frames.iter().zip(&b.frames).all(|(x, y)| match (x, y) {
                (None, None) => true,
                (Some(x), Some(y)) => {
                    x.good == y.good
                        && (x.cam_from_world.to_matrix3x4() - y.cam_from_world.to_matrix3x4()).norm() < 1e-12
                }
                _ => false,
            })
    }

    #[test]
    fn npy_and_json_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let t = table();
        t.write_npy(dir.path()).unwrap();
        assert!(close(&t, &PoseTable::read_npy(dir.path()).unwrap()));
        let p = dir.path().join("poses.json");
        t.write_json(&p).unwrap();
        let back = PoseTable::read_any(&p, None).unwrap();
        assert!(close(&t, &back));
        assert_eq!(back.get(3).unwrap().source, "submodel:0");
        let e = dir.path().join("egoloc.json");
        t.write_egoloc_json(&e, "clip").unwrap();
        assert!(close(&t, &PoseTable::read_any(&e, None).unwrap()));
    }

    #[test]
    fn interpolated_frames_and_unposed_reasons_survive_every_format() {
        let dir = tempfile::tempdir().unwrap();
        let mut t = table();
        let p = t.get(1).unwrap().cam_from_world;
        t.set(2, FramePose { cam_from_world: p, good: true, source: INTERPOLATED.into() });
        t.interpolated_gap.insert(2, 1);
        t.unposed.insert(4, Unposed::OutsideGaps);
        let json = dir.path().join("poses.json");
        t.write_json(&json).unwrap();
        t.write_npy(dir.path()).unwrap();
        let e = dir.path().join("egoloc.json");
        t.write_egoloc_json(&e, "clip").unwrap();
        let back = PoseTable::read_any(&json, None).unwrap();
        assert_eq!((back.gap_of(2), back.gap_of(1), back.unposed.clone()), (Some(1), None, t.unposed.clone()));
        for other in [PoseTable::read_any(dir.path(), None).unwrap(), PoseTable::read_any(&e, None).unwrap()] {
            assert!(close(&t, &other));
            assert_eq!(other.interpolated_gap, t.interpolated_gap);
            assert!(other.is_interpolated(2) && !other.is_interpolated(1));
        }
        // Without interpolated poses the flag file goes, so that an old one marks nothing.
        t.set(2, FramePose { cam_from_world: p, good: true, source: "submodel:0".into() });
        t.write_npy(dir.path()).unwrap();
        assert!(!dir.path().join(NPY_INTERPOLATED).exists());
        assert_eq!(PoseTable::read_any(dir.path(), None).unwrap().num_interpolated(), 0);
    }

    #[test]
    fn bad_npy_shape_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join(NPY_POSES);
        std::fs::write(&p, npy_bytes(&[2u64, 4], [0.0f64; 8]).unwrap()).unwrap();
        let e = PoseTable::read_npy(&p).unwrap_err().to_string();
        assert!(e.contains("expected shape (N, 3, 4)"), "{e}");
    }
}
