//! Nothing lost, nothing left running (real binary, real COLMAP): the workspace lock against a
//! concurrent run, batch clips and a `kill -9`ed holder; a kill test that stops `reconstruct`
//! at seeded random moments with SIGKILL, SIGTERM or SIGINT and checks every time that no
//! COLMAP of the workspace survives, that the workspace is consistent, and that the rerun ends
//! where an uninterrupted run does; hostile inputs, each a specific error with nothing
//! committed; and `scan_uid` in every localized query set (EgoLoc's evaluator reads it there).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

/// A tiny clip (16 frames, 240×180) that `fast` reconstructs in seconds.
fn tiny_clip() -> PathBuf {
    common::synth_clip("tiny16", &["--frames", "16", "--width", "240", "--height", "180", "--seed", "5"])
}

fn reconstruct_args(images: &Path, ws: &Path) -> Vec<std::ffi::OsString> {
    let mut a: Vec<std::ffi::OsString> =
        vec!["reconstruct".into(), "--engine".into(), "colmap".into(), "--images".into(), images.into()];
    a.extend(["--workspace".into(), ws.into()]);
    a.extend(["--profile", "fast", "--camera-model", "PINHOLE", "--threads", "1", "--no-progress"].map(Into::into));
    a
}

fn spawn(args: &[std::ffi::OsString]) -> Child {
    Command::new(common::bin()).args(args).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap()
}

fn stderr_of(child: &mut Child) -> String {
    let mut s = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut s).unwrap();
    s
}

fn report(ws: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(ws.join("report.json")).unwrap()).unwrap()
}

fn registered(ws: &Path) -> u64 {
    report(ws)["model"]["registered_total"].as_u64().unwrap()
}

/// Pids of live (not zombie) processes whose command line mentions `needle`, except ours.
fn processes_mentioning(needle: &str) -> Vec<(u32, String)> {
    let me = std::process::id();
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else { continue };
        if pid == me {
            continue;
        }
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else { continue };
        let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
        let zombie = std::fs::read_to_string(e.path().join("stat"))
            .ok()
            .and_then(|s| s.rsplit(')').next().map(|r| r.trim_start().starts_with('Z')))
            .unwrap_or(true);
        if cmd.contains(needle) && !zombie {
            out.push((pid, cmd));
        }
    }
    out
}

/// Waits up to 3 s for every process of the workspace to be gone; returns the survivors.
fn survivors_after_3s(ws: &Path) -> Vec<(u32, String)> {
    let needle = ws.display().to_string();
    let t0 = Instant::now();
    loop {
        let left = processes_mentioning(&needle);
        if left.is_empty() || t0.elapsed() > Duration::from_secs(3) {
            return left;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Manifest entries match files: every finished stage's output is there and whole, and no
/// half-committed model folder is left beside `sparse/`.
fn check_consistent(ws: &Path) -> Result<(), String> {
    let Ok(bytes) = std::fs::read(ws.join("manifest.json")) else { return Ok(()) };
    let m: Value = serde_json::from_slice(&bytes).map_err(|e| format!("manifest.json unreadable: {e}"))?;
    let stages = m["stages"].as_object().cloned().unwrap_or_default();
    for name in ["feature_extractor", "matcher"] {
        if stages.contains_key(name) {
            let db = ws.join("database.db");
            let c = rusqlite_like_open(&db)?;
            if c == 0 {
                return Err(format!("{name} recorded but {} has no images", db.display()));
            }
        }
    }
    if stages.contains_key("mapper") {
        let out = common::run_bin(["inspect".as_ref(), ws.join("sparse").as_os_str()]);
        if !out.status.success() {
            return Err(format!("mapper recorded but sparse/ unreadable: {}", String::from_utf8_lossy(&out.stderr)));
        }
    }
    for e in std::fs::read_dir(ws).map_err(|e| e.to_string())?.flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        if n.starts_with(".sparse.tmp-") {
            return Err(format!("half-committed model folder {n} left"));
        }
    }
    if ws.join("sparse").join(".staging").exists() {
        return Err("sparse/.staging left".into());
    }
    Ok(())
}

/// Number of images in a database, through `vq3d-colmap inspect --json`.
fn rusqlite_like_open(db: &Path) -> Result<u64, String> {
    let out = common::run_bin(["inspect".as_ref(), db.as_os_str(), "--json".as_ref()]);
    if !out.status.success() {
        return Err(format!("{}: {}", db.display(), String::from_utf8_lossy(&out.stderr)));
    }
    let v: Value = serde_json::from_slice(&out.stdout).map_err(|e| e.to_string())?;
    Ok(v["images"].as_u64().or_else(|| v["num_images"].as_u64()).unwrap_or(0))
}

#[test]
fn a_second_run_on_a_locked_workspace_is_refused_at_once_and_a_killed_holder_never_blocks() {
    if !common::require_colmap("lock") {
        return;
    }
    let clip = tiny_clip();
    let tmp = tempfile::tempdir().unwrap();
    let ws = tmp.path().join("ws");
    let args = reconstruct_args(&clip.join("images"), &ws);
    let mut first = spawn(&args);
    // Wait until the first run holds the lock and COLMAP is running.
    let deadline = Instant::now() + Duration::from_secs(120);
    while !ws.join("logs/feature_extractor.log").is_file() {
        assert!(first.try_wait().unwrap().is_none(), "the first run ended early: {}", stderr_of(&mut first));
        assert!(Instant::now() < deadline, "the first run never started a stage");
        std::thread::sleep(Duration::from_millis(20));
    }
    let t0 = Instant::now();
    let second = Command::new(common::bin()).args(&args).output().unwrap();
    let took = t0.elapsed();
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(!second.status.success());
    assert!(err.contains("in use by another run") && err.contains(&format!("pid {}", first.id())), "{err}");
    eprintln!("second run refused after {:.3} s: {}", took.as_secs_f64(), err.trim());
    assert!(took < Duration::from_secs(1), "the refusal took {took:?}");
    let status = first.wait().unwrap();
    assert!(status.success(), "the first run failed: {}", stderr_of(&mut first));
    assert_eq!(report(&ws)["status"], "ok");
    let uninterrupted = registered(&ws);

    // A holder killed with SIGKILL in the mapper: its COLMAP dies with it, and its lock with it.
    let ws2 = tmp.path().join("ws2");
    let args2 = reconstruct_args(&clip.join("images"), &ws2);
    let mut held = spawn(&args2);
    while !ws2.join("logs/mapper.log").is_file() {
        assert!(held.try_wait().unwrap().is_none(), "ended before the mapper: {}", stderr_of(&mut held));
        std::thread::sleep(Duration::from_millis(10));
    }
    held.kill().unwrap();
    held.wait().unwrap();
    assert_eq!(survivors_after_3s(&ws2), vec![], "processes of the workspace outlived a SIGKILLed reconstruct");
    common::run_ok(&args2);
    assert!(registered(&ws2) + 1 >= uninterrupted, "{} vs {uninterrupted}", registered(&ws2));
}

/// A small seeded generator for the kill moments (reproducible without a crate).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        self.0 >> 33
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

#[test]
fn kill_test_twenty_random_kills_then_reruns_end_like_an_uninterrupted_run() {
    if !common::require_colmap("kill test") {
        return;
    }
    let clip = tiny_clip();
    let images = clip.join("images");
    let tmp = tempfile::tempdir().unwrap();
    // The uninterrupted run: its time spreads the kill moments, its count is the target.
    let base = tmp.path().join("base");
    let t0 = Instant::now();
    common::run_ok(reconstruct_args(&images, &base));
    let full = t0.elapsed();
    let target = registered(&base);
    // COLMAP 3.8 is not bit-reproducible run to run (SIFT threads, RANSAC); on this 16-frame clip
    // every run registers all frames, so one frame of slack is the stated variation.
    let slack = 1;
    eprintln!("kill test: uninterrupted run {:.1} s, {target} registered", full.as_secs_f64());
    let seed = std::env::var("VQ3D_KILL_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(20261216u64);
    let mut rng = Lcg(seed);
    let signals = [(libc::SIGKILL, "SIGKILL"), (libc::SIGTERM, "SIGTERM"), (libc::SIGINT, "SIGINT")];
    let mut failures = Vec::new();
    let ws = tmp.path().join("ws");
    for run in 0..20 {
        // Each run starts from an empty workspace, so that the moments cover every stage.
        let _ = std::fs::remove_dir_all(&ws);
        let (sig, sig_name) = signals[rng.below(3) as usize];
        let args = reconstruct_args(&images, &ws);
        let mut child = spawn(&args);
        // Half the kills at a random moment, half the moment a given stage's child has exited
        // (its log's `# exit:` line): the commit of its output and the manifest save follow.
        let at_commit = rng.below(2) == 0;
        let commit_of = ["feature_extractor.log", "matcher.log", "mapper.log"][rng.below(3) as usize];
        let delay = Duration::from_millis(rng.below(full.as_millis() as u64 + 1));
        let started = Instant::now();
        let moment;
        loop {
            if child.try_wait().unwrap().is_some() {
                moment = "after the run ended".into();
                break;
            }
            let logs: Vec<(String, String)> = std::fs::read_dir(ws.join("logs"))
                .map(|rd| {
                    rd.flatten()
                        .map(|e| {
                            (
                                e.file_name().to_string_lossy().into_owned(),
                                std::fs::read_to_string(e.path()).unwrap_or_default(),
                            )
                        })
                        .collect()
                })
                .unwrap_or_default();
            let fire = if at_commit {
                logs.iter()
                    .find(|(n, t)| n == commit_of && t.contains("# exit:"))
                    .map(|(n, _)| format!("right after {n} exited"))
            } else {
                (started.elapsed() >= delay).then(|| {
                    let last = logs.iter().filter(|(_, t)| !t.contains("# exit:")).map(|(n, _)| n.clone()).next();
                    format!("{} ms in ({})", delay.as_millis(), last.unwrap_or_else(|| "no stage running".into()))
                })
            };
            if let Some(m) = fire {
                // SAFETY: a plain kill(2) of our own child.
                unsafe {
                    libc::kill(child.id() as i32, sig);
                }
                moment = m;
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        let status = child.wait().unwrap();
        eprintln!("kill {run:2}: {sig_name} {moment} -> {status}");
        let left = survivors_after_3s(&ws);
        if !left.is_empty() {
            failures.push(format!("kill {run} ({sig_name} {moment}): survivors {left:?}"));
        }
        if let Err(e) = check_consistent(&ws) {
            failures.push(format!("kill {run} ({sig_name} {moment}): inconsistent workspace: {e}"));
        }
        let out = common::run_bin(&args);
        if !out.status.success() {
            failures.push(format!(
                "kill {run} ({sig_name} {moment}): rerun failed: {}",
                String::from_utf8_lossy(&out.stderr)
            ));
            continue;
        }
        let got = registered(&ws);
        if got + slack < target {
            failures.push(format!("kill {run} ({sig_name} {moment}): rerun registered {got}, uninterrupted {target}"));
        }
    }
    assert!(failures.is_empty(), "seed {seed}:\n{}", failures.join("\n"));
}

fn fails_with(args: &[&std::ffi::OsStr], want: &[&str]) -> String {
    let out = common::run_bin(args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "{args:?} succeeded");
    for w in want {
        assert!(err.contains(w), "{args:?}: expected `{w}` in:\n{err}");
    }
    assert!(!err.contains("panicked"), "{err}");
    err
}

#[test]
fn hostile_inputs_are_specific_errors_with_nothing_committed() {
    if !common::require_colmap("hostile inputs") {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let o = |p: &Path| p.as_os_str().to_owned();

    // Three files that are not JPEGs.
    let bad = t.join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    for i in 1..=3 {
        std::fs::write(bad.join(format!("frame_00000{i}.jpg")), b"not a jpeg").unwrap();
    }
    let ws = t.join("ws-bad");
    let args = reconstruct_args(&bad, &ws);
    let args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    fails_with(&args, &["0 of 3 images could be read", "frame_000001.jpg: Failed to read image file format"]);
    assert!(!ws.join("database.db").exists() && !ws.join(".staging").exists() && !ws.join("sparse").exists());

    // Frames of two sizes under one camera.
    let clip = tiny_clip();
    let mixed = t.join("mixed");
    std::fs::create_dir_all(&mixed).unwrap();
    for i in 0..4 {
        let n = format!("frame_{i:06}.jpg");
        std::fs::copy(clip.join("images").join(&n), mixed.join(&n)).unwrap();
    }
    let small = t.join("small");
    common::run_ok(["synth", "--out", small.to_str().unwrap(), "--frames", "2", "--width", "160", "--height", "120"]);
    std::fs::copy(small.join("images/frame_000001.jpg"), mixed.join("frame_000009.jpg")).unwrap();
    let ws = t.join("ws-mixed");
    let args = reconstruct_args(&mixed, &ws);
    let args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    fails_with(&args, &["1 of 5 frames have another size", "frame_000009.jpg"]);
    assert!(!ws.join("database.db").exists() && !ws.join("sparse").exists());

    // A zero-byte video and a file with no video stream.
    let empty = t.join("empty.mp4");
    std::fs::write(&empty, b"").unwrap();
    let ws = t.join("ws-video");
    let rec = |v: &Path| -> Vec<std::ffi::OsString> {
        vec![
            "reconstruct".into(),
            "--engine".into(),
            "colmap".into(),
            "--video".into(),
            o(v),
            "--workspace".into(),
            o(&ws),
            "--profile".into(),
            "fast".into(),
        ]
    };
    let a = rec(&empty);
    fails_with(&a.iter().map(|x| x.as_os_str()).collect::<Vec<_>>(), &["empty.mp4"]);
    let audio = t.join("audio.wav");
    let st = Command::new("ffmpeg")
        .args(["-loglevel", "error", "-f", "lavfi", "-i", "sine=frequency=440:duration=1"])
        .arg(&audio)
        .status()
        .unwrap();
    assert!(st.success());
    let a = rec(&audio);
    fails_with(&a.iter().map(|x| x.as_os_str()).collect::<Vec<_>>(), &["audio.wav", "no video stream"]);
    assert!(!ws.join("database.db").exists() && !ws.join("images").exists());

    // Out-of-range numbers, on the command line and in a manifest.
    for bad in ["1e20", "nan", "-1"] {
        let ws = t.join("ws-timeout");
        let mut a = reconstruct_args(&clip.join("images"), &ws);
        a.push(format!("--timeout={bad}").into());
        fails_with(&a.iter().map(|x| x.as_os_str()).collect::<Vec<_>>(), &["--timeout", bad]);
        assert!(!ws.exists());
    }
    let manifest = t.join("clips.toml");
    std::fs::write(
        &manifest,
        format!("out = \"runs\"\n[[clip]]\nid = \"a\"\nimages = \"{}\"\nstride = -2\n", clip.join("images").display()),
    )
    .unwrap();
    fails_with(&["batch".as_ref(), manifest.as_os_str()], &["clips.toml", "stride"]);
    std::fs::write(
        &manifest,
        format!(
            "out = \"runs\"\n[[clip]]\nid = \"a\"\nimages = \"{}\"\ntimeout = 1e20\n",
            clip.join("images").display()
        ),
    )
    .unwrap();
    fails_with(&["batch".as_ref(), manifest.as_os_str()], &["clips.toml", "timeout", "at most"]);
    assert!(!t.join("runs").exists());
}

#[test]
fn a_batch_clip_on_a_locked_workspace_is_reported_as_locked_and_loses_nothing() {
    if !common::require_colmap("batch lock") {
        return;
    }
    let clip = tiny_clip();
    let tmp = tempfile::tempdir().unwrap();
    let manifest = tmp.path().join("clips.toml");
    std::fs::write(
        &manifest,
        format!(
            "out = \"runs\"\n[defaults]\nprofile = \"fast\"\ncamera_model = \"PINHOLE\"\n[[clip]]\nid = \"a\"\nimages = \"{}\"\nstages = [\"reconstruct\"]\n",
            clip.join("images").display()
        ),
    )
    .unwrap();
    // Two array tasks for the same clip at once (a requeued Slurm task overlapping its first
    // attempt): both resume the same workspace.
    let args = |_: usize| -> Vec<std::ffi::OsString> {
        vec![
            "batch".into(),
            manifest.clone().into(),
            "--index".into(),
            "0".into(),
            "--resume".into(),
            "--threads-per-job".into(),
            "1".into(),
        ]
    };
    let mut first =
        Command::new(common::bin()).args(args(0)).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    let ws = tmp.path().join("runs/a");
    let deadline = Instant::now() + Duration::from_secs(120);
    while !ws.join("logs/feature_extractor.log").is_file() {
        assert!(first.try_wait().unwrap().is_none(), "the first batch ended early: {}", stderr_of(&mut first));
        assert!(Instant::now() < deadline);
        std::thread::sleep(Duration::from_millis(20));
    }
    let second = Command::new(common::bin()).args(args(1)).output().unwrap();
    let err = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(2), "{err}");
    assert!(err.contains("in use by another run"), "{err}");
    assert!(first.wait().unwrap().success(), "{}", stderr_of(&mut first));
    let rec: Value = serde_json::from_slice(&std::fs::read(ws.join("batch.json")).unwrap()).unwrap();
    assert_eq!(rec["status"], "ok", "the holder's record was overwritten: {rec}");
    assert_eq!(report(&ws)["status"], "ok");
}

#[test]
fn localize_writes_scan_uid_into_every_query_set() {
    let clip = common::batch_clip("batch-a", 11);
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("pred.json");
    common::run_ok([
        "localize".as_ref(),
        "--annotations".as_ref(),
        clip.join("annotations.json").as_os_str(),
        "--tracks".as_ref(),
        clip.join("tracks.json").as_os_str(),
        "--poses".as_ref(),
        clip.join("gt/poses.json").as_os_str(),
        "--depth".as_ref(),
        clip.join("depth").as_os_str(),
        "--intrinsics".as_ref(),
        clip.join("gt/sparse/0").as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    let v: Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let mut n = 0;
    for video in v["videos"].as_array().unwrap() {
        let scan = video["scan_uid"].as_str().expect("the synthetic clip's video has a scan_uid");
        for c in video["clips"].as_array().unwrap() {
            for a in c["annotations"].as_array().unwrap() {
                for (_, q) in a["query_sets"].as_object().unwrap() {
                    assert_eq!(q["scan_uid"], scan, "{q}");
                    n += 1;
                }
            }
        }
    }
    assert!(n >= 2, "{n} query sets");
}
