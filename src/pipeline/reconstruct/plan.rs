//! Options → plan: the pure part of `reconstruct`. From the validated options, the profile and
//! what is known of the installed COLMAP, build each COLMAP stage's option list and, once the
//! frames are known, the stage commands with their chained fingerprints. Nothing here runs a
//! process or touches the workspace, so all of it is unit-tested without COLMAP.

use std::path::{Path, PathBuf};

use super::manifest::Fingerprint;
use super::options::ReconstructOptions;
use super::{DATABASE, ReconstructError, SPARSE, STAGING};
use crate::colmap::profile::{Matcher, Profile, get_option, set_option};
use crate::colmap::runner::{ProgressKind, StageCommand};
use crate::ego4d::intrinsics::FixedCamera;
use crate::engine::pycolmap::PycolmapError;
use crate::engine::{Backend, Op};
use crate::loops::LoopOptions;
use crate::matching::ExactPlan;
use crate::pipeline::chunked::ChunkOptions;
use crate::pipeline::reconstruct::frames::IMAGE_LIST;
use crate::pipeline::retrieve::{RETRIEVE_DB, RETRIEVE_PAIRS, RetrievePlan};

/// Where everything of one workspace lives.
#[derive(Clone, Debug)]
pub struct Paths {
    pub ws: PathBuf,
    pub staging: PathBuf,
    pub logs: PathBuf,
    pub db: PathBuf,
    pub sparse: PathBuf,
    /// The database as the running stage writes it, moved to `db` when the stage succeeds.
    pub stage_db: PathBuf,
    /// The mapper's output, moved to `sparse` when it succeeds.
    pub stage_sparse: PathBuf,
    pub image_dir: PathBuf,
    pub image_list: PathBuf,
    /// The loop-closure candidates (`name1 name2` lines) and their report, committed with the
    /// database after `matches_importer` ran on them.
    pub loop_pairs: PathBuf,
    pub loop_report: PathBuf,
    pub stage_loop_pairs: PathBuf,
    pub stage_loop_report: PathBuf,
    /// Exact matching's raw match list, read by `matches_importer` and removed after it.
    pub stage_exact_matches: PathBuf,
    /// Exact matching's figures (`report.json`'s `exact_matching`), committed with the
    /// matcher's database so that a reused matcher stage reports them too.
    pub exact_report: PathBuf,
    pub stage_exact_report: PathBuf,
}

/// File names of the loop-closure stage's outputs in the workspace.
pub const LOOP_PAIRS: &str = "loop_pairs.txt";
pub const LOOP_REPORT: &str = "loop_pairs.json";
/// Exact matching's raw match list in staging.
pub const EXACT_MATCHES: &str = "exact_matches.txt";
/// Exact matching's figures in the workspace.
pub const EXACT_REPORT: &str = "exact_matching.json";

impl Paths {
    pub fn new(ws: &Path, opts: &ReconstructOptions) -> Self {
        let staging = ws.join(STAGING);
        Self {
            ws: ws.to_path_buf(),
            logs: ws.join("logs"),
            db: ws.join(DATABASE),
            sparse: ws.join(SPARSE),
            stage_db: staging.join(DATABASE),
            stage_sparse: staging.join(SPARSE),
            image_dir: match (&opts.images, &opts.video) {
                (Some(d), _) => abs(d),
                _ => ws.join("images"),
            },
            image_list: ws.join(IMAGE_LIST),
            loop_pairs: ws.join(LOOP_PAIRS),
            loop_report: ws.join(LOOP_REPORT),
            stage_loop_pairs: staging.join(LOOP_PAIRS),
            stage_loop_report: staging.join(LOOP_REPORT),
            stage_exact_matches: staging.join(EXACT_MATCHES),
            exact_report: ws.join(EXACT_REPORT),
            stage_exact_report: staging.join(EXACT_REPORT),
            staging,
        }
    }
}

pub fn abs(p: &Path) -> PathBuf {
    std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf())
}

/// The option lists of the three COLMAP stages, before validation against the binary.
#[derive(Clone, Debug, PartialEq)]
pub struct StageOptions {
    pub matcher: Matcher,
    pub feature_extractor: Vec<(String, String)>,
    pub matching: Vec<(String, String)>,
    pub mapper: Vec<(String, String)>,
    /// With loop pairs: the finder's options and `matches_importer`'s option list.
    pub loops: Option<(LoopOptions, Vec<(String, String)>)>,
    /// With chunked mapping: how the clip is cut, and the final adjustment's options.
    pub chunking: Option<Chunking>,
    /// With exact matching: the pairs and tests; `matching` is then `matches_importer`'s
    /// list (raw mode), and the loop pairs are matched exactly too.
    pub exact: Option<ExactPlan>,
    /// With `--retrieve K`: the step after the mapper ([`crate::pipeline::retrieve`]).
    pub retrieve: Option<RetrievePlan>,
}

impl StageOptions {
    /// The COLMAP command of the matching stage.
    pub fn matching_command(&self) -> &'static str {
        if self.exact.is_some() { "matches_importer" } else { self.matcher.command() }
    }
}

/// Chunked mapping in a plan.
#[derive(Clone, Debug, PartialEq)]
pub struct Chunking {
    pub options: ChunkOptions,
    /// `bundle_adjuster`'s option list (paths are set per merged model); the COLMAP CLI
    /// engine's final adjustment.
    pub ba_options: Vec<(String, String)>,
    /// The mapper's option list in COLMAP's CLI names, kept by an engine that rewrites
    /// [`StageOptions::mapper`] in its own names (pycolmap): windows add their paths, threads
    /// and camera flags to it in these names and translate it each.
    pub cli_mapper: Option<Vec<(String, String)>>,
}

/// `bundle_adjuster`'s options for merged models: the mapper's choice of which intrinsics to
/// refine (fixed intrinsics stay fixed) and its global bundle adjustment's schedule (iterations
/// and tolerances), then the profile's `[bundle_adjuster]` table and `--colmap-option
/// bundle_adjuster:…` overrides.
///
/// Why the mapper's schedule: `bundle_adjuster`'s own defaults are 100 iterations with every
/// tolerance at 0, so it always runs all 100; every window's model has already been through
/// the mapper's global adjustments, and the merged model only needs its joins settled. At 960
/// frames the 100-iteration adjustment was 97 s of a 347 s chunked run (docs/reconstruct.md).
pub fn bundle_adjuster_options(
    mapper: &[(String, String)],
    profile: &Profile,
    opts: &ReconstructOptions,
) -> Vec<(String, String)> {
    let mut o = Vec::new();
    for what in ["refine_focal_length", "refine_principal_point", "refine_extra_params"] {
        if let Some(v) = get_option(mapper, &format!("Mapper.ba_{what}")) {
            o.push((format!("BundleAdjustment.{what}"), v.to_string()));
        }
    }
    // COLMAP 3.8's mapper default for the global schedule is 50 iterations.
    let iterations = get_option(mapper, "Mapper.ba_global_max_num_iterations").unwrap_or("50");
    o.push(("BundleAdjustment.max_num_iterations".into(), iterations.to_string()));
    if let Some(v) = get_option(mapper, "Mapper.ba_global_function_tolerance") {
        o.push(("BundleAdjustment.function_tolerance".into(), v.to_string()));
    }
    merged(profile, opts, &["bundle_adjuster"], Vec::new()).into_iter().for_each(|(k, v)| set_option(&mut o, &k, v));
    o
}

/// Builds every stage's option list: profile, then `--colmap-option` overrides, then what
/// `reconstruct` itself must set (paths, threads, the camera, CPU-only SIFT on a build without
/// CUDA).
pub fn stage_options(
    opts: &ReconstructOptions,
    profile: &Profile,
    cuda: bool,
    paths: &Paths,
    fixed_camera: Option<&FixedCamera>,
) -> Result<StageOptions, ReconstructError> {
    let matcher = opts.matcher.unwrap_or(profile.matcher);
    let s = |p: &Path| p.display().to_string();
    let gpu = |name: &str, table_opts: &[(String, String)]| -> Option<(String, String)> {
        // On a build without CUDA, GPU SIFT aborts without a display: always CPU there.
        if !cuda || get_option(table_opts, name).is_none() { Some((name.to_string(), "0".into())) } else { None }
    };
    let threads = opts.threads.map(|t| t.to_string());

    let mut fx = vec![
        ("database_path".to_string(), s(&paths.stage_db)),
        ("image_path".to_string(), s(&paths.image_dir)),
        ("image_list_path".to_string(), s(&paths.image_list)),
        ("ImageReader.single_camera".to_string(), "1".to_string()),
    ];
    if let Some(m) = &opts.camera_model {
        fx.push(("ImageReader.camera_model".into(), m.to_ascii_uppercase()));
    }
    if let Some(p) = &opts.camera_params {
        fx.push(("ImageReader.camera_params".into(), p.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",")));
    }
    if let Some(cam) = fixed_camera {
        fx.extend(cam.feature_extractor_options());
    }
    if let Some(px) = opts.max_image_size {
        fx.push(("SiftExtraction.max_image_size".into(), px.to_string()));
    }
    if let Some(t) = &threads {
        fx.push(("SiftExtraction.num_threads".into(), t.clone()));
    }
    fx.extend(gpu("SiftExtraction.use_gpu", profile.stage("feature_extractor")));

    let mtable = matcher_table(matcher);
    let mut m = vec![("database_path".to_string(), s(&paths.stage_db))];
    if let Some(t) = &threads {
        m.push(("SiftMatching.num_threads".into(), t.clone()));
    }
    let mut m_probe = profile.stage("matching").to_vec();
    m_probe.extend(profile.stage(mtable).iter().cloned());
    m.extend(gpu("SiftMatching.use_gpu", &m_probe));
    if matcher == Matcher::Sequential {
        match &opts.vocab_tree {
            Some(v) => {
                m.push(("SequentialMatching.loop_detection".into(), "1".into()));
                m.push(("SequentialMatching.vocab_tree_path".into(), s(&abs(v))));
            }
            None => {
                let asked =
                    get_option(profile.stage(mtable), "SequentialMatching.loop_detection").is_some_and(|v| v != "0");
                let has_tree = get_option(profile.stage(mtable), "SequentialMatching.vocab_tree_path")
                    .is_some_and(|v| !v.is_empty());
                if asked && !has_tree {
                    return Err(ReconstructError::Input(format!(
                        "profile {}: SequentialMatching.loop_detection needs a vocabulary tree (--vocab-tree FILE or SequentialMatching.vocab_tree_path); without one COLMAP aborts after matching",
                        profile.name
                    )));
                }
            }
        }
    }

    let mut map = vec![
        ("database_path".to_string(), s(&paths.db)),
        ("image_path".to_string(), s(&paths.image_dir)),
        ("output_path".to_string(), s(&paths.stage_sparse)),
    ];
    if let Some(t) = &threads {
        map.push(("Mapper.num_threads".into(), t.clone()));
    }
    if let Some(cam) = fixed_camera {
        map.extend(cam.mapper_options());
    }
    let mut matching = merged(profile, opts, &["matching", mtable], m);
    // The loop finder's sequential window: the matcher's overlap, whoever matches.
    let loop_window = get_option(&matching, "SequentialMatching.overlap").and_then(|v| v.parse().ok()).unwrap_or(10);
    let exact = if opts.exact_matching || profile.exact_matching == Some(true) {
        if opts.vocab_tree.is_some() {
            return Err(ReconstructError::Input(
                "--exact-matching has no vocabulary-tree loop detection (--vocab-tree): use --loop-pairs K".into(),
            ));
        }
        let (plan, rest) = ExactPlan::from_options(matcher, &matching).map_err(|e| {
            ReconstructError::Input(format!("matching options (profile {}, --colmap-option): {e}", profile.name))
        })?;
        let mut imp = vec![
            ("database_path".to_string(), s(&paths.stage_db)),
            ("match_list_path".to_string(), s(&paths.stage_exact_matches)),
            ("match_type".to_string(), "raw".to_string()),
        ];
        imp.extend(rest);
        matching = imp;
        Some(plan)
    } else {
        None
    };
    // `matches_importer`'s list for a pair list (loop pairs, retrieval): the clip's matching
    // options (`[matching]`), never those of the sequential or exhaustive matcher. Both keep
    // outside the sequential window, the matcher's overlap (`loop_window`).
    let import = |db: &Path, list: &Path, kind: &str| {
        let mut imp = vec![
            ("database_path".to_string(), s(db)),
            ("match_list_path".to_string(), s(list)),
            ("match_type".to_string(), kind.to_string()),
        ];
        if let Some(t) = &threads {
            imp.push(("SiftMatching.num_threads".into(), t.clone()));
        }
        imp.extend(gpu("SiftMatching.use_gpu", profile.stage("matching")));
        merged(profile, opts, &["matching"], imp)
    };
    let loops = opts.loop_pairs.or(profile.loop_pairs).filter(|&k| k > 0).map(|k| {
        // With exact matching the candidates are matched in Rust as well, into a raw list.
        let (list, kind) =
            if exact.is_some() { (&paths.stage_exact_matches, "raw") } else { (&paths.stage_loop_pairs, "pairs") };
        (LoopOptions { top_k: k, window: loop_window, ..Default::default() }, import(&paths.stage_db, list, kind))
    });
    let mut mapper = merged(profile, opts, &["mapper"], map);
    let chunk_options = super::options::resolve_chunking(opts, profile)?;
    if chunk_options.is_some() && get_option(&mapper, "Mapper.init_min_tri_angle").is_none() {
        set_option(
            &mut mapper,
            "Mapper.init_min_tri_angle",
            crate::pipeline::chunked::WINDOW_INIT_MIN_TRI_ANGLE_DEG.to_string(),
        );
    }
    let retrieve = retrieve_plan(opts, exact.is_some(), loop_window, &mapper, || {
        import(&paths.staging.join(RETRIEVE_DB), &paths.staging.join(RETRIEVE_PAIRS), "pairs")
    })?;
    let chunking = chunk_options.map(|c| Chunking {
        options: c,
        ba_options: bundle_adjuster_options(&mapper, profile, opts),
        cli_mapper: None,
    });
    Ok(StageOptions {
        matcher,
        feature_extractor: merged(profile, opts, &["feature_extractor"], fx),
        matching,
        mapper,
        loops,
        chunking,
        exact,
        retrieve,
    })
}

/// The profile table that holds a matcher's own options.
pub fn matcher_table(m: Matcher) -> &'static str {
    match m {
        Matcher::Sequential => "sequential_matcher",
        Matcher::Exhaustive => "exhaustive_matcher",
    }
}

/// `--retrieve K`'s step: K candidates per frame outside the matcher's window, matched with
/// `import()`'s list, registered with the mapper's options (CLI names); `None` when off.
fn retrieve_plan(
    opts: &ReconstructOptions,
    exact: bool,
    window: usize,
    mapper: &[(String, String)],
    import: impl FnOnce() -> Vec<(String, String)>,
) -> Result<Option<RetrievePlan>, ReconstructError> {
    let Some(k) = opts.retrieve.filter(|&k| k > 0) else { return Ok(None) };
    if exact {
        return Err(ReconstructError::Input(
            "--retrieve matches its pairs with COLMAP's matcher, which --exact-matching replaces: use one of them"
                .into(),
        ));
    }
    Ok(Some(RetrievePlan {
        options: LoopOptions { top_k: k, window, ..Default::default() },
        import: import(),
        cli_mapper: mapper.to_vec(),
    }))
}

/// One stage's options: the profile's tables, then overrides, then `fixed`.
fn merged(
    profile: &Profile,
    opts: &ReconstructOptions,
    tables: &[&str],
    fixed: Vec<(String, String)>,
) -> Vec<(String, String)> {
    let mut o: Vec<(String, String)> = Vec::new();
    for t in tables {
        for (k, v) in profile.stage(t) {
            set_option(&mut o, k, v.clone());
        }
    }
    for (t, k, v) in &opts.extra_options {
        if tables.contains(&t.as_str()) {
            set_option(&mut o, k.trim_start_matches("--"), v.clone());
        }
    }
    for (k, v) in fixed {
        set_option(&mut o, &k, v);
    }
    o
}

/// A stage ready to run: the command plus its fingerprint.
#[derive(Clone, Debug)]
pub struct Planned {
    pub name: &'static str,
    pub program: PathBuf,
    pub cmd: StageCommand,
    pub fingerprint: String,
    /// The loop-closure stage's finder options (its command is `matches_importer`).
    pub loops: Option<LoopOptions>,
    /// Exact matching: the matcher stage's (and the loop stage's) matches are computed in
    /// Rust before its `matches_importer` runs.
    pub exact: Option<ExactPlan>,
    /// The mapper stage, chunked: the cut, `bundle_adjuster`'s options, and the plain
    /// mapper's fingerprint that the windows chain from (the stage's own `fingerprint` adds
    /// the merge settings).
    pub chunked: Option<ChunkedPlan>,
    /// The mapper stage with `--retrieve`: the step after the mapper, and what runs it.
    pub retrieve: Option<(RetrievePlan, Backend)>,
}

#[derive(Clone, Debug)]
pub struct ChunkedPlan {
    pub options: ChunkOptions,
    pub ba_options: Vec<(String, String)>,
    pub windows_fingerprint: String,
    /// What maps the windows and adjusts the merged models.
    pub engine: Backend,
    /// The mapper's options in COLMAP's CLI names (see [`Chunking::cli_mapper`]); `None`: the
    /// stage's own list is in them.
    pub cli_mapper: Option<Vec<(String, String)>>,
}

impl ChunkedPlan {
    /// The plan of a chunked mapper stage whose plain mapper has `fingerprint`; returns it with
    /// the stage's fingerprint, which adds the cut, the merge settings and the final
    /// adjustment's options (not how many windows run at a time, which changes no result).
    pub fn new(fingerprint: String, c: Chunking, engine: Backend) -> (Self, String) {
        let mut f = Fingerprint::new("chunked");
        let o = &c.options;
        f.field(&fingerprint)
            .field(&format!("{} {} {} {} {}", o.frames, o.overlap, o.min_shared, o.final_ba, o.register_leftovers));
        // Only a stride above 1 enters, so that workspaces mapped before it existed stay valid.
        if o.stride > 1 {
            f.field(&format!("stride {}", o.stride));
        }
        for (k, v) in &c.ba_options {
            f.field(k).field(v);
        }
        let plan = ChunkedPlan {
            options: c.options,
            ba_options: c.ba_options,
            windows_fingerprint: fingerprint,
            engine,
            cli_mapper: c.cli_mapper,
        };
        (plan, f.finish())
    }
}

/// The COLMAP stages in order, with fingerprints chained from `input_fp` (the frames), for
/// option lists already validated against the binary.
pub fn colmap_stages(program: &Path, opts: StageOptions, input_fp: &str, num_frames: u64) -> Vec<Planned> {
    // The binary has every whole-clip operation, so nothing here can be refused.
    stages(&Backend::ColmapCli, program, opts, input_fp, num_frames).unwrap_or_default()
}

/// The stages of a run on `backend` in order (extraction, matching, loop pairs, mapping),
/// whose option lists are already in the backend's names and checked against it, with
/// fingerprints chained from `input_fp` (the frames). `program` runs each command (the
/// binary, or pycolmap's interpreter). Written once for every backend: only the commands and
/// what their fingerprints key on differ ([`Backend::stage_command`],
/// [`Backend::fingerprint_command`]).
pub fn stages(
    backend: &Backend,
    program: &Path,
    opts: StageOptions,
    input_fp: &str,
    num_frames: u64,
) -> Result<Vec<Planned>, PycolmapError> {
    let mk = |stage: &str, op: Op, options: Vec<(String, String)>, progress| {
        backend.stage_command(stage.into(), op, options, progress, num_frames)
    };
    let match_op = if opts.exact.is_some() {
        Op::ImportMatches
    } else {
        Op::Match { sequential: opts.matcher == Matcher::Sequential }
    };
    let exact = opts.exact.clone();
    let mut stages = vec![
        ("feature_extractor", mk("feature_extractor", Op::Extract, opts.feature_extractor, ProgressKind::Files)?, None),
        ("matcher", mk("matcher", match_op, opts.matching, ProgressKind::Matching)?, None),
    ];
    if let Some((lo, imp)) = opts.loops {
        stages.push(("loop_pairs", mk("loop_pairs", Op::ImportMatches, imp, ProgressKind::Matching)?, Some(lo)));
    }
    stages.push(("mapper", mk("mapper", Op::Map, opts.mapper, ProgressKind::Registering)?, None));
    let mut prev = input_fp.to_string();
    let mut chunking = opts.chunking;
    let mut retrieve = opts.retrieve;
    Ok(stages
        .into_iter()
        .map(|(name, cmd, loops)| {
            let mut keyed = cmd.clone();
            keyed.command = backend.fingerprint_command(name, &cmd);
            let mut fingerprint = stage_fingerprint(&prev, &keyed);
            let exact = exact.clone().filter(|_| name == "matcher" || name == "loop_pairs");
            if let Some(e) = &exact {
                // The pairs and tests decide the matches (the importer's options only verify).
                let mut f = Fingerprint::new("exact_matching");
                f.field(&fingerprint).field(&serde_json::to_string(e).unwrap_or_default());
                fingerprint = f.finish();
            }
            if let Some(lo) = &loops {
                // The finder's options decide the pairs as much as COLMAP's do.
                let mut f = Fingerprint::new("loop_pairs");
                f.field(&fingerprint).field(&serde_json::to_string(lo).unwrap_or_default());
                fingerprint = f.finish();
            }
            let mut chunked = None;
            if name == "mapper"
                && let Some(c) = chunking.take()
            {
                let (plan, f) = ChunkedPlan::new(fingerprint, c, backend.clone());
                chunked = Some(plan);
                fingerprint = f;
            }
            let mut retrieval = None;
            if name == "mapper"
                && let Some(r) = retrieve.take()
            {
                // The step's candidates per frame and window decide what it adds.
                let mut f = Fingerprint::new("retrieve");
                f.field(&fingerprint).field(&format!("{} {}", r.options.top_k, r.options.window));
                fingerprint = f.finish();
                retrieval = Some((r, backend.clone()));
            }
            prev = fingerprint.clone();
            Planned {
                name,
                program: program.to_path_buf(),
                cmd,
                fingerprint,
                loops,
                exact,
                chunked,
                retrieve: retrieval,
            }
        })
        .collect())
}

/// Option names left out of fingerprints: paths (the content they point to is fingerprinted
/// instead) and settings that do not change results.
fn fingerprinted(name: &str) -> bool {
    !matches!(
        name,
        "database_path"
            | "image_path"
            | "output_path"
            | "image_list_path"
            | "match_list_path"
            | "input_path"
            | "log_to_stderr"
            | "log_level"
    ) && !name.ends_with(".num_threads")
        && !name.ends_with(".use_gpu")
        && !name.ends_with(".gpu_index")
}

pub fn stage_fingerprint(prev: &str, cmd: &StageCommand) -> String {
    let mut f = Fingerprint::new(&cmd.stage);
    f.field(prev).field(&cmd.command);
    let mut opts: Vec<_> = cmd.options.iter().filter(|(k, _)| fingerprinted(k)).collect();
    opts.sort();
    for (k, v) in opts {
        f.field(k).field(v);
    }
    f.finish()
}

#[cfg(test)]
#[path = "plan_tests.rs"]
mod tests;
