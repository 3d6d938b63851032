//! `vq3d-colmap demo`: the method's result reproduced on a generated clip, end to end.
//!
//! The demo is a script of this tool's own subcommands, run as child processes of the same
//! binary so that every step is exactly what a user would type (each command line is printed
//! and kept in the report): `synth` (a clip with tracking breaks, several queries and a
//! simulated baseline covering ~15% of frames), `reconstruct` (the `egoloc` profile),
//! `register` (with and without the baseline's filter), `localize` (last / mean / median
//! frame) and `compare`. The predictions are then scored in-process by the same code as
//! `evaluate` and laid out like the method's Table 1.
//!
//! Without `--quick` the clip walks rooms A B A (`synth --revisits`) and the demo adds a row for
//! loop-closure pairs: the plain workspace's database (features and sequential matches) is
//! copied into a second workspace, where `reconstruct --loop-pairs K` reuses them, matches the
//! native loop candidates and maps again; that model is registered and scored like the plain
//! one, and a second table sets sub-models, registration, QwP and Succ of the two side by side.
//! `--quick` keeps its three disjoint rooms and no loop row: with no room visited twice the
//! row could only repeat the plain one, at the cost of a second mapper run.

mod hazards;
mod report;
pub mod suite;
pub mod suite_table;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use serde::Serialize;

use crate::pipeline::reconstruct::ReconstructOptions;
use crate::process::Spec;
use crate::vq3d::annotations::AnnotationFile;
use crate::vq3d::localize::FrameChoice;
use crate::vq3d::metrics::{self, Convention, Scores};

/// The demo scores with the method's authors' evaluator: it compares predictions and ground
/// truth in one frame. Ego4D's eval.py compares world-frame predictions against the
/// annotation centres turned by Rz(−90°), which makes correct answers fail depending on where
/// the object sits relative to the origin (its Succ* of 62.5% vs 91.4% on the same fixture
/// file); `vq3d-colmap evaluate --convention ego4d` on the demo's predictions shows that score.
pub const CONVENTION: Convention = Convention::Egoloc;

/// What to run.
#[derive(Clone, Debug)]
pub struct DemoOptions {
    pub out: PathBuf,
    pub frames: usize,
    pub quick: bool,
    pub seed: u64,
    /// Tracking breaks in the clip (each makes COLMAP start a new sub-model).
    pub breaks: usize,
    /// After its breaks the walk returns to rooms already seen (`synth --revisits`; needs
    /// `breaks` ≥ 2).
    pub revisits: bool,
    /// Loop-closure candidates per image for the loop-pairs row (`reconstruct --loop-pairs`);
    /// 0: no loop-pairs row.
    pub loop_pairs: usize,
}

/// One row of the table: a pose source and a frame choice, scored.
#[derive(Clone, Debug, Serialize)]
pub struct DemoRow {
    pub name: String,
    pub frame_choice: String,
    pub pose_source: String,
    /// The `localize` output that was scored.
    pub results: PathBuf,
    pub scores: Scores,
    /// Frames of the clip with a pose usable by this row.
    pub posed_frames: usize,
}

/// Everything the demo measured; written as `DIR/results.json`.
#[derive(Clone, Debug, Serialize)]
pub struct DemoResults {
    pub frames: usize,
    pub width: usize,
    pub height: usize,
    pub queries: usize,
    pub submodels: usize,
    pub registered_submodels: usize,
    pub colmap_registered_frames: usize,
    /// Whether the clip returns to rooms already seen (`synth --revisits`).
    pub revisits: bool,
    pub convention: String,
    pub rows: Vec<DemoRow>,
    /// The plain reconstruction beside the one with loop-closure pairs (absent with
    /// `loop_pairs` 0).
    pub loops: Option<DemoLoops>,
    pub commands: Vec<String>,
    pub seconds: f64,
}

/// The loop-pairs comparison: the same clip, features and sequential matches, mapped without
/// and with loop-closure pairs.
#[derive(Clone, Debug, Serialize)]
pub struct DemoLoops {
    /// `reconstruct --loop-pairs K`.
    pub top_k: usize,
    /// Candidate pairs the native finder proposed, and how many of them COLMAP verified.
    pub candidates: usize,
    pub verified: usize,
    /// Seconds of the loop-pairs reconstruct (loop stage and mapper; extraction and
    /// sequential matching are reused).
    pub seconds: f64,
    /// Later visits of a room already seen in the clip (`synth --revisits`: 1 for A B A).
    pub revisits: usize,
    /// Sequential matching alone, then with loop pairs.
    pub runs: Vec<LoopRun>,
}

/// One reconstruction in the loop-pairs comparison.
#[derive(Clone, Debug, Serialize)]
pub struct LoopRun {
    pub name: String,
    pub submodels: usize,
    /// Sub-models registered into the world frame through the baseline.
    pub registered_submodels: usize,
    /// Frames with a pose after registration (baseline or COLMAP).
    pub posed_frames: usize,
    pub frames_from_colmap: usize,
    /// Later visits of a room that share a sub-model with an earlier visit of it.
    pub revisits_joined: usize,
    pub qwp: Option<f64>,
    pub succ: Option<f64>,
}

struct Size {
    frames: usize,
    width: usize,
    height: usize,
    queries: usize,
}

fn size(opts: &DemoOptions) -> Size {
    if opts.quick {
        Size { frames: opts.frames, width: 320, height: 240, queries: 8 }
    } else {
        Size { frames: opts.frames, width: 480, height: 360, queries: 12 }
    }
}

/// Where a demo run puts things.
struct Layout {
    out: PathBuf,
    clip: PathBuf,
    ws: PathBuf,
    /// The loop-pairs reconstruction and its registration.
    ws_loops: PathBuf,
    reg_loops: PathBuf,
    reg_good: PathBuf,
    reg_all: PathBuf,
    plot: PathBuf,
}

fn p(x: &Path) -> String {
    x.display().to_string()
}

/// Runs the demo; returns the results (also written to `out/results.json`, `out/report.md`,
/// `out/report.html`).
pub async fn run_demo(opts: &DemoOptions) -> anyhow::Result<DemoResults> {
    let start = Instant::now();
    let sz = size(opts);
    if sz.frames < 40 {
        bail!("--frames must be at least 40 (got {})", sz.frames);
    }
    let out = &opts.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let exe = std::env::current_exe().context("locating the vq3d-colmap binary")?;
    let mut script = Script { exe, commands: Vec::new(), logs: out.join("logs") };
    std::fs::create_dir_all(&script.logs)?;
    let l = Layout {
        out: out.clone(),
        clip: out.join("clip"),
        ws: out.join("workspace"),
        ws_loops: out.join("workspace_loops"),
        reg_loops: out.join("registered_loops"),
        reg_good: out.join("registered"),
        reg_all: out.join("registered_all"),
        plot: out.join("trajectory.svg"),
    };

    make_clip(&mut script, opts, &sz, &l).await?;
    reconstruct_clip(&mut script, opts, &l.clip, &l.ws, None).await?;
    // Every sub-model into the world frame of the baseline, with and without its filter.
    let n = sz.frames.to_string();
    for (dir, filter) in [(&l.reg_good, "good"), (&l.reg_all, "all")] {
        register(&mut script, &l.ws, &l.clip, dir, filter, &n).await?;
    }
    let mut rows = answer_queries(&mut script, &l).await?;
    let loops =
        if opts.loop_pairs > 0 { Some(loop_pairs_row(&mut script, opts, &l, &n, &mut rows).await?) } else { None };
    // The registered trajectory against the truth (no alignment: this is the world frame).
    let gt = p(&l.clip.join("gt/poses.json"));
    let reg = p(&l.reg_good.join("poses.json"));
    script.run("compare", &["compare", &gt, &reg, "--align", "none", "--plot", &p(&l.plot)]).await?;

    let registration: serde_json::Value = read_json(&l.reg_good.join("registration.json"))?;
    let results = DemoResults {
        frames: sz.frames,
        width: sz.width,
        height: sz.height,
        queries: rows.first().map_or(0, |r| r.scores.total),
        submodels: registration["num_submodels"].as_u64().unwrap_or(0) as usize,
        registered_submodels: registration["num_registered"].as_u64().unwrap_or(0) as usize,
        colmap_registered_frames: registration["frames_from_colmap"].as_u64().unwrap_or(0) as usize,
        revisits: opts.revisits,
        convention: CONVENTION.to_string(),
        rows,
        loops,
        commands: script.commands.clone(),
        seconds: start.elapsed().as_secs_f64(),
    };
    crate::io_util::write_json_atomic(&out.join("results.json"), &results)
        .with_context(|| format!("writing {}", out.join("results.json").display()))?;
    report::write(out, &results, &l.clip, &l.reg_good, &l.plot)?;
    Ok(results)
}

/// Step 1: the clip, with breaks, so COLMAP makes several sub-models.
async fn make_clip(script: &mut Script, opts: &DemoOptions, sz: &Size, l: &Layout) -> anyhow::Result<()> {
    let (frames, width, height) = (sz.frames.to_string(), sz.width.to_string(), sz.height.to_string());
    let (breaks, queries, seed) = (opts.breaks.to_string(), sz.queries.to_string(), opts.seed.to_string());
    let args = [
        "synth",
        "--out",
        &p(&l.clip),
        "--frames",
        &frames,
        "--width",
        &width,
        "--height",
        &height,
        "--breaks",
        &breaks,
        "--queries",
        &queries,
        "--seed",
        &seed,
        "--baseline-coverage",
        "0.15",
    ];
    let revisits = ["--revisits"];
    script.run("synth", &[&args[..], if opts.revisits { &revisits[..] } else { &[] }].concat()).await
}

/// The generated clip's camera from its `clip.json`: COLMAP's model name (PINHOLE when it
/// names none) and its parameters (`None` when it lists none), as `reconstruct` takes them.
fn clip_camera(clip: &Path) -> anyhow::Result<(String, Option<Vec<f64>>)> {
    let clip_json = read_json(&clip.join("clip.json"))?;
    let cam = &clip_json["camera"];
    let params: Vec<f64> =
        cam["params"].as_array().map(|a| a.iter().filter_map(|v| v.as_f64()).collect()).unwrap_or_default();
    Ok((cam["model"].as_str().unwrap_or("PINHOLE").to_string(), (!params.is_empty()).then_some(params)))
}

/// A workspace's database and manifest ([`REUSED_FILES`]) copied into `to` (made if missing),
/// so that `reconstruct` there reuses its extraction and matching.
fn copy_features_and_matches(from: &Path, to: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(to).with_context(|| format!("creating {}", to.display()))?;
    for f in REUSED_FILES {
        let (a, b) = (from.join(f), to.join(f));
        std::fs::copy(&a, &b).with_context(|| format!("copying {} to {}", a.display(), b.display()))?;
    }
    Ok(())
}

/// `register` of a workspace's sub-models into the baseline's world frame.
async fn register(
    script: &mut Script,
    ws: &Path,
    clip: &Path,
    out: &Path,
    filter: &str,
    frames: &str,
) -> anyhow::Result<()> {
    let args = ["register", "--model", &p(&ws.join("sparse")), "--reference", &p(&clip.join("baseline"))];
    let more = ["--out", &p(out), "--reference-filter", filter, "--num-frames", frames];
    script.run("register", &[&args[..], &more[..]].concat()).await
}

/// Step 2: COLMAP on the video, with the method's mapper schedule, into `ws` (with loop pairs
/// when `loop_pairs` is given); the command line comes from the typed options.
async fn reconstruct_clip(
    script: &mut Script,
    opts: &DemoOptions,
    clip: &Path,
    ws: &Path,
    loop_pairs: Option<usize>,
) -> anyhow::Result<()> {
    let (camera_model, camera_params) = clip_camera(clip)?;
    let mut rec = ReconstructOptions {
        images: Some(clip.join("images")),
        workspace: ws.to_path_buf(),
        loop_pairs,
        profile: "egoloc".into(),
        camera_model: Some(camera_model),
        camera_params,
        // The loop-pairs row reuses this workspace's database for COLMAP 3.8's loop stage, so
        // both rows then run on the binary; without it the default engine (`auto`) runs.
        engine: if opts.loop_pairs > 0 { crate::engine::Engine::Colmap } else { crate::engine::Engine::Auto },
        ..Default::default()
    };
    if opts.quick {
        // Fewer SIFT features keep matching and bundle adjustment inside the quick budget.
        rec.extra_options.push(("feature_extractor".into(), "SiftExtraction.max_num_features".into(), "768".into()));
        rec.progress = false;
    }
    let args: Vec<String> =
        crate::cli::reconstruct::to_cli_args(&rec).iter().map(|a| a.to_string_lossy().into_owned()).collect();
    script.run_owned("reconstruct", &args).await
}

/// One way of answering the queries: a pose file and a frame choice.
struct Variant<'a> {
    name: &'a str,
    poses: PathBuf,
    frame: FrameChoice,
    source: &'a str,
    all_poses: bool,
}

/// Step 3: answers, the last posed track frame, plus the mean / median variants, each scored.
async fn answer_queries(script: &mut Script, l: &Layout) -> anyhow::Result<Vec<DemoRow>> {
    let v = |name, poses: PathBuf, frame, source, all_poses| Variant { name, poses, frame, source, all_poses };
    let good = l.reg_good.join("poses.json");
    let variants = [
        v("Baseline poses only", l.clip.join("baseline"), FrameChoice::Last, "baseline", false),
        v("COLMAP + registration", good.clone(), FrameChoice::Last, "COLMAP+reg", false),
        v(
            "COLMAP + registration, reference without filtering",
            l.reg_all.join("poses.json"),
            FrameChoice::Last,
            "COLMAP+reg (all ref.)",
            true,
        ),
        v("COLMAP + registration, mean", good.clone(), FrameChoice::Mean, "COLMAP+reg", false),
        v("COLMAP + registration, median", good, FrameChoice::Median, "COLMAP+reg", false),
    ];
    let mut rows = Vec::new();
    for (i, v) in variants.iter().enumerate() {
        rows.push(answer(script, l, i, v).await?);
    }
    Ok(rows)
}

/// `localize` with one variant's poses into `predictions_<i>_<frame>.json`, scored.
async fn answer(script: &mut Script, l: &Layout, i: usize, v: &Variant<'_>) -> anyhow::Result<DemoRow> {
    let frame = clap::ValueEnum::to_possible_value(&v.frame).map(|x| x.get_name().to_string()).unwrap_or_default();
    let pred = l.out.join(format!("predictions_{i}_{frame}.json"));
    let mut args: Vec<String> = ["localize", "--annotations"].map(String::from).to_vec();
    args.extend([p(&l.clip.join("annotations.json")), "--tracks".into(), p(&l.clip.join("tracks.json"))]);
    args.extend(["--poses".into(), p(&v.poses), "--depth".into(), p(&l.clip.join("depth"))]);
    args.extend(["--intrinsics".into(), p(&l.clip.join("gt/sparse/0")), "--frame".into(), frame.clone()]);
    args.extend(["--out".into(), p(&pred)]);
    if v.all_poses {
        args.push("--all-poses".into());
    }
    script.run_owned("localize", &args).await?;
    let file = AnnotationFile::read(&pred)?;
    let ev = metrics::evaluate(&file, CONVENTION).with_context(|| format!("scoring {}", pred.display()))?;
    let table =
        crate::poses::PoseTable::read_any(&v.poses, None).with_context(|| format!("reading {}", v.poses.display()))?;
    Ok(DemoRow {
        name: v.name.to_string(),
        frame_choice: frame,
        pose_source: v.source.to_string(),
        results: pred,
        scores: ev.scores,
        posed_frames: table.num_posed(!v.all_poses),
    })
}

/// The files of a workspace that carry its features and sequential matches: a copy of them
/// lets `reconstruct` in another workspace reuse extraction and matching (their fingerprints
/// name no workspace path) and run only the loop stage and the mapper.
const REUSED_FILES: [&str; 4] = ["database.db", "manifest.json", "frames.json", "image_list.txt"];

/// Step 4 (not `--quick`): the plain workspace's features and matches copied into a second
/// workspace, `reconstruct --loop-pairs K` there, registered and answered like the plain
/// model; adds its row to `rows` and returns the side-by-side comparison.
async fn loop_pairs_row(
    script: &mut Script,
    opts: &DemoOptions,
    l: &Layout,
    frames: &str,
    rows: &mut Vec<DemoRow>,
) -> anyhow::Result<DemoLoops> {
    // A rerun of the demo into the same folder starts the loop workspace afresh from the
    // plain one, as the first run did.
    if l.ws_loops.exists() {
        std::fs::remove_dir_all(&l.ws_loops).with_context(|| format!("clearing {}", l.ws_loops.display()))?;
    }
    copy_features_and_matches(&l.ws, &l.ws_loops)?;
    let files: Vec<String> = REUSED_FILES.iter().map(|f| p(&l.ws.join(f))).collect();
    script.commands.push(format!("mkdir -p {0} && cp {1} {0}/", p(&l.ws_loops), files.join(" ")));
    let t0 = Instant::now();
    reconstruct_clip(script, opts, &l.clip, &l.ws_loops, Some(opts.loop_pairs)).await?;
    let seconds = t0.elapsed().as_secs_f64();
    register(script, &l.ws_loops, &l.clip, &l.reg_loops, "good", frames).await?;
    let v = Variant {
        name: "COLMAP + loop pairs + registration",
        poses: l.reg_loops.join("poses.json"),
        frame: FrameChoice::Last,
        source: "COLMAP+loops+reg",
        all_poses: false,
    };
    let row = answer(script, l, rows.len(), &v).await?;
    let found: crate::loops::LoopPairsReport =
        serde_json::from_value(read_json(&l.ws_loops.join(crate::pipeline::reconstruct::plan::LOOP_REPORT))?)
            .context("reading the loop-pairs report")?;
    let clip_json = read_json(&l.clip.join("clip.json"))?;
    let (revisits, _) = revisits_joined(&clip_json, &[])?;
    let run = |name: &str, ws: &Path, reg_dir: &Path, row: &DemoRow| -> anyhow::Result<LoopRun> {
        let reg = read_json(&reg_dir.join("registration.json"))?;
        let models = crate::colmap::model::read_sparse(&ws.join("sparse"))
            .with_context(|| format!("reading {}", ws.join("sparse").display()))?;
        let frames: Vec<Vec<usize>> = models
            .iter()
            .map(|(_, m)| m.images.values().filter_map(|im| crate::poses::frame_index_from_name(&im.name)).collect())
            .collect();
        let count = |k: &str| reg[k].as_u64().unwrap_or(0) as usize;
        Ok(LoopRun {
            name: name.to_string(),
            submodels: count("num_submodels"),
            registered_submodels: count("num_registered"),
            posed_frames: row.posed_frames,
            frames_from_colmap: count("frames_from_colmap"),
            revisits_joined: revisits_joined(&clip_json, &frames)?.1,
            qwp: row.scores.qwp,
            succ: row.scores.succ,
        })
    };
    let plain = rows.iter().find(|r| r.name == "COLMAP + registration").context("no plain COLMAP row")?;
    let runs = vec![
        run("sequential matching", &l.ws, &l.reg_good, plain)?,
        run(&format!("+ loop pairs (K = {})", opts.loop_pairs), &l.ws_loops, &l.reg_loops, &row)?,
    ];
    rows.push(row);
    Ok(DemoLoops {
        top_k: opts.loop_pairs,
        candidates: found.candidates,
        verified: found.verified,
        seconds,
        revisits,
        runs,
    })
}

/// The later visits of rooms already seen in the clip (from `clip.json`'s `part_rooms`), and
/// how many of them share a sub-model (`models`: each sub-model's frame indices) with an
/// earlier visit of the same room.
fn revisits_joined(clip_json: &serde_json::Value, models: &[Vec<usize>]) -> anyhow::Result<(usize, usize)> {
    let numbers = |key: &str| -> anyhow::Result<Vec<Option<u64>>> {
        let a = clip_json[key].as_array().with_context(|| format!("clip.json has no `{key}` list"))?;
        Ok(a.iter().map(|v| v.as_u64()).collect())
    };
    let rooms: Vec<u64> = numbers("part_rooms")?.into_iter().collect::<Option<_>>().context("clip.json: part_rooms")?;
    // Break frames belong to no part (null).
    let frame_part = numbers("frame_part")?;
    let earlier_same_room = |p: usize, q: usize| q < p && p < rooms.len() && rooms[q] == rooms[p];
    let later = (0..rooms.len()).filter(|&p| (0..p).any(|q| earlier_same_room(p, q))).count();
    let mut joined = std::collections::BTreeSet::new();
    for frames in models {
        let parts: std::collections::BTreeSet<usize> =
            frames.iter().filter_map(|&f| frame_part.get(f).copied().flatten()).map(|p| p as usize).collect();
        for &p in &parts {
            if parts.iter().any(|&q| earlier_same_room(p, q)) {
                joined.insert(p);
            }
        }
    }
    Ok((later, joined.len()))
}

/// The columns of the method's Table 1 (the first is the row's name).
pub(crate) const TABLE_HEADER: [&str; 8] =
    ["", "Succ (%)", "Succ* (%)", "L2 (m)", "angle (rad)", "QwP (%)", "frame", "poses"];

/// Each row's cells under [`TABLE_HEADER`], formatted once for the Markdown and the HTML table.
pub(crate) fn table_cells(results: &DemoResults) -> Vec<[String; 8]> {
    let f = |x: Option<f64>, d: usize| x.map_or("–".to_string(), |v| format!("{v:.d$}"));
    results
        .rows
        .iter()
        .map(|r| {
            [
                r.name.clone(),
                f(r.scores.succ, 1),
                f(r.scores.succ_star, 1),
                f(r.scores.l2, 3),
                f(r.scores.angle, 3),
                f(r.scores.qwp, 1),
                r.frame_choice.clone(),
                r.pose_source.clone(),
            ]
        })
        .collect()
}

/// The markdown table, in the form of the method's Table 1.
pub fn table(results: &DemoResults) -> String {
    let mut s = format!("| {} |\n|---|---|---|---|---|---|---|---|\n", TABLE_HEADER.join(" | "));
    for row in table_cells(results) {
        s += &format!("| {} |\n", row.join(" | "));
    }
    s
}

/// The columns of the loop-pairs comparison (the first is the run's name).
pub(crate) const LOOPS_HEADER: [&str; 7] =
    ["COLMAP", "sub-models", "registered sub-models", "frames with a pose", "revisits joined", "QwP (%)", "Succ (%)"];

/// Each run's cells under [`LOOPS_HEADER`].
pub(crate) fn loops_cells(loops: &DemoLoops) -> Vec<[String; 7]> {
    let f = |x: Option<f64>| x.map_or("–".to_string(), |v| format!("{v:.1}"));
    loops
        .runs
        .iter()
        .map(|r| {
            [
                r.name.clone(),
                r.submodels.to_string(),
                r.registered_submodels.to_string(),
                r.posed_frames.to_string(),
                format!("{} of {}", r.revisits_joined, loops.revisits),
                f(r.qwp),
                f(r.succ),
            ]
        })
        .collect()
}

/// The markdown table of the loop-pairs comparison, with a line on the candidates.
pub fn loops_table(loops: &DemoLoops) -> String {
    let mut s = format!("| {} |\n|---|---|---|---|---|---|---|\n", LOOPS_HEADER.join(" | "));
    for row in loops_cells(loops) {
        s += &format!("| {} |\n", row.join(" | "));
    }
    s + &format!(
        "\nLoop pairs: {} candidates, {} verified by COLMAP; {:.0} s for the loop stage and the mapper.\n",
        loops.candidates, loops.verified, loops.seconds
    )
}

struct Script {
    exe: PathBuf,
    commands: Vec<String>,
    logs: PathBuf,
}

impl Script {
    async fn run(&mut self, step: &str, args: &[&str]) -> anyhow::Result<()> {
        let owned: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        self.run_owned(step, &owned).await
    }

    /// Runs `vq3d-colmap ARGS`, its output going to `logs/<n>-<step>.log`; fails with the tail
    /// of that log.
    async fn run_owned(&mut self, step: &str, args: &[String]) -> anyhow::Result<()> {
        let line = format!(
            "vq3d-colmap {}",
            args.iter().map(|a| crate::process::shell_quote(a)).collect::<Vec<_>>().join(" ")
        );
        eprintln!("$ {line}");
        self.commands.push(line);
        let log_path = self.logs.join(format!("{:02}-{step}.log", self.commands.len()));
        let spec = Spec::new(&self.exe).args(args).log(&log_path).orchestrator_child();
        let done = crate::process::run(&spec, None, |_, _| {})
            .await
            .with_context(|| format!("running {}", self.exe.display()))?;
        eprintln!("  {step}: {:.1} s", done.wall_s);
        if !done.success() {
            bail!(
                "demo step `{step}` failed ({}); log {}:\n{}",
                done.describe_status(),
                log_path.display(),
                crate::process::file_tail(&log_path, 15)
            );
        }
        Ok(())
    }
}

fn read_json(path: &Path) -> anyhow::Result<serde_json::Value> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn results() -> DemoResults {
        let scores = |succ: Option<f64>| Scores {
            total: 8,
            with_estimate: 1,
            with_query_pose: 1,
            l2: Some(0.5),
            angle: None,
            angle_clamped: None,
            succ_star: succ,
            succ,
            qwp: Some(12.5),
        };
        let row = |name: &str, succ| DemoRow {
            name: name.into(),
            frame_choice: "last".into(),
            pose_source: "baseline <filtered>".into(),
            results: PathBuf::from("r.json"),
            scores: scores(succ),
            posed_frames: 3,
        };
        DemoResults {
            frames: 10,
            width: 320,
            height: 240,
            queries: 8,
            submodels: 1,
            registered_submodels: 1,
            colmap_registered_frames: 9,
            revisits: false,
            convention: "egoloc".into(),
            rows: vec![row("Baseline poses only", Some(12.5)), row("COLMAP + registration", None)],
            loops: None,
            commands: vec![],
            seconds: 1.0,
        }
    }

    #[test]
    fn markdown_and_html_tables_carry_the_same_cells() {
        let r = results();
        let md = table(&r);
        let lines: Vec<&str> = md.lines().collect();
        assert_eq!(lines.len(), 4, "{md}");
        assert_eq!(lines[0], "|  | Succ (%) | Succ* (%) | L2 (m) | angle (rad) | QwP (%) | frame | poses |");
        assert_eq!(lines[2], "| Baseline poses only | 12.5 | 12.5 | 0.500 | – | 12.5 | last | baseline <filtered> |");
        assert_eq!(lines[3], "| COLMAP + registration | – | – | 0.500 | – | 12.5 | last | baseline <filtered> |");
        let html = report::table_html(&r);
        assert_eq!(html.matches("<tr>").count(), 3);
        assert_eq!(html.matches("<td>").count(), 16);
        assert!(html.contains("<td>baseline &lt;filtered&gt;</td>"), "{html}");
        assert!(html.contains("<th>Succ* (%)</th>"));
    }

    #[test]
    fn loops_table_sets_the_two_runs_side_by_side() {
        let run = |name: &str, submodels, qwp| LoopRun {
            name: name.into(),
            submodels,
            registered_submodels: 2,
            posed_frames: 180,
            frames_from_colmap: 150,
            revisits_joined: 3 - submodels,
            qwp,
            succ: Some(50.0),
        };
        let loops = DemoLoops {
            top_k: 3,
            candidates: 40,
            verified: 38,
            seconds: 61.4,
            revisits: 1,
            runs: vec![run("sequential matching", 3, Some(75.0)), run("+ loop pairs (K = 3)", 2, None)],
        };
        let md = loops_table(&loops);
        let lines: Vec<&str> = md.lines().collect();
        assert_eq!(
            lines[0],
            "| COLMAP | sub-models | registered sub-models | frames with a pose | revisits joined | QwP (%) | Succ (%) |"
        );
        assert_eq!(lines[2], "| sequential matching | 3 | 2 | 180 | 0 of 1 | 75.0 | 50.0 |");
        assert_eq!(lines[3], "| + loop pairs (K = 3) | 2 | 2 | 180 | 1 of 1 | – | 50.0 |");
        assert!(md.contains("40 candidates, 38 verified by COLMAP; 61 s"), "{md}");
    }

    #[test]
    fn revisits_joined_counts_later_visits_sharing_a_model_with_an_earlier_one() {
        // Rooms A B A B; frames 0-1 part 0, 2 a break, 3-4 part 1, 5-6 part 2, 7 part 3.
        let clip = serde_json::json!({
            "part_rooms": [0, 1, 0, 1],
            "frame_part": [0, 0, null, 1, 1, 2, 2, 3],
        });
        assert_eq!(revisits_joined(&clip, &[]).unwrap(), (2, 0));
        // One model per visit: nothing joined; A's visits in one model: one joined.
        assert_eq!(revisits_joined(&clip, &[vec![0, 1], vec![3, 4], vec![5, 6], vec![7]]).unwrap(), (2, 0));
        assert_eq!(revisits_joined(&clip, &[vec![0, 6], vec![3, 4], vec![7]]).unwrap(), (2, 1));
        // A break frame and frames past the clip count for no visit; B A in one model joins nothing.
        assert_eq!(revisits_joined(&clip, &[vec![2, 4, 5, 99]]).unwrap(), (2, 0));
        assert!(revisits_joined(&serde_json::json!({}), &[]).is_err());
    }
}
