//! Sparse model I/O: round trips, agreement with COLMAP 3.8's own tools (`model_converter`,
//! `model_analyzer`), byte-identical conversions, and bad input (truncation at every byte,
//! impossible counts, unknown models, NUL-less names, NaN, a half COLMAP ≥ 3.12 layout). COLMAP
//! ≥ 3.12's layout itself: tests/model_io_v312.rs and tests/model_pycolmap.rs.

mod common;

use std::path::Path;
use std::process::Command;

use vq3d_colmap::colmap::model::random::{RandomModel, random_reconstruction};
use vq3d_colmap::colmap::model::{
    ModelError, ModelFormat, ModelOrder, Reconstruction, binary, read_model, read_model_ordered, read_sparse, text,
    write_model, write_model_bin, write_model_txt,
};

fn small() -> Reconstruction {
    random_reconstruction(&RandomModel { seed: 7, ..Default::default() })
}

fn colmap(args: &[&str]) {
    let out = Command::new("colmap").args(args).output().expect("run colmap");
    assert!(
        out.status.success(),
        "colmap {args:?} failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn convert(input: &Path, output: &Path, ty: &str) {
    std::fs::create_dir_all(output).unwrap();
    colmap(&[
        "model_converter",
        "--input_path",
        input.to_str().unwrap(),
        "--output_path",
        output.to_str().unwrap(),
        "--output_type",
        ty,
    ]);
}

#[test]
fn bin_and_txt_round_trip_in_process() {
    let rec = small();
    let tmp = tempfile::tempdir().unwrap();
    for format in [ModelFormat::Binary, ModelFormat::Text] {
        let d = tmp.path().join(format!("{format:?}"));
        write_model(&rec, &d, format, None).unwrap();
        let back = read_model(&d).unwrap();
        // Quaternions are re-normalized on reading (as COLMAP does): equal to the last bits or so.
        assert_eq!(back.cameras, rec.cameras);
        assert_eq!(back.points3d, rec.points3d);
        for (id, im) in &rec.images {
            let b = &back.images[id];
            assert_eq!((b.id, b.camera_id, &b.name, &b.points2d), (im.id, im.camera_id, &im.name, &im.points2d));
            assert_eq!(b.cam_from_world.translation, im.cam_from_world.translation);
            assert!((b.cam_from_world.rotation.coords - im.cam_from_world.rotation.coords).norm() < 1e-15);
        }
        // A second pass is a fixed point, bit for bit.
        let d2 = tmp.path().join(format!("{format:?}2"));
        write_model(&back, &d2, format, None).unwrap();
        assert_eq!(read_model(&d2).unwrap(), back);
    }
}

/// A model whose files list records in a scrambled order (as COLMAP's own files do).
fn scrambled_order(rec: &Reconstruction, seed: u64) -> ModelOrder {
    let mut rng = vq3d_colmap::colmap::model::random::SplitMix64(seed);
    let mut o = ModelOrder::sorted(rec);
    fn shuffle<T>(v: &mut [T], rng: &mut vq3d_colmap::colmap::model::random::SplitMix64) {
        for i in (1..v.len()).rev() {
            v.swap(i, rng.below(i as u64 + 1) as usize);
        }
    }
    shuffle(&mut o.cameras, &mut rng);
    shuffle(&mut o.images, &mut rng);
    shuffle(&mut o.points3d, &mut rng);
    o
}

#[test]
fn colmap_reads_our_models_field_by_field() {
    if !common::require_colmap("colmap_reads_our_models_field_by_field") {
        return;
    }
    let rec = small();
    let tmp = tempfile::tempdir().unwrap();
    let (ours_bin, ours_txt) = (tmp.path().join("ours_bin"), tmp.path().join("ours_txt"));
    write_model_bin(&rec, &ours_bin).unwrap();
    write_model_txt(&rec, &ours_txt).unwrap();
    let expect = read_model(&ours_bin).unwrap();
    assert_eq!(read_model(&ours_txt).unwrap(), expect);
    // bin → txt and txt → bin by COLMAP, read back here: every field equal.
    let (c_txt, c_bin) = (tmp.path().join("colmap_txt"), tmp.path().join("colmap_bin"));
    convert(&ours_bin, &c_txt, "TXT");
    convert(&ours_txt, &c_bin, "BIN");
    assert!(c_txt.join("images.txt").exists() && c_bin.join("images.bin").exists());
    for d in [&c_txt, &c_bin] {
        let got = read_model(d).unwrap();
        assert_eq!(got.cameras, expect.cameras, "{}", d.display());
        assert_eq!(got.images, expect.images, "{}", d.display());
        assert_eq!(got.points3d, expect.points3d, "{}", d.display());
    }
}

#[test]
fn bin_txt_bin_is_byte_identical_to_model_converter() {
    if !common::require_colmap("bin_txt_bin_is_byte_identical_to_model_converter") {
        return;
    }
    // Enough images that COLMAP's normalization of each quaternion on reading *and* on writing
    // shows (a single normalization differs from two in the last bit for a few % of them).
    let rec = random_reconstruction(&RandomModel {
        seed: 11,
        images: 300,
        points2d_per_image: 20,
        points3d: 2000,
        ..Default::default()
    });
    let tmp = tempfile::tempdir().unwrap();
    for (k, order) in [ModelOrder::sorted(&rec), scrambled_order(&rec, 5)].into_iter().enumerate() {
        let m0 = tmp.path().join(format!("m0_{k}"));
        write_model(&rec, &m0, ModelFormat::Binary, Some(&order)).unwrap();
        // COLMAP: bin → txt → bin.
        let (c1, c2) = (tmp.path().join(format!("c1_{k}")), tmp.path().join(format!("c2_{k}")));
        convert(&m0, &c1, "TXT");
        convert(&c1, &c2, "BIN");
        // Ours: the same two conversions, writing records in the order COLMAP 3.8 would.
        let (o1, o2) = (tmp.path().join(format!("o1_{k}")), tmp.path().join(format!("o2_{k}")));
        let (r0, ord0) = read_model_ordered(&m0).unwrap();
        assert_eq!(ord0, order);
        write_model(&r0, &o1, ModelFormat::Text, Some(&ord0.colmap38_after_reading())).unwrap();
        let (r1, ord1) = read_model_ordered(&o1).unwrap();
        write_model(&r1, &o2, ModelFormat::Binary, Some(&ord1.colmap38_after_reading())).unwrap();
        for (ours, theirs, ext) in [(&o1, &c1, "txt"), (&o2, &c2, "bin")] {
            for name in ["cameras", "images", "points3D"] {
                let f = format!("{name}.{ext}");
                let a = std::fs::read(ours.join(&f)).unwrap();
                let b = std::fs::read(theirs.join(&f)).unwrap();
                if a != b {
                    let at = a.iter().zip(&b).position(|(x, y)| x != y).unwrap_or(a.len().min(b.len()));
                    let lo = at.saturating_sub(80);
                    panic!(
                        "{f} (order {k}) differs at byte {at} (ours {} bytes, COLMAP {} bytes):\nours:   {:?}\ncolmap: {:?}",
                        a.len(),
                        b.len(),
                        String::from_utf8_lossy(&a[lo..(at + 80).min(a.len())]),
                        String::from_utf8_lossy(&b[lo..(at + 80).min(b.len())])
                    );
                }
            }
        }
    }
}

fn tiny() -> Reconstruction {
    random_reconstruction(&RandomModel {
        seed: 3,
        cameras: 2,
        images: 3,
        points2d_per_image: 4,
        points3d: 5,
        unmatched_fraction: 0.3,
        all_camera_models: false,
    })
}

fn msg(e: impl std::fmt::Display) -> String {
    e.to_string()
}

#[test]
fn every_truncation_of_a_small_bin_is_an_error() {
    let tmp = tempfile::tempdir().unwrap();
    write_model_bin(&tiny(), tmp.path()).unwrap();
    type Parse = fn(&[u8]) -> Result<(), ModelError>;
    let files: [(&str, Parse); 3] = [
        ("cameras.bin", |b| binary::parse_cameras(b).map(|_| ())),
        ("images.bin", |b| binary::parse_images(b).map(|_| ())),
        ("points3D.bin", |b| binary::parse_points3d(b).map(|_| ())),
    ];
    for (name, parse) in files {
        let bytes = std::fs::read(tmp.path().join(name)).unwrap();
        assert!(bytes.len() > 40, "{name}: {} bytes", bytes.len());
        parse(&bytes).unwrap();
        for cut in 0..bytes.len() {
            let e = parse(&bytes[..cut]).expect_err(&format!("{name} cut at {cut} must not parse"));
            assert!(msg(&e).contains(name), "{name} cut at {cut}: {e}");
        }
        // One extra byte is also an error (trailing garbage).
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(msg(parse(&longer).unwrap_err()).contains("unexpected bytes"));
    }
    // Through the folder reader too: a cut images.bin fails and names the file.
    let bytes = std::fs::read(tmp.path().join("images.bin")).unwrap();
    std::fs::write(tmp.path().join("images.bin"), &bytes[..bytes.len() / 2]).unwrap();
    let e = msg(read_model(tmp.path()).unwrap_err());
    assert!(e.contains("images.bin") && e.contains("image #") && e.contains("truncated"), "{e}");
}

/// Writes `tiny()` as binary and lets `patch` edit one file's bytes.
fn patched(file: &str, patch: impl FnOnce(&mut Vec<u8>)) -> (tempfile::TempDir, String) {
    let tmp = tempfile::tempdir().unwrap();
    write_model_bin(&tiny(), tmp.path()).unwrap();
    let p = tmp.path().join(file);
    let mut b = std::fs::read(&p).unwrap();
    patch(&mut b);
    std::fs::write(&p, &b).unwrap();
    let e = msg(read_model(tmp.path()).expect_err("patched model must not read"));
    (tmp, e)
}

#[test]
fn bad_binary_inputs_name_file_record_and_expectation() {
    // Counts larger than the file can hold: no allocation, a clear error.
    let (_t, e) = patched("cameras.bin", |b| b[..8].copy_from_slice(&u64::MAX.to_le_bytes()));
    assert!(e.contains("cameras.bin") && e.contains("number of cameras is 18446744073709551615"), "{e}");
    let (_t, e) = patched("points3D.bin", |b| b[..8].copy_from_slice(&1000u64.to_le_bytes()));
    assert!(e.contains("points3D.bin") && e.contains("number of points is 1000") && e.contains("hold at most"), "{e}");
    // A count the file could hold but does not: a truncation error at the first missing record.
    let (_t, e) = patched("points3D.bin", |b| b[..8].copy_from_slice(&6u64.to_le_bytes()));
    assert!(e.contains("point3D #5") && e.contains("expected point3D id"), "{e}");
    // Number of 2D points of the first image (after id, pose, camera id, name + NUL).
    let (_t, e) = patched("images.bin", |b| {
        let nul = 72 + b[72..].iter().position(|&c| c == 0).unwrap();
        b[nul + 1..nul + 9].copy_from_slice(&(1u64 << 60).to_le_bytes());
    });
    assert!(e.contains("images.bin") && e.contains("image #0 (id") && e.contains("number of 2D points"), "{e}");
    // Unknown camera model id.
    let (_t, e) = patched("cameras.bin", |b| b[12..16].copy_from_slice(&99i32.to_le_bytes()));
    assert!(e.contains("camera #0 (id") && e.contains("unknown camera model id 99") && e.contains("byte 12"), "{e}");
    // A name without its NUL: the last image's name runs to the end of the file.
    let (_t, e) = patched("images.bin", |b| {
        let n = b.len();
        b.truncate(n - 8 - 24 * 4); // drop the last image's points and count...
        b.pop(); // ...and its NUL
    });
    assert!(e.contains("image #2") && e.contains("not NUL-terminated"), "{e}");
    // NaN coordinates: a 3D point and a 2D point.
    let (_t, e) = patched("points3D.bin", |b| b[16..24].copy_from_slice(&f64::NAN.to_le_bytes()));
    assert!(e.contains("point3D #0 (id") && e.contains("finite") && e.contains("NaN"), "{e}");
    let (_t, e) = patched("images.bin", |b| {
        let nul = 72 + b[72..].iter().position(|&c| c == 0).unwrap();
        b[nul + 9..nul + 17].copy_from_slice(&f64::NAN.to_le_bytes());
    });
    assert!(e.contains("image #0 (id") && e.contains("2D point 0") && e.contains("finite"), "{e}");
    // A 2D point referencing a 3D point that does not exist.
    let (_t, e) = patched("images.bin", |b| {
        let nul = 72 + b[72..].iter().position(|&c| c == 0).unwrap();
        b[nul + 25..nul + 33].copy_from_slice(&123456u64.to_le_bytes());
    });
    assert!(e.contains("point3D id 123456 is not in the points3D file"), "{e}");
}

#[test]
fn bad_text_inputs_name_file_line_and_expectation() {
    let tmp = tempfile::tempdir().unwrap();
    write_model_txt(&tiny(), tmp.path()).unwrap();
    let edit = |file: &str, from: &str, to: &str| {
        let p = tmp.path().join(file);
        let s = std::fs::read_to_string(&p).unwrap();
        std::fs::write(&p, s.replacen(from, to, 1)).unwrap();
        let e = msg(read_model(tmp.path()).unwrap_err());
        std::fs::write(&p, s).unwrap();
        e
    };
    let e = edit("cameras.txt", "PINHOLE", "PINHOLEX");
    assert!(
        e.contains("cameras.txt") && e.contains("line 4") && e.contains("unknown camera model \"PINHOLEX\""),
        "{e}"
    );
    let e = edit("images.txt", "frame_000000.jpg", "frame 0.jpg");
    assert!(e.contains("images.txt") && e.contains("line 5") && e.contains("cannot contain spaces"), "{e}");
    let first_point =
        std::fs::read_to_string(tmp.path().join("points3D.txt")).unwrap().lines().nth(3).unwrap().to_string();
    let id = first_point.split(' ').next().unwrap().to_string();
    let e = edit("points3D.txt", &format!("\n{id} "), &format!("\n{id} nan "));
    assert!(e.contains("points3D.txt") && e.contains("point3D #0"), "{e}");
    assert!(read_model(tmp.path()).is_ok());
    // Writers refuse names that the text layout cannot hold, before writing anything.
    let mut rec = tiny();
    rec.images.values_mut().next().unwrap().name = "a b.jpg".into();
    let out = tmp.path().join("out");
    let e = msg(write_model_txt(&rec, &out).unwrap_err());
    assert!(e.contains("images.txt") && e.contains("whitespace"), "{e}");
    assert!(!out.join("cameras.txt").exists());
}

#[test]
fn folders_sparse_lists_and_newer_colmap_layouts() {
    let tmp = tempfile::tempdir().unwrap();
    let e = msg(read_model(tmp.path()).unwrap_err());
    assert!(e.contains("not a COLMAP model folder"), "{e}");
    let sparse = tmp.path().join("sparse");
    for (k, seed) in [("0", 1), ("1", 2), ("10", 3), ("2", 4)] {
        let rec = random_reconstruction(&RandomModel { seed, images: 2 + seed as usize, ..Default::default() });
        if k == "1" {
            write_model_txt(&rec, &sparse.join(k)).unwrap();
        } else {
            write_model_bin(&rec, &sparse.join(k)).unwrap();
        }
    }
    std::fs::create_dir_all(sparse.join("logs")).unwrap();
    let all = read_sparse(&sparse).unwrap();
    let names: Vec<&str> = all.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["0", "1", "2", "10"]);
    assert_eq!(all.iter().map(|(_, r)| r.images.len()).collect::<Vec<_>>(), [3, 4, 6, 5]);
    let one = read_sparse(&sparse.join("2")).unwrap();
    assert_eq!(one.len(), 1);
    assert_eq!(one[0].0, "2");
    // Incomplete model.
    std::fs::remove_file(sparse.join("2/points3D.bin")).unwrap();
    let e = msg(read_model(&sparse.join("2")).unwrap_err());
    assert!(e.contains("incomplete COLMAP model") && e.contains("cameras.bin"), "{e}");
    // COLMAP ≥ 3.12 writes rigs.bin and frames.bin: the folder is then read in that layout (see
    // tests/model_io_v312.rs), which needs both files and every image in a frame.
    std::fs::write(sparse.join("0/rigs.bin"), 0u64.to_le_bytes()).unwrap();
    for e in [msg(read_model(&sparse.join("0")).unwrap_err()), msg(read_sparse(&sparse).unwrap_err())] {
        assert!(e.contains("incomplete COLMAP ≥ 3.12 model") && e.contains("frames.bin is missing"), "{e}");
    }
    std::fs::write(sparse.join("0/frames.bin"), 0u64.to_le_bytes()).unwrap();
    let e = msg(read_model(&sparse.join("0")).unwrap_err());
    assert!(e.contains("images.bin") && e.contains("is in no frame"), "{e}");
}

#[test]
fn text_parsers_reject_garbage_without_panicking() {
    for bad in [&b"1 PINHOLE 10 10 1 2 3\n"[..], b"x", b"1 SIMPLE_PINHOLE 10 10 1 2 3 4\n", b"\xff\xfe\n"] {
        assert!(text::parse_cameras(bad).is_err());
    }
    assert!(text::parse_images(b"1 1 0 0 0 0 0 0 1 a.jpg\n1 2\n").is_err());
    assert!(text::parse_images(b"1 1 0 0 0 0 0 0 1 a.jpg\n").is_err());
    assert!(text::parse_points3d(b"1 0 0 0 1 2 300 0\n").is_err());
    assert!(text::parse_points3d(b"1 0 0 0 1 2 3 0 1\n").is_err());
    // COLMAP's quirks are accepted: empty 2D-point line, trailing space after an empty track.
    assert_eq!(text::parse_images(b"# c\n1 1 0 0 0 0 0 0 1 a.jpg\n\n").unwrap().len(), 1);
    assert_eq!(text::parse_points3d(b"7 0 0 0 1 2 3 -1 \n").unwrap()[&7].error, -1.0);
}

/// `colmap model_analyzer`'s "Key: value" lines.
fn model_analyzer(dir: &Path) -> std::collections::BTreeMap<String, f64> {
    let out = Command::new("colmap").args(["model_analyzer", "--path", dir.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // COLMAP 3.8 logs these through glog (stderr) or stdout depending on flags: read both.
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    text.lines()
        .filter_map(|l| {
            let l = l.rsplit("] ").next().unwrap_or(l);
            let (k, v) = l.split_once(": ")?;
            Some((k.trim().to_string(), v.trim().trim_end_matches("px").parse().ok()?))
        })
        .collect()
}

#[test]
fn model_analyzer_agrees_with_inspect() {
    if !common::require_colmap("model_analyzer_agrees_with_inspect") {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let sparse = tmp.path().join("sparse");
    let models = [
        random_reconstruction(&RandomModel { seed: 21, images: 30, points3d: 500, ..Default::default() }),
        random_reconstruction(&RandomModel {
            seed: 22,
            images: 7,
            points2d_per_image: 90,
            points3d: 120,
            ..Default::default()
        }),
    ];
    write_model_bin(&models[0], &sparse.join("0")).unwrap();
    write_model_txt(&models[1], &sparse.join("1")).unwrap();
    let json: serde_json::Value =
        serde_json::from_str(&common::run_ok(["inspect".as_ref(), sparse.as_os_str(), "--json".as_ref()])).unwrap();
    assert_eq!(json["kind"], "sparse");
    let rows = json["models"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for (k, row) in rows.iter().enumerate() {
        assert_eq!(row["name"], k.to_string());
        let dir = sparse.join(k.to_string());
        let single: serde_json::Value =
            serde_json::from_str(&common::run_ok(["inspect".as_ref(), dir.as_os_str(), "--json".as_ref()])).unwrap();
        assert_eq!(single["kind"], "model");
        let theirs = model_analyzer(&dir);
        for (key, field) in [
            ("Cameras", "cameras"),
            ("Images", "images"),
            ("Registered images", "registered_images"),
            ("Points", "points"),
            ("Observations", "observations"),
        ] {
            assert_eq!(row[field].as_f64().unwrap(), theirs[key], "{key} of model {k}");
            assert_eq!(single[field], row[field]);
        }
        for (key, field) in [
            ("Mean track length", "mean_track_length"),
            ("Mean observations per image", "mean_observations_per_image"),
            ("Mean reprojection error", "mean_reprojection_error"),
        ] {
            let (a, b) = (row[field].as_f64().unwrap(), theirs[key]);
            assert!((a - b).abs() <= 1e-6, "{key} of model {k}: ours {a}, COLMAP {b}");
        }
        // The counts are not trivial: some 2D points are unmatched, some errors are -1.
        assert!(theirs["Observations"] > 0.0 && theirs["Observations"] < (30 * 50) as f64 + 1.0);
    }
    // The text output uses model_analyzer's lines.
    let text = common::run_ok(["inspect".as_ref(), sparse.join("0").as_os_str()]);
    assert!(text.contains("Registered images: 30\n") && text.contains("Mean reprojection error: "), "{text}");
}

#[test]
fn inspect_fails_cleanly_on_bad_input() {
    let tmp = tempfile::tempdir().unwrap();
    write_model_bin(&tiny(), tmp.path()).unwrap();
    let p = tmp.path().join("cameras.bin");
    let b = std::fs::read(&p).unwrap();
    std::fs::write(&p, &b[..b.len() - 3]).unwrap();
    let out = common::run_bin(["inspect".as_ref(), tmp.path().as_os_str()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("cameras.bin") && err.contains("camera #1") && !err.contains("panicked"), "{err}");
    let empty = tempfile::tempdir().unwrap();
    let out = common::run_bin(["inspect".as_ref(), empty.path().as_os_str()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("sparse folder"));
}
