//! Replays the checked-in fuzz corpus (`fuzz/corpus/<target>/`) through the same entry points
//! the `cargo fuzz` targets use. Files named `ok-*` must parse, `bad-*` must be rejected with
//! an error, any other file (e.g. minimized crashes) must only return; none may panic. `cargo test --test fuzz_corpus -- --ignored`
//! regenerates the seed files.

use std::path::{Path, PathBuf};

use vq3d_colmap::colmap::database::pair_id;
use vq3d_colmap::colmap::model::fuzzing::{TARGETS, run_target};
use vq3d_colmap::colmap::model::random::{RandomModel, random_reconstruction, random_rig_reconstruction};
use vq3d_colmap::colmap::model::{write_model_bin, write_model_txt};

fn corpus() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus")
}

#[test]
fn corpus_replays_without_panics() {
    let mut total = 0;
    for target in TARGETS {
        let dir = corpus().join(target);
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        assert!(files.len() >= 3, "{target}: only {} corpus files", files.len());
        let (mut ok, mut bad) = (0, 0);
        for f in &files {
            let data = std::fs::read(f).unwrap();
            let name = f.file_name().unwrap().to_string_lossy();
            let res = std::panic::catch_unwind(|| run_target(target, &data));
            let res = res.unwrap_or_else(|_| panic!("{target}: {name} panicked"));
            if name.starts_with("ok-") {
                let n = res.unwrap_or_else(|e| panic!("{target}: {name} should parse: {e}"));
                assert!(n > 0, "{target}: {name} parsed to nothing");
                ok += 1;
            } else if name.starts_with("bad-") {
                let e = res.err().unwrap_or_else(|| panic!("{target}: {name} should be rejected"));
                assert!(!e.is_empty());
                bad += 1;
            }
            total += 1;
        }
        assert!(ok >= 1 && bad >= 2, "{target}: {ok} valid and {bad} invalid seeds");
    }
    assert!(total >= 33);
}

fn write(target: &str, name: &str, data: &[u8]) {
    let d = corpus().join(target);
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join(name), data).unwrap();
}

/// Seeds: a valid file per reader, then truncations, a huge count, a flipped byte, garbage.
#[test]
#[ignore = "regenerates fuzz/corpus; run explicitly"]
fn regenerate_corpus() {
    let rec = random_reconstruction(&RandomModel {
        seed: 9,
        cameras: 2,
        images: 3,
        points2d_per_image: 3,
        points3d: 4,
        unmatched_fraction: 0.3,
        all_camera_models: false,
    });
    let tmp = tempfile::tempdir().unwrap();
    write_model_bin(&rec, tmp.path()).unwrap();
    write_model_txt(&rec, tmp.path()).unwrap();
    // COLMAP ≥ 3.12's rigs and frames: a two-camera rig with an IMU (written beside the model
    // above; only the rigs and frames files are taken from it).
    let rig = random_rig_reconstruction(&RandomModel { seed: 9, cameras: 2, images: 4, ..Default::default() });
    let rig_dir = tmp.path().join("rig");
    write_model_bin(&rig, &rig_dir).unwrap();
    write_model_txt(&rig, &rig_dir).unwrap();
    for (target, file) in [
        ("model_bin_cameras", "cameras.bin"),
        ("model_bin_images", "images.bin"),
        ("model_bin_points3d", "points3D.bin"),
        ("model_txt_cameras", "cameras.txt"),
        ("model_txt_images", "images.txt"),
        ("model_txt_points3d", "points3D.txt"),
        ("model_bin_rigs", "rig/rigs.bin"),
        ("model_bin_frames", "rig/frames.bin"),
        ("model_txt_rigs", "rig/rigs.txt"),
        ("model_txt_frames", "rig/frames.txt"),
    ] {
        let b = std::fs::read(tmp.path().join(file)).unwrap();
        write(target, "ok-valid", &b);
        if file.ends_with(".bin") {
            write(target, "bad-cut-half", &b[..b.len() / 2]);
            write(target, "bad-cut-minus-1", &b[..b.len() - 1]);
            let mut huge = b.clone();
            huge[..8].copy_from_slice(&(u64::MAX / 3).to_le_bytes());
            write(target, "bad-huge-count", &huge);
            let mut nan = b.clone();
            let at = b.len() - 12;
            nan[at..at + 8].copy_from_slice(&f64::NAN.to_le_bytes());
            write(target, "bad-garbage-tail", &nan[..b.len() - 3]);
        } else {
            let s = String::from_utf8(b.clone()).unwrap();
            let last = s.trim_end().rsplit('\n').next().unwrap().to_string();
            // A text file cut in the middle may still be a valid (shorter) file.
            write(target, "any-cut-half", &b[..b.len() / 2]);
            write(target, "bad-nan-field", s.replace(&last, &last.replacen(' ', " nan ", 1)).as_bytes());
            write(target, "bad-binary-junk", b"\x00\xff\xfe\n1 2 3\n");
            // Without the final newline the file is still valid.
            write(target, "ok-no-final-newline", &b[..b.len() - 1]);
        }
    }
    // Database: a minimal COLMAP schema with one camera, two images, keypoints and a pair.
    let db = tmp.path().join("database.db");
    let c = rusqlite::Connection::open(&db).unwrap();
    c.execute_batch(
        "PRAGMA page_size = 512;
         CREATE TABLE cameras (camera_id INTEGER PRIMARY KEY, model INTEGER, width INTEGER, height INTEGER, params BLOB, prior_focal_length INTEGER);
         CREATE TABLE images (image_id INTEGER PRIMARY KEY, name TEXT, camera_id INTEGER);
         CREATE TABLE keypoints (image_id INTEGER PRIMARY KEY, rows INTEGER, cols INTEGER, data BLOB);
         CREATE TABLE descriptors (image_id INTEGER PRIMARY KEY, rows INTEGER, cols INTEGER, data BLOB);
         CREATE TABLE matches (pair_id INTEGER PRIMARY KEY, rows INTEGER, cols INTEGER, data BLOB);
         CREATE TABLE two_view_geometries (pair_id INTEGER PRIMARY KEY, rows INTEGER, cols INTEGER, data BLOB, config INTEGER, F BLOB, E BLOB, H BLOB, qvec BLOB, tvec BLOB);",
    )
    .unwrap();
    let params: Vec<u8> = [300.0f64, 320.0, 240.0].iter().flat_map(|v| v.to_le_bytes()).collect();
    c.execute("INSERT INTO cameras VALUES (1, 0, 640, 480, ?1, 0)", [params]).unwrap();
    c.execute_batch("INSERT INTO images VALUES (1, 'a.jpg', 1); INSERT INTO images VALUES (2, 'b.jpg', 1);").unwrap();
    let kp: Vec<u8> = (0..4).flat_map(|k| (k as f32).to_le_bytes()).collect();
    c.execute("INSERT INTO keypoints VALUES (1, 2, 2, ?1)", [kp.clone()]).unwrap();
    c.execute("INSERT INTO keypoints VALUES (2, 2, 2, ?1)", [kp]).unwrap();
    let m: Vec<u8> = [0u32, 1, 1, 0].iter().flat_map(|v| v.to_le_bytes()).collect();
    c.execute("INSERT INTO matches VALUES (?1, 2, 2, ?2)", rusqlite::params![pair_id(1, 2) as i64, m.clone()]).unwrap();
    c.execute(
        "INSERT INTO two_view_geometries VALUES (?1, 2, 2, ?2, 3, NULL, NULL, NULL, NULL, NULL)",
        rusqlite::params![pair_id(1, 2) as i64, m],
    )
    .unwrap();
    drop(c);
    let b = std::fs::read(&db).unwrap();
    write("database", "ok-minimal", &b);
    write("database", "bad-cut-half", &b[..b.len() / 2]);
    write("database", "bad-not-sqlite", b"SQLite format 2\0 but not really a database at all");
    let mut flipped = b.clone();
    // Corrupt the keypoints shape: rows says 3 for a 2-row blob (first occurrence of the row).
    let c = rusqlite::Connection::open(&db).unwrap();
    c.execute("UPDATE keypoints SET rows = 3 WHERE image_id = 2", []).unwrap();
    drop(c);
    flipped.clear();
    flipped.extend(std::fs::read(&db).unwrap());
    write("database", "bad-keypoint-shape", &flipped);
}
