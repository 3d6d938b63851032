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

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};

pub use super::adjust::BundleAdjustmentReport;
use super::camera::{self, SharedCamera};
use super::leftovers::LeftoverReport;
use super::merge::MergeReport;
pub use super::merge_step::{Pieces, merge_and_adjust, read_pieces};
use super::scale::ScaleSplit;
pub use super::window_map::{has_model, map_window};
use super::windows::{ChunkOptions, Window};
use crate::colmap::database::pair_id;
use crate::colmap::model::{self, Reconstruction};
use crate::colmap::profile::get_option;
use crate::colmap::runner::{self, ProgressKind, RunnerError, StageRun};
use crate::engine::{Backend, Op};
use crate::fingerprint::Fingerprint;
use crate::pipeline::error::{ReconstructError, ws_err};
use crate::process::Cancel;

pub const CHUNKS: &str = "chunks";
pub const WINDOWS_JSON: &str = "windows.json";
pub(crate) const DONE: &str = "done.json";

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
    #[serde(default, skip_serializing_if = "crate::io_util::is_zero")]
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
    /// Runs `op` with `options` in COLMAP's CLI names on the stage's backend, as child `name`
    /// with its output in `log`: the one way chunked mapping runs a child (windows,
    /// registrations, triangulations, adjustments). `what` starts the log line that shows the
    /// command. `Err`: the backend cannot build the command; `Ok(Err)`: the child failed or
    /// was cancelled (each caller decides what that costs).
    #[allow(clippy::too_many_arguments)]
    pub(crate) async fn run_child(
        &self,
        name: String,
        what: &str,
        op: Op,
        options: Vec<(String, String)>,
        total_images: u64,
        log: &Path,
        cancel: &mut Cancel,
    ) -> Result<Result<StageRun, RunnerError>, ReconstructError> {
        let progress = if op == Op::Map { ProgressKind::Registering } else { ProgressKind::None };
        let cmd = self
            .engine
            .command(name.clone(), op, options, progress, total_images)
            .map_err(|e| stage_err(format!("{name}: {e}")))?;
        tracing::info!("chunks: {what}{}", crate::process::shell_join(&cmd.argv(&self.program)));
        let bar = indicatif::ProgressBar::hidden();
        Ok(runner::run_stage(&self.program, &cmd, &self.env, &self.ws, log, &bar, cancel).await)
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
    pub(crate) fn keeps_camera(&self, w: &Window) -> bool {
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
pub(crate) mod tests {
    use super::*;

    /// A stage over 100 frames in windows of 40 sharing 10, for the tests of this folder.
    pub(crate) fn stage(ws: &Path) -> ChunkedStage {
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
