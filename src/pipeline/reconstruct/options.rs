//! The options of `reconstruct`, one typed struct shared by the CLI, batch manifests and the
//! demo, and their validation (everything that can be checked before COLMAP is asked anything).

use std::path::PathBuf;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::ReconstructError;
use crate::colmap::profile::Matcher;
use crate::ego4d::intrinsics::{self as ego4d_intrinsics, FixedCamera};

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
    /// Native loop-closure pairs: K candidates per image after matching (overrides the
    /// profile's `loop_pairs`; 0 turns them off).
    pub loop_pairs: Option<usize>,
    /// After the mapper: each frame in no sub-model matched with its K most similar registered
    /// frames and registered where it can be ([`crate::pipeline::retrieve`]; 0 or `None`: off).
    #[serde(default)]
    pub retrieve: Option<usize>,
    /// Exact matching in Rust, verified by `matches_importer` (also the profile's
    /// `exact_matching`): the database becomes reproducible ([`crate::matching`]).
    #[serde(default)]
    pub exact_matching: bool,
    /// Chunked mapping: frames per window (overrides the profile's `[chunking]`; 0 = one
    /// mapper over the whole clip).
    #[serde(default)]
    pub chunk_frames: Option<usize>,
    /// Frames each window shares with the next.
    #[serde(default)]
    pub chunk_overlap: Option<usize>,
    /// Windows mapped at the same time.
    #[serde(default)]
    pub parallel_chunks: Option<usize>,
    /// Windows map every S-th frame; the rest are registered into the merged models.
    #[serde(default)]
    pub chunk_stride: Option<usize>,
    /// Skip the final bundle adjustment of merged models.
    #[serde(default)]
    pub no_final_ba: bool,
    /// Chunked mapping: every window refines its own intrinsics (no shared camera).
    #[serde(default)]
    pub chunk_own_cameras: bool,
    /// Chunked mapping: leave the frames no window registered out of the merged models instead
    /// of registering them into the nearest one.
    #[serde(default)]
    pub no_register_leftovers: bool,
    /// Which part of a chunked run this call does (all of it, or one step of a cluster run).
    #[serde(default)]
    pub chunk_step: ChunkStep,
    /// Start even when the workspace's filesystem has less free space than the run is
    /// estimated to need ([`crate::pipeline::space`]).
    #[serde(default)]
    pub no_space_check: bool,
    /// Stop the whole run after this long (kills the running COLMAP stage).
    pub timeout: Option<Duration>,
    /// More COLMAP options, applied after the profile: (stage table, option, value); the stage
    /// table is one of `feature_extractor`, `matching`, `sequential_matcher`, `exhaustive_matcher`,
    /// `mapper`.
    pub extra_options: Vec<(String, String, String)>,
    /// Who runs the stages: the COLMAP binary or pycolmap ([`crate::engine`]).
    #[serde(default)]
    pub engine: crate::engine::Engine,
    /// pycolmap's Python (default: `VQ3D_PYCOLMAP_PYTHON`, else the install script's venv).
    #[serde(default)]
    pub pycolmap_python: Option<PathBuf>,
    /// The COLMAP executable.
    pub colmap: PathBuf,
    pub ffmpeg: PathBuf,
    pub ffprobe: PathBuf,
    /// Draw progress bars (only ever on a terminal).
    pub progress: bool,
    /// Stop cleanly on Ctrl-C / SIGTERM (kills the running stage, exits with an error).
    pub handle_signals: bool,
    /// The caller already holds the workspace lock (a batch clip locks its workspace for all
    /// of its stages); otherwise `reconstruct` takes it.
    #[serde(skip)]
    pub caller_holds_lock: bool,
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
            loop_pairs: None,
            retrieve: None,
            exact_matching: false,
            chunk_frames: None,
            chunk_overlap: None,
            parallel_chunks: None,
            chunk_stride: None,
            no_final_ba: false,
            chunk_own_cameras: false,
            no_register_leftovers: false,
            chunk_step: ChunkStep::All,
            no_space_check: false,
            timeout: None,
            extra_options: Vec::new(),
            engine: crate::engine::Engine::Auto,
            pycolmap_python: None,
            colmap: PathBuf::from("colmap"),
            ffmpeg: PathBuf::from("ffmpeg"),
            ffprobe: PathBuf::from("ffprobe"),
            progress: true,
            handle_signals: true,
            caller_holds_lock: false,
        }
    }
}

/// The part of a chunked reconstruction one call does. A cluster runs `Prepare` once (frames,
/// features, matching), `Window(i)` once per window (in parallel, each on its own lock), then
/// `Merge`; `All` does everything in one process.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChunkStep {
    #[default]
    All,
    Prepare,
    Window(usize),
    Merge,
}

/// The chunking in effect: the profile's `[chunking]` table, then the command line's numbers;
/// `None` for one mapper over the whole clip.
pub fn resolve_chunking(
    opts: &ReconstructOptions,
    profile: &crate::colmap::profile::Profile,
) -> Result<Option<crate::pipeline::chunked::ChunkOptions>, ReconstructError> {
    let table = profile.chunking.clone();
    let frames = opts.chunk_frames.or(table.as_ref().and_then(|t| t.frames));
    let on = match frames {
        Some(0) => false,
        Some(_) => true,
        None => table.is_some(),
    };
    if !on {
        if opts.chunk_step != ChunkStep::All {
            return Err(ReconstructError::Input(
                "--chunk-prepare, --only-chunk and --chunk-merge need chunked mapping (--chunk-frames N or a profile with [chunking])".into(),
            ));
        }
        return Ok(None);
    }
    let d = crate::pipeline::chunked::ChunkOptions::default();
    let t = table.unwrap_or_default();
    let mut c = crate::pipeline::chunked::ChunkOptions {
        frames: frames.unwrap_or(d.frames),
        overlap: opts.chunk_overlap.or(t.overlap).unwrap_or(d.overlap),
        stride: opts.chunk_stride.or(t.stride).unwrap_or(d.stride),
        parallel: opts.parallel_chunks.or(t.parallel).unwrap_or(d.parallel),
        min_shared: t.min_shared.unwrap_or(d.min_shared),
        final_ba: !opts.no_final_ba && t.final_ba.unwrap_or(d.final_ba),
        shared_camera: !opts.chunk_own_cameras && t.shared_camera.unwrap_or(d.shared_camera),
        register_leftovers: !opts.no_register_leftovers && t.register_leftovers.unwrap_or(d.register_leftovers),
    };
    // A keyframe stride needs the leftover registration, which --no-register-leftovers turns
    // off. Asked for on the command line, that is refused (by `validate`); coming from the
    // profile (`long`), the windows instead map every frame of the same stretch of the clip:
    // the profile's frames and overlap times the stride.
    if opts.chunk_stride.is_none() && c.stride > 1 && !c.register_leftovers {
        if opts.chunk_frames.is_none() {
            c.frames *= c.stride;
        }
        if opts.chunk_overlap.is_none() {
            c.overlap *= c.stride;
        }
        tracing::info!(
            "chunking: the profile's keyframe stride {} is not used (--no-register-leftovers); windows map every frame: {} frames overlapping by {}",
            c.stride,
            c.frames,
            c.overlap
        );
        c.stride = 1;
    }
    c.validate().map_err(ReconstructError::Input)?;
    Ok(Some(c))
}

/// Checks the options on their own, before anything runs or touches the workspace.
pub fn validate(opts: &ReconstructOptions) -> Result<(), ReconstructError> {
    let bad = |m: String| Err(ReconstructError::Input(m));
    match (&opts.video, &opts.images) {
        (Some(_), Some(_)) => return bad("give either a video or an image folder, not both".into()),
        (None, None) => return bad("give a video (--video FILE) or an image folder (--images DIR)".into()),
        (Some(v), None) if !v.is_file() => return bad(format!("video {} does not exist", v.display())),
        (Some(v), None) if std::fs::metadata(v).is_ok_and(|m| m.len() == 0) => {
            return bad(format!("video {} is empty (0 bytes)", v.display()));
        }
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
    if let Some(k) = opts.loop_pairs
        && k > 100
    {
        return bad(format!("--loop-pairs {k} is more than 100 candidates per image"));
    }
    if let Some(k) = opts.retrieve
        && k > 100
    {
        return bad(format!("--retrieve {k} is more than 100 candidates per frame"));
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
pub(super) async fn resolve_fixed_camera(opts: &ReconstructOptions) -> Result<Option<FixedCamera>, ReconstructError> {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunking_comes_from_the_profile_then_the_command_line() {
        use crate::colmap::profile::Profile;
        let long = Profile::load("long").unwrap();
        let egoloc = Profile::load("egoloc").unwrap();
        let d = ReconstructOptions::default();
        let c = resolve_chunking(&d, &long).unwrap().unwrap();
        assert_eq!((c.frames, c.overlap, c.stride, c.parallel, c.final_ba), (60, 15, 2, 2, true));
        assert_eq!(resolve_chunking(&d, &egoloc).unwrap(), None);
        let o = ReconstructOptions { chunk_frames: Some(0), ..Default::default() };
        assert_eq!(resolve_chunking(&o, &long).unwrap(), None);
        let o = ReconstructOptions {
            chunk_frames: Some(80),
            chunk_overlap: Some(20),
            parallel_chunks: Some(3),
            no_final_ba: true,
            ..Default::default()
        };
        let c = resolve_chunking(&o, &egoloc).unwrap().unwrap();
        assert_eq!((c.frames, c.overlap, c.parallel, c.final_ba), (80, 20, 3, false));
        let o = ReconstructOptions { chunk_frames: Some(80), chunk_overlap: Some(50), ..Default::default() };
        assert!(resolve_chunking(&o, &egoloc).unwrap_err().to_string().contains("at most half"));
        let o = ReconstructOptions { chunk_step: ChunkStep::Merge, ..Default::default() };
        assert!(resolve_chunking(&o, &egoloc).unwrap_err().to_string().contains("need chunked mapping"));
        // The keyframe stride: the command line over the profile's `[chunking] stride`.
        let o =
            ReconstructOptions { chunk_frames: Some(60), chunk_overlap: Some(15), chunk_stride: Some(2), ..d.clone() };
        assert_eq!(resolve_chunking(&o, &egoloc).unwrap().unwrap().stride, 2);
        let strided: Profile = Profile::parse("d", "[chunking]\nframes = 60\noverlap = 15\nstride = 3\n").unwrap();
        assert_eq!(resolve_chunking(&d, &strided).unwrap().unwrap().stride, 3);
        let o = ReconstructOptions { chunk_stride: Some(1), ..d.clone() };
        assert_eq!(resolve_chunking(&o, &strided).unwrap().unwrap().stride, 1);
        // A stride on the command line that cannot be honoured is refused; the profile's is
        // dropped for every frame of the same stretch (windows and overlap times the stride).
        let o = ReconstructOptions { no_register_leftovers: true, chunk_stride: Some(3), ..d.clone() };
        let e = resolve_chunking(&o, &strided).unwrap_err().to_string();
        assert!(e.contains("--chunk-stride 3") && e.contains("--no-register-leftovers"), "{e}");
        let o = ReconstructOptions { no_register_leftovers: true, ..d.clone() };
        let c = resolve_chunking(&o, &strided).unwrap().unwrap();
        assert_eq!((c.frames, c.overlap, c.stride), (180, 45, 1));
        let o = ReconstructOptions { no_register_leftovers: true, chunk_frames: Some(100), ..d.clone() };
        let c = resolve_chunking(&o, &strided).unwrap().unwrap();
        assert_eq!((c.frames, c.overlap, c.stride), (100, 45, 1));
        // Every engine runs the profile's keyframe windows: `long` is the same plan on both.
        for engine in [crate::engine::Engine::Pycolmap, crate::engine::Engine::Colmap, crate::engine::Engine::Auto] {
            let o = ReconstructOptions { engine, ..d.clone() };
            let c = resolve_chunking(&o, &long).unwrap().unwrap();
            assert_eq!((c.frames, c.overlap, c.stride, c.register_leftovers), (60, 15, 2, true), "{engine}");
        }
    }

    #[test]
    fn input_errors_name_the_problem() {
        let o = ReconstructOptions { images: Some("/nonexistent/frames".into()), ..Default::default() };
        assert!(validate(&o).unwrap_err().to_string().contains("/nonexistent/frames"));
        let d = tempfile::tempdir().unwrap();
        let o = ReconstructOptions {
            images: Some(d.path().into()),
            camera_model: Some("PINHOLE".into()),
            camera_params: Some(vec![1.0, 2.0]),
            ..Default::default()
        };
        assert!(validate(&o).unwrap_err().to_string().contains("takes 4 parameters"));
        let o = ReconstructOptions {
            images: Some(d.path().into()),
            camera_model: Some("PINHOL".into()),
            ..Default::default()
        };
        assert!(validate(&o).unwrap_err().to_string().contains("unknown camera model `PINHOL`"));
        let o =
            ReconstructOptions { images: Some(d.path().into()), stride: Some(2), fps: Some(5.0), ..Default::default() };
        assert!(validate(&o).is_err());
    }
}
