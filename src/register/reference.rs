//! Reference ("baseline") world poses to register against, from any of the files they come in:
//! the Ego4D npy pair, the authors' pose JSON, our poses JSON, a COLMAP model, or camera
//! centres only (`name X Y Z` lines, the file `colmap model_aligner --ref_images_path` takes;
//! rotation checks are then skipped).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use serde::Serialize;

use super::frames::FrameMap;
use crate::geometry::Rigid3;
use crate::poses::{NPY_POSES, PoseTable};

#[derive(Debug, thiserror::Error)]
pub enum ReferenceError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {msg}")]
    Format { path: PathBuf, msg: String },
    #[error(transparent)]
    Poses(#[from] crate::poses::PoseError),
    #[error("{path}: reading the reference COLMAP model: {msg}")]
    Model { path: PathBuf, msg: String },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReferenceKind {
    /// `cameras_pnp_triangulation.npy` + `good_pose_reprojection.npy`.
    Npy,
    /// `{clip_uid: {good_poses, camera_poses}}`.
    EgolocJson,
    /// Our poses JSON.
    PosesJson,
    ColmapModel,
    /// `name X Y Z` lines.
    Centers,
}

/// One reference pose.
#[derive(Clone, Debug)]
pub struct RefPose {
    /// Camera centre in the world frame.
    pub center: Vector3<f64>,
    /// The full pose when the reference has rotations.
    pub cam_from_world: Option<Rigid3>,
    /// Passed the reference's own filter (Ego4D's `good_pose_reprojection`).
    pub good: bool,
}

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
        let by_frame = table
            .frames
            .iter()
            .enumerate()
            .filter_map(|(i, f)| {
                f.as_ref().map(|p| {
                    (
                        i,
                        RefPose {
                            center: p.cam_from_world.center(),
                            cam_from_world: Some(p.cam_from_world),
                            good: p.good,
                        },
                    )
                })
            })
            .collect();
        Self {
            kind,
            path: path.to_path_buf(),
            by_frame,
            by_name: HashMap::new(),
            num_frames: table.len(),
            clip_uid: None,
        }
    }

    /// From named poses (each gets a frame index too when its name has one).
    pub fn from_named(named: Vec<(String, RefPose)>, kind: ReferenceKind, path: &Path, frames: &FrameMap) -> Self {
        let mut by_frame = BTreeMap::new();
        let mut by_name = HashMap::new();
        for (name, pose) in named {
            if let Some(f) = frames.frame_of(&name) {
                by_frame.entry(f).or_insert_with(|| pose.clone());
            }
            by_name.insert(name, pose);
        }
        Self { kind, path: path.to_path_buf(), by_frame, by_name, num_frames: 0, clip_uid: None }
    }

    /// Reads any supported reference, recognised by its path: a folder with the npy pair or a
    /// COLMAP model; a `.npy`; a `.json` (ours if it has `"convention"`, else the authors');
    /// anything else is read as `name X Y Z` lines.
    pub fn read(path: &Path, clip: Option<&str>, frames: &FrameMap) -> Result<Self, ReferenceError> {
        let fmt = |msg: String| ReferenceError::Format { path: path.to_path_buf(), msg };
        if path.is_dir() {
            if path.join(NPY_POSES).exists() {
                return Ok(Self::from_table(&PoseTable::read_npy(path)?, ReferenceKind::Npy, path));
            }
            if ["images.bin", "images.txt"].iter().any(|f| path.join(f).exists()) {
                return Self::read_colmap(path, frames);
            }
            return Err(fmt(format!("folder has neither {NPY_POSES} nor a COLMAP model (images.bin / images.txt)")));
        }
        if !path.exists() {
            return Err(ReferenceError::Io {
                path: path.to_path_buf(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
            });
        }
        match path.extension().and_then(|e| e.to_str()) {
            Some("npy") => Ok(Self::from_table(&PoseTable::read_npy(path)?, ReferenceKind::Npy, path)),
            Some("json") => {
                let text = std::fs::read_to_string(path)
                    .map_err(|source| ReferenceError::Io { path: path.to_path_buf(), source })?;
                let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| fmt(format!("not JSON: {e}")))?;
                if v.get("convention").is_some() {
                    Ok(Self::from_table(&PoseTable::read_json(path)?, ReferenceKind::PosesJson, path))
                } else {
                    let table = PoseTable::read_egoloc_json(path, clip)?;
                    let mut r = Self::from_table(&table, ReferenceKind::EgolocJson, path);
                    r.clip_uid = match clip {
                        Some(c) => Some(c.to_string()),
                        None => v.as_object().and_then(|o| o.keys().next().cloned()),
                    };
                    Ok(r)
                }
            }
            _ => Self::read_centers(path, frames),
        }
    }

    /// `name X Y Z` per line (blank lines and `#` comments skipped).
    pub fn read_centers(path: &Path, frames: &FrameMap) -> Result<Self, ReferenceError> {
        let text =
            std::fs::read_to_string(path).map_err(|source| ReferenceError::Io { path: path.to_path_buf(), source })?;
        let mut named = Vec::new();
        let mut seen = std::collections::HashSet::new();
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let parts: Vec<&str> = line.split_whitespace().collect();
            let bad = || ReferenceError::Format {
                path: path.to_path_buf(),
                msg: format!("line {}: expected `name X Y Z` (camera centre in metres), found {line:?}", i + 1),
            };
            if parts.len() != 4 {
                return Err(bad());
            }
            let xyz: Vec<f64> =
                parts[1..].iter().map(|p| p.parse::<f64>()).collect::<Result<_, _>>().map_err(|_| bad())?;
            if xyz.iter().any(|v| !v.is_finite()) {
                return Err(bad());
            }
            if !seen.insert(parts[0].to_string()) {
                return Err(ReferenceError::Format {
                    path: path.to_path_buf(),
                    msg: format!("line {}: image {} is listed twice", i + 1, parts[0]),
                });
            }
            named.push((
                parts[0].to_string(),
                RefPose { center: Vector3::new(xyz[0], xyz[1], xyz[2]), cam_from_world: None, good: true },
            ));
        }
        if named.is_empty() {
            return Err(ReferenceError::Format {
                path: path.to_path_buf(),
                msg: "no `name X Y Z` lines (not a pose file this tool knows)".into(),
            });
        }
        Ok(Self::from_named(named, ReferenceKind::Centers, path, frames))
    }

    fn read_colmap(path: &Path, frames: &FrameMap) -> Result<Self, ReferenceError> {
        let rec = crate::colmap::model::read_model(path)
            .map_err(|e| ReferenceError::Model { path: path.to_path_buf(), msg: e.to_string() })?;
        let named = rec
            .images
            .values()
            .map(|im| {
                (
                    im.name.clone(),
                    RefPose { center: im.cam_from_world.center(), cam_from_world: Some(im.cam_from_world), good: true },
                )
            })
            .collect();
        Ok(Self::from_named(named, ReferenceKind::ColmapModel, path, frames))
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

    #[test]
    fn centers_file_errors_name_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("geo.txt");
        std::fs::write(&p, "geo_0.jpg 1 2 3\n# c\n\ngeo_1.jpg 1 2\n").unwrap();
        let e = Reference::read(&p, None, &FrameMap::new()).unwrap_err().to_string();
        assert!(e.contains("line 4") && e.contains("name X Y Z"), "{e}");
        std::fs::write(&p, "geo_0.jpg 1 2 3\ngeo_1.jpg 4 5 6\n").unwrap();
        let r = Reference::read(&p, None, &FrameMap::new()).unwrap();
        assert_eq!(r.kind, ReferenceKind::Centers);
        assert!(!r.has_rotations());
        assert_eq!(r.lookup("geo_1.jpg", None).unwrap().center, Vector3::new(4.0, 5.0, 6.0));
        assert_eq!(r.lookup("other_1.jpg", Some(1)).unwrap().center, Vector3::new(4.0, 5.0, 6.0));
    }
}
