//! Benchmark: reading + writing a large binary COLMAP model, ours against
//! `colmap model_converter --output_type BIN` on the same files, in the same run.
//!
//! `cargo bench --bench model_io` (release). Generates 2,000 images × 1,500 observations and
//! 1,000,000 points (≈ 147 MB), then alternates COLMAP and our side (each in its own process,
//! three runs each), and prints the time ratio (target ≤ 0.5) and our peak memory (the child's
//! VmHWM) against the size of the files (target ≤ 1.5×). Env: `VQ3D_BENCH_IMAGES`,
//! `VQ3D_BENCH_OBS`, `VQ3D_BENCH_POINTS`, `VQ3D_BENCH_RUNS` to change the size.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use vq3d_colmap::colmap::model::random::{RandomModel, random_reconstruction};
use vq3d_colmap::colmap::model::{read_model, write_model_bin};

const CHILD: &str = "VQ3D_BENCH_CHILD";

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn vm_hwm_kib() -> u64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    s.lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

fn dir_size(dir: &Path) -> u64 {
    std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().metadata().unwrap().len()).sum()
}

/// Our side, run in a child process: read `input`, write `output`.
fn child(input: &Path, output: &Path) {
    let t = Instant::now();
    let rec = read_model(input).expect("read");
    let t_read = t.elapsed().as_secs_f64();
    write_model_bin(&rec, output).expect("write");
    // The parent reads this line: in-process seconds and the peak RSS measured after exec.
    println!("{t_read} {} {}", t.elapsed().as_secs_f64(), vm_hwm_kib());
}

/// Runs `cmd` and returns (wall seconds, CPU seconds = user + sys, max RSS KiB) from wait4.
#[allow(clippy::zombie_processes)] // reaped by wait4 below, which also gives the rusage
fn measure(mut cmd: Command) -> (f64, f64, u64, String) {
    let t = Instant::now();
    let mut child =
        cmd.stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::inherit()).spawn().expect("start process");
    let mut stdout = String::new();
    std::io::Read::read_to_string(child.stdout.as_mut().unwrap(), &mut stdout).unwrap();
    let mut status = 0;
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let pid = unsafe { libc::wait4(child.id() as libc::pid_t, &mut status, 0, &mut usage) };
    let wall = t.elapsed().as_secs_f64();
    assert!(pid > 0 && libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0, "{cmd:?} failed");
    let secs = |tv: libc::timeval| tv.tv_sec as f64 + tv.tv_usec as f64 * 1e-6;
    (wall, secs(usage.ru_utime) + secs(usage.ru_stime), usage.ru_maxrss as u64, stdout)
}

/// (wall s, CPU s, peak RSS KiB from the child's own VmHWM, in-process read+write s).
fn run_ours(exe: &Path, input: &Path, output: &Path) -> (f64, f64, u64, f64) {
    let mut cmd = Command::new(exe);
    cmd.env(CHILD, "1").arg(input).arg(output);
    let (wall, cpu, _, out) = measure(cmd);
    let v: Vec<f64> = out.split_whitespace().map(|x| x.parse().unwrap()).collect();
    (wall, cpu, v[2] as u64, v[1])
}

fn run_colmap(input: &Path, output: &Path) -> (f64, f64, u64) {
    let mut cmd = Command::new("colmap");
    cmd.args(["model_converter", "--input_path"])
        .arg(input)
        .arg("--output_path")
        .arg(output)
        .args(["--output_type", "BIN"]);
    let (wall, cpu, rss, _) = measure(cmd);
    (wall, cpu, rss)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if std::env::var_os(CHILD).is_some() {
        child(Path::new(&args[1]), Path::new(&args[2]));
        return;
    }
    if Command::new("colmap").arg("-h").output().is_err() {
        eprintln!("model_io bench: colmap not found on PATH, nothing to compare against");
        return;
    }
    let images = env_usize("VQ3D_BENCH_IMAGES", 2000);
    let obs = env_usize("VQ3D_BENCH_OBS", 1500);
    let points = env_usize("VQ3D_BENCH_POINTS", 1_000_000);
    let runs = env_usize("VQ3D_BENCH_RUNS", 3);
    let tmp = tempfile::tempdir().unwrap();
    let input: PathBuf = tmp.path().join("input");
    let t = Instant::now();
    let rec = random_reconstruction(&RandomModel {
        seed: 2024,
        cameras: 1,
        images,
        points2d_per_image: obs,
        points3d: points,
        unmatched_fraction: 0.0,
        all_camera_models: false,
    });
    write_model_bin(&rec, &input).unwrap();
    if let Some(keep) = std::env::var_os("VQ3D_BENCH_KEEP") {
        // Keep a copy of the input for profiling the child side by hand.
        write_model_bin(&rec, Path::new(&keep)).unwrap();
    }
    let observations = rec.num_observations();
    drop(rec);
    let size = dir_size(&input);
    println!(
        "model: {images} images × {obs} observations ({observations} total), {points} points; files {:.1} MB (generated in {:.1} s)",
        size as f64 / 1e6,
        t.elapsed().as_secs_f64()
    );
    let exe = std::env::current_exe().unwrap();
    let (mut ours, mut ours_cpu, mut theirs, mut theirs_cpu) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut our_rss, mut their_rss) = (0u64, 0u64);
    for k in 0..runs {
        let (c_out, o_out) = (tmp.path().join(format!("colmap_{k}")), tmp.path().join(format!("ours_{k}")));
        std::fs::create_dir_all(&c_out).unwrap();
        let (ct, ccpu, crss) = run_colmap(&input, &c_out);
        let (ot, ocpu, orss, oin) = run_ours(&exe, &input, &o_out);
        println!(
            "run {k}: colmap {ct:.3} s wall, {ccpu:.3} s CPU, {:.0} MB max RSS | ours {ot:.3} s wall ({oin:.3} s in-process), {ocpu:.3} s CPU, {:.0} MB VmHWM",
            crss as f64 / 1024.0,
            orss as f64 / 1024.0
        );
        theirs.push(ct);
        theirs_cpu.push(ccpu);
        ours.push(ot);
        ours_cpu.push(ocpu);
        our_rss = our_rss.max(orss);
        their_rss = their_rss.max(crss);
        if k == 0 {
            // Same content both ways (COLMAP writes its own record order, so compare values).
            let (a, b) = (read_model(&c_out).unwrap(), read_model(&o_out).unwrap());
            assert!(a == b, "COLMAP's and our output differ");
            println!("outputs: identical reconstructions ({} / {} bytes)", dir_size(&c_out), dir_size(&o_out));
        }
        std::fs::remove_dir_all(&c_out).unwrap();
        std::fs::remove_dir_all(&o_out).unwrap();
    }
    let (o, c) = (median(&mut ours), median(&mut theirs));
    let (ocpu, ccpu) = (median(&mut ours_cpu), median(&mut theirs_cpu));
    let mem_ratio = our_rss as f64 * 1024.0 / size as f64;
    println!(
        "median read+write: ours {o:.3} s wall / {ocpu:.3} s CPU; colmap model_converter {c:.3} s wall / {ccpu:.3} s CPU"
    );
    println!(
        "time ratio ours/colmap: {:.3} wall, {:.3} CPU (target ≤ 0.5) {}",
        o / c,
        ocpu / ccpu,
        if o / c <= 0.5 { "OK" } else { "MISSED" }
    );
    println!(
        "peak memory: ours {:.0} MB = {mem_ratio:.2}× the files (target ≤ 1.5) {}; colmap {:.0} MB = {:.2}×",
        our_rss as f64 / 1024.0,
        if mem_ratio <= 1.5 { "OK" } else { "MISSED" },
        their_rss as f64 / 1024.0,
        their_rss as f64 * 1024.0 / size as f64
    );
}
