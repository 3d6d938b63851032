//! Benchmark: 10,000 frames in 20 sub-models (synthetic, each in its own random similarity
//! frame) registered to Ego4D-like reference poses (15% coverage in runs, 5 cm / 1° noise, 20%
//! gross outliers) by `register::register`, against `colmap model_aligner` (3.8,
//! `--robust_alignment 1 --robust_alignment_max_error`) on the same sub-models and the same
//! reference centres, timed and its error against the ground truth measured in the same run.
//!
//! `cargo bench --bench register` (needs `colmap` on PATH for the comparison half).

#[path = "../tests/register_support/mod.rs"]
mod register_support;

use std::process::Command;
use std::time::Instant;

use register_support::*;
use vq3d_colmap::colmap::model::{read_model, write_model_bin};
use vq3d_colmap::geometry::robust::{mean, median};
use vq3d_colmap::register::{FrameIndex, Reference, ReferenceKind, RegisterOptions, register, write_outputs};

/// CPU seconds of this process (`who = RUSAGE_SELF`) or of its finished children.
fn cpu_seconds(who: i32) -> f64 {
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage only writes into the struct we pass.
    unsafe { libc::getrusage(who, &mut u) };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(u.ru_utime) + tv(u.ru_stime)
}

fn main() {
    let n = 10_000;
    let k = 20;
    // 10,000 frames at 30 fps ≈ 5.5 minutes of walking: 20 laps of the room (≈ 320 m).
    let gt = trajectory_laps(n, 2024, 20.0);
    let cuts: Vec<usize> = (1..k).map(|i| i * n / k).collect();
    let mut rng = vq3d_colmap::geometry::ransac::SplitMix64::new(7);
    let scales: Vec<f64> = (0..k).map(|_| 0.1 + 5.0 * rng.unit()).collect();
    let (models, _) = submodels(&gt, &cuts, &scales, 2025);
    let spec = RefSpec { coverage: 0.15, run_len: (5, 30), noise_m: 0.05, noise_deg: 1.0, outliers: 0.2 };
    let (table, _) = reference(&gt, &spec, 2026);
    let reference = Reference::from_table(&table, ReferenceKind::Npy, std::path::Path::new("bench"));
    let opts = RegisterOptions::default();

    // Ours: best of 5 runs of the registration itself, plus one run of writing every output.
    let mut times = Vec::new();
    let mut cpu = Vec::new();
    let mut reg = None;
    for _ in 0..5 {
        let (t, c) = (Instant::now(), cpu_seconds(libc::RUSAGE_SELF));
        let r = register(&models, &reference, &FrameIndex::new(), &opts).unwrap();
        times.push(t.elapsed().as_secs_f64());
        cpu.push(cpu_seconds(libc::RUSAGE_SELF) - c);
        reg = Some(r);
    }
    let reg = reg.unwrap();
    let ours_t = times.iter().cloned().fold(f64::INFINITY, f64::min);
    let out = tempfile::tempdir().unwrap();
    let t = Instant::now();
    write_outputs(&reg, &models, out.path(), "bench").unwrap();
    let write_t = t.elapsed().as_secs_f64();
    let mut ours_err = Vec::new();
    for res in reg.submodels.iter().filter(|r| r.registered) {
        let s = res.world_from_model.unwrap();
        for im in models[res.index].1.images.values() {
            let f = vq3d_colmap::poses::frame_index_from_name(&im.name).unwrap();
            ours_err.push(pose_error(&s.transform_cam_from(&im.cam_from_world), &gt[f]).0);
        }
    }
    println!(
        "register (sim3): {n} frames, {k} sub-models, {} reference poses: {:.1} ms wall (best of 5; median {:.1} ms), {:.1} ms CPU (median), writing outputs {:.1} ms",
        reference.len(),
        ours_t * 1e3,
        median(&times).unwrap() * 1e3,
        median(&cpu).unwrap() * 1e3,
        write_t * 1e3
    );
    println!(
        "  registered {}/{k}, frame centre error vs truth over {} frames: RMSE {:.4} m, mean {:.4} m, median {:.4} m",
        reg.num_registered,
        ours_err.len(),
        rms(&ours_err),
        mean(&ours_err).unwrap_or(f64::NAN),
        median(&ours_err).unwrap_or(f64::NAN)
    );

    if !Command::new("colmap").arg("-h").output().is_ok_and(|o| !o.stdout.is_empty()) {
        println!("colmap not on PATH: model_aligner comparison skipped");
        return;
    }
    // The same input for model_aligner: each sub-model as a model folder, the reference centres
    // as `name X Y Z`.
    let work = tempfile::tempdir().unwrap();
    let geo = work.path().join("ref.txt");
    let mut lines = String::new();
    for (f, p) in table.frames.iter().enumerate() {
        if let Some(p) = p {
            let c = p.cam_from_world.center();
            lines.push_str(&format!("frame_{f:06}.jpg {} {} {}\n", c.x, c.y, c.z));
        }
    }
    std::fs::write(&geo, lines).unwrap();
    for (name, rec) in &models {
        write_model_bin(rec, &work.path().join("in").join(name)).unwrap();
    }
    let (t, c) = (Instant::now(), cpu_seconds(libc::RUSAGE_CHILDREN));
    let mut aligner_err = Vec::new();
    let mut aligned = 0;
    for (name, _) in &models {
        let outp = work.path().join("out").join(name);
        std::fs::create_dir_all(&outp).unwrap();
        let o = Command::new("colmap")
            .args(["model_aligner", "--input_path"])
            .arg(work.path().join("in").join(name))
            .arg("--output_path")
            .arg(&outp)
            .arg("--ref_images_path")
            .arg(&geo)
            .args(["--ref_is_gps", "0", "--robust_alignment", "1", "--robust_alignment_max_error"])
            .arg(opts.max_error.to_string())
            .output()
            .unwrap();
        if !o.status.success() {
            continue;
        }
        let Ok(rec) = read_model(&outp) else { continue };
        aligned += 1;
        for im in rec.images.values() {
            let f = vq3d_colmap::poses::frame_index_from_name(&im.name).unwrap();
            aligner_err.push(pose_error(&im.cam_from_world, &gt[f]).0);
        }
    }
    let aligner_t = t.elapsed().as_secs_f64();
    let aligner_cpu = cpu_seconds(libc::RUSAGE_CHILDREN) - c;
    println!(
        "colmap model_aligner (robust, max error {} m), {k} runs: {:.1} ms wall, {:.1} ms CPU, aligned {aligned}/{k}",
        opts.max_error,
        aligner_t * 1e3,
        aligner_cpu * 1e3
    );
    println!(
        "  frame centre error vs truth over {} frames: RMSE {:.4} m, mean {:.4} m, median {:.4} m",
        aligner_err.len(),
        rms(&aligner_err),
        mean(&aligner_err).unwrap_or(f64::NAN),
        median(&aligner_err).unwrap_or(f64::NAN)
    );
    println!(
        "ratio: model_aligner / register: wall {:.1}x, CPU {:.1}x; RMSE {:.2}",
        aligner_t / ours_t,
        aligner_cpu / median(&cpu).unwrap(),
        rms(&aligner_err) / rms(&ours_err)
    );
}
