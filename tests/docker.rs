//! The Dockerfile cannot be built here (no Docker engine): check what it must do instead. Every
//! install step goes through docker/install-deps.sh (which CI runs for real), the runtime stage
//! is Debian bookworm-slim with the release binary and the COLMAP profiles copied in, a
//! non-root user, `vq3d-colmap` as entrypoint, the workspace as a volume, headless Qt. Also
//! that the scripts parse (`bash -n`) and that every path the Dockerfile copies exists.

use std::path::{Path, PathBuf};
use std::process::Command;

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

#[test]
fn dockerfile_uses_install_script_and_copies_binary_and_profiles() {
    let text = std::fs::read_to_string(repo().join("docker/Dockerfile")).unwrap();
    let ins = instructions(&text);
    let froms: Vec<usize> = ins.iter().enumerate().filter(|(_, (k, _))| k == "FROM").map(|(i, _)| i).collect();
    assert_eq!(froms.len(), 2, "multi-stage: a builder and a runtime");
    let builder = &ins[froms[0]].1;
    assert!(builder.starts_with("rust:") && builder.ends_with("AS builder"), "{builder}");
    assert!(ins[froms[1]].1.starts_with("debian:bookworm-slim"), "{}", ins[froms[1]].1);
    let (build, runtime) = ins.split_at(froms[1]);
    assert!(
        build.iter().any(|(k, v)| k == "RUN" && v.contains("cargo build --release") && v.contains("--locked")),
        "the builder builds the release binary"
    );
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
    for s in
        ["docker/install-deps.sh", "docker/slurm/array.sbatch", "docker/slurm/summary.sbatch", "docker/slurm/submit.sh"]
    {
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
