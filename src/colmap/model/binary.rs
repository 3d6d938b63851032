//! COLMAP's binary model layout (`cameras.bin`, `images.bin`, `points3D.bin`), little-endian:
//!
//! - cameras: `u64 n`, then per camera `u32 id, i32 model_id, u64 width, u64 height,
//!   f64 params[num_params(model)]`.
//! - images: `u64 n`, then per image `u32 id, f64 qw qx qy qz, f64 tx ty tz, u32 camera_id,
//!   name bytes, NUL, u64 num_points2D, (f64 x, f64 y, u64 point3D_id)[num_points2D]`
//!   (`point3D_id = u64::MAX` for none).
//! - points3D: `u64 n`, then per point `u64 id, f64 x y z, u8 r g b, f64 error, u64 track_len,
//!   (u32 image_id, u32 point2D_idx)[track_len]`.
//! - rigs (COLMAP ≥ 3.12): `u64 n`, then per rig `u32 id, u32 num_sensors`, and when
//!   `num_sensors > 0` the reference sensor `i32 type, u32 id`, then per other sensor
//!   `i32 type, u32 id, u8 has_pose, [f64 qw qx qy qz tx ty tz]` (`sensor_from_rig`).
//! - frames (COLMAP ≥ 3.12): `u64 n`, then per frame `u32 id, u32 rig_id, f64 qw qx qy qz
//!   tx ty tz` (`rig_from_world`), `u32 num_data, (i32 sensor type, u32 sensor id, u64 data
//!   id)[num_data]`.
//!
//! The images layout is the same in both generations; only the quaternions differ in handling:
//! COLMAP 3.8 normalizes them on reading and writing, COLMAP ≥ 3.12 keeps them as stored, and so
//! do these readers and writers for a model of that layout (see [`super::ModelLayout`]).
//!
//! Readers pull the file in large chunks into one buffer and parse records from byte slices
//! (`from_le_bytes`); the total length is known, so every count is checked against the bytes
//! that remain before anything is allocated, and errors give the byte offset and the record.
//! Writers fill a large buffer with whole records and hand it to the file in big writes.

use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use nalgebra::{Vector2, Vector3};

use super::{
    Camera, DataId, Frame, Image, ModelError, ModelLayout, Point2D, Point3D, PointsCheck, Rig, SensorId, SensorType,
    TrackElement, pose_to_qvec, qvec_to_pose,
};
use crate::colmap::camera_models::CameraModel;

/// Bytes pulled from the file per read (the buffer grows beyond this only for a record that
/// is larger, which the counts checked against the file length bound).
mod rigs;
pub(crate) use rigs::{read_frames, read_rigs, write_frames, write_rigs};

const READ_CHUNK: usize = 1 << 20;
/// Writers hand their buffer to the file once it holds this much.
const WRITE_CHUNK: usize = 1 << 20;

pub(crate) struct BinReader<R> {
    r: R,
    /// File bytes `base .. base + buf.len()`; `buf[at..]` is not parsed yet.
    buf: Vec<u8>,
    at: usize,
    base: u64,
    len: u64,
    path: PathBuf,
    kind: &'static str,
    index: Option<u64>,
    id: Option<u64>,
}

impl<R: Read> BinReader<R> {
    pub(crate) fn new(r: R, len: u64, path: &Path) -> Self {
        BinReader {
            r,
            buf: Vec::new(),
            at: 0,
            base: 0,
            len,
            path: path.to_path_buf(),
            kind: "header",
            index: None,
            id: None,
        }
    }

    fn record(&mut self, kind: &'static str, index: u64) {
        self.kind = kind;
        self.index = Some(index);
        self.id = None;
    }

    #[cold]
    fn err(&self, at: u64, message: String) -> ModelError {
        let record = match (self.index, self.id) {
            (Some(i), Some(id)) => format!("{} #{i} (id {id})", self.kind),
            (Some(i), None) => format!("{} #{i}", self.kind),
            _ => self.kind.to_string(),
        };
        ModelError::Invalid { path: self.path.clone(), location: format!("byte {at}"), record, message }
    }

    #[inline]
    fn pos(&self) -> u64 {
        self.base + self.at as u64
    }

    #[inline]
    fn remaining(&self) -> u64 {
        self.len.saturating_sub(self.pos())
    }

    #[cold]
    fn truncated(&self, at: u64, what: &str, n: u64) -> ModelError {
        self.err(at, format!("file ends at byte {}, expected {what} ({n} bytes) (truncated file?)", self.len))
    }

    /// The next `n` bytes of the file (consumed).
    #[inline]
    fn bytes(&mut self, n: usize, what: &str) -> Result<&[u8], ModelError> {
        if self.buf.len() - self.at < n {
            self.refill(n, what)?;
        }
        let s = &self.buf[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }

    /// Makes at least `n` unparsed bytes available in `buf` (reading a chunk or more).
    #[cold]
    #[inline(never)]
    fn refill(&mut self, n: usize, what: &str) -> Result<(), ModelError> {
        if n as u64 > self.remaining() {
            return Err(self.truncated(self.pos(), what, n as u64));
        }
        self.buf.drain(..self.at);
        self.base += self.at as u64;
        self.at = 0;
        let have = self.buf.len();
        // `n <= remaining = len - base`, so this is at least `n` and never past the end.
        let want = (n.max(READ_CHUNK) as u64).min(self.len - self.base) as usize;
        self.buf.resize(want, 0);
        if let Err(e) = self.r.read_exact(&mut self.buf[have..]) {
            self.buf.truncate(have);
            return Err(self.err(self.pos(), format!("cannot read {what}: {e}")));
        }
        Ok(())
    }

    #[inline]
    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], ModelError> {
        Ok(self.bytes(N, what)?.try_into().unwrap())
    }

    #[inline]
    fn u32(&mut self, what: &str) -> Result<u32, ModelError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }
    #[inline]
    fn i32(&mut self, what: &str) -> Result<i32, ModelError> {
        Ok(i32::from_le_bytes(self.array(what)?))
    }
    #[inline]
    fn u64(&mut self, what: &str) -> Result<u64, ModelError> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }

    /// `N` finite f64s. A truncation is reported at the first value that is cut.
    #[inline]
    fn f64s<const N: usize>(&mut self, what: &str) -> Result<[f64; N], ModelError> {
        let at = self.pos();
        if ((8 * N) as u64) > self.remaining() {
            return Err(self.truncated(at + 8 * (self.remaining() / 8), what, 8));
        }
        let b = self.bytes(8 * N, what)?;
        let mut out = [0f64; N];
        for (v, c) in out.iter_mut().zip(b.chunks_exact(8)) {
            *v = f64::from_le_bytes(c.try_into().unwrap());
        }
        if out.iter().any(|v| !v.is_finite()) {
            return Err(self.err(at, format!("{what} must be finite numbers, found {out:?}")));
        }
        Ok(out)
    }

    /// A record count, checked against the bytes left in the file (`min_size` per record).
    #[inline]
    fn count(&mut self, what: &str, min_size: u64) -> Result<u64, ModelError> {
        let at = self.pos();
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
        let at = self.pos();
        let mut searched = 0;
        let end = loop {
            let avail = &self.buf[self.at..];
            if let Some(k) = avail[searched..].iter().position(|&c| c == 0) {
                break searched + k;
            }
            searched = avail.len();
            let rem = self.remaining();
            if searched as u64 >= rem {
                return Err(self.err(at, "image name is not NUL-terminated (file ends inside the name)".into()));
            }
            let want = (searched.saturating_mul(2).max(searched + 1) as u64).min(rem) as usize;
            self.refill(want, "image name")?;
        };
        let raw = &self.buf[self.at..self.at + end];
        self.at += end + 1;
        if end == 0 {
            return Err(self.err(at, "empty image name".into()));
        }
        match std::str::from_utf8(raw) {
            Ok(s) => Ok(s.to_owned()),
            Err(_) => Err(self.err(at, "image name is not valid UTF-8".into())),
        }
    }

    fn finish(&self) -> Result<(), ModelError> {
        if self.pos() != self.len { self.kind_end_err() } else { Ok(()) }
    }

    fn kind_end_err(&self) -> Result<(), ModelError> {
        Err(ModelError::Invalid {
            path: self.path.clone(),
            location: format!("byte {}", self.pos()),
            record: "end of file".into(),
            message: format!("{} unexpected bytes after the last record", self.len - self.pos()),
        })
    }
}

/// Builds a large `BTreeMap` with densely packed nodes, without the half-empty nodes that
/// one-by-one insertion leaves or the second full copy that `collect` makes: records are
/// gathered in sorted chunks, each bulk-built into a map, and maps of similar size are
/// merged (`append`, which rebuilds full nodes and frees the old ones as it goes) like a binary
/// counter, so each record is moved O(log(n / chunk)) times.
pub(crate) struct MapBuilder<K: Ord, V> {
    levels: Vec<BTreeMap<K, V>>,
    chunk: Vec<(K, V)>,
    pushed: usize,
}

impl<K: Ord + Copy, V> MapBuilder<K, V> {
    const CHUNK: usize = 1 << 16;
    pub(crate) fn new(expected: usize) -> Self {
        MapBuilder { levels: Vec::new(), chunk: Vec::with_capacity(expected.min(Self::CHUNK)), pushed: 0 }
    }
    #[inline]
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
        if !self.chunk.is_sorted_by_key(|(k, _)| *k) {
            self.chunk.sort_unstable_by_key(|(k, _)| *k);
        }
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

pub(crate) fn read_cameras<R: Read>(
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
        let start = rd.pos();
        let id = rd.u32("camera id (u32)")?;
        rd.id = Some(id as u64);
        let model_at = rd.pos();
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

pub(crate) fn read_images<R: Read>(
    r: R,
    len: u64,
    path: &Path,
    layout: ModelLayout,
    mut order: Option<&mut Vec<u32>>,
) -> Result<BTreeMap<u32, Image>, ModelError> {
    let mut rd = BinReader::new(r, len, path);
    // id + qvec + tvec + camera id + 1-byte name + NUL + point count.
    let n = rd.count("number of images", 4 + 56 + 4 + 2 + 8)?;
    let mut images = BTreeMap::new();
    for i in 0..n {
        rd.record("image", i);
        let start = rd.pos();
        let id = rd.u32("image id (u32)")?;
        rd.id = Some(id as u64);
        let q_at = rd.pos();
        let q = rd.f64s::<4>("quaternion qw qx qy qz (f64)")?;
        let t = rd.f64s::<3>("translation tx ty tz (f64)")?;
        let cam_from_world = qvec_to_pose(q, t, layout).map_err(|m| rd.err(q_at, m))?;
        let camera_id = rd.u32("camera id (u32)")?;
        let name = rd.name()?;
        let np = rd.count("number of 2D points", 24)? as usize;
        let pts_at = rd.pos();
        let bytes = rd.bytes(np * 24, "2D points (f64 x, f64 y, u64 point3D id)")?;
        let mut points2d = Vec::with_capacity(np);
        let mut bad = None;
        for c in bytes.chunks_exact(24) {
            let x = f64::from_le_bytes(c[0..8].try_into().unwrap());
            let y = f64::from_le_bytes(c[8..16].try_into().unwrap());
            let point3d_id = u64::from_le_bytes(c[16..24].try_into().unwrap());
            if !(x.is_finite() && y.is_finite()) {
                bad = Some((points2d.len(), x, y));
                break;
            }
            points2d.push(Point2D { xy: Vector2::new(x, y), point3d_id });
        }
        if let Some((k, x, y)) = bad {
            return Err(
                rd.err(pts_at + 24 * k as u64, format!("2D point {k}: coordinates must be finite, found ({x}, {y})"))
            );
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

pub(crate) fn read_points3d<R: Read>(
    r: R,
    len: u64,
    path: &Path,
    mut order: Option<&mut Vec<u64>>,
    mut check: Option<&mut PointsCheck>,
) -> Result<BTreeMap<u64, Point3D>, ModelError> {
    let mut rd = BinReader::new(r, len, path);
    let n = rd.count("number of points", 8 + 24 + 3 + 8 + 8)?;
    if let Some(c) = check.as_deref_mut() {
        c.expect(n);
    }
    let mut points = MapBuilder::new(n as usize);
    for i in 0..n {
        rd.record("point3D", i);
        let id = rd.u64("point3D id (u64)")?;
        rd.id = Some(id);
        let xyz = rd.f64s::<3>("position x y z (f64)")?;
        let rgb = rd.array::<3>("color r g b (u8)")?;
        let [error] = rd.f64s::<1>("reprojection error (f64)")?;
        let nt = rd.count("track length", 8)? as usize;
        let bytes = rd.bytes(nt * 8, "track (u32 image id, u32 point2D index)")?;
        let mut track = Vec::with_capacity(nt);
        track.extend(bytes.chunks_exact(8).map(|c| TrackElement {
            image_id: u32::from_le_bytes(c[0..4].try_into().unwrap()),
            point2d_idx: u32::from_le_bytes(c[4..8].try_into().unwrap()),
        }));
        if let Some(c) = check.as_deref_mut() {
            c.point(id, &track);
        }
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

/// Collects whole records in a large buffer and hands it to `w` in big writes.
struct ChunkWriter<'w, W: Write> {
    w: &'w mut W,
    buf: Vec<u8>,
}

impl<'w, W: Write> ChunkWriter<'w, W> {
    fn new(w: &'w mut W, total_hint: usize) -> Self {
        ChunkWriter { w, buf: Vec::with_capacity(total_hint.min(WRITE_CHUNK) + 4096) }
    }
    /// Hands the buffer over once it is full enough.
    #[inline]
    fn record_done(&mut self) -> std::io::Result<()> {
        if self.buf.len() >= WRITE_CHUNK {
            self.w.write_all(&self.buf)?;
            self.buf.clear();
        }
        Ok(())
    }
    fn finish(self) -> std::io::Result<()> {
        self.w.write_all(&self.buf)
    }
}

pub(crate) fn write_cameras<'a, W: Write>(
    w: &mut W,
    cams: impl ExactSizeIterator<Item = &'a Camera>,
) -> std::io::Result<()> {
    let mut out = ChunkWriter::new(w, 8 + cams.len() * 64);
    out.buf.extend_from_slice(&(cams.len() as u64).to_le_bytes());
    for c in cams {
        let b = &mut out.buf;
        b.extend_from_slice(&c.id.to_le_bytes());
        b.extend_from_slice(&c.model.id().to_le_bytes());
        b.extend_from_slice(&c.width.to_le_bytes());
        b.extend_from_slice(&c.height.to_le_bytes());
        for p in &c.params {
            b.extend_from_slice(&p.to_le_bytes());
        }
        out.record_done()?;
    }
    out.finish()
}

pub(crate) fn write_images<'a, W: Write>(
    w: &mut W,
    images: impl ExactSizeIterator<Item = &'a Image>,
    layout: ModelLayout,
) -> std::io::Result<()> {
    let mut out = ChunkWriter::new(w, usize::MAX);
    out.buf.extend_from_slice(&(images.len() as u64).to_le_bytes());
    for im in images {
        let b = &mut out.buf;
        b.reserve(4 + 56 + 4 + im.name.len() + 1 + 8 + 24 * im.points2d.len());
        b.extend_from_slice(&im.id.to_le_bytes());
        let (q, t) = pose_to_qvec(&im.cam_from_world, layout);
        for v in q.iter().chain(t.iter()) {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend_from_slice(&im.camera_id.to_le_bytes());
        b.extend_from_slice(im.name.as_bytes());
        b.push(0);
        b.extend_from_slice(&(im.points2d.len() as u64).to_le_bytes());
        for p in &im.points2d {
            let mut r = [0u8; 24];
            r[0..8].copy_from_slice(&p.xy.x.to_le_bytes());
            r[8..16].copy_from_slice(&p.xy.y.to_le_bytes());
            r[16..24].copy_from_slice(&p.point3d_id.to_le_bytes());
            b.extend_from_slice(&r);
        }
        out.record_done()?;
    }
    out.finish()
}

pub(crate) fn write_points3d<'a, W: Write>(
    w: &mut W,
    points: impl ExactSizeIterator<Item = &'a Point3D>,
) -> std::io::Result<()> {
    let mut out = ChunkWriter::new(w, usize::MAX);
    out.buf.extend_from_slice(&(points.len() as u64).to_le_bytes());
    for p in points {
        let b = &mut out.buf;
        let mut r = [0u8; 51];
        r[0..8].copy_from_slice(&p.id.to_le_bytes());
        r[8..16].copy_from_slice(&p.xyz.x.to_le_bytes());
        r[16..24].copy_from_slice(&p.xyz.y.to_le_bytes());
        r[24..32].copy_from_slice(&p.xyz.z.to_le_bytes());
        r[32..35].copy_from_slice(&p.rgb);
        r[35..43].copy_from_slice(&p.error.to_le_bytes());
        r[43..51].copy_from_slice(&(p.track.len() as u64).to_le_bytes());
        b.extend_from_slice(&r);
        b.reserve(8 * p.track.len());
        for t in &p.track {
            let mut e = [0u8; 8];
            e[0..4].copy_from_slice(&t.image_id.to_le_bytes());
            e[4..8].copy_from_slice(&t.point2d_idx.to_le_bytes());
            b.extend_from_slice(&e);
        }
        out.record_done()?;
    }
    out.finish()
}

/// Parses a whole `cameras.bin` held in memory (for fuzzing and tests).
pub fn parse_cameras(bytes: &[u8]) -> Result<BTreeMap<u32, Camera>, ModelError> {
    read_cameras(bytes, bytes.len() as u64, Path::new("cameras.bin"), None)
}

/// Parses a whole `images.bin` held in memory (COLMAP 3.8's handling of quaternions).
pub fn parse_images(bytes: &[u8]) -> Result<BTreeMap<u32, Image>, ModelError> {
    read_images(bytes, bytes.len() as u64, Path::new("images.bin"), ModelLayout::Colmap38, None)
}

/// Parses a whole `rigs.bin` held in memory.
pub fn parse_rigs(bytes: &[u8]) -> Result<BTreeMap<u32, Rig>, ModelError> {
    read_rigs(bytes, bytes.len() as u64, Path::new("rigs.bin"))
}

/// Parses a whole `frames.bin` held in memory.
pub fn parse_frames(bytes: &[u8]) -> Result<BTreeMap<u32, Frame>, ModelError> {
    read_frames(bytes, bytes.len() as u64, Path::new("frames.bin"))
}

/// Parses a whole `points3D.bin` held in memory.
pub fn parse_points3d(bytes: &[u8]) -> Result<BTreeMap<u64, Point3D>, ModelError> {
    read_points3d(bytes, bytes.len() as u64, Path::new("points3D.bin"), None, None)
}
