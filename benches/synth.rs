//! Benchmark of the generator: frames per second for a 640×480 clip (target ≥ 20 frames/s on
//! the 2-core machine), end to end (scene and textures, rendering, JPEG, depth files, ground
//! truth), for a few option sets. Besides wall-clock frames/s it prints the CPU seconds the
//! process used (all threads), and `frames / CPU s × cores`: the rate the same work gives when
//! the cores are not shared with other jobs (the wall-clock rate is only meaningful on an idle
//! machine). Run with `cargo bench --bench synth`; `SYNTH_BENCH_FRAMES` changes the length.

use std::time::Instant;

use vq3d_colmap::synth::scene::Scene;
use vq3d_colmap::synth::{DepthFormat, Intrinsics, SynthCameraModel, SynthOptions, generate};

/// CPU seconds (user + system) of this process so far, all threads.
fn cpu_s() -> f64 {
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    let s = |tv: libc::timeval| tv.tv_sec as f64 + tv.tv_usec as f64 * 1e-6;
    s(u.ru_utime) + s(u.ru_stime)
}

fn load() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .unwrap_or_default()
        .split_whitespace()
        .take(3)
        .collect::<Vec<_>>()
        .join(" ")
}

fn main() {
    let frames: usize = std::env::var("SYNTH_BENCH_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(60);
    let cores = rayon::current_num_threads();
    let tmp = tempfile::tempdir().unwrap();
    let base = SynthOptions { frames, width: 640, height: 480, seed: 7, ..Default::default() };
    // Warm-up (page cache, thread pool).
    generate(&SynthOptions { frames: 4, ..base.clone() }, &tmp.path().join("warm")).unwrap();
    println!("load average before: {}", load());
    // The fixed cost of a clip: the scene and its textures (what `generate` builds first).
    let cam = Intrinsics::for_size(SynthCameraModel::Pinhole, 640, 480);
    let (t, c) = (Instant::now(), cpu_s());
    let scene = Scene::generate(7, 1, 7, (cam.focal() as f32 * 0.8).clamp(120.0, 400.0));
    println!(
        "scene + textures ({} Mtexels): {:.2} s wall, {:.2} s CPU",
        scene.num_texels() as f64 / 1e6,
        t.elapsed().as_secs_f64(),
        cpu_s() - c
    );
    drop(scene);
    for (label, opts) in [
        ("640x480, 2x2 supersampling, depth pfm+npy", base.clone()),
        (
            "640x480, 2x2 supersampling, no depth files",
            SynthOptions { depth_format: DepthFormat::None, ..base.clone() },
        ),
        ("640x480, 20% motion-blurred frames", SynthOptions { blur_fraction: 0.2, ..base.clone() }),
    ] {
        let out = tmp.path().join("clip");
        let (t, c) = (Instant::now(), cpu_s());
        generate(&opts, &out).unwrap();
        let s = t.elapsed().as_secs_f64();
        let cpu = cpu_s() - c;
        let fps = frames as f64 / s;
        let fps_cpu = frames as f64 / cpu * cores as f64;
        println!(
            "synth {label}: {frames} frames in {s:.2} s = {fps:.1} frames/s wall ({:.2}x the 20 frames/s target); \
             {cpu:.2} s CPU = {fps_cpu:.1} frames/s on {cores} unshared cores ({:.2}x) [load {}]",
            fps / 20.0,
            fps_cpu / 20.0,
            load()
        );
        std::fs::remove_dir_all(&out).unwrap();
    }
}
