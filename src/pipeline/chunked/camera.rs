//! The shared camera of chunked mapping: window 0 is mapped first, refining the intrinsics as
//! the profile says; its largest sub-model's camera is then written into `database.db` (with
//! `prior_focal_length` set) and every other window maps with it fixed. Afterwards the
//! database's own row is put back.
//!
//! Why: each window refining its own intrinsics gave windows whose focal lengths differed by 2%
//! and whose radial terms differed in sign on the 240-frame test clip; their shared frames then
//! disagreed by 1% of a window's extent after the best similarity, and the merge rightly refused
//! to join them (3 models where the single mapper made 1). With one camera, the same two windows
//! agreed to 0.1–0.3%. The final bundle adjustment of each merged model refines that one camera
//! over the whole model, as the profile allows. A window that registers under half its frames,
//! or splits, with the shared camera is mapped again with its own (`stage::map_window`).
//!
//! Why the database and not `colmap mapper --input_path` with a model holding only the camera:
//! the mapper uses an input model's camera for its first initialisation attempt only; when that
//! attempt failed (seen here on two of three windows), the retries loaded the database's
//! camera, with refinement off, and mapped 26 of 80 frames.
//!
//! `WS/chunks/camera.json` records the camera, where it came from (window 0's fingerprint) and
//! the database row it replaced, so that a killed run, a cluster's steps and a changed window 0
//! all find the database in a known state.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::colmap::database::{CameraRow, read_camera, write_camera};
use crate::colmap::model::Reconstruction;

pub const CAMERA_JSON: &str = "camera.json";

/// `report.json`'s `chunked.camera`, and `WS/chunks/camera.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SharedCamera {
    pub camera_id: u32,
    pub model: String,
    pub params: Vec<f64>,
    /// The database's parameters and `prior_focal_length` before, restored after the windows.
    pub original_params: Vec<f64>,
    pub original_prior_focal_length: bool,
    /// The window and sub-model it comes from, and that window's fingerprint.
    pub window: usize,
    pub sub_model: String,
    pub registered: usize,
    pub window_fingerprint: String,
}

/// What the database's camera row holds now.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DbState {
    /// The row before the shared camera was written.
    Original,
    /// The shared camera.
    Shared,
    /// Neither: the database was rebuilt since (features ran again).
    Other,
}

fn camera_err(db: &Path, e: impl std::fmt::Display) -> String {
    format!("shared camera in {}: {e}", db.display())
}

impl SharedCamera {
    pub fn path(chunks_dir: &Path) -> PathBuf {
        chunks_dir.join(CAMERA_JSON)
    }

    /// `WS/chunks/camera.json`, when there is a readable one.
    pub fn load(chunks_dir: &Path) -> Option<SharedCamera> {
        serde_json::from_slice(&std::fs::read(Self::path(chunks_dir)).ok()?).ok()
    }

    pub fn save(&self, chunks_dir: &Path) -> Result<(), String> {
        let p = Self::path(chunks_dir);
        crate::io_util::write_json_atomic(&p, self).map_err(|e| format!("{}: {e}", p.display()))
    }

    /// The camera of the largest of window `window`'s sub-models (`subs`), with the database's
    /// current row as the original. The database must hold one camera, the model's.
    pub fn from_window(
        db: &Path,
        window: usize,
        window_fingerprint: &str,
        subs: &[(String, Reconstruction)],
    ) -> Result<SharedCamera, String> {
        let (sub, m) = subs
            .iter()
            .max_by_key(|(name, m)| (m.images.len(), std::cmp::Reverse(name.clone())))
            .ok_or_else(|| format!("window {window} registered no frame, so it gives no camera to share"))?;
        if m.cameras.len() != 1 {
            return Err(format!(
                "window {window}'s sub-model {sub} has {} cameras; a shared camera needs one (--chunk-own-cameras maps without)",
                m.cameras.len()
            ));
        }
        let cam = m.cameras.values().next().expect("one camera");
        let original = read_camera(db, cam.id).map_err(|e| camera_err(db, e))?;
        Ok(SharedCamera {
            camera_id: cam.id,
            model: cam.model.to_string(),
            params: cam.params.clone(),
            original_params: original.params,
            original_prior_focal_length: original.prior_focal_length,
            window,
            sub_model: sub.clone(),
            registered: m.images.len(),
            window_fingerprint: window_fingerprint.to_string(),
        })
    }

    pub fn db_state(&self, db: &Path) -> Result<DbState, String> {
        let row = read_camera(db, self.camera_id).map_err(|e| camera_err(db, e))?;
        Ok(if row.params == self.params && row.prior_focal_length {
            DbState::Shared
        } else if row.params == self.original_params && row.prior_focal_length == self.original_prior_focal_length {
            DbState::Original
        } else {
            DbState::Other
        })
    }

    /// Writes the shared camera into the database (nothing when it is there already).
    pub fn apply(&self, db: &Path) -> Result<(), String> {
        match self.db_state(db)? {
            DbState::Shared => Ok(()),
            DbState::Original => {
                let row = CameraRow { params: self.params.clone(), prior_focal_length: true };
                write_camera(db, self.camera_id, &row).map_err(|e| camera_err(db, e))
            }
            DbState::Other => Err(camera_err(
                db,
                format!(
                    "camera {} holds neither the shared nor the original parameters of {}: the database changed since window {} was mapped",
                    self.camera_id, CAMERA_JSON, self.window
                ),
            )),
        }
    }

    /// Puts the database's own row back, when the shared camera is in it.
    pub fn restore(&self, db: &Path) -> Result<(), String> {
        if self.db_state(db)? == DbState::Shared {
            let row = CameraRow {
                params: self.original_params.clone(),
                prior_focal_length: self.original_prior_focal_length,
            };
            write_camera(db, self.camera_id, &row).map_err(|e| camera_err(db, e))?;
        }
        Ok(())
    }

    /// Mapper options of a window that keeps this camera. (Registration refines a camera's
    /// intrinsics only while it has no registered image; with one camera per clip, that is the
    /// initial pair, whose two-view geometry uses the focal length as known when
    /// `prior_focal_length` is set. COLMAP 3.8 has no option for it.)
    pub fn mapper_options() -> [(&'static str, &'static str); 3] {
        crate::ego4d::intrinsics::FIXED_INTRINSICS_MAPPER_OPTIONS
    }

    /// The fingerprint field of the windows that use it (exact parameters).
    pub fn fingerprint_field(&self) -> String {
        format!("camera {} {} {:?}", self.camera_id, self.model, self.params)
    }
}

/// Whether mapper options refine any intrinsic (COLMAP's defaults: focal length and extra
/// parameters yes, principal point no). A fixed camera (`--intrinsics`) refines none, and then
/// every window already shares it.
pub fn refines_intrinsics(mapper: &[(String, String)]) -> bool {
    let on = |k: &str, default: bool| {
        crate::colmap::profile::get_option(mapper, k).map_or(default, |v| v != "0" && v != "false")
    };
    on("Mapper.ba_refine_focal_length", true)
        || on("Mapper.ba_refine_extra_params", true)
        || on("Mapper.ba_refine_principal_point", false)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_intrinsics_need_no_shared_camera() {
        let o = |v: &[(&str, &str)]| v.iter().map(|(a, b)| (a.to_string(), b.to_string())).collect::<Vec<_>>();
        assert!(refines_intrinsics(&[]));
        assert!(!refines_intrinsics(&o(&[
            ("Mapper.ba_refine_focal_length", "0"),
            ("Mapper.ba_refine_extra_params", "0")
        ])));
        assert!(refines_intrinsics(&o(&[
            ("Mapper.ba_refine_focal_length", "0"),
            ("Mapper.ba_refine_extra_params", "0"),
            ("Mapper.ba_refine_principal_point", "1")
        ])));
    }

    /// A COLMAP-shaped database holding one SIMPLE_RADIAL camera.
    fn database(dir: &Path) -> PathBuf {
        let p = dir.join("database.db");
        let c = rusqlite::Connection::open(&p).unwrap();
        c.execute_batch(
            "CREATE TABLE cameras (camera_id INTEGER PRIMARY KEY, model INTEGER, width INTEGER, height INTEGER, params BLOB, prior_focal_length INTEGER);
             CREATE TABLE images (image_id INTEGER PRIMARY KEY, name TEXT, camera_id INTEGER);
             CREATE TABLE keypoints (image_id INTEGER, rows INTEGER, cols INTEGER, data BLOB);
             CREATE TABLE descriptors (image_id INTEGER, rows INTEGER, cols INTEGER, data BLOB);
             CREATE TABLE matches (pair_id INTEGER, rows INTEGER, cols INTEGER, data BLOB);
             CREATE TABLE two_view_geometries (pair_id INTEGER, rows INTEGER, cols INTEGER, data BLOB, config INTEGER);",
        )
        .unwrap();
        let blob: Vec<u8> = [384.0f64, 160.0, 120.0, 0.0].iter().flat_map(|v| v.to_le_bytes()).collect();
        c.execute("INSERT INTO cameras VALUES (1, 2, 320, 240, ?1, 0)", [blob]).unwrap();
        p
    }

    fn shared() -> SharedCamera {
        SharedCamera {
            camera_id: 1,
            model: "SIMPLE_RADIAL".into(),
            params: vec![191.5, 160.0, 120.0, -0.002],
            original_params: vec![384.0, 160.0, 120.0, 0.0],
            original_prior_focal_length: false,
            window: 0,
            sub_model: "0".into(),
            registered: 80,
            window_fingerprint: "f".into(),
        }
    }

    #[test]
    fn apply_and_restore_round_trip_the_database_row() {
        let tmp = tempfile::tempdir().unwrap();
        let db = database(tmp.path());
        let cam = shared();
        assert_eq!(cam.db_state(&db).unwrap(), DbState::Original);
        cam.apply(&db).unwrap();
        assert_eq!(cam.db_state(&db).unwrap(), DbState::Shared);
        assert_eq!(read_camera(&db, 1).unwrap(), CameraRow { params: cam.params.clone(), prior_focal_length: true });
        cam.apply(&db).unwrap();
        cam.restore(&db).unwrap();
        assert_eq!(
            read_camera(&db, 1).unwrap(),
            CameraRow { params: cam.original_params.clone(), prior_focal_length: false }
        );
        cam.restore(&db).unwrap();
        assert_eq!(cam.db_state(&db).unwrap(), DbState::Original);
    }

    #[test]
    fn a_rebuilt_database_is_neither_and_is_not_overwritten() {
        let tmp = tempfile::tempdir().unwrap();
        let db = database(tmp.path());
        let other = CameraRow { params: vec![300.0, 160.0, 120.0, 0.0], prior_focal_length: false };
        write_camera(&db, 1, &other).unwrap();
        let cam = shared();
        assert_eq!(cam.db_state(&db).unwrap(), DbState::Other);
        let e = cam.apply(&db).unwrap_err();
        assert!(e.contains("database changed since window 0"), "{e}");
        cam.restore(&db).unwrap();
        assert_eq!(read_camera(&db, 1).unwrap(), other);
        assert!(write_camera(&db, 9, &other).unwrap_err().to_string().contains("camera_id 9: no such camera"));
    }
}
