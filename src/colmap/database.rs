//! COLMAP's `database.db` (SQLite), opened read-only (the writes are [`write_camera`],
//! [`clear_undefined_descriptors`] and the window copies of [`write_subset`]): cameras, images
//! (id ↔ name), keypoints (f32, N×2/4/6), descriptors (u8, N×128), raw matches and two-view geometries (u32 N×2 blobs,
//! `config`, F/E/H), addressed by `pair_id = min·2147483647 + max`. Columns are selected by
//! name, so the extra columns and tables of newer COLMAP versions are ignored; a SQLite file
//! without COLMAP's tables is rejected with a message saying so.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3, Vector4};
use rusqlite::{Connection, OpenFlags, OptionalExtension};
use serde::Serialize;

use crate::colmap::camera_models::CameraModel;
use crate::colmap::model::Camera;

/// COLMAP's largest image id + 1, the multiplier of [`pair_id`].
pub const MAX_IMAGE_ID: u64 = 2_147_483_647;

/// `pair_id` of two image ids, in either order (COLMAP puts the smaller id first).
pub fn pair_id(a: u32, b: u32) -> u64 {
    let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
    lo as u64 * MAX_IMAGE_ID + hi as u64
}

/// The two image ids `(smaller, larger)` of a `pair_id`.
pub fn pair_from_id(pair_id: u64) -> (u32, u32) {
    ((pair_id / MAX_IMAGE_ID) as u32, (pair_id % MAX_IMAGE_ID) as u32)
}

#[derive(Debug, thiserror::Error)]
pub enum DatabaseError {
    #[error("{}: cannot open as a SQLite database: {source}", path.display())]
    Open {
        path: PathBuf,
        #[source]
        source: rusqlite::Error,
    },
    #[error("{}: not a COLMAP database: {message}", path.display())]
    NotColmap { path: PathBuf, message: String },
    #[error("{}: {what}: {source}", path.display())]
    Sql {
        path: PathBuf,
        what: String,
        #[source]
        source: rusqlite::Error,
    },
    #[error("{}: table {table}, {record}: {message}", path.display())]
    Invalid { path: PathBuf, table: &'static str, record: String, message: String },
}

/// A row of `images`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct DbImage {
    pub id: u32,
    pub name: String,
    pub camera_id: u32,
}

/// Keypoints of one image: `rows × cols` f32, row-major; `cols` is 2 (x, y), 4 (x, y, scale,
/// orientation) or 6 (x, y, a11, a12, a21, a22).
#[derive(Clone, Debug, PartialEq)]
pub struct Keypoints {
    pub cols: usize,
    pub data: Vec<f32>,
}

impl Keypoints {
    pub fn len(&self) -> usize {
        self.data.len().checked_div(self.cols).unwrap_or(0)
    }
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
    /// `(x, y)` of keypoint `i`.
    pub fn xy(&self, i: usize) -> (f32, f32) {
        (self.data[i * self.cols], self.data[i * self.cols + 1])
    }
}

/// Descriptors of one image: `rows × cols` u8 (cols = 128 for SIFT), row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Descriptors {
    pub cols: usize,
    pub data: Vec<u8>,
}

impl Descriptors {
    pub fn len(&self) -> usize {
        self.data.len().checked_div(self.cols).unwrap_or(0)
    }
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
}

/// A verified pair from `two_view_geometries`, oriented as requested (`image_id1 → image_id2`).
#[derive(Clone, Debug, PartialEq)]
pub struct TwoViewGeometry {
    /// COLMAP's `TwoViewGeometry::ConfigurationType` (0 undefined, 1 degenerate, 2 calibrated,
    /// 3 uncalibrated, 4 planar, 5 panoramic, 6 planar or panoramic, 7 watermark, 8 multiple).
    pub config: i64,
    /// Inlier matches `[index in image 1, index in image 2]`.
    pub inliers: Vec<[u32; 2]>,
    pub f: Option<Matrix3<f64>>,
    pub e: Option<Matrix3<f64>>,
    pub h: Option<Matrix3<f64>>,
    pub qvec: Option<Vector4<f64>>,
    pub tvec: Option<Vector3<f64>>,
}

/// Per-pair counts, without the blobs.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct PairCount {
    pub image_id1: u32,
    pub image_id2: u32,
    pub rows: usize,
    /// `config` for two-view geometries; 0 for raw matches.
    pub config: i64,
}

/// What `inspect` prints for a database.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DatabaseStats {
    pub cameras: usize,
    pub images: usize,
    pub keypoints_total: u64,
    /// Over all images (an image without a keypoints row counts as 0).
    pub keypoints_mean: f64,
    pub keypoints_min: u64,
    /// Pairs with at least one raw match.
    pub matched_pairs: usize,
    /// Pairs with at least one inlier match in `two_view_geometries`.
    pub verified_pairs: usize,
    pub mean_inliers_per_verified_pair: f64,
    /// Images that are in no verified pair.
    pub images_without_verified_pair: usize,
}

pub struct Database {
    conn: Connection,
    path: PathBuf,
    user_version: i64,
}

const REQUIRED: [(&str, &[&str]); 6] = [
    ("cameras", &["camera_id", "model", "width", "height", "params"]),
    ("images", &["image_id", "name", "camera_id"]),
    ("keypoints", &["image_id", "rows", "cols", "data"]),
    ("descriptors", &["image_id", "rows", "cols", "data"]),
    ("matches", &["pair_id", "rows", "cols", "data"]),
    ("two_view_geometries", &["pair_id", "rows", "cols", "data", "config"]),
];

impl Database {
    /// Opens `path` read-only and checks that it has COLMAP's tables and columns.
    pub fn open(path: &Path) -> Result<Self, DatabaseError> {
        let path = path.to_path_buf();
        if !path.is_file() {
            return Err(DatabaseError::Open {
                path: path.clone(),
                source: rusqlite::Error::SqliteFailure(
                    rusqlite::ffi::Error::new(rusqlite::ffi::SQLITE_CANTOPEN),
                    Some("no such file".into()),
                ),
            });
        }
        let conn = Connection::open_with_flags(
            &path,
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX | OpenFlags::SQLITE_OPEN_URI,
        )
        .map_err(|source| DatabaseError::Open { path: path.clone(), source })?;
        let tables: Vec<String> = (|| {
            let mut st = conn.prepare("SELECT name FROM sqlite_master WHERE type = 'table'")?;
            st.query_map([], |r| r.get::<_, String>(0))?.collect::<Result<Vec<_>, _>>()
        })()
        .map_err(|source| match source {
            rusqlite::Error::SqliteFailure(e, _) if e.code == rusqlite::ErrorCode::NotADatabase => {
                DatabaseError::NotColmap { path: path.clone(), message: "the file is not a SQLite database".into() }
            }
            source => DatabaseError::Sql { path: path.clone(), what: "listing tables".into(), source },
        })?;
        let missing: Vec<&str> = REQUIRED.iter().map(|(t, _)| *t).filter(|t| !tables.iter().any(|x| x == t)).collect();
        if !missing.is_empty() {
            return Err(DatabaseError::NotColmap {
                path,
                message: format!(
                    "missing table(s) {} (found: {})",
                    missing.join(", "),
                    if tables.is_empty() { "none".to_string() } else { tables.join(", ") }
                ),
            });
        }
        for (table, cols) in REQUIRED {
            let have: Vec<String> = (|| {
                let mut st = conn.prepare(&format!("PRAGMA table_info({table})"))?;
                st.query_map([], |r| r.get::<_, String>(1))?.collect::<Result<Vec<_>, _>>()
            })()
            .map_err(|source| DatabaseError::Sql {
                path: path.clone(),
                what: format!("columns of {table}"),
                source,
            })?;
            let missing: Vec<&str> = cols.iter().copied().filter(|c| !have.iter().any(|h| h == c)).collect();
            if !missing.is_empty() {
                return Err(DatabaseError::NotColmap {
                    path,
                    message: format!("table {table} lacks column(s) {}", missing.join(", ")),
                });
            }
        }
        let user_version = conn.query_row("PRAGMA user_version", [], |r| r.get(0)).unwrap_or(0);
        Ok(Database { conn, path, user_version })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// `PRAGMA user_version` (3800 for COLMAP 3.8; 0 for older versions).
    pub fn user_version(&self) -> i64 {
        self.user_version
    }

    fn sql(&self, what: &str) -> impl Fn(rusqlite::Error) -> DatabaseError + '_ {
        let what = what.to_string();
        move |source| DatabaseError::Sql { path: self.path.clone(), what: what.clone(), source }
    }

    fn invalid(&self, table: &'static str, record: String, message: String) -> DatabaseError {
        DatabaseError::Invalid { path: self.path.clone(), table, record, message }
    }

    fn id_u32(&self, table: &'static str, what: &str, v: i64) -> Result<u32, DatabaseError> {
        u32::try_from(v).map_err(|_| self.invalid(table, format!("{what} {v}"), "id out of range".into()))
    }

    pub fn cameras(&self) -> Result<BTreeMap<u32, Camera>, DatabaseError> {
        let mut st = self
            .conn
            .prepare("SELECT camera_id, model, width, height, params FROM cameras")
            .map_err(self.sql("reading cameras"))?;
        let rows = st
            .query_map([], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, i64>(1)?,
                    r.get::<_, i64>(2)?,
                    r.get::<_, i64>(3)?,
                    r.get::<_, Option<Vec<u8>>>(4)?,
                ))
            })
            .map_err(self.sql("reading cameras"))?;
        let mut out = BTreeMap::new();
        for row in rows {
            let (id, model, width, height, params) = row.map_err(self.sql("reading cameras"))?;
            let rec = format!("camera_id {id}");
            let id = self.id_u32("cameras", "camera_id", id)?;
            let model = i32::try_from(model)
                .ok()
                .and_then(CameraModel::from_id)
                .ok_or_else(|| self.invalid("cameras", rec.clone(), format!("unknown camera model id {model}")))?;
            let params = params.unwrap_or_default();
            if params.len() != 8 * model.num_params() {
                return Err(self.invalid(
                    "cameras",
                    rec,
                    format!(
                        "{model} needs {} f64 parameters ({} bytes), blob has {} bytes",
                        model.num_params(),
                        8 * model.num_params(),
                        params.len()
                    ),
                ));
            }
            let params = params.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect();
            let (width, height) = (width.max(0) as u64, height.max(0) as u64);
            out.insert(id, Camera { id, model, width, height, params });
        }
        Ok(out)
    }

    /// All images, by id.
    pub fn images(&self) -> Result<Vec<DbImage>, DatabaseError> {
        let mut st = self
            .conn
            .prepare("SELECT image_id, name, camera_id FROM images ORDER BY image_id")
            .map_err(self.sql("reading images"))?;
        let rows = st
            .query_map([], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, String>(1)?, r.get::<_, i64>(2)?)))
            .map_err(self.sql("reading images"))?;
        let mut out = Vec::new();
        for row in rows {
            let (id, name, camera_id) = row.map_err(self.sql("reading images"))?;
            out.push(DbImage {
                id: self.id_u32("images", "image_id", id)?,
                name,
                camera_id: self.id_u32("images", "camera_id", camera_id)?,
            });
        }
        Ok(out)
    }

    /// Image name → id.
    pub fn image_ids_by_name(&self) -> Result<BTreeMap<String, u32>, DatabaseError> {
        Ok(self.images()?.into_iter().map(|i| (i.name, i.id)).collect())
    }

    /// Checks a `rows × cols` blob of `elem`-byte values; returns (rows, cols).
    fn blob_shape(
        &self,
        table: &'static str,
        record: &str,
        rows: i64,
        cols: i64,
        blob_len: usize,
        elem: usize,
    ) -> Result<(usize, usize), DatabaseError> {
        let (Ok(r), Ok(c)) = (usize::try_from(rows), usize::try_from(cols)) else {
            return Err(self.invalid(table, record.into(), format!("negative shape {rows} × {cols}")));
        };
        if r.checked_mul(c).and_then(|n| n.checked_mul(elem)) != Some(blob_len) {
            return Err(self.invalid(
                table,
                record.into(),
                format!("shape {rows} × {cols} of {elem}-byte values does not match the {blob_len}-byte blob"),
            ));
        }
        Ok((r, c))
    }

    fn matrix_blob(
        &self,
        table: &'static str,
        record: &str,
        id: i64,
        key: &str,
    ) -> Result<Option<(i64, i64, Vec<u8>)>, DatabaseError> {
        let q = format!("SELECT rows, cols, data FROM {table} WHERE {key} = ?1");
        self.conn
            .query_row(&q, [id], |r| {
                Ok((r.get::<_, i64>(0)?, r.get::<_, i64>(1)?, r.get::<_, Option<Vec<u8>>>(2)?.unwrap_or_default()))
            })
            .optional()
            .map_err(self.sql(&format!("reading {table} for {record}")))
    }

    /// Keypoints of `image_id` (`None` without a row).
    pub fn keypoints(&self, image_id: u32) -> Result<Option<Keypoints>, DatabaseError> {
        let rec = format!("image_id {image_id}");
        let Some((rows, cols, data)) = self.matrix_blob("keypoints", &rec, image_id as i64, "image_id")? else {
            return Ok(None);
        };
        let (r, c) = self.blob_shape("keypoints", &rec, rows, cols, data.len(), 4)?;
        if r > 0 && ![2, 4, 6].contains(&c) {
            return Err(self.invalid("keypoints", rec, format!("{c} columns (expected 2, 4 or 6)")));
        }
        let data = data.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect();
        Ok(Some(Keypoints { cols: c, data }))
    }

    /// Descriptors of `image_id` (`None` without a row).
    pub fn descriptors(&self, image_id: u32) -> Result<Option<Descriptors>, DatabaseError> {
        let rec = format!("image_id {image_id}");
        let Some((rows, cols, data)) = self.matrix_blob("descriptors", &rec, image_id as i64, "image_id")? else {
            return Ok(None);
        };
        let (_, c) = self.blob_shape("descriptors", &rec, rows, cols, data.len(), 1)?;
        Ok(Some(Descriptors { cols: c, data }))
    }

    fn pair_blob(&self, table: &'static str, a: u32, b: u32) -> Result<Option<Vec<[u32; 2]>>, DatabaseError> {
        let rec = format!("pair ({a}, {b}), pair_id {}", pair_id(a, b));
        let Some((rows, cols, data)) = self.matrix_blob(table, &rec, pair_id(a, b) as i64, "pair_id")? else {
            return Ok(None);
        };
        let (r, c) = self.blob_shape(table, &rec, rows, cols, data.len(), 4)?;
        if r > 0 && c != 2 {
            return Err(self.invalid(table, rec, format!("{c} columns (expected 2)")));
        }
        let swap = a > b;
        Ok(Some(
            data.chunks_exact(8)
                .map(|m| {
                    let i = u32::from_le_bytes(m[0..4].try_into().unwrap());
                    let j = u32::from_le_bytes(m[4..8].try_into().unwrap());
                    if swap { [j, i] } else { [i, j] }
                })
                .collect(),
        ))
    }

    /// Raw matches between `a` and `b`, as `[index in a, index in b]` (either order of ids).
    pub fn matches(&self, a: u32, b: u32) -> Result<Option<Vec<[u32; 2]>>, DatabaseError> {
        self.pair_blob("matches", a, b)
    }

    /// The verified geometry of `a → b` (either order of ids; for `a > b` the matches are
    /// swapped, F and E transposed and H inverted, as COLMAP does).
    pub fn two_view_geometry(&self, a: u32, b: u32) -> Result<Option<TwoViewGeometry>, DatabaseError> {
        let Some(inliers) = self.pair_blob("two_view_geometries", a, b)? else {
            return Ok(None);
        };
        let pid = pair_id(a, b) as i64;
        let rec = format!("pair ({a}, {b}), pair_id {pid}");
        let have: Vec<String> = {
            let mut st = self.conn.prepare("PRAGMA table_info(two_view_geometries)").map_err(self.sql("columns"))?;
            st.query_map([], |r| r.get::<_, String>(1)).map_err(self.sql("columns"))?.filter_map(Result::ok).collect()
        };
        let config: i64 = self
            .conn
            .query_row("SELECT config FROM two_view_geometries WHERE pair_id = ?1", [pid], |r| r.get(0))
            .map_err(self.sql(&format!("reading config of {rec}")))?;
        let blob = |col: &str, n: usize| -> Result<Option<Vec<f64>>, DatabaseError> {
            if !have.iter().any(|h| h == col) {
                return Ok(None);
            }
            let v: Option<Vec<u8>> = self
                .conn
                .query_row(&format!("SELECT {col} FROM two_view_geometries WHERE pair_id = ?1"), [pid], |r| r.get(0))
                .map_err(self.sql(&format!("reading {col} of {rec}")))?;
            match v {
                None => Ok(None),
                Some(b) if b.is_empty() => Ok(None),
                Some(b) if b.len() == 8 * n => {
                    Ok(Some(b.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect()))
                }
                Some(b) => Err(self.invalid(
                    "two_view_geometries",
                    rec.clone(),
                    format!("{col} has {} bytes (expected {} f64)", b.len(), n),
                )),
            }
        };
        // COLMAP stores F, E, H row-major.
        let mat = |v: Option<Vec<f64>>| v.map(|v| Matrix3::from_row_slice(&v));
        let (mut f, mut e, mut h) = (mat(blob("F", 9)?), mat(blob("E", 9)?), mat(blob("H", 9)?));
        let mut qvec = blob("qvec", 4)?.map(|v| Vector4::from_column_slice(&v));
        let mut tvec = blob("tvec", 3)?.map(|v| Vector3::from_column_slice(&v));
        if a > b {
            f = f.map(|m| m.transpose());
            e = e.map(|m| m.transpose());
            h = h.and_then(|m| m.try_inverse());
            // Relative pose b→a to a→b: q⁻¹, −R⁻¹t.
            if let (Some(q), Some(t)) = (qvec, tvec) {
                let uq = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]));
                let inv = uq.inverse();
                let ti = -(inv * t);
                qvec = Some(Vector4::new(inv.w, inv.i, inv.j, inv.k));
                tvec = Some(ti);
            }
        }
        Ok(Some(TwoViewGeometry { config, inliers, f, e, h, qvec, tvec }))
    }

    /// Number of keypoints per image id (from the `rows` column, without reading blobs).
    pub fn keypoint_counts(&self) -> Result<BTreeMap<u32, u64>, DatabaseError> {
        let mut st =
            self.conn.prepare("SELECT image_id, rows FROM keypoints").map_err(self.sql("reading keypoints"))?;
        let rows = st
            .query_map([], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, i64>(1)?)))
            .map_err(self.sql("reading keypoints"))?;
        let mut out = BTreeMap::new();
        for row in rows {
            let (id, n) = row.map_err(self.sql("reading keypoints"))?;
            out.insert(self.id_u32("keypoints", "image_id", id)?, n.max(0) as u64);
        }
        Ok(out)
    }

    fn pair_counts(&self, table: &'static str, with_config: bool) -> Result<Vec<PairCount>, DatabaseError> {
        let q = if with_config {
            format!("SELECT pair_id, rows, config FROM {table}")
        } else {
            format!("SELECT pair_id, rows, 0 FROM {table}")
        };
        let mut st = self.conn.prepare(&q).map_err(self.sql(&format!("reading {table}")))?;
        let rows = st
            .query_map([], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, i64>(1)?, r.get::<_, i64>(2)?)))
            .map_err(self.sql(&format!("reading {table}")))?;
        let mut out = Vec::new();
        for row in rows {
            let (pid, n, config) = row.map_err(self.sql(&format!("reading {table}")))?;
            let (image_id1, image_id2) = pair_from_id(pid.max(0) as u64);
            out.push(PairCount { image_id1, image_id2, rows: n.max(0) as usize, config });
        }
        Ok(out)
    }

    /// Every row of `matches`: the pair and its number of raw matches.
    pub fn match_counts(&self) -> Result<Vec<PairCount>, DatabaseError> {
        self.pair_counts("matches", false)
    }

    /// Every row of `two_view_geometries`: the pair, its number of inliers and `config`.
    pub fn two_view_geometry_counts(&self) -> Result<Vec<PairCount>, DatabaseError> {
        self.pair_counts("two_view_geometries", true)
    }

    /// The numbers `inspect` prints.
    pub fn stats(&self) -> Result<DatabaseStats, DatabaseError> {
        let cameras: i64 = self
            .conn
            .query_row("SELECT COUNT(*) FROM cameras", [], |r| r.get(0))
            .map_err(self.sql("counting cameras"))?;
        let images = self.images()?;
        let kp = self.keypoint_counts()?;
        let per_image: Vec<u64> = images.iter().map(|im| kp.get(&im.id).copied().unwrap_or(0)).collect();
        let keypoints_total: u64 = per_image.iter().sum();
        let matched_pairs = self.match_counts()?.iter().filter(|p| p.rows > 0).count();
        let verified: Vec<PairCount> = self.two_view_geometry_counts()?.into_iter().filter(|p| p.rows > 0).collect();
        let mut in_pair = std::collections::BTreeSet::new();
        for p in &verified {
            in_pair.insert(p.image_id1);
            in_pair.insert(p.image_id2);
        }
        let inliers: usize = verified.iter().map(|p| p.rows).sum();
        Ok(DatabaseStats {
            cameras: cameras as usize,
            images: images.len(),
            keypoints_total,
            keypoints_mean: if images.is_empty() { 0.0 } else { keypoints_total as f64 / images.len() as f64 },
            keypoints_min: per_image.iter().copied().min().unwrap_or(0),
            matched_pairs,
            verified_pairs: verified.len(),
            mean_inliers_per_verified_pair: if verified.is_empty() {
                0.0
            } else {
                inliers as f64 / verified.len() as f64
            },
            images_without_verified_pair: images.iter().filter(|im| !in_pair.contains(&im.id)).count(),
        })
    }
}

/// Opens a database given as bytes (written to a temporary file) and reads every table through
/// this module; returns the number of images. For fuzzing.
pub fn read_all_from_bytes(data: &[u8]) -> Result<usize, DatabaseError> {
    let tmp = tempfile::NamedTempFile::new().map_err(|e| DatabaseError::Open {
        path: PathBuf::from("<temporary>"),
        source: rusqlite::Error::ToSqlConversionFailure(Box::new(e)),
    })?;
    std::fs::write(tmp.path(), data).map_err(|e| DatabaseError::Open {
        path: tmp.path().to_path_buf(),
        source: rusqlite::Error::ToSqlConversionFailure(Box::new(e)),
    })?;
    let db = Database::open(tmp.path())?;
    db.cameras()?;
    let images = db.images()?;
    db.stats()?;
    for im in &images {
        db.keypoints(im.id)?;
        db.descriptors(im.id)?;
    }
    for p in db.match_counts()? {
        db.matches(p.image_id2, p.image_id1)?;
    }
    for p in db.two_view_geometry_counts()? {
        db.two_view_geometry(p.image_id2, p.image_id1)?;
    }
    Ok(images.len())
}

/// One camera row as the mapper starts from it: parameters and `prior_focal_length`.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraRow {
    pub params: Vec<f64>,
    pub prior_focal_length: bool,
}

/// Reads camera `camera_id`'s row of the database at `path`.
pub fn read_camera(path: &Path, camera_id: u32) -> Result<CameraRow, DatabaseError> {
    let db = Database::open(path)?;
    let cam = db
        .cameras()?
        .remove(&camera_id)
        .ok_or_else(|| db.invalid("cameras", format!("camera_id {camera_id}"), "no such camera".into()))?;
    let prior: i64 = db
        .conn
        .query_row("SELECT prior_focal_length FROM cameras WHERE camera_id = ?1", [camera_id], |r| r.get(0))
        .map_err(db.sql("reading prior_focal_length"))?;
    Ok(CameraRow { params: cam.params, prior_focal_length: prior != 0 })
}

/// Writes camera `camera_id`'s parameters and `prior_focal_length` into the database at `path`:
/// chunked mapping's shared camera, which the windows' mappers start from and keep.
pub fn write_camera(path: &Path, camera_id: u32, row: &CameraRow) -> Result<(), DatabaseError> {
    let conn = Connection::open(path).map_err(|source| DatabaseError::Open { path: path.to_path_buf(), source })?;
    let blob: Vec<u8> = row.params.iter().flat_map(|v| v.to_le_bytes()).collect();
    let n = conn
        .execute(
            "UPDATE cameras SET params = ?1, prior_focal_length = ?2 WHERE camera_id = ?3",
            rusqlite::params![blob, row.prior_focal_length as i64, camera_id],
        )
        .map_err(|source| DatabaseError::Sql { path: path.to_path_buf(), what: "writing a camera".into(), source })?;
    if n != 1 {
        return Err(DatabaseError::Invalid {
            path: path.to_path_buf(),
            table: "cameras",
            record: format!("camera_id {camera_id}"),
            message: "no such camera".into(),
        });
    }
    Ok(())
}

/// Sets to zero the descriptor rows of the database at `path` that COLMAP 3.8's CPU SIFT does
/// not compute reproducibly, and returns how many rows it changed.
///
/// Measured (docs/reconstruct.md, "Reproducibility"): three extractions of the same 240 images
/// (320×240) gave identical keypoints, and descriptors that differed in 25 rows, all of
/// keypoints on the image's bottom edge (0.0–5.1 px from it, at most 0.59 of the keypoint's
/// scale). In those rows the first value was garbage (0 in one run, 132–164 in another, 255 in
/// a third) and the rest were scaled by the normalisation to match: VLFeat reads past the end
/// of the image there. One such row in a pair changed a match count, and through it the
/// verified geometries and the mapper's models. Two rules, both functions of the keypoints:
/// - a keypoint less than its scale from the bottom edge (the observed rows with a margin of
///   1.7×; about 0.1% of the keypoints);
/// - a row made only of 0 and 255 with at least one 255 (the garbage at its largest); a real
///   descriptor cannot be that (it would need at most four bins holding all of the mass).
///
/// A zero row is at the same distance from every descriptor, so the ratio test never accepts
/// it: such a keypoint matches nothing, in every run.
pub fn clear_undefined_descriptors(path: &Path) -> Result<usize, DatabaseError> {
    let conn = Connection::open(path).map_err(|source| DatabaseError::Open { path: path.to_path_buf(), source })?;
    let sql = |what: &'static str| {
        move |source| DatabaseError::Sql { path: path.to_path_buf(), what: what.to_string(), source }
    };
    type Row = (i64, i64, i64, Option<Vec<u8>>, Option<i64>, Option<i64>, Option<Vec<u8>>, Option<i64>);
    let rows: Vec<Row> = (|| {
        let mut st = conn.prepare(
            "SELECT d.image_id, d.rows, d.cols, d.data, k.rows, k.cols, k.data, c.height FROM descriptors d \
             LEFT JOIN keypoints k ON k.image_id = d.image_id LEFT JOIN images i ON i.image_id = d.image_id \
             LEFT JOIN cameras c ON c.camera_id = i.camera_id",
        )?;
        st.query_map([], |r| {
            Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?, r.get(5)?, r.get(6)?, r.get(7)?))
        })?
        .collect::<Result<Vec<_>, _>>()
    })()
    .map_err(sql("reading descriptors"))?;
    let tx = conn.unchecked_transaction().map_err(sql("starting the descriptor update"))?;
    let mut cleared = 0;
    for (image_id, n, cols, data, kn, kcols, kdata, height) in rows {
        let Some(mut data) = data else { continue };
        let invalid = |table: &'static str, message: String| DatabaseError::Invalid {
            path: path.to_path_buf(),
            table,
            record: format!("image_id {image_id}"),
            message,
        };
        let cols = usize::try_from(cols).unwrap_or(0);
        if cols == 0 || usize::try_from(n).ok().and_then(|n| n.checked_mul(cols)) != Some(data.len()) {
            return Err(invalid("descriptors", format!("{} bytes for {n} rows of {cols} columns", data.len())));
        }
        // Keypoints less than their scale from the bottom edge (needs the scale: 4 or 6 columns).
        let mut at_edge = vec![false; data.len() / cols];
        if let (Some(kn), Some(kc), Some(kd), Some(h)) = (kn, kcols, kdata, height) {
            if kn != n || usize::try_from(kc).ok().and_then(|c| c.checked_mul(4 * kn as usize)) != Some(kd.len()) {
                return Err(invalid(
                    "keypoints",
                    format!("{} bytes for {kn} rows of {kc} columns, beside {n} descriptor rows", kd.len()),
                ));
            }
            let kc = kc as usize;
            let v: Vec<f32> = kd.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            for (i, k) in v.chunks_exact(kc).enumerate() {
                let scale = match kc {
                    4 => k[2],
                    6 => (k[2] * k[5] - k[3] * k[4]).abs().sqrt(),
                    _ => continue,
                };
                at_edge[i] = (h as f32 - k[1]) < scale;
            }
        }
        let mut changed = false;
        for (row, edge) in data.chunks_exact_mut(cols).zip(at_edge) {
            let garbage = row.iter().all(|&v| v == 0 || v == 255) && row.contains(&255);
            if (garbage || edge) && row.iter().any(|&v| v != 0) {
                row.fill(0);
                cleared += 1;
                changed = true;
            }
        }
        if changed {
            tx.execute("UPDATE descriptors SET data = ?1 WHERE image_id = ?2", rusqlite::params![data, image_id])
                .map_err(sql("writing descriptors"))?;
        }
    }
    tx.commit().map_err(sql("committing the descriptor update"))?;
    Ok(cleared)
}

/// What [`write_subset`] copied.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct SubsetCounts {
    pub images: usize,
    pub keypoints: usize,
    pub two_view_geometries: usize,
}

/// Tables whose rows belong to images (`image_id`) or pairs (`pair_id`): a subset keeps those
/// of its images only; `descriptors` and `matches` (raw) are left empty, since a mapper reads
/// neither. Every other table (cameras; COLMAP ≥ 3.12's rigs, frames, pose priors) is copied
/// whole.
const PER_IMAGE: [&str; 3] = ["images", "keypoints", "descriptors"];
const PER_PAIR: [&str; 2] = ["matches", "two_view_geometries"];
const LEFT_EMPTY: [&str; 2] = ["descriptors", "matches"];

/// Folds a database's write-ahead log into the file itself and empties it, so that the file
/// alone holds everything before it is moved: a child that could not checkpoint when it closed
/// the database (a full disk: COLMAP 3.8's matcher then still exits 0) leaves the last
/// transactions only in `-wal`, and the file moved without it is malformed. Fails, with
/// SQLite's `database or disk is full` on a full disk, when the log cannot be folded in.
pub fn checkpoint(path: &Path) -> Result<(), DatabaseError> {
    if !PathBuf::from(format!("{}-wal", path.display())).exists() {
        return Ok(());
    }
    let c = Connection::open(path).map_err(|source| DatabaseError::Open { path: path.to_path_buf(), source })?;
    let (busy, log, done): (i64, i64, i64) = c
        .query_row("PRAGMA wal_checkpoint(TRUNCATE)", [], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
        .map_err(|source| DatabaseError::Sql {
            path: path.to_path_buf(),
            what: "folding in its write-ahead log".into(),
            source,
        })?;
    if busy != 0 || done < log {
        return Err(DatabaseError::Invalid {
            path: path.to_path_buf(),
            table: "-wal",
            record: format!("{log} pages"),
            message: format!("only {done} could be folded into the database (busy {busy})"),
        });
    }
    Ok(())
}

/// Deletes a database file and the files SQLite keeps beside it (`-wal`, `-shm`, `-journal`),
/// those that exist: a stale WAL next to a new file would be replayed into it. The error names
/// the file that could not be removed.
pub fn remove_database_files(path: &Path) -> Result<(), (PathBuf, std::io::Error)> {
    for ext in ["", "-wal", "-shm", "-journal"] {
        let p = PathBuf::from(format!("{}{ext}", path.display()));
        match std::fs::remove_file(&p) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err((p, e)),
        }
    }
    Ok(())
}

/// Writes into `dst` (replaced) a database with `src`'s schema (tables, indexes, `user_version`,
/// whatever COLMAP version wrote it) holding only the images named in `names`, their keypoints,
/// and the two-view geometries between two of them: a chunked window's own database, which its
/// mapper can open (and COLMAP 4 switch to WAL mode) without touching the clip's database, and
/// which is small (no descriptors, no raw matches). `src` is only read. A name that `src` does
/// not have is an error naming it.
pub fn write_subset(src: &Path, dst: &Path, names: &[String]) -> Result<SubsetCounts, DatabaseError> {
    let db = Database::open(src)?;
    let by_name = db.image_ids_by_name()?;
    let mut ids = Vec::with_capacity(names.len());
    for n in names {
        let id = by_name.get(n).ok_or_else(|| db.invalid("images", format!("name {n}"), "no such image".into()))?;
        ids.push(*id);
    }
    drop(db);
    remove_database_files(dst).map_err(|(p, e)| DatabaseError::Open {
        path: p,
        source: rusqlite::Error::SqliteFailure(
            rusqlite::ffi::Error::new(rusqlite::ffi::SQLITE_CANTOPEN),
            Some(format!("cannot remove: {e}")),
        ),
    })?;
    let sql = |what: &str| {
        let what = what.to_string();
        move |source| DatabaseError::Sql { path: dst.to_path_buf(), what: what.clone(), source }
    };
    let conn = Connection::open(dst).map_err(|source| DatabaseError::Open { path: dst.to_path_buf(), source })?;
    // A URI, for `mode=ro`: `%`, `?` and `#` are escaped (RFC 3986), the rest is taken as is.
    let escaped = src.display().to_string().replace('%', "%25").replace('?', "%3f").replace('#', "%23");
    let uri = format!("file:{escaped}?mode=ro");
    conn.execute("ATTACH DATABASE ?1 AS src", [uri]).map_err(sql("attaching the source database"))?;
    let schema: Vec<(String, String, String)> = (|| {
        let mut st = conn.prepare(
            "SELECT type, name, sql FROM src.sqlite_master WHERE sql IS NOT NULL AND name NOT LIKE 'sqlite_%' \
             ORDER BY CASE type WHEN 'table' THEN 0 ELSE 1 END, rowid",
        )?;
        st.query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))?.collect::<Result<Vec<_>, _>>()
    })()
    .map_err(sql("reading the source schema"))?;
    let tx = conn.unchecked_transaction().map_err(sql("starting the copy"))?;
    tx.execute_batch("CREATE TEMP TABLE subset_ids (id INTEGER PRIMARY KEY)").map_err(sql("the image list"))?;
    {
        let mut st = tx.prepare("INSERT INTO subset_ids (id) VALUES (?1)").map_err(sql("the image list"))?;
        for id in &ids {
            st.execute([id]).map_err(sql("the image list"))?;
        }
    }
    let mut counts = SubsetCounts::default();
    for (kind, name, create) in schema.iter() {
        tx.execute_batch(create).map_err(sql(&format!("creating {kind} {name}")))?;
        if kind != "table" || LEFT_EMPTY.contains(&name.as_str()) {
            continue;
        }
        let filter = if PER_IMAGE.contains(&name.as_str()) {
            " WHERE image_id IN (SELECT id FROM temp.subset_ids)".to_string()
        } else if PER_PAIR.contains(&name.as_str()) {
            format!(
                " WHERE pair_id / {MAX_IMAGE_ID} IN (SELECT id FROM temp.subset_ids) AND pair_id % {MAX_IMAGE_ID} IN (SELECT id FROM temp.subset_ids)"
            )
        } else {
            String::new()
        };
        let n = tx
            .execute(&format!("INSERT INTO main.\"{name}\" SELECT * FROM src.\"{name}\"{filter}"), [])
            .map_err(sql(&format!("copying table {name}")))?;
        match name.as_str() {
            "images" => counts.images = n,
            "keypoints" => counts.keypoints = n,
            "two_view_geometries" => counts.two_view_geometries = n,
            _ => {}
        }
    }
    let version: i64 = tx.query_row("PRAGMA src.user_version", [], |r| r.get(0)).map_err(sql("user_version"))?;
    tx.execute_batch(&format!("PRAGMA main.user_version = {version}")).map_err(sql("user_version"))?;
    tx.commit().map_err(sql("writing the copy"))?;
    conn.execute_batch("DETACH DATABASE src").map_err(sql("detaching the source"))?;
    if counts.images != ids.len() {
        return Err(DatabaseError::Invalid {
            path: src.to_path_buf(),
            table: "images",
            record: format!("{} names", ids.len()),
            message: format!("copied {} rows", counts.images),
        });
    }
    Ok(counts)
}

/// The tables and columns [`Database::open`] requires, empty: unit tests build COLMAP-shaped
/// databases on it.
#[cfg(test)]
pub(crate) const TEST_SCHEMA: &str = "CREATE TABLE cameras (camera_id INTEGER PRIMARY KEY, model INTEGER, width INTEGER, height INTEGER, params BLOB, prior_focal_length INTEGER);
     CREATE TABLE images (image_id INTEGER PRIMARY KEY, name TEXT, camera_id INTEGER);
     CREATE TABLE keypoints (image_id INTEGER PRIMARY KEY, rows INTEGER, cols INTEGER, data BLOB);
     CREATE TABLE descriptors (image_id INTEGER PRIMARY KEY, rows INTEGER, cols INTEGER, data BLOB);
     CREATE TABLE matches (pair_id INTEGER PRIMARY KEY, rows INTEGER, cols INTEGER, data BLOB);
     CREATE TABLE two_view_geometries (pair_id INTEGER PRIMARY KEY, rows INTEGER, cols INTEGER, data BLOB, config INTEGER, F BLOB, E BLOB, H BLOB, qvec BLOB, tvec BLOB);";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pair_ids_both_ways() {
        assert_eq!(pair_id(1, 2), MAX_IMAGE_ID + 2);
        assert_eq!(pair_id(2, 1), MAX_IMAGE_ID + 2);
        assert_eq!(pair_from_id(pair_id(7, 3)), (3, 7));
        assert_eq!(pair_from_id(pair_id(2_147_483_646, 5)), (5, 2_147_483_646));
    }

    /// Rows of garbage (only 0 and 255) and rows of keypoints within their scale of the bottom
    /// edge become zero; real rows and zero rows stay.
    #[test]
    fn undefined_descriptor_rows_are_zeroed() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("database.db");
        let conn = Connection::open(&path).unwrap();
        conn.execute_batch(
            "CREATE TABLE descriptors (image_id INTEGER PRIMARY KEY, rows INTEGER, cols INTEGER, data BLOB);
             CREATE TABLE keypoints (image_id INTEGER PRIMARY KEY, rows INTEGER, cols INTEGER, data BLOB);
             CREATE TABLE images (image_id INTEGER PRIMARY KEY, name TEXT, camera_id INTEGER);
             CREATE TABLE cameras (camera_id INTEGER PRIMARY KEY, model INTEGER, width INTEGER, height INTEGER);
             INSERT INTO cameras VALUES (1, 2, 320, 240);
             INSERT INTO images VALUES (1, 'a.jpg', 1), (2, 'b.jpg', 1), (5, 'e.jpg', 1);",
        )
        .unwrap();
        let row = |head: &[u8]| {
            let mut r = vec![0u8; 128];
            r[..head.len()].copy_from_slice(head);
            r
        };
        let real = row(&[12, 255, 3, 40]);
        // Image 5: (x, y, a11, a12, a21, a22) keypoints; scale 2 at 1.5 px and at 2.5 px from
        // the bottom edge, and scale 4 at 3 px: the first and third are at the edge.
        let kp: Vec<u8> = [
            [10.0f32, 238.5, 2.0, 0.0, 0.0, 2.0],
            [10.0, 237.5, 2.0, 0.0, 0.0, 2.0],
            [9.0, 237.0, 0.0, 4.0, -4.0, 0.0],
        ]
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect();
        conn.execute("INSERT INTO keypoints VALUES (5, 3, 6, ?1)", [&kp]).unwrap();
        let one: Vec<u8> = [row(&[255]), real.clone(), row(&[]), row(&[255, 255, 0, 255])].concat();
        let insert = |id: i64, n: i64, data: &[u8]| {
            conn.execute("INSERT INTO descriptors VALUES (?1, ?2, 128, ?3)", rusqlite::params![id, n, data]).unwrap();
        };
        insert(1, 4, &one);
        insert(2, 1, &real);
        conn.execute("INSERT INTO descriptors VALUES (3, 0, 128, NULL)", []).unwrap();
        insert(5, 3, &[real.clone(), real.clone(), real.clone()].concat());
        assert_eq!(clear_undefined_descriptors(&path).unwrap(), 4);
        let data = |id: i64| -> Vec<u8> {
            conn.query_row("SELECT data FROM descriptors WHERE image_id = ?1", [id], |r| r.get(0)).unwrap()
        };
        assert_eq!(data(1), [row(&[]), real.clone(), row(&[]), row(&[])].concat());
        assert_eq!(data(2), real);
        assert_eq!(data(5), [row(&[]), real.clone(), row(&[])].concat());
        // Nothing left to clear.
        assert_eq!(clear_undefined_descriptors(&path).unwrap(), 0);
        // A blob of the wrong size names its image.
        insert(4, 2, &real);
        let e = clear_undefined_descriptors(&path).unwrap_err().to_string();
        assert!(
            e.contains("table descriptors, image_id 4") && e.contains("128 bytes for 2 rows of 128 columns"),
            "{e}"
        );
    }
}
