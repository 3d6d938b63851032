//! COLMAP's binary model layout (`cameras.bin`, `images.bin`, `points3D.bin`), little-endian:
//!
//! - cameras: `u64 n`, then per camera `u32 id, i32 model_id, u64 width, u64 height,
//!   f64 params[num_params(model)]`.
//! - images: `u64 n`, then per image `u32 id, f64 qw qx qy qz, f64 tx ty tz, u32 camera_id,
//!   name bytes, NUL, u64 num_points2D, (f64 x, f64 y, u64 point3D_id)[num_points2D]`
//!   (`point3D_id = u64::MAX` for none).
//! - points3D: `u64 n`, then per point `u64 id, f64 x y z, u8 r g b, f64 error, u64 track_len,
//!   (u32 image_id, u32 point2D_idx)[track_len]`.
//!
//! Readers stream through a `BufRead` whose total length is known, check every count against
//! the bytes that remain before allocating, and report errors with the byte offset and record.

use std::collections::BTreeMap;
use std::io::{BufRead, Read, Write};
use std::path::{Path, PathBuf};

use nalgebra::{Vector2, Vector3};

use super::{
    Camera, INVALID_POINT3D_ID, Image, ModelError, Point2D, Point3D, TrackElement, qvec_to_rigid, rigid_to_qvec,
};
use crate::colmap::camera_models::CameraModel;

pub(crate) struct BinReader<R> {
    r: R,
    pos: u64,
    len: u64,
    path: PathBuf,
    kind: &'static str,
    index: Option<u64>,
    id: Option<u64>,
}

impl<R: BufRead> BinReader<R> {
    pub(crate) fn new(r: R, len: u64, path: &Path) -> Self {
        BinReader { r, pos: 0, len, path: path.to_path_buf(), kind: "header", index: None, id: None }
    }

    fn record(&mut self, kind: &'static str, index: u64) {
        self.kind = kind;
        self.index = Some(index);
        self.id = None;
    }

    fn err(&self, at: u64, message: String) -> ModelError {
        let record = match (self.index, self.id) {
            (Some(i), Some(id)) => format!("{} #{i} (id {id})", self.kind),
            (Some(i), None) => format!("{} #{i}", self.kind),
            _ => self.kind.to_string(),
        };
        ModelError::Invalid { path: self.path.clone(), location: format!("byte {at}"), record, message }
    }

    fn remaining(&self) -> u64 {
        self.len.saturating_sub(self.pos)
    }

    fn fill(&mut self, buf: &mut [u8], what: &str) -> Result<(), ModelError> {
        let n = buf.len() as u64;
        if n > self.remaining() {
            return Err(self.err(
                self.pos,
                format!("file ends at byte {}, expected {what} ({n} bytes) (truncated file?)", self.len),
            ));
        }
        if let Err(e) = self.r.read_exact(buf) {
            return Err(self.err(self.pos, format!("cannot read {what}: {e}")));
        }
        self.pos += n;
        Ok(())
    }

    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], ModelError> {
        let mut b = [0u8; N];
        self.fill(&mut b, what)?;
        Ok(b)
    }

    fn u32(&mut self, what: &str) -> Result<u32, ModelError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }
    fn i32(&mut self, what: &str) -> Result<i32, ModelError> {
        Ok(i32::from_le_bytes(self.array(what)?))
    }
    fn u64(&mut self, what: &str) -> Result<u64, ModelError> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }
    fn f64s<const N: usize>(&mut self, what: &str) -> Result<[f64; N], ModelError> {
        let at = self.pos;
        let mut out = [0f64; N];
        let mut b = [0u8; 8];
        for v in out.iter_mut() {
            self.fill(&mut b, what)?;
            *v = f64::from_le_bytes(b);
        }
        if out.iter().any(|v| !v.is_finite()) {
            return Err(self.err(at, format!("{what} must be finite numbers, found {out:?}")));
        }
        Ok(out)
    }

    /// A record count, checked against the bytes left in the file (`min_size` per record).
    fn count(&mut self, what: &str, min_size: u64) -> Result<u64, ModelError> {
        let at = self.pos;
        let n = self.u64(what)?;
        let rem = self.remaining();
        if n.checked_mul(min_size).is_none_or(|b| b > rem) {
            return Err(self.err(
                at,
                format!(
                    "{what} is {n}, but the {rem} bytes left in the file hold at most {} (≥ {min_size} bytes each)",
                    rem / min_size
                ),
            ));
        }
        Ok(n)
    }

    fn name(&mut self) -> Result<String, ModelError> {
        let at = self.pos;
        let mut buf = Vec::new();
        let limit = self.remaining();
        let read = (&mut self.r).take(limit).read_until(0, &mut buf);
        match read {
            Err(e) => return Err(self.err(at, format!("cannot read the image name: {e}"))),
            Ok(n) => self.pos += n as u64,
        }
        if buf.last() != Some(&0) {
            return Err(self.err(at, "image name is not NUL-terminated (file ends inside the name)".into()));
        }
        buf.pop();
        if buf.is_empty() {
            return Err(self.err(at, "empty image name".into()));
        }
        String::from_utf8(buf).map_err(|_| self.err(at, "image name is not valid UTF-8".into()))
    }

    fn finish(&self) -> Result<(), ModelError> {
        if self.pos != self.len { self.kind_end_err() } else { Ok(()) }
    }

    fn kind_end_err(&self) -> Result<(), ModelError> {
        Err(ModelError::Invalid {
            path: self.path.clone(),
            location: format!("byte {}", self.pos),
            record: "end of file".into(),
            message: format!("{} unexpected bytes after the last record", self.len - self.pos),
        })
    }
}

/// Builds a large `BTreeMap` with densely packed nodes, without the half-empty nodes that
/// one-by-one insertion leaves or the second full copy that `collect` makes: records are
/// gathered in small sorted chunks, each bulk-built into a map, and maps of similar size are
/// merged (`append`, which rebuilds full nodes and frees the old ones as it goes) like a binary
/// counter, so each record is moved O(log(n / chunk)) times.
pub(crate) struct MapBuilder<K: Ord, V> {
    levels: Vec<BTreeMap<K, V>>,
    chunk: Vec<(K, V)>,
    pushed: usize,
}

impl<K: Ord + Copy, V> MapBuilder<K, V> {
    const CHUNK: usize = 1 << 13;
    pub(crate) fn new(expected: usize) -> Self {
        MapBuilder { levels: Vec::new(), chunk: Vec::with_capacity(expected.min(Self::CHUNK)), pushed: 0 }
    }
    pub(crate) fn push(&mut self, k: K, v: V) {
        if self.chunk.capacity() == 0 {
            self.chunk.reserve_exact(Self::CHUNK);
        }
        self.chunk.push((k, v));
        self.pushed += 1;
        if self.chunk.len() >= Self::CHUNK {
            self.flush();
        }
    }
    fn flush(&mut self) {
        if self.chunk.is_empty() {
            return;
        }
        self.chunk.sort_unstable_by_key(|(k, _)| *k);
        // `into_iter().collect()` on the taken Vec builds the map without copying the chunk.
        let mut map: BTreeMap<K, V> = std::mem::take(&mut self.chunk).into_iter().collect();
        while let Some(last) = self.levels.last_mut() {
            if last.len() > 2 * map.len() {
                break;
            }
            // Merge into the larger map (append rebuilds `self` from both).
            let mut prev = self.levels.pop().unwrap();
            prev.append(&mut map);
            map = prev;
        }
        self.levels.push(map);
    }
    /// The map, or `Err(map)` when some key was pushed twice.
    pub(crate) fn finish(mut self) -> Result<BTreeMap<K, V>, BTreeMap<K, V>> {
        self.flush();
        let mut map = self.levels.pop().unwrap_or_default();
        while let Some(mut prev) = self.levels.pop() {
            prev.append(&mut map);
            map = prev;
        }
        if map.len() == self.pushed { Ok(map) } else { Err(map) }
    }
}

pub(crate) fn read_cameras<R: BufRead>(
    r: R,
    len: u64,
    path: &Path,
    mut order: Option<&mut Vec<u32>>,
) -> Result<BTreeMap<u32, Camera>, ModelError> {
    let mut rd = BinReader::new(r, len, path);
    let n = rd.count("number of cameras", 24)?;
    let mut cameras = BTreeMap::new();
    for i in 0..n {
        rd.record("camera", i);
        let start = rd.pos;
        let id = rd.u32("camera id (u32)")?;
        rd.id = Some(id as u64);
        let model_at = rd.pos;
        let model_id = rd.i32("camera model id (i32)")?;
        let model = CameraModel::from_id(model_id).ok_or_else(|| {
            rd.err(model_at, format!("unknown camera model id {model_id} (known: 0..={})", CameraModel::ALL.len() - 1))
        })?;
        let width = rd.u64("width (u64)")?;
        let height = rd.u64("height (u64)")?;
        let mut params = Vec::with_capacity(model.num_params());
        for k in 0..model.num_params() {
            let [p] = rd.f64s::<1>(&format!("{model} parameter {} of {} (f64)", k + 1, model.num_params()))?;
            params.push(p);
        }
        if cameras.insert(id, Camera { id, model, width, height, params }).is_some() {
            return Err(rd.err(start, format!("duplicate camera id {id}")));
        }
        if let Some(o) = order.as_deref_mut() {
            o.push(id);
        }
    }
    rd.kind = "end of file";
    rd.finish()?;
    Ok(cameras)
}

pub(crate) fn read_images<R: BufRead>(
    r: R,
    len: u64,
    path: &Path,
    mut order: Option<&mut Vec<u32>>,
) -> Result<BTreeMap<u32, Image>, ModelError> {
    let mut rd = BinReader::new(r, len, path);
    // id + qvec + tvec + camera id + 1-byte name + NUL + point count.
    let n = rd.count("number of images", 4 + 56 + 4 + 2 + 8)?;
    let mut images = BTreeMap::new();
    let mut buf = Vec::new();
    for i in 0..n {
        rd.record("image", i);
        let start = rd.pos;
        let id = rd.u32("image id (u32)")?;
        rd.id = Some(id as u64);
        let q_at = rd.pos;
        let q = rd.f64s::<4>("quaternion qw qx qy qz (f64)")?;
        let t = rd.f64s::<3>("translation tx ty tz (f64)")?;
        let cam_from_world = qvec_to_rigid(q, t).map_err(|m| rd.err(q_at, m))?;
        let camera_id = rd.u32("camera id (u32)")?;
        let name = rd.name()?;
        let np = rd.count("number of 2D points", 24)? as usize;
        let pts_at = rd.pos;
        buf.resize(np * 24, 0);
        rd.fill(&mut buf, "2D points (f64 x, f64 y, u64 point3D id)")?;
        let mut points2d = Vec::with_capacity(np);
        for (k, c) in buf.chunks_exact(24).enumerate() {
            let x = f64::from_le_bytes(c[0..8].try_into().unwrap());
            let y = f64::from_le_bytes(c[8..16].try_into().unwrap());
            let pid = u64::from_le_bytes(c[16..24].try_into().unwrap());
            if !(x.is_finite() && y.is_finite()) {
                return Err(rd.err(
                    pts_at + 24 * k as u64,
                    format!("2D point {k}: coordinates must be finite, found ({x}, {y})"),
                ));
            }
            points2d.push(Point2D { xy: Vector2::new(x, y), point3d_id: (pid != INVALID_POINT3D_ID).then_some(pid) });
        }
        if images.insert(id, Image { id, cam_from_world, camera_id, name, points2d }).is_some() {
            return Err(rd.err(start, format!("duplicate image id {id}")));
        }
        if let Some(o) = order.as_deref_mut() {
            o.push(id);
        }
    }
    rd.kind = "end of file";
    rd.finish()?;
    Ok(images)
}

pub(crate) fn read_points3d<R: BufRead>(
    r: R,
    len: u64,
    path: &Path,
    mut order: Option<&mut Vec<u64>>,
) -> Result<BTreeMap<u64, Point3D>, ModelError> {
    let mut rd = BinReader::new(r, len, path);
    let n = rd.count("number of points", 8 + 24 + 3 + 8 + 8)?;
    let mut points = MapBuilder::new(n as usize);
    let mut buf = Vec::new();
    for i in 0..n {
        rd.record("point3D", i);
        let id = rd.u64("point3D id (u64)")?;
        rd.id = Some(id);
        let xyz = rd.f64s::<3>("position x y z (f64)")?;
        let rgb = rd.array::<3>("color r g b (u8)")?;
        let [error] = rd.f64s::<1>("reprojection error (f64)")?;
        let nt = rd.count("track length", 8)? as usize;
        buf.resize(nt * 8, 0);
        rd.fill(&mut buf, "track (u32 image id, u32 point2D index)")?;
        let track = buf
            .chunks_exact(8)
            .map(|c| TrackElement {
                image_id: u32::from_le_bytes(c[0..4].try_into().unwrap()),
                point2d_idx: u32::from_le_bytes(c[4..8].try_into().unwrap()),
            })
            .collect();
        points.push(id, Point3D { id, xyz: Vector3::from(xyz), rgb, error, track });
        if let Some(o) = order.as_deref_mut() {
            o.push(id);
        }
    }
    rd.kind = "end of file";
    rd.finish()?;
    points.finish().map_err(|map| ModelError::Invalid {
        path: path.to_path_buf(),
        location: "whole file".into(),
        record: "points3D".into(),
        message: format!("duplicate point3D ids: {n} records but only {} distinct ids", map.len()),
    })
}

pub(crate) fn write_cameras<'a, W: Write>(
    w: &mut W,
    cams: impl ExactSizeIterator<Item = &'a Camera>,
) -> std::io::Result<()> {
    w.write_all(&(cams.len() as u64).to_le_bytes())?;
    for c in cams {
        w.write_all(&c.id.to_le_bytes())?;
        w.write_all(&c.model.id().to_le_bytes())?;
        w.write_all(&c.width.to_le_bytes())?;
        w.write_all(&c.height.to_le_bytes())?;
        for p in &c.params {
            w.write_all(&p.to_le_bytes())?;
        }
    }
    Ok(())
}

pub(crate) fn write_images<'a, W: Write>(
    w: &mut W,
    images: impl ExactSizeIterator<Item = &'a Image>,
) -> std::io::Result<()> {
    w.write_all(&(images.len() as u64).to_le_bytes())?;
    let mut buf = Vec::new();
    for im in images {
        buf.clear();
        buf.extend_from_slice(&im.id.to_le_bytes());
        let (q, t) = rigid_to_qvec(&im.cam_from_world);
        for v in q.iter().chain(t.iter()) {
            buf.extend_from_slice(&v.to_le_bytes());
        }
        buf.extend_from_slice(&im.camera_id.to_le_bytes());
        buf.extend_from_slice(im.name.as_bytes());
        buf.push(0);
        buf.extend_from_slice(&(im.points2d.len() as u64).to_le_bytes());
        for p in &im.points2d {
            buf.extend_from_slice(&p.xy.x.to_le_bytes());
            buf.extend_from_slice(&p.xy.y.to_le_bytes());
            buf.extend_from_slice(&p.point3d_id.unwrap_or(INVALID_POINT3D_ID).to_le_bytes());
        }
        w.write_all(&buf)?;
    }
    Ok(())
}

pub(crate) fn write_points3d<'a, W: Write>(
    w: &mut W,
    points: impl ExactSizeIterator<Item = &'a Point3D>,
) -> std::io::Result<()> {
    w.write_all(&(points.len() as u64).to_le_bytes())?;
    let mut buf = Vec::with_capacity(128);
    for p in points {
        buf.clear();
        buf.extend_from_slice(&p.id.to_le_bytes());
        for v in p.xyz.iter() {
            buf.extend_from_slice(&v.to_le_bytes());
        }
        buf.extend_from_slice(&p.rgb);
        buf.extend_from_slice(&p.error.to_le_bytes());
        buf.extend_from_slice(&(p.track.len() as u64).to_le_bytes());
        for t in &p.track {
            buf.extend_from_slice(&t.image_id.to_le_bytes());
            buf.extend_from_slice(&t.point2d_idx.to_le_bytes());
        }
        w.write_all(&buf)?;
    }
    Ok(())
}

/// Parses a whole `cameras.bin` held in memory (for fuzzing and tests).
pub fn parse_cameras(bytes: &[u8]) -> Result<BTreeMap<u32, Camera>, ModelError> {
    read_cameras(bytes, bytes.len() as u64, Path::new("cameras.bin"), None)
}

/// Parses a whole `images.bin` held in memory.
pub fn parse_images(bytes: &[u8]) -> Result<BTreeMap<u32, Image>, ModelError> {
    read_images(bytes, bytes.len() as u64, Path::new("images.bin"), None)
}

/// Parses a whole `points3D.bin` held in memory.
pub fn parse_points3d(bytes: &[u8]) -> Result<BTreeMap<u64, Point3D>, ModelError> {
    read_points3d(bytes, bytes.len() as u64, Path::new("points3D.bin"), None)
}
