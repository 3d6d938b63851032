//! Fisheye intrinsics from windows of sharp frames: the first step of Ego4D's VQ3D baseline
//! (`Camera_Intrinsics_API/get_camera_intrinsics.py`), done over several windows.
//!
//! 1. Every frame is scored by the variance of its Laplacian (OpenCV's `Laplacian(gray, CV_64F)`
//!    with the 3×3 kernel `[0 1 0; 1 −4 1; 0 1 0]`, reflect-101 borders, on OpenCV's 8-bit grey);
//!    a frame is sharp when the variance is above the threshold (Ego4D: 100).
//! 2. Runs of consecutive sharp frames are cut into windows of up to `window` frames (Ego4D: 11);
//!    up to `max_windows` of them, spread over the clip, are kept. A blurred frame is never in a
//!    window.
//! 3. COLMAP runs on each window alone with one RADIAL_FISHEYE camera (feature_extractor,
//!    exhaustive or sequential matcher, mapper refining f and k1, k2) — subprocesses, CPU only.
//! 4. The per-window cameras and their per-parameter median are reported; the median is written
//!    in the `scan_to_intrinsics.json` layout so that it can be used directly.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::colmap::runner::{self, Colmap, ProgressKind, RunnerError, StageCommand};
use crate::ego4d::intrinsics::{FisheyeIntrinsics, ScanIntrinsicsFile};
use crate::io_util;
use crate::pipeline::frames::{self, ExtractOptions};
pub use crate::pipeline::sharpness::{
    FrameSharpness, Window, classify, laplacian_variance, laplacian_variance_gray, score_frames, select_windows,
};

#[derive(Debug, thiserror::Error)]
pub enum IntrinsicsError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: cannot read image: {source}")]
    Image { path: PathBuf, source: image::ImageError },
    #[error(transparent)]
    Frames(#[from] frames::FramesError),
    #[error(transparent)]
    File(#[from] crate::ego4d::intrinsics::IntrinsicsFileError),
    #[error("{0}")]
    Invalid(String),
    #[error(transparent)]
    Runner(#[from] RunnerError),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> IntrinsicsError + '_ {
    move |source| IntrinsicsError::Io { path: path.to_path_buf(), source }
}

// ---------------------------------------------------------------------------------------------
// Options and report

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum WindowMatcher {
    Exhaustive,
    Sequential,
}

/// Options of [`estimate`].
#[derive(Clone, Debug)]
pub struct IntrinsicsOptions {
    /// A video (cut into frames with Ego4D's numbering into `WS/images`)…
    pub video: Option<PathBuf>,
    /// …or a folder of frames (used in place, in name order).
    pub images: Option<PathBuf>,
    pub workspace: PathBuf,
    /// Scan uid the result is filed under.
    pub scan: String,
    pub threshold: f64,
    /// Sharp also needs ≥ this × the local median variance (0: Ego4D's absolute rule only).
    pub relative_threshold: f64,
    /// Frames on each side that make up the local median.
    pub sharpness_radius: usize,
    pub window: usize,
    pub min_window: usize,
    pub frame_step: usize,
    pub max_windows: usize,
    /// A window's estimate counts when its model registered at least this many frames.
    pub min_registered: usize,
    /// …and its model has at least this many 3D points.
    pub min_points: usize,
    /// …and its mean reprojection error is at most this × the best window's: a window whose
    /// self-calibration went wrong (too little parallax for f and k1, k2 to separate) explains
    /// its own matches markedly worse than a well-conditioned one.
    pub max_error_ratio: f64,
    /// …and, when at least three windows are left, its f is within this fraction of their
    /// median f: one self-calibration can converge far off (f 2.5× the truth was seen) with a
    /// reprojection error as good as the others'.
    pub max_focal_deviation: f64,
    pub matcher: WindowMatcher,
    pub max_image_size: Option<u32>,
    pub max_num_features: Option<u32>,
    pub threads: Option<usize>,
    /// Starting focal length for COLMAP (default: COLMAP's own guess, 1.2 · max(W, H)).
    pub initial_focal: Option<f64>,
    pub colmap: PathBuf,
    /// Score and pick windows only; run no COLMAP.
    pub dry_run: bool,
}

impl IntrinsicsOptions {
    pub fn new(workspace: impl Into<PathBuf>, scan: impl Into<String>) -> Self {
        IntrinsicsOptions {
            video: None,
            images: None,
            workspace: workspace.into(),
            scan: scan.into(),
            threshold: 100.0,
            relative_threshold: 0.5,
            sharpness_radius: 10,
            window: 11,
            min_window: 5,
            frame_step: 1,
            max_windows: 5,
            min_registered: 5,
            min_points: 50,
            max_error_ratio: 2.0,
            max_focal_deviation: 0.25,
            matcher: WindowMatcher::Exhaustive,
            max_image_size: None,
            max_num_features: None,
            threads: None,
            initial_focal: None,
            colmap: PathBuf::from("colmap"),
            dry_run: false,
        }
    }
}

/// One COLMAP command as run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CommandRecord {
    pub stage: String,
    pub argv: Vec<String>,
    pub exit_code: Option<i32>,
    pub seconds: f64,
    pub log: PathBuf,
}

/// What one window gave.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WindowEstimate {
    pub index: usize,
    pub frames: Vec<String>,
    pub mean_laplacian_variance: f64,
    pub min_laplacian_variance: f64,
    pub registered: usize,
    pub points3d: usize,
    /// Mean reprojection error of the model's points (px), when COLMAP reports it.
    pub mean_reprojection_error: Option<f64>,
    pub intrinsics: Option<FisheyeIntrinsics>,
    /// Why this window gave no estimate.
    pub failure: Option<String>,
    pub used: bool,
    pub commands: Vec<CommandRecord>,
}

/// The whole result (`WS/intrinsics_report.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IntrinsicsReport {
    pub scan: String,
    pub width: u32,
    pub height: u32,
    pub images_dir: PathBuf,
    pub threshold: f64,
    pub frames: Vec<FrameSharpness>,
    pub windows: Vec<WindowEstimate>,
    /// Per-parameter median of the used windows' estimates.
    pub median: Option<FisheyeIntrinsics>,
    pub colmap_version: Option<String>,
    pub seconds: f64,
}

impl IntrinsicsReport {
    /// The result in the `scan_to_intrinsics.json` layout (empty without an estimate).
    pub fn to_scan_file(&self) -> ScanIntrinsicsFile {
        let mut f = ScanIntrinsicsFile::default();
        if let Some(m) = self.median {
            f.scans.entry(self.scan.clone()).or_default().insert((self.width, self.height), m);
        }
        f
    }
}

pub const REPORT_JSON: &str = "intrinsics_report.json";

/// The median (NaN for no values).
fn median(mut v: Vec<f64>) -> f64 {
    crate::geometry::robust::median_in_place(&mut v).unwrap_or(f64::NAN)
}

/// Per-parameter median (like Ego4D's `get_median_intrinsics.py`).
pub fn median_intrinsics(all: &[FisheyeIntrinsics]) -> Option<FisheyeIntrinsics> {
    if all.is_empty() {
        return None;
    }
    let m = |g: fn(&FisheyeIntrinsics) -> f64| median(all.iter().map(g).collect());
    Some(FisheyeIntrinsics { f: m(|i| i.f), cx: m(|i| i.cx), cy: m(|i| i.cy), k1: m(|i| i.k1), k2: m(|i| i.k2) })
}

// ---------------------------------------------------------------------------------------------
// COLMAP

/// Runs one COLMAP command of a window through [`crate::colmap::runner`] (options checked
/// against the installed binary and translated for its version; own process group; log with
/// the command line). A COLMAP failure is the window's, not the run's: it comes back as the
/// second value, with the tail of the log.
async fn run_colmap(
    colmap: &mut Colmap,
    stage: &str,
    args: Vec<String>,
    wdir: &Path,
    logs: &Path,
) -> Result<(CommandRecord, Option<String>), IntrinsicsError> {
    let pairs: Vec<(String, String)> = args
        .chunks(2)
        .map(|kv| (kv[0].trim_start_matches("--").to_string(), kv.get(1).cloned().unwrap_or_default()))
        .collect();
    let (options, notes) = colmap.prepare(stage, &pairs).await?;
    for n in notes {
        tracing::info!("{n}");
    }
    let cmd = StageCommand {
        stage: stage.into(),
        command: stage.into(),
        options,
        extra_args: Vec::new(),
        progress: ProgressKind::None,
        total_images: 0,
    };
    let log = logs.join(format!("{stage}.log"));
    let argv = cmd.argv(&colmap.program);
    tracing::debug!("running {}", crate::process::shell_join(&argv));
    let env = [("GLOG_log_dir".to_string(), logs.display().to_string())];
    // Nothing cancels a window's command but dropping the future (which kills its group).
    let (_keep, mut cancel) = tokio::sync::watch::channel(None);
    let bar = indicatif::ProgressBar::hidden();
    std::fs::create_dir_all(logs).map_err(io_err(logs))?;
    let t = Instant::now();
    let (exit_code, failure) = match runner::run_stage(&colmap.program, &cmd, &env, wdir, &log, &bar, &mut cancel).await
    {
        Ok(run) => (run.exit_code, None),
        Err(RunnerError::Failed { status, tail, .. }) => {
            let lines: Vec<&str> = tail.lines().filter(|l| !l.trim().is_empty()).collect();
            let code = status.strip_prefix("exit code ").and_then(|c| c.parse().ok());
            (code, Some(format!("{status}: {}", lines[lines.len().saturating_sub(4)..].join(" | "))))
        }
        Err(e) => return Err(e.into()),
    };
    let rec = CommandRecord { stage: stage.into(), argv, exit_code, seconds: t.elapsed().as_secs_f64(), log };
    Ok((rec, failure))
}

async fn run_window(
    colmap: &mut Colmap,
    opts: &IntrinsicsOptions,
    images_dir: &Path,
    index: usize,
    files: &[String],
    width: u32,
    height: u32,
) -> Result<WindowEstimate, IntrinsicsError> {
    let wdir = opts.workspace.join("windows").join(format!("{index:02}"));
    if wdir.exists() {
        std::fs::remove_dir_all(&wdir).map_err(io_err(&wdir))?;
    }
    let logs = wdir.join("logs");
    let sparse = wdir.join("sparse");
    std::fs::create_dir_all(&sparse).map_err(io_err(&sparse))?;
    let list = wdir.join("image_list.txt");
    std::fs::write(&list, files.join("\n") + "\n").map_err(io_err(&list))?;
    let db = wdir.join("database.db");
    let s = |p: &Path| p.display().to_string();
    let threads = opts.threads.map(|t| t.to_string()).unwrap_or_else(|| "-1".into());
    let mut est = WindowEstimate {
        index,
        frames: files.to_vec(),
        mean_laplacian_variance: 0.0,
        min_laplacian_variance: 0.0,
        registered: 0,
        points3d: 0,
        mean_reprojection_error: None,
        intrinsics: None,
        failure: None,
        used: false,
        commands: Vec::new(),
    };

    let mut fe = vec![
        "--database_path".into(),
        s(&db),
        "--image_path".into(),
        s(images_dir),
        "--image_list_path".into(),
        s(&list),
        "--ImageReader.camera_model".into(),
        "RADIAL_FISHEYE".into(),
        "--ImageReader.single_camera".into(),
        "1".into(),
        "--SiftExtraction.use_gpu".into(),
        "0".into(),
        "--SiftExtraction.num_threads".into(),
        threads.clone(),
    ];
    if let Some(f) = opts.initial_focal {
        let p = FisheyeIntrinsics { f, cx: width as f64 / 2.0, cy: height as f64 / 2.0, k1: 0.0, k2: 0.0 };
        fe.extend(["--ImageReader.camera_params".into(), p.colmap_params_arg()]);
    }
    if let Some(m) = opts.max_image_size {
        fe.extend(["--SiftExtraction.max_image_size".into(), m.to_string()]);
    }
    if let Some(m) = opts.max_num_features {
        fe.extend(["--SiftExtraction.max_num_features".into(), m.to_string()]);
    }
    let matcher = match opts.matcher {
        WindowMatcher::Exhaustive => "exhaustive_matcher",
        WindowMatcher::Sequential => "sequential_matcher",
    };
    let mut ma = vec!["--database_path".into(), s(&db), "--SiftMatching.use_gpu".into(), "0".into()];
    ma.extend(["--SiftMatching.num_threads".into(), threads.clone()]);
    let mp: Vec<String> = vec![
        "--database_path".into(),
        s(&db),
        "--image_path".into(),
        s(images_dir),
        "--output_path".into(),
        s(&sparse),
        "--Mapper.num_threads".into(),
        threads.clone(),
        "--Mapper.ba_refine_focal_length".into(),
        "1".into(),
        "--Mapper.ba_refine_principal_point".into(),
        "0".into(),
        "--Mapper.ba_refine_extra_params".into(),
        "1".into(),
        "--Mapper.min_model_size".into(),
        opts.min_registered.min(files.len()).max(2).to_string(),
    ];
    for (stage, args) in [("feature_extractor", fe), (matcher, ma), ("mapper", mp)] {
        let (rec, failure) = run_colmap(colmap, stage, args, &wdir, &logs).await?;
        est.commands.push(rec);
        if let Some(f) = failure {
            est.failure = Some(format!("{stage} failed: {f}"));
            return Ok(est);
        }
    }
    // The biggest sub-model (read with the model readers: full f64 parameters).
    let models = crate::colmap::model::read_sparse(&sparse)
        .map_err(|e| IntrinsicsError::Invalid(format!("{}: {e}", sparse.display())))?;
    let Some((_, rec)) = models.into_iter().max_by_key(|(_, r)| r.images.len()) else {
        est.failure = Some("the mapper made no model".into());
        return Ok(est);
    };
    est.registered = rec.images.len();
    est.points3d = rec.points3d.len();
    est.mean_reprojection_error = (!rec.points3d.is_empty())
        .then(|| rec.points3d.values().map(|p| p.error).sum::<f64>() / rec.points3d.len() as f64);
    let Some(cam) = rec.cameras.values().next().filter(|_| rec.cameras.len() == 1) else {
        est.failure = Some(format!("the model has {} cameras, expected one", rec.cameras.len()));
        return Ok(est);
    };
    if cam.model != crate::colmap::camera_models::CameraModel::RadialFisheye || cam.params.len() != 5 {
        est.failure = Some(format!("unexpected camera {} with {} parameters", cam.model.name(), cam.params.len()));
        return Ok(est);
    }
    let p = &cam.params;
    est.intrinsics = Some(FisheyeIntrinsics { f: p[0], cx: p[1], cy: p[2], k1: p[3], k2: p[4] });
    if est.registered < opts.min_registered {
        est.failure = Some(format!(
            "only {} of {} frames registered (need {})",
            est.registered,
            files.len(),
            opts.min_registered
        ));
    }
    Ok(est)
}

/// Marks the windows whose estimate goes into the median: a camera, enough registered frames
/// (already checked), at least `min_points` 3D points, a mean reprojection error at most
/// `max_error_ratio` × the best such window's, and (with three or more windows left) an f
/// within `max_focal_deviation` of the median f of those windows.
pub fn select_used(
    estimates: &mut [WindowEstimate],
    min_points: usize,
    max_error_ratio: f64,
    max_focal_deviation: f64,
) {
    for e in estimates.iter_mut() {
        e.used = e.failure.is_none() && e.intrinsics.is_some();
        if e.used && e.points3d < min_points {
            e.used = false;
            e.failure = Some(format!("only {} 3D points (need {min_points})", e.points3d));
        }
    }
    let best =
        estimates.iter().filter(|e| e.used).filter_map(|e| e.mean_reprojection_error).fold(f64::INFINITY, f64::min);
    if best.is_finite() {
        for e in estimates.iter_mut().filter(|e| e.used) {
            let err = e.mean_reprojection_error.unwrap_or(f64::INFINITY);
            if err > max_error_ratio * best {
                e.used = false;
                e.failure = Some(format!(
                    "mean reprojection error {err:.3} px > {max_error_ratio} × the best window's {best:.3} px"
                ));
            }
        }
    }
    let focals: Vec<f64> = estimates.iter().filter(|e| e.used).filter_map(|e| e.intrinsics.map(|i| i.f)).collect();
    if focals.len() >= 3 {
        let m = median(focals);
        for e in estimates.iter_mut().filter(|e| e.used) {
            let f = e.intrinsics.map_or(f64::NAN, |i| i.f);
            let off = (f - m).abs() / m;
            if off.is_nan() || off > max_focal_deviation {
                e.used = false;
                e.failure = Some(format!(
                    "f {f:.2} is {:.0}% from the windows' median f {m:.2} (allowed {:.0}%)",
                    100.0 * off,
                    100.0 * max_focal_deviation
                ));
            }
        }
    }
}

/// The option values `estimate` cannot work with, refused before anything runs.
fn check_options(opts: &IntrinsicsOptions) -> Result<(), IntrinsicsError> {
    if opts.window < 2 || opts.min_window < 2 {
        return Err(IntrinsicsError::Invalid("a window needs at least 2 frames (--window, --min-window)".into()));
    }
    if opts.max_windows == 0 {
        return Err(IntrinsicsError::Invalid("--max-windows must be ≥ 1".into()));
    }
    if !(opts.relative_threshold.is_finite() && (0.0..=1.0).contains(&opts.relative_threshold)) {
        return Err(IntrinsicsError::Invalid(format!(
            "relative threshold {} must be in [0, 1]",
            opts.relative_threshold
        )));
    }
    if !(opts.max_error_ratio.is_finite() && opts.max_error_ratio >= 1.0) {
        return Err(IntrinsicsError::Invalid(format!("max error ratio {} must be ≥ 1", opts.max_error_ratio)));
    }
    if !(opts.max_focal_deviation.is_finite() && opts.max_focal_deviation > 0.0) {
        return Err(IntrinsicsError::Invalid(format!(
            "max focal deviation {} must be a positive fraction",
            opts.max_focal_deviation
        )));
    }
    if !(opts.threshold.is_finite() && opts.threshold >= 0.0) {
        return Err(IntrinsicsError::Invalid(format!("threshold {} must be a number ≥ 0", opts.threshold)));
    }
    Ok(())
}

/// Runs the whole estimate and writes `WS/intrinsics_report.json`.
pub async fn estimate(opts: &IntrinsicsOptions) -> Result<IntrinsicsReport, IntrinsicsError> {
    let t0 = Instant::now();
    check_options(opts)?;
    let _lock = crate::pipeline::lock::lock_workspace(&opts.workspace, "intrinsics")
        .map_err(|e| IntrinsicsError::Invalid(e.to_string()))?;
    let (images_dir, files) = match (&opts.video, &opts.images) {
        (Some(v), None) => {
            let dir = opts.workspace.join("images");
            let mut ex = ExtractOptions::new(v, &dir);
            ex.frames_json = Some(opts.workspace.join(frames::FRAMES_JSON));
            let map = frames::extract(&ex).await?;
            (dir, map.frames.into_iter().map(|f| f.file).collect::<Vec<_>>())
        }
        (None, Some(d)) => {
            let mut files: Vec<String> = std::fs::read_dir(d)
                .map_err(io_err(d))?
                .filter_map(|e| e.ok())
                .filter(|e| e.path().is_file())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| frames::is_image_name(n))
                .collect();
            files.sort();
            (d.clone(), files)
        }
        _ => return Err(IntrinsicsError::Invalid("give exactly one of a video or an images folder".into())),
    };
    if files.is_empty() {
        return Err(IntrinsicsError::Invalid(format!("{}: no image files", images_dir.display())));
    }
    let first = images_dir.join(&files[0]);
    let (width, height) =
        image::image_dimensions(&first).map_err(|source| IntrinsicsError::Image { path: first.clone(), source })?;
    for f in &files {
        let p = images_dir.join(f);
        let d = image::image_dimensions(&p).map_err(|source| IntrinsicsError::Image { path: p.clone(), source })?;
        if d != (width, height) {
            return Err(IntrinsicsError::Invalid(format!(
                "{}: {}x{} differs from the first frame's {width}x{height}; one camera needs one resolution",
                p.display(),
                d.0,
                d.1
            )));
        }
    }

    let scores = score_frames(&images_dir, &files, opts.threshold, opts.relative_threshold, opts.sharpness_radius)?;
    let sharp: Vec<bool> = scores.iter().map(|s| s.sharp).collect();
    let windows = select_windows(&sharp, opts.window, opts.min_window, opts.frame_step, opts.max_windows);
    tracing::info!(
        "{} of {} frames sharp (Laplacian variance > {}); {} window(s)",
        sharp.iter().filter(|s| **s).count(),
        files.len(),
        opts.threshold,
        windows.len()
    );
    if windows.is_empty() {
        return Err(IntrinsicsError::Invalid(format!(
            "no run of {} consecutive sharp frames (Laplacian variance > {}) in {}; the sharpest frame scores {:.1}",
            opts.min_window,
            opts.threshold,
            images_dir.display(),
            scores.iter().map(|s| s.laplacian_variance).fold(0.0, f64::max)
        )));
    }
    // A dry run needs no COLMAP (its version is recorded when there is one).
    let mut colmap = match Colmap::detect(&opts.colmap).await {
        Ok(c) => Some(c),
        Err(_) if opts.dry_run => None,
        Err(e) => return Err(e.into()),
    };
    let colmap_version = colmap.as_ref().map(|c| c.version.banner.clone());
    let mut estimates = Vec::new();
    for (k, w) in windows.iter().enumerate() {
        let wfiles: Vec<String> = w.positions.iter().map(|&p| files[p].clone()).collect();
        let vars: Vec<f64> = w.positions.iter().map(|&p| scores[p].laplacian_variance).collect();
        tracing::info!("window {k}: {} … {} ({} frames)", wfiles[0], wfiles[wfiles.len() - 1], wfiles.len());
        let mut est = if opts.dry_run {
            WindowEstimate {
                index: k,
                frames: wfiles.clone(),
                mean_laplacian_variance: 0.0,
                min_laplacian_variance: 0.0,
                registered: 0,
                points3d: 0,
                mean_reprojection_error: None,
                intrinsics: None,
                failure: Some("dry run: COLMAP not run".into()),
                used: false,
                commands: Vec::new(),
            }
        } else {
            let colmap = colmap.as_mut().expect("detected unless a dry run");
            run_window(colmap, opts, &images_dir, k, &wfiles, width, height).await?
        };
        est.mean_laplacian_variance = vars.iter().sum::<f64>() / vars.len() as f64;
        est.min_laplacian_variance = vars.iter().copied().fold(f64::INFINITY, f64::min);
        match (&est.intrinsics, &est.failure) {
            (Some(i), None) => tracing::info!(
                "window {k}: {}/{} registered, f {:.3} k1 {:.4} k2 {:.4}",
                est.registered,
                wfiles.len(),
                i.f,
                i.k1,
                i.k2
            ),
            (_, Some(f)) => tracing::warn!("window {k}: no estimate: {f}"),
            _ => {}
        }
        estimates.push(est);
    }
    select_used(&mut estimates, opts.min_points, opts.max_error_ratio, opts.max_focal_deviation);
    let used: Vec<FisheyeIntrinsics> = estimates.iter().filter(|e| e.used).filter_map(|e| e.intrinsics).collect();
    let report = IntrinsicsReport {
        scan: opts.scan.clone(),
        width,
        height,
        images_dir,
        threshold: opts.threshold,
        frames: scores,
        windows: estimates,
        median: median_intrinsics(&used),
        colmap_version,
        seconds: t0.elapsed().as_secs_f64(),
    };
    let rp = opts.workspace.join(REPORT_JSON);
    io_util::write_json_atomic(&rp, &report).map_err(io_err(&rp))?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn laplacian_of_flat_and_checker() {
        assert_eq!(laplacian_variance_gray(&[7; 30], 6, 5), 0.0);
        // A single bright pixel in the middle of a 3×3 image: Laplacian −4·v at it; with
        // reflect-101 each edge pixel sees it twice (2v: once directly, once mirrored), the
        // corners not at all.
        let mut g = [0u8; 9];
        g[4] = 10;
        let l = [0.0, 20.0, 0.0, 20.0, -40.0, 20.0, 0.0, 20.0, 0.0];
        let mean = l.iter().sum::<f64>() / 9.0;
        let var = l.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / 9.0;
        assert!((laplacian_variance_gray(&g, 3, 3) - var).abs() < 1e-9);
    }

    #[test]
    fn windows_never_hold_a_blurred_frame() {
        let sharp: Vec<bool> = (0..60).map(|i| !(i % 17 == 5 || (30..34).contains(&i))).collect();
        let w = select_windows(&sharp, 11, 5, 1, 100);
        assert!(!w.is_empty());
        for win in &w {
            assert!(win.positions.iter().all(|&p| sharp[p]));
            assert!(win.positions.windows(2).all(|p| p[1] == p[0] + 1));
            assert!((5..=11).contains(&win.positions.len()));
        }
        let few = select_windows(&sharp, 11, 5, 1, 2);
        assert_eq!(few.len(), 2);
        assert!(few.iter().all(|w| w.positions.len() == 11));
        let stepped = select_windows(&[true; 40], 11, 5, 3, 10);
        assert_eq!(stepped[0].positions, (0..31).step_by(3).collect::<Vec<_>>());
        assert!(select_windows(&[false; 40], 11, 5, 1, 10).is_empty());
    }

    #[test]
    fn badly_conditioned_windows_are_left_out() {
        let w = |f: f64, pts: usize, err: f64| WindowEstimate {
            index: 0,
            frames: vec![],
            mean_laplacian_variance: 0.0,
            min_laplacian_variance: 0.0,
            registered: 10,
            points3d: pts,
            mean_reprojection_error: Some(err),
            intrinsics: Some(FisheyeIntrinsics { f, cx: 0.0, cy: 0.0, k1: 0.0, k2: 0.0 }),
            failure: None,
            used: false,
            commands: vec![],
        };
        let mut e = vec![w(158.0, 600, 0.15), w(337.0, 600, 0.55), w(166.0, 3, 1e-5), w(159.0, 900, 0.18)];
        select_used(&mut e, 50, 2.0, 0.25);
        assert_eq!(e.iter().map(|e| e.used).collect::<Vec<_>>(), [true, false, false, true]);
        assert!(e[1].failure.as_ref().unwrap().contains("reprojection"));
        assert!(e[2].failure.as_ref().unwrap().contains("3D points"));

        // A window that converged far off with a good error: out once three windows are left,
        // kept with only two (no majority to tell which is off).
        let mut e = vec![w(158.0, 600, 0.15), w(398.0, 600, 0.16), w(160.0, 700, 0.17), w(157.0, 900, 0.18)];
        select_used(&mut e, 50, 2.0, 0.25);
        assert_eq!(e.iter().map(|e| e.used).collect::<Vec<_>>(), [true, false, true, true]);
        assert!(e[1].failure.as_ref().unwrap().contains("from the windows' median f 159.00"), "{:?}", e[1].failure);
        let mut two = vec![w(158.0, 600, 0.15), w(398.0, 600, 0.16)];
        select_used(&mut two, 50, 2.0, 0.25);
        assert!(two.iter().all(|e| e.used));
    }

    #[test]
    fn medians() {
        let i = |f| FisheyeIntrinsics { f, cx: 1.0, cy: 2.0, k1: f / 10.0, k2: 0.0 };
        let m = median_intrinsics(&[i(3.0), i(1.0), i(2.0), i(10.0)]).unwrap();
        assert_eq!((m.f, m.k1), (2.5, 0.25));
        assert!(median_intrinsics(&[]).is_none());
    }
}
