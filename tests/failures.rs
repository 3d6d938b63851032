//! Failures that explain themselves (real binary, real COLMAP): a workspace on a
//! small tmpfs fills up during extraction, during matching, in a window of chunked mapping and
//! in its merge — one line names the stage and "disk full", `report.json` records the cause,
//! nothing half-written is left under `sparse/` or `chunks/`, and the same command after
//! remounting larger (or deleting a filler file) ends with the uninterrupted run's registered
//! count; a mapper killed with SIGKILL from outside is reported with the signal and its peak
//! RSS, and a stage the kernel kills in a 20 MB memory cgroup as "likely out of memory"; the
//! space check refuses a 2,400-frame clip into 50 MB before anything runs, and
//! `--no-space-check` skips it; a batch's summary and `--summarize` name a clip's cause.
//! About 30 s in all on two cores (the 16-frame clip is shared with tests/reliability.rs).
//!
//! Mounting needs root (CI runs the tests as root); elsewhere the tmpfs tests print a notice
//! and skip.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use serde_json::Value;

/// The reliability tests' 16-frame clip (same key, same arguments: one clip for both).
fn tiny_clip() -> PathBuf {
    common::synth_clip("tiny16", &["--frames", "16", "--width", "240", "--height", "180", "--seed", "5"])
}

fn args(images: &Path, ws: &Path, extra: &[&str]) -> Vec<std::ffi::OsString> {
    let mut a: Vec<std::ffi::OsString> = vec!["reconstruct".into(), "--images".into(), images.into()];
    a.extend(["--workspace".into(), ws.into()]);
    // The COLMAP binary, by name: these tests are about its failures.
    let opts =
        ["--engine", "colmap", "--profile", "fast", "--camera-model", "PINHOLE", "--threads", "1", "--no-progress"];
    a.extend(opts.map(Into::into));
    a.extend(extra.iter().map(Into::into));
    a
}

fn report(ws: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(ws.join("report.json")).unwrap()).unwrap()
}

fn registered(ws: &Path) -> u64 {
    report(ws)["model"]["registered_total"].as_u64().unwrap()
}

fn is_root(test: &str) -> bool {
    // SAFETY: geteuid has no side effects.
    let root = unsafe { libc::geteuid() } == 0;
    if !root {
        eprintln!("SKIP {test}: mounting a tmpfs needs root");
    }
    root
}

/// A tmpfs mounted on a fresh folder, unmounted when dropped.
struct Tmpfs {
    dir: PathBuf,
}

impl Tmpfs {
    fn mount(dir: PathBuf, bytes: u64) -> Self {
        std::fs::create_dir_all(&dir).unwrap();
        let st = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={bytes}"), "tmpfs"])
            .arg(&dir)
            .status()
            .unwrap();
        assert!(st.success(), "mount tmpfs on {}", dir.display());
        Self { dir }
    }

    fn resize(&self, bytes: u64) {
        let st = Command::new("mount").args(["-o", &format!("remount,size={bytes}")]).arg(&self.dir).status().unwrap();
        assert!(st.success(), "remount {}", self.dir.display());
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.dir).status();
    }
}

/// The failed run's checks: exit 1, the one line, the record, nothing half-written.
fn check_failed(out: &Output, ws: &Path, stage: &str, kind: &str) -> Value {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{err}");
    let first = err.lines().find(|l| l.starts_with("error: ")).unwrap_or_else(|| panic!("no error line:\n{err}"));
    // `stage mapper failed: …`, or with the part of a chunked mapper: `stage mapper (merge) failed: …`.
    let why = format!(" failed: {}", kind.replace('_', " "));
    assert!(
        first.starts_with(&format!("error: stage {stage}")) && first.contains(&why),
        "expected `error: stage {stage}…{why}…`, got:\n{err}"
    );
    assert!(first.contains("run the same command again") || first.contains("--no-space-check"), "{first}");
    let r = report(ws);
    assert_eq!(r["status"], "failed", "{r:#}");
    assert_eq!(r["failed_stage"], stage, "{r:#}");
    assert!(r["error"].as_str().is_some_and(|e| !e.is_empty()), "{r:#}");
    assert_eq!(r["cause"]["kind"], kind, "{r:#}");
    assert!(r["cause"]["free_bytes"].is_u64() && r["cause"]["workspace_bytes"].as_u64() > Some(0), "{r:#}");
    // Nothing half-written: no staging, no model, the reserve gone, the manifest without it.
    assert!(!ws.join(".staging").exists() && !ws.join(".report-reserve").exists());
    assert!(!ws.join("sparse").exists() || std::fs::read_dir(ws.join("sparse")).unwrap().next().is_none());
    let manifest: Value =
        std::fs::read(ws.join("manifest.json")).ok().and_then(|b| serde_json::from_slice(&b).ok()).unwrap_or_default();
    assert!(manifest["stages"].get(stage).is_none(), "{manifest:#}");
    eprintln!("{first}");
    r
}

/// Bytes of the features alone in a finished database (keypoints and descriptors), and its size.
fn database_sizes(db: &Path) -> (u64, u64) {
    let c = rusqlite::Connection::open(db).unwrap();
    let blobs: i64 = c
        .query_row(
            "SELECT (SELECT COALESCE(SUM(LENGTH(data)), 0) FROM keypoints) + (SELECT COALESCE(SUM(LENGTH(data)), 0) FROM descriptors)",
            [],
            |r| r.get(0),
        )
        .unwrap();
    (blobs as u64, std::fs::metadata(db).unwrap().len())
}

#[test]
fn a_full_disk_during_extraction_and_matching_is_explained_recorded_and_resumed() {
    let test = "full disk";
    if !common::require_colmap(test) || !is_root(test) {
        return;
    }
    let images = tiny_clip().join("images");
    let tmp = tempfile::tempdir().unwrap();
    let base = tmp.path().join("base");
    common::run_ok(args(&images, &base, &[]));
    let target = registered(&base);
    let (features, full) = database_sizes(&base.join("database.db"));
    eprintln!("uninterrupted: {target} registered; database {full} B, of which features {features} B");
    // COLMAP 3.8 is not bit-reproducible (see the kill test): one frame of slack.
    let slack = 1;

    // 1. Extraction: the space check refuses first; skipped, the extractor's SQLite fills it.
    let fs = Tmpfs::mount(tmp.path().join("small"), (features / 3).max(64 * 1024) + 512 * 1024);
    let ws = fs.dir.join("ws");
    let out = common::run_bin(args(&images, &ws, &[]));
    let r = check_failed(&out, &ws, "space_check", "not_enough_space");
    assert!(!ws.join("database.db").exists() && !ws.join("logs/feature_extractor.log").exists(), "{r:#}");
    let out = common::run_bin(args(&images, &ws, &["--no-space-check"]));
    let r = check_failed(&out, &ws, "feature_extractor", "disk_full");
    assert!(!ws.join("database.db").exists(), "{r:#}");
    let child = r["cause"]["child_error"].as_str().unwrap_or_default();
    assert!(child.contains("database or disk is full") || child.contains("No space left"), "{r:#}");
    fs.resize(64 << 20);
    common::run_ok(args(&images, &ws, &["--no-space-check"]));
    let got = registered(&ws);
    assert!(got + slack >= target, "resumed after extraction: {got}, uninterrupted {target}");
    assert_eq!(report(&ws)["status"], "ok");
    drop(fs);

    // 2. Matching: room for the extracted database and its staged copy, not for the matches.
    let matches = full.saturating_sub(features);
    let fs = Tmpfs::mount(tmp.path().join("mid"), 2 * features + matches / 3 + 1024 * 1024);
    let ws = fs.dir.join("ws");
    let out = common::run_bin(args(&images, &ws, &["--no-space-check"]));
    let r = check_failed(&out, &ws, "matcher", "disk_full");
    assert!(ws.join("database.db").is_file(), "the extracted database stays committed: {r:#}");
    fs.resize(64 << 20);
    common::run_ok(args(&images, &ws, &["--no-space-check"]));
    let r = report(&ws);
    let fe = r["stages"].as_array().unwrap().iter().find(|s| s["name"] == "feature_extractor").unwrap();
    assert_eq!(fe["reused"], true, "{r:#}");
    let got = registered(&ws);
    assert!(got + slack >= target, "resumed after matching: {got}, uninterrupted {target}");
}

#[test]
fn a_mapper_killed_from_outside_is_reported_with_the_signal_and_its_peak_memory() {
    let test = "killed mapper";
    if !common::require_colmap(test) {
        return;
    }
    let images = tiny_clip().join("images");
    let tmp = tempfile::tempdir().unwrap();
    let ws = tmp.path().join("ws");
    let mut child = Command::new(common::bin())
        .args(args(&images, &ws, &[]))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The mapper's pid from its log's header, once it is mapping (its memory then holds the
    // database and the first model, which the 20 ms samples of its peak have seen).
    let log = ws.join("logs/mapper.log");
    let pid = loop {
        assert!(child.try_wait().unwrap().is_none(), "the run ended before its mapper could be killed");
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        let pid = text.lines().next().and_then(|l| l.strip_prefix("# stage mapper pid ")).and_then(|p| p.parse().ok());
        if let Some(pid) = pid.filter(|_| text.matches("Registering image #").count() >= 2) {
            break pid;
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    // SAFETY: a plain kill(2) of the mapper this test's run started.
    unsafe {
        libc::kill(pid, libc::SIGKILL);
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{err}");
    let first = err.lines().find(|l| l.starts_with("error: ")).unwrap();
    assert!(first.starts_with("error: stage mapper failed: killed by signal 9 (SIGKILL), peak RSS "), "{err}");
    let r = report(&ws);
    let c = &r["cause"];
    assert_eq!((c["kind"].as_str(), c["signal"].as_i64()), (Some("killed"), Some(9)), "{r:#}");
    let peak = c["peak_rss_bytes"].as_u64().unwrap();
    assert!(peak > 5_000_000 && c["memory_limit_bytes"].as_u64() > Some(peak), "{r:#}");
    assert!(!c["likely_out_of_memory"].as_bool().unwrap_or(false), "{r:#}");
    eprintln!("{first}");
    // The same command resumes at the mapper.
    common::run_ok(args(&images, &ws, &[]));
    let r = report(&ws);
    let reused: Vec<bool> = r["stages"].as_array().unwrap().iter().map(|s| s["reused"].as_bool().unwrap()).collect();
    assert_eq!(reused, [true, true, false], "{r:#}");
    assert!(registered(&ws) >= 15, "{r:#}");
}

#[test]
fn the_space_check_refuses_2400_frames_into_50_mb_before_anything_runs() {
    let test = "space check";
    if !common::require_colmap(test) || !is_root(test) {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    // 2,400 tiny frames: the estimate counts frames and the profile's features, not pixels.
    let images = tmp.path().join("images");
    std::fs::create_dir_all(&images).unwrap();
    let img = image::RgbImage::from_fn(32, 24, |x, y| image::Rgb([(x * 8) as u8, (y * 10) as u8, 128]));
    for i in 0..2400 {
        img.save(images.join(format!("{i:06}.png"))).unwrap();
    }
    let fs = Tmpfs::mount(tmp.path().join("ws50"), 50 << 20);
    let ws = fs.dir.join("ws");
    let out = common::run_bin(args(&images, &ws, &[]));
    let r = check_failed(&out, &ws, "space_check", "not_enough_space");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("2400 frames") && err.contains("MB free") && err.contains("estimated to need"), "{err}");
    assert!(r["cause"]["need_bytes"].as_u64() > r["cause"]["free_bytes"].as_u64(), "{r:#}");
    assert!(!ws.join("database.db").exists() && !ws.join("logs/feature_extractor.log").exists(), "{r:#}");
    // Skipped, the run reaches the extractor (stopped there with Ctrl-C: this test is about the check).
    let mut child = Command::new(common::bin())
        .args(args(&images, &ws, &["--no-space-check"]))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    while !ws.join("logs/feature_extractor.log").exists() {
        assert!(child.try_wait().unwrap().is_none(), "the run ended before the extractor started");
        std::thread::sleep(Duration::from_millis(5));
    }
    // SAFETY: a plain kill(2) of our own child.
    unsafe {
        libc::kill(child.id() as i32, libc::SIGINT);
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(!err.contains("not enough disk space"), "{err}");
    assert_eq!(report(&ws)["cause"]["kind"], "cancelled");
}

/// Bytes free for us on the filesystem holding `p`.
fn free_bytes(p: &Path) -> u64 {
    let c = std::ffi::CString::new(p.as_os_str().as_encoded_bytes()).unwrap();
    // SAFETY: a valid path and a zeroed out-struct of the right type.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    assert_eq!(unsafe { libc::statvfs(c.as_ptr(), &mut st) }, 0);
    st.f_bavail as u64 * st.f_frsize as u64
}

/// Fills the filesystem of `dir` with `dir/../filler` until `leave` bytes stay free.
fn fill(dir: &Path, leave: u64) -> PathBuf {
    let filler = dir.parent().unwrap().join("filler");
    let free = free_bytes(dir);
    std::fs::write(&filler, vec![1u8; free.saturating_sub(leave) as usize]).unwrap();
    filler
}

/// A copy of a matched workspace's database and records without its mapper: the next run
/// reuses extraction and matching (their fingerprints do not name the workspace) and maps.
fn copy_matched(from: &Path, to: &Path, with_chunks: bool) {
    std::fs::create_dir_all(to).unwrap();
    for f in ["database.db", "frames.json", "image_list.txt"] {
        std::fs::copy(from.join(f), to.join(f)).unwrap();
    }
    let mut m: Value = serde_json::from_slice(&std::fs::read(from.join("manifest.json")).unwrap()).unwrap();
    m["stages"].as_object_mut().unwrap().remove("mapper");
    std::fs::write(to.join("manifest.json"), serde_json::to_vec(&m).unwrap()).unwrap();
    if with_chunks {
        common::copy_dir(&from.join("chunks"), &to.join("chunks"));
    }
}

#[test]
fn a_full_disk_in_a_chunked_window_and_in_the_merge_is_explained_and_resumed() {
    let test = "full disk, chunked";
    if !common::require_colmap(test) || !is_root(test) {
        return;
    }
    let images = tiny_clip().join("images");
    let tmp = tempfile::tempdir().unwrap();
    let cut = ["--chunk-frames", "10", "--chunk-overlap", "5", "--no-space-check"];
    let base = tmp.path().join("base");
    common::run_ok(args(&images, &base, &cut));
    let target = registered(&base);
    let windows = report(&base)["chunked"]["windows"].as_array().unwrap().len();
    assert!(windows >= 2, "{windows} windows");
    let slack = 1;
    let fs = Tmpfs::mount(tmp.path().join("fs"), 16 << 20);

    // A window: its copy of the database does not fit beside the reserve.
    let ws = fs.dir.join("ws");
    copy_matched(&base, &ws, false);
    let filler = fill(&ws, 512 * 1024);
    let out = common::run_bin(args(&images, &ws, &cut));
    let r = check_failed(&out, &ws, "mapper", "disk_full");
    assert!(r["cause"]["stage"].as_str().unwrap().starts_with("mapper (window "), "{r:#}");
    let stages: Vec<(&str, bool)> =
        r["stages"].as_array().unwrap().iter().map(|s| (s["name"].as_str().unwrap(), s["reused"] == true)).collect();
    assert_eq!(stages, [("feature_extractor", true), ("matcher", true)], "{r:#}");
    for w in std::fs::read_dir(ws.join("chunks")).unwrap().flatten().filter(|e| e.path().is_dir()) {
        for e in std::fs::read_dir(w.path()).unwrap().flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            assert!(!name.starts_with(".staging") && !name.starts_with("window.db"), "half-written {:?}", e.path());
        }
        assert!(w.path().join("done.json").is_file() || !w.path().join("sparse").exists(), "{:?}", w.path());
    }
    std::fs::remove_file(&filler).unwrap();
    common::run_ok(args(&images, &ws, &cut));
    let got = registered(&ws);
    assert!(got + slack >= target, "resumed after a window: {got}, uninterrupted {target}");

    // The merge: every window mapped (copied), no room for the merged models.
    let ws = fs.dir.join("ws2");
    copy_matched(&base, &ws, true);
    let filler = fill(&ws, 400 * 1024);
    let out = common::run_bin(args(&images, &ws, &cut));
    let r = check_failed(&out, &ws, "mapper", "disk_full");
    assert_eq!(r["cause"]["stage"], "mapper (merge)", "{r:#}");
    std::fs::remove_file(&filler).unwrap();
    common::run_ok(args(&images, &ws, &cut));
    let r = report(&ws);
    let reused = r["chunked"]["windows"].as_array().unwrap().iter().filter(|w| w["reused"] == true).count();
    assert_eq!(reused, windows, "the windows were kept: {r:#}");
    let got = registered(&ws);
    assert!(got + slack >= target, "resumed after the merge: {got}, uninterrupted {target}");
}

#[test]
fn a_batch_summary_and_summarize_name_each_failed_clips_cause() {
    let test = "batch cause";
    if !common::require_colmap(test) || !is_root(test) {
        return;
    }
    let images = tiny_clip().join("images");
    let tmp = tempfile::tempdir().unwrap();
    let fs = Tmpfs::mount(tmp.path().join("fs"), 2 << 20);
    let out = fs.dir.join("out");
    let manifest = tmp.path().join("clips.toml");
    let toml = format!(
        "out = \"{}\"\n[defaults]\nengine = \"colmap\"\nprofile = \"fast\"\nstages = [\"reconstruct\"]\n[[clip]]\nid = \"c1\"\nimages = \"{}\"\n",
        out.display(),
        images.display()
    );
    std::fs::write(&manifest, &toml).unwrap();
    let o = common::run_bin(["batch".as_ref(), manifest.as_os_str(), "--jobs".as_ref(), "1".as_ref()]);
    assert!(!o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let want = "reconstruct: stage space_check failed: not enough space:";
    let row = |md: &str| md.lines().find(|l| l.starts_with("| c1 |")).map(str::to_string).unwrap_or_default();
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(row(&md).contains(want) && row(&md).contains("estimated to need"), "{md}");
    let r = report(&out.join("c1"));
    assert_eq!(r["cause"]["kind"], "not_enough_space", "{r:#}");
    std::fs::remove_file(out.join("summary.md")).unwrap();
    let s = common::run_bin(["batch".as_ref(), "--summarize".as_ref(), out.as_os_str()]);
    let again = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert_eq!(row(&again), row(&md), "{}", String::from_utf8_lossy(&s.stderr));

    // Without the check (`no_space_check = true`), the clip fills the disk: its row says so.
    std::fs::write(&manifest, toml.replace("[defaults]\n", "[defaults]\nno_space_check = true\n")).unwrap();
    let o =
        common::run_bin(["batch".as_ref(), manifest.as_os_str(), "--jobs".as_ref(), "1".as_ref(), "--resume".as_ref()]);
    assert!(!o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    let r = report(&out.join("c1"));
    assert_eq!(r["cause"]["kind"], "disk_full", "{r:#}");
    let stage = r["failed_stage"].as_str().unwrap();
    assert!(row(&md).contains(&format!("reconstruct: stage {stage} failed: disk full")), "{md}");
    eprintln!("{}", row(&md));
}

/// A memory cgroup limited to `bytes` (v1's `memory` hierarchy or v2's root), removed when
/// dropped; None where it cannot be made.
struct MemoryCgroup {
    dir: PathBuf,
}

impl MemoryCgroup {
    fn new(name: &str, bytes: u64) -> Option<Self> {
        for (root, file) in [("/sys/fs/cgroup/memory", "memory.limit_in_bytes"), ("/sys/fs/cgroup", "memory.max")] {
            let dir = Path::new(root).join(name);
            if !Path::new(root).join("cgroup.procs").exists() || std::fs::create_dir_all(&dir).is_err() {
                continue;
            }
            if std::fs::write(dir.join(file), bytes.to_string()).is_ok() {
                return Some(Self { dir });
            }
            let _ = std::fs::remove_dir(&dir);
        }
        None
    }
}

impl Drop for MemoryCgroup {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir(&self.dir);
    }
}

#[test]
fn a_stage_the_kernel_kills_for_memory_reads_likely_out_of_memory() {
    let test = "out of memory";
    if !common::require_colmap(test) || !is_root(test) {
        return;
    }
    let name = format!("vq3d-oom-{}", std::process::id());
    let Some(cg) = MemoryCgroup::new(&name, 20_000_000) else {
        eprintln!("SKIP {test}: cannot make a memory cgroup here");
        return;
    };
    // Whether this cgroup is enforced here: a 100 MB buffer in it must be killed. Where it is
    // not (seen on one CI run: the whole reconstruction then ran inside the "20 MB" cgroup),
    // the kernel would kill nothing and there is nothing to explain.
    let probe = Command::new("sh")
        .arg("-c")
        .arg("echo $$ > \"$0/cgroup.procs\" && exec dd if=/dev/zero of=/dev/null bs=100M count=1")
        .arg(&cg.dir)
        .output()
        .unwrap();
    if probe.status.success() {
        eprintln!("SKIP {test}: the memory cgroup's limit is not enforced here (a 100 MB buffer ran in it)");
        return;
    }
    let images = tiny_clip().join("images");
    let tmp = tempfile::tempdir().unwrap();
    let ws = tmp.path().join("ws");
    // The run joins the cgroup before it starts: COLMAP's extractor needs more than 20 MB.
    let mut cmd = Command::new("sh");
    cmd.arg("-c").arg("echo $$ > \"$0/cgroup.procs\" && exec \"$@\"").arg(&cg.dir).arg(common::bin());
    let out = cmd.args(args(&images, &ws, &[])).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    if out.status.success() {
        // cgroup v1 charges a shared page to the group that first touched it: after the other
        // tests have loaded COLMAP's libraries, its own memory can stay under the limit (seen
        // in two CI runs), and the kernel kills nothing there is to explain.
        eprintln!("SKIP {test}: the kernel killed nothing (COLMAP's charged memory stayed under 20 MB)");
        return;
    }
    assert_eq!(out.status.code(), Some(1), "{err}");
    let first = err.lines().find(|l| l.starts_with("error: ")).unwrap();
    assert!(
        first.contains("killed by signal 9 (SIGKILL), peak RSS ") && first.contains(": likely out of memory"),
        "{err}"
    );
    let r = report(&ws);
    let c = &r["cause"];
    assert_eq!((c["kind"].as_str(), c["likely_out_of_memory"].as_bool()), (Some("killed"), Some(true)), "{r:#}");
    assert_eq!(c["memory_limit_bytes"].as_u64().map(|b| b / 1_000_000), Some(19), "{r:#}");
    eprintln!("{first}");
}
