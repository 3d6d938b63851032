//! Benchmark: 4 small synthetic clips through `batch` (real COLMAP, `fast` profile), once with
//! `--jobs 2 --threads-per-job 1` and once with `--jobs 1 --threads-per-job 2`, in the same run
//! on the same machine. Prints both wall times and their ratio: which split of the cores is
//! faster here, and by how much.
//!
//!   cargo bench --bench batch            (VQ3D_BENCH_FRAMES=N to change the clip length)

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

fn bin() -> PathBuf {
    // cargo bench builds the binary next to the bench's own deps folder.
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap().parent().unwrap();
    for cand in [dir.join("vq3d-colmap"), dir.join("release/vq3d-colmap")] {
        if cand.is_file() {
            return cand;
        }
    }
    panic!("vq3d-colmap binary not found next to {}", exe.display());
}

fn run(args: &[&std::ffi::OsStr]) -> std::process::Output {
    let out = Command::new(bin()).args(args).output().unwrap();
    assert!(out.status.success(), "vq3d-colmap {args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    out
}

fn batch(manifest: &Path, out: &Path, jobs: usize, threads: usize) -> f64 {
    let t0 = Instant::now();
    let j = jobs.to_string();
    let t = threads.to_string();
    run(&[
        "batch".as_ref(),
        manifest.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
        "--jobs".as_ref(),
        j.as_ref(),
        "--threads-per-job".as_ref(),
        t.as_ref(),
    ]);
    t0.elapsed().as_secs_f64()
}

fn main() {
    if Command::new("colmap").arg("-h").output().is_err() {
        eprintln!("SKIP batch bench: colmap not found");
        return;
    }
    let frames = std::env::var("VQ3D_BENCH_FRAMES").unwrap_or_else(|_| "30".into());
    let work = tempfile::Builder::new().prefix("vq3d-bench-batch-").tempdir().unwrap();
    let mut manifest = String::from("[defaults]\nprofile = \"fast\"\nstages = [\"reconstruct\"]\n");
    for seed in 1..=4 {
        let clip = work.path().join(format!("clip{seed}"));
        let s = seed.to_string();
        run(&[
            "synth".as_ref(),
            "--out".as_ref(),
            clip.as_os_str(),
            "--frames".as_ref(),
            frames.as_ref(),
            "--width".as_ref(),
            "320".as_ref(),
            "--height".as_ref(),
            "240".as_ref(),
            "--seed".as_ref(),
            s.as_ref(),
        ]);
        manifest += &format!("[[clip]]\nid = \"clip{seed}\"\nimages = \"{}\"\n", clip.join("images").display());
    }
    let m = work.path().join("bench.toml");
    std::fs::write(&m, manifest).unwrap();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!("batch bench: 4 clips × {frames} frames at 320×240, profile fast, {cores} cores");
    let a = batch(&m, &work.path().join("j2t1"), 2, 1);
    println!("  --jobs 2 --threads-per-job 1: {a:.1} s");
    let b = batch(&m, &work.path().join("j1t2"), 1, 2);
    println!("  --jobs 1 --threads-per-job 2: {b:.1} s");
    let ratio = b / a;
    let faster = if ratio > 1.0 { "--jobs 2 --threads-per-job 1" } else { "--jobs 1 --threads-per-job 2" };
    println!(
        "  ratio (jobs1×threads2 / jobs2×threads1) = {ratio:.3}: {faster} is faster by {:.1}%",
        (ratio.max(1.0 / ratio) - 1.0) * 100.0
    );
    for (name, dir) in [("j2t1", "j2t1"), ("j1t2", "j1t2")] {
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(work.path().join(dir).join("summary.json")).unwrap())
                .unwrap();
        let fr: Vec<String> = s["clips"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| format!("{:.2}", r["registered_fraction"].as_f64().unwrap_or(f64::NAN)))
            .collect();
        println!("  {name}: registered fraction per clip {}", fr.join(" "));
    }
}
