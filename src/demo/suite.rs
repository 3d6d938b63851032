//! The hard VQ3D suite (`demo --suite hard`, and `cargo bench --bench vq3d_suite` with more and
//! longer clips): several `synth --preset hard --revisits --depth-error 1` clips, each run end to
//! end (synth → reconstruct → register → localize) under every [`CONFIGS`] row, and one table
//! over all queries of the suite with Table 1's columns (Succ, Succ*, L2, angle, QwP), plus per
//! row the registered fraction, sub-models, frames posed by interpolation and their error
//! against the truth by gap length, the wall time per clip, and why queries went unanswered
//! (the tool's reasons, and the hazard the clip's truth shows at the frames they lack:
//! `demo/hazards.rs`).
//!
//! The rows: the simulated baseline's poses only; *the method* (COLMAP 3.8 `egoloc`, `register`
//! with the reference filter, the last posed track frame, depth from the depth map); each
//! addition of ours alone on top of it; combinations on the default engine; and *ours*, the
//! additions that measure best together, chosen once for the whole suite. Reconstructions are
//! shared between the rows that use them, and every step resumes, so a rerun into the same
//! folder only scores again.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::Serialize;

pub use super::suite_table::table;
use super::{CONVENTION, Script, clip_camera, copy_features_and_matches, hazards, p};
use crate::engine::Engine;
use crate::pipeline::reconstruct::{ReconstructOptions, ReconstructReport};
use crate::poses::PoseTable;
use crate::vq3d::annotations::AnnotationFile;
use crate::vq3d::localize::FrameChoice;
use crate::vq3d::metrics::{self, Scores};

/// What a suite run is made of.
#[derive(Clone, Debug, Serialize)]
pub struct SuiteOptions {
    pub out: PathBuf,
    /// One clip per seed.
    pub seeds: Vec<u64>,
    pub frames: usize,
    pub width: usize,
    pub height: usize,
    /// Queries per clip.
    pub queries: usize,
    /// `register --fill-gaps N` in the rows that fill gaps.
    pub fill_gaps: usize,
}

/// The first clip's seed; clip k has seed `FIRST_SEED + k`.
pub const FIRST_SEED: u64 = 61;

/// The seeds of a suite of `clips` clips.
pub fn seeds(clips: u64) -> Vec<u64> {
    (0..clips).map(|k| FIRST_SEED + k).collect()
}

impl SuiteOptions {
    /// `demo --suite hard`: the first two of the bench's clips (`cargo bench --bench
    /// vq3d_suite` asks for six through `--clips`). Not shorter ones: at 240 frames COLMAP 3.8
    /// `egoloc` registered 25–64% of a clip (seeds 61–64), because a clip of three parts that
    /// fails to start its second model ("No good initial image pair found": COLMAP relaxes
    /// its initial-pair thresholds only before the first model) loses two thirds of itself,
    /// under the suite's 50–90% window; docs/demo.md.
    pub fn demo(out: PathBuf) -> Self {
        Self {
            out,
            seeds: seeds(2),
            frames: 480,
            width: 320,
            height: 240,
            queries: 10,
            fill_gaps: crate::register::gaps::DEFAULT_FILL_GAPS,
        }
    }
}

/// A reconstruction that rows share.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Recon {
    /// COLMAP 3.8, `egoloc` (the method's).
    Method,
    /// The method's features and matches, plus `--loop-pairs 3` on COLMAP 3.8.
    LoopPairs,
    /// `egoloc` on the default engine (`--engine auto`: pycolmap 4.2.1 where installed).
    DefaultEngine,
    /// [`Recon::DefaultEngine`]'s features and matches, plus `--loop-pairs 3`.
    DefaultLoops,
    /// `--profile long` (keyframe windows, leftovers registered into the merged models, one
    /// final adjustment) on the default engine, from [`Recon::DefaultLoops`]'s features,
    /// matches and loop pairs (`long` extracts and matches as `egoloc` does).
    LongLoops,
    /// The method's features and matches, plus `--retrieve 20` on COLMAP 3.8.
    Retrieval,
    /// [`Recon::DefaultLoops`]'s features, matches and loop pairs, plus `--retrieve 20`: ours.
    Ours,
}

/// `--retrieve K` in the rows that retrieve (docs/register.md).
pub const RETRIEVE_K: usize = 20;

impl Recon {
    /// The folder of this reconstruction in each clip's directory (also its name in the table).
    pub fn dir(self) -> &'static str {
        match self {
            Recon::Method => "method",
            Recon::LoopPairs => "loop_pairs",
            Recon::DefaultEngine => "default_engine",
            Recon::DefaultLoops => "default_engine_loops",
            Recon::LongLoops => "long_loops",
            Recon::Retrieval => "retrieval",
            Recon::Ours => "ours",
        }
    }

    /// The reconstruction whose features and matches this one starts from (a copy of its
    /// database; the stages with the same fingerprint are reused).
    fn base(self) -> Option<Recon> {
        match self {
            Recon::LoopPairs => Some(Recon::Method),
            Recon::DefaultLoops => Some(Recon::DefaultEngine),
            Recon::LongLoops | Recon::Ours => Some(Recon::DefaultLoops),
            Recon::Retrieval => Some(Recon::Method),
            Recon::Method | Recon::DefaultEngine => None,
        }
    }

    fn loop_pairs(self) -> Option<usize> {
        matches!(self, Recon::LoopPairs | Recon::DefaultLoops | Recon::LongLoops | Recon::Ours).then_some(3)
    }

    fn retrieve(self) -> Option<usize> {
        matches!(self, Recon::Retrieval | Recon::Ours).then_some(RETRIEVE_K)
    }

    fn engine(self) -> Engine {
        match self {
            Recon::Method | Recon::LoopPairs | Recon::Retrieval => Engine::Colmap,
            Recon::DefaultEngine | Recon::DefaultLoops | Recon::LongLoops | Recon::Ours => Engine::Auto,
        }
    }

    fn profile(self) -> &'static str {
        if self == Recon::LongLoops { "long" } else { "egoloc" }
    }
}

/// One row of the table: where the poses come from and how the queries are answered.
#[derive(Clone, Copy, Debug)]
pub struct Config {
    pub name: &'static str,
    /// `None`: the baseline's poses only.
    pub recon: Option<Recon>,
    pub fill_gaps: bool,
    /// `register --depth`: sub-models with too few agreeing common frames anchored on depth.
    pub depth_anchor: bool,
    pub frame: FrameChoice,
}

const fn row(name: &'static str, recon: Option<Recon>, fill_gaps: bool, frame: FrameChoice) -> Config {
    Config { name, recon, fill_gaps, depth_anchor: false, frame }
}

/// [`row`] with `register --depth`.
const fn anchored(name: &'static str, recon: Recon, fill_gaps: bool) -> Config {
    Config { name, recon: Some(recon), fill_gaps, depth_anchor: true, frame: FrameChoice::Last }
}

/// The rows, in the table's order: the baseline, the method, each addition alone on top of
/// the method, combinations on the default engine, and ours. Ours maps with `egoloc`, not
/// `long`: on these clips `long`'s keyframe windows register fewer frames (the `long` row).
pub const CONFIGS: [Config; 13] = [
    row("baseline poses only", None, false, FrameChoice::Last),
    row("the method (COLMAP 3.8 egoloc)", Some(Recon::Method), false, FrameChoice::Last),
    row("method + default engine", Some(Recon::DefaultEngine), false, FrameChoice::Last),
    row("method + loop pairs", Some(Recon::LoopPairs), false, FrameChoice::Last),
    row("method + retrieval", Some(Recon::Retrieval), false, FrameChoice::Last),
    row("method + gap filling", Some(Recon::Method), true, FrameChoice::Last),
    row("method + median track frame", Some(Recon::Method), false, FrameChoice::Median),
    anchored("method + depth anchor", Recon::Method, false),
    row("default engine + gap filling", Some(Recon::DefaultEngine), true, FrameChoice::Last),
    row("default engine + loop pairs", Some(Recon::DefaultLoops), false, FrameChoice::Last),
    row("default engine + long + loop pairs + gap filling", Some(Recon::LongLoops), true, FrameChoice::Last),
    row("default engine + loop pairs + gap filling", Some(Recon::DefaultLoops), true, FrameChoice::Last),
    anchored("ours (default engine + loop pairs + retrieval + gap filling + depth anchor)", Recon::Ours, true),
];

/// The reconstructions whose gaps the study fills up to [`GAP_STUDY_MAX`] frames: the method's
/// and ours'.
pub const GAP_STUDY: [Recon; 2] = [Recon::Method, Recon::Ours];
/// The longest gap the study fills (`register --fill-gaps 6`), beyond any default worth having.
pub const GAP_STUDY_MAX: usize = 6;
/// The rotation error a gap length's median may reach for the default `--fill-gaps` to cover it.
pub const GAP_ROTATION_LIMIT_DEG: f64 = 5.0;

/// Interpolated frames of one gap length against the truth.
#[derive(Clone, Debug, Default, Serialize)]
pub struct GapRow {
    pub gap: usize,
    pub frames: usize,
    pub rotation_median_deg: f64,
    /// The mean, which a few frames inside fast turns pull up.
    pub rotation_mean_deg: f64,
    pub center_median_m: f64,
}

/// One row's results over the whole suite.
#[derive(Clone, Debug, Serialize)]
pub struct SuiteRow {
    pub name: String,
    pub scores: Scores,
    /// Mean over clips of COLMAP's registered fraction (`None` for the baseline row).
    pub registered_fraction: Option<f64>,
    /// The lowest and highest registered fraction of a clip (the preset's 50–90% window is
    /// per clip).
    pub registered_range: Option<[f64; 2]>,
    /// Sub-models over all clips.
    pub sub_models: usize,
    /// Mean over clips of the frames with a real world pose (not interpolated).
    pub world_posed_fraction: f64,
    pub interpolated_frames: usize,
    pub interpolated_by_gap: Vec<GapRow>,
    /// The frames of gaps longer than `--fill-gaps` (posed from verified pairs, `register
    /// --database`) against the truth, pooled (`gap` 0; `None` without any).
    pub from_pairs: Option<GapRow>,
    /// Mean over clips of the reconstruction's stage time (extraction, matching, mapping).
    pub wall_per_clip_s: Option<f64>,
    pub unanswered: BTreeMap<String, usize>,
    /// The unanswered queries by the hazard at the frames they lack a pose for
    /// ([`hazards::ClipHazards::label`]; the clip's truth, not the tool's knowledge).
    pub unanswered_by_hazard: BTreeMap<String, usize>,
}

/// Every gap of up to [`GAP_STUDY_MAX`] frames filled in [`GAP_STUDY`]'s reconstructions, and
/// the error of the interpolated frames against the truth, pooled over both and every clip:
/// the evidence for the default `--fill-gaps`.
#[derive(Clone, Debug, Serialize)]
pub struct GapStudy {
    pub reconstructions: Vec<Recon>,
    pub max_gap: usize,
    pub by_gap: Vec<GapRow>,
    /// The same gaps filled with `--gap-motion linear` (SLERP and a straight line), for comparison.
    pub linear_by_gap: Vec<GapRow>,
    /// The largest measured gap length N such that every measured gap length up to N has a
    /// median rotation error within [`GAP_ROTATION_LIMIT_DEG`] (0: not even the shortest).
    pub largest_gap_within_limit: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct SuiteResults {
    pub options: SuiteOptions,
    pub queries: usize,
    pub rows: Vec<SuiteRow>,
    pub gap_study: GapStudy,
    /// Every query's query frame by its hazard (what the suite asks, whatever a row answers).
    pub query_frame_hazards: BTreeMap<String, usize>,
    pub commands: Vec<String>,
}

/// Rotation (°) and centre (m) errors of interpolated frames, by gap length.
type GapErrors = BTreeMap<usize, (Vec<f64>, Vec<f64>)>;

/// Adds the errors of `table`'s interpolated frames against `truth` to `into`.
fn add_gap_errors(table: &PoseTable, truth: &PoseTable, into: &mut GapErrors) {
    for (&f, &g) in &table.interpolated_gap {
        if let (Some(p), Some(t)) = (table.pose(f, true), truth.pose(f, false)) {
            let e = into.entry(g).or_default();
            e.0.push(crate::geometry::rotation_angle_deg(&(t.rotation * p.rotation.inverse())));
            e.1.push((t.center() - p.center()).norm());
        }
    }
}

/// The medians per gap length, sorted by it.
fn gap_rows(errors: GapErrors) -> Vec<GapRow> {
    let med = |v: &mut Vec<f64>| crate::geometry::robust::median_in_place(v).unwrap_or(f64::NAN);
    errors
        .into_iter()
        .map(|(gap, (mut r, mut c))| GapRow {
            gap,
            frames: r.len(),
            rotation_mean_deg: r.iter().sum::<f64>() / r.len().max(1) as f64,
            rotation_median_deg: med(&mut r),
            center_median_m: med(&mut c),
        })
        .collect()
}

/// The largest measured gap length N such that every measured gap length up to N is within
/// the limit (a length no gap had says nothing either way); 0 when the shortest fails.
fn largest_gap_within_limit(rows: &[GapRow]) -> usize {
    rows.iter().take_while(|r| r.rotation_median_deg <= GAP_ROTATION_LIMIT_DEG).last().map_or(0, |r| r.gap)
}

/// What one clip contributes to a row.
#[derive(Default)]
struct RowParts {
    predictions: Vec<AnnotationFile>,
    registered: Vec<f64>,
    sub_models: usize,
    world_posed: Vec<f64>,
    interp: GapErrors,
    walls: Vec<f64>,
    hazards: BTreeMap<String, usize>,
}

/// Runs the suite into `opts.out` (`results.json`, `table.md`) and returns the results.
pub async fn run_suite(opts: &SuiteOptions) -> anyhow::Result<SuiteResults> {
    anyhow::ensure!(!opts.seeds.is_empty(), "the suite needs at least one clip");
    let out = &opts.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let exe = std::env::current_exe().context("locating the vq3d-colmap binary")?;
    let mut script = Script { exe, commands: Vec::new(), logs: out.join("logs") };
    std::fs::create_dir_all(&script.logs).with_context(|| format!("creating {}", script.logs.display()))?;
    let mut parts: Vec<RowParts> = CONFIGS.iter().map(|_| RowParts::default()).collect();
    let (mut study, mut linear_study) = (GapErrors::new(), GapErrors::new());
    let mut query_frame_hazards = BTreeMap::new();
    for &seed in &opts.seeds {
        let dir = out.join(format!("clip_{seed}"));
        let clip = dir.join("clip");
        make_clip(&mut script, opts, seed, &clip).await?;
        let truth = PoseTable::read_any(&clip.join("gt/poses.json"), None)
            .with_context(|| format!("reading {}", clip.join("gt/poses.json").display()))?;
        let hz = hazards::ClipHazards::read(&clip)?;
        hz.add_query_frames(&mut query_frame_hazards);
        let mut reports: BTreeMap<Recon, ReconstructReport> = BTreeMap::new();
        for (i, c) in CONFIGS.iter().enumerate() {
            let poses = match c.recon {
                None => clip.join("baseline"),
                Some(r) => {
                    ensure_reconstructed(&mut script, &dir, &clip, r, &mut reports).await?;
                    let tag = |on: bool, t: &'static str| if on { t } else { "" };
                    let reg = dir.join(format!(
                        "registered_{}{}{}",
                        r.dir(),
                        tag(c.fill_gaps, "_gaps"),
                        tag(c.depth_anchor, "_anchor")
                    ));
                    let fill = if c.fill_gaps { Fill::WithPairs(opts.fill_gaps) } else { Fill::None };
                    register(&mut script, &dir.join(r.dir()), &clip, &reg, fill, c.depth_anchor).await?;
                    reg.join("poses.json")
                }
            };
            let pred = dir.join(format!("predictions_{i}.json"));
            localize(&mut script, &clip, &poses, c.frame, &pred).await?;
            let part = &mut parts[i];
            let predictions = AnnotationFile::read(&pred)?;
            hazards::add_unanswered(&predictions, &hz, &mut part.hazards);
            part.predictions.push(predictions);
            let table = PoseTable::read_any(&poses, None).with_context(|| format!("reading {}", poses.display()))?;
            let real = (0..table.len()).filter(|&f| table.pose(f, true).is_some() && table.gap_of(f).is_none());
            part.world_posed.push(real.count() as f64 / opts.frames as f64);
            add_gap_errors(&table, &truth, &mut part.interp);
            if let Some(r) = c.recon.and_then(|r| reports.get(&r)) {
                if let Some(m) = &r.model {
                    part.registered.push(m.fraction_posed);
                    part.sub_models += m.sub_models.len();
                }
                part.walls.push(r.stages.iter().map(|s| s.wall_s).sum());
            }
        }
        for (r, linear) in GAP_STUDY.into_iter().flat_map(|r| [(r, false), (r, true)]) {
            ensure_reconstructed(&mut script, &dir, &clip, r, &mut reports).await?;
            let reg = dir.join(format!("registered_{}_study{}", r.dir(), if linear { "_linear" } else { "" }));
            let fill = Fill::InterpolateOnly(GAP_STUDY_MAX, linear);
            register(&mut script, &dir.join(r.dir()), &clip, &reg, fill, false).await?;
            let poses = reg.join("poses.json");
            let table = PoseTable::read_any(&poses, None).with_context(|| format!("reading {}", poses.display()))?;
            add_gap_errors(&table, &truth, if linear { &mut linear_study } else { &mut study });
        }
    }
    let rows = CONFIGS
        .iter()
        .zip(parts)
        .map(|(c, part)| summarize(c, part, opts.fill_gaps))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let by_gap = gap_rows(study);
    let gap_study = GapStudy {
        reconstructions: GAP_STUDY.to_vec(),
        max_gap: GAP_STUDY_MAX,
        largest_gap_within_limit: largest_gap_within_limit(&by_gap),
        by_gap,
        linear_by_gap: gap_rows(linear_study),
    };
    let results = SuiteResults {
        options: opts.clone(),
        queries: rows[0].scores.total,
        rows,
        gap_study,
        query_frame_hazards,
        commands: script.commands.clone(),
    };
    crate::io_util::write_json_atomic(&out.join("results.json"), &results)
        .with_context(|| format!("writing {}", out.join("results.json").display()))?;
    let md = out.join("table.md");
    crate::io_util::write_bytes_atomic(&md, table(&results).as_bytes())
        .with_context(|| format!("writing {}", md.display()))?;
    Ok(results)
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// One row over all clips: every clip's answers scored as one file.
fn summarize(c: &Config, part: RowParts, fill: usize) -> anyhow::Result<SuiteRow> {
    let mut all = AnnotationFile { videos: Vec::new(), extra: Default::default() };
    for f in part.predictions {
        all.videos.extend(f.videos);
    }
    let ev = metrics::evaluate(&all, CONVENTION).with_context(|| format!("scoring the row {}", c.name))?;
    let mut unanswered: BTreeMap<String, usize> = BTreeMap::new();
    for reasons in metrics::reasons_per_clip(&all).into_values() {
        for (k, n) in reasons {
            *unanswered.entry(k).or_default() += n;
        }
    }
    let interpolated_frames = part.interp.values().map(|(r, _)| r.len()).sum();
    // Interpolation never fills more than `fill` frames between two ends: a longer gap is a
    // frame posed from a verified pair.
    let mut longer = GapErrors::new();
    for (_, (r, c)) in part.interp.range(fill + 1..) {
        let e = longer.entry(0).or_default();
        e.0.extend(r);
        e.1.extend(c);
    }
    let from_pairs = gap_rows(longer).into_iter().next();
    let interpolated_by_gap = gap_rows(part.interp);
    Ok(SuiteRow {
        name: c.name.to_string(),
        scores: ev.scores,
        registered_fraction: mean(&part.registered),
        registered_range: (!part.registered.is_empty()).then(|| {
            let lo = part.registered.iter().copied().fold(f64::INFINITY, f64::min);
            [lo, part.registered.iter().copied().fold(lo, f64::max)]
        }),
        sub_models: part.sub_models,
        world_posed_fraction: mean(&part.world_posed).unwrap_or(0.0),
        interpolated_frames,
        interpolated_by_gap,
        from_pairs,
        wall_per_clip_s: mean(&part.walls),
        unanswered,
        unanswered_by_hazard: part.hazards,
    })
}

/// Frames per tracking break in a suite clip: the hard preset's other hazards come at a rate
/// per 100 frames, and the breaks follow the clip's length too, so that a shorter clip is not
/// harder than a longer one (four fixed breaks left COLMAP 3.8 `egoloc` 35–54% of 240-frame
/// clips, under the 50–90% the suite asks of its clips; 46–76% of 480-frame ones).
pub const FRAMES_PER_BREAK: usize = 120;

/// The breaks of a suite clip of `frames` frames: one per [`FRAMES_PER_BREAK`], at least the
/// two a revisit needs.
pub fn breaks(frames: usize) -> usize {
    (frames / FRAMES_PER_BREAK).max(2)
}

/// The clip of `seed`, unless an earlier run made it.
async fn make_clip(script: &mut Script, opts: &SuiteOptions, seed: u64, clip: &Path) -> anyhow::Result<()> {
    if clip.join("gt/poses.json").is_file() && clip.join("clip.json").is_file() {
        return Ok(());
    }
    let n = |v: usize| v.to_string();
    let args = [
        "synth".to_string(),
        "--out".into(),
        p(clip),
        "--preset".into(),
        "hard".into(),
        "--revisits".into(),
        "--breaks".into(),
        breaks(opts.frames).to_string(),
        "--depth-error".into(),
        "1".into(),
        "--frames".into(),
        n(opts.frames),
        "--width".into(),
        n(opts.width),
        "--height".into(),
        n(opts.height),
        "--queries".into(),
        n(opts.queries),
        "--seed".into(),
        seed.to_string(),
        "--baseline-coverage".into(),
        "0.15".into(),
    ];
    script.run_owned("synth", &args).await
}

/// The reconstruction `r` of a clip, and before it those it starts from ([`Recon::base`]),
/// unless `reports` has them already; their reports go into `reports`.
async fn ensure_reconstructed(
    script: &mut Script,
    dir: &Path,
    clip: &Path,
    r: Recon,
    reports: &mut BTreeMap<Recon, ReconstructReport>,
) -> anyhow::Result<()> {
    let mut chain = vec![r];
    while let Some(b) = chain.last().and_then(|x| x.base()) {
        chain.push(b);
    }
    for x in chain.into_iter().rev() {
        if let std::collections::btree_map::Entry::Vacant(e) = reports.entry(x) {
            e.insert(reconstruct(script, dir, clip, x).await?);
        }
    }
    Ok(())
}

/// The reconstruction `r` of a clip in `dir/<r>/`, starting from a copy of the features and
/// matches of [`Recon::base`] (reconstructed before). Returns its report.
async fn reconstruct(script: &mut Script, dir: &Path, clip: &Path, r: Recon) -> anyhow::Result<ReconstructReport> {
    let ws = dir.join(r.dir());
    if let Some(base) = r.base()
        && !ws.join("manifest.json").is_file()
    {
        copy_features_and_matches(&dir.join(base.dir()), &ws)?;
    }
    let (camera_model, camera_params) = clip_camera(clip)?;
    let rec = ReconstructOptions {
        images: Some(clip.join("images")),
        workspace: ws.clone(),
        loop_pairs: r.loop_pairs(),
        retrieve: r.retrieve(),
        profile: r.profile().into(),
        camera_model: Some(camera_model),
        camera_params,
        engine: r.engine(),
        ground_truth: Some(clip.join("gt/poses.json")),
        progress: false,
        ..Default::default()
    };
    let args: Vec<String> =
        crate::cli::reconstruct::to_cli_args(&rec).iter().map(|a| a.to_string_lossy().into_owned()).collect();
    script.run_owned("reconstruct", &args).await?;
    let path = ws.join(crate::pipeline::reconstruct::REPORT);
    ReconstructReport::read(&path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// How a row's `register` fills gaps.
#[derive(Clone, Copy)]
enum Fill {
    None,
    /// `--fill-gaps N --database WS/database.db`: short gaps and the frames of longer ones
    /// with a verified pair (the rows).
    WithPairs(usize),
    /// `--fill-gaps N` alone: interpolation only (the gap study measures it), `--gap-motion
    /// linear` when true.
    InterpolateOnly(usize, bool),
}

/// `register` of `ws`'s sub-models on the clip's baseline (the method's reference filter), with
/// `--depth` (the clip's depth maps) when `anchor`.
async fn register(
    script: &mut Script,
    ws: &Path,
    clip: &Path,
    out: &Path,
    fill: Fill,
    anchor: bool,
) -> anyhow::Result<()> {
    let mut args: Vec<String> = ["register", "--model"].map(String::from).to_vec();
    args.extend([p(&ws.join("sparse")), "--reference".into(), p(&clip.join("baseline"))]);
    args.extend(["--frames".into(), p(&ws.join("frames.json")), "--out".into(), p(out)]);
    args.extend(["--reference-filter".into(), "good".into()]);
    if anchor {
        args.extend(["--depth".into(), p(&clip.join("depth"))]);
    }
    match fill {
        Fill::None => {}
        Fill::WithPairs(n) => {
            args.extend(["--fill-gaps".into(), n.to_string(), "--database".into(), p(&ws.join("database.db"))]);
        }
        Fill::InterpolateOnly(n, linear) => {
            args.extend(["--fill-gaps".into(), n.to_string()]);
            args.extend(linear.then(|| ["--gap-motion".into(), "linear".into()]).into_iter().flatten());
        }
    }
    script.run_owned("register", &args).await
}

/// `localize` of the clip's queries with `poses`, depth from the depth maps.
async fn localize(
    script: &mut Script,
    clip: &Path,
    poses: &Path,
    frame: FrameChoice,
    out: &Path,
) -> anyhow::Result<()> {
    let frame = clap::ValueEnum::to_possible_value(&frame).map(|x| x.get_name().to_string()).unwrap_or_default();
    let mut args: Vec<String> = ["localize", "--annotations"].map(String::from).to_vec();
    args.extend([p(&clip.join("annotations.json")), "--tracks".into(), p(&clip.join("tracks.json"))]);
    args.extend(["--poses".into(), p(poses), "--depth".into(), p(&clip.join("depth"))]);
    args.extend(["--intrinsics".into(), p(&clip.join("gt/sparse/0")), "--frame".into(), frame]);
    args.extend(["--out".into(), p(out)]);
    script.run_owned("localize", &args).await
}

#[cfg(test)]
mod tests {
    use super::*;

    fn g(gap: usize, rot: f64) -> GapRow {
        GapRow { gap, frames: 1, rotation_median_deg: rot, rotation_mean_deg: rot, center_median_m: 0.0 }
    }

    #[test]
    fn the_default_gap_is_the_last_length_before_the_first_one_over_the_limit() {
        assert_eq!(largest_gap_within_limit(&[g(1, 1.0), g(2, 3.2), g(3, 1.5), g(4, 8.6), g(5, 2.0)]), 3);
        // A length no gap had neither counts nor stops the count.
        assert_eq!(largest_gap_within_limit(&[g(2, 4.5), g(4, 8.3)]), 2);
        assert_eq!(largest_gap_within_limit(&[g(1, 5.1), g(2, 1.0)]), 0);
        assert_eq!(largest_gap_within_limit(&[]), 0);
    }
}
