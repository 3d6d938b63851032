//! `vq3d-colmap reconstruct` against the real COLMAP: accuracy on a synthetic clip, the
//! Matterport renders, option validation, resume, SIGINT and timeout.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use serde_json::Value;
use vq3d_colmap::colmap::model::read_sparse;
use vq3d_colmap::geometry::umeyama;
use vq3d_colmap::poses::{PoseTable, frame_index_from_name};

fn report(ws: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(ws.join("report.json")).expect("report.json")).expect("report JSON")
}

fn registered_per_model(ws: &Path) -> Vec<usize> {
    read_sparse(&ws.join("sparse")).unwrap().iter().map(|(_, r)| r.images.len()).collect()
}

/// Copies a workspace's files (not its images) so that a test can rerun in it.
fn copy_ws(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        if e.path().is_dir() {
            copy_ws(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), dst).unwrap();
        }
    }
}

/// Processes whose process group is `pgid` (from /proc/<pid>/stat).
fn processes_in_group(pgid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else { continue };
        // pid (comm) state ppid pgrp …; comm may hold spaces, so split after the last ')'.
        let Some((_, rest)) = stat.rsplit_once(')') else { continue };
        let fields: Vec<&str> = rest.split_whitespace().collect();
        if fields.get(2).and_then(|g| g.parse::<u32>().ok()) == Some(pgid) {
            out.push(pid);
        }
    }
    out
}

/// A `colmap` wrapper that logs every invocation's arguments to `calls` and runs the real one.
fn colmap_wrapper(dir: &Path) -> (PathBuf, PathBuf) {
    let real =
        String::from_utf8(Command::new("sh").args(["-c", "command -v colmap"]).output().unwrap().stdout).unwrap();
    let calls = dir.join("colmap-calls.txt");
    let script = dir.join("colmap");
    std::fs::write(
        &script,
        format!("#!/bin/sh\necho \"$*\" >> '{}'\nexec '{}' \"$@\"\n", calls.display(), real.trim()),
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
    (script, calls)
}

#[test]
fn fast_profile_on_clip60_registers_95_percent_within_1_percent_of_path() {
    if !common::require_colmap("fast_profile_on_clip60") {
        return;
    }
    let clip = common::clip60();
    let ws = common::clip60_fast();
    let r = report(&ws);
    assert_eq!(r["status"], "ok");
    let n = r["num_frames"].as_u64().unwrap();
    assert_eq!(n, 60);
    let frac = r["model"]["fraction_posed"].as_f64().unwrap();
    let gt = PoseTable::read_json(&clip.join("gt/poses.json")).unwrap();
    let clip_json: Value = serde_json::from_slice(&std::fs::read(clip.join("clip.json")).unwrap()).unwrap();
    let path_len = clip_json["path_length_m"].as_f64().unwrap();

    // Each sub-model has its own gauge: align each to the ground truth by a similarity.
    let mut sq = 0.0;
    let mut count = 0usize;
    for (name, rec) in read_sparse(&ws.join("sparse")).unwrap() {
        let (mut src, mut dst) = (Vec::new(), Vec::new());
        for im in rec.images.values() {
            let f = frame_index_from_name(&im.name).unwrap();
            src.push(im.cam_from_world.center());
            dst.push(gt.pose(f, false).unwrap().center());
        }
        let sim = umeyama(&src, &dst, true).unwrap_or_else(|| panic!("sub-model {name}: degenerate"));
        for (s, d) in src.iter().zip(&dst) {
            sq += (sim.transform_point(s) - d).norm_squared();
            count += 1;
        }
    }
    let rmse = (sq / count as f64).sqrt();
    eprintln!(
        "clip60 fast: {:.1}% registered ({:?} per sub-model), centre RMSE {:.4} m = {:.3}% of the {:.2} m path",
        100.0 * frac,
        registered_per_model(&ws),
        rmse,
        100.0 * rmse / path_len,
        path_len
    );
    assert!(frac >= 0.95, "registered fraction {frac}");
    assert!(rmse <= 0.01 * path_len, "RMSE {rmse} m > 1% of {path_len} m");
    // The report's statistics agree with the model and the database.
    assert!(r["database"]["keypoints"].as_u64().unwrap() > 60 * 100);
    assert!(r["database"]["verified_pairs"].as_u64().unwrap() >= 59);
    let stages: Vec<&str> = r["stages"].as_array().unwrap().iter().map(|s| s["name"].as_str().unwrap()).collect();
    assert_eq!(stages, ["feature_extractor", "matcher", "mapper"]);
    for s in r["stages"].as_array().unwrap() {
        assert!(Path::new(s["log"].as_str().unwrap()).is_file(), "log of {}", s["name"]);
        assert!(s["command_line"].as_str().unwrap().contains("use_gpu 0") || s["name"] == "mapper");
    }
}

#[test]
fn matterport_renders_register_at_least_30_in_one_model() {
    if !common::require_colmap("matterport_renders") {
        return;
    }
    let Some(fx) = common::fixtures("matterport_renders") else { return };
    let ws = common::matterport_exhaustive(&fx);
    let per = registered_per_model(&ws);
    let r = report(&ws);
    eprintln!(
        "matterport exhaustive: {per:?} registered of 35; stages {:?}",
        r["stages"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| (s["name"].as_str().unwrap(), s["wall_s"].as_f64().unwrap()))
            .collect::<Vec<_>>()
    );
    assert!(per.iter().copied().max().unwrap_or(0) >= 30, "{per:?}");
    assert!(r["stages"][1]["command_line"].as_str().unwrap().contains("exhaustive_matcher"));
}

#[test]
fn second_run_reuses_every_stage_and_runs_no_colmap_stage() {
    if !common::require_colmap("second_run_reuses") {
        return;
    }
    let clip = common::clip60();
    let cached = common::clip60_fast();
    let tmp = tempfile::tempdir().unwrap();
    let ws = tmp.path().join("ws");
    copy_ws(&cached, &ws);
    let (wrapper, calls) = colmap_wrapper(tmp.path());
    let mut args: Vec<std::ffi::OsString> = vec![
        "reconstruct".into(),
        "--engine".into(),
        "colmap".into(),
        "--images".into(),
        clip.join("images").into(),
        "--workspace".into(),
        ws.clone().into(),
        "--colmap".into(),
        wrapper.into(),
    ];
    args.extend(common::CLIP60_FAST_ARGS.iter().map(Into::into));
    common::run_ok(&args);
    let r = report(&ws);
    let stages = r["stages"].as_array().unwrap();
    assert_eq!(stages.len(), 3);
    assert!(stages.iter().all(|s| s["reused"] == true), "{stages:?}");
    assert_eq!(r["children_wall_s"].as_f64().unwrap(), 0.0);
    let calls = std::fs::read_to_string(&calls).unwrap();
    assert!(calls.lines().all(|l| l.trim_end().ends_with("-h")), "COLMAP ran more than `-h`:\n{calls}");
    assert_eq!(r["model"], report(&cached)["model"]);
    // The database statistics (read through colmap::database) against plain SQL.
    let db = rusqlite::Connection::open(ws.join("database.db")).unwrap();
    let count = |sql: &str| db.query_row(sql, [], |row| row.get::<_, Option<i64>>(0)).unwrap().unwrap_or(0);
    let d = &r["database"];
    assert_eq!(d["images"], count("SELECT COUNT(*) FROM images"));
    assert_eq!(d["cameras"], count("SELECT COUNT(*) FROM cameras"));
    assert_eq!(d["keypoints"], count("SELECT SUM(rows) FROM keypoints"));
    assert_eq!(d["min_keypoints_per_image"], count("SELECT MIN(rows) FROM keypoints"));
    assert_eq!(d["matched_pairs"], count("SELECT COUNT(*) FROM matches WHERE rows > 0"));
    assert_eq!(d["verified_pairs"], count("SELECT COUNT(*) FROM two_view_geometries WHERE rows > 0"));
    assert_eq!(d["verified_matches"], count("SELECT SUM(rows) FROM two_view_geometries"));
    assert_eq!(d["images_without_verified_pair"], 0);

    // A changed mapper option reruns the mapper only.
    args.extend(["--colmap-option".into(), "mapper:Mapper.min_num_matches=16".into()]);
    common::run_ok(&args);
    let r = report(&ws);
    let reused: Vec<bool> = r["stages"].as_array().unwrap().iter().map(|s| s["reused"].as_bool().unwrap()).collect();
    assert_eq!(reused, [true, true, false]);
}

#[test]
fn sigint_during_mapper_kills_colmap_and_rerun_matches_uninterrupted() {
    if !common::require_colmap("sigint_during_mapper") {
        return;
    }
    let clip = common::clip60();
    let cached = common::clip60_fast();
    let tmp = tempfile::tempdir().unwrap();
    let ws = tmp.path().join("ws");
    copy_ws(&cached, &ws);
    // Forget the mapper so that only it runs.
    let mpath = ws.join("manifest.json");
    let mut m: Value = serde_json::from_slice(&std::fs::read(&mpath).unwrap()).unwrap();
    m["stages"].as_object_mut().unwrap().remove("mapper");
    std::fs::write(&mpath, serde_json::to_vec(&m).unwrap()).unwrap();
    std::fs::remove_dir_all(ws.join("sparse")).unwrap();
    std::fs::remove_file(ws.join("logs/mapper.log")).unwrap();

    let mut args: Vec<std::ffi::OsString> = vec![
        "reconstruct".into(),
        "--engine".into(),
        "colmap".into(),
        "--images".into(),
        clip.join("images").into(),
        "--workspace".into(),
        ws.clone().into(),
    ];
    args.extend(common::CLIP60_FAST_ARGS.iter().map(Into::into));
    let mut child = Command::new(common::bin())
        .args(&args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the mapper has registered a few images.
    let log = ws.join("logs/mapper.log");
    let deadline = Instant::now() + Duration::from_secs(300);
    let colmap_pid = loop {
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        if text.matches("Registering image #").count() >= 3 {
            let pid: u32 = text.split_whitespace().nth(4).unwrap().parse().unwrap();
            break pid;
        }
        assert!(child.try_wait().unwrap().is_none(), "reconstruct ended before the mapper got going");
        assert!(Instant::now() < deadline, "mapper never started");
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(Path::new(&format!("/proc/{colmap_pid}")).exists());
    unsafe {
        libc::kill(child.id() as i32, libc::SIGINT);
    }
    let status = child.wait().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
    assert!(!status.success(), "exit status {status}");
    assert_eq!(status.code(), Some(130), "{err}");
    assert!(err.contains("mapper: interrupted"), "{err}");
    assert!(!Path::new(&format!("/proc/{colmap_pid}")).exists(), "the mapper (pid {colmap_pid}) survived");
    assert_eq!(processes_in_group(colmap_pid), Vec::<u32>::new(), "processes left in COLMAP's group");
    assert!(!ws.join("sparse").exists(), "the interrupted mapper left a sparse/ folder");
    assert!(!ws.join(".staging").exists());
    assert_eq!(report(&ws)["status"], "interrupted");

    // The rerun resumes at the mapper and ends where an uninterrupted run does.
    common::run_ok(&args);
    let r = report(&ws);
    let reused: Vec<bool> = r["stages"].as_array().unwrap().iter().map(|s| s["reused"].as_bool().unwrap()).collect();
    assert_eq!(reused, [true, true, false]);
    assert_eq!(r["model"]["registered_total"], report(&cached)["model"]["registered_total"]);
    assert_eq!(registered_per_model(&ws), registered_per_model(&cached));
}

/// Like `colmap_wrapper`, but every real stage (not the `-h` option checks) waits `delay_s`
/// before it runs the real COLMAP, so a timeout lands inside the first stage however fast
/// the machine is (with a bare 4 s timeout an idle machine finished feature extraction first).
fn slow_colmap_wrapper(dir: &Path, delay_s: u32) -> PathBuf {
    let real =
        String::from_utf8(Command::new("sh").args(["-c", "command -v colmap"]).output().unwrap().stdout).unwrap();
    let script = dir.join("slow-colmap");
    std::fs::write(
        &script,
        format!(
            "#!/bin/sh\ncase \"$*\" in *-h|*--help) ;; *) sleep {delay_s} ;; esac\nexec '{}' \"$@\"\n",
            real.trim()
        ),
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
    script
}

#[test]
fn video_frames_then_timeout_kills_the_stage_and_leaves_no_database() {
    if !common::require_colmap("video_timeout") {
        return;
    }
    let clip = common::clip60();
    let tmp = tempfile::tempdir().unwrap();
    let video = tmp.path().join("clip.mp4");
    let st = Command::new("ffmpeg")
        .args(["-nostdin", "-loglevel", "error", "-framerate", "5", "-i"])
        .arg(clip.join("images/frame_%06d.jpg"))
        .args(["-c:v", "mjpeg", "-q:v", "2"])
        .arg(&video)
        .status()
        .unwrap();
    assert!(st.success());
    let ws = tmp.path().join("ws");
    let slow = slow_colmap_wrapper(tmp.path(), 301);
    let out = common::run_bin([
        "reconstruct".as_ref(),
        "--engine".as_ref(),
        "colmap".as_ref(),
        "--colmap".as_ref(),
        slow.as_os_str(),
        "--video".as_ref(),
        video.as_os_str(),
        "--stride".as_ref(),
        "3".as_ref(),
        "--workspace".as_ref(),
        ws.as_os_str(),
        "--profile".as_ref(),
        "fast".as_ref(),
        "--timeout".as_ref(),
        "20".as_ref(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(124), "{err}");
    // The stage's whole process group is gone (the wrapper's shell and its `sleep 301`).
    let left = Command::new("pgrep").args(["-f", "sleep 301"]).output().unwrap();
    assert!(left.stdout.is_empty(), "left running: {}", String::from_utf8_lossy(&left.stdout));
    let frames: Value = serde_json::from_slice(&std::fs::read(ws.join("frames.json")).unwrap()).unwrap();
    let clip_frames: Vec<u64> =
        frames["frames"].as_array().unwrap().iter().map(|f| f["clip_frame"].as_u64().unwrap()).collect();
    assert_eq!(clip_frames, (0..60).step_by(3).collect::<Vec<u64>>());
    for f in frames["frames"].as_array().unwrap() {
        assert!(ws.join("images").join(f["file"].as_str().unwrap()).is_file());
    }
    let r = report(&ws);
    assert_eq!(r["status"], "timeout");
    assert!(!ws.join("database.db").exists() && !ws.join(".staging").exists() && !ws.join("sparse").exists());
    // The frames are kept: the next run starts at the stage that was interrupted.
    let m: Value = serde_json::from_slice(&std::fs::read(ws.join("manifest.json")).unwrap()).unwrap();
    assert!(m["stages"].get("frames").is_some() && m["stages"].get("feature_extractor").is_none());
}
