//! `batch` with real COLMAP on tiny synthetic clips: three clips, one with corrupt frames (JPEG
//! files cut after 300 bytes). The batch is interrupted (SIGINT to its process group) once one
//! clip has finished and another has finished at least one COLMAP stage, then rerun with
//! `--resume`: the two good clips finish, the corrupt one is reported with its stage, error
//! and log, the exit status is 2, the summary has three rows, no stage finished before the
//! interruption ran again (reconstruct's report says reused, its manifest still holds the
//! first run's finish times, the logs were not rewritten), and `--summarize` rebuilds the same
//! summary from the workspaces alone.

mod common;

use std::collections::BTreeMap;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant, SystemTime};

use serde_json::Value;

fn read_json(p: &Path) -> Option<Value> {
    serde_json::from_str(&std::fs::read_to_string(p).ok()?).ok()
}

/// Reconstruct stages finished in a workspace: name → (finished_at, log mtime).
fn finished_stages(ws: &Path) -> BTreeMap<String, (u64, SystemTime)> {
    let mut m = BTreeMap::new();
    if let Some(v) = read_json(&ws.join("manifest.json"))
        && let Some(stages) = v["stages"].as_object()
    {
        for (name, s) in stages {
            let log = ws.join("logs").join(format!("{name}.log"));
            let mtime = std::fs::metadata(&log).and_then(|m| m.modified()).unwrap_or(SystemTime::UNIX_EPOCH);
            m.insert(name.clone(), (s["finished_at"].as_u64().unwrap_or(0), mtime));
        }
    }
    m
}

fn colmap_processes_under(dir: &Path) -> Vec<String> {
    let needle = dir.display().to_string();
    let mut found = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        // A zombie has left nothing running; its parent has not collected it yet.
        let zombie = std::fs::read_to_string(e.path().join("stat"))
            .is_ok_and(|s| s.rsplit_once(')').is_some_and(|(_, rest)| rest.trim_start().starts_with('Z')));
        if zombie {
            continue;
        }
        if let Ok(cmd) = std::fs::read(e.path().join("cmdline")) {
            let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
            if cmd.contains("colmap") && cmd.contains(&needle) && !cmd.contains("vq3d-colmap") {
                found.push(cmd);
            }
        }
    }
    found
}

fn corrupt_clip(dir: &Path, from: &Path) -> PathBuf {
    let images = dir.join("corrupt/images");
    std::fs::create_dir_all(&images).unwrap();
    for i in 0..8 {
        let name = format!("frame_{i:06}.jpg");
        let bytes = std::fs::read(from.join("images").join(&name)).unwrap();
        std::fs::write(images.join(&name), &bytes[..300]).unwrap();
    }
    images
}

#[test]
fn three_clips_one_corrupt_interrupt_and_resume() {
    if !common::require_colmap("three_clips_one_corrupt_interrupt_and_resume") {
        return;
    }
    // Seed 32 registered under 80% in about a third of single-thread runs (0.42 once in CI-like
    // load); 22 is the Slurm test's clip, which registers fully.
    let good = [common::batch_clip("batch_g1", 31), common::batch_clip("batch_s2", 22)];
    let work = tempfile::Builder::new().prefix("vq3d-batch-").tempdir().unwrap();
    let bad = corrupt_clip(work.path(), &good[0]);
    let manifest = work.path().join("clips.toml");
    std::fs::write(
        &manifest,
        format!(
            "out = \"out\"\n[defaults]\nprofile = \"fast\"\nstages = [\"reconstruct\"]\n\
             [[clip]]\nid = \"g1\"\nimages = \"{}\"\n[[clip]]\nid = \"bad\"\nimages = \"{}\"\n\
             [[clip]]\nid = \"g2\"\nimages = \"{}\"\n",
            good[0].join("images").display(),
            bad.display(),
            good[1].join("images").display()
        ),
    )
    .unwrap();
    let out = work.path().join("out");

    // First run, one clip at a time, interrupted once a clip is done and another has started.
    let mut child = Command::new(common::bin())
        .arg("batch")
        .arg(&manifest)
        .args(["--jobs", "1", "--threads-per-job", "2"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let ids = ["g1", "bad", "g2"];
    let status_of =
        |id: &str| read_json(&out.join(id).join("batch.json")).map(|v| v["status"].as_str().unwrap_or("").to_string());
    loop {
        assert!(t0.elapsed() < Duration::from_secs(600), "first run never reached the interruption point");
        if let Ok(Some(st)) = child.try_wait() {
            panic!("batch ended before it could be interrupted: {st}");
        }
        let done: Vec<&str> = ids.iter().copied().filter(|id| status_of(id).as_deref() == Some("ok")).collect();
        let partial = ids
            .iter()
            .any(|id| status_of(id).as_deref() == Some("running") && !finished_stages(&out.join(id)).is_empty());
        if !done.is_empty() && partial {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    unsafe {
        libc::kill(-(child.id() as i32), libc::SIGINT);
    }
    let t_int = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        assert!(t_int.elapsed() < Duration::from_secs(30), "batch did not stop within 30 s of SIGINT");
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
    assert_eq!(status.code(), Some(130), "interrupted batch: {status}\n{err}");
    // SIGKILL is delivered at once but a dying COLMAP leaves /proc a moment later (on a loaded
    // machine once after the batch had exited): a live one after 5 s is a survivor.
    let t_gone = Instant::now();
    while !colmap_processes_under(&out).is_empty() && t_gone.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(
        colmap_processes_under(&out).is_empty(),
        "COLMAP survived the interruption: {:?}",
        colmap_processes_under(&out)
    );
    let before: BTreeMap<&str, _> = ids.iter().map(|id| (*id, finished_stages(&out.join(id)))).collect();
    let interrupted: Vec<&str> =
        ids.iter().copied().filter(|id| status_of(id).as_deref() == Some("interrupted")).collect();
    assert_eq!(interrupted.len(), 1, "exactly the running clip is recorded as interrupted: {before:?}");
    eprintln!("interrupted after {:.1} s; finished before: {before:?}", t0.elapsed().as_secs_f64());

    // Without --resume the existing workspaces are refused.
    let refused = common::run_bin(["batch".as_ref(), manifest.as_os_str(), "--jobs".as_ref(), "2".as_ref()]);
    assert_eq!(refused.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("--resume"));

    // Resume: everything completes, the corrupt clip fails, nothing finished is redone.
    let t1 = Instant::now();
    let rerun = common::run_bin([
        "batch".as_ref(),
        manifest.as_os_str(),
        "--jobs".as_ref(),
        "2".as_ref(),
        "--threads-per-job".as_ref(),
        "1".as_ref(),
        "--resume".as_ref(),
    ]);
    eprintln!("resumed run: {:.1} s", t1.elapsed().as_secs_f64());
    let rerr = String::from_utf8_lossy(&rerun.stderr);
    assert_eq!(rerun.status.code(), Some(2), "some clip failed → exit 2\n{rerr}");

    for id in ids {
        let ws = out.join(id);
        let after = finished_stages(&ws);
        let report = read_json(&ws.join("report.json")).unwrap_or(Value::Null);
        for (stage, (finished_at, mtime)) in &before[id] {
            assert_eq!(after.get(stage).map(|a| a.0), Some(*finished_at), "{id}: {stage} was run again");
            assert_eq!(after[stage].1, *mtime, "{id}: the log of {stage} was rewritten");
            let rep = report["stages"].as_array().unwrap().iter().find(|s| s["name"] == stage.as_str()).unwrap();
            assert_eq!(rep["reused"], true, "{id}: {stage} not reported reused: {rep}");
        }
    }

    let summary_path = out.join("summary.json");
    let summary = read_json(&summary_path).unwrap();
    let rows = summary["clips"].as_array().unwrap();
    assert_eq!(rows.len(), 3, "{summary:#}");
    let row = |id: &str| rows.iter().find(|r| r["id"] == id).unwrap().clone();
    for id in ["g1", "g2"] {
        let r = row(id);
        assert_eq!(r["status"], "ok", "{r:#}");
        assert_eq!(r["frames"], 24);
        assert!(r["registered_fraction"].as_f64().unwrap() >= 0.8, "{r:#}");
        assert!(r["sub_models"].as_u64().unwrap() >= 1);
        for s in ["reconstruct.feature_extractor", "reconstruct.matcher", "reconstruct.mapper"] {
            assert!(r["seconds"][s].as_f64().unwrap() > 0.0, "{id}: no time for {s}: {r:#}");
        }
    }
    let b = row("bad");
    assert_eq!(b["status"], "failed");
    assert_eq!(b["failed_stage"], "reconstruct");
    let msg = b["error"].as_str().unwrap();
    assert!(!msg.is_empty());
    let log = PathBuf::from(b["log"].as_str().expect("failed clip names its log"));
    assert!(log.starts_with(out.join("bad")) && log.is_file(), "{log:?}");
    let csv = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    assert_eq!(csv::Reader::from_reader(csv.as_bytes()).records().count(), 3);
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert_eq!(md.lines().filter(|l| l.starts_with("| g") || l.starts_with("| bad")).count(), 3, "{md}");

    // --summarize rebuilds the same summary from the workspaces alone.
    let first = std::fs::read(&summary_path).unwrap();
    for f in ["summary.json", "summary.csv", "summary.md"] {
        std::fs::remove_file(out.join(f)).unwrap();
    }
    let s = common::run_bin(["batch".as_ref(), "--summarize".as_ref(), out.as_os_str()]);
    assert_eq!(s.status.code(), Some(2), "{}", String::from_utf8_lossy(&s.stderr));
    assert_eq!(std::fs::read(&summary_path).unwrap(), first);
    assert_eq!(std::fs::read_to_string(out.join("summary.md")).unwrap(), md);
}

#[test]
fn bad_manifests_fail_with_exit_1_naming_the_problem() {
    let d = tempfile::tempdir().unwrap();
    let m = d.path().join("m.toml");
    std::fs::write(&m, "[[clip]]\nid = \"a\"\nimages = \"x\"\nprofle = \"fast\"\n").unwrap();
    let o = common::run_bin(["batch".as_ref(), m.as_os_str(), "--out".as_ref(), d.path().join("o").as_os_str()]);
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("profle") && e.contains("m.toml"), "{e}");
    assert!(!d.path().join("o").exists(), "nothing written for a bad manifest");

    std::fs::write(&m, "[[clip]]\nid = \"a\"\nimages = \"x\"\n").unwrap();
    let o = common::run_bin(["batch".as_ref(), m.as_os_str()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--out"));
    let o = common::run_bin([
        "batch".as_ref(),
        m.as_os_str(),
        "--out".as_ref(),
        d.path().join("o").as_os_str(),
        "--index".as_ref(),
        "1".as_ref(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--index 1 is out of range"));
    let o = common::run_bin(["batch".as_ref(), m.as_os_str(), "--count".as_ref()]);
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "1");
    let o = common::run_bin(["batch".as_ref(), "--summarize".as_ref(), d.path().as_os_str()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no batch workspace"));
}

/// Every stage through `batch` on one synthetic clip (reconstruct with real COLMAP, register
/// to the simulated baseline, localize, evaluate): the summary carries the registration and
/// the VQ3D metrics, and they equal what the subcommands report when run on the same files;
/// the manifest's `loop_pairs` adds reconstruct's loop stage; a rerun with `--resume` reuses
/// all four stages.
#[test]
fn all_four_stages_fill_the_summary_with_the_vq3d_metrics() {
    if !common::require_colmap("all_four_stages_fill_the_summary_with_the_vq3d_metrics") {
        return;
    }
    let clip = common::synth_clip(
        "batch_all_stages",
        &[
            "--frames",
            "40",
            "--width",
            "320",
            "--height",
            "240",
            "--seed",
            "41",
            "--queries",
            "3",
            "--baseline-coverage",
            "0.3",
        ],
    );
    let work = tempfile::Builder::new().prefix("vq3d-batch-all-").tempdir().unwrap();
    let manifest = work.path().join("clips.toml");
    let p = |rel: &str| clip.join(rel).display().to_string();
    std::fs::write(
        &manifest,
        format!(
            "out = \"out\"\n[defaults]\nprofile = \"fast\"\nconvention = \"egoloc\"\n\
             stages = [\"reconstruct\", \"register\", \"localize\", \"evaluate\"]\n\
             [[clip]]\nid = \"c1\"\nimages = \"{}\"\nreference = \"{}\"\nannotations = \"{}\"\n\
             tracks = \"{}\"\ndepth = \"{}\"\nintrinsics = \"{}\"\nloop_pairs = 2\n",
            p("images"),
            p("baseline"),
            p("annotations.json"),
            p("tracks.json"),
            p("depth"),
            p("gt/sparse/0"),
        ),
    )
    .unwrap();
    let out = work.path().join("out");
    let run = |extra: &[&str]| {
        let mut args: Vec<std::ffi::OsString> = vec!["batch".into(), manifest.clone().into()];
        args.extend(extra.iter().map(Into::into));
        let o = common::run_bin(&args);
        assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
        read_json(&out.join("summary.json")).expect("summary.json")
    };
    let summary = run(&["--jobs", "1", "--threads-per-job", "2"]);
    let row = &summary["clips"][0];
    assert_eq!(row["status"], "ok", "{row}");
    assert_eq!(row["stages"], serde_json::json!(["reconstruct", "register", "localize", "evaluate"]));

    // The manifest's `loop_pairs` reached reconstruct: its loop stage ran with K = 2 between
    // matching and mapping, and its report lists what COLMAP verified.
    let rec = read_json(&out.join("c1/report.json")).expect("reconstruct's report.json");
    let stages: Vec<&str> = rec["stages"].as_array().unwrap().iter().map(|s| s["name"].as_str().unwrap()).collect();
    assert!(stages.windows(2).any(|w| w == ["loop_pairs", "mapper"]), "{stages:?}");
    let lp = &rec["loop_pairs"];
    assert_eq!(lp["top_k"], 2, "{lp}");
    assert!(lp["verified"].as_u64().unwrap() <= lp["candidates"].as_u64().unwrap(), "{lp}");

    // The registration as `register` wrote it, and the metrics as `evaluate` computes them now.
    let ws = out.join("c1");
    let reg = read_json(&ws.join("register/registration.json")).expect("registration.json");
    assert!(reg["num_registered"].as_u64().unwrap() >= 1, "no sub-model registered: {reg}");
    assert_eq!(row["world_posed"], reg["frames_posed"], "{row}");
    let pred = ws.join("localize/predictions.json");
    let ev = common::run_ok([
        "evaluate".as_ref(),
        "--results".as_ref(),
        pred.as_os_str(),
        "--convention".as_ref(),
        "egoloc".as_ref(),
        "--json".as_ref(),
    ]);
    let ev: Value = serde_json::from_str(&ev).unwrap();
    let ev = ev.get("scores").unwrap_or(&ev);
    let m = &row["vq3d"];
    for k in ["total", "with_query_pose", "qwp", "succ", "succ_star"] {
        assert_eq!(m[k].as_f64(), ev[k].as_f64(), "summary {k} vs evaluate: {m} / {ev}");
    }
    assert_eq!(m["total"].as_f64(), Some(3.0), "{m}");
    assert!(m["qwp"].as_f64().unwrap() > 0.0, "COLMAP + registration posed no query frame: {m}");

    // A rerun continues: nothing is redone.
    let again = run(&["--resume"]);
    let reused: Vec<&str> =
        again["clips"][0]["reused"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    assert_eq!(reused, ["reconstruct", "register", "localize", "evaluate"], "{}", again["clips"][0]);
    assert_eq!(again["clips"][0]["vq3d"], *m);
}
