//! [`PoseSource`]: any pose file, recognised once ([`PoseFormat::detect`]) and read into the
//! same records for every command.
//!
//! The `sparse/` rule: a COLMAP `sparse/` folder is all of its numbered sub-models, each a group
//! with its own gauge (`compare` aligns each group on its own; the batch summary counts them
//! all). A command that needs poses in one world frame (`register --reference`,
//! `reconstruct --ground-truth`, `localize --poses`) calls [`PoseSource::one_world_frame`],
//! which accepts a model folder or a `sparse/` folder holding exactly one sub-model and names
//! the sub-model folders otherwise.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use super::formats::{self, PoseFormat};
use super::{FrameIndex, FramePose, PoseError, PoseTable, fmt_err};
use crate::colmap::model::Reconstruction;
use crate::geometry::Rigid3;

/// One pose of a source.
#[derive(Clone, Debug)]
pub struct PoseRecord {
    /// Image name (COLMAP, centre lists) or timestamp text (TUM); `None` for per-frame tables.
    pub name: Option<String>,
    /// Video frame index: the table's index, the frame map's or the name's digits, or the TUM
    /// timestamp; `None` when nothing gives one.
    pub frame: Option<usize>,
    /// `None` for centre lists.
    pub cam_from_world: Option<Rigid3>,
    /// Camera centre in the world frame.
    pub center: Vector3<f64>,
    /// Passed the producer's filter (Ego4D's `good_pose_reprojection`; true where there is none).
    pub good: bool,
    /// Index into [`PoseSource::groups`] (the sub-model).
    pub group: usize,
    /// Where the pose came from (our JSON's `source`, `npy`, `submodel:0`, `tum`, …).
    pub source: String,
}

impl PoseRecord {
    /// A pose named by an image (or a timestamp), in group 0 until a reader says otherwise.
    pub fn named(name: &str, center: Vector3<f64>, cam_from_world: Option<Rigid3>, source: &str) -> Self {
        Self {
            name: Some(name.to_string()),
            frame: None,
            cam_from_world,
            center,
            good: true,
            group: 0,
            source: source.to_string(),
        }
    }
}

/// How to read a source.
#[derive(Clone, Debug, Default)]
pub struct ReadOptions {
    /// The clip of a multi-clip authors' JSON.
    pub clip: Option<String>,
    /// Frames per second for TUM timestamps (frame = round(t·fps)); without it integral
    /// timestamps are frame indices and others have no frame.
    pub tum_fps: Option<f64>,
    /// Image name → frame for named records (default: the digits in the name).
    pub frames: FrameIndex,
}

/// A pose file read into records.
#[derive(Clone, Debug)]
pub struct PoseSource {
    pub path: PathBuf,
    pub format: PoseFormat,
    /// Group names: the sub-models of a COLMAP folder, else `["0"]`.
    pub groups: Vec<String>,
    pub records: Vec<PoseRecord>,
    /// Length of a per-frame table (frames without a pose included); 0 for named formats.
    pub num_frames: usize,
    /// The clip uid the authors' JSON names.
    pub clip_uid: Option<String>,
    /// The models, when the source is COLMAP.
    pub models: Option<Vec<(String, Reconstruction)>>,
}

fn table_records(table: &PoseTable) -> Vec<PoseRecord> {
    let posed = table.frames.iter().enumerate().filter_map(|(i, f)| f.as_ref().map(|p| (i, p)));
    posed
        .map(|(i, p)| PoseRecord {
            name: None,
            frame: Some(i),
            cam_from_world: Some(p.cam_from_world),
            center: p.cam_from_world.center(),
            good: p.good,
            group: 0,
            source: p.source.clone(),
        })
        .collect()
}

impl PoseSource {
    /// Records already in memory, in one group.
    pub fn from_records(records: Vec<PoseRecord>, format: PoseFormat, path: &Path) -> Self {
        Self {
            path: path.to_path_buf(),
            format,
            groups: vec!["0".into()],
            records,
            num_frames: 0,
            clip_uid: None,
            models: None,
        }
    }

    /// Every posed frame of a table (with its `good` flag).
    pub fn from_table(table: &PoseTable, format: PoseFormat, path: &Path) -> Self {
        Self { num_frames: table.len(), ..Self::from_records(table_records(table), format, path) }
    }

    /// Reads `path` in whichever format it is (see [`formats`]).
    pub fn read(path: &Path, opts: &ReadOptions) -> Result<Self, PoseError> {
        let format = PoseFormat::detect(path)?;
        let mut s = Self::from_records(Vec::new(), format, path);
        let table = |t: PoseTable, s: &mut Self| {
            s.records = table_records(&t);
            s.num_frames = t.len();
        };
        match format {
            PoseFormat::Npy => table(PoseTable::read_npy(path)?, &mut s),
            PoseFormat::PosesJson => table(PoseTable::read_json(path)?, &mut s),
            PoseFormat::EgolocJson => {
                let (t, uid) = formats::egoloc::read(path, opts.clip.as_deref())?;
                table(t, &mut s);
                s.clip_uid = Some(uid);
            }
            PoseFormat::Colmap => {
                let models = formats::colmap::read_models(path)?;
                s.records = formats::colmap::records(&models);
                s.groups = models.iter().map(|(n, _)| n.clone()).collect();
                s.models = Some(models);
            }
            PoseFormat::Tum => s.records = formats::tum::read(path, opts.tum_fps)?,
            PoseFormat::Centers => s.records = formats::centers::read(path)?,
        }
        if matches!(format, PoseFormat::Colmap | PoseFormat::Centers) {
            for r in &mut s.records {
                r.frame = r.name.as_deref().and_then(|n| opts.frames.frame_of(n));
            }
        }
        Ok(s)
    }

    /// Errs unless every record is in one world frame (see the module docs).
    pub fn one_world_frame(&self) -> Result<(), PoseError> {
        if self.groups.len() <= 1 {
            return Ok(());
        }
        Err(fmt_err(
            &self.path,
            format!(
                "a sparse folder with {} sub-models ({}), each in its own frame; this needs poses in one world \
                 frame: pass one sub-model folder (e.g. {})",
                self.groups.len(),
                self.groups.join(", "),
                self.path.join(&self.groups[0]).display()
            ),
        ))
    }

    /// Whether every record carries a rotation.
    pub fn has_rotations(&self) -> bool {
        self.records.iter().all(|r| r.cam_from_world.is_some())
    }

    /// Per-frame table of a source in one world frame: every record needs a rotation and a
    /// frame, and no frame may be posed twice.
    pub fn into_table(self) -> Result<PoseTable, PoseError> {
        self.one_world_frame()?;
        let mut by_frame: BTreeMap<usize, &PoseRecord> = BTreeMap::new();
        for r in &self.records {
            let what = || r.name.clone().map_or_else(|| "a pose".to_string(), |n| format!("{n:?}"));
            if r.cam_from_world.is_none() {
                return Err(fmt_err(
                    &self.path,
                    format!("{}: only a camera centre; camera rotations are needed", what()),
                ));
            }
            let Some(f) = r.frame else {
                return Err(fmt_err(
                    &self.path,
                    format!("{}: no video frame index (name has no frame number)", what()),
                ));
            };
            if let Some(o) = by_frame.insert(f, r) {
                let other = o.name.clone().unwrap_or_default();
                return Err(fmt_err(&self.path, format!("frame {f} is posed twice ({other:?} and {})", what())));
            }
        }
        let n = by_frame.keys().next_back().map_or(0, |f| f + 1).max(self.num_frames);
        let mut table = PoseTable::with_len(n);
        for (f, r) in by_frame {
            let pose = FramePose { cam_from_world: r.cam_from_world.unwrap(), good: r.good, source: r.source.clone() };
            table.frames[f] = Some(pose);
        }
        Ok(table)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_files_are_told_apart_and_centres_make_no_table() {
        let dir = tempfile::tempdir().unwrap();
        let tum = dir.path().join("t.txt");
        std::fs::write(&tum, "# tum\n0 1 2 3 0 0 0 1\n2.5 1 2 3 0 0 0 1\n").unwrap();
        let s = PoseSource::read(&tum, &ReadOptions::default()).unwrap();
        assert_eq!(s.format, PoseFormat::Tum);
        assert_eq!(s.records.iter().map(|r| r.frame).collect::<Vec<_>>(), [Some(0), None]);
        assert_eq!(s.records[0].center, Vector3::new(1.0, 2.0, 3.0));
        let e = s.into_table().unwrap_err().to_string();
        assert!(e.contains("\"2.5\"") && e.contains("no video frame index"), "{e}");
        let c = dir.path().join("c.txt");
        std::fs::write(&c, "frame_000004.jpg 1 2 3\n").unwrap();
        let s = PoseSource::read(&c, &ReadOptions::default()).unwrap();
        assert_eq!((s.format, s.records[0].frame), (PoseFormat::Centers, Some(4)));
        assert!(s.into_table().unwrap_err().to_string().contains("rotations are needed"));
        std::fs::write(&c, "a b c\n").unwrap();
        let e = PoseSource::read(&c, &ReadOptions::default()).unwrap_err().to_string();
        assert!(e.contains("line 1: 3 fields") && e.contains("TUM") && e.contains("name X Y Z"), "{e}");
    }
}
