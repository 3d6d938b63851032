//! COLMAP ≥ 3.12 models (rigs, frames) without COLMAP: round trips of a model with a real
//! multi-camera rig in .bin and .txt, conversion between the 3.8 and 3.12 layouts, moving a
//! model by a similarity, truncation at every byte of rigs.bin / frames.bin / images.bin, and
//! bad input (dangling rigs, frames and images; unknown sensor types; inconsistent poses) named
//! by file and record. Against pycolmap itself: tests/model_pycolmap.rs.

mod common;

use vq3d_colmap::colmap::model::random::{RandomModel, random_reconstruction, random_rig_reconstruction};
use vq3d_colmap::colmap::model::{
    ModelError, ModelFormat, ModelLayout, Reconstruction, SensorType, binary, read_model, text, write_model,
    write_model_bin, write_model_txt,
};
use vq3d_colmap::geometry::Sim3;

fn rig_model() -> Reconstruction {
    random_rig_reconstruction(&RandomModel { seed: 31, cameras: 3, images: 15, ..Default::default() })
}

fn tiny_rig() -> Reconstruction {
    random_rig_reconstruction(&RandomModel {
        seed: 4,
        cameras: 2,
        images: 4,
        points2d_per_image: 3,
        points3d: 4,
        unmatched_fraction: 0.3,
        all_camera_models: false,
    })
}

fn msg(e: impl std::fmt::Display) -> String {
    e.to_string()
}

#[test]
fn rig_model_round_trips_bit_for_bit_in_both_formats() {
    let rec = rig_model();
    assert_eq!(rec.layout, ModelLayout::Colmap312);
    let rig = rec.rigs.values().next().unwrap();
    assert_eq!((rec.rigs.len(), rig.num_sensors()), (1, 4), "3 cameras and an IMU");
    assert!(rec.frames.values().all(|f| f.data_ids.len() == 3), "one image per camera per frame");
    let tmp = tempfile::tempdir().unwrap();
    for format in [ModelFormat::Binary, ModelFormat::Text] {
        let d = tmp.path().join(format!("{format:?}"));
        write_model(&rec, &d, format, None).unwrap();
        let ext = if format == ModelFormat::Binary { "bin" } else { "txt" };
        for n in ["rigs", "cameras", "frames", "images", "points3D"] {
            assert!(d.join(format!("{n}.{ext}")).is_file(), "{n}.{ext}");
        }
        // Quaternions are kept as stored in this layout: the model comes back equal, bit for bit.
        let back = read_model(&d).unwrap();
        assert_eq!(back, rec, "{format:?}");
        // And a second write gives the same bytes.
        let d2 = tmp.path().join(format!("{format:?}2"));
        write_model(&back, &d2, format, None).unwrap();
        for n in ["rigs", "cameras", "frames", "images", "points3D"] {
            let f = format!("{n}.{ext}");
            assert_eq!(std::fs::read(d.join(&f)).unwrap(), std::fs::read(d2.join(&f)).unwrap(), "{f}");
        }
    }
    // Text and binary hold the same model.
    assert_eq!(read_model(&tmp.path().join("Text")).unwrap(), read_model(&tmp.path().join("Binary")).unwrap());
    let rigs = std::fs::read_to_string(tmp.path().join("Text/rigs.txt")).unwrap();
    let line = rigs.lines().nth(3).unwrap();
    assert!(
        line.starts_with(&format!("{} 4 CAMERA {} CAMERA ", rig.id, rig.id)) && line.ends_with(" IMU 1 0"),
        "{line}"
    );
}

#[test]
fn layouts_convert_both_ways_and_writing_3_8_drops_rigs_and_frames() {
    let legacy = random_reconstruction(&RandomModel { seed: 8, ..Default::default() });
    let newer = legacy.to_layout(ModelLayout::Colmap312);
    // What COLMAP ≥ 3.12 makes of a legacy model: one rig per camera, one frame per image.
    assert_eq!(newer.rigs.len(), legacy.cameras.len());
    assert_eq!(newer.frames.len(), legacy.images.len());
    for im in legacy.images.values() {
        let f = &newer.frames[&im.id];
        assert_eq!((f.rig_id, f.rig_from_world), (im.camera_id, im.cam_from_world));
        assert_eq!(f.image_ids().collect::<Vec<_>>(), [im.id]);
    }
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("m");
    write_model_bin(&newer, &d).unwrap();
    assert!(d.join("rigs.bin").is_file() && d.join("frames.bin").is_file());
    let back = read_model(&d).unwrap();
    assert_eq!(back.layout, ModelLayout::Colmap312);
    assert_eq!((back.cameras.clone(), back.points3d.clone()), (legacy.cameras.clone(), legacy.points3d.clone()));
    // Into the same folder in the 3.8 layout: the newer files go, the folder reads as 3.8 again.
    let old = back.to_layout(ModelLayout::Colmap38);
    assert!(old.rigs.is_empty() && old.frames.is_empty());
    write_model_bin(&old, &d).unwrap();
    assert!(!d.join("rigs.bin").exists() && !d.join("frames.bin").exists());
    let again = read_model(&d).unwrap();
    assert_eq!(again.layout, ModelLayout::Colmap38);
    assert_eq!(again.images.len(), legacy.images.len());
    for (id, im) in &legacy.images {
        let b = &again.images[id];
        assert_eq!(b.cam_from_world.translation, im.cam_from_world.translation);
        assert!((b.cam_from_world.rotation.coords - im.cam_from_world.rotation.coords).norm() < 1e-15);
    }
    // A rig model to 3.8: every image keeps its (rig-derived) pose.
    let rig = rig_model();
    let flat = rig.to_layout(ModelLayout::Colmap38);
    assert_eq!(flat.images, rig.images);
}

#[test]
fn a_similarity_moves_frames_rigs_and_images_consistently() {
    let rec = rig_model();
    let s = Sim3 {
        scale: 2.5,
        rotation: nalgebra::UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1),
        translation: nalgebra::Vector3::new(1.0, -2.0, 0.5),
    };
    let moved = rec.transformed(&s);
    for (id, im) in &rec.images {
        let m = &moved.images[id];
        let want = s.transform_point(&im.cam_from_world.center());
        assert!((m.cam_from_world.center() - want).norm() < 1e-9 * (1.0 + want.norm()), "image {id}");
    }
    // The writer checks that each image's pose is its frame's: it accepts the moved model.
    let tmp = tempfile::tempdir().unwrap();
    write_model_bin(&moved, tmp.path()).unwrap();
    let back = read_model(tmp.path()).unwrap();
    assert_eq!(back, moved);
    // An image moved on its own is refused, naming it.
    let mut broken = moved.clone();
    let id = *broken.images.keys().next().unwrap();
    broken.images.get_mut(&id).unwrap().cam_from_world.translation.x += 0.1;
    let e = msg(write_model_bin(&broken, &tmp.path().join("x")).unwrap_err());
    assert!(e.contains("images.bin") && e.contains(&format!("image id {id}")) && e.contains("differs"), "{e}");
    assert!(!tmp.path().join("x/cameras.bin").exists());
}

type Parse = fn(&[u8]) -> Result<usize, ModelError>;

#[test]
fn every_truncation_of_a_small_3_12_bin_is_an_error() {
    let tmp = tempfile::tempdir().unwrap();
    write_model_bin(&tiny_rig(), tmp.path()).unwrap();
    let files: [(&str, Parse); 3] = [
        ("rigs.bin", |b| binary::parse_rigs(b).map(|m| m.len())),
        ("frames.bin", |b| binary::parse_frames(b).map(|m| m.len())),
        ("images.bin", |b| binary::parse_images(b).map(|m| m.len())),
    ];
    for (name, parse) in files {
        let bytes = std::fs::read(tmp.path().join(name)).unwrap();
        assert!(bytes.len() > 60, "{name}: {} bytes", bytes.len());
        parse(&bytes).unwrap();
        for cut in 0..bytes.len() {
            let r = std::panic::catch_unwind(|| parse(&bytes[..cut]));
            let e = r.unwrap_or_else(|_| panic!("{name} cut at {cut} panicked"));
            let e = e.expect_err(&format!("{name} cut at {cut} must not parse"));
            assert!(msg(&e).contains(name), "{name} cut at {cut}: {e}");
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(msg(parse(&longer).unwrap_err()).contains("unexpected bytes"), "{name}");
    }
    // Through the folder reader: a cut frames.bin fails naming the file and the frame.
    let bytes = std::fs::read(tmp.path().join("frames.bin")).unwrap();
    std::fs::write(tmp.path().join("frames.bin"), &bytes[..bytes.len() - 5]).unwrap();
    let e = msg(read_model(tmp.path()).unwrap_err());
    assert!(e.contains("frames.bin") && e.contains("frame #1") && e.contains("number of data ids is 2"), "{e}");
}

#[test]
fn text_rigs_and_frames_parse_what_colmap_writes_and_reject_garbage() {
    let rigs =
        text::parse_rigs(b"# c\n1 1 CAMERA 1\n2 3 CAMERA 2 CAMERA 3 1 1 0 0 0 0.1 0.2 0.3 IMU 7 0\n3 0\n").unwrap();
    assert_eq!(rigs.len(), 3);
    assert_eq!((rigs[&2].num_sensors(), rigs[&3].num_sensors()), (3, 0));
    let frames = text::parse_frames(b"5 2 1 0 0 0 1 2 3 2 CAMERA 2 10 CAMERA 3 11\n").unwrap();
    assert_eq!(frames[&5].image_ids().collect::<Vec<_>>(), [10, 11]);
    for (bad, want) in [
        (&b"1 1 CAMERA\n"[..], "line ends before reference sensor id"),
        (b"1 2 CAMERA 1 CAMERA 2 2\n", "HAS_POSE of sensor 1 must be 0 or 1"),
        (b"1 2 CAMERA 1 LIDAR 2 0\n", "unknown sensor 1 type \"LIDAR\""),
        (b"1 1 CAMERA 1 CAMERA 2 0\n", "more fields"),
        (b"1 2 CAMERA 1 CAMERA 1 0\n", "listed twice"),
        (b"1 1 CAMERA 1\n1 1 CAMERA 2\n", "duplicate rig id 1"),
    ] {
        let e = msg(text::parse_rigs(bad).unwrap_err());
        assert!(e.contains("rigs.txt") && e.contains(want), "{e}");
    }
    for (bad, want) in [
        (&b"5 2 1 0 0 0 1 2 3 2 CAMERA 2 10\n"[..], "line ends before the data id 1's sensor type"),
        (b"5 2 1 0 0 nan 1 2 3 0\n", "QZ of rig_from_world must be a finite number"),
        (b"5 2 0 0 0 0 1 2 3 0\n", "no valid norm"),
        (b"5 2 1 0 0 0 1 2 3 1 CAMERA 2 10 CAMERA\n", "more fields"),
    ] {
        let e = msg(text::parse_frames(bad).unwrap_err());
        assert!(e.contains("frames.txt") && e.contains("line 1") && e.contains(want), "{e}");
    }
}

/// Writes `tiny_rig()` in `format` and lets `edit` change the rigs or frames file.
fn edited(format: ModelFormat, file: &str, edit: impl FnOnce(&mut Vec<u8>)) -> String {
    let tmp = tempfile::tempdir().unwrap();
    write_model(&tiny_rig(), tmp.path(), format, None).unwrap();
    let p = tmp.path().join(file);
    let mut b = std::fs::read(&p).unwrap();
    edit(&mut b);
    std::fs::write(&p, &b).unwrap();
    msg(read_model(tmp.path()).expect_err("edited model must not read"))
}

#[test]
fn dangling_references_name_the_file_and_record() {
    let rec = tiny_rig();
    let rig_id = *rec.rigs.keys().next().unwrap();
    let first_frame = rec.frames.values().next().unwrap().clone();
    // The frame's rig id (bytes 12..16, after the count and the frame id) points nowhere.
    let e = edited(ModelFormat::Binary, "frames.bin", |b| b[12..16].copy_from_slice(&999u32.to_le_bytes()));
    assert!(e.contains("frames.bin") && e.contains("rig id 999 is not in the rigs file"), "{e}");
    // The reference sensor (bytes 16..24 of rigs.bin) is a camera that does not exist.
    let e = edited(ModelFormat::Binary, "rigs.bin", |b| b[20..24].copy_from_slice(&77u32.to_le_bytes()));
    assert!(e.contains("rigs.bin") && e.contains(&format!("rig id {rig_id}")) && e.contains("CAMERA 77"), "{e}");
    // An unknown sensor type.
    let e = edited(ModelFormat::Binary, "rigs.bin", |b| b[16..20].copy_from_slice(&5i32.to_le_bytes()));
    assert!(e.contains("rigs.bin") && e.contains("byte 16") && e.contains("unknown sensor type 5"), "{e}");
    // Text: a frame lists an image that is not in images.txt, and an image left out of every frame.
    let img = first_frame.image_ids().next().unwrap();
    let e = edited(ModelFormat::Text, "frames.txt", |b| {
        let s = String::from_utf8(b.clone()).unwrap();
        *b = s.replacen(&format!(" CAMERA {rig_id} {img}"), &format!(" CAMERA {rig_id} 4242"), 1).into_bytes();
    });
    assert!(e.contains("frames.txt") && e.contains("image id 4242 is not in the images file"), "{e}");
    let e = edited(ModelFormat::Text, "frames.txt", |b| {
        let s = String::from_utf8(b.clone()).unwrap();
        let keep: Vec<&str> = s.lines().filter(|l| !l.starts_with(&format!("{} ", first_frame.id))).collect();
        *b = (keep.join("\n") + "\n").into_bytes();
    });
    assert!(e.contains("images.txt") && e.contains(&format!("image id {img}")) && e.contains("no frame"), "{e}");
    // IMU data in a frame is carried; an INVALID sensor's is not.
    assert!(rec.rigs[&rig_id].sensors.keys().any(|s| s.kind == SensorType::Imu));
}

#[test]
fn writer_refuses_images_without_a_frame_before_writing() {
    let mut rec = tiny_rig();
    let first = *rec.frames.keys().next().unwrap();
    rec.frames.remove(&first);
    let tmp = tempfile::tempdir().unwrap();
    let e = msg(write_model_txt(&rec, tmp.path()).unwrap_err());
    assert!(e.contains("cannot write") && e.contains("images.txt") && e.contains("no frame"), "{e}");
    assert!(!tmp.path().join("rigs.txt").exists() && !tmp.path().join("cameras.txt").exists());
}

#[test]
fn convert_fails_cleanly_and_writes_nothing_on_bad_input() {
    let tmp = tempfile::tempdir().unwrap();
    let (src, out) = (tmp.path().join("m"), tmp.path().join("out"));
    write_model_bin(&tiny_rig(), &src).unwrap();
    let b = std::fs::read(src.join("rigs.bin")).unwrap();
    std::fs::write(src.join("rigs.bin"), &b[..b.len() - 2]).unwrap();
    let o = common::run_bin(["convert".as_ref(), src.as_os_str(), out.as_os_str()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("rigs.bin") && err.contains("rig #0") && !err.contains("panicked"), "{err}");
    assert!(!out.exists(), "nothing written");
    let o = common::run_bin(["convert".as_ref(), tmp.path().join("none").as_os_str(), out.as_os_str()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no such folder"));
    // A sparse folder converts sub-model by sub-model, into numbered folders.
    let sparse = tmp.path().join("sparse");
    write_model_txt(&tiny_rig(), &sparse.join("0")).unwrap();
    write_model_bin(&random_reconstruction(&RandomModel { seed: 2, ..Default::default() }), &sparse.join("1")).unwrap();
    common::run_ok([
        "convert".as_ref(),
        sparse.as_os_str(),
        out.as_os_str(),
        "--write-format".as_ref(),
        "3.8".as_ref(),
    ]);
    assert!(out.join("0/images.txt").is_file() && !out.join("0/rigs.txt").exists());
    assert!(out.join("1/images.bin").is_file());
    assert_eq!(read_model(&out.join("0")).unwrap().layout, ModelLayout::Colmap38);
}
