//! Per-video-frame camera poses in the world frame, and the three files they travel in:
//! the Ego4D npy pair (`cameras_pnp_triangulation.npy`, N×3×4 cam_from_world, and
//! `good_pose_reprojection.npy`, N bools), the authors' pose JSON
//! (`{clip_uid: {good_poses: [bool], camera_poses: [3×4]}}`, Wayne-Mai/EgoLoc), and our JSON,
//! which also records where each pose came from.

use std::path::{Path, PathBuf};

use nalgebra::Matrix3x4;
use serde::{Deserialize, Serialize};

use crate::geometry::Rigid3;
use crate::io_util;

/// The Ego4D file names of the npy pair.
pub const NPY_POSES: &str = "cameras_pnp_triangulation.npy";
pub const NPY_GOOD: &str = "good_pose_reprojection.npy";

#[derive(Debug, thiserror::Error)]
pub enum PoseError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {msg}")]
    Format { path: PathBuf, msg: String },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> PoseError + '_ {
    move |source| PoseError::Io { path: path.to_path_buf(), source }
}

fn fmt_err(path: &Path, msg: impl Into<String>) -> PoseError {
    PoseError::Format { path: path.to_path_buf(), msg: msg.into() }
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

/// Poses indexed by video frame; `None` where a frame has no pose at all.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PoseTable {
    pub frames: Vec<Option<FramePose>>,
}

impl PoseTable {
    pub fn with_len(n: usize) -> Self {
        Self { frames: vec![None; n] }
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

    pub fn set(&mut self, frame: usize, pose: FramePose) {
        if frame >= self.frames.len() {
            self.frames.resize(frame + 1, None);
        }
        self.frames[frame] = Some(pose);
    }

    pub fn num_posed(&self, good_only: bool) -> usize {
        (0..self.len()).filter(|&i| self.pose(i, good_only).is_some()).count()
    }

    // ---- Ego4D npy pair -------------------------------------------------------------------

    /// Reads the npy pair from a folder (or from the poses file, with the mask beside it).
    /// Frames whose matrix is all zeros or not finite have no pose.
    pub fn read_npy(path: &Path) -> Result<Self, PoseError> {
        let (poses_path, good_path) = npy_paths(path);
        let bytes = std::fs::read(&poses_path).map_err(io_err(&poses_path))?;
        let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| fmt_err(&poses_path, format!("not an npy file: {e}")))?;
        let shape = npy.shape().to_vec();
        if shape.len() != 3 || shape[1] != 3 || shape[2] != 4 {
            return Err(fmt_err(&poses_path, format!("expected shape (N, 3, 4), found {shape:?}")));
        }
        let n = shape[0] as usize;
        let values = read_npy_f64(npy, &poses_path)?;
        let good: Vec<bool> = if good_path.exists() {
            let gbytes = std::fs::read(&good_path).map_err(io_err(&good_path))?;
            let g =
                npyz::NpyFile::new(&gbytes[..]).map_err(|e| fmt_err(&good_path, format!("not an npy file: {e}")))?;
            if g.shape().iter().product::<u64>() as usize != n {
                return Err(fmt_err(&good_path, format!("expected {n} flags, found shape {:?}", g.shape())));
            }
            g.into_vec::<bool>().map_err(|e| fmt_err(&good_path, format!("expected a bool array: {e}")))?
        } else {
            vec![true; n]
        };
        let mut table = PoseTable::with_len(n);
        for i in 0..n {
            let m = Matrix3x4::from_row_slice(&values[i * 12..(i + 1) * 12]);
            if m.iter().all(|v| *v == 0.0) || m.iter().any(|v| !v.is_finite()) {
                continue;
            }
            table.frames[i] =
                Some(FramePose { cam_from_world: Rigid3::from_matrix3x4(&m), good: good[i], source: "npy".into() });
        }
        Ok(table)
    }

    /// Writes the npy pair into `dir`; frames without a pose are zeros with `good = false`.
    pub fn write_npy(&self, dir: &Path) -> Result<(), PoseError> {
        let mut flat = Vec::with_capacity(self.len() * 12);
        for f in &self.frames {
            match f {
                Some(p) => {
                    let m = p.cam_from_world.to_matrix3x4();
                    for r in 0..3 {
                        for c in 0..4 {
                            flat.push(m[(r, c)]);
                        }
                    }
                }
                None => flat.extend([0.0; 12]),
            }
        }
        let poses_path = dir.join(NPY_POSES);
        let n = self.len() as u64;
        let buf = npy_bytes(&[n, 3, 4], flat.iter().copied()).map_err(io_err(&poses_path))?;
        io_util::write_bytes_atomic(&poses_path, &buf).map_err(io_err(&poses_path))?;
        let good_path = dir.join(NPY_GOOD);
        let good: Vec<bool> = self.frames.iter().map(|f| f.as_ref().is_some_and(|p| p.good)).collect();
        let gbuf = npy_bytes(&[n], good.iter().copied()).map_err(io_err(&good_path))?;
        io_util::write_bytes_atomic(&good_path, &gbuf).map_err(io_err(&good_path))?;
        Ok(())
    }

    // ---- the authors' pose JSON -----------------------------------------------------------

    /// Reads `{clip_uid: {good_poses, camera_poses}}`; `clip` picks one when the file has several.
    pub fn read_egoloc_json(path: &Path, clip: Option<&str>) -> Result<Self, PoseError> {
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        let map: std::collections::BTreeMap<String, EgolocPoses> = serde_json::from_str(&text)
            .map_err(|e| fmt_err(path, format!("expected {{clip_uid: {{good_poses, camera_poses}}}}: {e}")))?;
        let entry = match clip {
            Some(c) => map
                .get(c)
                .ok_or_else(|| fmt_err(path, format!("no clip '{c}' (has: {:?})", map.keys().collect::<Vec<_>>())))?,
            None if map.len() == 1 => map.values().next().unwrap(),
            None => return Err(fmt_err(path, format!("{} clips in the file: name one", map.len()))),
        };
        if entry.good_poses.len() != entry.camera_poses.len() {
            return Err(fmt_err(
                path,
                format!("{} good_poses flags for {} camera_poses", entry.good_poses.len(), entry.camera_poses.len()),
            ));
        }
        let mut table = PoseTable::with_len(entry.camera_poses.len());
        for (i, (m, good)) in entry.camera_poses.iter().zip(&entry.good_poses).enumerate() {
            let Some(m) = m else { continue };
            let mat = rows_to_matrix(m).ok_or_else(|| {
                fmt_err(path, format!("camera_poses[{i}]: expected a 3×4 (or 4×4) matrix of finite numbers"))
            })?;
            if mat.iter().all(|v| *v == 0.0) {
                continue;
            }
            table.frames[i] = Some(FramePose {
                cam_from_world: Rigid3::from_matrix3x4(&mat),
                good: *good,
                source: "egoloc-json".into(),
            });
        }
        Ok(table)
    }

    pub fn write_egoloc_json(&self, path: &Path, clip_uid: &str) -> Result<(), PoseError> {
        let mut good_poses = Vec::with_capacity(self.len());
        let mut camera_poses = Vec::with_capacity(self.len());
        for f in &self.frames {
            good_poses.push(f.as_ref().is_some_and(|p| p.good));
            camera_poses.push(Some(match f {
                Some(p) => matrix_to_rows(&p.cam_from_world.to_matrix3x4()),
                None => vec![vec![0.0; 4]; 3],
            }));
        }
        let mut map = std::collections::BTreeMap::new();
        map.insert(clip_uid.to_string(), EgolocPoses { good_poses, camera_poses });
        io_util::write_json_atomic(path, &map).map_err(io_err(path))
    }

    // ---- our JSON -------------------------------------------------------------------------

    pub fn read_json(path: &Path) -> Result<Self, PoseError> {
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        let file: PosesFile =
            serde_json::from_str(&text).map_err(|e| fmt_err(path, format!("not a vq3d-colmap poses file: {e}")))?;
        if file.convention != "cam_from_world" {
            return Err(fmt_err(
                path,
                format!("convention '{}' is not supported (expected cam_from_world)", file.convention),
            ));
        }
        let mut table = PoseTable::with_len(file.num_frames);
        for (k, f) in file.frames.into_iter().enumerate() {
            if f.frame >= file.num_frames {
                return Err(fmt_err(
                    path,
                    format!("frames[{k}]: frame {} is not below num_frames {}", f.frame, file.num_frames),
                ));
            }
            let mat = rows_to_matrix(&f.cam_from_world).ok_or_else(|| {
                fmt_err(path, format!("frames[{k}]: cam_from_world must be 3×4 (or 4×4) finite numbers"))
            })?;
            table.frames[f.frame] =
                Some(FramePose { cam_from_world: Rigid3::from_matrix3x4(&mat), good: f.good, source: f.source });
        }
        Ok(table)
    }

    pub fn write_json(&self, path: &Path) -> Result<(), PoseError> {
        let frames = self
            .frames
            .iter()
            .enumerate()
            .filter_map(|(i, f)| f.as_ref().map(|p| (i, p)))
            .map(|(i, p)| JsonFrame {
                frame: i,
                cam_from_world: matrix_to_rows(&p.cam_from_world.to_matrix3x4()),
                center: Some(p.cam_from_world.center().as_slice().to_vec()),
                good: p.good,
                source: p.source.clone(),
            })
            .collect();
        let file = PosesFile { convention: "cam_from_world".into(), num_frames: self.len(), frames };
        io_util::write_json_atomic(path, &file).map_err(io_err(path))
    }

    /// Reads any of the formats above, by looking at the path: a folder or `.npy` is the npy
    /// pair; a JSON file is ours when it has `"convention"`, else the authors' layout.
    pub fn read_any(path: &Path, clip: Option<&str>) -> Result<Self, PoseError> {
        if path.is_dir() || path.extension().is_some_and(|e| e == "npy") {
            return Self::read_npy(path);
        }
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| fmt_err(path, format!("not JSON: {e}")))?;
        if v.get("convention").is_some() { Self::read_json(path) } else { Self::read_egoloc_json(path, clip) }
    }
}

/// An npy file in memory (the default little-endian dtype of `T`).
pub fn npy_bytes<T: npyz::Serialize + npyz::AutoSerialize>(
    shape: &[u64],
    data: impl IntoIterator<Item = T>,
) -> std::io::Result<Vec<u8>> {
    use npyz::WriterBuilder;
    let mut buf = Vec::new();
    {
        let mut w =
            npyz::WriteOptions::new().default_dtype().shape(shape).writer(std::io::Cursor::new(&mut buf)).begin_nd()?;
        w.extend(data)?;
        w.finish()?;
    }
    Ok(buf)
}

fn npy_paths(path: &Path) -> (PathBuf, PathBuf) {
    if path.is_dir() {
        (path.join(NPY_POSES), path.join(NPY_GOOD))
    } else {
        let dir = path.parent().unwrap_or(Path::new("."));
        (path.to_path_buf(), dir.join(NPY_GOOD))
    }
}

fn read_npy_f64(npy: npyz::NpyFile<&[u8]>, path: &Path) -> Result<Vec<f64>, PoseError> {
    let dtype = npy.dtype();
    let is_f32 = matches!(&dtype, npyz::DType::Plain(t) if t.size_field() == 4);
    if is_f32 {
        Ok(npy
            .into_vec::<f32>()
            .map_err(|e| fmt_err(path, format!("expected float32/float64: {e}")))?
            .into_iter()
            .map(f64::from)
            .collect())
    } else {
        npy.into_vec::<f64>().map_err(|e| fmt_err(path, format!("expected float64: {e}")))
    }
}

fn rows_to_matrix(rows: &[Vec<f64>]) -> Option<Matrix3x4<f64>> {
    if !(rows.len() == 3 || rows.len() == 4) || rows.iter().take(3).any(|r| r.len() != 4) {
        return None;
    }
    let flat: Vec<f64> = rows.iter().take(3).flatten().copied().collect();
    flat.iter().all(|v| v.is_finite()).then(|| Matrix3x4::from_row_slice(&flat))
}

fn matrix_to_rows(m: &Matrix3x4<f64>) -> Vec<Vec<f64>> {
    (0..3).map(|r| (0..4).map(|c| m[(r, c)]).collect()).collect()
}

#[derive(Serialize, Deserialize)]
struct EgolocPoses {
    good_poses: Vec<bool>,
    camera_poses: Vec<Option<Vec<Vec<f64>>>>,
}

#[derive(Serialize, Deserialize)]
struct PosesFile {
    convention: String,
    num_frames: usize,
    frames: Vec<JsonFrame>,
}

#[derive(Serialize, Deserialize)]
struct JsonFrame {
    frame: usize,
    cam_from_world: Vec<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    center: Option<Vec<f64>>,
    #[serde(default = "yes")]
    good: bool,
    #[serde(default)]
    source: String,
}

fn yes() -> bool {
    true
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
    fn bad_npy_shape_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join(NPY_POSES);
        std::fs::write(&p, npy_bytes(&[2u64, 4], [0.0f64; 8]).unwrap()).unwrap();
        let e = PoseTable::read_npy(&p).unwrap_err().to_string();
        assert!(e.contains("expected shape (N, 3, 4)"), "{e}");
    }
}

/// The video frame index a file name stands for: the last run of digits in its stem
/// (`frame_000123.jpg` → 123, Ego4D's `color_0000861.jpg` → 861). `None` without digits.
pub fn frame_index_from_name(name: &str) -> Option<usize> {
    let file = name.rsplit(['/', '\\']).next().unwrap_or(name);
    let stem = file.rsplit_once('.').map_or(file, |(s, _)| s);
    let end = stem.rfind(|c: char| c.is_ascii_digit())? + 1;
    let start = stem[..end].rfind(|c: char| !c.is_ascii_digit()).map_or(0, |i| i + 1);
    stem[start..end].parse().ok()
}

#[cfg(test)]
mod name_tests {
    #[test]
    fn frame_index_from_names() {
        use super::frame_index_from_name as f;
        assert_eq!(f("frame_000123.jpg"), Some(123));
        assert_eq!(f("images/color_0000861.jpg"), Some(861));
        assert_eq!(f("7.png"), Some(7));
        assert_eq!(f("abc.jpg"), None);
    }
}
