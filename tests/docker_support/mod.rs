//! Shared by tests/docker.rs and tests/slurm.rs: a Docker engine for the test (the running one,
//! or a `dockerd` started here and stopped again on drop, also when an assertion fails), the
//! image built by `docker/build.sh` from the binary cargo built for the tests (a debug build, so
//! CI never pays for a release build), and the checks that no container outlives its run.
//! Without an engine the caller skips, unless `VQ3D_REQUIRE_DOCKER=1` (CI) makes that a failure.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The tag the tests build; not `vq3d-colmap`, so a user's own image is never replaced.
pub const IMAGE: &str = "vq3d-colmap:test";

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn required() -> bool {
    std::env::var("VQ3D_REQUIRE_DOCKER").is_ok_and(|v| v == "1")
}

/// `docker` with `args`; panics when the client cannot be started at all.
pub fn docker<I, S>(args: I) -> Output
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    Command::new("docker").args(args).stdin(Stdio::null()).output().expect("cannot start the docker client")
}

fn engine_answers() -> bool {
    Command::new("docker")
        .arg("info")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

fn have(cmd: &str) -> bool {
    Command::new("sh").arg("-c").arg(format!("command -v {cmd}")).output().is_ok_and(|o| o.status.success())
}

/// The Docker engine the test talks to. `dockerd` is `Some` when this test started it; then
/// drop stops it (SIGTERM, which also stops the containerd it started; SIGKILL after 30 s).
pub struct Engine {
    dockerd: Option<Child>,
    dir: tempfile::TempDir,
    /// Seconds spent starting `dockerd` (0 when one was already running).
    pub start_secs: f64,
}

impl Engine {
    /// The running engine, or one started here (root only); None (after a SKIP message) when
    /// there is none and `VQ3D_REQUIRE_DOCKER` is not 1.
    pub fn get(test: &str) -> Option<Engine> {
        let dir = tempfile::Builder::new().prefix("vq3d-dockerd-").tempdir().unwrap();
        let skip = |why: String| -> Option<Engine> {
            assert!(!required(), "{test}: a Docker engine is required (VQ3D_REQUIRE_DOCKER=1): {why}");
            eprintln!("SKIP {test}: {why}");
            None
        };
        if !have("docker") {
            return skip("no `docker` client on PATH (apt-get install docker.io)".into());
        }
        if engine_answers() {
            return Some(Engine { dockerd: None, dir, start_secs: 0.0 });
        }
        if !have("dockerd") {
            return skip("no engine answers and `dockerd` is not installed (apt-get install docker.io)".into());
        }
        if unsafe { libc::geteuid() } != 0 {
            return skip("no engine answers and starting `dockerd` needs root".into());
        }
        // The default socket and data-root (so that the base image and the build cache stay for
        // the next run); only the pid file is ours, so a stale one from a killed daemon never
        // stops this one from starting.
        let log = std::fs::File::create(dir.path().join("dockerd.log")).unwrap();
        let t0 = Instant::now();
        let child = Command::new("dockerd")
            .arg("--pidfile")
            .arg(dir.path().join("dockerd.pid"))
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .expect("cannot start dockerd");
        let mut engine = Engine { dockerd: Some(child), dir, start_secs: 0.0 };
        while !engine_answers() {
            let exited = engine.dockerd.as_mut().unwrap().try_wait().unwrap();
            assert!(
                exited.is_none() && t0.elapsed() < Duration::from_secs(120),
                "dockerd did not come up ({exited:?}); its log:\n{}",
                engine.log_tail()
            );
            std::thread::sleep(Duration::from_millis(200));
        }
        engine.start_secs = t0.elapsed().as_secs_f64();
        eprintln!("docker: started dockerd in {:.1} s", engine.start_secs);
        Some(engine)
    }

    fn log_tail(&self) -> String {
        let text = std::fs::read_to_string(self.dir.path().join("dockerd.log")).unwrap_or_default();
        let tail: Vec<&str> = text.lines().rev().take(30).collect();
        tail.into_iter().rev().collect::<Vec<_>>().join("\n")
    }
}

impl Drop for Engine {
    fn drop(&mut self) {
        if self.dockerd.is_some() && std::thread::panicking() {
            eprintln!("--- dockerd log (last lines)\n{}", self.log_tail());
        }
        let Some(child) = self.dockerd.as_mut() else { return };
        unsafe {
            libc::kill(child.id() as i32, libc::SIGTERM);
        }
        let t0 = Instant::now();
        loop {
            match child.try_wait() {
                Ok(Some(_)) => break,
                _ if t0.elapsed() > Duration::from_secs(30) => {
                    eprintln!("docker test: dockerd ignored SIGTERM for 30 s, killing it");
                    let _ = child.kill();
                    let _ = child.wait();
                    break;
                }
                _ => std::thread::sleep(Duration::from_millis(100)),
            }
        }
    }
}

/// Builds [`IMAGE`] with `docker/build.sh --binary <the test binary>` (which also makes the
/// local Debian base when debian:bookworm-slim cannot be pulled, and checks the image); returns
/// its output, which ends with the image's size.
pub fn build_image() -> String {
    let t0 = Instant::now();
    let out = Command::new("bash")
        .arg(repo().join("docker/build.sh"))
        .arg("--binary")
        .arg(env!("CARGO_BIN_EXE_vq3d-colmap"))
        .args(["--tag", IMAGE])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "docker/build.sh failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    eprintln!("{stdout}docker: build.sh took {:.1} s", t0.elapsed().as_secs_f64());
    stdout
}

/// Containers (running or stopped) carrying `label`.
pub fn containers_with_label(label: &str) -> Vec<String> {
    let out = docker(["ps", "-a", "-q", "--filter", &format!("label={label}")]);
    assert!(out.status.success(), "docker ps: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).split_whitespace().map(str::to_string).collect()
}

/// Host processes still in the cgroup of container `id` (read from /proc/*/cgroup, so this
/// also sees a process the engine lost track of).
pub fn processes_of_container(id: &str) -> Vec<u32> {
    let mut pids = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        if std::fs::read_to_string(e.path().join("cgroup")).is_ok_and(|c| c.contains(id)) {
            pids.push(pid);
        }
    }
    pids
}

/// Every file and folder under `dir` (itself included) with its owner, group and mode.
pub fn owners(dir: &Path) -> Vec<(PathBuf, u32, u32, u32)> {
    use std::os::unix::fs::MetadataExt;
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(p) = stack.pop() {
        let m = std::fs::symlink_metadata(&p).unwrap();
        if m.is_dir() {
            stack.extend(std::fs::read_dir(&p).unwrap().map(|e| e.unwrap().path()));
        }
        out.push((p, m.uid(), m.gid(), m.mode()));
    }
    out
}
