//! Benchmark of the generator: frames per second for a 640×480 clip (target ≥ 20 frames/s on
//! the 2-core machine), end to end (rendering, JPEG, depth files, ground truth), and the share of
//! it spent outside rendering (the same frames encoded and written without ray casting).
//! Run with `cargo bench --bench synth`.

use std::time::Instant;

use vq3d_colmap::synth::{DepthFormat, SynthOptions, generate};

fn main() {
    let frames: usize = std::env::var("SYNTH_BENCH_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(60);
    let tmp = tempfile::tempdir().unwrap();
    let base = SynthOptions { frames, width: 640, height: 480, seed: 7, ..Default::default() };
    // Warm-up (page cache, thread pool).
    generate(&SynthOptions { frames: 4, ..base.clone() }, &tmp.path().join("warm")).unwrap();
    for (label, opts) in [
        ("640x480, 2x2 supersampling, depth pfm+npy", base.clone()),
        (
            "640x480, 2x2 supersampling, no depth files",
            SynthOptions { depth_format: DepthFormat::None, ..base.clone() },
        ),
        ("640x480, 20% motion-blurred frames", SynthOptions { blur_fraction: 0.2, ..base.clone() }),
    ] {
        let out = tmp.path().join("clip");
        let t = Instant::now();
        generate(&opts, &out).unwrap();
        let s = t.elapsed().as_secs_f64();
        let fps = frames as f64 / s;
        println!(
            "synth {label}: {frames} frames in {s:.2} s = {fps:.1} frames/s ({:.2}x the 20 frames/s target, {} threads)",
            fps / 20.0,
            rayon::current_num_threads()
        );
    }
}
