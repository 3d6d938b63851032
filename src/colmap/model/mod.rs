//! COLMAP's sparse model (cameras, images, points3D, and COLMAP ≥ 3.12's rigs and frames) as
//! plain Rust values, and its readers and writers for the `.bin` and `.txt` files. A `sparse/`
//! folder with sub-models `0`, `1`, … is read as a list of [`Reconstruction`]s.
//!
//! Both generations of the files are read and written natively, detected per folder: COLMAP
//! 3.8–3.11's (no `rigs`/`frames` files) and COLMAP ≥ 3.12's (4.x and pycolmap included), which
//! add `rigs` and `frames`. A model remembers its [`ModelLayout`] and is written in it unless
//! converted with [`Reconstruction::to_layout`]; see `docs/colmap-versions.md`.
//!
//! Readers never trust a count before checking it against the bytes left in the file, never
//! panic on bad input, and reject NaN/infinite numbers, unknown camera models, duplicate ids
//! and cross-references to cameras/images/2D points that do not exist. Errors
//! ([`ModelError`]) name the file, the byte offset or line, the record and what was expected.
//!
//! Writers validate the whole reconstruction first, then write each file atomically
//! (temporary file + rename), so a failure never leaves a half-written file. Records are
//! written in id order, or in a given [`ModelOrder`] — [`ModelOrder::colmap38_after_reading`]
//! gives the order COLMAP 3.8 itself would write, for byte-identical conversions. COLMAP ≥ 3.12
//! writes rigs, cameras, frames and points by id and images frame by frame, which is what the
//! writers do for that layout without an order.

pub mod binary;
mod error;
pub mod fuzzing;
mod layout;
pub use layout::colmap_compose;
pub mod order;
pub mod random;
mod stats;
pub mod text;
mod types;

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

pub use error::ModelError;
pub use stats::ModelStats;
pub use types::*;

use crate::geometry::Rigid3;

/// Which of COLMAP's two layouts a model folder uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModelFormat {
    Binary,
    Text,
}

impl ModelFormat {
    fn ext(self) -> &'static str {
        match self {
            ModelFormat::Binary => "bin",
            ModelFormat::Text => "txt",
        }
    }
}

/// The order of the records in a model's files (ids as they appear in each file).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ModelOrder {
    pub cameras: Vec<u32>,
    pub images: Vec<u32>,
    pub points3d: Vec<u64>,
}

impl ModelOrder {
    /// Ids in ascending order (what this crate's writers use by default).
    pub fn sorted(rec: &Reconstruction) -> Self {
        ModelOrder {
            cameras: rec.cameras.keys().copied().collect(),
            images: rec.images.keys().copied().collect(),
            points3d: rec.points3d.keys().copied().collect(),
        }
    }

    /// The order in which COLMAP ≥ 3.12 writes a model: cameras and points by id, images frame
    /// by frame (frames by id, each frame's images in its data order), which for a model it
    /// read is also the order it writes again.
    pub fn colmap312(rec: &Reconstruction) -> Self {
        let mut images: Vec<u32> = rec.frames.values().flat_map(|f| f.image_ids()).collect();
        if images.len() != rec.images.len() {
            // Not every image in a frame (the writers refuse such a model): ids ascending.
            images = rec.images.keys().copied().collect();
        }
        ModelOrder { images, ..ModelOrder::sorted(rec) }
    }

    /// The order in which COLMAP 3.8 (libstdc++ build) writes a model it read in `self`'s order.
    pub fn colmap38_after_reading(&self) -> Self {
        let widen = |v: &[u32]| v.iter().map(|&x| x as u64).collect::<Vec<_>>();
        ModelOrder {
            cameras: order::colmap38_iteration_order(&widen(&self.cameras)).into_iter().map(|x| x as u32).collect(),
            images: order::colmap38_iteration_order(&widen(&self.images)).into_iter().map(|x| x as u32).collect(),
            points3d: order::colmap38_iteration_order(&self.points3d),
        }
    }
}

/// Normalizes a quaternion `(w, x, y, z)` exactly as COLMAP 3.8's `NormalizeQuaternion` does
/// (Eigen's SSE2 `norm()`: `sqrt((w² + y²) + (x² + z²))`, then a division per coefficient).
/// `None` for a zero or non-finite norm.
pub fn normalize_qvec(q: [f64; 4]) -> Option<[f64; 4]> {
    let [w, x, y, z] = q;
    let norm = ((w * w + y * y) + (x * x + z * z)).sqrt();
    (norm != 0.0 && norm.is_finite()).then(|| [w / norm, x / norm, y / norm, z / norm])
}

/// COLMAP's `(qw, qx, qy, qz), (tx, ty, tz)` to a rigid transform. The quaternion is normalized
/// as COLMAP 3.8 does when it reads a model, so values round-trip bit for bit through COLMAP.
pub fn qvec_to_rigid(q: [f64; 4], t: [f64; 3]) -> Result<Rigid3, String> {
    if !q.iter().chain(t.iter()).all(|v| v.is_finite()) {
        return Err(format!("pose must be finite numbers, found q = {q:?}, t = {t:?}"));
    }
    let [w, x, y, z] = normalize_qvec(q).ok_or_else(|| format!("quaternion {q:?} has no valid norm"))?;
    let rotation = UnitQuaternion::new_unchecked(Quaternion::new(w, x, y, z));
    Ok(Rigid3 { rotation, translation: Vector3::from(t) })
}

/// A rigid transform as COLMAP's `(qw, qx, qy, qz), (tx, ty, tz)`, the quaternion normalized
/// once more as COLMAP 3.8's writers do (so our read→write equals COLMAP's, bit for bit).
pub fn rigid_to_qvec(r: &Rigid3) -> ([f64; 4], [f64; 3]) {
    let q = r.rotation.quaternion();
    let raw = [q.w, q.i, q.j, q.k];
    (normalize_qvec(raw).unwrap_or(raw), [r.translation.x, r.translation.y, r.translation.z])
}

/// How far from 1 a stored quaternion's norm may be and still be kept as stored (COLMAP ≥ 3.12
/// keeps them; its own are unit to a few ulps). Beyond it the quaternion is normalized, since
/// the rest of this crate uses it as a rotation.
const RAW_QUATERNION_NORM_TOLERANCE: f64 = 1e-6;

/// A pose read from a file of `layout`: COLMAP 3.8 normalizes the quaternion, COLMAP ≥ 3.12
/// keeps the stored coefficients (bit for bit, so a round trip writes the same bytes).
pub fn qvec_to_pose(q: [f64; 4], t: [f64; 3], layout: ModelLayout) -> Result<Rigid3, String> {
    if layout == ModelLayout::Colmap38 {
        return qvec_to_rigid(q, t);
    }
    if !q.iter().chain(t.iter()).all(|v| v.is_finite()) {
        return Err(format!("pose must be finite numbers, found q = {q:?}, t = {t:?}"));
    }
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if norm == 0.0 || !norm.is_finite() {
        return Err(format!("quaternion {q:?} has no valid norm"));
    }
    if (norm - 1.0).abs() > RAW_QUATERNION_NORM_TOLERANCE {
        return qvec_to_rigid(q, t);
    }
    let [w, x, y, z] = q;
    Ok(Rigid3 { rotation: UnitQuaternion::new_unchecked(Quaternion::new(w, x, y, z)), translation: Vector3::from(t) })
}

/// A pose as written into a file of `layout` (see [`qvec_to_pose`]).
pub fn pose_to_qvec(r: &Rigid3, layout: ModelLayout) -> ([f64; 4], [f64; 3]) {
    match layout {
        ModelLayout::Colmap38 => rigid_to_qvec(r),
        ModelLayout::Colmap312 => {
            let q = r.rotation.quaternion();
            ([q.w, q.i, q.j, q.k], [r.translation.x, r.translation.y, r.translation.z])
        }
    }
}

const NAMES: [&str; 3] = ["cameras", "images", "points3D"];
/// The files COLMAP ≥ 3.12 adds.
const NEWER_NAMES: [&str; 2] = ["rigs", "frames"];

/// Which generation of files `dir` holds in `format`: COLMAP ≥ 3.12's when its `rigs` and
/// `frames` files (with the extension of `format`) are there, 3.8's when neither is; one without
/// the other is an error (COLMAP itself cannot read its images then).
pub fn detect_layout(dir: &Path, format: ModelFormat) -> Result<ModelLayout, ModelError> {
    let [rigs, frames] = NEWER_NAMES.map(|n| dir.join(format!("{n}.{}", format.ext())).is_file());
    match (rigs, frames) {
        (true, true) => Ok(ModelLayout::Colmap312),
        (false, false) => Ok(ModelLayout::Colmap38),
        (has_rigs, _) => {
            let (have, miss) = if has_rigs { ("rigs", "frames") } else { ("frames", "rigs") };
            Err(ModelError::NotAModel {
                path: dir.to_path_buf(),
                message: format!(
                    "incomplete COLMAP ≥ 3.12 model: {have}.{ext} is present but {miss}.{ext} is missing \
                     (a model of COLMAP 3.12 or newer has both; one of COLMAP 3.8–3.11 has neither)",
                    ext = format.ext()
                ),
            })
        }
    }
}

/// Which files `dir` holds (binary preferred when both are complete, as COLMAP does).
pub fn detect_format(dir: &Path) -> Result<ModelFormat, ModelError> {
    let complete = |f: ModelFormat| NAMES.iter().all(|n| dir.join(format!("{n}.{}", f.ext())).is_file());
    if complete(ModelFormat::Binary) {
        return Ok(ModelFormat::Binary);
    }
    if complete(ModelFormat::Text) {
        return Ok(ModelFormat::Text);
    }
    if !dir.is_dir() {
        return Err(ModelError::NotAModel { path: dir.to_path_buf(), message: "no such folder".into() });
    }
    let present: Vec<String> = ["bin", "txt"]
        .iter()
        .flat_map(|e| NAMES.iter().map(move |n| format!("{n}.{e}")))
        .filter(|f| dir.join(f).is_file())
        .collect();
    Err(ModelError::NotAModel {
        path: dir.to_path_buf(),
        message: if present.is_empty() {
            "not a COLMAP model folder: expected cameras, images and points3D as .bin or .txt".into()
        } else {
            format!(
                "incomplete COLMAP model: found only {}; expected cameras, images and points3D with the same extension",
                present.join(", ")
            )
        },
    })
}

fn open_raw(path: &Path) -> Result<(File, u64), ModelError> {
    let f = File::open(path).map_err(|e| ModelError::io(path, e))?;
    let len = f.metadata().map_err(|e| ModelError::io(path, e))?.len();
    Ok((f, len))
}

fn open(path: &Path) -> Result<(BufReader<File>, u64), ModelError> {
    let (f, len) = open_raw(path)?;
    Ok((BufReader::with_capacity(1 << 16, f), len))
}

/// Reads the model in `dir` (binary or text, detected).
pub fn read_model(dir: &Path) -> Result<Reconstruction, ModelError> {
    read_model_impl(dir, None)
}

/// Reads the model in `dir` and the order of the records in its files.
pub fn read_model_ordered(dir: &Path) -> Result<(Reconstruction, ModelOrder), ModelError> {
    let mut order = ModelOrder::default();
    let rec = read_model_impl(dir, Some(&mut order))?;
    Ok((rec, order))
}

fn read_model_impl(dir: &Path, mut order: Option<&mut ModelOrder>) -> Result<Reconstruction, ModelError> {
    let format = detect_format(dir)?;
    let layout = detect_layout(dir, format)?;
    let file = |n: &str| dir.join(format!("{n}.{}", format.ext()));
    let (rigs, frames) = match (layout, format) {
        (ModelLayout::Colmap38, _) => Default::default(),
        (ModelLayout::Colmap312, ModelFormat::Binary) => {
            let p = file("rigs");
            let (r, len) = open_raw(&p)?;
            let rigs = binary::read_rigs(r, len, &p)?;
            let p = file("frames");
            let (r, len) = open_raw(&p)?;
            (rigs, binary::read_frames(r, len, &p)?)
        }
        (ModelLayout::Colmap312, ModelFormat::Text) => {
            let p = file("rigs");
            let rigs = text::read_rigs(open(&p)?.0, &p)?;
            let p = file("frames");
            (rigs, text::read_frames(open(&p)?.0, &p)?)
        }
    };
    let (cameras, images, points3d) = match format {
        ModelFormat::Binary => {
            // The readers do their own large buffered reads: no `BufReader` in between.
            let p = file("cameras");
            let (r, len) = open_raw(&p)?;
            let cameras = binary::read_cameras(r, len, &p, order.as_deref_mut().map(|o| &mut o.cameras))?;
            let p = file("images");
            let (r, len) = open_raw(&p)?;
            let images = binary::read_images(r, len, &p, layout, order.as_deref_mut().map(|o| &mut o.images))?;
            let p = file("points3D");
            let (r, len) = open_raw(&p)?;
            // Tracks are checked against the images while their bytes are at hand, and the
            // point ids gathered for the 2D points' check, instead of a second pass.
            let mut check = PointsCheck::new(ImageLens::new(&images));
            let points = binary::read_points3d(r, len, &p, order.map(|o| &mut o.points3d), Some(&mut check))?;
            let mut rec = Reconstruction { cameras, images, points3d: points, layout, rigs, frames };
            check_references(&rec, &file("images"), &file("points3D"), Some(check))?;
            layout::check_rigs_and_frames(&mut rec, &file("rigs"), &file("frames"), &file("images"))?;
            return Ok(rec);
        }
        ModelFormat::Text => {
            let p = file("cameras");
            let cameras = text::read_cameras(open(&p)?.0, &p, order.as_deref_mut().map(|o| &mut o.cameras))?;
            let p = file("images");
            let images = text::read_images(open(&p)?.0, &p, layout, order.as_deref_mut().map(|o| &mut o.images))?;
            let p = file("points3D");
            let points = text::read_points3d(open(&p)?.0, &p, order.map(|o| &mut o.points3d))?;
            (cameras, images, points)
        }
    };
    let mut rec = Reconstruction { cameras, images, points3d, layout, rigs, frames };
    check_references(&rec, &file("images"), &file("points3D"), None)?;
    layout::check_rigs_and_frames(&mut rec, &file("rigs"), &file("frames"), &file("images"))?;
    Ok(rec)
}

/// Reference checks done by the binary points3D reader as it goes: each track element against
/// the images (the failure with the smallest point id is kept, as a pass in id order would
/// report it), and the set of point ids (a bitmap while they are dense).
pub(crate) struct PointsCheck {
    lens: ImageLens,
    bad_track: Option<(u64, TrackElement)>,
    bits: Vec<u64>,
    bits_limit: u64,
    all_in_bits: bool,
}

impl PointsCheck {
    fn new(lens: ImageLens) -> Self {
        PointsCheck { lens, bad_track: None, bits: Vec::new(), bits_limit: 0, all_in_bits: true }
    }

    /// The file declares `n` points (already checked against its length).
    pub(crate) fn expect(&mut self, n: u64) {
        self.bits_limit = n.saturating_mul(64).saturating_add(1 << 20);
    }

    #[inline]
    pub(crate) fn point(&mut self, id: u64, track: &[TrackElement]) {
        if id <= self.bits_limit {
            let w = (id / 64) as usize;
            if w >= self.bits.len() {
                self.bits.resize(w + 1, 0);
            }
            self.bits[w] |= 1 << (id % 64);
        } else {
            self.all_in_bits = false;
        }
        if let Some(t) = track.iter().find(|t| !self.lens.has(t.image_id, t.point2d_idx))
            && self.bad_track.is_none_or(|(min, _)| id < min)
        {
            self.bad_track = Some((id, *t));
        }
    }
}

/// Membership of ids: a bitmap when the ids are dense enough (COLMAP's are), else the map.
enum IdSet<'a, V> {
    Bits(Vec<u64>),
    Map(&'a std::collections::BTreeMap<u64, V>),
}

impl<'a, V> IdSet<'a, V> {
    fn new(map: &'a std::collections::BTreeMap<u64, V>) -> Self {
        match map.keys().next_back() {
            Some(&max) if max <= 64 * map.len() as u64 + (1 << 20) => {
                let mut bits = vec![0u64; (max / 64 + 1) as usize];
                for &k in map.keys() {
                    bits[(k / 64) as usize] |= 1 << (k % 64);
                }
                IdSet::Bits(bits)
            }
            _ => IdSet::Map(map),
        }
    }
    fn contains(&self, k: u64) -> bool {
        match self {
            IdSet::Bits(b) => b.get((k / 64) as usize).is_some_and(|w| w & (1 << (k % 64)) != 0),
            IdSet::Map(m) => m.contains_key(&k),
        }
    }
}

/// Number of 2D points per image id: a table indexed by id when the ids are dense enough
/// (COLMAP's are), else a sorted table (binary search stays in cache).
enum ImageLens {
    /// `table[id]` = number of 2D points + 1, 0 for no such image.
    Dense(Vec<u64>),
    Sorted(Vec<(u32, u64)>),
}

impl ImageLens {
    fn new(images: &std::collections::BTreeMap<u32, Image>) -> Self {
        match images.keys().next_back() {
            Some(&max) if (max as u64) <= 16 * images.len() as u64 + 4096 => {
                let mut table = vec![0u64; max as usize + 1];
                for im in images.values() {
                    table[im.id as usize] = im.points2d.len() as u64 + 1;
                }
                ImageLens::Dense(table)
            }
            _ => ImageLens::Sorted(images.values().map(|im| (im.id, im.points2d.len() as u64)).collect()),
        }
    }

    #[inline]
    fn has(&self, image_id: u32, point2d_idx: u32) -> bool {
        match self {
            ImageLens::Dense(t) => t.get(image_id as usize).is_some_and(|&n| (point2d_idx as u64) + 1 < n),
            ImageLens::Sorted(v) => {
                v.binary_search_by_key(&image_id, |&(id, _)| id).is_ok_and(|i| (point2d_idx as u64) < v[i].1)
            }
        }
    }
}

/// Cross-references: each image's camera exists; each track element names an existing image
/// and 2D point; each 2D point's 3D point exists. Linear time with cache-friendly lookups.
/// `pre`: what the reader already checked and collected (see [`PointsCheck`]).
fn check_references(
    rec: &Reconstruction,
    images_path: &Path,
    points_path: &Path,
    pre: Option<PointsCheck>,
) -> Result<(), ModelError> {
    let invalid = |path: &Path, record: String, message: String| ModelError::Invalid {
        path: path.to_path_buf(),
        location: "after reading".into(),
        record,
        message,
    };
    let track_err = |id: u64, t: &TrackElement| {
        invalid(
            points_path,
            format!("point3D id {id}"),
            format!(
                "track element (image {}, 2D point {}) does not exist in the images file",
                t.image_id, t.point2d_idx
            ),
        )
    };
    let (points, bad_track) = match pre {
        Some(c) if c.all_in_bits => (IdSet::Bits(c.bits), Some(c.bad_track)),
        Some(c) => (IdSet::Map(&rec.points3d), Some(c.bad_track)),
        None => (IdSet::new(&rec.points3d), None),
    };
    for im in rec.images.values() {
        if !rec.cameras.contains_key(&im.camera_id) {
            return Err(invalid(
                images_path,
                format!("image id {} ({})", im.id, im.name),
                format!("camera id {} is not in the cameras file", im.camera_id),
            ));
        }
        for (k, p) in im.points2d.iter().enumerate() {
            if let Some(pid) = p.point3d()
                && !points.contains(pid)
            {
                return Err(invalid(
                    images_path,
                    format!("image id {} ({}), 2D point {k}", im.id, im.name),
                    format!("point3D id {pid} is not in the points3D file"),
                ));
            }
        }
    }
    if let Some(bad) = bad_track {
        return match bad {
            Some((id, t)) => Err(track_err(id, &t)),
            None => Ok(()),
        };
    }
    let lens = ImageLens::new(&rec.images);
    for p in rec.points3d.values() {
        if let Some(t) = p.track.iter().find(|t| !lens.has(t.image_id, t.point2d_idx)) {
            return Err(track_err(p.id, t));
        }
    }
    Ok(())
}

/// Reads every reconstruction under `dir`: a model folder gives one entry (named after the
/// folder); a `sparse/` folder gives its numbered sub-models `0`, `1`, … in numeric order.
pub fn read_sparse(dir: &Path) -> Result<Vec<(String, Reconstruction)>, ModelError> {
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| ".".into());
    if detect_format(dir).is_ok() {
        return Ok(vec![(name, read_model(dir)?)]);
    }
    let mut subs: Vec<(u64, String, PathBuf)> = Vec::new();
    let entries = std::fs::read_dir(dir).map_err(|e| ModelError::io(dir, e))?;
    for entry in entries {
        let entry = entry.map_err(|e| ModelError::io(dir, e))?;
        let n = entry.file_name().to_string_lossy().into_owned();
        if let Ok(k) = n.parse::<u64>()
            && entry.path().is_dir()
        {
            subs.push((k, n, entry.path()));
        }
    }
    if subs.is_empty() {
        return Err(ModelError::NotAModel {
            path: dir.to_path_buf(),
            message: "neither a COLMAP model folder (cameras/images/points3D .bin or .txt) nor a sparse folder \
                      with numbered sub-models (0, 1, …)"
                .into(),
        });
    }
    subs.sort();
    subs.into_iter().map(|(_, n, p)| Ok((n, read_model(&p)?))).collect()
}

/// Checks everything a writer needs, so that writing can only fail on I/O.
fn validate_for_write(rec: &Reconstruction, dir: &Path, format: ModelFormat) -> Result<(), ModelError> {
    let bad = |file: &str, record: String, message: String| ModelError::Unwritable {
        path: dir.join(format!("{file}.{}", format.ext())),
        record,
        message,
    };
    for (id, c) in &rec.cameras {
        if c.id != *id {
            return Err(bad("cameras", format!("camera id {id}"), format!("stored under id {id} but says {}", c.id)));
        }
        if !c.params_valid() {
            return Err(bad(
                "cameras",
                format!("camera id {id}"),
                format!("{} needs {} parameters, has {}", c.model, c.model.num_params(), c.params.len()),
            ));
        }
        if c.params.iter().any(|v| !v.is_finite()) {
            return Err(bad("cameras", format!("camera id {id}"), format!("non-finite parameter in {:?}", c.params)));
        }
    }
    for (id, im) in &rec.images {
        let record = || format!("image id {id} ({})", im.name);
        if im.id != *id {
            return Err(bad("images", record(), format!("stored under id {id} but says {}", im.id)));
        }
        if im.name.is_empty() || im.name.contains('\0') {
            return Err(bad("images", record(), "an image name must be non-empty and contain no NUL byte".into()));
        }
        if format == ModelFormat::Text && im.name.chars().any(|c| c.is_whitespace()) {
            return Err(bad("images", record(), "images.txt cannot store an image name containing whitespace".into()));
        }
        let (q, t) = rigid_to_qvec(&im.cam_from_world);
        if !q.iter().chain(t.iter()).all(|v| v.is_finite()) {
            return Err(bad("images", record(), "non-finite pose".into()));
        }
        if let Some(k) = im.points2d.iter().position(|p| !(p.xy.x.is_finite() && p.xy.y.is_finite())) {
            return Err(bad("images", record(), format!("2D point {k} has non-finite coordinates")));
        }
    }
    for (id, p) in &rec.points3d {
        if p.id != *id {
            return Err(bad("points3D", format!("point3D id {id}"), format!("stored under id {id} but says {}", p.id)));
        }
        if !(p.xyz.iter().all(|v| v.is_finite()) && p.error.is_finite()) {
            return Err(bad("points3D", format!("point3D id {id}"), "non-finite position or error".into()));
        }
    }
    Ok(())
}

fn check_order(rec: &Reconstruction, order: &ModelOrder, dir: &Path) -> Result<(), ModelError> {
    fn same<K: Ord + Copy + std::fmt::Display, V>(
        ids: &[K],
        map: &std::collections::BTreeMap<K, V>,
        what: &str,
        dir: &Path,
    ) -> Result<(), ModelError> {
        let mut sorted = ids.to_vec();
        sorted.sort_unstable();
        if sorted.len() != map.len() || !sorted.iter().zip(map.keys()).all(|(a, b)| a == b) {
            return Err(ModelError::Unwritable {
                path: dir.to_path_buf(),
                record: format!("{what} order"),
                message: format!("the given order is not a permutation of the {} {what} ids", map.len()),
            });
        }
        Ok(())
    }
    same(&order.cameras, &rec.cameras, "camera", dir)?;
    same(&order.images, &rec.images, "image", dir)?;
    same(&order.points3d, &rec.points3d, "point3D", dir)
}

fn write_file(
    path: &Path,
    f: impl FnOnce(&mut std::io::BufWriter<&mut File>) -> std::io::Result<()>,
) -> Result<(), ModelError> {
    crate::io_util::write_atomic(path, f).map_err(|e| ModelError::io(path, e))
}

/// Writes `rec` into `dir` as `cameras.bin`, `images.bin`, `points3D.bin` (records by id).
pub fn write_model_bin(rec: &Reconstruction, dir: &Path) -> Result<(), ModelError> {
    write_model(rec, dir, ModelFormat::Binary, None)
}

/// Writes `rec` into `dir` as `cameras.txt`, `images.txt`, `points3D.txt` (records by id).
pub fn write_model_txt(rec: &Reconstruction, dir: &Path) -> Result<(), ModelError> {
    write_model(rec, dir, ModelFormat::Text, None)
}

/// Writes `rec` in `format` and in its own [`Reconstruction::layout`], records in `order` (when
/// `None`: ids ascending, and for COLMAP ≥ 3.12's layout images frame by frame as that version
/// writes them). Rigs and frames are always written by id, as COLMAP does.
pub fn write_model(
    rec: &Reconstruction,
    dir: &Path,
    format: ModelFormat,
    order: Option<&ModelOrder>,
) -> Result<(), ModelError> {
    validate_for_write(rec, dir, format)?;
    let layout = rec.layout;
    if layout == ModelLayout::Colmap312 {
        layout::check_for_write(rec, dir, format.ext())?;
    }
    if let Some(o) = order {
        check_order(rec, o, dir)?;
    }
    let default_order;
    let order = match (order, layout) {
        (Some(o), _) => Some(o),
        (None, ModelLayout::Colmap38) => None,
        (None, ModelLayout::Colmap312) => {
            default_order = ModelOrder::colmap312(rec);
            Some(&default_order)
        }
    };
    std::fs::create_dir_all(dir).map_err(|e| ModelError::io(dir, e))?;
    let path = |n: &str| dir.join(format!("{n}.{}", format.ext()));
    macro_rules! records {
        ($map:expr, $ids:ident) => {
            match order {
                Some(o) => Box::new(o.$ids.iter().map(|id| &$map[id])) as Box<dyn ExactSizeIterator<Item = _>>,
                None => Box::new($map.values()),
            }
        };
    }
    match format {
        ModelFormat::Binary => {
            if layout == ModelLayout::Colmap312 {
                write_file(&path("rigs"), |w| binary::write_rigs(w, rec.rigs.values()))?;
                write_file(&path("frames"), |w| binary::write_frames(w, rec.frames.values()))?;
            }
            // points3D.bin on a second thread (the files are independent and about equally big);
            // errors are reported in file order.
            let (first, points) = std::thread::scope(|s| {
                let points = s.spawn(|| {
                    write_file(&path("points3D"), |w| binary::write_points3d(w, records!(rec.points3d, points3d)))
                });
                let first = write_file(&path("cameras"), |w| binary::write_cameras(w, records!(rec.cameras, cameras)))
                    .and_then(|()| {
                        write_file(&path("images"), |w| binary::write_images(w, records!(rec.images, images), layout))
                    });
                (first, points.join())
            });
            first?;
            points.unwrap_or_else(|p| std::panic::resume_unwind(p))?;
        }
        ModelFormat::Text => {
            let stats = rec.stats();
            if layout == ModelLayout::Colmap312 {
                write_file(&path("rigs"), |w| text::write_rigs(w, rec.rigs.values()))?;
            }
            write_file(&path("cameras"), |w| text::write_cameras(w, records!(rec.cameras, cameras)))?;
            if layout == ModelLayout::Colmap312 {
                write_file(&path("frames"), |w| text::write_frames(w, rec.frames.values()))?;
            }
            write_file(&path("images"), |w| {
                text::write_images(w, records!(rec.images, images), stats.mean_observations_per_image, layout)
            })?;
            write_file(&path("points3D"), |w| {
                text::write_points3d(w, records!(rec.points3d, points3d), stats.mean_track_length)
            })?;
        }
    }
    if layout == ModelLayout::Colmap38 {
        // A folder that held a COLMAP ≥ 3.12 model would otherwise be read as one again.
        for n in NEWER_NAMES {
            let p = path(n);
            if p.is_file() {
                std::fs::remove_file(&p).map_err(|e| ModelError::io(&p, e))?;
            }
        }
    }
    Ok(())
}
