//! Plan → run: prepares a reconstruction (options checked, COLMAP asked for its option lists
//! once), then runs the frames stage and the COLMAP stages one after the other, skipping those
//! the manifest shows finished, each into staging and committed only when it succeeded.

use std::io::IsTerminal;
use std::path::Path;
use std::time::Instant;

use super::frames::{self, FRAMES_JSON};
use super::manifest::{Fingerprint, Manifest};
use super::plan::{self, Paths, Planned, StageOptions, abs};
use super::record::{Finished, invalidate_from, push_reused, record_finished, stage_index};
use super::report::ReconstructReport;
use super::{ReconstructError, ground_truth, options, stats, ws_err};
use crate::colmap::profile::{Profile, STAGE_TABLES};
use crate::colmap::runner::{self, Colmap, RunnerError};
use crate::ego4d::intrinsics::FixedCamera;
use crate::matching::PairSource;
use crate::pipeline::frames::FrameMap;
use crate::pipeline::lock::{WorkspaceLock, lock_workspace};
use crate::process::{self, Cancel, CancelSource};

use super::options::{ChunkStep, ReconstructOptions};
use super::steps;
use crate::pipeline::chunked::stage::{ChunkedReport, ChunkedStage, has_model};

/// Everything checked and resolved before the workspace is touched.
struct Prepared {
    paths: Paths,
    stages: StageOptions,
    /// The program that runs the stages (`colmap`, or pycolmap's Python).
    program: std::path::PathBuf,
    /// With `--engine pycolmap`: the probed installation (it plans its own stages).
    pycolmap: Option<crate::engine::pycolmap::Pycolmap>,
    fixed_camera: Option<FixedCamera>,
    ground_truth: Option<ground_truth::GroundTruth>,
}

/// Validates the options, loads the profile, resolves the camera and the ground truth, and
/// checks every stage's options against the installed COLMAP.
async fn prepare(
    opts: &ReconstructOptions,
    ws: &Path,
    report: &mut ReconstructReport,
) -> Result<Prepared, ReconstructError> {
    options::validate(opts)?;
    let profile = Profile::load(&opts.profile)?;
    report.profile = profile.name.clone();
    report.profile_description = profile.description.clone();
    for (t, _, _) in &opts.extra_options {
        if !STAGE_TABLES.contains(&t.as_str()) {
            return Err(ReconstructError::Input(format!(
                "extra option for unknown stage `{t}` (stages: {})",
                STAGE_TABLES.join(", ")
            )));
        }
    }
    let fixed_camera = options::resolve_fixed_camera(opts).await?;
    report.intrinsics_file = opts.intrinsics.as_deref().map(abs);
    report.fixed_camera = fixed_camera.clone();
    let ground_truth = match &opts.ground_truth {
        Some(p) => Some(
            ground_truth::GroundTruth::read(&abs(p))
                .map_err(|e| ReconstructError::Input(format!("--ground-truth: {e}")))?,
        ),
        None => None,
    };
    let paths = Paths::new(ws, opts);
    let choice = super::pycolmap_plan::choose(opts, &profile, &paths).await?;
    report.engine = choice.engine.name().into();
    report.engine_reason = choice.reason.clone();
    tracing::info!("engine: {} ({})", choice.engine, choice.reason);
    if let Some(py) = choice.pycolmap {
        let stages = super::pycolmap_plan::prepare(&py, opts, &profile, &paths, fixed_camera.as_ref(), report)?;
        return Ok(Prepared {
            paths,
            stages,
            program: py.python.clone(),
            pycolmap: Some(py),
            fixed_camera,
            ground_truth,
        });
    }
    let mut colmap = Colmap::detect(&opts.colmap).await?;
    report.colmap_version = colmap.version.to_string();
    report.colmap_banner = colmap.version.banner.clone();
    let mut stages = plan::stage_options(opts, &profile, colmap.version.cuda, &paths, fixed_camera.as_ref())?;
    report.matcher = Some(stages.matcher);
    let mut notes = Vec::new();
    let matching_command = stages.matching_command();
    for (command, list) in [
        ("feature_extractor", &mut stages.feature_extractor),
        (matching_command, &mut stages.matching),
        ("mapper", &mut stages.mapper),
    ] {
        let (checked, n) = colmap.prepare(command, list).await?;
        *list = checked;
        notes.extend(n);
    }
    if let Some((_, list)) = &mut stages.loops {
        let (checked, n) = colmap.prepare("matches_importer", list).await?;
        *list = checked;
        notes.extend(n);
    }
    if let Some(r) = &mut stages.retrieve {
        let (checked, n) = colmap.prepare("matches_importer", &r.import).await?;
        r.import = checked;
        notes.extend(n);
        r.cli_mapper = stages.mapper.clone();
    }
    if let Some(c) = &mut stages.chunking {
        let (checked, n) = colmap.prepare("bundle_adjuster", &c.ba_options).await?;
        c.ba_options = checked;
        notes.extend(n);
        // Each window's mapper reads its frames from a list.
        colmap.prepare("mapper", &[("image_list_path".into(), String::new())]).await?;
    }
    for n in &notes {
        tracing::info!("{n}");
    }
    report.option_notes = notes;
    Ok(Prepared { paths, stages, program: colmap.program, pycolmap: None, fixed_camera, ground_truth })
}

/// The run itself; `reconstruct` wraps it with the report.
pub(super) async fn run(
    opts: &ReconstructOptions,
    ws: &Path,
    report: &mut ReconstructReport,
    start: Instant,
    lock: &mut Option<WorkspaceLock>,
) -> Result<(), ReconstructError> {
    let prep = match prepare(opts, ws, report).await {
        Ok(p) => p,
        Err(e) => {
            // An existing workspace still gets a report saying why, unless another run has it.
            if ws.is_dir() && !opts.caller_holds_lock {
                *lock = lock_workspace(ws, "reconstruct").ok();
            }
            return Err(e);
        }
    };
    let paths = &prep.paths;
    if let ChunkStep::Window(i) = opts.chunk_step {
        return window_step(opts, prep, i, report, start).await;
    }
    if !opts.caller_holds_lock {
        *lock = Some(lock_workspace(ws, "reconstruct").map_err(ReconstructError::Locked)?);
    }

    // Everything is valid: set up the workspace.
    std::fs::create_dir_all(&paths.logs).map_err(ws_err(&paths.logs))?;
    if paths.staging.exists() {
        std::fs::remove_dir_all(&paths.staging).map_err(ws_err(&paths.staging))?;
    }
    std::fs::create_dir_all(&paths.staging).map_err(ws_err(&paths.staging))?;
    // Room for report.json should a stage fill the disk.
    crate::pipeline::space::reserve(ws).map_err(ws_err(&ws.join(crate::pipeline::space::RESERVE)))?;

    // Cancellation: Ctrl-C / SIGTERM / SIGHUP and the timeout feed one channel.
    let (mut source, mut cancel) = CancelSource::new();
    if opts.handle_signals {
        source.on_signals();
    }
    if let Some(t) = opts.timeout {
        source.with_timeout(t.saturating_sub(start.elapsed()));
    }

    let mut manifest = Manifest::load(ws);
    manifest.version = 1;
    let frame_map = frames_stage(opts, paths, &mut cancel, report, &mut manifest).await?;
    report.num_frames = frame_map.frames.len();
    check_frame_size(paths, &frame_map, prep.fixed_camera.as_ref())?;
    let list: String = frame_map.frames.iter().map(|f| format!("{}\n", f.file)).collect();
    crate::io_util::write_bytes_atomic(&paths.image_list, list.as_bytes()).map_err(ws_err(&paths.image_list))?;
    let mut input_fp = Fingerprint::new("input");
    frames::fingerprint_images(&frame_map, &mut input_fp).map_err(ReconstructError::Input)?;

    let plan = planned_stages(&prep, &input_fp.finish(), frame_map.frames.len() as u64)?;
    if !opts.no_space_check && matches!(opts.chunk_step, ChunkStep::All | ChunkStep::Prepare) {
        report.space = super::space_check::check(&prep.stages, &plan, &manifest, ws, frame_map.frames.len())
            .inspect_err(|_| report.failed_stage = Some("space_check".into()))?;
    }
    colmap_stages(opts, &plan, paths, &frame_map, &mut cancel, report, &mut manifest).await?;
    drop(source);
    if opts.chunk_step == ChunkStep::Prepare {
        let _ = std::fs::remove_dir_all(&paths.staging);
        report.database = stats::database_stats(&paths.db).ok();
        return Ok(());
    }
    let _ = std::fs::remove_dir_all(&paths.staging);
    results(paths, &frame_map, prep.ground_truth.as_ref(), report)
}

/// Stage 0: the frames (ffmpeg for a video; a map of the folder for images).
async fn frames_stage(
    opts: &ReconstructOptions,
    paths: &Paths,
    cancel: &mut Cancel,
    report: &mut ReconstructReport,
    manifest: &mut Manifest,
) -> Result<FrameMap, ReconstructError> {
    let stride = opts.stride.unwrap_or(1);
    let frames_json = paths.ws.join(FRAMES_JSON);
    let Some(video) = &opts.video else {
        let map = frames::map_image_folder(&paths.image_dir, stride).map_err(ReconstructError::Input)?;
        map.write(&frames_json).map_err(|e| ReconstructError::Input(e.to_string()))?;
        return Ok(map);
    };
    let video = abs(video);
    let md =
        std::fs::metadata(&video).map_err(|e| ReconstructError::Input(format!("video {}: {e}", video.display())))?;
    let stride = match opts.fps {
        Some(f) => {
            let info =
                crate::pipeline::frames::probe(&video).await.map_err(|e| ReconstructError::Input(e.to_string()))?;
            ((info.fps / f).round() as usize).max(1)
        }
        None => stride,
    };
    let mut fp = Fingerprint::new("frames");
    fp.field(&video.display().to_string())
        .field(&md.len().to_string())
        .field(&frames::mtime_ns(&md).to_string())
        .field(&stride.to_string());
    let fingerprint = fp.finish();
    let done = manifest.is_done("frames", &fingerprint) && paths.image_dir.is_dir();
    if let Some(map) = done.then(|| FrameMap::read(&frames_json).ok()).flatten() {
        push_reused(report, manifest, "frames", "ffmpeg", &paths.logs, &fingerprint);
        return Ok(map);
    }
    invalidate_from(manifest, &paths.ws, 0)?;
    let mut eo = crate::pipeline::frames::ExtractOptions::new(&video, &paths.image_dir);
    eo.frames_json = Some(frames_json.clone());
    eo.stride = stride as u64;
    let command_line =
        format!("ffmpeg: every {stride}. decoded frame of {} into {}", video.display(), paths.image_dir.display());
    tracing::info!("frames: {command_line}");
    report.failed_stage = Some("frames".into());
    let t0 = Instant::now();
    let res = tokio::select! {
        r = crate::pipeline::frames::extract(&eo) => r,
        reason = process::wait_cancelled(cancel) => {
            return Err(RunnerError::Cancelled { stage: "frames".into(), reason }.into());
        }
    };
    let map = res.map_err(|e| ReconstructError::Stage { stage: "frames".into(), message: e.to_string() })?;
    let wall_s = t0.elapsed().as_secs_f64();
    let log = paths.logs.join("frames.log");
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
    record_finished(rec, &paths.ws, report, manifest)?;
    Ok(map)
}

/// With a fixed camera, the frames COLMAP reads must have the size the camera was chosen for
/// (a video's size was probed; the extracted frames are the truth).
fn check_frame_size(paths: &Paths, map: &FrameMap, cam: Option<&FixedCamera>) -> Result<(), ReconstructError> {
    let (Some(cam), Some(first)) = (cam, map.frames.first()) else { return Ok(()) };
    let path = paths.image_dir.join(&first.file);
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
    Ok(())
}

/// The COLMAP stages: a stage is reused while it and all before it are finished with the same
/// fingerprint and its output exists; from the first that is not, every stage runs.
async fn colmap_stages(
    opts: &ReconstructOptions,
    plan: &[Planned],
    paths: &Paths,
    frame_map: &FrameMap,
    cancel: &mut Cancel,
    report: &mut ReconstructReport,
    manifest: &mut Manifest,
) -> Result<(), ReconstructError> {
    let multi = (opts.progress && std::io::stderr().is_terminal()).then(indicatif::MultiProgress::new);
    let env = vec![("GLOG_log_dir".to_string(), paths.logs.display().to_string())];
    let mut rerun = false;
    let mut loops_found: Option<crate::loops::LoopCandidates> = None;
    for p in plan {
        let output_ok = match p.name {
            "mapper" => paths.sparse.is_dir(),
            "loop_pairs" => paths.db.is_file() && paths.loop_report.is_file(),
            _ => paths.db.is_file(),
        };
        if !rerun && manifest.is_done(p.name, &p.fingerprint) && output_ok {
            steps::reuse(p, paths, report, manifest);
            continue;
        }
        if let Some(c) = &p.chunked
            && steps::chunk_step(opts, p, c, paths, frame_map, cancel, report).await?
        {
            return Ok(());
        }
        if opts.chunk_step == ChunkStep::Merge && p.name != "mapper" {
            // The merge step runs nothing before the mapper.
            return Err(not_prepared(p.name, &paths.ws));
        }
        rerun = true;
        // From here on a failure is this stage's (copying its database in, too).
        report.failed_stage = Some(p.name.to_string());
        // Seconds of a native step before the COLMAP command (exact matching).
        let mut native_s = 0.0;
        invalidate_from(manifest, &paths.ws, stage_index(p.name))?;
        let stage_err = |message| ReconstructError::Stage { stage: p.name.into(), message };
        match p.name {
            "feature_extractor" => {
                let _ = std::fs::remove_file(&paths.stage_db);
            }
            "matcher" => {
                std::fs::copy(&paths.db, &paths.stage_db).map_err(ws_err(&paths.stage_db))?;
                clear_matches(&paths.stage_db).map_err(stage_err)?;
                if let Some(plan) = &p.exact {
                    let source = PairSource::Rule(plan.rule.clone());
                    let r = exact_matches(p, paths, opts, cancel, source, plan.options.clone()).await?;
                    native_s = r.seconds;
                    crate::io_util::write_json_atomic(&paths.stage_exact_report, &r)
                        .map_err(ws_err(&paths.stage_exact_report))?;
                    report.exact_matching = Some(r);
                }
            }
            "loop_pairs" => {
                // Matches are added to the sequential ones in a copy of the database.
                std::fs::copy(&paths.db, &paths.stage_db).map_err(ws_err(&paths.stage_db))?;
                let found = find_loops(p, paths, cancel).await?;
                if let Some(plan) = &p.exact
                    && !found.candidates.is_empty()
                {
                    let names = found.candidates.iter().map(|c| (c.image1.clone(), c.image2.clone())).collect();
                    let r =
                        exact_matches(p, paths, opts, cancel, PairSource::Named(names), plan.options.clone()).await?;
                    native_s = r.seconds;
                }
                loops_found = Some(found);
            }
            _ => {
                let _ = std::fs::remove_dir_all(&paths.stage_sparse);
                std::fs::create_dir_all(&paths.stage_sparse).map_err(ws_err(&paths.stage_sparse))?;
            }
        }
        let log = paths.logs.join(format!("{}.log", p.name));
        let command_line = process::shell_join(&p.cmd.argv(&p.program));
        tracing::info!("{}: running {}", p.name, command_line);
        let bar = runner::stage_bar(multi.as_ref(), p.name);
        report.failed_stage = Some(p.name.to_string());
        let nothing_to_import = loops_found.as_ref().is_some_and(|f| f.candidates.is_empty());
        let run = if let Some(c) = &p.chunked {
            let stage = chunked_stage(opts, p, c, paths, frame_map)?;
            let mut cr = ChunkedReport::default();
            let bar = runner::stage_bar(multi.as_ref(), "chunks");
            let r = crate::pipeline::chunked::stage::run_chunked(
                &stage,
                &paths.stage_sparse,
                &paths.staging,
                cancel,
                &bar,
                &mut cr,
            )
            .await;
            bar.finish_and_clear();
            let wall_s = cr.wall_s;
            report.chunked = Some(cr);
            r?;
            let text = format!("# {command_line}\n# chunked: see report.json's `chunked` and WS/chunks/*/mapper.log\n");
            crate::io_util::write_bytes_atomic(&log, text.as_bytes()).map_err(ws_err(&log))?;
            Ok(runner::StageRun { pid: 0, exit_code: Some(0), wall_s })
        } else if nothing_to_import {
            // No candidate: COLMAP has nothing to match; the database is committed as it is.
            let text = format!("# {command_line}\n# not run: no loop candidates\n");
            crate::io_util::write_bytes_atomic(&log, text.as_bytes()).map_err(ws_err(&log))?;
            Ok(runner::StageRun { pid: 0, exit_code: None, wall_s: 0.0 })
        } else {
            runner::run_stage(&p.program, &p.cmd, &env, &paths.ws, &log, &bar, cancel).await
        };
        bar.finish_and_clear();
        let mut run = run?;
        report.children_wall_s += run.wall_s;
        if p.retrieve.is_some() {
            run.wall_s += steps::retrieve(p, opts, paths, frame_map, &env, cancel, report).await?;
        }
        run.wall_s += native_s;
        if let Some(found) = loops_found.take() {
            run.wall_s += steps::record_loops(p, paths, &found, report)?;
        }
        steps::after_run(p, paths, &log, report)?;
        commit(p.name, paths).map_err(stage_err)?;
        let rec = Finished {
            name: p.name,
            command: p.cmd.command.clone(),
            command_line,
            fingerprint: p.fingerprint.clone(),
            wall_s: run.wall_s,
            exit_code: run.exit_code,
            log,
        };
        record_finished(rec, &paths.ws, report, manifest)?;
    }
    Ok(())
}

/// A stage before the mapper is not finished: a step of a cluster run does not run it.
fn not_prepared(stage: &str, ws: &Path) -> ReconstructError {
    ReconstructError::Input(format!(
        "stage {stage} of {} is not finished with these inputs and options: run `reconstruct … --chunk-prepare` with the same options first",
        ws.display()
    ))
}

/// The chunked mapper stage of this plan.
pub(super) fn chunked_stage(
    opts: &ReconstructOptions,
    p: &Planned,
    c: &plan::ChunkedPlan,
    paths: &Paths,
    frame_map: &FrameMap,
) -> Result<ChunkedStage, ReconstructError> {
    let threads = opts.threads.unwrap_or_else(crate::process::cores);
    let mut stage = ChunkedStage {
        program: p.program.clone(),
        mapper_options: c.cli_mapper.clone().unwrap_or_else(|| p.cmd.options.clone()),
        ba_options: c.ba_options.clone(),
        names: frame_map.frames.iter().map(|f| f.file.clone()).collect(),
        mapper_fingerprint: c.windows_fingerprint.clone(),
        chunk: c.options.clone(),
        threads,
        ws: paths.ws.clone(),
        env: vec![("GLOG_log_dir".to_string(), paths.logs.display().to_string())],
        camera: None,
        engine: c.engine.clone(),
        keyframes: Vec::new(),
    };
    stage.load_keyframes()?;
    Ok(stage)
}

/// The stages of the engine in use, fingerprinted from `input_fp` (pycolmap's write its driver
/// to `logs/`).
fn planned_stages(prep: &Prepared, input_fp: &str, num_frames: u64) -> Result<Vec<Planned>, ReconstructError> {
    let paths = &prep.paths;
    Ok(match &prep.pycolmap {
        Some(py) => super::pycolmap_plan::stages(py, prep.stages.clone(), input_fp, num_frames, &paths.logs)
            .map_err(ws_err(&paths.logs))?,
        None => plan::colmap_stages(&prep.program, prep.stages.clone(), input_fp, num_frames),
    })
}

/// `--only-chunk I`: maps one window of a prepared workspace, under the window's own lock (so
/// that array tasks map different windows of one workspace at once). Reads the database and
/// the manifest, writes only into `WS/chunks/NNN/`.
async fn window_step(
    opts: &ReconstructOptions,
    prep: Prepared,
    index: usize,
    report: &mut ReconstructReport,
    start: Instant,
) -> Result<(), ReconstructError> {
    let paths = &prep.paths;
    let manifest = Manifest::load(&paths.ws);
    let frame_map = match &opts.video {
        Some(_) if manifest.stages.contains_key("frames") => FrameMap::read(&paths.ws.join(FRAMES_JSON))
            .map_err(|e| ReconstructError::Input(format!("--only-chunk: {e}")))?,
        Some(_) => return Err(not_prepared("frames", &paths.ws)),
        None => {
            frames::map_image_folder(&paths.image_dir, opts.stride.unwrap_or(1)).map_err(ReconstructError::Input)?
        }
    };
    report.num_frames = frame_map.frames.len();
    let mut input_fp = Fingerprint::new("input");
    frames::fingerprint_images(&frame_map, &mut input_fp).map_err(ReconstructError::Input)?;
    let plan = planned_stages(&prep, &input_fp.finish(), frame_map.frames.len() as u64)?;
    for p in plan.iter().filter(|p| p.name != "mapper") {
        if !manifest.is_done(p.name, &p.fingerprint) || !paths.db.is_file() {
            return Err(not_prepared(p.name, &paths.ws));
        }
    }
    let (Some(p), Some(c)) = (plan.iter().find(|p| p.name == "mapper"), plan.iter().find_map(|p| p.chunked.as_ref()))
    else {
        return Err(ReconstructError::Input("--only-chunk needs chunked mapping".into()));
    };
    let mut stage = chunked_stage(opts, p, c, paths, &frame_map)?;
    let windows = stage.windows();
    let Some(w) = windows.get(index).cloned() else {
        return Err(ReconstructError::Input(format!(
            "--only-chunk {index}: this clip of {} frames has {} windows (0..{})",
            frame_map.frames.len(),
            windows.len(),
            windows.len().saturating_sub(1)
        )));
    };
    let dir = stage.window_dir(&w);
    let _lock = lock_workspace(&dir, "reconstruct --only-chunk").map_err(ReconstructError::Locked)?;
    let (mut source, cancel) = CancelSource::new();
    if opts.handle_signals {
        source.on_signals();
    }
    if let Some(t) = opts.timeout {
        source.with_timeout(t.saturating_sub(start.elapsed()));
    }
    // Window 0 maps with every thread and then gives its camera to the others; they need it.
    let r = if index == 0 && stage.shares_camera() {
        crate::pipeline::chunked::stage::ensure_camera(&mut stage, &cancel, false).await?.expect("a shared camera")
    } else {
        stage.load_camera();
        stage.apply_camera()?;
        let threads = stage.threads_for(stage.chunk.parallel);
        crate::pipeline::chunked::stage::map_window(&stage, w, threads, cancel).await?
    };
    report.children_wall_s += if r.reused { 0.0 } else { r.wall_s };
    report.chunk_windows = windows.len();
    report.chunked = Some(ChunkedReport {
        options: c.options.clone(),
        camera: stage.camera.clone(),
        windows: vec![r],
        ..Default::default()
    });
    report.status = "ok".into();
    let path = dir.join(super::REPORT);
    crate::io_util::write_json_atomic(&path, &*report).map_err(ws_err(&path))?;
    Ok(())
}

/// The loop-closure candidates of the staged database, written as the pair list that
/// `matches_importer` reads (the finder runs on a blocking thread; a cancel stops the wait).
async fn find_loops(
    p: &Planned,
    paths: &Paths,
    cancel: &mut Cancel,
) -> Result<crate::loops::LoopCandidates, ReconstructError> {
    let stage_err = |message: String| ReconstructError::Stage { stage: p.name.into(), message };
    let lo = p.loops.clone().ok_or_else(|| stage_err("no loop options in the plan".into()))?;
    let db = paths.stage_db.clone();
    let task = tokio::task::spawn_blocking(move || crate::loops::find_loop_pairs(&db, &lo));
    let found = tokio::select! {
        r = task => r.map_err(|e| stage_err(format!("loop finder: {e}")))?.map_err(|e| stage_err(e.to_string()))?,
        reason = process::wait_cancelled(cancel) => {
            return Err(RunnerError::Cancelled { stage: p.name.into(), reason }.into());
        }
    };
    crate::loops::write_pair_list(&paths.stage_loop_pairs, &found.candidates).map_err(|e| stage_err(e.to_string()))?;
    tracing::info!(
        "loop_pairs: {} candidates from {} images ({} words, {:.1} s)",
        found.candidates.len(),
        found.images,
        found.words,
        found.seconds_read + found.seconds_vocabulary + found.seconds_score
    );
    Ok(found)
}

/// Exact matches of the staged database's pairs, written as the raw list `matches_importer`
/// reads (on a blocking thread; a cancel stops it between batches).
async fn exact_matches(
    p: &Planned,
    paths: &Paths,
    opts: &ReconstructOptions,
    cancel: &mut Cancel,
    source: PairSource,
    options: crate::matching::ExactOptions,
) -> Result<crate::matching::ExactReport, ReconstructError> {
    let stage_err = |message: String| ReconstructError::Stage { stage: p.name.into(), message };
    let threads = opts.threads.unwrap_or_else(crate::process::cores);
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let (db, out, flag) = (paths.stage_db.clone(), paths.stage_exact_matches.clone(), stop.clone());
    let task = tokio::task::spawn_blocking(move || {
        crate::matching::write_raw_matches(&db, &source, &options, &out, threads, &flag)
    });
    let r = tokio::select! {
        r = task => r.map_err(|e| stage_err(format!("exact matching: {e}")))?.map_err(|e| stage_err(e.to_string()))?,
        reason = process::wait_cancelled(cancel) => {
            stop.store(true, std::sync::atomic::Ordering::Relaxed);
            return Err(RunnerError::Cancelled { stage: p.name.into(), reason }.into());
        }
    };
    tracing::info!(
        "{}: exact matching: {} pairs of {} images, {} matches, {:.1} s; verifying with matches_importer",
        p.name,
        r.pairs,
        r.images,
        r.matches,
        r.seconds
    );
    Ok(r)
}

/// Moves a finished stage's output from staging into the workspace.
fn commit(stage: &str, paths: &Paths) -> Result<(), String> {
    // The raw list is only the importer's input, and can be large.
    let _ = std::fs::remove_file(&paths.stage_exact_matches);
    if stage == "loop_pairs" {
        for (from, to) in [(&paths.stage_loop_pairs, &paths.loop_pairs), (&paths.stage_loop_report, &paths.loop_report)]
        {
            std::fs::rename(from, to).map_err(|e| format!("moving {} into place: {e}", to.display()))?;
        }
    }
    if stage == "matcher" {
        // Exact matching's figures go with the database they describe; without exact matching
        // an older run's file would describe another database.
        steps::commit_record(&paths.stage_exact_report, &paths.exact_report)?;
    }
    if stage != "mapper" {
        // The file alone must hold the stage's work (see `checkpoint`), and no older log of
        // the committed database may be replayed into it.
        crate::colmap::database::checkpoint(&paths.stage_db).map_err(|e| e.to_string())?;
        for ext in ["-wal", "-shm"] {
            let _ = std::fs::remove_file(format!("{}{ext}", paths.db.display()));
        }
        return std::fs::rename(&paths.stage_db, &paths.db)
            .map_err(|e| format!("moving the database into {}: {e}", paths.db.display()));
    }
    if !has_model(&paths.stage_sparse) {
        return Err("the mapper exited normally but wrote no model".into());
    }
    crate::io_util::commit_dir(&paths.stage_sparse, &paths.sparse)
        .map_err(|e| format!("moving the model into {}: {e}", paths.sparse.display()))?;
    steps::commit_retrieval(paths)
}

fn clear_matches(db: &Path) -> Result<(), String> {
    let c = rusqlite::Connection::open(db).map_err(|e| format!("{}: {e}", db.display()))?;
    c.execute_batch("DELETE FROM matches; DELETE FROM two_view_geometries;")
        .map_err(|e| format!("{}: clearing old matches: {e}", db.display()))
}

/// Database and model statistics, and the ground-truth comparison, into the report.
fn results(
    paths: &Paths,
    frame_map: &FrameMap,
    gt: Option<&ground_truth::GroundTruth>,
    report: &mut ReconstructReport,
) -> Result<(), ReconstructError> {
    report.database = match stats::database_stats(&paths.db) {
        Ok(s) => Some(s),
        Err(e) => {
            tracing::warn!("database statistics: {e}");
            None
        }
    };
    report.model = Some(
        stats::model_stats(&paths.sparse, frame_map.frames.len())
            .map_err(|message| ReconstructError::Stage { stage: "mapper".into(), message })?,
    );
    if let Some(gt) = gt {
        let g = ground_truth::compare_to_ground_truth(&paths.sparse, frame_map, gt)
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
