//! `reconstruct --engine pycolmap` with the real pycolmap 4.2.1 (installed by
//! `docker/install-deps.sh`; `VQ3D_PYCOLMAP_PYTHON`; under `VQ3D_REQUIRE_COLMAP=1` its absence
//! fails):
//! - the canonical 60-frame 320×240 clip with `fast` (and `global`): 60/60 registered,
//!   camera-centre RMSE ≤ 0.2% of the path (global: reported, see its test), a 4.x-layout model under `WS/sparse/k` read by the
//!   rest of the tool, the engine, pycolmap's version and the translated command lines in
//!   `report.json`, a rerun reusing every stage;
//! - SIGINT during the mapper kills the driver's whole process group, leaves no partial model,
//!   and the rerun resumes at the mapper and ends like the uninterrupted run;
//! - the global mapper keeps an `--intrinsics … --scan …` camera exactly;
//! - chunked mapping on the pycolmap engine (windows of 30 / 10 over `fast`'s database): one
//!   merged 4.x-layout model that pycolmap reads, as many frames as the single mapper, centre
//!   RMSE ≤ 0.5% of the path, the clip's database left as it was;
//! - a missing interpreter, and `global` on the binary (`--engine colmap`), stop before the workspace exists.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use serde_json::Value;
use vq3d_colmap::colmap::camera_models::CameraModel;
use vq3d_colmap::colmap::model::{ModelLayout, read_sparse};
use vq3d_colmap::ego4d::intrinsics::ScanIntrinsicsFile;

fn json(path: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

fn args(images: &Path, ws: &Path, py: &Path, extra: &[&str]) -> Vec<std::ffi::OsString> {
    let mut a: Vec<std::ffi::OsString> = vec![
        "reconstruct".into(),
        "--images".into(),
        images.into(),
        "--workspace".into(),
        ws.into(),
        "--engine".into(),
        "pycolmap".into(),
        "--pycolmap-python".into(),
        py.into(),
        "--no-progress".into(),
    ];
    a.extend(extra.iter().map(Into::into));
    a
}

/// A pycolmap workspace of the canonical clip with `profile`, made once per run.
fn clip60_pycolmap(py: &Path, profile: &str) -> PathBuf {
    let clip = common::clip60();
    let gt = clip.join("gt/poses.json");
    // Keyed by the driver's text too: its fingerprint is part of every stage's, so a workspace
    // cached with another driver would rerun where these tests expect reuse.
    let driver = {
        use std::hash::{Hash, Hasher};
        let mut h = std::collections::hash_map::DefaultHasher::new();
        vq3d_colmap::engine::pycolmap::DRIVER.hash(&mut h);
        h.finish()
    };
    common::cached(&format!("clip60-pycolmap-{profile}-{driver:016x}"), |dir| {
        let gt = gt.display().to_string();
        common::run_ok(args(&clip.join("images"), dir, py, &["--profile", profile, "--ground-truth", &gt]));
    })
}

/// The matched pairs of a database (rows of `matches`, one per pair the matcher tried), counted
/// by how many frames apart in name order their images are.
fn matched_offsets(db: &Path) -> std::collections::BTreeMap<usize, usize> {
    let c = rusqlite::Connection::open_with_flags(db, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY).unwrap();
    let mut names: Vec<(String, i64)> = c
        .prepare("SELECT name, image_id FROM images")
        .unwrap()
        .query_map([], |r| Ok((r.get(0)?, r.get(1)?)))
        .unwrap()
        .map(|r| r.unwrap())
        .collect();
    names.sort();
    let index: std::collections::HashMap<i64, usize> = names.iter().enumerate().map(|(i, (_, id))| (*id, i)).collect();
    let mut out = std::collections::BTreeMap::new();
    let pairs: Vec<i64> = c
        .prepare("SELECT pair_id FROM matches")
        .unwrap()
        .query_map([], |r| r.get(0))
        .unwrap()
        .map(|r| r.unwrap())
        .collect();
    for pair in pairs {
        let (a, b) = (pair / 2147483647, pair % 2147483647);
        *out.entry(index[&a].abs_diff(index[&b])).or_insert(0) += 1;
    }
    out
}

fn registered_per_model(ws: &Path) -> Vec<usize> {
    read_sparse(&ws.join("sparse")).unwrap().iter().map(|(_, r)| r.images.len()).collect()
}

/// Checks a clip60 workspace; `max_rmse_fraction`: the bound on the centre RMSE as a fraction
/// of the path length, when there is one.
fn check_clip60(ws: &Path, profile: &str, max_rmse_fraction: Option<f64>) {
    let r = json(&ws.join("report.json"));
    assert_eq!(r["status"], "ok", "{r}");
    assert_eq!(r["engine"], "pycolmap");
    assert_eq!(r["colmap_version"], "pycolmap 4.2.1");
    assert_eq!(r["num_frames"], 60);
    assert_eq!(r["model"]["registered_total"], 60, "{}", r["model"]);
    let g = &r["ground_truth"];
    let frac = g["centre_rmse_fraction_of_path"].as_f64().unwrap();
    eprintln!(
        "clip60 pycolmap {profile}: {:?} per sub-model, centre RMSE {:.4} m = {:.3}% of the path",
        registered_per_model(ws),
        g["centre_rmse"].as_f64().unwrap(),
        100.0 * frac
    );
    if let Some(max) = max_rmse_fraction {
        assert!(frac <= max, "centre RMSE {:.3}% of the path > {:.3}%", 100.0 * frac, 100.0 * max);
    }
    // The model is COLMAP 4.x's layout, read natively.
    for e in std::fs::read_dir(ws.join("sparse")).unwrap() {
        let d = e.unwrap().path();
        assert!(d.join("rigs.bin").is_file() && d.join("frames.bin").is_file(), "{}", d.display());
    }
    for (name, rec) in read_sparse(&ws.join("sparse")).unwrap() {
        assert_eq!(rec.layout, ModelLayout::Colmap312, "sub-model {name}");
    }
    // Translated command lines, with the driver beside the logs.
    let lines: Vec<&str> =
        r["stages"].as_array().unwrap().iter().map(|s| s["command_line"].as_str().unwrap()).collect();
    assert_eq!(lines.len(), 3);
    assert!(ws.join("logs/vq3d_pycolmap.py").is_file());
    for (line, stage) in lines.iter().zip(["features", "matching", "mapping"]) {
        assert!(line.contains("logs/vq3d_pycolmap.py") && line.contains(&format!("--stage {stage}")), "{line}");
        assert!(!line.contains("--Sift") && !line.contains("--Mapper."), "untranslated option in {line}");
    }
    assert!(lines[0].contains("--camera_mode single"), "{}", lines[0]);
    assert!(lines[1].contains("--pairing.overlap") && lines[1].contains("--matcher sequential"), "{}", lines[1]);
    let notes: Vec<&str> = r["option_notes"].as_array().unwrap().iter().map(|n| n.as_str().unwrap()).collect();
    if profile == "fast" {
        assert!(lines[0].contains("--extraction.sift.max_num_features 1536"), "{}", lines[0]);
        // `fast`'s quadratic overlap 5 means COLMAP 3.8's pairs: the next 4 frames and the
        // 2^k-th; COLMAP 4 alone would match the 2^k-th only (offsets 1, 2, 4, 8, 16).
        assert!(lines[1].contains("--sequential_pairs 3.8"), "{}", lines[1]);
        assert!(notes.iter().any(|n| n.contains("second, linear pass")), "{notes:?}");
        let offsets = matched_offsets(&ws.join("database.db"));
        let want: std::collections::BTreeSet<usize> = [1, 2, 3, 4, 8, 16].into();
        assert_eq!(offsets.keys().copied().collect::<std::collections::BTreeSet<_>>(), want, "{offsets:?}");
        for (d, n) in &offsets {
            assert_eq!(*n, 60 - d, "pairs {d} frames apart");
        }
        assert!(lines[2].contains("--mapping.ba_global_frames_ratio 1.4") && lines[2].contains("--mapper incremental"));
        assert!(
            notes.iter().any(|n| n.contains("`--Mapper.ba_global_images_ratio` → `--mapping.ba_global_frames_ratio`")),
            "{notes:?}"
        );
    } else {
        assert!(lines[2].contains("--mapper global"), "{}", lines[2]);
    }
    // The other commands take the model as it is.
    let out = common::run_ok(["inspect".as_ref(), ws.join("sparse").as_os_str(), "--json".as_ref()]);
    let v: Value = serde_json::from_str(&out).unwrap();
    assert!(out.contains("\"registered_images\""), "{v}");
}

#[test]
fn fast_on_clip60_registers_all_within_02_percent_and_reruns_nothing() {
    let Some(py) = common::require_pycolmap("pycolmap_fast_on_clip60") else { return };
    let ws = clip60_pycolmap(&py, "fast");
    check_clip60(&ws, "fast", Some(0.002));
    // A rerun in a copy: every stage reused.
    let tmp = tempfile::tempdir().unwrap();
    let copy = tmp.path().join("ws");
    copy_ws(&ws, &copy);
    let clip = common::clip60();
    common::run_ok(args(&clip.join("images"), &copy, &py, &["--profile", "fast"]));
    let r = json(&copy.join("report.json"));
    assert!(r["stages"].as_array().unwrap().iter().all(|s| s["reused"] == true), "{}", r["stages"]);
    // The CLI engine's fingerprints are other ones: switching engines reruns everything.
    if common::require_colmap("pycolmap_vs_colmap_fingerprints") {
        let cli = json(&common::clip60_fast().join("report.json"));
        for (a, b) in r["stages"].as_array().unwrap().iter().zip(cli["stages"].as_array().unwrap()) {
            assert_ne!(a["fingerprint"], b["fingerprint"], "{}", a["name"]);
        }
    }
}

/// The global mapper registers every frame, in 4.x's layout, through the same orchestrator. Its
/// accuracy is reported, not bounded: on this synthetic clip pycolmap 4.2.1's global mapper
/// bends the path (centre RMSE ≈ 13% of the path, mean rotation error 40–90°, the same when
/// run on the database by hand, with the focal length fixed or not), where the incremental
/// mapper is within 0.1%; docs/engines.md says when to pick it.
#[test]
fn global_on_clip60_registers_all() {
    let Some(py) = common::require_pycolmap("pycolmap_global_on_clip60") else { return };
    let ws = clip60_pycolmap(&py, "global");
    check_clip60(&ws, "global", None);
}

/// Chunked mapping through pycolmap on the canonical clip's `fast` database (features and
/// matching reused): windows of 30 frames sharing 10, each mapped by pycolmap over its own
/// copy of its frames' rows, merged natively and adjusted by pycolmap.
#[test]
fn chunked_mapping_runs_on_pycolmap_and_merges_into_one_model() {
    let Some(py) = common::require_pycolmap("chunked_mapping_runs_on_pycolmap") else { return };
    let single = clip60_pycolmap(&py, "fast");
    let single_registered = json(&single.join("report.json"))["model"]["registered_total"].as_u64().unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let ws = tmp.path().join("ws");
    copy_ws(&single, &ws);
    std::fs::remove_dir_all(ws.join("sparse")).unwrap();
    let db = ws.join("database.db");
    let camera_before = vq3d_colmap::colmap::database::read_camera(&db, 1).unwrap();
    let clip = common::clip60();
    let gt = clip.join("gt/poses.json").display().to_string();
    let extra =
        ["--profile", "fast", "--chunk-frames", "30", "--chunk-overlap", "10", "--threads", "2", "--ground-truth", &gt];
    common::run_ok(args(&clip.join("images"), &ws, &py, &extra));
    let r = json(&ws.join("report.json"));
    assert_eq!(r["status"], "ok", "{r}");
    let stages = r["stages"].as_array().unwrap();
    assert!(stages.iter().filter(|s| s["name"] != "mapper").all(|s| s["reused"] == true), "{}", r["stages"]);
    let c = r["chunked"].clone();
    let windows = c["windows"].as_array().unwrap();
    assert_eq!(windows.len(), 3, "{c}");
    for w in windows {
        assert!(w["registered"].as_u64().unwrap() > 0, "{w}");
        let dir = ws.join(format!("chunks/{:03}", w["index"].as_u64().unwrap()));
        let log = std::fs::read_to_string(dir.join("mapper.log")).unwrap();
        assert!(log.contains("vq3d-pycolmap: pycolmap 4.2.1, stage mapping"), "{log}");
        // Each window's own database is gone once it is mapped.
        assert!(!dir.join("window.db").exists() && !dir.join("window.db-wal").exists());
    }
    let ba = c["final_ba"].as_array().unwrap();
    assert_eq!(ba.len(), 1, "{c}");
    let log = std::fs::read_to_string(ba[0]["log"].as_str().unwrap()).unwrap();
    assert!(log.contains("stage bundle_adjust") && log.contains("bundle adjustment of"), "{log}");
    // The clip's database: its camera put back, and still a rollback-journal file (header
    // bytes 18-19 are 1, 1; WAL mode makes them 2, 2), not switched to WAL by a window.
    assert_eq!(vq3d_colmap::colmap::database::read_camera(&db, 1).unwrap(), camera_before);
    let header = std::fs::read(&db).unwrap();
    assert_eq!((header[18], header[19]), (1, 1), "database.db's journal mode");
    assert!(!ws.join("database.db-wal").exists());
    // One merged model in 4.x's layout, as many frames as the single mapper, within 0.5%.
    let subs = read_sparse(&ws.join("sparse")).unwrap();
    assert_eq!(subs.len(), 1, "{:?}", registered_per_model(&ws));
    let (_, m) = &subs[0];
    assert_eq!(m.layout, ModelLayout::Colmap312);
    assert!(m.images.len() as u64 + 1 >= single_registered, "{} against {single_registered}", m.images.len());
    let frac = r["ground_truth"]["centre_rmse_fraction_of_path"].as_f64().unwrap();
    eprintln!(
        "pycolmap chunked 30/10 on clip60: {} frames, centre RMSE {:.3}% of the path",
        m.images.len(),
        100.0 * frac
    );
    assert!(frac <= 0.005, "centre RMSE {:.3}% of the path", 100.0 * frac);
    // pycolmap reads it, with the same frames and points.
    let out = common::run_python(
        &py,
        "import sys, pycolmap\nr = pycolmap.Reconstruction(sys.argv[1])\nprint(r.num_reg_images(), r.num_points3D())\n",
        &[&ws.join("sparse/0")],
    );
    assert_eq!(out.trim(), format!("{} {}", m.images.len(), m.points3d.len()));

    // The cluster's steps on another copy: prepare (window 0), one window per call, merge.
    let ws2 = tmp.path().join("ws2");
    copy_ws(&single, &ws2);
    std::fs::remove_dir_all(ws2.join("sparse")).unwrap();
    let step = |extra: &[&str]| {
        let mut a = vec!["--profile", "fast", "--chunk-frames", "30", "--chunk-overlap", "10", "--threads", "1"];
        a.extend_from_slice(extra);
        common::run_ok(args(&clip.join("images"), &ws2, &py, &a))
    };
    step(&["--chunk-prepare"]);
    step(&["--only-chunk", "1"]);
    step(&["--only-chunk", "2"]);
    step(&["--chunk-merge", "--ground-truth", &gt]);
    let r2 = json(&ws2.join("report.json"));
    let subs2 = read_sparse(&ws2.join("sparse")).unwrap();
    assert_eq!(subs2.len(), 1, "{}", r2["model"]);
    assert_eq!(subs2[0].1.layout, ModelLayout::Colmap312);
    assert!(subs2[0].1.images.len() as u64 + 1 >= single_registered);
    let frac2 = r2["ground_truth"]["centre_rmse_fraction_of_path"].as_f64().unwrap();
    assert!(frac2 <= 0.005, "cluster steps: centre RMSE {:.3}% of the path", 100.0 * frac2);

    // Refused before a workspace exists: a `bundle_adjuster` option pycolmap's final
    // adjustment has no counterpart for (its iterations, tolerance and `refine_*` move onto the
    // mapper's global schedule), and chunked global mapping, each saying what to do instead.
    let ws3 = tmp.path().join("ws3");
    for (extra, want) in [
        (
            &[
                "--profile",
                "long",
                "--colmap-option",
                "bundle_adjuster:BundleAdjustment.max_linear_solver_iterations=5",
            ][..],
            "no counterpart in pycolmap's global adjustment",
        ),
        (&["--profile", "global", "--chunk-frames", "30", "--chunk-overlap", "10"][..], "incremental mapper"),
    ] {
        let out = common::run_bin(args(&clip.join("images"), &ws3, &py, extra));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{extra:?}: {err}");
        assert!(err.contains(want), "{extra:?}: {err}");
        assert!(!ws3.exists(), "{extra:?}");
    }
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

/// Live processes (not zombies, which are dead and only wait for their reaper) whose process
/// group is `pgid`, from /proc/<pid>/stat; asked again for up to 3 s while any are left, since a
/// signalled grandchild may still be on its way out when our child has been reaped.
fn processes_in_group(pgid: u32) -> Vec<u32> {
    let deadline = Instant::now() + Duration::from_secs(3);
    loop {
        let left = live_in_group(pgid);
        if left.is_empty() || Instant::now() > deadline {
            return left;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn live_in_group(pgid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else { continue };
        let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r) else { continue };
        let f: Vec<&str> = rest.split_whitespace().collect();
        if f.first() != Some(&"Z") && f.get(2).and_then(|g| g.parse::<u32>().ok()) == Some(pgid) {
            out.push(pid);
        }
    }
    out
}

#[test]
fn sigint_during_the_pycolmap_mapper_kills_it_and_the_rerun_resumes_there() {
    let Some(py) = common::require_pycolmap("sigint_during_pycolmap_mapper") else { return };
    let clip = common::clip60();
    let cached = clip60_pycolmap(&py, "fast");
    let tmp = tempfile::tempdir().unwrap();
    let ws = tmp.path().join("ws");
    copy_ws(&cached, &ws);
    // Forget the mapper so that only it runs.
    let mpath = ws.join("manifest.json");
    let mut m = json(&mpath);
    m["stages"].as_object_mut().unwrap().remove("mapper");
    std::fs::write(&mpath, serde_json::to_vec(&m).unwrap()).unwrap();
    std::fs::remove_dir_all(ws.join("sparse")).unwrap();
    std::fs::remove_file(ws.join("logs/mapper.log")).unwrap();

    let a = args(&clip.join("images"), &ws, &py, &["--profile", "fast"]);
    let mut child = Command::new(common::bin())
        .args(&a)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let log = ws.join("logs/mapper.log");
    let deadline = Instant::now() + Duration::from_secs(300);
    let pid = loop {
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        if text.matches("Registering image #").count() >= 3 {
            // `# stage mapper pid N` header.
            break text.split_whitespace().nth(4).unwrap().parse::<u32>().unwrap();
        }
        assert!(child.try_wait().unwrap().is_none(), "reconstruct ended before the mapper got going");
        assert!(Instant::now() < deadline, "mapper never started");
        std::thread::sleep(Duration::from_millis(50));
    };
    unsafe {
        libc::kill(child.id() as i32, libc::SIGINT);
    }
    let status = child.wait().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
    assert_eq!(status.code(), Some(130), "{err}");
    assert!(err.contains("mapper: interrupted"), "{err}");
    assert!(!Path::new(&format!("/proc/{pid}")).exists(), "the driver (pid {pid}) survived");
    assert_eq!(processes_in_group(pid), Vec::<u32>::new(), "processes left in the driver's group");
    assert!(!ws.join("sparse").exists(), "the interrupted mapper left a sparse/ folder");
    assert!(!ws.join(".staging").exists());
    assert_eq!(json(&ws.join("report.json"))["status"], "interrupted");

    common::run_ok(&a);
    let r = json(&ws.join("report.json"));
    let reused: Vec<bool> = r["stages"].as_array().unwrap().iter().map(|s| s["reused"].as_bool().unwrap()).collect();
    assert_eq!(reused, [true, true, false]);
    assert_eq!(r["model"]["registered_total"], json(&cached.join("report.json"))["model"]["registered_total"]);
    assert_eq!(registered_per_model(&ws), registered_per_model(&cached));
}

#[test]
fn the_global_mapper_keeps_a_scan_camera_exactly() {
    let Some(py) = common::require_pycolmap("global_mapper_fixed_camera") else { return };
    let clip = common::synth_clip(
        "ego4d-fisheye-reconstruct-40",
        &[
            "--frames",
            "40",
            "--width",
            "320",
            "--height",
            "240",
            "--camera-model",
            "RADIAL_FISHEYE",
            "--seed",
            "7",
            "--depth-format",
            "none",
        ],
    );
    let scan = json(&clip.join("clip.json"))["scan_uid"].as_str().unwrap().to_string();
    let file = clip.join("intrinsics.json");
    let want = ScanIntrinsicsFile::read(&file).unwrap().lookup(&scan, 320, 240).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let ws = tmp.path().join("ws");
    let f = file.display().to_string();
    common::run_ok(args(&clip.join("images"), &ws, &py, &["--profile", "global", "--intrinsics", &f, "--scan", &scan]));
    let r = json(&ws.join("report.json"));
    let mapper = r["stages"][2]["command_line"].as_str().unwrap();
    for o in ["refine_focal_length", "refine_principal_point", "refine_extra_params"] {
        assert!(mapper.contains(&format!("--mapping.mapper.bundle_adjustment.{o} 0")), "{o}: {mapper}");
    }
    let models = read_sparse(&ws.join("sparse")).unwrap();
    let mut registered = 0;
    for (name, rec) in &models {
        registered += rec.images.len();
        let c = rec.cameras.values().next().unwrap();
        assert_eq!((c.model, c.width, c.height), (CameraModel::RadialFisheye, 320, 240), "model {name}");
        for (got, want) in c.params.iter().zip(want.colmap_params()) {
            assert!((got - want).abs() <= 1e-9, "model {name}: camera {:?} != {:?}", c.params, want);
        }
    }
    assert!(registered >= 30, "only {registered} of 40 frames registered");
}

#[test]
fn a_missing_interpreter_and_global_without_pycolmap_stop_before_the_workspace() {
    let clip = common::clip60();
    let tmp = tempfile::tempdir().unwrap();
    let ws = tmp.path().join("ws");
    let out =
        common::run_bin(args(&clip.join("images"), &ws, Path::new("/nonexistent/python"), &["--profile", "fast"]));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("/nonexistent/python cannot be run")
            && err.contains("docker/install-deps.sh")
            && err.contains("VQ3D_PYCOLMAP_PYTHON"),
        "{err}"
    );
    assert!(!ws.exists());
    // The binary has no global mapper: named explicitly, it is refused, naming the engine that
    // has one (`auto` takes pycolmap for it).
    let out = common::run_bin([
        "reconstruct".as_ref(),
        "--engine".as_ref(),
        "colmap".as_ref(),
        "--images".as_ref(),
        clip.join("images").as_os_str(),
        "--workspace".as_ref(),
        ws.as_os_str(),
        "--profile".as_ref(),
        "global".as_ref(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("global mapper") && err.contains("--engine pycolmap"), "{err}");
    assert!(!ws.exists());
}

/// A timeout inside a pycolmap stage ends its process group (a wrapper makes every real stage,
/// not the option probe, wait first, so the timeout lands inside the first stage however fast
/// the machine is), exits 124 and commits nothing.
#[test]
fn a_timeout_in_a_pycolmap_stage_kills_it_and_commits_nothing() {
    let Some(py) = common::require_pycolmap("pycolmap_timeout") else { return };
    let clip = common::clip60();
    let tmp = tempfile::tempdir().unwrap();
    let wrapper = tmp.path().join("slow-python");
    std::fs::write(
        &wrapper,
        format!(
            "#!/bin/sh\ncase \"$*\" in *'--stage probe'*) ;; *) sleep 60 ;; esac\nexec '{}' \"$@\"\n",
            py.display()
        ),
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&wrapper, std::fs::Permissions::from_mode(0o755)).unwrap();
    let ws = tmp.path().join("ws");
    let t0 = Instant::now();
    let out = common::run_bin(args(&clip.join("images"), &ws, &wrapper, &["--profile", "fast", "--timeout", "3"]));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(124), "{err}");
    assert!(t0.elapsed() < Duration::from_secs(50), "the wrapper's sleep was not killed");
    assert!(err.contains("feature_extractor: interrupted (timeout)"), "{err}");
    let r = json(&ws.join("report.json"));
    assert_eq!((r["status"].as_str(), r["failed_stage"].as_str()), (Some("timeout"), Some("feature_extractor")));
    assert!(!ws.join("database.db").exists() && !ws.join(".staging").exists());
    let log = std::fs::read_to_string(ws.join("logs/feature_extractor.log")).unwrap();
    let pid: u32 = log.split_whitespace().nth(4).unwrap().parse().unwrap();
    assert_eq!(processes_in_group(pid), Vec::<u32>::new(), "processes left in the stage's group");
}

/// `batch` takes `engine` from a manifest's defaults: the clip's workspace is pycolmap's.
#[test]
fn a_batch_manifest_runs_its_clip_with_the_engine_it_names() {
    let Some(py) = common::require_pycolmap("pycolmap_batch_engine") else { return };
    let clip = common::batch_clip("batch-pycolmap", 5);
    let tmp = tempfile::tempdir().unwrap();
    let manifest = tmp.path().join("clips.toml");
    std::fs::write(
        &manifest,
        format!(
            "out = \"{}\"\n[defaults]\nprofile = \"fast\"\nengine = \"pycolmap\"\n[[clip]]\nid = \"a\"\nimages = \"{}\"\nstages = [\"reconstruct\"]\n",
            tmp.path().join("runs").display(),
            clip.join("images").display()
        ),
    )
    .unwrap();
    let out = Command::new(common::bin())
        .args(["batch".as_ref(), manifest.as_os_str(), "--jobs".as_ref(), "1".as_ref()])
        .env("VQ3D_PYCOLMAP_PYTHON", &py)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r = json(&tmp.path().join("runs/a/report.json"));
    assert_eq!((r["status"].as_str(), r["engine"].as_str()), (Some("ok"), Some("pycolmap")), "{r}");
    assert_eq!(r["colmap_version"], "pycolmap 4.2.1");
    assert!(r["model"]["registered_total"].as_u64().unwrap() >= 20, "{}", r["model"]);
}
