//! The Ego4D npy pair: `cameras_pnp_triangulation.npy` (N×3×4 cam_from_world, float32 or
//! float64) and `good_pose_reprojection.npy` (N bools) beside it. A frame whose matrix is all
//! zeros or not finite has no pose; without the mask file every pose is good. A table with
//! interpolated poses (`register --fill-gaps`) also has `interpolated_gap.npy` (N int64): 0 for
//! a real pose or none, else the length of the gap the frame's interpolated pose filled — the
//! separate validity flag that lets a user drop them.

use std::path::{Path, PathBuf};

use nalgebra::Matrix3x4;

use crate::geometry::Rigid3;
use crate::io_util;
use crate::poses::{FramePose, PoseError, PoseTable, fmt_err, io_err};

/// The Ego4D file names of the npy pair.
pub const NPY_POSES: &str = "cameras_pnp_triangulation.npy";
pub const NPY_GOOD: &str = "good_pose_reprojection.npy";
/// Beside the pair when some poses are interpolated: per frame the gap length, 0 = not.
pub const NPY_INTERPOLATED: &str = "interpolated_gap.npy";

impl PoseTable {
    /// Reads the npy pair from a folder (or from the poses file, with the mask beside it).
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
        let gap_path = good_path.with_file_name(NPY_INTERPOLATED);
        if gap_path.exists() {
            read_gaps(&gap_path, &mut table)?;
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
        let gap_path = dir.join(NPY_INTERPOLATED);
        if self.num_interpolated() > 0 {
            let gaps: Vec<i64> = (0..self.len()).map(|f| self.gap_of(f).map_or(0, |g| g.max(1) as i64)).collect();
            let buf = npy_bytes(&[n], gaps.iter().copied()).map_err(io_err(&gap_path))?;
            io_util::write_bytes_atomic(&gap_path, &buf).map_err(io_err(&gap_path))?;
        } else if gap_path.exists() {
            // A flag file left by an earlier run would mark real poses as interpolated.
            std::fs::remove_file(&gap_path).map_err(io_err(&gap_path))?;
        }
        Ok(())
    }
}

/// Marks the frames `interpolated_gap.npy` flags (non-zero) as interpolated, with their gap.
fn read_gaps(path: &Path, table: &mut PoseTable) -> Result<(), PoseError> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| fmt_err(path, format!("not an npy file: {e}")))?;
    let n = table.len();
    if npy.shape().iter().product::<u64>() as usize != n {
        return Err(fmt_err(path, format!("expected {n} gap lengths, found shape {:?}", npy.shape())));
    }
    let gaps = npy.into_vec::<i64>().map_err(|e| fmt_err(path, format!("expected an int64 array: {e}")))?;
    for (f, g) in gaps.into_iter().enumerate() {
        if g <= 0 {
            continue;
        }
        if let Some(p) = table.frames[f].as_mut() {
            p.source = crate::poses::INTERPOLATED.into();
            table.interpolated_gap.insert(f, g as usize);
        }
    }
    Ok(())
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
