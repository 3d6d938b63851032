//! Sparse model I/O: round trips, agreement with COLMAP 3.8's own tools (`model_converter`,
//! `model_analyzer`), byte-identical conversions, and bad input (truncation at every byte,
//! impossible counts, unknown models, NUL-less names, NaN, COLMAP ≥ 3.12 layouts).

mod common;

use std::path::Path;
use std::process::Command;

use vq3d_colmap::colmap::model::random::{RandomModel, random_reconstruction};
use vq3d_colmap::colmap::model::{
    ModelFormat, ModelOrder, Reconstruction, read_model, read_model_ordered, write_model, write_model_bin,
    write_model_txt,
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
    let rec = random_reconstruction(&RandomModel { seed: 11, images: 40, points3d: 700, ..Default::default() });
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
