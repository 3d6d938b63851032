//! Running chunked mapping inside `reconstruct`: the windows' mappers (each resumable on its
//! own, J at a time), the native merge, and one bundle adjustment per merged model, whose
//! results land in the mapper stage's staging folder like a single mapper's. COLMAP 3.8's CLI
//! or pycolmap's driver runs the mappers, registrations and adjustments ([`Backend`]).
//!
//! Workspace: `WS/chunks/windows.json` (the cut), `WS/chunks/camera.json` (the shared camera,
//! [`super::camera`]: window 0 maps first and the others keep its camera), and per window `WS/chunks/NNN/` with
//! `image_list.txt`, `mapper.log`, `sparse/k/` and `done.json` (fingerprint and figures,
//! written last: a window counts as done only with it). A window's own `done.json` rather than
//! the workspace manifest records it, so that Slurm array tasks mapping different windows of
//! one workspace at the same time never write the same file.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};

pub use super::adjust::BundleAdjustmentReport;
use super::adjust::{AdjustJob, mean_reproj_error, mean_reproj_error_of};
use super::camera::{self, SharedCamera};
use super::leftovers::{self, LeftoverReport};
use super::merge::{self, MergeOptions, MergeReport, Piece};
use super::remap::{RemapKind, Suspicion};
use super::scale::ScaleSplit;
use super::windows::{ChunkOptions, Window};
use crate::colmap::database::pair_id;
use crate::colmap::model::{self, Reconstruction};
use crate::colmap::profile::{get_option, set_option};
use crate::colmap::runner::{self, ProgressKind, StageCommand};
use crate::engine::{Backend, Op};
use crate::pipeline::reconstruct::manifest::Fingerprint;
use crate::pipeline::reconstruct::{ReconstructError, ws_err};
use crate::process::Cancel;

pub const CHUNKS: &str = "chunks";
pub const WINDOWS_JSON: &str = "windows.json";
const DONE: &str = "done.json";

/// One mapped window, as `done.json` and the report hold it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WindowReport {
    pub index: usize,
    pub start: usize,
    pub end: usize,
    pub frames: usize,
    pub registered: usize,
    pub submodels: usize,
    pub wall_s: f64,
    pub reused: bool,
    /// Mapped again refining its own intrinsics (with window 0's camera it registered under
    /// half its frames, or split), and that run kept.
    #[serde(default)]
    pub retried_own_camera: bool,
    /// Its first run held frames far off their neighbours, so it was mapped again without them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub remapped_without_jumps: Option<JumpRemap>,
    /// Every frame of the window's stretch mapped, not its keyframes (`super::remap`).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub every_frame: bool,
    /// Its keyframes each moved one frame on mapped, not its keyframes (`super::remap`).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub other_keyframes: bool,
    /// Of such a run: the window's own keyframes then registered into its sub-models by PnP
    /// (`colmap image_registrator`), so that it shares frames with its neighbours (counted in
    /// no other field: `registered` is the mapper's).
    #[serde(default, skip_serializing_if = "crate::pipeline::reconstruct::report::is_zero")]
    pub keyframes_registered_by_pnp: usize,
    pub fingerprint: String,
    pub log: PathBuf,
}

/// A window mapped again without the frames its first run placed far off their neighbours.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JumpRemap {
    /// The frames left out (names).
    pub frames: Vec<String>,
    /// Frames the first run registered, and the second.
    pub registered_first: usize,
    pub registered_second: usize,
    /// Whether the second run was kept: it has no such frame and registers at least the first
    /// run's frames less the ones left out.
    pub kept: bool,
}

/// `report.json`'s `chunked` part.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ChunkedReport {
    pub options: ChunkOptions,
    /// The camera windows 1.. mapped with, when they shared window 0's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<SharedCamera>,
    pub windows: Vec<WindowReport>,
    pub windows_wall_s: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub merge: Option<MergeReport>,
    /// Frames a window's sub-model placed far off their neighbours, removed before the merge
    /// ([`super::continuity`]).
    #[serde(default)]
    pub continuity_dropped: Vec<ContinuityDrop>,
    /// Sub-models cut at a scale break into pieces of their own ([`super::scale`]).
    #[serde(default)]
    pub scale_splits: Vec<ScaleSplit>,
    /// Keyframe windows that looked bent, mapped again over their keyframes each moved one frame
    /// on (`super::remap`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub other_keyframes: Vec<super::remap::WindowRemap>,
    /// Keyframe windows that still looked bent after that, mapped again over every frame.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub every_frame: Vec<super::remap::WindowRemap>,
    /// Leftover frames registered into each merged model ([`super::leftovers`]).
    #[serde(default)]
    pub leftovers: Vec<LeftoverReport>,
    pub final_ba: Vec<BundleAdjustmentReport>,
    /// The final adjustments' wall time together (they run `--parallel-chunks` at a time).
    pub final_ba_wall_s: f64,
    /// Windows, merge and adjustment: the chunked counterpart of the mapper's wall time.
    pub wall_s: f64,
}

/// Frames removed from one window's sub-model by the continuity check.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ContinuityDrop {
    pub window: usize,
    pub sub_model: String,
    pub frames: Vec<String>,
}

// Whatever the backend, a window maps over its own copy of its frames' rows of the clip's
// database ([`crate::colmap::database::write_subset`], [`WINDOW_DB`]): mappers open their
// database for writing, so windows starting together on one file waited on its lock (COLMAP
// 3.8 printed `SQLite error: database is locked`), COLMAP 4 switches a database it opens to WAL
// mode, which needs shared memory and so breaks for array tasks of several nodes on a network
// filesystem, and the clip's database stays as it was.

/// A window's own database, removed once the window is mapped.
pub const WINDOW_DB: &str = "window.db";

/// Everything the chunked stage needs from the plan.
#[derive(Clone, Debug)]
pub struct ChunkedStage {
    pub program: PathBuf,
    /// The single mapper's validated options (`database_path`, `image_path`, `output_path`, …),
    /// in COLMAP's CLI names whatever the engine.
    pub mapper_options: Vec<(String, String)>,
    /// `bundle_adjuster`'s validated options, without paths.
    pub ba_options: Vec<(String, String)>,
    /// Frame file names in the clip's order.
    pub names: Vec<String>,
    /// The plain mapper's fingerprint: windows chain from it (not from the merge settings, so
    /// that changing them re-merges without remapping).
    pub mapper_fingerprint: String,
    pub chunk: ChunkOptions,
    /// Threads for all windows together.
    pub threads: usize,
    pub ws: PathBuf,
    pub env: Vec<(String, String)>,
    /// Window 0's camera once it is mapped (see [`ChunkedStage::shares_camera`]).
    pub camera: Option<SharedCamera>,
    /// What runs the windows' mappers, registrations, triangulations and adjustments.
    pub engine: Backend,
    /// The frames windows map ([`super::windows::keyframes`], from the database's two-view
    /// geometries: [`ChunkedStage::load_keyframes`]); every frame with a stride of 1.
    pub keyframes: Vec<usize>,
}

impl ChunkedStage {
    /// The command for `op` with `options` in COLMAP's CLI names, whatever the backend.
    pub(crate) fn command(
        &self,
        stage: String,
        op: Op,
        options: Vec<(String, String)>,
        progress: ProgressKind,
        total_images: u64,
    ) -> Result<StageCommand, ReconstructError> {
        self.engine
            .command(stage.clone(), op, options, progress, total_images)
            .map_err(|e| stage_err(format!("{stage}: {e}")))
    }

    /// Each frame file name's place in the clip's order.
    pub fn frame_of(&self) -> HashMap<&str, usize> {
        frame_positions(&self.names)
    }

    pub fn windows(&self) -> Vec<Window> {
        super::windows(&self.keyframes, self.names.len(), self.chunk.frames, self.chunk.overlap)
    }

    /// With a keyframe stride above 1, picks the keyframes from the clip database's verified
    /// matches (every process of a cluster run reads the same database, so all agree).
    pub fn load_keyframes(&mut self) -> Result<(), ReconstructError> {
        if self.chunk.stride <= 1 {
            self.keyframes = (0..self.names.len()).collect();
            return Ok(());
        }
        let db = crate::colmap::database::Database::open(&self.db()).map_err(|e| stage_err(e.to_string()))?;
        let ids = db.image_ids_by_name().map_err(|e| stage_err(e.to_string()))?;
        let mut inliers: HashMap<u64, usize> = HashMap::new();
        for p in db.two_view_geometry_counts().map_err(|e| stage_err(e.to_string()))? {
            // config 1 is DEGENERATE: no geometry, whatever its rows.
            if p.config >= 2 {
                inliers.insert(pair_id(p.image_id1, p.image_id2), p.rows);
            }
        }
        let id: Vec<Option<u32>> = self.names.iter().map(|n| ids.get(n).copied()).collect();
        let between = |a: usize, b: usize| match (id[a], id[b]) {
            (Some(x), Some(y)) => inliers.get(&pair_id(x, y)).copied().unwrap_or(0),
            _ => 0,
        };
        self.keyframes = super::windows::keyframes(
            self.names.len(),
            self.chunk.stride,
            super::windows::MIN_KEYFRAME_INLIERS,
            between,
        );
        tracing::info!(
            "chunks: {} keyframes of {} frames (stride {}; frames sharing under {} inliers with the one {} ahead stay keyframes)",
            self.keyframes.len(),
            self.names.len(),
            self.chunk.stride,
            super::windows::MIN_KEYFRAME_INLIERS,
            self.chunk.stride
        );
        Ok(())
    }

    /// The file names of the frames window `w` maps, in clip order.
    pub fn window_names(&self, w: &Window) -> Vec<String> {
        w.frames.iter().map(|&f| self.names[f].clone()).collect()
    }

    pub fn chunks_dir(&self) -> PathBuf {
        self.ws.join(CHUNKS)
    }

    pub fn window_dir(&self, w: &Window) -> PathBuf {
        self.window_dir_of(w.index, w.every_frame, w.other_keyframes)
    }

    /// `WS/chunks/NNN`, or `WS/chunks/NNN-every-frame` for a keyframe window mapped again over
    /// every frame, `WS/chunks/NNN-other-keyframes` over its keyframes moved one frame on.
    fn window_dir_of(&self, index: usize, every_frame: bool, other_keyframes: bool) -> PathBuf {
        self.chunks_dir().join(match (every_frame, other_keyframes) {
            (true, _) => format!("{index:03}-every-frame"),
            (false, true) => format!("{index:03}-other-keyframes"),
            (false, false) => format!("{index:03}"),
        })
    }

    /// The window a record is a run of: `all`'s window `r.index`, or its every-frame or
    /// other-keyframes run.
    pub fn run_of(&self, all: &[Window], r: &WindowReport) -> Option<Window> {
        let w = all.get(r.index)?;
        Some(match (r.every_frame, r.other_keyframes) {
            (true, _) => w.every_frame(),
            (false, true) => w.other_keyframes(),
            (false, false) => w.clone(),
        })
    }

    /// Whether windows 1.. map with window 0's camera: asked for, and the mapper would refine
    /// intrinsics (with a fixed camera they are shared already).
    pub fn shares_camera(&self) -> bool {
        self.chunk.shared_camera && camera::refines_intrinsics(&self.mapper_options)
    }

    /// Whether window `w` keeps the shared camera.
    fn keeps_camera(&self, w: &Window) -> bool {
        w.index > 0 && self.shares_camera()
    }

    /// `None` for a window that keeps a shared camera not known yet.
    pub fn window_fingerprint(&self, w: &Window) -> Option<String> {
        let mut f = Fingerprint::new("chunk");
        f.field(&self.mapper_fingerprint).field(&w.start.to_string()).field(&w.end.to_string());
        for n in self.window_names(w) {
            f.field(&n);
        }
        if self.keeps_camera(w) {
            f.field(&self.camera.as_ref()?.fingerprint_field());
        }
        if w.every_frame {
            f.field(&format!("every-frame global adjustments of at most {}", super::remap::EVERY_FRAME_BA_ITERATIONS));
        }
        if w.other_keyframes {
            f.field("other keyframes");
        }
        Some(f.finish())
    }

    /// The window's record when it finished with today's fingerprint and its model is there.
    pub fn done(&self, w: &Window) -> Option<WindowReport> {
        let fingerprint = self.window_fingerprint(w)?;
        let dir = self.window_dir(w);
        let r: WindowReport = serde_json::from_slice(&std::fs::read(dir.join(DONE)).ok()?).ok()?;
        (r.fingerprint == fingerprint && dir.join("sparse").is_dir()).then_some(WindowReport { reused: true, ..r })
    }

    /// Writes `WS/chunks/windows.json` (what `--chunk-prepare` leaves for a cluster's array).
    pub fn write_windows(&self) -> Result<Vec<Window>, ReconstructError> {
        let w = self.windows();
        let path = self.chunks_dir().join(WINDOWS_JSON);
        std::fs::create_dir_all(self.chunks_dir()).map_err(ws_err(&self.chunks_dir()))?;
        crate::io_util::write_json_atomic(&path, &w).map_err(ws_err(&path))?;
        Ok(w)
    }

    /// Threads each of `jobs` windows mapped together gets: the threads split over the parallel
    /// slots, or over fewer where fewer windows are left to map (a remap of one or two).
    pub fn threads_for(&self, jobs: usize) -> usize {
        let slots = self.chunk.parallel.max(1).min(jobs.max(1));
        (self.threads / slots).max(1)
    }

    pub(crate) fn db(&self) -> PathBuf {
        get_option(&self.mapper_options, "database_path")
            .map(PathBuf::from)
            .unwrap_or_else(|| self.ws.join("database.db"))
    }

    /// Reads `camera.json` when it comes from window 0 as mapped now. A window 0 that
    /// registered nothing (a clip starting on a bare wall) has no camera to give: then every
    /// window refines its own, as with `--chunk-own-cameras`.
    pub fn load_camera(&mut self) {
        if !self.shares_camera() {
            return;
        }
        let w0 = self.windows().remove(0);
        self.camera = match self.done(&w0) {
            Some(r0) if r0.registered == 0 => {
                tracing::warn!("chunks: window 0 registered no frame; every window refines its own camera");
                self.chunk.shared_camera = false;
                None
            }
            Some(r0) => SharedCamera::load(&self.chunks_dir()).filter(|c| c.window_fingerprint == r0.fingerprint),
            None => None,
        };
    }

    /// Puts the database's camera row back and forgets `camera.json` (before window 0 maps
    /// again).
    fn forget_camera(&mut self) -> Result<(), ReconstructError> {
        if let Some(c) = SharedCamera::load(&self.chunks_dir()) {
            c.restore(&self.db()).map_err(stage_err)?;
            let p = SharedCamera::path(&self.chunks_dir());
            std::fs::remove_file(&p).map_err(ws_err(&p))?;
        }
        self.camera = None;
        Ok(())
    }

    /// Writes the shared camera into the database (nothing when it is there, or not shared).
    pub fn apply_camera(&self) -> Result<(), ReconstructError> {
        match &self.camera {
            Some(c) => c.apply(&self.db()).map_err(stage_err),
            None => Ok(()),
        }
    }

    /// Puts the database's camera row back after the windows.
    pub fn restore_camera(&self) -> Result<(), ReconstructError> {
        match &self.camera {
            Some(c) => c.restore(&self.db()).map_err(stage_err),
            None => Ok(()),
        }
    }
}

/// When windows share a camera: maps window 0 (all threads; reused when done) and takes its
/// camera (`camera.json`); with `apply`, writes it into the database for the others (a
/// cluster's prepare step does not: the database stays as matched until a window needs it).
/// Returns window 0's record.
pub async fn ensure_camera(
    stage: &mut ChunkedStage,
    cancel: &Cancel,
    apply: bool,
) -> Result<Option<WindowReport>, ReconstructError> {
    if !stage.shares_camera() {
        return Ok(None);
    }
    let w0 = stage.windows().remove(0);
    let r0 = match stage.done(&w0) {
        Some(r) => r,
        None => {
            stage.forget_camera()?;
            map_window(stage, w0, stage.threads, cancel.clone()).await?
        }
    };
    stage.load_camera();
    if !stage.shares_camera() {
        return Ok(Some(r0));
    }
    if stage.camera.is_none() {
        let subs = read_window(stage, &r0)?;
        let c = SharedCamera::from_window(&stage.db(), 0, &r0.fingerprint, &subs).map_err(stage_err)?;
        c.save(&stage.chunks_dir()).map_err(stage_err)?;
        tracing::info!(
            "chunks: windows 1.. keep window 0's camera ({} {:?}, from {} frames)",
            c.model,
            c.params,
            c.registered
        );
        stage.camera = Some(c);
    }
    if apply {
        stage.apply_camera()?;
    }
    Ok(Some(r0))
}

/// A mapped window's sub-models.
pub(crate) fn read_window(
    stage: &ChunkedStage,
    r: &WindowReport,
) -> Result<Vec<(String, Reconstruction)>, ReconstructError> {
    if r.submodels == 0 {
        return Ok(Vec::new());
    }
    model::read_sparse(&stage.window_dir_of(r.index, r.every_frame, r.other_keyframes).join("sparse"))
        .map_err(|e| stage_err(format!("window {}: {e}", r.index)))
}

pub(crate) fn stage_err(message: String) -> ReconstructError {
    ReconstructError::Stage { stage: "mapper".into(), message }
}

/// Maps one window into `WS/chunks/NNN/` (reused when done). The database is only read.
pub async fn map_window(
    stage: &ChunkedStage,
    w: Window,
    threads: usize,
    mut cancel: Cancel,
) -> Result<WindowReport, ReconstructError> {
    if let Some(r) = stage.done(&w) {
        tracing::info!("chunks: window {} reused", w.index);
        return Ok(r);
    }
    let fingerprint = match (stage.window_fingerprint(&w), &stage.camera) {
        (Some(f), Some(c)) if stage.keeps_camera(&w) => {
            if c.db_state(&stage.db()).map_err(stage_err)? != camera::DbState::Shared {
                return Err(stage_err(format!(
                    "window {}: the database does not hold window 0's camera yet (`--chunk-prepare` or `--only-chunk 0` writes it)",
                    w.index
                )));
            }
            f
        }
        (Some(f), _) => f,
        (None, _) => {
            return Err(stage_err(format!(
                "window {} keeps window 0's camera, and window 0 is not mapped yet: map it first (`--chunk-prepare` maps it, or `--only-chunk 0`)",
                w.index
            )));
        }
    };
    let dir = stage.window_dir(&w);
    let staging = dir.join(".staging");
    let sparse = dir.join("sparse");
    if staging.exists() {
        std::fs::remove_dir_all(&staging).map_err(ws_err(&staging))?;
    }
    std::fs::create_dir_all(&staging).map_err(ws_err(&staging))?;
    let _ = std::fs::remove_file(dir.join(DONE));
    let list = dir.join("image_list.txt");
    let names = stage.window_names(&w);
    let text: String = names.iter().map(|n| format!("{n}\n")).collect();
    crate::io_util::write_bytes_atomic(&list, text.as_bytes()).map_err(ws_err(&list))?;

    // The window maps over its own copy of the database (see `WINDOW_DB`). A run over the
    // other keyframes holds the window's keyframes too, for the PnP step below (the mapper
    // maps only the listed frames).
    let window_db = dir.join(WINDOW_DB);
    let keyframes = if w.other_keyframes {
        stage.windows().get(w.index).map(|k| stage.window_names(k)).unwrap_or_default()
    } else {
        Vec::new()
    };
    let mut db_names = names.clone();
    db_names.extend(keyframes.iter().filter(|n| !names.contains(n)).cloned());
    db_names.sort();
    crate::colmap::database::write_subset(&stage.db(), &window_db, &db_names)
        .map_err(|e| stage_err(format!("window {}: its database: {e}", w.index)))?;
    let db = window_db.as_path();
    let keeps = stage.keeps_camera(&w);
    let log = dir.join("mapper.log");
    let (mut wall_s, mut subs) = run_window(stage, &w, db, &list, &staging, &log, threads, keeps, &mut cancel).await?;
    // A window that registers under half its frames, or splits into sub-models holding many
    // frames twice, with window 0's camera is mapped again refining its own, and the run whose
    // largest sub-model is larger is kept (see `retries_own_camera`).
    let mut retried_own_camera = false;
    let registered = registered_frames(&subs);
    // Registrations beyond a frame's first: COLMAP may register a frame in two sub-models.
    let twice = subs.iter().map(|(_, m)| m.images.len()).sum::<usize>() - registered;
    if keeps && retries_own_camera(w.len(), registered, twice) {
        tracing::warn!(
            "chunks: window {} registered {registered} of {} frames in {} sub-model(s) ({twice} in two) with window 0's camera; mapping it again with its own",
            w.index,
            w.len(),
            subs.len()
        );
        let retry = dir.join(".staging-own-camera");
        empty_dir(&retry)?;
        let log2 = dir.join("mapper-own-camera.log");
        let (wall2, subs2) = run_window(stage, &w, db, &list, &retry, &log2, threads, false, &mut cancel).await?;
        wall_s += wall2;
        retried_own_camera = largest(&subs2) > largest(&subs);
        keep_one(&staging, &retry, retried_own_camera)?;
        if retried_own_camera {
            subs = subs2;
        }
    }
    // A frame far off its neighbours in clip order (see `continuity`) is dropped before the
    // merge anyway, but when it is one of the mapper's initial pair the whole window grew from a
    // wrong relative pose. Seen on the 240-frame test clip: window 1 started from frames 100 and
    // 108, put 108 0.85 m (40°) off, and the rest bent by 2° (105 mm from the truth); mapped
    // again without frame 108 it started from 99 and 107 and came out at 11 mm. Mapping again
    // costs one window's time and only happens for a window with such a frame.
    let mut remapped_without_jumps = None;
    let jumps = jumping_names(stage, &subs);
    if !jumps.is_empty() {
        tracing::warn!(
            "chunks: window {} placed {} frame(s) far off their neighbours ({}); mapping it again without them",
            w.index,
            jumps.len(),
            jumps.join(", ")
        );
        let retry = dir.join(".staging-without-jumps");
        empty_dir(&retry)?;
        let list_again = dir.join("image_list_without_jumps.txt");
        let text: String = names.iter().filter(|n| !jumps.contains(n)).map(|n| format!("{n}\n")).collect();
        crate::io_util::write_bytes_atomic(&list_again, text.as_bytes()).map_err(ws_err(&list_again))?;
        let log_again = dir.join("mapper-without-jumps.log");
        let keeps_again = keeps && !retried_own_camera;
        let (wall_again, subs_again) =
            run_window(stage, &w, db, &list_again, &retry, &log_again, threads, keeps_again, &mut cancel).await?;
        wall_s += wall_again;
        let (first, second) = (registered_frames(&subs), registered_frames(&subs_again));
        let kept = keep_second_run(first, jumps.len(), second, jumping_names(stage, &subs_again).len());
        tracing::info!(
            "chunks: window {} without those frames: {second} registered (first run {first}); {}",
            w.index,
            if kept { "kept" } else { "first run kept" }
        );
        keep_one(&staging, &retry, kept)?;
        if kept {
            subs = subs_again;
        }
        remapped_without_jumps =
            Some(JumpRemap { frames: jumps, registered_first: first, registered_second: second, kept });
    }
    let registered = registered_frames(&subs);
    let mut keyframes_registered_by_pnp = 0;
    if w.other_keyframes && !keyframes.is_empty() {
        keyframes_registered_by_pnp = register_keyframes(stage, &w, db, &staging, &dir, threads, &mut cancel).await?;
    }
    // The window's model is safe in staging; a copy left behind only costs disk, so it is
    // reported and the window still counts as done.
    if let Err((p, e)) = crate::colmap::database::remove_database_files(&window_db) {
        tracing::warn!("window {}: cannot remove {}: {e}", w.index, p.display());
    }
    if sparse.exists() {
        std::fs::remove_dir_all(&sparse).map_err(ws_err(&sparse))?;
    }
    std::fs::rename(&staging, &sparse).map_err(ws_err(&sparse))?;
    let r = WindowReport {
        index: w.index,
        start: w.start,
        end: w.end,
        frames: w.len(),
        registered,
        submodels: subs.len(),
        wall_s,
        reused: false,
        retried_own_camera,
        remapped_without_jumps,
        every_frame: w.every_frame,
        other_keyframes: w.other_keyframes,
        keyframes_registered_by_pnp,
        fingerprint,
        log,
    };
    let done = dir.join(DONE);
    crate::io_util::write_json_atomic(&done, &r).map_err(ws_err(&done))?;
    tracing::info!(
        "chunks: window {} mapped in {:.1} s: {}/{} frames in {} sub-model(s)",
        w.index,
        r.wall_s,
        r.registered,
        r.frames,
        r.submodels
    );
    Ok(r)
}

/// After a run over the other keyframes: the window's own keyframes registered into each of its
/// sub-models in `staging` by PnP against the sub-model's points (`colmap image_registrator`
/// over the window's database, which holds them; no triangulation, and no pose the mapper found
/// moves), each sub-model replaced by its extended copy. Why: the other keyframes are frames
/// the neighbouring windows did not map, so without this the run would share no frame with
/// them and join nothing in the merge (seen on the 960-frame database of `cargo bench --bench chunked`, seed 12: one
/// model more). Returns the keyframes registered (a frame in two sub-models counted once); a
/// failed command leaves that sub-model as the mapper left it.
async fn register_keyframes(
    stage: &ChunkedStage,
    w: &Window,
    db: &Path,
    staging: &Path,
    dir: &Path,
    threads: usize,
    cancel: &mut Cancel,
) -> Result<usize, ReconstructError> {
    let mut options: Vec<(String, String)> =
        window_options(stage, w, threads, false).into_iter().filter(|(k, _)| k.starts_with("Mapper.")).collect();
    set_option(&mut options, "database_path", db.display().to_string());
    let mut subs: Vec<PathBuf> = std::fs::read_dir(staging)
        .map_err(ws_err(staging))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.join("images.bin").is_file())
        .collect();
    subs.sort();
    let mut added = std::collections::BTreeSet::new();
    for sub in subs {
        let name = sub.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let before = model::read_model(&sub).map_err(|e| stage_err(format!("window {}: {e}", w.index)))?;
        let out = staging.join(format!(".pnp-{name}"));
        empty_dir(&out)?;
        let mut o = options.clone();
        set_option(&mut o, "input_path", sub.display().to_string());
        set_option(&mut o, "output_path", out.display().to_string());
        let tag = format!("image_registrator-{name}");
        match super::leftovers::run(stage, &tag, Op::RegisterImages, o, dir, cancel).await? {
            Ok(()) => {
                let after = model::read_model(&out).map_err(|e| stage_err(format!("window {}: {e}", w.index)))?;
                let old: std::collections::HashSet<&str> = before.images.values().map(|im| im.name.as_str()).collect();
                added.extend(after.images.values().map(|im| im.name.clone()).filter(|n| !old.contains(n.as_str())));
                std::fs::remove_dir_all(&sub).map_err(ws_err(&sub))?;
                std::fs::rename(&out, &sub).map_err(ws_err(&sub))?;
            }
            Err(e) => {
                tracing::warn!("chunks: window {}: keyframes not registered into sub-model {name}: {e}", w.index);
                let _ = std::fs::remove_dir_all(&out);
            }
        }
    }
    tracing::info!("chunks: window {}: {} of its keyframes registered by PnP", w.index, added.len());
    Ok(added.len())
}

/// `dir` created empty (what an interrupted run left there removed).
fn empty_dir(dir: &Path) -> Result<(), ReconstructError> {
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(ws_err(dir))?;
    }
    std::fs::create_dir_all(dir).map_err(ws_err(dir))
}

/// After a window's second run into `retry`: with `second`, it replaces `staging`; otherwise it
/// is removed.
fn keep_one(staging: &Path, retry: &Path, second: bool) -> Result<(), ReconstructError> {
    if second {
        std::fs::remove_dir_all(staging).map_err(ws_err(staging))?;
        std::fs::rename(retry, staging).map_err(ws_err(staging))
    } else {
        std::fs::remove_dir_all(retry).map_err(ws_err(retry))
    }
}

/// Whether a window's second run, mapped without the `left_out` frames its first run placed far
/// off their neighbours, replaces the first: it must place no frame so, and register at least
/// what the first run keeps after the merge drops those frames.
fn keep_second_run(first: usize, left_out: usize, second: usize, second_jumps: usize) -> bool {
    second_jumps == 0 && second + left_out >= first
}

/// Names of the frames that some sub-model of `subs` places far off their neighbours.
fn jumping_names(stage: &ChunkedStage, subs: &[(String, Reconstruction)]) -> Vec<String> {
    let frame_of = stage.frame_of();
    let mut names = std::collections::BTreeSet::new();
    for (_, m) in subs {
        names.extend(
            super::continuity::jumping_frames(m, &frame_of, stage.chunk.stride)
                .iter()
                .map(|id| m.images[id].name.clone()),
        );
    }
    names.into_iter().collect()
}

/// Frames of the largest of `subs`.
fn largest(subs: &[(String, Reconstruction)]) -> usize {
    subs.iter().map(|(_, m)| m.images.len()).max().unwrap_or(0)
}

/// Frames registered in at least one of `subs` (COLMAP may register a frame in two).
fn registered_frames(subs: &[(String, Reconstruction)]) -> usize {
    subs.iter().flat_map(|(_, m)| m.images.keys()).collect::<std::collections::BTreeSet<_>>().len()
}

/// A split window is mapped again with its own camera only where its sub-models hold at least
/// this share of the window's frames twice: the same stretch reconstructed again because the
/// first model could not go on, the sign of a camera that does not fit. Measured: on a
/// 240-frame test database a window of 80 split into 24 + 76 frames with 20 in both, both bent
/// by 0.2-0.5 m, and its own intrinsics gave one model of 80 at 13 mm. The splits of keyframe
/// windows at a head turn are clean: on the 960- and 1,920-frame bench databases 23 windows
/// of 60 split, with 0-5 frames in two sub-models, and the retry that every split used to get
/// was kept for none of them (nor for a split of 68 + 20 with 8 twice on another 240-frame
/// database), while it cost 144 s of the 1,920-frame row's 460 s of mapper time.
pub const MIN_TWICE_REGISTERED_SHARE: f64 = 0.15;

/// Whether a window of `frames` frames whose first run (window 0's camera fixed) registered
/// `registered` of them, `twice` of those in a second sub-model, is mapped again refining its
/// own camera: under half registered (at 960 frames a window whose fixed-camera start found a
/// weak initial pair registered 13 of 120, and 88 with its own intrinsics), or a split holding
/// [`MIN_TWICE_REGISTERED_SHARE`] of its frames twice.
fn retries_own_camera(frames: usize, registered: usize, twice: usize) -> bool {
    2 * registered < frames || twice as f64 >= MIN_TWICE_REGISTERED_SHARE * frames as f64
}

/// One mapper over window `w`'s frames in `db` (the window's database) into `out`; with
/// `keep_camera`, the shared camera fixed. Returns (seconds, sub-models).
#[allow(clippy::too_many_arguments)]
async fn run_window(
    stage: &ChunkedStage,
    w: &Window,
    db: &Path,
    list: &Path,
    out: &Path,
    log: &Path,
    threads: usize,
    keep_camera: bool,
    cancel: &mut Cancel,
) -> Result<(f64, Vec<(String, Reconstruction)>), ReconstructError> {
    let mut options = window_options(stage, w, threads, keep_camera);
    set_option(&mut options, "output_path", out.display().to_string());
    set_option(&mut options, "image_list_path", list.display().to_string());
    set_option(&mut options, "database_path", db.display().to_string());
    let cmd =
        stage.command(format!("chunk_{:03}", w.index), Op::Map, options, ProgressKind::Registering, w.len() as u64)?;
    tracing::info!(
        "chunks: window {} (frames {}..{}) {}",
        w.index,
        w.start,
        w.end,
        crate::process::shell_join(&cmd.argv(&stage.program))
    );
    let bar = indicatif::ProgressBar::hidden();
    let run = runner::run_stage(&stage.program, &cmd, &stage.env, &stage.ws, log, &bar, cancel).await?;
    let subs = if has_model(out) {
        model::read_sparse(out).map_err(|e| stage_err(format!("window {}: {e}", w.index)))?
    } else {
        Vec::new()
    };
    Ok((run.wall_s, subs))
}

/// The mapper's options for window `w` without its paths: the stage's, `threads` threads, the
/// shared camera fixed with `keep_camera`, and for an every-frame run global adjustments of at
/// most [`super::remap::EVERY_FRAME_BA_ITERATIONS`] iterations (fewer where the profile says so).
fn window_options(stage: &ChunkedStage, w: &Window, threads: usize, keep_camera: bool) -> Vec<(String, String)> {
    let mut options = stage.mapper_options.clone();
    set_option(&mut options, "Mapper.num_threads", threads.to_string());
    if w.every_frame {
        let cap = super::remap::EVERY_FRAME_BA_ITERATIONS;
        let it = get_option(&options, "Mapper.ba_global_max_num_iterations").and_then(|v| v.parse::<usize>().ok());
        set_option(&mut options, "Mapper.ba_global_max_num_iterations", it.unwrap_or(cap).min(cap).to_string());
    }
    if keep_camera {
        for (k, v) in SharedCamera::mapper_options() {
            set_option(&mut options, k, v.to_string());
        }
    }
    options
}

/// Whether a mapper's output folder holds at least one model (`k/images.bin` or `.txt`).
pub(crate) fn has_model(sparse: &Path) -> bool {
    std::fs::read_dir(sparse)
        .map(|rd| rd.flatten().any(|e| e.path().join("images.bin").is_file() || e.path().join("images.txt").is_file()))
        .unwrap_or(false)
}

/// Maps every window not yet done, `parallel` at a time; the first failure stops the others
/// (dropping a running task kills its mapper's process group).
pub async fn map_windows(
    stage: &mut ChunkedStage,
    cancel: &Cancel,
    bar: &indicatif::ProgressBar,
) -> Result<Vec<WindowReport>, ReconstructError> {
    let all = stage.windows();
    bar.set_length(all.len() as u64);
    let mut reports: Vec<Option<WindowReport>> = vec![None; all.len()];
    if let Some(r0) = ensure_camera(stage, cancel, true).await? {
        reports[0] = Some(r0);
    }
    let stage = &*stage;
    let mut todo = Vec::new();
    for w in all.iter().skip(usize::from(reports[0].is_some())) {
        match stage.done(w) {
            Some(r) => reports[w.index] = Some(r),
            None => todo.push(w.clone()),
        }
    }
    let done_before = all.len() - todo.len();
    bar.set_position(done_before as u64);
    if done_before > 0 {
        tracing::info!("chunks: {done_before} of {} windows done", all.len());
    }
    let mut finished = done_before;
    for r in map_all(stage, todo, cancel, |_| {
        finished += 1;
        bar.set_position(finished as u64);
        tracing::info!("chunks: {finished} of {} windows done", all.len());
    })
    .await?
    {
        let i = r.index;
        reports[i] = Some(r);
    }
    stage.restore_camera()?;
    Ok(reports.into_iter().flatten().collect())
}

/// Maps `todo`, `parallel` windows at a time with the threads split between them, calling
/// `on_done` as each finishes; the first failure stops the others (dropping a running task
/// kills its mapper's process group). Returns the records in the order they finished.
pub(crate) async fn map_all(
    stage: &ChunkedStage,
    todo: Vec<Window>,
    cancel: &Cancel,
    on_done: impl FnMut(&WindowReport),
) -> Result<Vec<WindowReport>, ReconstructError> {
    let threads = stage.threads_for(todo.len());
    let jobs: Vec<_> = todo
        .into_iter()
        .map(|w| {
            let (stage, cancel) = (stage.clone(), cancel.clone());
            async move { map_window(&stage, w, threads, cancel).await }
        })
        .collect();
    super::queue::run_bounded(stage.chunk.parallel, jobs, on_done).await
}

/// Windows not done yet (for `--chunk-merge`, which maps nothing itself).
pub fn missing_windows(stage: &ChunkedStage) -> Vec<Window> {
    let mut stage = stage.clone();
    stage.load_camera();
    stage.windows().into_iter().filter(|w| stage.done(w).is_none()).collect()
}

/// The merge's input: the pieces, and what reading them took out or cut.
pub struct Pieces {
    pub pieces: Vec<Piece>,
    pub continuity_dropped: Vec<ContinuityDrop>,
    pub scale_splits: Vec<ScaleSplit>,
}

/// Reads the windows' sub-models as merge pieces, each without the frames the continuity check
/// drops, and cut at its scale breaks ([`super::scale`]; the runs are pieces `w/s.0`, `w/s.1`, …).
pub fn read_pieces(stage: &ChunkedStage, windows: &[WindowReport]) -> Result<Pieces, ReconstructError> {
    let frame_of = stage.frame_of();
    let mut pieces = Vec::new();
    let mut drops = Vec::new();
    let mut splits = Vec::new();
    for r in windows {
        for (sub, mut m) in read_window(stage, r)? {
            let jumps = super::continuity::jumping_frames(&m, &frame_of, stage.chunk.stride);
            if !jumps.is_empty() {
                let names: Vec<String> = jumps.iter().map(|id| m.images[id].name.clone()).collect();
                tracing::warn!(
                    "chunks: window {} sub-model {sub}: dropped {} frame(s) lying far off their neighbours: {}",
                    r.index,
                    jumps.len(),
                    names.join(", ")
                );
                super::continuity::remove_images(&mut m, &jumps);
                drops.push(ContinuityDrop { window: r.index, sub_model: sub.clone(), frames: names });
            }
            match super::scale::split(&m, &frame_of, r.index, &sub) {
                None => pieces.push(Piece { window: r.index, sub, model: m }),
                Some((runs, split)) => {
                    tracing::warn!(
                        "chunks: window {} sub-model {sub}: cut at its scale breaks into runs {}{}",
                        r.index,
                        split
                            .runs
                            .iter()
                            .map(|x| format!(
                                "{}..{} (median depth {:.3})",
                                x.first,
                                x.last,
                                x.median_depth.unwrap_or(f64::NAN)
                            ))
                            .collect::<Vec<_>>()
                            .join(", "),
                        if split.dropped.is_empty() {
                            String::new()
                        } else {
                            format!("; {} frame(s) of short runs dropped", split.dropped.len())
                        }
                    );
                    for (j, model) in runs.into_iter().enumerate() {
                        pieces.push(Piece { window: r.index, sub: format!("{sub}.{j}"), model });
                    }
                    splits.push(split);
                }
            }
        }
    }
    Ok(Pieces { pieces, continuity_dropped: drops, scale_splits: splits })
}

/// Reads the windows' pieces (the continuity drops and scale cuts into `report`) and merges
/// them; also returns each piece's mean reprojection error, for the remap.
async fn merge_windows(
    stage: &ChunkedStage,
    windows: &[WindowReport],
    max_err: f64,
    report: &mut ChunkedReport,
) -> Result<(Vec<Reconstruction>, merge::MergeReport, Vec<super::remap::PieceError>), ReconstructError> {
    let Pieces { pieces, continuity_dropped, scale_splits } = read_pieces(stage, windows)?;
    // A run over the other keyframes is judged by the frames its mapper placed: the keyframes
    // registered into it by PnP afterwards were never adjusted with it, and fit its points less
    // well (on the 960-frame bench database they took a straight piece, 20 mm from the truth,
    // from 0.28 px to 0.35 px, 1.27x the median piece's).
    let all = stage.windows();
    let mapped: HashMap<usize, std::collections::HashSet<String>> = windows
        .iter()
        .filter(|r| r.other_keyframes)
        .filter_map(|r| Some((r.index, stage.window_names(&stage.run_of(&all, r)?).into_iter().collect())))
        .collect();
    let errors = pieces
        .iter()
        .map(|p| super::remap::PieceError {
            label: format!("{}/{}", p.window, p.sub),
            images: p.model.images.len(),
            mean_reproj_error: match mapped.get(&p.window) {
                Some(names) => mean_reproj_error_of(&p.model, |id| {
                    p.model.images.get(&id).is_some_and(|im| names.contains(&im.name))
                }),
                None => mean_reproj_error(&p.model),
            },
        })
        .collect();
    report.continuity_dropped = continuity_dropped;
    report.scale_splits = scale_splits;
    if pieces.is_empty() {
        return Err(stage_err(format!("none of the {} windows registered any frame", windows.len())));
    }
    let mo = MergeOptions { min_shared: stage.chunk.min_shared, max_reproj_error: max_err, ..Default::default() };
    let task = tokio::task::spawn_blocking(move || merge::merge_pieces(&pieces, &mo));
    let (models, mreport) = task.await.map_err(|e| stage_err(format!("merge: {e}")))?;
    Ok((models, mreport, errors))
}

/// The merge and the final bundle adjustments: writes the models into `out/0..k`.
pub async fn merge_and_adjust(
    stage: &ChunkedStage,
    windows: &[WindowReport],
    out: &Path,
    staging: &Path,
    cancel: &mut Cancel,
    report: &mut ChunkedReport,
) -> Result<(), ReconstructError> {
    let max_err = get_option(&stage.mapper_options, "Mapper.filter_max_reproj_error")
        .and_then(|v| v.parse::<f64>().ok())
        .unwrap_or(4.0);
    let mut windows = windows.to_vec();
    let (mut models, mut mreport, mut errors) = merge_windows(stage, &windows, max_err, report).await?;
    // Keyframe windows with a piece that looks bent: mapped again over their keyframes moved one
    // frame on, and those still looking bent over every frame, each step merged again (`remap`).
    report.other_keyframes.clear();
    report.every_frame.clear();
    if stage.chunk.stride > 1 {
        let suspects = super::remap::suspect_windows(&mreport, &errors);
        for kind in [RemapKind::OtherKeyframes, RemapKind::EveryFrame] {
            let todo: BTreeMap<usize, Suspicion> = match kind {
                RemapKind::OtherKeyframes => suspects.clone(),
                // Of the windows suspected first, those still suspected after step 1's merge.
                RemapKind::EveryFrame => super::remap::suspect_windows(&mreport, &errors)
                    .into_iter()
                    .filter(|(w, _)| suspects.contains_key(w))
                    .collect(),
            };
            if todo.is_empty() {
                break;
            }
            let remaps = super::remap::remap_windows(stage, &mut windows, &todo, kind, cancel).await?;
            let kept = remaps.iter().any(|r| r.kept);
            match kind {
                RemapKind::OtherKeyframes => report.other_keyframes = remaps,
                RemapKind::EveryFrame => report.every_frame = remaps,
            }
            if kept {
                tracing::info!(
                    "chunks: merge before: {} pieces into {} model(s); merging again",
                    mreport.pieces,
                    models.len()
                );
                (models, mreport, errors) = merge_windows(stage, &windows, max_err, report).await?;
            }
        }
    }
    tracing::info!(
        "chunks: merged {} pieces into {} model(s) in {:.1} s ({} tracks merged, {} split, {} dropped)",
        mreport.pieces,
        models.len(),
        mreport.seconds,
        mreport.tracks_merged,
        mreport.tracks_split,
        mreport.tracks_dropped
    );
    report.merge = Some(mreport);
    std::fs::create_dir_all(out).map_err(ws_err(out))?;
    let leftovers_run = stage.chunk.register_leftovers;
    report.leftovers.clear();
    let mut srcs = Vec::with_capacity(models.len());
    for (k, merged) in models.iter().enumerate() {
        let src = staging.join("merged").join(k.to_string());
        model::write_model_bin(merged, &src).map_err(|e| stage_err(e.to_string()))?;
        srcs.push(src);
    }
    // The frames each model had before the leftover step.
    let merged_names: Vec<HashSet<String>> =
        models.iter().map(|m| m.images.values().map(|im| im.name.clone()).collect()).collect();
    if leftovers_run {
        // Pass 1: each leftover frame into its nearest model; pass 2: what that left, into the
        // nearest other model. Both before any final adjustment, so neither moves a window's pose.
        let first = leftovers::candidates(&models, &stage.names, stage.chunk.frames);
        let offered: Vec<(usize, usize)> =
            first.iter().enumerate().flat_map(|(k, fs)| fs.iter().map(move |&f| (f, k))).collect();
        let reports = register_leftovers(stage, 1, &first, &mut models, &mut srcs, staging, cancel).await?;
        report.leftovers.extend(reports);
        let second = leftovers::second_candidates(&models, &stage.names, stage.chunk.frames, &offered);
        let reports = register_leftovers(stage, 2, &second, &mut models, &mut srcs, staging, cancel).await?;
        report.leftovers.extend(reports);
    }
    if !stage.chunk.final_ba {
        for (k, m) in models.iter_mut().enumerate() {
            merge::filter_observations(m, max_err);
            model::write_model_bin(m, &out.join(k.to_string())).map_err(|e| stage_err(e.to_string()))?;
        }
        return Ok(());
    }
    // Models are independent: J adjust at a time.
    let threads = stage.threads_for(models.len());
    let jobs: Vec<_> = models
        .into_iter()
        .zip(srcs)
        .enumerate()
        .map(|(index, (model, src))| {
            let leftovers: HashSet<String> =
                model.images.values().map(|im| im.name.clone()).filter(|n| !merged_names[index].contains(n)).collect();
            let job = AdjustJob { index, model, src, dst: out.join(index.to_string()), leftovers };
            let (stage, cancel) = (stage.clone(), cancel.clone());
            async move { super::adjust::adjust(&stage, job, threads, max_err, cancel).await }
        })
        .collect();
    let t0 = Instant::now();
    let mut adjusted = super::queue::run_bounded(stage.chunk.parallel, jobs, |_| {}).await?;
    adjusted.sort_by_key(|r| r.model);
    report.final_ba_wall_s = t0.elapsed().as_secs_f64();
    report.final_ba = adjusted;
    Ok(())
}

/// One pass of leftover registration: `candidates[k]` into `models[k]`, whose files are at
/// `srcs[k]`, J models at a time; an extended model is written to `staging/extended[-passN]/k`
/// and `srcs[k]` points there.
async fn register_leftovers(
    stage: &ChunkedStage,
    pass: usize,
    candidates: &[Vec<usize>],
    models: &mut [Reconstruction],
    srcs: &mut [PathBuf],
    staging: &Path,
    cancel: &Cancel,
) -> Result<Vec<LeftoverReport>, ReconstructError> {
    let suffix = if pass == 1 { String::new() } else { format!("-pass{pass}") };
    let threads = stage.threads_for(candidates.iter().filter(|c| !c.is_empty()).count());
    let mut jobs = Vec::new();
    for (k, c) in candidates.iter().enumerate().filter(|(_, c)| !c.is_empty()) {
        let job = leftovers::LeftoverJob {
            model_index: k,
            pass,
            model: std::mem::take(&mut models[k]),
            src: srcs[k].clone(),
            candidates: c.clone(),
            dir: staging.join(format!("leftovers{suffix}")).join(k.to_string()),
            judge_error: !stage.chunk.final_ba,
        };
        let dst = staging.join(format!("extended{suffix}")).join(k.to_string());
        let (stage, cancel) = (stage.clone(), cancel.clone());
        jobs.push(async move {
            let (extended, r) = leftovers::register(&stage, job, threads, cancel).await?;
            let write = dst.clone();
            let extended =
                tokio::task::spawn_blocking(move || model::write_model_bin(&extended, &write).map(|_| extended))
                    .await
                    .map_err(|e| stage_err(format!("leftover frames of model {k}: {e}")))?
                    .map_err(|e| stage_err(e.to_string()))?;
            Ok((k, extended, r, dst))
        });
    }
    let mut done = super::queue::run_bounded(stage.chunk.parallel, jobs, |_| {}).await?;
    done.sort_by_key(|d| d.0);
    let mut reports = Vec::with_capacity(done.len());
    for (k, extended, r, dst) in done {
        models[k] = extended;
        srcs[k] = dst;
        reports.push(r);
    }
    Ok(reports)
}

/// Each of `names`' position in the clip, by name (what [`ChunkedStage::frame_of`] gives, for
/// code that holds the names without the stage).
pub fn frame_positions(names: &[String]) -> HashMap<&str, usize> {
    names.iter().enumerate().map(|(i, n)| (n.as_str(), i)).collect()
}

/// The whole chunked mapper stage: windows, merge, adjustment, into `out` (the mapper's
/// staging `sparse/`).
pub async fn run_chunked(
    stage: &ChunkedStage,
    out: &Path,
    staging: &Path,
    cancel: &mut Cancel,
    bar: &indicatif::ProgressBar,
    report: &mut ChunkedReport,
) -> Result<(), ReconstructError> {
    let t0 = Instant::now();
    report.options = stage.chunk.clone();
    stage.write_windows()?;
    let mut stage = stage.clone();
    let windows = map_windows(&mut stage, cancel, bar).await?;
    let stage = &stage;
    // Without a camera from window 0, `shared_camera` is off now.
    report.options = stage.chunk.clone();
    report.camera = stage.camera.clone();
    report.windows_wall_s = windows.iter().filter(|w| !w.reused).map(|w| w.wall_s).sum();
    report.windows = windows.clone();
    merge_and_adjust(stage, &windows, out, staging, cancel, report).await?;
    report.wall_s = t0.elapsed().as_secs_f64();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stage(ws: &Path) -> ChunkedStage {
        ChunkedStage {
            program: "colmap".into(),
            mapper_options: vec![("database_path".into(), ws.join("database.db").display().to_string())],
            ba_options: Vec::new(),
            names: (0..100).map(|i| format!("frame_{i:06}.jpg")).collect(),
            mapper_fingerprint: "mapper".into(),
            chunk: ChunkOptions { frames: 40, overlap: 10, ..Default::default() },
            threads: 2,
            ws: ws.to_path_buf(),
            env: Vec::new(),
            camera: None,
            engine: Backend::ColmapCli,
            keyframes: (0..100).collect(),
        }
    }

    #[test]
    fn every_frame_runs_cap_their_global_adjustments_and_keyframe_runs_keep_the_profiles() {
        let tmp = tempfile::tempdir().unwrap();
        let mut s = stage(tmp.path());
        s.mapper_options.push(("Mapper.ba_global_max_num_iterations".into(), "30".into()));
        let w = s.windows().remove(1);
        let it = |o: &[(String, String)]| get_option(o, "Mapper.ba_global_max_num_iterations").map(str::to_string);
        let keyframes = window_options(&s, &w, 1, true);
        assert_eq!(it(&keyframes).as_deref(), Some("30"));
        assert_eq!(get_option(&keyframes, "Mapper.num_threads"), Some("1"));
        assert_eq!(get_option(&keyframes, "Mapper.ba_refine_focal_length"), Some("0"));
        let every = window_options(&s, &w.every_frame(), 2, false);
        assert_eq!(it(&every), Some(super::super::remap::EVERY_FRAME_BA_ITERATIONS.to_string()));
        assert_eq!(get_option(&every, "Mapper.ba_refine_focal_length"), None);
        // A profile asking for fewer keeps them; one saying nothing gets the cap.
        set_option(&mut s.mapper_options, "Mapper.ba_global_max_num_iterations", "4");
        assert_eq!(it(&window_options(&s, &w.every_frame(), 2, false)).as_deref(), Some("4"));
        s.mapper_options.retain(|(k, _)| k != "Mapper.ba_global_max_num_iterations");
        assert_eq!(
            it(&window_options(&s, &w.every_frame(), 2, false)),
            Some(super::super::remap::EVERY_FRAME_BA_ITERATIONS.to_string())
        );
    }

    #[test]
    fn only_a_window_registering_under_half_or_holding_many_frames_twice_retries_its_own_camera() {
        // The cases measured (see `MIN_TWICE_REGISTERED_SHARE`).
        assert!(retries_own_camera(120, 13, 0), "13 of 120 registered");
        assert!(retries_own_camera(80, 80, 20), "24 + 76 of 80 with 20 in both");
        assert!(!retries_own_camera(60, 60, 5), "a keyframe window's clean split");
        assert!(!retries_own_camera(80, 80, 8), "68 + 20 of 80 with 8 in both");
        // The limits: half registered is enough; 15% twice is too many.
        assert!(!retries_own_camera(60, 30, 0));
        assert!(retries_own_camera(60, 29, 0));
        assert!(retries_own_camera(60, 60, 9));
        assert!(!retries_own_camera(60, 60, 8));
    }

    #[test]
    fn a_second_run_without_the_jumps_is_kept_only_when_clean_and_as_large() {
        // 80 registered, 1 far off: 79 without it is as good, 78 is not.
        assert!(keep_second_run(80, 1, 79, 0));
        assert!(keep_second_run(80, 1, 80, 0));
        assert!(!keep_second_run(80, 1, 78, 0));
        // A second run with a jump of its own is not kept, however large.
        assert!(!keep_second_run(80, 1, 80, 1));
        assert!(keep_second_run(60, 3, 57, 0));
    }

    #[test]
    fn windows_keeping_the_camera_wait_for_it_and_a_window_0_without_frames_frees_them() {
        let tmp = tempfile::tempdir().unwrap();
        let mut s = stage(tmp.path());
        assert!(s.shares_camera());
        let w = s.windows();
        assert!(s.window_fingerprint(&w[0]).is_some());
        assert!(s.window_fingerprint(&w[1]).is_none(), "window 1 keeps a camera nobody has yet");
        // Window 0 mapped, registering nothing.
        let r0 = WindowReport {
            index: 0,
            start: w[0].start,
            end: w[0].end,
            frames: w[0].len(),
            fingerprint: s.window_fingerprint(&w[0]).unwrap(),
            ..Default::default()
        };
        let dir = s.window_dir(&w[0]);
        std::fs::create_dir_all(dir.join("sparse")).unwrap();
        crate::io_util::write_json_atomic(&dir.join(DONE), &r0).unwrap();
        s.load_camera();
        assert!(!s.shares_camera() && s.camera.is_none());
        assert!(s.window_fingerprint(&w[1]).is_some());
        // With its own camera, window 1's fingerprint differs from one keeping a camera.
        let mut kept = stage(tmp.path());
        kept.camera = Some(SharedCamera {
            camera_id: 1,
            model: "SIMPLE_RADIAL".into(),
            params: vec![200.0, 160.0, 120.0, 0.0],
            original_params: vec![384.0, 160.0, 120.0, 0.0],
            original_prior_focal_length: false,
            window: 0,
            sub_model: "0".into(),
            registered: 40,
            window_fingerprint: "f".into(),
        });
        assert_ne!(kept.window_fingerprint(&w[1]), s.window_fingerprint(&w[1]));
        assert_eq!(kept.window_fingerprint(&w[0]), s.window_fingerprint(&w[0]));
    }
}
