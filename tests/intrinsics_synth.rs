//! `intrinsics` on a synthetic RADIAL_FISHEYE clip with blurred frames (real COLMAP): no window
//! holds a frame the generator blurred, and the median recovers f within 3 % and k1 within 0.05
//! of the true camera.

mod common;

use std::path::Path;

use vq3d_colmap::ego4d::intrinsics::ScanIntrinsicsFile;
use vq3d_colmap::pipeline::intrinsics::IntrinsicsReport;
use vq3d_colmap::poses::frame_index_from_name;

fn clip() -> std::path::PathBuf {
    common::cached("ego4d-fisheye-blur-320", |d| {
        let out = d.join("clip");
        common::run_ok([
            "synth".as_ref(),
            "--out".as_ref(),
            out.as_os_str(),
            "--frames".as_ref(),
            "80".as_ref(),
            "--width".as_ref(),
            "320".as_ref(),
            "--height".as_ref(),
            "240".as_ref(),
            "--camera-model".as_ref(),
            "RADIAL_FISHEYE".as_ref(),
            "--blur-fraction".as_ref(),
            "0.25".as_ref(),
            "--seed".as_ref(),
            "7".as_ref(),
            "--depth-format".as_ref(),
            "none".as_ref(),
        ]);
    })
    .join("clip")
}

fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn intrinsics_skip_blurred_frames_and_recover_the_fisheye() {
    if !common::require_colmap("intrinsics_skip_blurred_frames_and_recover_the_fisheye") {
        return;
    }
    let clip = clip();
    let meta = read_json(&clip.join("clip.json"));
    let blurred: Vec<usize> =
        meta["blurred_frames"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as usize).collect();
    assert!(blurred.len() >= 10, "the clip should have blurred frames: {blurred:?}");
    assert_eq!(meta["camera"]["model"], "RADIAL_FISHEYE");
    let truth: Vec<f64> = meta["camera"]["params"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let scan = meta["scan_uid"].as_str().unwrap().to_string();

    let ws = tempfile::tempdir().unwrap();
    let out = ws.path().join("scan_to_intrinsics.json");
    common::run_ok([
        "intrinsics".as_ref(),
        "--images".as_ref(),
        clip.join("images").as_os_str(),
        "--workspace".as_ref(),
        ws.path().as_os_str(),
        "--scan".as_ref(),
        scan.as_ref(),
        "--out".as_ref(),
        out.as_os_str(),
        "--max-windows".as_ref(),
        "6".as_ref(),
        "--min-window".as_ref(),
        "4".as_ref(),
        "--min-registered".as_ref(),
        "4".as_ref(),
        "--threads".as_ref(),
        "2".as_ref(),
        "--max-num-features".as_ref(),
        "1024".as_ref(),
    ]);
    let report: IntrinsicsReport =
        serde_json::from_value(read_json(&ws.path().join("intrinsics_report.json"))).unwrap();

    // The scorer: every blurred frame is below the threshold, i.e. not sharp.
    let score = |f: usize| report.frames.iter().find(|s| frame_index_from_name(&s.file) == Some(f)).unwrap();
    let sharp_blurred: Vec<usize> = blurred.iter().copied().filter(|&f| score(f).sharp).collect();
    println!(
        "blurred frames: {} (max variance {:.1}); sharp frames' min variance {:.1}",
        blurred.len(),
        blurred.iter().map(|&f| score(f).laplacian_variance).fold(0.0, f64::max),
        report
            .frames
            .iter()
            .filter(|s| !blurred.contains(&frame_index_from_name(&s.file).unwrap()))
            .map(|s| s.laplacian_variance)
            .fold(f64::INFINITY, f64::min),
    );
    // No window holds a blurred frame.
    let mut picked = 0;
    for w in &report.windows {
        for f in &w.frames {
            let idx = frame_index_from_name(f).unwrap();
            assert!(!blurred.contains(&idx), "window {} holds blurred frame {f}", w.index);
            picked += 1;
        }
    }
    assert!(sharp_blurred.is_empty(), "blurred frames scored sharp: {sharp_blurred:?}");
    let used: Vec<_> = report.windows.iter().filter(|w| w.used).collect();
    assert!(
        !used.is_empty(),
        "no window gave an estimate: {:?}",
        report.windows.iter().map(|w| &w.failure).collect::<Vec<_>>()
    );

    let m = report.median.unwrap();
    let f_err = (m.f - truth[0]).abs() / truth[0] * 100.0;
    let k1_err = (m.k1 - truth[3]).abs();
    for w in &report.windows {
        if let Some(i) = w.intrinsics {
            println!(
                "window {}: {} registered, f {:.3} k1 {:.5} k2 {:.5} used {} {}",
                w.index,
                w.registered,
                i.f,
                i.k1,
                i.k2,
                w.used,
                w.failure.as_deref().unwrap_or("")
            );
        }
    }
    println!(
        "{picked} frames in {} windows ({} used); median f {:.3} (true {:.3}, error {f_err:.2} %), k1 {:.5} (true {:.5}, error {k1_err:.5})",
        report.windows.len(),
        used.len(),
        m.f,
        truth[0],
        m.k1,
        truth[3]
    );
    assert!(f_err <= 3.0, "f error {f_err:.2} %");
    assert!(k1_err <= 0.05, "k1 error {k1_err}");
    // Principal point kept at the centre, as Ego4D's files have it.
    assert_eq!((m.cx, m.cy), (160.0, 120.0));

    // The output is the scan_to_intrinsics layout, directly usable.
    let raw = read_json(&out);
    assert_eq!(raw.as_object().unwrap().len(), 1);
    assert!(raw[&scan]["('320', '240')"]["f"].is_number(), "{raw}");
    let file = ScanIntrinsicsFile::read(&out).unwrap();
    assert_eq!(file.lookup(&scan, 320, 240).unwrap(), m);
}
