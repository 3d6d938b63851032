//! `reconstruct`: a video or a folder of frames → COLMAP sparse model(s) in a workspace.
//!
//! Stages: `frames` (ffmpeg, only for a video), `feature_extractor`, `matcher`
//! (`sequential_matcher` or `exhaustive_matcher`), `mapper`. Before any stage runs, every COLMAP
//! option is checked against the installed binary. Each stage writes into a staging location
//! that is moved into place only when it succeeds, and is recorded in `WS/manifest.json` with a
//! fingerprint of its inputs and options, so that a rerun skips what is finished and an
//! interrupted stage leaves nothing half-written.
//!
//! Workspace layout: `database.db`, `sparse/0..n/`, `images/` (video only), `image_list.txt`,
//! `frames.json`, `logs/<stage>.log`, `manifest.json`, `report.json`.

pub mod frames;
pub mod ground_truth;
pub mod manifest;
pub mod stats;

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use tokio::sync::watch;

use crate::colmap::profile::{Matcher, Profile, ProfileError, get_option, set_option};
use crate::colmap::runner::{self, CancelReason, Colmap, ProgressKind, RunnerError, StageCommand};
use crate::pipeline::ego4d_intrinsics::{self, FixedCamera};
use crate::pipeline::frames::FrameMap;
use frames::{FRAMES_JSON, IMAGE_LIST};
use manifest::{Fingerprint, Manifest, StageRecord};
pub use stats::{DatabaseStats, ModelStats, SubModelStats};

pub const DATABASE: &str = "database.db";
pub const SPARSE: &str = "sparse";
pub const REPORT: &str = "report.json";
const STAGING: &str = ".staging";

/// Everything `reconstruct` needs. Build with `..Default::default()`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ReconstructOptions {
    /// A video to cut into frames (exclusive with `images`).
    pub video: Option<PathBuf>,
    /// A folder of frames, used in place (exclusive with `video`).
    pub images: Option<PathBuf>,
    pub workspace: PathBuf,
    /// Built-in profile name or path to a profile TOML.
    pub profile: String,
    /// COLMAP camera model name (`PINHOLE`, `RADIAL_FISHEYE`, …); one camera for all frames.
    pub camera_model: Option<String>,
    /// Camera parameters in COLMAP's order for the model.
    pub camera_params: Option<Vec<f64>>,
    /// Ego4D `scan_to_intrinsics.json` (`{scan_uid: {"('W', 'H')": {f, cx, cy, k1, k2}}}`):
    /// with `scan`, one RADIAL_FISHEYE camera with exactly these parameters, kept fixed by the
    /// mapper (exclusive with `camera_params`).
    pub intrinsics: Option<PathBuf>,
    /// The scan uid to look up in `intrinsics`.
    pub scan: Option<String>,
    /// Known camera poses (a COLMAP model or `sparse/` folder, or a poses file): the report
    /// gets the centre error after a similarity alignment of each sub-model
    /// ([`ground_truth::GroundTruthStats`]).
    pub ground_truth: Option<PathBuf>,
    /// Threads per COLMAP stage (COLMAP's default: all cores).
    pub threads: Option<usize>,
    /// Use every `stride`-th frame.
    pub stride: Option<usize>,
    /// Use frames at about this rate (video: from its frame rate; exclusive with `stride`).
    pub fps: Option<f64>,
    /// Longest image side for SIFT.
    pub max_image_size: Option<u32>,
    /// Overrides the profile's matcher.
    pub matcher: Option<Matcher>,
    /// Vocabulary tree for the sequential matcher's loop detection (off without one).
    pub vocab_tree: Option<PathBuf>,
    /// Stop the whole run after this long (kills the running COLMAP stage).
    pub timeout: Option<Duration>,
    /// More COLMAP options, applied after the profile: (stage table, option, value); the stage
    /// table is one of `feature_extractor`, `matching`, `sequential_matcher`, `exhaustive_matcher`,
    /// `mapper`.
    pub extra_options: Vec<(String, String, String)>,
    /// The COLMAP executable.
    pub colmap: PathBuf,
    pub ffmpeg: PathBuf,
    pub ffprobe: PathBuf,
    /// Draw progress bars (only ever on a terminal).
    pub progress: bool,
    /// Stop cleanly on Ctrl-C / SIGTERM (kills the running stage, exits with an error).
    pub handle_signals: bool,
}

impl Default for ReconstructOptions {
    fn default() -> Self {
        Self {
            video: None,
            images: None,
            workspace: PathBuf::from("workspace"),
            profile: "egoloc".into(),
            camera_model: None,
            camera_params: None,
            intrinsics: None,
            scan: None,
            ground_truth: None,
            threads: None,
            stride: None,
            fps: None,
            max_image_size: None,
            matcher: None,
            vocab_tree: None,
            timeout: None,
            extra_options: Vec::new(),
            colmap: PathBuf::from("colmap"),
            ffmpeg: PathBuf::from("ffmpeg"),
            ffprobe: PathBuf::from("ffprobe"),
            progress: true,
            handle_signals: true,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ReconstructError {
    #[error("{0}")]
    Input(String),
    #[error(transparent)]
    Profile(#[from] ProfileError),
    #[error(transparent)]
    Runner(#[from] RunnerError),
    #[error("{stage}: {message}")]
    Stage { stage: String, message: String },
    #[error("workspace {}: {source}", path.display())]
    Workspace { path: PathBuf, source: std::io::Error },
}

impl ReconstructError {
    /// The exit code the CLI uses: 130 after Ctrl-C, 124 after a timeout, 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            ReconstructError::Runner(RunnerError::Cancelled { reason: CancelReason::Interrupt, .. }) => 130,
            ReconstructError::Runner(RunnerError::Cancelled { reason: CancelReason::Timeout, .. }) => 124,
            _ => 1,
        }
    }

    fn status(&self) -> &'static str {
        match self.exit_code() {
            130 => "interrupted",
            124 => "timeout",
            _ => "failed",
        }
    }
}

/// One stage in `report.json`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageReport {
    pub name: String,
    /// The program's subcommand (`feature_extractor`, …; `ffmpeg` for frames).
    pub command: String,
    pub command_line: String,
    /// True when the manifest showed the stage finished with the same fingerprint, so it did
    /// not run; `wall_s` and `exit_code` are then those of the run that produced it.
    pub reused: bool,
    pub wall_s: f64,
    pub exit_code: Option<i32>,
    pub log: PathBuf,
    pub fingerprint: String,
}

/// `WS/report.json`: what ran, how long it took, and what came out.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ReconstructReport {
    /// `ok`, `failed`, `interrupted` or `timeout`.
    pub status: String,
    pub error: Option<String>,
    /// Stage that failed or was interrupted.
    pub failed_stage: Option<String>,
    pub workspace: PathBuf,
    pub profile: String,
    pub profile_description: String,
    pub matcher: Option<Matcher>,
    pub colmap_version: String,
    pub colmap_banner: String,
    /// The `scan_to_intrinsics.json` given with `--intrinsics`, and the fixed RADIAL_FISHEYE
    /// camera taken from it for the frames' resolution.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub intrinsics_file: Option<PathBuf>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fixed_camera: Option<FixedCamera>,
    /// Options translated for the installed COLMAP version.
    pub option_notes: Vec<String>,
    pub num_frames: usize,
    pub stages: Vec<StageReport>,
    /// Wall time of this call.
    pub total_wall_s: f64,
    /// Sum of the wall times of the child processes that ran in this call.
    pub children_wall_s: f64,
    pub database: Option<DatabaseStats>,
    pub model: Option<ModelStats>,
    /// With `--ground-truth`: camera-centre error after aligning each sub-model to it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_truth: Option<ground_truth::GroundTruthStats>,
}

impl ReconstructReport {
    pub fn read(path: &Path) -> Result<Self, String> {
        let b = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
        serde_json::from_slice(&b).map_err(|e| format!("{}: not a reconstruct report: {e}", path.display()))
    }
}

/// A stage prepared to run: the command plus its fingerprint.
struct Planned {
    name: &'static str,
    program: PathBuf,
    cmd: StageCommand,
    fingerprint: String,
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
            | "input_path"
            | "log_to_stderr"
            | "log_level"
    ) && !name.ends_with(".num_threads")
        && !name.ends_with(".use_gpu")
        && !name.ends_with(".gpu_index")
}

fn stage_fingerprint(prev: &str, cmd: &StageCommand) -> String {
    let mut f = Fingerprint::new(&cmd.stage);
    f.field(prev).field(&cmd.command);
    let mut opts: Vec<_> = cmd.options.iter().filter(|(k, _)| fingerprinted(k)).collect();
    opts.sort();
    for (k, v) in opts {
        f.field(k).field(v);
    }
    f.finish()
}

fn ws_err(path: &Path) -> impl FnOnce(std::io::Error) -> ReconstructError + '_ {
    move |source| ReconstructError::Workspace { path: path.to_path_buf(), source }
}

fn abs(p: &Path) -> PathBuf {
    std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf())
}

/// Runs the reconstruction. Writes `WS/report.json` whether it succeeds or not.
pub async fn reconstruct(opts: &ReconstructOptions) -> Result<ReconstructReport, ReconstructError> {
    let start = Instant::now();
    let ws = abs(&opts.workspace);
    let mut report = ReconstructReport { workspace: ws.clone(), profile: opts.profile.clone(), ..Default::default() };
    let result = run(opts, &ws, &mut report, start).await;
    // Whatever an interrupted or failed stage left half-done goes.
    let _ = std::fs::remove_dir_all(ws.join(STAGING));
    report.total_wall_s = start.elapsed().as_secs_f64();
    match &result {
        Ok(()) => report.status = "ok".into(),
        Err(e) => {
            report.status = e.status().into();
            report.error = Some(e.to_string());
            if report.failed_stage.is_none()
                && let ReconstructError::Runner(
                    RunnerError::Cancelled { stage, .. } | RunnerError::Failed { stage, .. },
                ) = e
            {
                report.failed_stage = Some(stage.clone());
            }
        }
    }
    // A report is written only into a workspace that exists (validation errors come before it).
    if ws.is_dir() {
        crate::io_util::write_json_atomic(&ws.join(REPORT), &report).map_err(ws_err(&ws.join(REPORT)))?;
    }
    result.map(|()| report)
}

fn check_inputs(opts: &ReconstructOptions) -> Result<(), ReconstructError> {
    let bad = |m: String| Err(ReconstructError::Input(m));
    match (&opts.video, &opts.images) {
        (Some(_), Some(_)) => return bad("give either a video or an image folder, not both".into()),
        (None, None) => return bad("give a video (--video FILE) or an image folder (--images DIR)".into()),
        (Some(v), None) if !v.is_file() => return bad(format!("video {} does not exist", v.display())),
        (None, Some(d)) if !d.is_dir() => return bad(format!("image folder {} does not exist", d.display())),
        _ => {}
    }
    if opts.stride.is_some() && opts.fps.is_some() {
        return bad("give --stride or --fps, not both".into());
    }
    if opts.stride == Some(0) {
        return bad("--stride must be at least 1".into());
    }
    if let Some(f) = opts.fps
        && !(f.is_finite() && f > 0.0)
    {
        return bad(format!("--fps must be a positive number, not {f}"));
    }
    if opts.fps.is_some() && opts.video.is_none() {
        return bad("--fps needs a video (an image folder has no frame rate: use --stride)".into());
    }
    if opts.threads == Some(0) {
        return bad("--threads must be at least 1".into());
    }
    if let Some(m) = &opts.camera_model {
        let Some(model) = crate::colmap::camera_models::CameraModel::from_name(m) else {
            let names: Vec<_> = crate::colmap::camera_models::CameraModel::ALL.iter().map(|m| m.name()).collect();
            return bad(format!("unknown camera model `{m}` (COLMAP's models: {})", names.join(", ")));
        };
        if let Some(p) = &opts.camera_params
            && p.len() != model.num_params()
        {
            return bad(format!(
                "camera model {} takes {} parameters, --camera-params gave {}",
                model.name(),
                model.num_params(),
                p.len()
            ));
        }
    } else if opts.camera_params.is_some() {
        return bad("--camera-params needs --camera-model (the parameter order depends on the model)".into());
    }
    if let Some(v) = &opts.vocab_tree
        && !v.is_file()
    {
        return bad(format!("vocabulary tree {} does not exist", v.display()));
    }
    match (&opts.intrinsics, &opts.scan) {
        (Some(f), None) => {
            return bad(format!("--intrinsics {} needs --scan UID (the scan whose intrinsics to use)", f.display()));
        }
        (None, Some(s)) => return bad(format!("--scan {s} needs --intrinsics FILE (a scan_to_intrinsics.json)")),
        (Some(f), Some(_)) => {
            if opts.camera_params.is_some() {
                return bad(format!(
                    "give --camera-params or --intrinsics {} --scan, not both (both set the camera parameters)",
                    f.display()
                ));
            }
            if let Some(m) = &opts.camera_model
                && !m.eq_ignore_ascii_case("RADIAL_FISHEYE")
            {
                return bad(format!(
                    "--intrinsics {} sets a RADIAL_FISHEYE camera; --camera-model {m} contradicts it",
                    f.display()
                ));
            }
            for (t, k, _) in &opts.extra_options {
                let k = k.trim_start_matches("--");
                let fixed =
                    matches!(k, "ImageReader.camera_model" | "ImageReader.camera_params" | "ImageReader.single_camera")
                        || ego4d_intrinsics::FIXED_INTRINSICS_MAPPER_OPTIONS.iter().any(|(n, _)| *n == k);
                if fixed {
                    return bad(format!(
                        "--colmap-option {t}:{k}=…: --intrinsics {} sets {k} itself (the camera is fixed)",
                        f.display()
                    ));
                }
            }
        }
        (None, None) => {}
    }
    Ok(())
}

/// The fixed camera of `--intrinsics FILE --scan UID` for the frames' resolution: read from the
/// first frame of an image folder, or probed from the video (and checked again on the first
/// extracted frame). Runs before any COLMAP command.
async fn resolve_fixed_camera(opts: &ReconstructOptions) -> Result<Option<FixedCamera>, ReconstructError> {
    let (Some(file), Some(scan)) = (&opts.intrinsics, &opts.scan) else { return Ok(None) };
    let input = |e: ego4d_intrinsics::IntrinsicsFileError| ReconstructError::Input(format!("--intrinsics: {e}"));
    let cam = match (&opts.images, &opts.video) {
        (Some(dir), _) => ego4d_intrinsics::fixed_camera_for_images(file, scan, dir).map_err(input)?,
        (None, Some(video)) => {
            let info = crate::pipeline::frames::probe(video)
                .await
                .map_err(|e| ReconstructError::Input(format!("--intrinsics: reading the frame size: {e}")))?;
            let intrinsics = ego4d_intrinsics::lookup(file, scan, info.width, info.height).map_err(input)?;
            FixedCamera { scan: scan.clone(), width: info.width, height: info.height, intrinsics }
        }
        (None, None) => unreachable!("checked before"),
    };
    tracing::info!(
        "fixed RADIAL_FISHEYE camera of scan {} at {}x{} from {}: {}",
        cam.scan,
        cam.width,
        cam.height,
        file.display(),
        cam.intrinsics.colmap_params_arg()
    );
    Ok(Some(cam))
}

/// Builds the option list of one COLMAP stage: profile, then overrides, then what
/// `reconstruct` itself must set.
fn stage_options(
    profile: &Profile,
    opts: &ReconstructOptions,
    tables: &[&str],
    mut fixed: Vec<(String, String)>,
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
    for (k, v) in fixed.drain(..) {
        set_option(&mut o, &k, v);
    }
    o
}

async fn run(
    opts: &ReconstructOptions,
    ws: &Path,
    report: &mut ReconstructReport,
    start: Instant,
) -> Result<(), ReconstructError> {
    check_inputs(opts)?;
    let profile = Profile::load(&opts.profile)?;
    report.profile = profile.name.clone();
    report.profile_description = profile.description.clone();
    let matcher = opts.matcher.unwrap_or(profile.matcher);
    report.matcher = Some(matcher);
    for (t, _, _) in &opts.extra_options {
        if !crate::colmap::profile::STAGE_TABLES.contains(&t.as_str()) {
            return Err(ReconstructError::Input(format!(
                "extra option for unknown stage `{t}` (stages: {})",
                crate::colmap::profile::STAGE_TABLES.join(", ")
            )));
        }
    }
    let fixed_camera = resolve_fixed_camera(opts).await?;
    report.intrinsics_file = opts.intrinsics.as_deref().map(abs);
    report.fixed_camera = fixed_camera.clone();
    let gt = match &opts.ground_truth {
        Some(p) => Some(
            ground_truth::GroundTruth::read(&abs(p))
                .map_err(|e| ReconstructError::Input(format!("--ground-truth: {e}")))?,
        ),
        None => None,
    };

    let mut colmap = Colmap::detect(&opts.colmap).await?;
    report.colmap_version = colmap.version.to_string();
    report.colmap_banner = colmap.version.banner.clone();
    let version = colmap.version.clone();

    // Paths COLMAP will use.
    let staging = ws.join(STAGING);
    let logs = ws.join("logs");
    let db = ws.join(DATABASE);
    let sparse = ws.join(SPARSE);
    let stage_db = staging.join(DATABASE);
    let stage_sparse = staging.join(SPARSE);
    let image_dir = match (&opts.images, &opts.video) {
        (Some(d), _) => abs(d),
        _ => ws.join("images"),
    };
    let s = |p: &Path| p.display().to_string();

    // --- Option lists for every COLMAP stage (validated below, before anything runs).
    let gpu = |name: &str, table_opts: &[(String, String)]| -> Option<(String, String)> {
        // On a build without CUDA, GPU SIFT aborts without a display: always CPU there.
        if !version.cuda || get_option(table_opts, name).is_none() {
            Some((name.to_string(), "0".into()))
        } else {
            None
        }
    };
    let threads = opts.threads.map(|t| t.to_string());

    let mut fx_fixed = vec![
        ("database_path".to_string(), s(&stage_db)),
        ("image_path".to_string(), s(&image_dir)),
        ("image_list_path".to_string(), s(&ws.join(IMAGE_LIST))),
        ("ImageReader.single_camera".to_string(), "1".to_string()),
    ];
    if let Some(m) = &opts.camera_model {
        fx_fixed.push(("ImageReader.camera_model".into(), m.to_ascii_uppercase()));
    }
    if let Some(p) = &opts.camera_params {
        fx_fixed
            .push(("ImageReader.camera_params".into(), p.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",")));
    }
    if let Some(cam) = &fixed_camera {
        fx_fixed.extend(cam.feature_extractor_options());
    }
    if let Some(px) = opts.max_image_size {
        fx_fixed.push(("SiftExtraction.max_image_size".into(), px.to_string()));
    }
    if let Some(t) = &threads {
        fx_fixed.push(("SiftExtraction.num_threads".into(), t.clone()));
    }
    fx_fixed.extend(gpu("SiftExtraction.use_gpu", profile.stage("feature_extractor")));
    let fx_opts = stage_options(&profile, opts, &["feature_extractor"], fx_fixed);

    let mtable = match matcher {
        Matcher::Sequential => "sequential_matcher",
        Matcher::Exhaustive => "exhaustive_matcher",
    };
    let mut m_fixed = vec![("database_path".to_string(), s(&stage_db))];
    if let Some(t) = &threads {
        m_fixed.push(("SiftMatching.num_threads".into(), t.clone()));
    }
    let mut m_probe = profile.stage("matching").to_vec();
    m_probe.extend(profile.stage(mtable).iter().cloned());
    m_fixed.extend(gpu("SiftMatching.use_gpu", &m_probe));
    if matcher == Matcher::Sequential {
        match &opts.vocab_tree {
            Some(v) => {
                m_fixed.push(("SequentialMatching.loop_detection".into(), "1".into()));
                m_fixed.push(("SequentialMatching.vocab_tree_path".into(), s(&abs(v))));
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
    let m_opts = stage_options(&profile, opts, &["matching", mtable], m_fixed);

    let mut map_fixed = vec![
        ("database_path".to_string(), s(&db)),
        ("image_path".to_string(), s(&image_dir)),
        ("output_path".to_string(), s(&stage_sparse)),
    ];
    if let Some(t) = &threads {
        map_fixed.push(("Mapper.num_threads".into(), t.clone()));
    }
    if let Some(cam) = &fixed_camera {
        map_fixed.extend(cam.mapper_options());
    }
    let map_opts = stage_options(&profile, opts, &["mapper"], map_fixed);

    let mut notes = Vec::new();
    let (fx_opts, n) = colmap.prepare("feature_extractor", &fx_opts).await?;
    notes.extend(n);
    let (m_opts, n) = colmap.prepare(matcher.command(), &m_opts).await?;
    notes.extend(n);
    let (map_opts, n) = colmap.prepare("mapper", &map_opts).await?;
    notes.extend(n);
    for n in &notes {
        tracing::info!("{n}");
    }
    report.option_notes = notes;

    // --- Everything is valid: set up the workspace.
    std::fs::create_dir_all(&logs).map_err(ws_err(&logs))?;
    if staging.exists() {
        std::fs::remove_dir_all(&staging).map_err(ws_err(&staging))?;
    }
    std::fs::create_dir_all(&staging).map_err(ws_err(&staging))?;

    // Cancellation: Ctrl-C / SIGTERM and the timeout feed one channel.
    let (cancel_tx, mut cancel) = watch::channel::<Option<CancelReason>>(None);
    let cancel_tx = std::sync::Arc::new(cancel_tx);
    let mut tasks = Vec::new();
    if opts.handle_signals {
        let tx = cancel_tx.clone();
        tasks.push(tokio::spawn(async move {
            let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = async { match term.as_mut() { Some(t) => { t.recv().await; } None => std::future::pending::<()>().await } } => {}
            }
            let _ = tx.send(Some(CancelReason::Interrupt));
        }));
    }
    if let Some(t) = opts.timeout {
        let tx = cancel_tx.clone();
        let left = t.saturating_sub(start.elapsed());
        tasks.push(tokio::spawn(async move {
            tokio::time::sleep(left).await;
            let _ = tx.send(Some(CancelReason::Timeout));
        }));
    }
    struct AbortOnDrop(Vec<tokio::task::JoinHandle<()>>);
    impl Drop for AbortOnDrop {
        fn drop(&mut self) {
            for t in &self.0 {
                t.abort();
            }
        }
    }
    let _tasks = AbortOnDrop(tasks);

    let multi = (opts.progress && std::io::stderr().is_terminal()).then(indicatif::MultiProgress::new);
    let mut manifest = Manifest::load(ws);
    manifest.version = 1;
    let stage_env = vec![("GLOG_log_dir".to_string(), s(&logs))];

    // --- Stage 0: frames.
    let stride = opts.stride.unwrap_or(1);
    let frames_json = ws.join(FRAMES_JSON);
    let frame_map = match (&opts.video, &opts.images) {
        (Some(video), _) => {
            let video = abs(video);
            let md = std::fs::metadata(&video)
                .map_err(|e| ReconstructError::Input(format!("video {}: {e}", video.display())))?;
            let stride = match opts.fps {
                Some(f) => {
                    let info = crate::pipeline::frames::probe(&video)
                        .await
                        .map_err(|e| ReconstructError::Input(e.to_string()))?;
                    ((info.fps / f).round() as usize).max(1)
                }
                None => stride,
            };
            let mut fp = Fingerprint::new("frames");
            fp.field(&s(&video))
                .field(&md.len().to_string())
                .field(&frames::mtime_ns(&md).to_string())
                .field(&stride.to_string());
            let fingerprint = fp.finish();
            let done = manifest.is_done("frames", &fingerprint) && image_dir.is_dir();
            let existing = if done { FrameMap::read(&frames_json).ok() } else { None };
            match existing {
                Some(map) => {
                    push_reused(report, &manifest, "frames", "ffmpeg", &logs, &fingerprint);
                    map
                }
                None => {
                    invalidate_from(&mut manifest, ws, 0)?;
                    let mut eo = crate::pipeline::frames::ExtractOptions::new(&video, &image_dir);
                    eo.frames_json = Some(frames_json.clone());
                    eo.stride = stride as u64;
                    let command_line = format!(
                        "ffmpeg: every {stride}. decoded frame of {} into {}",
                        video.display(),
                        image_dir.display()
                    );
                    tracing::info!("frames: {command_line}");
                    report.failed_stage = Some("frames".into());
                    let t0 = Instant::now();
                    let res = tokio::select! {
                        r = crate::pipeline::frames::extract(&eo) => r,
                        reason = wait_cancel(&mut cancel) => {
                            return Err(RunnerError::Cancelled { stage: "frames".into(), reason }.into());
                        }
                    };
                    let map =
                        res.map_err(|e| ReconstructError::Stage { stage: "frames".into(), message: e.to_string() })?;
                    let wall_s = t0.elapsed().as_secs_f64();
                    let log = logs.join("frames.log");
                    let text = format!("# {command_line}\n# {} frames in {wall_s:.2} s\n", map.frames.len());
                    crate::io_util::write_bytes_atomic(&log, text.as_bytes()).map_err(ws_err(&log))?;
                    report.children_wall_s += wall_s;
                    let rec = Finished {
                        name: "frames",
                        command: "ffmpeg".into(),
                        command_line,
                        fingerprint,
                        wall_s,
                        exit_code: Some(0),
                        log,
                    };
                    record_finished(rec, ws, report, &mut manifest)?;
                    map
                }
            }
        }
        (None, Some(_)) => {
            let map = frames::map_image_folder(&image_dir, stride).map_err(ReconstructError::Input)?;
            map.write(&frames_json).map_err(|e| ReconstructError::Input(e.to_string()))?;
            map
        }
        (None, None) => unreachable!("checked above"),
    };
    report.num_frames = frame_map.frames.len();
    if let (Some(cam), Some(first)) = (&fixed_camera, frame_map.frames.first()) {
        // The video's probed size must be the size of the frames COLMAP reads.
        let path = image_dir.join(&first.file);
        let (w, h) = image::image_dimensions(&path)
            .map_err(|e| ReconstructError::Input(format!("frame {}: {e}", path.display())))?;
        if (w, h) != (cam.width, cam.height) {
            return Err(ReconstructError::Input(format!(
                "--intrinsics: frame {} is {w}x{h}, but the camera of scan {} was chosen for {}x{}",
                path.display(),
                cam.scan,
                cam.width,
                cam.height
            )));
        }
    }
    let list: String = frame_map.frames.iter().map(|f| format!("{}\n", f.file)).collect();
    crate::io_util::write_bytes_atomic(&ws.join(IMAGE_LIST), list.as_bytes()).map_err(ws_err(&ws.join(IMAGE_LIST)))?;
    let mut input_fp = Fingerprint::new("input");
    frames::fingerprint_images(&frame_map, &mut input_fp).map_err(ReconstructError::Input)?;
    let input_fp = input_fp.finish();
    let n = frame_map.frames.len() as u64;

    // --- COLMAP stages.
    let mk = |stage: &str, command: &str, options: Vec<(String, String)>, progress| StageCommand {
        stage: stage.into(),
        command: command.into(),
        options,
        extra_args: Vec::new(),
        progress,
        total_images: n,
    };
    let fx = mk("feature_extractor", "feature_extractor", fx_opts, ProgressKind::Files);
    let fx_fp = stage_fingerprint(&input_fp, &fx);
    let mt = mk("matcher", matcher.command(), m_opts, ProgressKind::Matching);
    let mt_fp = stage_fingerprint(&fx_fp, &mt);
    let mp = mk("mapper", "mapper", map_opts, ProgressKind::Registering);
    let mp_fp = stage_fingerprint(&mt_fp, &mp);
    let plan = [
        Planned { name: "feature_extractor", program: colmap.program.clone(), cmd: fx, fingerprint: fx_fp },
        Planned { name: "matcher", program: colmap.program.clone(), cmd: mt, fingerprint: mt_fp },
        Planned { name: "mapper", program: colmap.program.clone(), cmd: mp, fingerprint: mp_fp },
    ];
    let outputs_ok = [db.is_file(), db.is_file(), sparse.is_dir()];
    let mut rerun = false;
    for (i, p) in plan.iter().enumerate() {
        if !rerun && manifest.is_done(p.name, &p.fingerprint) && outputs_ok[i] {
            push_reused(report, &manifest, p.name, &p.cmd.command, &logs, &p.fingerprint);
            continue;
        }
        rerun = true;
        invalidate_from(&mut manifest, ws, i + 1)?;
        match p.name {
            "feature_extractor" => {
                let _ = std::fs::remove_file(&stage_db);
            }
            "matcher" => {
                std::fs::copy(&db, &stage_db).map_err(ws_err(&stage_db))?;
                clear_matches(&stage_db)
                    .map_err(|message| ReconstructError::Stage { stage: p.name.into(), message })?;
            }
            _ => {
                let _ = std::fs::remove_dir_all(&stage_sparse);
                std::fs::create_dir_all(&stage_sparse).map_err(ws_err(&stage_sparse))?;
            }
        }
        run_planned(p, &stage_env, ws, &logs, multi.as_ref(), &mut cancel, report, &mut manifest, |name| match name {
            "mapper" => {
                if !has_model(&stage_sparse) {
                    return Err("the mapper exited normally but wrote no model".into());
                }
                crate::io_util::commit_dir(&stage_sparse, &sparse)
                    .map_err(|e| format!("moving the model into {}: {e}", sparse.display()))
            }
            _ => std::fs::rename(&stage_db, &db).map_err(|e| format!("moving the database into {}: {e}", db.display())),
        })
        .await?;
    }
    let _ = std::fs::remove_dir_all(&staging);

    report.database = match stats::database_stats(&db) {
        Ok(s) => Some(s),
        Err(e) => {
            tracing::warn!("database statistics: {e}");
            None
        }
    };
    report.model = Some(
        stats::model_stats(&sparse, frame_map.frames.len())
            .map_err(|message| ReconstructError::Stage { stage: "mapper".into(), message })?,
    );
    if let Some(gt) = &gt {
        let g = ground_truth::compare_to_ground_truth(&sparse, &frame_map, gt)
            .map_err(|e| ReconstructError::Input(format!("--ground-truth: {e}")))?;
        if let Some(r) = g.centre_rmse {
            tracing::info!(
                "ground truth {}: centre RMSE {r:.6} over {} frames ({:.3}% of the {:.3} path)",
                gt.path.display(),
                g.matched,
                100.0 * g.centre_rmse_fraction_of_path.unwrap_or(f64::NAN),
                g.path_length
            );
        }
        report.ground_truth = Some(g);
    }
    Ok(())
}

fn has_model(sparse: &Path) -> bool {
    std::fs::read_dir(sparse)
        .map(|rd| rd.flatten().any(|e| e.path().join("images.bin").is_file() || e.path().join("images.txt").is_file()))
        .unwrap_or(false)
}

/// Drops manifest records of stage `from` (0 = frames, 1 = features, …) and later.
fn invalidate_from(manifest: &mut Manifest, ws: &Path, from: usize) -> Result<(), ReconstructError> {
    const ORDER: [&str; 4] = ["frames", "feature_extractor", "matcher", "mapper"];
    let before = manifest.stages.len();
    for name in &ORDER[from..] {
        manifest.stages.remove(*name);
    }
    if manifest.stages.len() != before {
        manifest.save(ws).map_err(ws_err(&ws.join(manifest::MANIFEST)))?;
    }
    Ok(())
}

fn clear_matches(db: &Path) -> Result<(), String> {
    let c = rusqlite::Connection::open(db).map_err(|e| format!("{}: {e}", db.display()))?;
    c.execute_batch("DELETE FROM matches; DELETE FROM two_view_geometries;")
        .map_err(|e| format!("{}: clearing old matches: {e}", db.display()))
}

fn push_reused(
    report: &mut ReconstructReport,
    manifest: &Manifest,
    name: &str,
    command: &str,
    logs: &Path,
    fingerprint: &str,
) {
    let rec = &manifest.stages[name];
    tracing::info!("{name}: reused (finished before with the same inputs and options)");
    report.stages.push(StageReport {
        name: name.into(),
        command: command.into(),
        command_line: rec.command_line.clone(),
        reused: true,
        wall_s: rec.wall_s,
        exit_code: rec.exit_code,
        log: logs.join(format!("{name}.log")),
        fingerprint: fingerprint.into(),
    });
}

#[allow(clippy::too_many_arguments)]
async fn run_planned(
    p: &Planned,
    env: &[(String, String)],
    ws: &Path,
    logs: &Path,
    multi: Option<&indicatif::MultiProgress>,
    cancel: &mut runner::Cancel,
    report: &mut ReconstructReport,
    manifest: &mut Manifest,
    commit: impl FnOnce(&str) -> Result<(), String>,
) -> Result<(), ReconstructError> {
    let log = logs.join(format!("{}.log", p.name));
    let argv = p.cmd.argv(&p.program);
    let command_line = runner::shell_join(&argv);
    tracing::info!("{}: running {}", p.name, command_line);
    let bar = runner::stage_bar(multi, p.name);
    report.failed_stage = Some(p.name.to_string());
    let run = runner::run_stage(&p.program, &p.cmd, env, ws, &log, &bar, cancel).await;
    bar.finish_and_clear();
    let run = run?;
    report.children_wall_s += run.wall_s;
    commit(p.name).map_err(|message| ReconstructError::Stage { stage: p.name.into(), message })?;
    let rec = Finished {
        name: p.name,
        command: if p.cmd.command.is_empty() { p.program.display().to_string() } else { p.cmd.command.clone() },
        command_line,
        fingerprint: p.fingerprint.clone(),
        wall_s: run.wall_s,
        exit_code: run.exit_code,
        log,
    };
    record_finished(rec, ws, report, manifest)
}

/// A stage that just finished.
struct Finished {
    name: &'static str,
    command: String,
    command_line: String,
    fingerprint: String,
    wall_s: f64,
    exit_code: Option<i32>,
    log: PathBuf,
}

/// Records a finished stage in the manifest (saved at once) and the report.
fn record_finished(
    f: Finished,
    ws: &Path,
    report: &mut ReconstructReport,
    manifest: &mut Manifest,
) -> Result<(), ReconstructError> {
    report.failed_stage = None;
    let finished_at = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    manifest.stages.insert(
        f.name.to_string(),
        StageRecord {
            fingerprint: f.fingerprint.clone(),
            command_line: f.command_line.clone(),
            wall_s: f.wall_s,
            exit_code: f.exit_code,
            finished_at,
        },
    );
    manifest.save(ws).map_err(ws_err(&ws.join(manifest::MANIFEST)))?;
    tracing::info!("{}: finished in {:.1} s", f.name, f.wall_s);
    report.stages.push(StageReport {
        name: f.name.into(),
        command: f.command,
        command_line: f.command_line,
        reused: false,
        wall_s: f.wall_s,
        exit_code: f.exit_code,
        log: f.log,
        fingerprint: f.fingerprint,
    });
    Ok(())
}

/// Resolves when the run is cancelled (never, once nothing can cancel it).
async fn wait_cancel(cancel: &mut runner::Cancel) -> CancelReason {
    loop {
        if let Some(r) = *cancel.borrow_and_update() {
            return r;
        }
        if cancel.changed().await.is_err() {
            std::future::pending::<()>().await;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingerprints_ignore_paths_and_threads_but_not_options() {
        let mk = |opts: &[(&str, &str)]| StageCommand {
            stage: "mapper".into(),
            command: "mapper".into(),
            options: opts.iter().map(|(a, b)| (a.to_string(), b.to_string())).collect(),
            extra_args: vec![],
            progress: ProgressKind::None,
            total_images: 0,
        };
        let a = stage_fingerprint(
            "x",
            &mk(&[("database_path", "/a"), ("Mapper.num_threads", "1"), ("Mapper.ba_global_max_refinements", "3")]),
        );
        let b = stage_fingerprint("x", &mk(&[("Mapper.ba_global_max_refinements", "3"), ("database_path", "/b")]));
        let c = stage_fingerprint("x", &mk(&[("Mapper.ba_global_max_refinements", "2")]));
        let d = stage_fingerprint("y", &mk(&[("Mapper.ba_global_max_refinements", "3")]));
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_ne!(a, d);
    }

    #[test]
    fn input_errors_name_the_problem() {
        let o = ReconstructOptions { images: Some("/nonexistent/frames".into()), ..Default::default() };
        assert!(check_inputs(&o).unwrap_err().to_string().contains("/nonexistent/frames"));
        let d = tempfile::tempdir().unwrap();
        let o = ReconstructOptions {
            images: Some(d.path().into()),
            camera_model: Some("PINHOLE".into()),
            camera_params: Some(vec![1.0, 2.0]),
            ..Default::default()
        };
        assert!(check_inputs(&o).unwrap_err().to_string().contains("takes 4 parameters"));
        let o = ReconstructOptions {
            images: Some(d.path().into()),
            camera_model: Some("PINHOL".into()),
            ..Default::default()
        };
        assert!(check_inputs(&o).unwrap_err().to_string().contains("unknown camera model `PINHOL`"));
        let o =
            ReconstructOptions { images: Some(d.path().into()), stride: Some(2), fps: Some(5.0), ..Default::default() };
        assert!(check_inputs(&o).is_err());
    }
}
