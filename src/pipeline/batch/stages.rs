//! The real stages of a batch clip.
//!
//! `reconstruct` is called through the reconstruct library API in this process: it keeps its
//! own resume manifest, runs COLMAP in per-stage process groups that are killed when its future
//! is dropped (the batch's cancellation), and writes `WS/logs/<stage>.log` and `WS/report.json`.
//!
//! `register`, `localize` and `evaluate` run as child processes of this same binary (the
//! subcommands' command lines are the agreed contracts between their owners, unlike their
//! library signatures), each in its own process group with stdout/stderr in
//! `WS/logs/<stage>.log`. That isolates a clip from a stage that aborts, overflows its stack or
//! runs out of memory, gives every stage a complete log for the failure record, and lets
//! cancellation end the whole group. Their cost (a process start, reading JSON) is negligible
//! next to COLMAP's.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use super::{ClipInput, StageCtx, StageFailure, StageFuture, StageOutput, StageRunner};
use crate::pipeline::batch::Stage;
use crate::pipeline::reconstruct::ReconstructOptions;
use crate::process::Spec;

/// Runs the real pipeline stages.
#[derive(Debug, Clone)]
pub struct PipelineRunner {
    /// The `vq3d-colmap` binary for the child stages.
    pub bin: PathBuf,
}

impl PipelineRunner {
    /// The binary is `VQ3D_BIN` when set, else the running executable.
    pub fn from_env() -> std::io::Result<Self> {
        let bin = match std::env::var_os("VQ3D_BIN") {
            Some(b) => PathBuf::from(b),
            None => std::env::current_exe()?,
        };
        Ok(PipelineRunner { bin })
    }
}

/// Outputs of the later stages inside the workspace.
pub fn register_dir(ws: &Path) -> PathBuf {
    ws.join("register")
}
pub fn predictions_path(ws: &Path) -> PathBuf {
    ws.join("localize").join("predictions.json")
}
pub fn metrics_path(ws: &Path) -> PathBuf {
    ws.join("evaluate").join("metrics.json")
}

fn os(s: impl Into<OsString>) -> OsString {
    s.into()
}

/// An option value as the subcommand's command line spells it (clap's name of the variant),
/// so that the child's arguments come from the same typed values its parser produces.
fn cli(v: impl clap::ValueEnum) -> OsString {
    v.to_possible_value().map(|p| p.get_name().to_string()).unwrap_or_default().into()
}

/// Command-line arguments of a child stage.
fn child_args(stage: Stage, ctx: &StageCtx) -> Vec<OsString> {
    let c = &ctx.clip;
    let ws = &ctx.workspace;
    let mut a: Vec<OsString> = Vec::new();
    match stage {
        Stage::Reconstruct => {
            a.push(os("reconstruct"));
            match &c.input {
                ClipInput::Video(v) => a.extend([os("--video"), os(v)]),
                ClipInput::Images(d) => a.extend([os("--images"), os(d)]),
            }
            a.extend([os("--workspace"), os(ws), os("--profile"), os(&c.profile)]);
            if c.engine != crate::engine::Engine::Auto {
                a.extend([os("--engine"), os(c.engine.name())]);
            }
            a.extend([os("--threads"), os(ctx.threads.to_string())]);
            if let Some(m) = &c.camera_model {
                a.extend([os("--camera-model"), os(m)]);
            }
            if let Some(p) = &c.camera_params {
                a.extend([os("--camera-params"), os(p)]);
            }
            if let (Some(scan), Some(file)) = (&c.scan, &c.intrinsics) {
                a.extend([os("--intrinsics"), os(file), os("--scan"), os(scan)]);
            }
            if let Some(g) = &c.ground_truth {
                a.extend([os("--ground-truth"), os(g)]);
            }
            if let Some(s) = c.stride {
                a.extend([os("--stride"), os(s.to_string())]);
            }
            if let Some(f) = c.fps {
                a.extend([os("--fps"), os(f.to_string())]);
            }
            if let Some(m) = c.max_image_size {
                a.extend([os("--max-image-size"), os(m.to_string())]);
            }
            if let Some(m) = c.matcher {
                a.extend([os("--matcher"), cli(m)]);
            }
            if let Some(t) = c.timeout {
                a.extend([os("--timeout"), os(t.to_string())]);
            }
            if let Some(k) = c.loop_pairs {
                a.extend([os("--loop-pairs"), os(k.to_string())]);
            }
            if let Some(k) = c.retrieve {
                a.extend([os("--retrieve"), os(k.to_string())]);
            }
            if let Some(v) = &c.vocab_tree {
                a.extend([os("--vocab-tree"), os(v)]);
            }
            if c.exact_matching == Some(true) {
                a.push(os("--exact-matching"));
            }
            if c.no_space_check == Some(true) {
                a.push(os("--no-space-check"));
            }
            for (flag, v) in [
                ("--chunk-frames", c.chunk_frames),
                ("--chunk-overlap", c.chunk_overlap),
                ("--parallel-chunks", c.parallel_chunks),
                ("--chunk-stride", c.chunk_stride),
            ] {
                if let Some(v) = v {
                    a.extend([os(flag), os(v.to_string())]);
                }
            }
        }
        Stage::Register => {
            a.push(os("register"));
            a.extend([os("--model"), os(ws.join("sparse"))]);
            a.extend([os("--reference"), os(c.reference.clone().unwrap_or_default())]);
            a.extend([os("--out"), os(register_dir(ws))]);
            if ws.join("frames.json").exists() {
                a.extend([os("--frames"), os(ws.join("frames.json"))]);
            }
            if let Some(m) = c.register_method {
                a.extend([os("--method"), cli(m)]);
            }
            if let Some(n) = c.fill_gaps {
                a.extend([os("--fill-gaps"), os(n.to_string()), os("--database"), os(ws.join("database.db"))]);
            }
            if let (Some(true), Some(d)) = (c.depth_anchor, &c.depth) {
                a.extend([os("--depth"), os(d)]);
            }
        }
        Stage::Localize => {
            a.push(os("localize"));
            a.extend([os("--annotations"), os(c.annotations.clone().unwrap_or_default())]);
            a.extend([os("--tracks"), os(c.tracks.clone().unwrap_or_default())]);
            a.extend([os("--poses"), os(register_dir(ws).join("poses.json"))]);
            if let Some(d) = &c.depth {
                a.extend([os("--depth"), os(d)]);
            }
            if let Some(d) = c.depth_source {
                a.extend([os("--depth-source"), cli(d)]);
            }
            a.extend([os("--intrinsics"), os(c.intrinsics.clone().unwrap_or_default())]);
            // The scan itself comes from the annotations' `scan_uid`; with a fixed camera from
            // `scan`, the resolution reconstruct found in the frames picks among the scan's.
            if let Some((w, h)) = fixed_camera_resolution(c, ws) {
                a.extend([os("--resolution"), os(format!("{w}x{h}"))]);
            }
            a.extend([os("--out"), os(predictions_path(ws))]);
            if let Some(f) = c.query_frame {
                a.extend([os("--frame"), cli(f)]);
            }
        }
        Stage::Evaluate => {
            a.push(os("evaluate"));
            a.extend([os("--results"), os(predictions_path(ws)), os("--json")]);
            if let Some(cv) = c.convention {
                a.extend([os("--convention"), cli(cv)]);
            }
        }
    }
    a
}

/// The frame size of reconstruct's fixed camera (`WS/report.json`), when the clip has a `scan`.
fn fixed_camera_resolution(c: &super::ClipSpec, ws: &Path) -> Option<(u32, u32)> {
    c.scan.as_ref()?;
    let report =
        crate::pipeline::reconstruct::ReconstructReport::read(&ws.join(crate::pipeline::reconstruct::REPORT)).ok()?;
    report.fixed_camera.map(|f| (f.width, f.height))
}

/// Size and modification time of an input, so that a replaced input file reruns its stage.
fn stamp(p: &Path) -> String {
    match std::fs::metadata(p) {
        Ok(m) => {
            let t = m.modified().ok().and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok());
            format!("{}:{}", m.len(), t.map_or(0, |d| d.as_nanos()))
        }
        Err(_) => "missing".into(),
    }
}

impl StageRunner for PipelineRunner {
    fn fingerprint(&self, stage: Stage, ctx: &StageCtx) -> String {
        let mut h = crate::fingerprint::Fingerprint::new(stage.name());
        for a in child_args(stage, ctx) {
            h.field_bytes(a.as_encoded_bytes());
        }
        let c = &ctx.clip;
        let inputs: Vec<&PathBuf> = match stage {
            // Reconstruct's own manifest notices changed intrinsics; the stamps make the batch
            // record tell a changed input too.
            Stage::Reconstruct => {
                let scan_file = c.scan.as_ref().and(c.intrinsics.as_ref());
                scan_file.into_iter().chain(c.ground_truth.iter()).chain(c.vocab_tree.iter()).collect()
            }
            Stage::Register => c.reference.iter().collect(),
            Stage::Localize => [&c.annotations, &c.tracks, &c.intrinsics].into_iter().flatten().collect(),
            Stage::Evaluate => vec![],
        };
        for p in inputs {
            h.field(&stamp(p));
        }
        h.finish()
    }

    fn resumes_itself(&self, stage: Stage) -> bool {
        stage == Stage::Reconstruct
    }

    fn run(&self, stage: Stage, ctx: StageCtx) -> StageFuture {
        let bin = self.bin.clone();
        Box::pin(async move {
            match stage {
                Stage::Reconstruct => reconstruct(&ctx).await,
                Stage::Register => {
                    let dir = register_dir(&ctx.workspace);
                    if dir.exists() {
                        std::fs::remove_dir_all(&dir)
                            .map_err(|e| StageFailure::new(format!("cannot clear {}: {e}", dir.display()), None))?;
                    }
                    run_child(&bin, stage, &ctx, None).await
                }
                Stage::Localize => {
                    let p = predictions_path(&ctx.workspace);
                    std::fs::create_dir_all(p.parent().unwrap())
                        .map_err(|e| StageFailure::new(format!("cannot create {}: {e}", p.display()), None))?;
                    run_child(&bin, stage, &ctx, None).await
                }
                Stage::Evaluate => run_child(&bin, stage, &ctx, Some(metrics_path(&ctx.workspace))).await,
            }
        })
    }
}

/// The reconstruct options for a clip.
pub fn reconstruct_options(ctx: &StageCtx) -> Result<ReconstructOptions, String> {
    let c = &ctx.clip;
    let (video, images) = match &c.input {
        ClipInput::Video(v) => (Some(v.clone()), None),
        ClipInput::Images(d) => (None, Some(d.clone())),
    };
    let camera_params = match &c.camera_params {
        None => None,
        Some(text) => Some(
            text.split(',')
                .map(|x| x.trim().parse::<f64>().map_err(|_| format!("camera_params `{text}`: `{x}` is not a number")))
                .collect::<Result<Vec<f64>, String>>()?,
        ),
    };
    Ok(ReconstructOptions {
        video,
        images,
        workspace: ctx.workspace.clone(),
        profile: c.profile.clone(),
        engine: c.engine,
        camera_model: c.camera_model.clone(),
        camera_params,
        intrinsics: c.scan.as_ref().and(c.intrinsics.clone()),
        scan: c.scan.clone(),
        ground_truth: c.ground_truth.clone(),
        loop_pairs: c.loop_pairs,
        retrieve: c.retrieve,
        vocab_tree: c.vocab_tree.clone(),
        exact_matching: c.exact_matching == Some(true),
        no_space_check: c.no_space_check == Some(true),
        chunk_frames: c.chunk_frames,
        chunk_overlap: c.chunk_overlap,
        parallel_chunks: c.parallel_chunks,
        chunk_stride: c.chunk_stride,
        threads: Some(ctx.threads),
        stride: c.stride.map(|s| s as usize),
        fps: c.fps,
        max_image_size: c.max_image_size,
        matcher: c.matcher,
        timeout: c
            .timeout
            .map(crate::pipeline::limits::timeout_from_secs)
            .transpose()
            .map_err(|e| format!("timeout {e}"))?,
        // No progress bars from concurrent clips; cancellation is the batch's: dropping the
        // future kills the running COLMAP stage's process group.
        progress: false,
        handle_signals: false,
        caller_holds_lock: true,
        ..Default::default()
    })
}

/// Reconstruct through the library, in this process.
async fn reconstruct(ctx: &StageCtx) -> Result<StageOutput, StageFailure> {
    let opts = reconstruct_options(ctx).map_err(|e| StageFailure::new(e, None))?;
    match crate::pipeline::reconstruct::reconstruct_explained(&opts).await {
        Ok(report) => Ok(StageOutput {
            reused: !report.stages.is_empty() && report.stages.iter().all(|s| s.reused),
            log: Some(ctx.workspace.join(crate::pipeline::reconstruct::REPORT)),
        }),
        Err(failed) => {
            let e = &failed.error;
            // The failing COLMAP stage's log, as the report names it.
            let report = crate::pipeline::reconstruct::ReconstructReport::read(
                &ctx.workspace.join(crate::pipeline::reconstruct::REPORT),
            )
            .ok();
            let log = report
                .as_ref()
                .and_then(|r| {
                    let failed = r.failed_stage.as_deref()?;
                    r.stages.iter().find(|s| s.name == failed).map(|s| s.log.clone())
                })
                .or_else(|| newest_colmap_log(&ctx.workspace));
            // One line for the summary's `error` column: COLMAP's last log lines (a glog stack
            // trace after an abort) stay in the log the record names.
            // With a known cause (a full disk, a killed child), its one line says it all.
            let line = match &failed.cause {
                Some(c) => c.one_line(),
                None => {
                    let text = format!("{e:#}");
                    text.lines().next().unwrap_or_default().trim_end_matches("; last lines:").to_string()
                }
            };
            Err(StageFailure::new(line, log))
        }
    }
}

/// The most recently written stage log of reconstruct (where a COLMAP failure is told).
fn newest_colmap_log(ws: &Path) -> Option<PathBuf> {
    std::fs::read_dir(ws.join("logs"))
        .ok()?
        .flatten()
        .filter(|e| {
            let n = e.file_name();
            let n = n.to_string_lossy();
            n.ends_with(".log") && !n.starts_with("batch-")
        })
        .filter_map(|e| Some((e.metadata().ok()?.modified().ok()?, e.path())))
        .max()
        .map(|(_, p)| p)
}

/// Runs `bin <stage args>` with stdout+stderr in `WS/logs/batch-<stage>.log` (or stdout into
/// `stdout_json`, which must be JSON and is written atomically). Dropping the future (the
/// batch's cancellation) kills the child's process group.
async fn run_child(
    bin: &Path,
    stage: Stage,
    ctx: &StageCtx,
    stdout_json: Option<PathBuf>,
) -> Result<StageOutput, StageFailure> {
    let log = ctx.log_path(&format!("batch-{stage}"));
    let fail = |e: String| StageFailure::new(e, Some(log.clone()));
    let mut spec = Spec::new(bin)
        .args(child_args(stage, ctx))
        .env("RAYON_NUM_THREADS", ctx.threads.to_string())
        .env("OMP_NUM_THREADS", ctx.threads.to_string())
        .log(&log)
        .orchestrator_child();
    if stdout_json.is_some() {
        spec = spec.capture_stdout();
    }
    let done = crate::process::run(&spec, None, |_, _| {}).await.map_err(|e| fail(e.to_string()))?;
    if !done.success() {
        let tail = crate::process::file_tail(&log, 6);
        return Err(fail(format!("`vq3d-colmap {stage}` failed ({}): {tail}", done.describe_status())));
    }
    if let Some(dest) = stdout_json {
        let v: serde_json::Value = serde_json::from_slice(&done.stdout)
            .map_err(|e| fail(format!("`vq3d-colmap {stage} --json` printed no JSON object: {e}")))?;
        crate::io_util::write_json_atomic(&dest, &v)
            .map_err(|e| fail(format!("cannot write {}: {e}", dest.display())))?;
    }
    Ok(StageOutput { reused: false, log: Some(log) })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ego4d::intrinsics::{FisheyeIntrinsics, FixedCamera};
    use crate::pipeline::batch::Manifest;

    fn ctx(toml: &str, ws: &Path) -> StageCtx {
        let m = Manifest::parse(toml, false, Path::new("/data/m.toml")).unwrap();
        StageCtx { clip: m.clips[0].clone(), workspace: ws.to_owned(), threads: 2 }
    }

    fn strings(a: Vec<OsString>) -> Vec<String> {
        a.into_iter().map(|s| s.to_string_lossy().into_owned()).collect()
    }

    /// The value after `flag`, if the flag is there.
    fn value<'a>(a: &'a [String], flag: &str) -> Option<&'a str> {
        a.iter().position(|x| x == flag).map(|i| a[i + 1].as_str())
    }

    const EGO4D: &str = r#"
[[clip]]
id = "c"
video = "c.mp4"
intrinsics = "scan_to_intrinsics.json"
scan = "unict_Scooter mechanic_31"
ground_truth = "gt/sparse/0"
reference = "ref.json"
annotations = "ann.json"
tracks = "tracks.json"
depth = "depth"
"#;

    #[test]
    fn scan_and_ground_truth_reach_reconstruct() {
        let d = tempfile::tempdir().unwrap();
        let c = ctx(EGO4D, d.path());
        let a = strings(child_args(Stage::Reconstruct, &c));
        assert_eq!(value(&a, "--intrinsics"), Some("/data/scan_to_intrinsics.json"));
        assert_eq!(value(&a, "--scan"), Some("unict_Scooter mechanic_31"));
        assert_eq!(value(&a, "--ground-truth"), Some("/data/gt/sparse/0"));
        assert!(!a.iter().any(|x| x == "--camera-params"), "{a:?}");
        let o = reconstruct_options(&c).unwrap();
        assert_eq!(o.intrinsics.as_deref(), Some(Path::new("/data/scan_to_intrinsics.json")));
        assert_eq!(o.scan.as_deref(), Some("unict_Scooter mechanic_31"));
        assert_eq!(o.ground_truth.as_deref(), Some(Path::new("/data/gt/sparse/0")));
        assert_eq!(o.camera_params, None);

        // Both are part of the reconstruct stage's fingerprint.
        let r = PipelineRunner { bin: "vq3d-colmap".into() };
        let fp = r.fingerprint(Stage::Reconstruct, &c);
        let other_scan = ctx(&EGO4D.replace("Scooter mechanic_31", "Baker_32"), d.path());
        let no_gt = ctx(&EGO4D.replace("ground_truth = \"gt/sparse/0\"\n", ""), d.path());
        assert_ne!(fp, r.fingerprint(Stage::Reconstruct, &other_scan));
        assert_ne!(fp, r.fingerprint(Stage::Reconstruct, &no_gt));
        assert_eq!(fp, r.fingerprint(Stage::Reconstruct, &ctx(EGO4D, d.path())));
    }

    #[test]
    fn intrinsics_without_scan_stay_with_localize() {
        // A camera file for localize only: reconstruct estimates its own camera as before.
        let d = tempfile::tempdir().unwrap();
        let c = ctx(&EGO4D.replace("scan = \"unict_Scooter mechanic_31\"\n", ""), d.path());
        let a = strings(child_args(Stage::Reconstruct, &c));
        assert!(!a.iter().any(|x| x == "--intrinsics" || x == "--scan"), "{a:?}");
        let o = reconstruct_options(&c).unwrap();
        assert_eq!((o.intrinsics, o.scan), (None, None));
        let l = strings(child_args(Stage::Localize, &c));
        assert_eq!(value(&l, "--intrinsics"), Some("/data/scan_to_intrinsics.json"));
        assert_eq!(value(&l, "--resolution"), None);
    }

    #[test]
    fn localize_gets_the_fixed_cameras_resolution() {
        let d = tempfile::tempdir().unwrap();
        let c = ctx(EGO4D, d.path());
        // Before reconstruct has run there is no report: no resolution.
        let l = strings(child_args(Stage::Localize, &c));
        assert_eq!(value(&l, "--intrinsics"), Some("/data/scan_to_intrinsics.json"));
        assert_eq!(value(&l, "--resolution"), None);
        let report = crate::pipeline::reconstruct::ReconstructReport {
            fixed_camera: Some(FixedCamera {
                scan: "unict_Scooter mechanic_31".into(),
                width: 1440,
                height: 1080,
                intrinsics: FisheyeIntrinsics { f: 700.0, cx: 720.0, cy: 540.0, k1: 0.1, k2: 0.0 },
            }),
            ..Default::default()
        };
        crate::io_util::write_json_atomic(&d.path().join(crate::pipeline::reconstruct::REPORT), &report).unwrap();
        let l = strings(child_args(Stage::Localize, &c));
        assert_eq!(value(&l, "--resolution"), Some("1440x1080"));
        assert_eq!(value(&l, "--poses"), Some(register_dir(d.path()).join("poses.json").to_str().unwrap()));
    }

    #[test]
    fn chunking_reaches_reconstruct_and_its_fingerprint() {
        let d = tempfile::tempdir().unwrap();
        let base = "[[clip]]\nid = \"c\"\nimages = \"f\"\n";
        let with = format!("{base}chunk_frames = 100\nchunk_overlap = 25\nparallel_chunks = 4\nchunk_stride = 2\n");
        let c = ctx(&with, d.path());
        let a = strings(child_args(Stage::Reconstruct, &c));
        assert_eq!(value(&a, "--chunk-frames"), Some("100"));
        assert_eq!(value(&a, "--chunk-overlap"), Some("25"));
        assert_eq!(value(&a, "--parallel-chunks"), Some("4"));
        assert_eq!(value(&a, "--chunk-stride"), Some("2"));
        let o = reconstruct_options(&c).unwrap();
        assert_eq!((o.chunk_frames, o.chunk_overlap, o.parallel_chunks), (Some(100), Some(25), Some(4)));
        assert_eq!(o.chunk_stride, Some(2));
        let plain = ctx(base, d.path());
        assert!(!strings(child_args(Stage::Reconstruct, &plain)).iter().any(|x| x.starts_with("--chunk")));
        let r = PipelineRunner { bin: "vq3d-colmap".into() };
        assert_ne!(r.fingerprint(Stage::Reconstruct, &c), r.fingerprint(Stage::Reconstruct, &plain));
    }

    #[test]
    fn gap_filling_and_the_depth_anchor_reach_register() {
        let d = tempfile::tempdir().unwrap();
        let base = "[[clip]]\nid = \"c\"\nimages = \"f\"\nreference = \"ref.json\"\ndepth = \"depth\"\n";
        let with = format!("{base}fill_gaps = 3\ndepth_anchor = true\n");
        let c = ctx(&with, d.path());
        let a = strings(child_args(Stage::Register, &c));
        assert_eq!(value(&a, "--fill-gaps"), Some("3"));
        assert!(value(&a, "--database").is_some_and(|p| p.ends_with("database.db")), "{a:?}");
        assert!(value(&a, "--depth").is_some_and(|p| p.ends_with("depth")), "{a:?}");
        let plain = ctx(base, d.path());
        let p = strings(child_args(Stage::Register, &plain));
        assert!(!p.iter().any(|x| x == "--fill-gaps" || x == "--depth" || x == "--database"), "{p:?}");
        let off = ctx(&format!("{base}fill_gaps = 0\ndepth_anchor = false\n"), d.path());
        assert_eq!(strings(child_args(Stage::Register, &off)), p, "0 and false are off");
        let r = PipelineRunner { bin: "vq3d-colmap".into() };
        assert_ne!(r.fingerprint(Stage::Register, &c), r.fingerprint(Stage::Register, &plain));
    }

    #[test]
    fn loop_pairs_and_vocab_tree_reach_reconstruct() {
        let d = tempfile::tempdir().unwrap();
        let tree = d.path().join("tree.bin");
        std::fs::write(&tree, b"tree").unwrap();
        let base = "[[clip]]\nid = \"c\"\nimages = \"f\"\n";
        let with = format!("{base}loop_pairs = 3\nretrieve = 20\nvocab_tree = \"{}\"\n", tree.display());
        let c = ctx(&with, d.path());
        let a = strings(child_args(Stage::Reconstruct, &c));
        assert_eq!(value(&a, "--loop-pairs"), Some("3"));
        assert_eq!(value(&a, "--retrieve"), Some("20"));
        assert_eq!(reconstruct_options(&c).unwrap().retrieve, Some(20));
        assert_eq!(value(&a, "--vocab-tree"), tree.to_str());
        let o = reconstruct_options(&c).unwrap();
        assert_eq!((o.loop_pairs, o.vocab_tree.as_deref()), (Some(3), Some(tree.as_path())));
        let plain = ctx(base, d.path());
        let a = strings(child_args(Stage::Reconstruct, &plain));
        assert!(!a.iter().any(|x| x == "--loop-pairs" || x == "--vocab-tree"), "{a:?}");
        let o = reconstruct_options(&plain).unwrap();
        assert_eq!((o.loop_pairs, o.vocab_tree), (None, None));

        // K, the tree's path and the tree file itself are in the batch record's fingerprint.
        let r = PipelineRunner { bin: "vq3d-colmap".into() };
        let fp = r.fingerprint(Stage::Reconstruct, &c);
        assert_ne!(fp, r.fingerprint(Stage::Reconstruct, &plain));
        assert_ne!(fp, r.fingerprint(Stage::Reconstruct, &ctx(&with.replace("= 3", "= 4"), d.path())));
        std::fs::write(&tree, b"another tree").unwrap();
        assert_ne!(fp, r.fingerprint(Stage::Reconstruct, &c));
    }
}
