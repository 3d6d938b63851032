//! `database.db` reading: a real database written by COLMAP 3.8 (features + exhaustive matching
//! on generated overlapping views), checked against an independent reading with Python's
//! sqlite3 and against the epipolar geometry of its own inliers; the columns and tables of newer
//! COLMAP versions; files that are not COLMAP databases.

mod common;

use std::path::Path;
use std::process::Command;

use nalgebra::{Matrix3, Vector3};
use vq3d_colmap::colmap::database::{Database, pair_from_id, pair_id};
use vq3d_colmap::colmap::model::random::SplitMix64;

/// Four overlapping crops of one smooth random texture (a camera sliding sideways over a plane).
fn make_images(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let (w, h) = (720usize, 520usize);
    let mut rng = SplitMix64(42);
    let mut tex = vec![0f32; w * h];
    for _ in 0..900 {
        let (cx, cy) = (rng.range(0.0, w as f64) as f32, rng.range(0.0, h as f64) as f32);
        let r = rng.range(2.0, 18.0) as f32;
        let a = rng.range(-1.0, 1.0) as f32;
        let (x0, x1) = ((cx - 3.0 * r).max(0.0) as usize, ((cx + 3.0 * r) as usize).min(w - 1));
        let (y0, y1) = ((cy - 3.0 * r).max(0.0) as usize, ((cy + 3.0 * r) as usize).min(h - 1));
        for y in y0..=y1 {
            for x in x0..=x1 {
                let d2 = (x as f32 - cx).powi(2) + (y as f32 - cy).powi(2);
                tex[y * w + x] += a * (-d2 / (2.0 * r * r)).exp();
            }
        }
    }
    let (lo, hi) = tex.iter().fold((f32::MAX, f32::MIN), |(l, h), &v| (l.min(v), h.max(v)));
    for k in 0..4usize {
        let (ox, oy) = (40 * k, 15 * k);
        let img = image::GrayImage::from_fn(480, 360, |x, y| {
            let v = tex[(y as usize + oy) * w + x as usize + ox];
            image::Luma([(255.0 * (v - lo) / (hi - lo)) as u8])
        });
        img.save(dir.join(format!("view_{k}.png"))).unwrap();
    }
}

fn colmap(args: &[&str]) {
    let out = Command::new("colmap").args(args).output().expect("run colmap");
    assert!(
        out.status.success(),
        "colmap {args:?}: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A database made by COLMAP 3.8, shared by the tests of this file.
fn colmap_database() -> std::path::PathBuf {
    let dir = common::cached("database-4views-v1", |d| {
        make_images(&d.join("images"));
        let db = d.join("database.db");
        let (db, images) = (db.to_str().unwrap(), d.join("images"));
        colmap(&[
            "feature_extractor",
            "--database_path",
            db,
            "--image_path",
            images.to_str().unwrap(),
            "--ImageReader.single_camera",
            "1",
            "--ImageReader.camera_model",
            "SIMPLE_RADIAL",
            "--SiftExtraction.use_gpu",
            "0",
            "--SiftExtraction.num_threads",
            "2",
            "--SiftExtraction.max_num_features",
            "1500",
        ]);
        colmap(&[
            "exhaustive_matcher",
            "--database_path",
            db,
            "--SiftMatching.use_gpu",
            "0",
            "--SiftMatching.num_threads",
            "2",
        ]);
    });
    dir.join("database.db")
}

/// The same numbers, computed by Python's sqlite3 + numpy straight from the tables.
fn python_stats(db: &Path) -> serde_json::Value {
    let script = r#"
import sqlite3, sys, json
import numpy as np
c = sqlite3.connect(sys.argv[1])
images = [r[0] for r in c.execute('SELECT image_id FROM images')]
kp = {i: r for i, r in c.execute('SELECT image_id, rows FROM keypoints')}
for i, rows, cols, data in c.execute('SELECT image_id, rows, cols, data FROM keypoints'):
    assert np.frombuffer(data, np.float32).reshape(rows, cols).shape[1] == 6
per = [kp.get(i, 0) for i in images]
matched = [r for (r,) in c.execute('SELECT rows FROM matches') if r > 0]
ver = [(p, r) for p, r in c.execute('SELECT pair_id, rows FROM two_view_geometries') if r > 0]
seen = set()
for p, _ in ver:
    seen.add(p // 2147483647); seen.add(p % 2147483647)
print(json.dumps(dict(
    cameras=c.execute('SELECT COUNT(*) FROM cameras').fetchone()[0],
    images=len(images), keypoints_total=int(sum(per)), keypoints_mean=float(np.mean(per)),
    keypoints_min=int(min(per)), matched_pairs=len(matched), verified_pairs=len(ver),
    mean_inliers_per_verified_pair=float(np.mean([r for _, r in ver])) if ver else 0.0,
    images_without_verified_pair=len([i for i in images if i not in seen]),
    user_version=c.execute('PRAGMA user_version').fetchone()[0])))
"#;
    let out = Command::new("/usr/bin/python3").arg("-c").arg(script).arg(db).output().expect("python3");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

fn sampson(f: &Matrix3<f64>, x1: Vector3<f64>, x2: Vector3<f64>) -> f64 {
    let fx1 = f * x1;
    let ftx2 = f.transpose() * x2;
    let e = x2.dot(&fx1);
    e * e / (fx1.x.powi(2) + fx1.y.powi(2) + ftx2.x.powi(2) + ftx2.y.powi(2))
}

#[test]
fn reads_a_colmap_3_8_database() {
    if !common::require_colmap("reads_a_colmap_3_8_database") {
        return;
    }
    let path = colmap_database();
    let db = Database::open(&path).unwrap();
    assert_eq!(db.user_version(), 3800);
    let py = python_stats(&path);
    let ours = serde_json::to_value(db.stats().unwrap()).unwrap();
    for (k, v) in ours.as_object().unwrap() {
        let (a, b) = (v.as_f64().unwrap(), py[k].as_f64().unwrap());
        assert!((a - b).abs() <= 1e-9 * b.abs().max(1.0), "{k}: ours {a}, python {b}");
    }
    assert_eq!(py["images"], 4);
    assert!(py["verified_pairs"].as_u64().unwrap() >= 3, "{py}");

    let cams = db.cameras().unwrap();
    assert_eq!(cams.len(), 1);
    let cam = cams.values().next().unwrap();
    assert_eq!((cam.model.name(), cam.width, cam.height), ("SIMPLE_RADIAL", 480, 360));
    let images = db.images().unwrap();
    let by_name = db.image_ids_by_name().unwrap();
    for im in &images {
        assert_eq!(by_name[&im.name], im.id);
        let kp = db.keypoints(im.id).unwrap().unwrap();
        let desc = db.descriptors(im.id).unwrap().unwrap();
        assert_eq!((kp.cols, desc.cols), (6, 128));
        assert_eq!(kp.len(), desc.len());
        assert!(kp.len() > 100, "{}: {} keypoints", im.name, kp.len());
        let (x, y) = kp.xy(0);
        assert!((0.0..480.0).contains(&x) && (0.0..360.0).contains(&y));
    }
    // Verified pairs: the inliers satisfy the stored F (row-major, x2ᵀ F x1 = 0) and the stored
    // H (the views are shifted crops of one plane), in both orders of the ids.
    let pairs = db.two_view_geometry_counts().unwrap();
    let mut checked = 0;
    for p in pairs.iter().filter(|p| p.rows > 0) {
        assert_eq!(pair_from_id(pair_id(p.image_id2, p.image_id1)), (p.image_id1, p.image_id2));
        let (a, b) = (p.image_id1, p.image_id2);
        let (ka, kb) = (db.keypoints(a).unwrap().unwrap(), db.keypoints(b).unwrap().unwrap());
        let raw = db.matches(a, b).unwrap().unwrap();
        let raw_ba = db.matches(b, a).unwrap().unwrap();
        assert_eq!(raw.len(), raw_ba.len());
        assert!(raw.iter().zip(&raw_ba).all(|(m, n)| m[0] == n[1] && m[1] == n[0]));
        for (first, second, kf, ks) in [(a, b, &ka, &kb), (b, a, &kb, &ka)] {
            let g = db.two_view_geometry(first, second).unwrap().unwrap();
            assert_eq!(g.inliers.len(), p.rows);
            assert!([2, 3, 4, 5, 6].contains(&g.config), "config {}", g.config);
            let f = g.f.expect("F stored");
            let h = g.h.expect("H stored");
            let mut errs: Vec<f64> = Vec::new();
            let mut herrs: Vec<f64> = Vec::new();
            for m in &g.inliers {
                let (x1, y1) = kf.xy(m[0] as usize);
                let (x2, y2) = ks.xy(m[1] as usize);
                let p1 = Vector3::new(x1 as f64, y1 as f64, 1.0);
                let p2 = Vector3::new(x2 as f64, y2 as f64, 1.0);
                errs.push(sampson(&f, p1, p2));
                let hp = h * p1;
                herrs.push(((hp.x / hp.z - p2.x).powi(2) + (hp.y / hp.z - p2.y).powi(2)).sqrt());
            }
            errs.sort_by(f64::total_cmp);
            herrs.sort_by(f64::total_cmp);
            let (me, mh) = (errs[errs.len() / 2], herrs[herrs.len() / 2]);
            assert!(me < 1.0, "pair {first}→{second}: median Sampson error {me}");
            assert!(mh < 2.0, "pair {first}→{second}: median homography transfer error {mh} px");
            checked += 1;
        }
    }
    assert!(checked >= 6);
    // inspect on the database agrees with these numbers.
    let json: serde_json::Value =
        serde_json::from_str(&common::run_ok(["inspect".as_ref(), path.as_os_str(), "--json".as_ref()])).unwrap();
    assert_eq!(json["kind"], "database");
    assert_eq!(json["verified_pairs"], py["verified_pairs"]);
    assert_eq!(json["keypoints_total"], py["keypoints_total"]);
}

/// A database with COLMAP's tables plus what newer versions add (extra columns and tables,
/// no prior columns on images), written here.
fn newer_schema_database(path: &Path) {
    let c = rusqlite::Connection::open(path).unwrap();
    c.execute_batch(
        "CREATE TABLE cameras (camera_id INTEGER PRIMARY KEY, model INTEGER, width INTEGER, height INTEGER,
             params BLOB, prior_focal_length INTEGER, extra_future_column TEXT);
         CREATE TABLE images (image_id INTEGER PRIMARY KEY, name TEXT, camera_id INTEGER, frame_id INTEGER);
         CREATE TABLE keypoints (image_id INTEGER PRIMARY KEY, rows INTEGER, cols INTEGER, data BLOB);
         CREATE TABLE descriptors (image_id INTEGER PRIMARY KEY, rows INTEGER, cols INTEGER, data BLOB, type INTEGER);
         CREATE TABLE matches (pair_id INTEGER PRIMARY KEY, rows INTEGER, cols INTEGER, data BLOB);
         CREATE TABLE two_view_geometries (pair_id INTEGER PRIMARY KEY, rows INTEGER, cols INTEGER, data BLOB,
             config INTEGER, F BLOB, E BLOB, H BLOB, qvec BLOB, tvec BLOB, extra BLOB);
         CREATE TABLE rigs (rig_id INTEGER PRIMARY KEY);
         CREATE TABLE frames (frame_id INTEGER PRIMARY KEY);
         PRAGMA user_version = 3120;",
    )
    .unwrap();
    let f64s = |v: &[f64]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let u32s = |v: &[u32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    c.execute("INSERT INTO cameras VALUES (1, 9, 640, 480, ?1, 0, 'x')", [f64s(&[300.0, 320.0, 240.0, 0.1, 0.01])])
        .unwrap();
    for (id, name) in [(1, "a.jpg"), (2, "b.jpg"), (3, "c.jpg")] {
        c.execute("INSERT INTO images VALUES (?1, ?2, 1, 7)", rusqlite::params![id, name]).unwrap();
    }
    let kp: Vec<u8> = (0..3 * 4).flat_map(|k| (k as f32).to_le_bytes()).collect();
    c.execute("INSERT INTO keypoints VALUES (1, 3, 4, ?1)", [kp]).unwrap();
    let kp2: Vec<u8> = (0..5 * 2).flat_map(|k| (k as f32).to_le_bytes()).collect();
    c.execute("INSERT INTO keypoints VALUES (2, 5, 2, ?1)", [kp2]).unwrap();
    c.execute("INSERT INTO descriptors VALUES (1, 3, 128, ?1, 0)", [vec![7u8; 3 * 128]]).unwrap();
    c.execute(
        "INSERT INTO matches VALUES (?1, 2, 2, ?2)",
        rusqlite::params![pair_id(1, 2) as i64, u32s(&[0, 4, 2, 1])],
    )
    .unwrap();
    let f = [0.0, -1.0, 2.0, 1.0, 0.0, -3.0, -2.0, 3.0, 0.0];
    let h = [2.0, 0.0, 1.0, 0.0, 2.0, 0.0, 0.0, 0.0, 1.0];
    c.execute(
        "INSERT INTO two_view_geometries VALUES (?1, 1, 2, ?2, 3, ?3, ?3, ?4, ?5, ?6, NULL)",
        rusqlite::params![
            pair_id(1, 2) as i64,
            u32s(&[2, 1]),
            f64s(&f),
            f64s(&h),
            f64s(&[1.0, 0.0, 0.0, 0.0]),
            f64s(&[1.0, 2.0, 3.0])
        ],
    )
    .unwrap();
}

#[test]
fn tolerates_newer_schemas_and_orients_pairs() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("database.db");
    newer_schema_database(&path);
    let db = Database::open(&path).unwrap();
    assert_eq!(db.user_version(), 3120);
    let cams = db.cameras().unwrap();
    assert_eq!(cams[&1].model.name(), "RADIAL_FISHEYE");
    assert_eq!(cams[&1].params, vec![300.0, 320.0, 240.0, 0.1, 0.01]);
    assert_eq!(db.images().unwrap().len(), 3);
    let kp = db.keypoints(1).unwrap().unwrap();
    assert_eq!((kp.cols, kp.len(), kp.xy(2)), (4, 3, (8.0, 9.0)));
    assert_eq!(db.keypoints(2).unwrap().unwrap().len(), 5);
    assert_eq!(db.keypoints(3).unwrap(), None);
    assert_eq!(db.descriptors(1).unwrap().unwrap().len(), 3);
    assert_eq!(db.matches(1, 2).unwrap().unwrap(), vec![[0, 4], [2, 1]]);
    assert_eq!(db.matches(2, 1).unwrap().unwrap(), vec![[4, 0], [1, 2]]);
    assert_eq!(db.matches(1, 3).unwrap(), None);
    let g = db.two_view_geometry(1, 2).unwrap().unwrap();
    let f = Matrix3::new(0.0, -1.0, 2.0, 1.0, 0.0, -3.0, -2.0, 3.0, 0.0);
    assert_eq!((g.config, g.inliers.clone(), g.f), (3, vec![[2, 1]], Some(f)));
    let r = db.two_view_geometry(2, 1).unwrap().unwrap();
    assert_eq!(r.inliers, vec![[1, 2]]);
    assert_eq!(r.f, Some(f.transpose()));
    let hinv = r.h.unwrap();
    assert!((hinv * g.h.unwrap() - Matrix3::identity()).norm() < 1e-12);
    assert!((r.tvec.unwrap() + Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-12);
    let s = db.stats().unwrap();
    assert_eq!((s.images, s.keypoints_total, s.keypoints_min, s.matched_pairs, s.verified_pairs), (3, 8, 0, 1, 1));
    assert_eq!((s.mean_inliers_per_verified_pair, s.images_without_verified_pair), (1.0, 1));
}

#[test]
fn rejects_files_that_are_not_colmap_databases() {
    let tmp = tempfile::tempdir().unwrap();
    let text = tmp.path().join("notes.db");
    std::fs::write(&text, "this is not a database, it is long enough to have a header of some sort\n".repeat(20))
        .unwrap();
    let e = Database::open(&text).err().unwrap().to_string();
    assert!(
        e.contains("notes.db") && e.contains("not a COLMAP database") && e.contains("not a SQLite database"),
        "{e}"
    );
    let other = tmp.path().join("other.sqlite");
    rusqlite::Connection::open(&other).unwrap().execute_batch("CREATE TABLE users (id INTEGER);").unwrap();
    let e = Database::open(&other).err().unwrap().to_string();
    assert!(e.contains("missing table(s) cameras, images") && e.contains("found: users"), "{e}");
    let e = Database::open(&tmp.path().join("missing.db")).err().unwrap().to_string();
    assert!(e.contains("missing.db"), "{e}");
    // A keypoints blob whose size does not match its shape is an error naming the image.
    let path = tmp.path().join("database.db");
    newer_schema_database(&path);
    rusqlite::Connection::open(&path)
        .unwrap()
        .execute("UPDATE keypoints SET rows = 1000000 WHERE image_id = 1", [])
        .unwrap();
    let db = Database::open(&path).unwrap();
    let e = db.keypoints(1).unwrap_err().to_string();
    assert!(e.contains("keypoints") && e.contains("image_id 1") && e.contains("does not match"), "{e}");
    // Through the CLI: non-zero exit and the message.
    let out = common::run_bin(["inspect".as_ref(), other.as_os_str()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a COLMAP database"));
}

/// A window's database ([`write_subset`]): the named images, their keypoints, the geometries
/// among them, the rest of the schema as it was; the source untouched.
#[test]
fn a_subset_keeps_its_images_rows_and_the_schema() {
    use vq3d_colmap::colmap::database::write_subset;
    if !common::require_colmap("a_subset_keeps_its_images_rows_and_the_schema") {
        return;
    }
    let src = colmap_database();
    let before = std::fs::read(&src).unwrap();
    let full = Database::open(&src).unwrap();
    let images = full.images().unwrap();
    assert_eq!(images.len(), 4);
    let keep: Vec<String> = images[1..].iter().map(|i| i.name.clone()).collect();
    let tmp = tempfile::tempdir().unwrap();
    let dst = tmp.path().join("window.db");
    std::fs::write(&dst, b"an older copy, replaced").unwrap();
    let n = write_subset(&src, &dst, &keep).unwrap();
    assert_eq!((n.images, n.keypoints, n.two_view_geometries), (3, 3, 3), "{n:?}");
    let sub = Database::open(&dst).unwrap();
    assert_eq!(sub.user_version(), full.user_version());
    assert_eq!(sub.cameras().unwrap(), full.cameras().unwrap());
    assert_eq!(sub.images().unwrap(), images[1..].to_vec());
    for im in &images[1..] {
        assert_eq!(sub.keypoints(im.id).unwrap(), full.keypoints(im.id).unwrap(), "image {}", im.id);
        assert_eq!(sub.descriptors(im.id).unwrap(), None, "descriptors are left out");
        for other in &images[1..] {
            if other.id > im.id {
                let g = sub.two_view_geometry(im.id, other.id).unwrap().expect("a pair of the subset");
                let f = full.two_view_geometry(im.id, other.id).unwrap().unwrap();
                assert_eq!((g.config, &g.inliers, g.f, g.e, g.h), (f.config, &f.inliers, f.f, f.e, f.h));
                assert_eq!(sub.matches(im.id, other.id).unwrap(), None, "raw matches are left out");
            }
        }
        assert_eq!(sub.two_view_geometry(images[0].id, im.id).unwrap(), None);
    }
    // The name index comes along (COLMAP looks images up by name).
    let c = rusqlite::Connection::open(&dst).unwrap();
    let indexes: i64 = c
        .query_row("SELECT count(*) FROM sqlite_master WHERE type = 'index' AND sql IS NOT NULL", [], |r| r.get(0))
        .unwrap();
    let c0 = rusqlite::Connection::open(&src).unwrap();
    let want: i64 = c0
        .query_row("SELECT count(*) FROM sqlite_master WHERE type = 'index' AND sql IS NOT NULL", [], |r| r.get(0))
        .unwrap();
    assert_eq!(indexes, want);
    drop((c, c0));
    assert!(std::fs::read(&src).unwrap() == before, "the source database changed");
    // A name the database does not have: an error naming it, before anything is written.
    let e = write_subset(&src, &dst, &["nope.jpg".to_string()]).unwrap_err().to_string();
    assert!(e.contains("nope.jpg") && e.contains("no such image"), "{e}");
}

#[test]
fn a_subset_of_a_newer_schema_copies_its_extra_tables() {
    use vq3d_colmap::colmap::database::write_subset;
    let tmp = tempfile::tempdir().unwrap();
    // A folder name that a SQLite URI must escape.
    let dir = tmp.path().join("clip 50%41#1?");
    std::fs::create_dir_all(&dir).unwrap();
    let src = dir.join("database.db");
    newer_schema_database(&src);
    let c = rusqlite::Connection::open(&src).unwrap();
    c.execute_batch("INSERT INTO rigs VALUES (1); INSERT INTO frames VALUES (7);").unwrap();
    drop(c);
    let dst = tmp.path().join("w.db");
    // Files left by an earlier window's mapper: a stale WAL must not be replayed into the new copy.
    for ext in ["-wal", "-shm", "-journal"] {
        std::fs::write(format!("{}{ext}", dst.display()), b"stale").unwrap();
    }
    let n = write_subset(&src, &dst, &["a.jpg".into(), "b.jpg".into()]).unwrap();
    assert_eq!((n.images, n.keypoints, n.two_view_geometries), (2, 2, 1));
    for ext in ["-wal", "-shm", "-journal"] {
        let p = format!("{}{ext}", dst.display());
        assert!(std::fs::read(&p).map_or(true, |b| b != b"stale"), "{p} was left as it was");
    }
    let sub = Database::open(&dst).unwrap();
    assert_eq!(sub.user_version(), 3120);
    assert_eq!(sub.cameras().unwrap()[&1].params, vec![300.0, 320.0, 240.0, 0.1, 0.01]);
    assert_eq!(sub.two_view_geometry(1, 2).unwrap().unwrap().inliers, vec![[2, 1]]);
    let c = rusqlite::Connection::open(&dst).unwrap();
    let count = |t: &str| c.query_row(&format!("SELECT count(*) FROM {t}"), [], |r| r.get::<_, i64>(0)).unwrap();
    assert_eq!((count("rigs"), count("frames"), count("images"), count("descriptors")), (1, 1, 2, 0));
    // The extra column of `images` is kept.
    let frame: i64 = c.query_row("SELECT frame_id FROM images WHERE name = 'b.jpg'", [], |r| r.get(0)).unwrap();
    assert_eq!(frame, 7);
}

/// Removing a database with its SQLite side files: missing ones are fine; one that cannot be
/// removed is named in the error.
#[test]
fn database_files_are_removed_with_their_side_files() {
    use vq3d_colmap::colmap::database::remove_database_files;
    let tmp = tempfile::tempdir().unwrap();
    let db = tmp.path().join("window.db");
    std::fs::write(&db, b"db").unwrap();
    std::fs::write(tmp.path().join("window.db-wal"), b"wal").unwrap();
    remove_database_files(&db).unwrap();
    assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 0);
    remove_database_files(&db).unwrap();
    std::fs::create_dir(tmp.path().join("window.db-shm")).unwrap();
    let (p, _) = remove_database_files(&db).unwrap_err();
    assert_eq!(p, tmp.path().join("window.db-shm"));
}
