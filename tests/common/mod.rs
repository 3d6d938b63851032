//! Shared helpers for the integration tests: finding COLMAP and the shared fixtures (skipping,
//! or failing when `VQ3D_REQUIRE_COLMAP=1` / `VQ3D_REQUIRE_FIXTURES=1`), running the real
//! binary, and a per-run cache so that several tests can share one generated clip or one
//! COLMAP reconstruction instead of each paying for its own.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The `vq3d-colmap` binary built for these tests.
pub fn bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_vq3d-colmap"))
}

/// Runs the binary with `args`; returns its output (whatever the exit status).
pub fn run_bin<I, S>(args: I) -> Output
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    Command::new(bin()).args(args).output().expect("failed to start vq3d-colmap")
}

/// Runs the binary and panics with its stderr unless it succeeds; returns stdout.
pub fn run_ok<I, S>(args: I) -> String
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    let args: Vec<std::ffi::OsString> = args.into_iter().map(|a| a.as_ref().to_owned()).collect();
    let out = run_bin(&args);
    assert!(
        out.status.success(),
        "vq3d-colmap {:?} failed ({}):\n{}\n{}",
        args,
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn required(var: &str) -> bool {
    std::env::var(var).is_ok_and(|v| v == "1")
}

/// True when `colmap` is on PATH. When it is not: panics under `VQ3D_REQUIRE_COLMAP=1`,
/// otherwise prints a notice and returns false so the caller can skip.
pub fn require_colmap(test: &str) -> bool {
    let ok = Command::new("colmap").arg("-h").output().is_ok_and(|o| !o.stdout.is_empty());
    if !ok {
        assert!(!required("VQ3D_REQUIRE_COLMAP"), "{test}: colmap is required (VQ3D_REQUIRE_COLMAP=1) but not found");
        eprintln!("SKIP {test}: colmap not found on PATH");
    }
    ok
}

/// The shared fixtures folder (`../shared/fixtures`, or `VQ3D_FIXTURES`). When absent: panics
/// under `VQ3D_REQUIRE_FIXTURES=1`, otherwise prints a notice and returns None.
pub fn fixtures(test: &str) -> Option<PathBuf> {
    let dir = std::env::var_os("VQ3D_FIXTURES")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/fixtures"));
    if dir.join("README.md").exists() {
        return Some(dir);
    }
    assert!(
        !required("VQ3D_REQUIRE_FIXTURES"),
        "{test}: fixtures are required (VQ3D_REQUIRE_FIXTURES=1) but {} is missing",
        dir.display()
    );
    eprintln!("SKIP {test}: fixtures not found at {}", dir.display());
    None
}

/// A folder for this run's shared, expensive artefacts (under `target/`, so never committed).
pub fn cache_dir() -> PathBuf {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/test-cache");
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Produces `cache_dir()/key` once (until `target/` is cleaned): `make` runs under an
/// exclusive file lock and its result is kept only when it returns normally.
pub fn cached(key: &str, make: impl FnOnce(&Path)) -> PathBuf {
    let dir = cache_dir().join(key);
    let lock = std::fs::File::create(cache_dir().join(format!("{key}.lock"))).unwrap();
    lock.lock().unwrap();
    let done = cache_dir().join(format!("{key}.done"));
    if !done.exists() {
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        make(&dir);
        std::fs::write(&done, b"").unwrap();
    }
    drop(lock);
    dir
}

/// A synthetic clip made once per run by `vq3d-colmap synth --out <cache>/<key> <args…>` and
/// shared by every test that asks for the same key. Canonical keys: `"clip60"` =
/// `--frames 60 --width 320 --height 240 --seed 1`; `"breaks2"` = a 320×240 clip with
/// `--breaks 2` that COLMAP splits into sub-models (see tests/synth_colmap.rs).
pub fn synth_clip(key: &str, args: &[&str]) -> PathBuf {
    cached(key, |dir| {
        let mut all: Vec<std::ffi::OsString> = vec!["synth".into(), "--out".into(), dir.as_os_str().to_owned()];
        all.extend(args.iter().map(std::ffi::OsString::from));
        run_ok(all);
    })
}

/// The canonical 60-frame 320×240 clip without breaks.
pub fn clip60() -> PathBuf {
    synth_clip("clip60", CLIP60_ARGS)
}

pub const CLIP60_ARGS: &[&str] = &["--frames", "60", "--width", "320", "--height", "240", "--seed", "1"];

/// The canonical clip with two breaks.
pub fn breaks2() -> PathBuf {
    synth_clip("breaks2", BREAKS2_ARGS)
}

pub const BREAKS2_ARGS: &[&str] =
    &["--frames", "120", "--width", "320", "--height", "240", "--seed", "2", "--breaks", "2"];

/// The 100-frame `--preset hard` clip (seed 5) and its COLMAP 3.8 `egoloc` workspace: 2
/// sub-models, the second sharing 3 frames with the baseline (tests/synth_hard.rs,
/// tests/register_gaps.rs, tests/register_anchor.rs).
pub fn hard100() -> (PathBuf, PathBuf) {
    let clip = synth_clip(
        "hard100",
        &["--frames", "100", "--width", "320", "--height", "240", "--seed", "5", "--preset", "hard"],
    );
    let ws = reconstructed("hard100-egoloc", &clip.join("images"), &["--profile", "egoloc"]);
    (clip, ws)
}

/// A COLMAP workspace made once per run by `vq3d-colmap reconstruct --images <images_dir>
/// --workspace <cache>/<key> <extra_args…>` and shared by every test that asks for the same
/// key. Canonical keys: `"clip60-fast"` = [`clip60`]'s images with [`CLIP60_FAST_ARGS`];
/// `"matterport-exhaustive"` = the Matterport fixture's images with [`MATTERPORT_ARGS`]
/// (see [`clip60_fast`] and [`matterport_exhaustive`]).
pub fn reconstructed(key: &str, images_dir: &Path, extra_args: &[&str]) -> PathBuf {
    cached(key, |dir| {
        let mut all: Vec<std::ffi::OsString> = vec![
            "reconstruct".into(),
            "--engine".into(),
            "colmap".into(),
            "--images".into(),
            images_dir.as_os_str().to_owned(),
            "--workspace".into(),
            dir.as_os_str().to_owned(),
            "--no-progress".into(),
        ];
        all.extend(extra_args.iter().map(std::ffi::OsString::from));
        run_ok(all);
    })
}

/// With exact matching: the same database on every run. COLMAP 3.8's own CPU matcher differs
/// from run to run, and one CI run (commit 2a478b4) drew a database on which the mapper bent this
/// clip to 3.2% of the path (197 mm, the same twice when mapped again), where the exact
/// matcher's database gives 11 mm (0.19%).
pub const CLIP60_FAST_ARGS: &[&str] = &["--profile", "fast", "--exact-matching"];

/// The `fast` reconstruction of the canonical 60-frame clip (workspace with `sparse/`,
/// `database.db`, `frames.json`, `report.json`).
pub fn clip60_fast() -> PathBuf {
    let clip = clip60();
    reconstructed("clip60-fast", &clip.join("images"), CLIP60_FAST_ARGS)
}

/// The Matterport fixture's settings as measured by hand in the fixture README (exhaustive
/// matcher, one SIMPLE_RADIAL camera, 1024 px), with SIFT capped at 4096 features per image
/// (≈ 6,200 keypoints with the second orientations, against ≈ 8,500 by default) so that
/// exhaustive matching fits the CI budget on two cores. With that cap the default mapper
/// registers 29 of 35 (the README's full-feature run: 30); the mapper's absolute-pose
/// thresholds are relaxed (inlier ratio 0.25 → 0.1, inliers 30 → 15) so that images with
/// hundreds of 2D–3D matches but few PnP inliers still register (32 of 35 here).
pub const MATTERPORT_ARGS: &[&str] = &[
    "--profile",
    "exhaustive",
    "--camera-model",
    "SIMPLE_RADIAL",
    "--max-image-size",
    "1024",
    "--colmap-option",
    "feature_extractor:SiftExtraction.max_num_features=4096",
    "--colmap-option",
    "mapper:Mapper.abs_pose_min_inlier_ratio=0.1",
    "--colmap-option",
    "mapper:Mapper.abs_pose_min_num_inliers=15",
];

/// The exhaustive reconstruction of the 35 Matterport renders (`fixtures` = [`fixtures`]'s dir).
pub fn matterport_exhaustive(fixtures: &Path) -> PathBuf {
    reconstructed("matterport-exhaustive", &fixtures.join("matterport/unict_3dscan_001/images"), MATTERPORT_ARGS)
}

/// A tiny synthetic clip for the batch, Slurm and benchmark runs (24 frames at 320×240, so
/// that COLMAP's `fast` profile takes seconds), made once per key.
pub fn batch_clip(key: &str, seed: u64) -> PathBuf {
    let seed = seed.to_string();
    synth_clip(key, &["--frames", "24", "--width", "320", "--height", "240", "--seed", &seed, "--queries", "2"])
}

/// The Python interpreter of the pycolmap environment `docker/install-deps.sh` makes
/// (`VQ3D_PYCOLMAP_PYTHON`, default `/opt/vq3d-colmap/pycolmap-venv/bin/python`), when it can
/// import pycolmap. When it cannot: panics under `VQ3D_REQUIRE_COLMAP=1`, otherwise prints a
/// notice and returns None so the caller can skip.
pub fn require_pycolmap(test: &str) -> Option<PathBuf> {
    let py = std::env::var_os("VQ3D_PYCOLMAP_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/opt/vq3d-colmap/pycolmap-venv/bin/python"));
    let ok = Command::new(&py)
        .args(["-c", "import pycolmap; print(pycolmap.__version__)"])
        .output()
        .is_ok_and(|o| o.status.success() && !o.stdout.is_empty());
    if !ok {
        assert!(
            !required("VQ3D_REQUIRE_COLMAP"),
            "{test}: pycolmap is required (VQ3D_REQUIRE_COLMAP=1) but {} cannot import it \
             (run docker/install-deps.sh, or set VQ3D_PYCOLMAP_PYTHON)",
            py.display()
        );
        eprintln!("SKIP {test}: pycolmap not importable by {}", py.display());
        return None;
    }
    Some(py)
}

/// Runs `script` with the pycolmap interpreter `py` and `args`; panics with its stderr unless
/// it succeeds; returns stdout.
pub fn run_python(py: &Path, script: &str, args: &[&Path]) -> String {
    let out = Command::new(py).arg("-c").arg(script).args(args).output().expect("start python");
    assert!(
        out.status.success(),
        "python script failed ({}):\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The chunked-mapping tests' clip with one break (tests/chunked.rs, tests/slurm.rs) and its
/// cut: windows of 40 overlapping by 10, one thread, one window at a time (deterministic).
pub const CLIP_BREAK: &[&str] =
    &["--frames", "120", "--width", "320", "--height", "240", "--seed", "3", "--breaks", "1"];
pub const CUT_BREAK_WINDOWS: &[&str] = &["--chunk-frames", "40", "--chunk-overlap", "10"];
pub const CUT_BREAK: &[&str] =
    &["--chunk-frames", "40", "--chunk-overlap", "10", "--threads", "1", "--parallel-chunks", "1"];

/// Copies a workspace (without its lock file).
pub fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let p = e.path();
        let name = e.file_name();
        if name == ".lock" {
            continue;
        }
        if p.is_dir() { copy_dir(&p, &to.join(&name)) } else { std::fs::copy(&p, to.join(&name)).map(|_| ()).unwrap() }
    }
}

/// A chunked workspace whose database is ready (`--chunk-prepare`), made once per run.
pub fn prepared(key: &str, images: &Path, cut: &[&str]) -> PathBuf {
    cached(key, |dir| {
        let mut a: Vec<String> = vec![
            "reconstruct".into(),
            "--engine".into(),
            "colmap".into(),
            "--images".into(),
            images.display().to_string(),
        ];
        a.extend(["--workspace".into(), dir.display().to_string(), "--profile".into(), "fast".into()]);
        a.extend(cut.iter().map(|s| s.to_string()));
        a.extend(["--chunk-prepare".into(), "--no-progress".into()]);
        let out = run_ok(a);
        assert!(out.lines().any(|l| l.starts_with("windows ")), "{out}");
    })
}

/// Each registered frame's centre in the ground truth's frame (metres): every sub-model moved
/// onto the truth by its own similarity.
pub fn centres_in_truth(ws: &Path, gt: &Path) -> std::collections::BTreeMap<String, nalgebra::Vector3<f64>> {
    let truth = vq3d_colmap::colmap::model::read_model(gt).unwrap();
    let by_name: std::collections::BTreeMap<&str, _> =
        truth.images.values().map(|im| (im.name.as_str(), im.cam_from_world.center())).collect();
    let mut out = std::collections::BTreeMap::new();
    for (_, m) in vq3d_colmap::colmap::model::read_sparse(&ws.join("sparse")).unwrap() {
        let ims: Vec<_> = m.images.values().filter(|im| by_name.contains_key(im.name.as_str())).collect();
        let src: Vec<_> = ims.iter().map(|im| im.cam_from_world.center()).collect();
        let dst: Vec<_> = ims.iter().map(|im| by_name[im.name.as_str()]).collect();
        let Some(s) = vq3d_colmap::geometry::umeyama(&src, &dst, true) else { continue };
        for (im, c) in ims.iter().zip(&src) {
            out.insert(im.name.clone(), s.transform_point(c));
        }
    }
    out
}

/// RMS distance (metres) between the two runs' centres of the frames both registered.
pub fn centre_rmse_between(a: &Path, b: &Path, gt: &Path) -> f64 {
    let (ca, cb) = (centres_in_truth(a, gt), centres_in_truth(b, gt));
    let d: Vec<f64> = ca.iter().filter_map(|(k, p)| cb.get(k).map(|q| (p - q).norm_squared())).collect();
    (d.iter().sum::<f64>() / d.len().max(1) as f64).sqrt()
}

/// The 140-frame `synth --preset hard --fast-turns 4` clip (seed 6) and its `egoloc`
/// reconstruction on pycolmap with one thread (so that it repeats), made once per run: the
/// clip of the fast-turn tests (tests/register_pairs.rs, tests/retrieve.rs).
pub fn turns140_pycolmap(py: &Path) -> (PathBuf, PathBuf) {
    let clip = synth_clip(
        "turns140",
        &[
            "--preset",
            "hard",
            "--fast-turns",
            "4",
            "--frames",
            "140",
            "--width",
            "320",
            "--height",
            "240",
            "--seed",
            "6",
        ],
    );
    let ws = cached("turns140-pycolmap-egoloc-t1", |dir| {
        run_ok(turns140_reconstruct(py, &clip, dir));
    });
    (clip, ws)
}

/// `reconstruct`'s arguments for [`turns140_pycolmap`]'s workspace at `ws`.
pub fn turns140_reconstruct(py: &Path, clip: &Path, ws: &Path) -> Vec<String> {
    let mut a: Vec<String> = ["reconstruct", "--engine", "pycolmap", "--pycolmap-python"].map(String::from).to_vec();
    a.extend([py.display().to_string(), "--images".into(), clip.join("images").display().to_string()]);
    a.extend(["--workspace".into(), ws.display().to_string()]);
    let rest = ["--profile", "egoloc", "--camera-model", "PINHOLE", "--camera-params", "192,192,160,120"];
    a.extend(rest.map(String::from));
    a.extend(["--threads", "1", "--no-progress"].map(String::from));
    a
}

/// The (stage, reused) list of a `report.json`: which stages a rerun took from the workspace.
pub fn stages_reused(report: &serde_json::Value) -> Vec<(&str, bool)> {
    report["stages"]
        .as_array()
        .expect("report.json has stages")
        .iter()
        .map(|s| (s["name"].as_str().unwrap(), s["reused"].as_bool().unwrap()))
        .collect()
}
