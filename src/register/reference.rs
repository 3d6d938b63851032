//! Reference ("baseline") world poses to register against, from any pose file
//! [`crate::poses::PoseSource`] reads (docs/poses.md): the Ego4D npy pair, the authors' pose
//! JSON, our poses JSON, a COLMAP model, a TUM trajectory, or camera centres only (`name X Y Z`
//! lines, the file `colmap model_aligner --ref_images_path` takes; rotation checks are then
//! skipped), looked up by video frame and by image name.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use crate::poses::{FrameIndex, PoseFormat, PoseRecord, PoseSource, PoseTable, ReadOptions};

pub type ReferenceError = crate::poses::PoseError;

/// Which file the reference came from.
pub type ReferenceKind = PoseFormat;

/// One reference pose: its centre, its rotation when the reference has rotations, and whether
/// it passed the reference's own filter (Ego4D's `good_pose_reprojection`).
pub type RefPose = PoseRecord;

#[derive(Clone, Debug)]
pub struct Reference {
    pub kind: ReferenceKind,
    pub path: PathBuf,
    /// By video frame index.
    pub by_frame: BTreeMap<usize, RefPose>,
    /// By image name (centres files and COLMAP models).
    pub by_name: HashMap<String, RefPose>,
    /// Length of the source table (0 for name-keyed references).
    pub num_frames: usize,
    /// The clip uid when the file names one (the authors' JSON).
    pub clip_uid: Option<String>,
}

impl Reference {
    /// From a per-frame pose table (every posed frame, with its `good` flag).
    pub fn from_table(table: &PoseTable, kind: ReferenceKind, path: &Path) -> Self {
        Self::from_source(&PoseSource::from_table(table, kind, path))
    }

    /// From named poses (each gets a frame index too when its name has one).
    pub fn from_named(named: Vec<(String, RefPose)>, kind: ReferenceKind, path: &Path, frames: &FrameIndex) -> Self {
        let records = named
            .into_iter()
            .map(|(name, pose)| RefPose { name: Some(name.clone()), frame: frames.frame_of(&name), ..pose })
            .collect();
        Self::from_source(&PoseSource::from_records(records, kind, path))
    }

    /// Reads any pose file [`PoseSource`] reads (docs/poses.md), in one world frame (a `sparse/`
    /// folder must hold a single sub-model). Records with a frame index are found by frame;
    /// named ones (COLMAP images, centre lines, TUM timestamps) by name too.
    pub fn read(path: &Path, clip: Option<&str>, frames: &FrameIndex) -> Result<Self, ReferenceError> {
        let opts = ReadOptions { clip: clip.map(str::to_string), tum_fps: None, frames: frames.clone() };
        let source = PoseSource::read(path, &opts)?;
        source.one_world_frame()?;
        Ok(Self::from_source(&source))
    }

    /// From the records of a pose source.
    pub fn from_source(source: &PoseSource) -> Self {
        let mut by_frame = BTreeMap::new();
        let mut by_name = HashMap::new();
        for r in &source.records {
            if let Some(f) = r.frame {
                by_frame.entry(f).or_insert_with(|| r.clone());
            }
            if let Some(n) = &r.name {
                by_name.insert(n.clone(), r.clone());
            }
        }
        Self {
            kind: source.format,
            path: source.path.clone(),
            by_frame,
            by_name,
            num_frames: source.num_frames,
            clip_uid: source.clip_uid.clone(),
        }
    }

    /// Whether every reference pose carries a rotation.
    pub fn has_rotations(&self) -> bool {
        self.by_frame.values().chain(self.by_name.values()).all(|p| p.cam_from_world.is_some())
    }

    pub fn len(&self) -> usize {
        if self.by_name.is_empty() { self.by_frame.len() } else { self.by_name.len() }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The reference pose for a model image: by exact name first, else by video frame.
    pub fn lookup(&self, name: &str, frame: Option<usize>) -> Option<&RefPose> {
        self.by_name.get(name).or_else(|| frame.and_then(|f| self.by_frame.get(&f)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn centers_file_errors_name_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("geo.txt");
        std::fs::write(&p, "geo_0.jpg 1 2 3\n# c\n\ngeo_1.jpg 1 2\n").unwrap();
        let e = Reference::read(&p, None, &FrameIndex::new()).unwrap_err().to_string();
        assert!(e.contains("line 4") && e.contains("name X Y Z"), "{e}");
        std::fs::write(&p, "geo_0.jpg 1 2 3\ngeo_1.jpg 4 5 6\n").unwrap();
        let r = Reference::read(&p, None, &FrameIndex::new()).unwrap();
        assert_eq!(r.kind, ReferenceKind::Centers);
        assert!(!r.has_rotations());
        assert_eq!(r.lookup("geo_1.jpg", None).unwrap().center, Vector3::new(4.0, 5.0, 6.0));
        assert_eq!(r.lookup("other_1.jpg", Some(1)).unwrap().center, Vector3::new(4.0, 5.0, 6.0));
    }
}
