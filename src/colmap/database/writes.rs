//! The database's few writes: a camera row (the shared camera of chunked windows),
//! undefined descriptors cleared, and a window's or a step's own copy of some frames' rows
//! ([`write_subset`]); each names the file and what it expected.

use std::path::{Path, PathBuf};

use rusqlite::Connection;

use super::*;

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
