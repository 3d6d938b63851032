//! Benchmark of chunked mapping against the single mapper and COLMAP's `hierarchical_mapper`
//! (real COLMAP 3.8, one run: `cargo bench --bench chunked`). For each clip size
//! (`VQ3D_BENCH_FRAMES`, default `480,960,1920`): a synthetic 320×240 clip, features and
//! sequential matching once with `fast`'s settings (`--chunk-prepare`), then the mapping stage
//! alone on copies of that one database:
//! - `single`: one `colmap mapper` with the method's (egoloc) mapper flags;
//! - `chunked`: the `long` profile's windows (its `[chunking]` and its `[mapper]` schedule in each
//!   window), merge and final BA included;
//! - `hier-default`: `colmap hierarchical_mapper` with its defaults (leaves of 500), 2 workers;
//! - `hier-leaves`: `hierarchical_mapper` with leaves of the stretch a window covers (its
//!   keyframes times the stride) and its overlap.
//!
//! Order: every size's clip and database first, then the chunked rows of every size back to
//! back (`VQ3D_BENCH_REPEAT=R` times, round after round: default 1), then the baselines size by
//! size. Why: the growth target is the ratio of two chunked rows, and the same work has run a
//! fifth slower on this machine an hour later (`VQ3D_BENCH_REPEAT=2`), so they run minutes apart, not
//! with an 18-minute single mapper between them.
//!
//! Each row: wall seconds of mapping, registered fraction, sub-models, centre RMSE after a
//! similarity per sub-model (mm and % of the path). Then the ratios the issue asks for:
//! chunked / single, chunked / the better hierarchical run, chunked growth per doubling (with
//! repeats: of each row's median run, and round by round).
//! A single mapper longer than `VQ3D_BENCH_SINGLE_LIMIT_S` (default 7200) is stopped and
//! reported as a lower bound. `VQ3D_BENCH_SKIP` (e.g. `hier-default@1920,single@1920`) leaves
//! rows out, for a run without the hours the largest size takes. Prints `uptime` before
//! and after. `VQ3D_BENCH_VARIANTS` adds chunked rows with more mapper options in the windows
//! (`name:Mapper.opt=value;…`, comma-separated; rows `chunked-name`; `register_leftovers=false`
//! turns leftover registration off, e.g. `noleft:register_leftovers=false`; `stride=2` maps
//! every second frame in the windows, `--chunk-stride 2`; `frames=60;overlap=15` change the
//! windows' size). `VQ3D_BENCH_EXACT=1` matches with
//! `--exact-matching` (the same database on every run, and 0.1× the matcher's time at these
//! settings); `VQ3D_BENCH_MATCH_OVERLAP=10` matches with egoloc's and `long`'s sequential overlap
//! instead of `fast`'s 5 (use another `VQ3D_BENCH_DIR`: the databases differ).
//! `VQ3D_BENCH_ENGINE=pycolmap` runs the same rows on pycolmap 4.2.1 (its features, matching,
//! single mapper and chunked windows; the `hierarchical_mapper` rows are 3.8's and left out), in
//! `VQ3D_BENCH_DIR/pycolmap/`.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use vq3d_colmap::colmap::profile::Profile;
use vq3d_colmap::pipeline::reconstruct::frames::map_image_folder;
use vq3d_colmap::pipeline::reconstruct::ground_truth::{GroundTruth, compare_to_ground_truth};
use vq3d_colmap::pipeline::reconstruct::{ReconstructOptions, ReconstructReport, reconstruct};
use vq3d_colmap::synth::{SynthOptions, generate};

/// `fast`'s extraction and matching with egoloc's mapper: the database is `fast`'s, the
/// mapper flags the method's.
const PROFILE: &str = r#"
description = "bench: fast features and matching, egoloc mapper"
matcher = "sequential"
[feature_extractor]
SiftExtraction.max_num_features = 1536
SiftExtraction.max_image_size = 640
[matching]
SiftMatching.max_num_matches = 4096
[sequential_matcher]
SequentialMatching.overlap = 5
SequentialMatching.quadratic_overlap = 1
[mapper]
Mapper.ba_global_max_num_iterations = 30
Mapper.ba_global_images_ratio = 1.4
Mapper.ba_global_max_refinements = 3
Mapper.ba_global_points_freq = 200000
"#;

/// A sub-model within this centre RMSE of the truth (after its own similarity) is usable;
/// the bent ones seen in these clips are 0.3–1 m, the others 2–40 mm.
const GOOD_MODEL_M: f64 = 0.05;

const EGOLOC_MAPPER: [(&str, &str); 4] = [
    ("Mapper.ba_global_max_num_iterations", "30"),
    ("Mapper.ba_global_images_ratio", "1.4"),
    ("Mapper.ba_global_max_refinements", "3"),
    ("Mapper.ba_global_points_freq", "200000"),
];

fn uptime() -> String {
    std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim().to_string()
}

fn copy_ws(from: &Path, to: &Path) {
    let _ = std::fs::remove_dir_all(to);
    std::fs::create_dir_all(to).unwrap();
    for f in ["database.db", "manifest.json", "frames.json", "image_list.txt"] {
        if from.join(f).exists() {
            std::fs::copy(from.join(f), to.join(f)).unwrap();
        }
    }
}

struct Row {
    frames: usize,
    method: String,
    /// Which of `VQ3D_BENCH_REPEAT`'s runs of a chunked row (0 for the rest).
    run: usize,
    wall_s: f64,
    lower_bound: bool,
    registered: f64,
    submodels: usize,
    rmse_mm: Option<f64>,
    rmse_pct: Option<f64>,
    /// Fraction of the clip's frames in sub-models whose own centre RMSE is at most
    /// `GOOD_MODEL_M`: registered and usable (a bent sub-model counts as registered above).
    good: f64,
}

/// A row for the model in `sparse`, mapped in `wall_s`: registered fraction, sub-models and
/// centre RMSE against the truth.
fn measured(frames: usize, method: &str, wall_s: f64, sparse: &Path, images: &Path, gt: &GroundTruth) -> Row {
    let map = map_image_folder(images, 1).unwrap();
    let stats = vq3d_colmap::pipeline::reconstruct::stats::model_stats(sparse, map.frames.len()).unwrap();
    let g = compare_to_ground_truth(sparse, &map, gt).unwrap();
    Row {
        frames,
        method: method.to_string(),
        run: 0,
        wall_s,
        lower_bound: false,
        registered: stats.fraction_posed,
        submodels: stats.sub_models.len(),
        rmse_mm: g.centre_rmse.map(|r| r * 1000.0),
        rmse_pct: g.centre_rmse_fraction_of_path.map(|f| f * 100.0),
        good: good_frames(sparse, &g) as f64 / frames as f64,
    }
}

/// Distinct frames in the sub-models within `GOOD_MODEL_M` of the truth (3.8's single mapper
/// lets sub-models share frames, so the per-model counts would count some twice).
fn good_frames(sparse: &Path, g: &vq3d_colmap::pipeline::reconstruct::ground_truth::GroundTruthStats) -> usize {
    let good: std::collections::HashSet<&str> = g
        .sub_models
        .iter()
        .filter(|m| m.centre_rmse.is_some_and(|r| r <= GOOD_MODEL_M))
        .map(|m| m.name.as_str())
        .collect();
    let mut names = std::collections::HashSet::new();
    for (name, rec) in vq3d_colmap::colmap::model::read_sparse(sparse).unwrap() {
        if good.contains(name.as_str()) {
            names.extend(rec.images.into_values().map(|im| im.name));
        }
    }
    names.len()
}

/// A row maps the prepared database: its features and matching must have been reused, or the
/// row's wall would hold them (and another database).
fn same_database(r: &ReconstructReport, method: &str) {
    for s in r.stages.iter().filter(|s| s.name == "feature_extractor" || s.name == "matcher") {
        assert!(s.reused, "{method}: stage {} ran again instead of being reused ({:.0} s)", s.name, s.wall_s);
    }
}

/// The options every row shares: the clip's images, the bench profile, the engine, and the
/// prepared database's matcher settings (exact or not: part of its fingerprint, so every row
/// reuses it).
fn bench_options(
    images: &Path,
    ws: &Path,
    profile: &str,
    engine: vq3d_colmap::engine::Engine,
    exact: bool,
) -> ReconstructOptions {
    ReconstructOptions {
        images: Some(images.to_path_buf()),
        workspace: ws.to_path_buf(),
        profile: profile.to_string(),
        progress: false,
        engine,
        exact_matching: exact,
        ..Default::default()
    }
}

/// One line of where a chunked row's time went.
fn print_chunked_detail(method: &str, c: &vq3d_colmap::pipeline::chunked::stage::ChunkedReport) {
    let left = |f: fn(&vq3d_colmap::pipeline::chunked::leftovers::LeftoverReport) -> usize| {
        c.leftovers.iter().map(f).sum::<usize>()
    };
    println!(
        "  {method} detail: {} windows {:.0} s (sum of mapper walls), {} mapped again over other keyframes ({} kept, {:.0} s), {} over every frame ({} kept, {:.0} s), merge {:.1} s ({} pieces → {} models; tracks merged {}, split {}, dropped {}), leftovers {} of {} frames registered in {:.0} s ({} dropped as jumps, {} for their reprojection error, {} of them after the final BA), final BA {:.0} s",
        c.windows.len(),
        c.windows_wall_s,
        c.other_keyframes.len(),
        c.other_keyframes.iter().filter(|r| r.kept).count(),
        c.other_keyframes.iter().filter(|r| !r.run.reused).map(|r| r.run.wall_s).sum::<f64>() + 0.0, // an empty sum is -0.0
        c.every_frame.len(),
        c.every_frame.iter().filter(|r| r.kept).count(),
        c.every_frame.iter().filter(|r| !r.run.reused).map(|r| r.run.wall_s).sum::<f64>() + 0.0, // an empty sum is -0.0
        c.merge.as_ref().map_or(0.0, |m| m.seconds),
        c.merge.as_ref().map_or(0, |m| m.pieces),
        c.merge.as_ref().map_or(0, |m| m.models.len()),
        c.merge.as_ref().map_or(0, |m| m.tracks_merged),
        c.merge.as_ref().map_or(0, |m| m.tracks_split),
        c.merge.as_ref().map_or(0, |m| m.tracks_dropped),
        left(|l| l.registered),
        left(|l| l.candidates),
        c.leftovers.iter().map(|l| l.wall_s).sum::<f64>(),
        left(|l| l.dropped.len()),
        left(|l| l.dropped_for_error.len())
            + c.final_ba.iter().map(|b| b.leftovers_dropped_for_error.len()).sum::<usize>(),
        c.final_ba.iter().map(|b| b.leftovers_dropped_for_error.len()).sum::<usize>(),
        c.final_ba_wall_s
    );
}

async fn run(opts: ReconstructOptions) -> Result<ReconstructReport, String> {
    reconstruct(&opts).await.map_err(|e| format!("{}: {e}", opts.workspace.display()))
}

fn hierarchical(ws: &Path, images: &Path, leaves: Option<(usize, usize)>) -> f64 {
    let out = ws.join("sparse");
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).unwrap();
    let mut c = Command::new("colmap");
    c.arg("hierarchical_mapper").arg("--database_path").arg(ws.join("database.db"));
    c.arg("--image_path").arg(images).arg("--output_path").arg(&out).args(["--num_workers", "2"]);
    for (k, v) in EGOLOC_MAPPER {
        c.arg(format!("--{k}")).arg(v);
    }
    if let Some((leaf, overlap)) = leaves {
        c.args(["--leaf_max_num_images", &leaf.to_string(), "--image_overlap", &overlap.to_string()]);
    }
    let t0 = Instant::now();
    let o = c.output().unwrap();
    let wall = t0.elapsed().as_secs_f64();
    // Its log beside the model, for a row that registers little.
    let _ = std::fs::write(ws.join("hierarchical_mapper.log"), [o.stdout.as_slice(), o.stderr.as_slice()].concat());
    assert!(o.status.success(), "hierarchical_mapper: {}", String::from_utf8_lossy(&o.stderr));
    wall
}

#[tokio::main]
async fn main() {
    let sizes: Vec<usize> = std::env::var("VQ3D_BENCH_FRAMES")
        .unwrap_or_else(|_| "480,960,1920".into())
        .split(',')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    let limit = std::env::var("VQ3D_BENCH_SINGLE_LIMIT_S").ok().and_then(|v| v.parse().ok()).unwrap_or(7200u64);
    let skip: Vec<String> =
        std::env::var("VQ3D_BENCH_SKIP").unwrap_or_default().split(',').map(|s| s.trim().to_string()).collect();
    let skipped = |method: &str, n: usize| skip.contains(&format!("{method}@{n}"));
    // `VQ3D_BENCH_VARIANTS="cheap:Mapper.ba_global_max_refinements=1;Mapper.x=y,other:…"`: more
    // chunked rows, each with these mapper options on top of `long`'s in every window.
    let mut chunked_rows: Vec<(String, Vec<(String, String)>)> = vec![("chunked".into(), Vec::new())];
    for v in std::env::var("VQ3D_BENCH_VARIANTS").unwrap_or_default().split(',').filter(|v| !v.trim().is_empty()) {
        let (name, opts) =
            v.split_once(':').unwrap_or_else(|| panic!("VQ3D_BENCH_VARIANTS: {v:?} is not name:Option=value;…"));
        let opts = opts
            .split(';')
            .map(|kv| {
                let (k, val) =
                    kv.split_once('=').unwrap_or_else(|| panic!("VQ3D_BENCH_VARIANTS: {kv:?} is not Option=value"));
                (k.trim().to_string(), val.trim().to_string())
            })
            .collect();
        chunked_rows.push((format!("chunked-{}", name.trim()), opts));
    }
    let engine = match std::env::var("VQ3D_BENCH_ENGINE").as_deref() {
        Ok("pycolmap") => vq3d_colmap::engine::Engine::Pycolmap,
        Ok("colmap") | Err(_) => vq3d_colmap::engine::Engine::Colmap,
        Ok(other) => panic!("VQ3D_BENCH_ENGINE={other}: colmap or pycolmap"),
    };
    let pycolmap = engine == vq3d_colmap::engine::Engine::Pycolmap;
    let exact = std::env::var("VQ3D_BENCH_EXACT").is_ok_and(|v| v == "1");
    let mut root = PathBuf::from(std::env::var("VQ3D_BENCH_DIR").unwrap_or_else(|_| "target/bench-chunked".into()));
    if pycolmap {
        root = root.join("pycolmap");
    }
    std::fs::create_dir_all(&root).unwrap();
    let profile_path = root.join("bench.toml");
    // `VQ3D_BENCH_MATCH_OVERLAP=K`: the sequential matcher's overlap (the bench profile's 5 unless
    // set), to measure how the matching graph's density changes the windows.
    let bench_profile = match std::env::var("VQ3D_BENCH_MATCH_OVERLAP") {
        Ok(k) => PROFILE.replace("SequentialMatching.overlap = 5", &format!("SequentialMatching.overlap = {k}")),
        Err(_) => PROFILE.to_string(),
    };
    std::fs::write(&profile_path, bench_profile).unwrap();
    let profile = profile_path.display().to_string();
    let long_profile = Profile::load("long").unwrap();
    // The chunked rows map their windows with `long`'s mapper table (the bench profile's is
    // egoloc's, for the single mapper), then a variant's options on top.
    let long_mapper: Vec<(String, String)> = long_profile.stage("mapper").to_vec();
    // And its final adjustment's table.
    let long_ba: Vec<(String, String)> = long_profile.stage("bundle_adjuster").to_vec();
    let long = long_profile.chunking.clone().unwrap();
    let (cf, co, cp) = (long.frames.unwrap(), long.overlap.unwrap(), long.parallel.unwrap());
    let cs = long.stride.unwrap_or(1);
    println!(
        "chunked mapping bench, engine {}{}; load before: {}",
        engine.name(),
        if exact { ", exact matching" } else { "" },
        uptime()
    );
    println!(
        "long profile: windows of {cf} keyframes (stride {cs}) overlapping by {co}, {cp} at a time; in each window {long_mapper:?}"
    );
    // `VQ3D_BENCH_REPEAT=R`: each chunked row runs R times. Growth is the ratio of two chunked
    // rows, and on this machine the same work has run up to a fifth slower an hour later
    // (2.04× and 2.37× on the same code and databases), so the chunked rows of
    // every size run back to back, before the baselines, round after round; each summary uses
    // a row's median run (of an even count, the slower middle one).
    let repeat: usize = std::env::var("VQ3D_BENCH_REPEAT").ok().and_then(|v| v.parse().ok()).unwrap_or(1).max(1);
    let mut rows: Vec<Row> = Vec::new();
    let mut clips = Vec::new();
    for &n in &sizes {
        let clip = root.join(format!("clip{n}"));
        if !clip.join("gt/sparse/0").is_dir() {
            let o = SynthOptions { frames: n, width: 320, height: 240, seed: 12, queries: 4, ..Default::default() };
            generate(&o, &clip).unwrap();
        }
        let images = clip.join("images");
        let gt = GroundTruth::read(&clip.join("gt/sparse/0")).unwrap();
        let prep = root.join(format!("prep{n}"));
        let t0 = Instant::now();
        let r = run(ReconstructOptions {
            chunk_frames: Some(cf),
            chunk_overlap: Some(co),
            chunk_step: vq3d_colmap::pipeline::reconstruct::options::ChunkStep::Prepare,
            ..bench_options(&images, &prep, &profile, engine, exact)
        })
        .await
        .unwrap();
        println!(
            "{n} frames: features + matching {:.0} s ({}), load {}",
            t0.elapsed().as_secs_f64(),
            r.stages
                .iter()
                .map(|s| format!("{} {:.0} s{}", s.name, s.wall_s, if s.reused { " reused" } else { "" }))
                .collect::<Vec<_>>()
                .join(", "),
            uptime()
        );
        clips.push((n, images, gt, prep));
    }

    // Chunked: long's defaults, then each variant (extra window options) on the same database.
    for round in 0..repeat {
        for (n, images, gt, prep) in &clips {
            let n = *n;
            for (method, extra) in &chunked_rows {
                if skipped(method, n) {
                    continue;
                }
                let ws = root.join(if round == 0 { format!("{method}{n}") } else { format!("{method}{n}-run{round}") });
                copy_ws(prep, &ws);
                let t0 = Instant::now();
                // `register_leftovers=false` and `stride=S` in a variant are chunking settings, not
                // mapper options.
                let no_leftovers = extra.iter().any(|(k, v)| k == "register_leftovers" && v == "false");
                let number = |key: &str| {
                    extra.iter().find(|(k, _)| k == key).map(|(_, v)| {
                        v.parse::<usize>().unwrap_or_else(|_| panic!("VQ3D_BENCH_VARIANTS: {key}={v} is not a number"))
                    })
                };
                let chunking_keys = ["register_leftovers", "stride", "frames", "overlap"];
                let r = run(ReconstructOptions {
                    chunk_frames: Some(number("frames").unwrap_or(cf)),
                    chunk_overlap: Some(number("overlap").unwrap_or(co)),
                    parallel_chunks: Some(cp),
                    no_register_leftovers: no_leftovers,
                    chunk_stride: Some(number("stride").unwrap_or(cs)),
                    extra_options: long_mapper
                        .iter()
                        .chain(extra.iter().filter(|(k, _)| !chunking_keys.contains(&k.as_str())))
                        .map(|(k, v)| ("mapper".to_string(), k.clone(), v.clone()))
                        .chain(long_ba.iter().map(|(k, v)| ("bundle_adjuster".to_string(), k.clone(), v.clone())))
                        .collect(),
                    ..bench_options(images, &ws, &profile, engine, exact)
                })
                .await
                .unwrap();
                let wall = t0.elapsed().as_secs_f64();
                same_database(&r, method);
                print_chunked_detail(method, r.chunked.as_ref().unwrap());
                let mut row = measured(n, method, wall, &ws.join("sparse"), images, gt);
                row.run = round;
                print_row(&row);
                rows.push(row);
            }
        }
    }

    for (n, images, gt, prep) in &clips {
        let n = *n;
        // Single mapper.
        if !skipped("single", n) {
            let ws = root.join(format!("single{n}"));
            copy_ws(prep, &ws);
            let t0 = Instant::now();
            let r = run(ReconstructOptions {
                timeout: Some(Duration::from_secs(limit)),
                ..bench_options(images, &ws, &profile, engine, exact)
            })
            .await;
            let wall = t0.elapsed().as_secs_f64();
            let row = match r {
                Ok(r) => {
                    same_database(&r, "single");
                    measured(n, "single", wall, &ws.join("sparse"), images, gt)
                }
                Err(e) => {
                    println!("single mapper stopped: {e}");
                    Row {
                        frames: n,
                        method: "single".into(),
                        run: 0,
                        wall_s: wall,
                        lower_bound: true,
                        registered: f64::NAN,
                        submodels: 0,
                        rmse_mm: None,
                        rmse_pct: None,
                        good: f64::NAN,
                    }
                }
            };
            print_row(&row);
            rows.push(row);
        }

        // Leaves of the stretch of clip a window covers (its keyframes times the stride).
        for (method, leaves) in [("hier-default", None), ("hier-leaves", Some((cf * cs, co * cs)))] {
            if skipped(method, n) || pycolmap {
                continue;
            }
            let ws = root.join(format!("{method}{n}"));
            copy_ws(prep, &ws);
            let wall = hierarchical(&ws, images, leaves);
            let row = measured(n, method, wall, &ws.join("sparse"), images, gt);
            print_row(&row);
            rows.push(row);
        }
        println!("  load after {n} frames' baselines: {}", uptime());
    }

    println!(
        "\n| frames | method | mapping wall s | registered | in models ≤ 5 cm | sub-models | centre RMSE mm | % of path |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {}{} | {}{:.0} | {:.1}% | {:.1}% | {} | {} | {} |",
            r.frames,
            r.method,
            if repeat > 1 && r.method.starts_with("chunked") { format!(" (run {})", r.run + 1) } else { String::new() },
            if r.lower_bound { "> " } else { "" },
            r.wall_s,
            100.0 * r.registered,
            100.0 * r.good,
            r.submodels,
            r.rmse_mm.map_or("-".into(), |v| format!("{v:.1}")),
            r.rmse_pct.map_or("-".into(), |v| format!("{v:.3}"))
        );
    }
    // A row's median run by wall (of an even count, the slower of the two middle ones).
    let get = |n: usize, m: &str| {
        let mut runs: Vec<&Row> = rows.iter().filter(|r| r.frames == n && r.method == m).collect();
        runs.sort_by(|a, b| a.wall_s.total_cmp(&b.wall_s));
        runs.get(runs.len() / 2).copied()
    };
    println!();
    for &n in &sizes {
        let Some(s) = get(n, "single") else { continue };
        // The better hierarchical run is the anchor: the one registering more frames (on this
        // generator's 960-frame clip its defaults registered 1.4% in 22 s), then the faster.
        let hier = [get(n, "hier-default"), get(n, "hier-leaves")]
            .into_iter()
            .flatten()
            .max_by(|a, b| a.registered.total_cmp(&b.registered).then(b.wall_s.total_cmp(&a.wall_s)));
        for c in chunked_rows.iter().filter_map(|(m, _)| get(n, m)) {
            println!(
                "{n} frames, {}: chunked/single wall {}{:.2} (target ≤ {}), registered {:+.1} points ({:+.1} in models ≤ 5 cm), RMSE ratio {}",
                c.method,
                if s.lower_bound { "< " } else { "" },
                c.wall_s / s.wall_s,
                if n >= 1920 { "0.33" } else { "0.5" },
                100.0 * (c.registered - s.registered),
                100.0 * (c.good - s.good),
                match (c.rmse_mm, s.rmse_mm) {
                    (Some(a), Some(b)) => format!("{:.2} (target ≤ 1.5)", a / b),
                    _ => "-".into(),
                }
            );
            if let Some(h) = hier {
                println!(
                    "  vs the better hierarchical run ({}): wall {:.2}, RMSE {}",
                    h.method,
                    c.wall_s / h.wall_s,
                    match (c.rmse_mm, h.rmse_mm) {
                        (Some(a), Some(b)) => format!("{:.2}", a / b),
                        _ => "-".into(),
                    }
                );
            }
        }
    }
    for w in sizes.windows(2) {
        if let (Some(a), Some(b)) = (get(w[0], "chunked"), get(w[1], "chunked")) {
            let of_run =
                |n: usize, run: usize| rows.iter().find(|r| r.frames == n && r.method == "chunked" && r.run == run);
            // Each round's own growth too: its two rows ran minutes apart.
            let rounds: Vec<String> = (0..repeat)
                .filter_map(|k| Some(format!("{:.2}", of_run(w[1], k)?.wall_s / of_run(w[0], k)?.wall_s)))
                .collect();
            println!(
                "chunked growth {} → {} frames: {:.2}× of the median runs (target ≤ 2.2×){}",
                w[0],
                w[1],
                b.wall_s / a.wall_s,
                if repeat > 1 { format!("; round by round {}", rounds.join(", ")) } else { String::new() }
            );
        }
    }
    println!("load after: {}", uptime());
}

fn print_row(r: &Row) {
    println!(
        "  {:>5} {:<13} {}{:>7.0} s  registered {:>5.1}% ({:.1}% in models ≤ 5 cm)  sub-models {}  RMSE {} mm ({} % of path)  load {}",
        r.frames,
        r.method,
        if r.lower_bound { ">" } else { " " },
        r.wall_s,
        100.0 * r.registered,
        100.0 * r.good,
        r.submodels,
        r.rmse_mm.map_or("-".into(), |v| format!("{v:.1}")),
        r.rmse_pct.map_or("-".into(), |v| format!("{v:.3}")),
        uptime()
    );
}
