//! The Docker image, built and run for real (`image_runs_demo_and_batch_on_a_mounted_folder`):
//! `docker/build.sh` makes the image from the binary cargo built for these tests (on a Debian 12
//! base made with debootstrap when Docker Hub cannot be reached), then the container runs, as a
//! non-root user, `demo --quick` and a two-clip `batch` on mounted host folders; the outputs are
//! checked on the host, with their owners, and no container or process may outlive a run. A
//! missing engine skips it, or fails it under `VQ3D_REQUIRE_DOCKER=1` (as CI sets).
//!
//! Static checks of what the Dockerfile must do, whichever way it is built: every install step
//! goes through docker/install-deps.sh (which CI runs for real), the runtime stage is Debian
//! bookworm-slim (by default; a build argument) with the release binary and the COLMAP
//! profiles copied in, a non-root user, `vq3d-colmap` as entrypoint, the workspace as a volume,
//! headless Qt; that the scripts parse (`bash -n`), that docker/build.sh passes only build
//! arguments the Dockerfile declares, and that every path the Dockerfile copies exists.

mod common;
mod docker_support;

use docker_support::{Engine, IMAGE};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Instant;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Dockerfile instructions with line continuations joined and comments dropped.
fn instructions(text: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut cur = String::new();
    for line in text.lines() {
        let t = line.trim();
        if t.starts_with('#') || (t.is_empty() && cur.is_empty()) {
            continue;
        }
        if let Some(s) = t.strip_suffix('\\') {
            cur.push_str(s);
            cur.push(' ');
            continue;
        }
        cur.push_str(t);
        let (k, v) = cur.split_once(char::is_whitespace).unwrap_or((&cur, ""));
        out.push((k.to_uppercase(), v.trim().to_string()));
        cur.clear();
    }
    out
}

/// The `ARG NAME=default` lines before the first `FROM` (the ones a `FROM` may use).
fn global_args(ins: &[(String, String)]) -> HashMap<String, String> {
    ins.iter()
        .take_while(|(k, _)| k != "FROM")
        .filter(|(k, _)| k == "ARG")
        .filter_map(|(_, v)| v.split_once('=').map(|(n, d)| (n.to_string(), d.to_string())))
        .collect()
}

/// `FROM ${NAME} AS stage` with NAME replaced by its default.
fn resolve(from: &str, args: &HashMap<String, String>) -> String {
    let mut s = from.to_string();
    for (n, d) in args {
        s = s.replace(&format!("${{{n}}}"), d);
    }
    s
}

#[test]
fn dockerfile_uses_install_script_and_copies_binary_and_profiles() {
    let text = std::fs::read_to_string(repo().join("docker/Dockerfile")).unwrap();
    let ins = instructions(&text);
    let froms: Vec<usize> = ins.iter().enumerate().filter(|(_, (k, _))| k == "FROM").map(|(i, _)| i).collect();
    assert_eq!(froms.len(), 2, "multi-stage: a builder and a runtime");
    // The base images are build arguments whose defaults are the public images.
    let args = global_args(&ins);
    let builder = resolve(&ins[froms[0]].1, &args);
    assert!(builder.starts_with("rust:") && builder.ends_with("AS builder"), "{builder}");
    let runtime_from = resolve(&ins[froms[1]].1, &args);
    assert!(runtime_from.starts_with("debian:bookworm-slim"), "{runtime_from}");
    let (build, runtime) = ins.split_at(froms[1]);
    // By default (PREBUILT empty) the builder builds the release binary; with PREBUILT it takes
    // that file instead, into the same /out path the runtime copies from.
    assert!(build.iter().any(|(k, v)| k == "ARG" && v == "PREBUILT="), "PREBUILT must default to empty");
    let build_run: Vec<&String> = build.iter().filter(|(k, _)| k == "RUN").map(|(_, v)| v).collect();
    assert!(
        build_run.iter().any(|v| v.contains("cargo build --release")
            && v.contains("--locked")
            && v.contains("install -D -m 0755 target/release/vq3d-colmap /out/vq3d-colmap")
            && v.contains(r#"install -D -m 0755 "$PREBUILT" /out/vq3d-colmap"#)),
        "the builder builds the release binary (or takes PREBUILT): {build_run:?}"
    );
    assert!(!build.iter().any(|(k, v)| k == "RUN" && v.contains("apt-get")), "the builder installs nothing");
    // Packages only through the shared install script, never an ad-hoc apt-get install.
    let runs: Vec<&String> = runtime.iter().filter(|(k, _)| k == "RUN").map(|(_, v)| v).collect();
    assert!(runs.iter().any(|v| v.contains("install-deps.sh --runtime")), "{runs:?}");
    assert!(!text.contains("apt-get install"), "install steps belong in docker/install-deps.sh");
    assert!(
        runtime.iter().any(|(k, v)| k == "COPY" && v.starts_with("docker/install-deps.sh ")),
        "the script is copied into the image"
    );
    let copies: Vec<&String> = runtime.iter().filter(|(k, _)| k == "COPY").map(|(_, v)| v).collect();
    assert!(
        copies.iter().any(|v| v.starts_with("--from=builder") && v.contains("vq3d-colmap /usr/local/bin/vq3d-colmap")),
        "{copies:?}"
    );
    assert!(copies.iter().any(|v| v.starts_with("colmap-profiles/ ")), "{copies:?}");
    // Every context path copied exists (and the builder's `COPY . .` sees the manifest).
    for v in &copies {
        if v.starts_with("--from") {
            continue;
        }
        let src = v.split_whitespace().next().unwrap();
        assert!(repo().join(src).exists(), "COPY source {src} missing");
    }
    assert!(repo().join("Cargo.lock").exists(), "--locked needs Cargo.lock");
    let get = |key: &str| runtime.iter().filter(|(k, _)| k == key).map(|(_, v)| v.clone()).collect::<Vec<_>>();
    let user = get("USER");
    assert!(user.last().is_some_and(|u| u != "root" && u != "0"), "non-root user: {user:?}");
    assert!(runs.iter().any(|v| v.contains("useradd")));
    assert_eq!(get("ENTRYPOINT"), vec![r#"["vq3d-colmap"]"#.to_string()]);
    assert!(get("VOLUME").iter().any(|v| v.contains("/work")));
    assert!(get("ENV").iter().any(|v| v.contains("QT_QPA_PLATFORM=offscreen")));
}

#[test]
fn install_script_covers_runtime_and_ci_and_scripts_parse() {
    let script = std::fs::read_to_string(repo().join("docker/install-deps.sh")).unwrap();
    for pkg in ["colmap", "ffmpeg", "slurmctld", "slurmd", "slurm-client", "munge", "python3-numpy"] {
        assert!(script.contains(pkg), "install-deps.sh does not install {pkg}");
    }
    assert!(script.contains("--runtime"));
    let ci = std::fs::read_to_string(repo().join(".ci/run")).unwrap();
    assert!(ci.contains("docker/install-deps.sh"), "CI runs the same install script");
    // CI has an engine and fails the image tests without one; the image never installs Docker.
    assert!(ci.contains("docker/install-engine.sh") && ci.contains("VQ3D_REQUIRE_DOCKER=1"), "{ci}");
    assert!(!script.contains("docker.io") && !script.contains("debootstrap"), "the image must not install Docker");
    for s in [
        "docker/install-deps.sh",
        "docker/build.sh",
        "docker/install-engine.sh",
        "docker/slurm/array.sbatch",
        "docker/slurm/summary.sbatch",
        "docker/slurm/submit.sh",
    ] {
        let st = Command::new("bash").arg("-n").arg(repo().join(s)).status().unwrap();
        assert!(st.success(), "{s} does not parse");
    }
    let array = std::fs::read_to_string(repo().join("docker/slurm/array.sbatch")).unwrap();
    for needle in
        ["--index \"$SLURM_ARRAY_TASK_ID\"", "--threads-per-job \"${SLURM_CPUS_PER_TASK", "apptainer", "docker run"]
    {
        assert!(array.contains(needle), "array.sbatch lacks {needle}");
    }
    let submit = std::fs::read_to_string(repo().join("docker/slurm/submit.sh")).unwrap();
    assert!(submit.contains("--array=\"0-$((n - 1))\"") && submit.contains("afterany:"));
    assert!(Path::new(&repo().join("docker/slurm/summary.sbatch")).exists());
}

#[test]
fn build_script_passes_only_declared_build_args() {
    let ins = instructions(&std::fs::read_to_string(repo().join("docker/Dockerfile")).unwrap());
    let declared: Vec<String> =
        ins.iter().filter(|(k, _)| k == "ARG").map(|(_, v)| v.split('=').next().unwrap().to_string()).collect();
    let script = std::fs::read_to_string(repo().join("docker/build.sh")).unwrap();
    let passed: Vec<&str> = script
        .split("--build-arg ")
        .skip(1)
        .map(|rest| rest.trim_start_matches('"').split('=').next().unwrap())
        .collect();
    for a in ["BUILDER_IMAGE", "RUNTIME_IMAGE", "PREBUILT"] {
        assert!(passed.contains(&a), "build.sh does not pass {a}: {passed:?}");
    }
    for a in &passed {
        assert!(declared.iter().any(|d| d == a), "build.sh passes {a}, which docker/Dockerfile does not declare");
    }
    // The local base comes from Debian's own packages, and the image is checked and measured.
    for needle in ["debootstrap --variant=minbase bookworm", "import", "--binary", "image inspect -f '{{.Size}}'"] {
        assert!(script.contains(needle), "build.sh lacks {needle}");
    }
}

/// One `docker run --rm` of the image, labelled so that a leftover container would be found,
/// with `host` mounted on the workspace volume; checks afterwards that neither the container
/// nor any process of it is left.
fn run_container(label: &str, host: &Path, user: Option<&str>, args: &[&str]) -> Output {
    let cidfile = host.with_extension("cid");
    let _ = std::fs::remove_file(&cidfile);
    let mut cmd = Command::new("docker");
    cmd.args(["run", "--rm", "--label", label, "--cidfile"]).arg(&cidfile);
    cmd.arg("-v").arg(format!("{}:/work", host.display()));
    if let Some(u) = user {
        cmd.args(["--user", u]);
    }
    cmd.arg(IMAGE).args(args);
    let t0 = Instant::now();
    let out = cmd.output().expect("cannot start docker run");
    eprintln!("docker: `{}` took {:.1} s", args.join(" "), t0.elapsed().as_secs_f64());
    let cid = std::fs::read_to_string(&cidfile).expect("docker run wrote no container id");
    assert!(!cid.trim().is_empty());
    assert_eq!(docker_support::processes_of_container(cid.trim()), Vec::<u32>::new(), "processes left by {cid}");
    assert_eq!(docker_support::containers_with_label(label), Vec::<String>::new(), "containers left behind");
    std::fs::remove_file(&cidfile).unwrap();
    out
}

fn ok(out: &Output, what: &str) -> String {
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{what} failed ({}):\n{stdout}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// Every path under `dir` belongs to `uid:gid`, and its owner can read and write it (and
/// enter it, for folders): the host user owning `dir` can use, move and delete all of it.
fn assert_owned(dir: &Path, uid: u32, gid: u32) -> usize {
    let all = docker_support::owners(dir);
    for (p, u, g, mode) in &all {
        assert_eq!((*u, *g), (uid, gid), "{} is owned by {u}:{g}, not {uid}:{gid}", p.display());
        let need = if p.is_dir() { 0o700 } else { 0o600 };
        assert_eq!(mode & need, need, "{}: mode {:o} is not usable by its owner", p.display(), mode & 0o7777);
    }
    all.len()
}

fn chown_tree(dir: &Path, owner: &str) {
    let st = Command::new("chown").arg("-R").arg(owner).arg(dir).status().unwrap();
    assert!(st.success(), "chown -R {owner} {}", dir.display());
}

#[test]
fn image_runs_demo_and_batch_on_a_mounted_folder() {
    let test = "image_runs_demo_and_batch_on_a_mounted_folder";
    let t_all = Instant::now();
    let Some(engine) = Engine::get(test) else { return };
    let build = docker_support::build_image();
    assert!(build.contains("check ok") && build.contains(&format!("image {IMAGE}: ")), "{build}");
    assert!(build.contains("; pycolmap 4.2.1"), "the image's pycolmap: {build}");
    let label = format!("vq3d-colmap-test={}", std::process::id());
    let euid = unsafe { libc::geteuid() };
    let work = tempfile::Builder::new().prefix("vq3d-docker-").tempdir().unwrap();

    // 1. The image's own user (vq3d, uid 1000) on a folder that uid 1000 owns on the host, as
    // on a workstation whose first user is uid 1000. (Run by a non-root user, who cannot give a
    // folder to uid 1000: as that user, through --user.)
    let demo_host = work.path().join("demo-host");
    std::fs::create_dir(&demo_host).unwrap();
    let (demo_uid, demo_gid, demo_user) = match euid {
        0 => {
            chown_tree(&demo_host, "1000:1000");
            (1000, 1000, None)
        }
        _ => (euid, unsafe { libc::getegid() }, Some(format!("{euid}:{}", unsafe { libc::getegid() }))),
    };
    let out = run_container(&label, &demo_host, demo_user.as_deref(), &["demo", "--quick", "--out", "demo"]);
    let stdout = ok(&out, "demo --quick in the container");
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(demo_host.join("demo/results.json")).unwrap()).unwrap();
    let rows = results["rows"].as_array().unwrap();
    let row = |name: &str| rows.iter().find(|r| r["name"] == name).unwrap_or_else(|| panic!("no row {name}"));
    let qwp = |name: &str| row(name)["scores"]["qwp"].as_f64().unwrap_or_else(|| panic!("no QwP in {name}"));
    let (base, colmap) = (qwp("Baseline poses only"), qwp("COLMAP + registration"));
    assert!(colmap > 0.0 && colmap >= 2.0 * base, "QwP: COLMAP + registration {colmap} vs baseline {base}");
    // The printed table is the one in results.json, and every row's predictions are on the host.
    for r in rows {
        let name = r["name"].as_str().unwrap();
        let cell = format!("| {name} | ");
        let line = stdout.lines().find(|l| l.starts_with(&cell)).unwrap_or_else(|| panic!("no row {name}:\n{stdout}"));
        let q = r["scores"]["qwp"].as_f64().map_or("–".to_string(), |v| format!("{v:.1}"));
        assert_eq!(line.split(" | ").nth(5), Some(q.as_str()), "QwP of {name} in {line}");
        let pred = Path::new(r["results"].as_str().unwrap());
        let on_host = demo_host.join(pred.strip_prefix("/work").unwrap_or(pred));
        assert!(on_host.is_file(), "{name}: {} is not on the host", on_host.display());
    }
    assert!(demo_host.join("demo/report.html").is_file());
    let n = assert_owned(&demo_host, demo_uid, demo_gid);
    eprintln!("docker: demo wrote {n} paths, all {demo_uid}:{demo_gid}; QwP {colmap:.1} vs baseline {base:.1}");

    // 2. An arbitrary user through --user (as the Slurm scripts run it): the host user, or,
    // when the test runs as root, a uid the image does not know, like a cluster user's.
    let (uid, gid) = if euid == 0 { (4242, 4242) } else { (euid, unsafe { libc::getegid() }) };
    let batch_host = work.path().join("batch-host");
    let mut manifest = String::from("[defaults]\nprofile = \"fast\"\nstages = [\"reconstruct\"]\n");
    // The Slurm test's two clips (shared cache). Not tests/batch.rs's seed 32: with one thread
    // per clip COLMAP registered only 42-58% of its frames in 3 of 9 runs here.
    for (i, (key, seed)) in [("batch_s1", 21), ("batch_s2", 22)].into_iter().enumerate() {
        let clip = common::batch_clip(key, seed);
        let images = batch_host.join(format!("clips/d{i}"));
        std::fs::create_dir_all(&images).unwrap();
        for e in std::fs::read_dir(clip.join("images")).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), images.join(e.file_name())).unwrap();
        }
        manifest += &format!("[[clip]]\nid = \"d{i}\"\nimages = \"clips/d{i}\"\n");
        // The first clip on the image's COLMAP 3.8 binary; the second on the default engine,
        // which in the image (it carries the venv) is pycolmap 4.2.1.
        if i == 0 {
            manifest += "engine = \"colmap\"\n";
        }
    }
    std::fs::write(batch_host.join("clips.toml"), manifest).unwrap();
    if euid == 0 {
        chown_tree(&batch_host, &format!("{uid}:{gid}"));
    }
    let user = format!("{uid}:{gid}");
    let out = run_container(
        &label,
        &batch_host,
        Some(&user),
        &["batch", "clips.toml", "--out", "runs", "--jobs", "2", "--threads-per-job", "1"],
    );
    ok(&out, "batch in the container");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(batch_host.join("runs/summary.json")).unwrap()).unwrap();
    let rows = s["clips"].as_array().unwrap();
    assert_eq!(rows.len(), 2, "{s:#}");
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r["id"], format!("d{i}"));
        assert_eq!(r["status"], "ok", "{r:#}");
        let frac = r["registered_fraction"].as_f64().unwrap();
        assert!(frac >= 0.8, "clip d{i}: registered fraction {frac}");
    }
    for (i, engine) in [(0, "colmap"), (1, "pycolmap")] {
        let r: serde_json::Value =
            serde_json::from_slice(&std::fs::read(batch_host.join(format!("runs/d{i}/report.json"))).unwrap()).unwrap();
        assert_eq!(r["engine"], engine, "clip d{i}");
        if i == 1 {
            let why = r["engine_reason"].as_str().unwrap_or_default();
            assert!(why.starts_with("auto: pycolmap 4.2.1"), "clip d1: engine_reason {why:?}");
        }
    }
    for f in ["summary.csv", "summary.md"] {
        let text = std::fs::read_to_string(batch_host.join("runs").join(f)).unwrap();
        assert!(text.contains("d0") && text.contains("d1"), "{f}:\n{text}");
    }
    let n = assert_owned(&batch_host, uid, gid);
    eprintln!("docker: batch wrote {n} paths, all {uid}:{gid}");
    drop(engine);
    eprintln!("docker: the whole test took {:.1} s", t_all.elapsed().as_secs_f64());
}
