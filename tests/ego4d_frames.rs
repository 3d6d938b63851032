//! Frame extraction with Ego4D's numbering from generated videos whose every frame carries its
//! own index as a 12-bit block code: a 5 fps clip video (every decoded frame is a clip frame)
//! and a 30 fps canonical video cut with clip metadata (clip frame i = video frame
//! `video_start_frame + 6·i`). H.264 with B-frames, so decode order ≠ presentation order.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use vq3d_colmap::pipeline::frames::{FrameMap, SourceKind};

const W: u32 = 160;
const H: u32 = 120;

/// A frame whose 4×3 grid of 40×40 blocks spells `code` in binary (bright = 1).
fn code_image(code: u32) -> image::RgbImage {
    image::RgbImage::from_fn(W, H, |x, y| {
        let bit = (y / 40) * 4 + x / 40;
        let on = (code >> bit) & 1 == 1;
        let v = if on { 230 } else { 25 };
        image::Rgb([v, v, v])
    })
}

fn read_code(path: &Path) -> u32 {
    let img = image::open(path).unwrap().to_luma8();
    let mut code = 0;
    for bit in 0..12 {
        let (bx, by) = (bit % 4, bit / 4);
        if img.get_pixel(bx * 40 + 20, by * 40 + 20)[0] > 128 {
            code |= 1 << bit;
        }
    }
    code
}

/// Encodes frames with codes `codes` at `fps` into an H.264 mp4.
fn make_video(dir: &Path, name: &str, fps: u32, codes: impl Iterator<Item = u32>) -> PathBuf {
    let src = dir.join(format!("{name}_src"));
    std::fs::create_dir_all(&src).unwrap();
    for (i, c) in codes.enumerate() {
        code_image(c).save(src.join(format!("{i:06}.png"))).unwrap();
    }
    let out = dir.join(format!("{name}.mp4"));
    let st = Command::new("ffmpeg")
        .args(["-nostdin", "-hide_banner", "-loglevel", "error", "-y", "-framerate", &fps.to_string(), "-i"])
        .arg(src.join("%06d.png"))
        .args(["-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", "12", "-g", "12", "-bf", "3"])
        .arg(&out)
        .status()
        .expect("ffmpeg is needed for this test");
    assert!(st.success());
    out
}

fn write_meta(dir: &Path, uid: &str, vsf: u64, vef: u64) -> PathBuf {
    let p = dir.join("vq_meta.json");
    let secs = |f: u64| f as f64 / 30.0;
    let meta = serde_json::json!({"videos": [{"video_uid": "canon", "split": "val", "clips": [{
        "clip_uid": uid, "video_start_sec": secs(vsf), "video_end_sec": secs(vef),
        "video_start_frame": vsf, "video_end_frame": vef, "clip_start_sec": 0, "clip_end_sec": secs(vef - vsf),
        "clip_start_frame": 0, "clip_end_frame": vef - vsf, "clip_fps": 5.0, "annotations": []}]}]});
    std::fs::write(&p, serde_json::to_string(&meta).unwrap()).unwrap();
    p
}

fn check_files(out: &Path, expect: &[(u64, Option<u64>, u32)]) -> FrameMap {
    let map = FrameMap::read(&out.join("frames.json")).unwrap();
    let images = out.join("images");
    let mut names: Vec<String> =
        std::fs::read_dir(&images).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    let want: Vec<String> = expect.iter().map(|(c, _, _)| format!("color_{c:07}.jpg")).collect();
    assert_eq!(names, want, "file names");
    assert_eq!(map.frames.len(), expect.len());
    for (e, (clip, video, code)) in map.frames.iter().zip(expect) {
        assert_eq!((e.clip_frame, e.video_frame), (*clip, *video), "{}", e.file);
        assert_eq!(e.file, format!("color_{clip:07}.jpg"));
        assert_eq!(read_code(&images.join(&e.file)), *code, "content of {}", e.file);
    }
    map
}

#[test]
fn clip_video_every_decoded_frame_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let video = make_video(dir.path(), "clip", 5, (0..25).map(|i| 1000 + i));
    let out = dir.path().join("out");
    common::run_ok(["frames".as_ref(), "--video".as_ref(), video.as_os_str(), "--out".as_ref(), out.as_os_str()]);
    let expect: Vec<_> = (0..25u64).map(|i| (i, None, 1000 + i as u32)).collect();
    let map = check_files(&out, &expect);
    assert_eq!(map.kind, SourceKind::Clip);
    assert_eq!((map.width, map.height), (Some(W), Some(H)));
}

#[test]
fn clip_video_with_metadata_gets_video_frames() {
    let dir = tempfile::tempdir().unwrap();
    let video = make_video(dir.path(), "clip", 5, 0..16);
    let meta = write_meta(dir.path(), "clip-a", 300, 390); // 16 clip frames
    let out = dir.path().join("out");
    common::run_ok([
        "frames".as_ref(),
        "--video".as_ref(),
        video.as_os_str(),
        "--clip-uid".as_ref(),
        "clip-a".as_ref(),
        "--vq-metadata".as_ref(),
        meta.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    let expect: Vec<_> = (0..16u64).map(|i| (i, Some(300 + 6 * i), i as u32)).collect();
    assert_eq!(check_files(&out, &expect).kind, SourceKind::Clip);
}

#[test]
fn canonical_video_with_metadata() {
    let dir = tempfile::tempdir().unwrap();
    // Canonical 30 fps video: frame n shows code n.
    let video = make_video(dir.path(), "canon", 30, 0..200);
    let meta = write_meta(dir.path(), "clip-b", 37, 157);
    let out = dir.path().join("out");
    let args = |extra: &[&str], out: &Path| {
        let mut a: Vec<std::ffi::OsString> = vec!["frames".into(), "--video".into(), video.clone().into()];
        a.extend(["--clip-uid".into(), "clip-b".into(), "--vq-metadata".into(), meta.clone().into()]);
        a.extend(["--out".into(), out.into()]);
        a.extend(extra.iter().map(|s| s.into()));
        a
    };
    common::run_ok(args(&[], &out));
    // 37, 43, …, 157: 21 clip frames.
    let expect: Vec<_> = (0..21u64).map(|i| (i, Some(37 + 6 * i), (37 + 6 * i) as u32)).collect();
    let map = check_files(&out, &expect);
    assert_eq!((map.kind, map.missing_at_end), (SourceKind::Canonical, 0));

    // Every second clip frame; names keep the clip frame number.
    let out2 = dir.path().join("out2");
    common::run_ok(args(&["--stride", "2"], &out2));
    let expect: Vec<_> = (0..21u64).step_by(2).map(|i| (i, Some(37 + 6 * i), (37 + 6 * i) as u32)).collect();
    check_files(&out2, &expect);

    // A clip running past the end of the video: frames up to the last one, the rest counted.
    let meta_late = write_meta(dir.path(), "clip-c", 150, 240);
    let out3 = dir.path().join("out3");
    let mut a = args(&[], &out3);
    a[4] = "clip-c".into();
    a[6] = meta_late.into();
    common::run_ok(a);
    let expect: Vec<_> = (0..9u64).map(|i| (i, Some(150 + 6 * i), (150 + 6 * i) as u32)).collect();
    assert_eq!(check_files(&out3, &expect).missing_at_end, 16 - 9);
}

#[test]
fn bad_inputs_fail_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let video = make_video(dir.path(), "odd", 12, 0..6);
    let meta = write_meta(dir.path(), "clip-d", 0, 60);
    let out = dir.path().join("out");
    let run = |uid: &str| {
        common::run_bin([
            "frames".as_ref(),
            "--video".as_ref(),
            video.as_os_str(),
            "--clip-uid".as_ref(),
            uid.as_ref(),
            "--vq-metadata".as_ref(),
            meta.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
        ])
    };
    let o = run("clip-x");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("clip-x") && err.contains("vq_meta.json"), "{err}");
    // 12 fps is neither the clip's 5 nor the canonical 30.
    let o = run("clip-d");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("--kind"), "{err}");
    assert!(!out.join("images").exists() && !out.join("frames.json").exists());
    let o = common::run_bin([
        "frames".as_ref(),
        "--video".as_ref(),
        dir.path().join("missing.mp4").as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("missing.mp4"), "{err}");
    // Leftover staging folders are removed.
    let left: Vec<_> = std::fs::read_dir(&out).map(|d| d.count()).into_iter().collect();
    assert!(left.iter().all(|n| *n == 0), "{left:?}");
}
