//! `batch`: the pipeline over many clips, concurrently, each clip isolated from the others.
//!
//! Each clip of a [`Manifest`] gets its own workspace `OUT/<id>/` (the reconstruct workspace,
//! with the later stages' outputs beside it) and a status record `OUT/<id>/batch.json`, which is
//! rewritten atomically after every stage so that a killed batch still leaves a truthful record.
//! Clips run concurrently up to `jobs` (a tokio semaphore). A stage that fails, errors or panics
//! ends only its own clip: the failure is recorded with the stage, the error and the log to read.
//!
//! Resume: reconstruct keeps its own per-workspace manifest and decides itself which of its
//! stages are still valid, so it is always called; the later stages are skipped when the
//! record says they finished with the same fingerprint (their arguments) and every stage before
//! them was reused too. The summary ([`summary`]) is built from the workspaces alone, so
//! `batch --summarize OUT` after a cluster run gives exactly what a one-machine run writes.
//!
//! The work itself is behind [`StageRunner`]: [`stages::PipelineRunner`] runs the real stages;
//! tests use small runners to exercise scheduling, failure isolation and resume.

pub mod manifest;
pub mod stages;
pub mod summary;

use std::future::Future;
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::sync::Arc;
use std::time::Instant;

use serde::{Deserialize, Serialize};

pub use manifest::{ClipInput, ClipSpec, Manifest, ManifestError, Stage};

/// File name of a clip's status record inside its workspace.
pub const CLIP_RECORD: &str = "batch.json";
/// File name of the resolved clip list in the output folder.
pub const BATCH_MANIFEST: &str = "batch-manifest.json";

/// What a batch run is asked to do.
#[derive(Debug, Clone)]
pub struct BatchOptions {
    /// Output folder: one workspace per clip, and the summary.
    pub out: PathBuf,
    /// Clips running at the same time.
    pub jobs: usize,
    /// Threads given to each clip's stages (COLMAP `--num_threads`, rayon).
    pub threads_per_job: usize,
    /// Run only the clip at this position of the manifest (scheduler array tasks).
    pub index: Option<usize>,
    /// Continue existing workspaces instead of refusing to touch them.
    pub resume: bool,
}

/// Everything a stage needs to know about its clip.
#[derive(Debug, Clone)]
pub struct StageCtx {
    pub clip: ClipSpec,
    pub workspace: PathBuf,
    pub threads: usize,
}

impl StageCtx {
    /// `WS/logs/<name>.log`.
    pub fn log_path(&self, name: &str) -> PathBuf {
        self.workspace.join("logs").join(format!("{name}.log"))
    }
}

/// A finished stage.
#[derive(Debug, Clone, Default)]
pub struct StageOutput {
    /// The stage found its outputs valid and did no work.
    pub reused: bool,
    /// The log the stage wrote.
    pub log: Option<PathBuf>,
}

/// A failed stage: the message and the log that tells more.
#[derive(Debug, Clone)]
pub struct StageFailure {
    pub error: String,
    pub log: Option<PathBuf>,
}

impl StageFailure {
    pub fn new(error: impl Into<String>, log: Option<PathBuf>) -> Self {
        StageFailure { error: error.into(), log }
    }
}

pub type StageFuture = Pin<Box<dyn Future<Output = Result<StageOutput, StageFailure>> + Send>>;

/// Runs the stages of one clip. Implementations must be cancel-safe in the sense that dropping
/// the returned future ends any child process it started.
pub trait StageRunner: Send + Sync + 'static {
    /// What the stage depends on besides the outputs of the stages before it (its options and
    /// input paths). A finished stage with the same fingerprint is not run again on resume.
    fn fingerprint(&self, stage: Stage, ctx: &StageCtx) -> String;
    /// True for a stage that keeps its own resume manifest and must always be called.
    fn resumes_itself(&self, stage: Stage) -> bool;
    /// Runs the stage.
    fn run(&self, stage: Stage, ctx: StageCtx) -> StageFuture;
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClipStatus {
    Running,
    Ok,
    Failed,
    Interrupted,
}

impl ClipStatus {
    pub fn name(self) -> &'static str {
        match self {
            ClipStatus::Running => "running",
            ClipStatus::Ok => "ok",
            ClipStatus::Failed => "failed",
            ClipStatus::Interrupted => "interrupted",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StageStatus {
    Ok,
    Failed,
}

/// One stage in a clip's record.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StageRecord {
    pub stage: Stage,
    pub status: StageStatus,
    /// The stage did no work in the run that wrote this record.
    pub reused: bool,
    /// Wall time of the run that produced the stage's output (kept when it is reused later).
    pub seconds: f64,
    pub fingerprint: String,
    pub log: Option<PathBuf>,
    pub error: Option<String>,
}

/// `OUT/<id>/batch.json`: the state of one clip.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ClipRecord {
    pub id: String,
    pub status: ClipStatus,
    /// Stages finished or failed, in order.
    pub stages: Vec<StageRecord>,
    pub failed_stage: Option<Stage>,
    pub error: Option<String>,
    pub log: Option<PathBuf>,
    /// Wall time of the last run of this clip.
    pub seconds: f64,
    pub threads: usize,
    pub clip: ClipSpec,
}

impl ClipRecord {
    pub fn load(workspace: &Path) -> Option<ClipRecord> {
        let text = std::fs::read_to_string(workspace.join(CLIP_RECORD)).ok()?;
        serde_json::from_str(&text).ok()
    }

    fn save(&self, workspace: &Path) -> std::io::Result<()> {
        crate::io_util::write_json_atomic(&workspace.join(CLIP_RECORD), self)
    }
}

/// The resolved clip list written into the output folder, so that `--summarize` knows clips
/// whose workspace was never created.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BatchManifestCopy {
    pub manifest: PathBuf,
    pub clips: Vec<ClipSpec>,
}

/// The result of [`run_batch`].
#[derive(Debug, Clone)]
pub struct BatchOutcome {
    pub records: Vec<ClipRecord>,
    pub interrupted: bool,
}

impl BatchOutcome {
    /// 0 all clips ok, 2 some failed, 130 interrupted.
    pub fn exit_code(&self) -> u8 {
        if self.interrupted {
            130
        } else if self.records.iter().all(|r| r.status == ClipStatus::Ok) {
            0
        } else {
            2
        }
    }
}

/// Errors that stop the batch as a whole (exit status 1).
#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    #[error(transparent)]
    Manifest(#[from] ManifestError),
    #[error("--index {index} is out of range: manifest {manifest} has {count} clips (0..{count})")]
    Index { index: usize, count: usize, manifest: PathBuf },
    #[error("{what} must be at least 1")]
    Zero { what: &'static str },
    #[error("cannot write to output folder {path}: {source}")]
    Out { path: PathBuf, source: std::io::Error },
    #[error("workspace {path} already exists; pass --resume to continue it, or remove it to start over")]
    Exists { path: PathBuf },
}

/// Runs the clips of `manifest` (all, or the one at `opts.index`). Returns when every clip has
/// finished or failed, or when `cancel` completes (then running clips are recorded interrupted).
pub async fn run_batch<R: StageRunner>(
    manifest: &Manifest,
    runner: Arc<R>,
    opts: &BatchOptions,
    cancel: impl Future<Output = ()>,
) -> Result<BatchOutcome, BatchError> {
    if opts.jobs == 0 {
        return Err(BatchError::Zero { what: "--jobs" });
    }
    if opts.threads_per_job == 0 {
        return Err(BatchError::Zero { what: "--threads-per-job" });
    }
    let clips: Vec<ClipSpec> = match opts.index {
        Some(i) if i >= manifest.clips.len() => {
            return Err(BatchError::Index { index: i, count: manifest.clips.len(), manifest: manifest.path.clone() });
        }
        Some(i) => vec![manifest.clips[i].clone()],
        None => manifest.clips.clone(),
    };
    let out_err = |source| BatchError::Out { path: opts.out.clone(), source };
    std::fs::create_dir_all(&opts.out).map_err(out_err)?;
    if !opts.resume {
        for c in &clips {
            let ws = opts.out.join(&c.id);
            if std::fs::read_dir(&ws).is_ok_and(|mut d| d.next().is_some()) {
                return Err(BatchError::Exists { path: ws });
            }
        }
    }
    let copy = BatchManifestCopy { manifest: manifest.path.clone(), clips: manifest.clips.clone() };
    crate::io_util::write_json_atomic(&opts.out.join(BATCH_MANIFEST), &copy).map_err(out_err)?;

    let sem = Arc::new(tokio::sync::Semaphore::new(opts.jobs));
    let mut set = tokio::task::JoinSet::new();
    for (k, clip) in clips.iter().cloned().enumerate() {
        let sem = sem.clone();
        let runner = runner.clone();
        let ctx = StageCtx { workspace: opts.out.join(&clip.id), clip, threads: opts.threads_per_job };
        let resume = opts.resume;
        set.spawn(async move {
            // A closed semaphore means the batch was interrupted: the clip does not start.
            let Ok(_permit) = sem.acquire_owned().await else { return None };
            Some((k, run_clip(runner, ctx, resume).await))
        });
    }
    let mut results: Vec<Option<ClipRecord>> = vec![None; clips.len()];
    let mut interrupted = false;
    tokio::pin!(cancel);
    loop {
        tokio::select! {
            next = set.join_next() => match next {
                Some(Ok(Some((k, rec)))) => results[k] = Some(rec),
                Some(Ok(None)) => {}
                Some(Err(e)) => tracing::error!("batch task failed: {e}"),
                None => break,
            },
            _ = &mut cancel, if !interrupted => {
                interrupted = true;
                tracing::warn!("interrupted: stopping every clip");
                sem.close();
                set.abort_all();
            }
        }
    }
    let mut records = Vec::with_capacity(clips.len());
    for (k, c) in clips.iter().enumerate() {
        let ws = opts.out.join(&c.id);
        let rec = match results[k].take() {
            Some(r) => r,
            None => {
                // Aborted (or, in theory, a task that panicked outside a stage): mark it so.
                let mut r = ClipRecord::load(&ws).unwrap_or_else(|| new_record(c, opts.threads_per_job));
                if r.status == ClipStatus::Running || !interrupted {
                    r.status = if interrupted { ClipStatus::Interrupted } else { ClipStatus::Failed };
                    if !interrupted {
                        r.error = Some("the clip's task ended without a result".into());
                    }
                    if ws.exists() {
                        let _ = r.save(&ws);
                    }
                }
                r
            }
        };
        records.push(rec);
    }
    if opts.index.is_none() {
        summary::write_summary(&opts.out).map_err(|e| BatchError::Out { path: opts.out.clone(), source: e })?;
    }
    Ok(BatchOutcome { records, interrupted })
}

fn new_record(clip: &ClipSpec, threads: usize) -> ClipRecord {
    ClipRecord {
        id: clip.id.clone(),
        status: ClipStatus::Running,
        stages: Vec::new(),
        failed_stage: None,
        error: None,
        log: None,
        seconds: 0.0,
        threads,
        clip: clip.clone(),
    }
}

fn save_or_warn(rec: &ClipRecord, ws: &Path) {
    if let Err(e) = rec.save(ws) {
        tracing::error!("{}: cannot write {}: {e}", rec.id, ws.join(CLIP_RECORD).display());
    }
}

/// Runs one clip's stages in order; never returns an error: failures go into the record.
async fn run_clip<R: StageRunner>(runner: Arc<R>, ctx: StageCtx, resume: bool) -> ClipRecord {
    let t0 = Instant::now();
    let ws = ctx.workspace.clone();
    let previous = if resume { ClipRecord::load(&ws) } else { None };
    let mut rec = new_record(&ctx.clip, ctx.threads);
    if let Err(e) = std::fs::create_dir_all(ws.join("logs")) {
        rec.status = ClipStatus::Failed;
        rec.failed_stage = ctx.clip.stages.first().copied();
        rec.error = Some(format!("cannot create workspace {}: {e}", ws.display()));
        return rec;
    }
    // One run per workspace (a requeued Slurm task overlapping its first attempt, two batches
    // over one output folder): the workspace and its record stay the holder's.
    let _lock = match crate::pipeline::lock::lock_workspace(&ws, "batch clip") {
        Ok(l) => l,
        Err(e) => {
            rec.status = ClipStatus::Failed;
            rec.failed_stage = ctx.clip.stages.first().copied();
            rec.error = Some(e.to_string());
            tracing::error!("{}: {e}", ctx.clip.id);
            return rec;
        }
    };
    save_or_warn(&rec, &ws);
    tracing::info!("{}: started ({} threads)", ctx.clip.id, ctx.threads);
    let mut chain_reused = true;
    for &stage in &ctx.clip.stages {
        let fingerprint = runner.fingerprint(stage, &ctx);
        if !runner.resumes_itself(stage)
            && chain_reused
            && let Some(prev) = previous.as_ref().and_then(|p| p.stages.iter().find(|s| s.stage == stage))
            && prev.status == StageStatus::Ok
            && prev.fingerprint == fingerprint
        {
            tracing::info!("{}: {stage} already done, reused", ctx.clip.id);
            rec.stages.push(StageRecord { reused: true, ..prev.clone() });
            save_or_warn(&rec, &ws);
            continue;
        }
        let ts = Instant::now();
        tracing::info!("{}: {stage}", ctx.clip.id);
        // A stage runs in its own task so that a panic is caught as this clip's failure.
        let handle = tokio::spawn(runner.run(stage, ctx.clone()));
        let abort = handle.abort_handle();
        let _abort_on_drop = AbortOnDrop(abort);
        let result = match handle.await {
            Ok(r) => r,
            Err(e) if e.is_panic() => {
                Err(StageFailure::new(format!("panicked: {}", panic_message(e.into_panic())), None))
            }
            Err(e) => Err(StageFailure::new(format!("stage task ended: {e}"), None)),
        };
        let seconds = ts.elapsed().as_secs_f64();
        match result {
            Ok(out) => {
                chain_reused &= out.reused;
                rec.stages.push(StageRecord {
                    stage,
                    status: StageStatus::Ok,
                    reused: out.reused,
                    seconds,
                    fingerprint,
                    log: out.log,
                    error: None,
                });
                save_or_warn(&rec, &ws);
            }
            Err(f) => {
                tracing::error!("{}: {stage} failed: {}", ctx.clip.id, f.error);
                rec.stages.push(StageRecord {
                    stage,
                    status: StageStatus::Failed,
                    reused: false,
                    seconds,
                    fingerprint,
                    log: f.log.clone(),
                    error: Some(f.error.clone()),
                });
                rec.status = ClipStatus::Failed;
                rec.failed_stage = Some(stage);
                rec.error = Some(f.error);
                rec.log = f.log;
                rec.seconds = t0.elapsed().as_secs_f64();
                save_or_warn(&rec, &ws);
                return rec;
            }
        }
    }
    rec.status = ClipStatus::Ok;
    rec.seconds = t0.elapsed().as_secs_f64();
    save_or_warn(&rec, &ws);
    tracing::info!("{}: done in {:.1} s", ctx.clip.id, rec.seconds);
    rec
}

/// Aborts the stage task when the clip's task is itself aborted (Ctrl-C).
struct AbortOnDrop(tokio::task::AbortHandle);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}

fn panic_message(p: Box<dyn std::any::Any + Send>) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// A runner that records calls and concurrency; behaviour per clip id.
    #[derive(Default)]
    struct Fake {
        calls: Mutex<Vec<(String, Stage)>>,
        running: Arc<AtomicUsize>,
        peak: AtomicUsize,
        /// Gate each stage on this notify so the test controls timing.
        gate: Option<Arc<tokio::sync::Semaphore>>,
    }

    impl StageRunner for Fake {
        fn fingerprint(&self, stage: Stage, ctx: &StageCtx) -> String {
            format!("{}:{}", ctx.clip.id, stage)
        }
        fn resumes_itself(&self, stage: Stage) -> bool {
            stage == Stage::Reconstruct
        }
        fn run(&self, stage: Stage, ctx: StageCtx) -> StageFuture {
            self.calls.lock().unwrap().push((ctx.clip.id.clone(), stage));
            let n = self.running.fetch_add(1, Ordering::SeqCst) + 1;
            self.peak.fetch_max(n, Ordering::SeqCst);
            let gate = self.gate.clone();
            struct Dec(Arc<AtomicUsize>);
            impl Drop for Dec {
                fn drop(&mut self) {
                    self.0.fetch_sub(1, Ordering::SeqCst);
                }
            }
            // Created here, not inside the future, so that a future dropped unpolled counts down.
            let dec = Dec(self.running.clone());
            Box::pin(async move {
                let _d = dec;
                if let Some(g) = gate {
                    g.acquire().await.unwrap().forget();
                } else {
                    tokio::task::yield_now().await;
                }
                let marker = ctx.workspace.join(format!("{stage}.done"));
                let reused = stage == Stage::Reconstruct && marker.exists();
                std::fs::write(&marker, b"").unwrap();
                match ctx.clip.id.as_str() {
                    "bad" if stage == Stage::Register => {
                        Err(StageFailure::new("no common frames", Some(ctx.log_path("register"))))
                    }
                    "panics" => panic!("boom in {stage}"),
                    _ => Ok(StageOutput { reused, log: Some(ctx.log_path(stage.name())) }),
                }
            })
        }
    }

    fn manifest(ids: &[&str]) -> Manifest {
        let mut s = String::new();
        for id in ids {
            s += &format!("[[clip]]\nid='{id}'\nimages='x'\nreference='r.json'\n");
        }
        Manifest::parse(&s, false, Path::new("/tmp/m.toml")).unwrap()
    }

    fn opts(out: &Path, jobs: usize) -> BatchOptions {
        BatchOptions { out: out.to_owned(), jobs, threads_per_job: 1, index: None, resume: false }
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 4)]
    async fn failures_are_isolated_and_recorded() {
        let dir = tempfile::tempdir().unwrap();
        let m = manifest(&["a", "bad", "panics", "b"]);
        let fake = Arc::new(Fake::default());
        let out = run_batch(&m, fake.clone(), &opts(dir.path(), 2), std::future::pending()).await.unwrap();
        assert_eq!(out.exit_code(), 2);
        let st: Vec<_> = out.records.iter().map(|r| (r.id.as_str(), r.status)).collect();
        assert_eq!(
            st,
            vec![
                ("a", ClipStatus::Ok),
                ("bad", ClipStatus::Failed),
                ("panics", ClipStatus::Failed),
                ("b", ClipStatus::Ok)
            ]
        );
        let bad = &out.records[1];
        assert_eq!(bad.failed_stage, Some(Stage::Register));
        assert_eq!(bad.error.as_deref(), Some("no common frames"));
        assert!(bad.log.as_ref().unwrap().ends_with("bad/logs/register.log"));
        let p = &out.records[2];
        assert_eq!(p.failed_stage, Some(Stage::Reconstruct));
        assert!(p.error.as_ref().unwrap().contains("panicked: boom in reconstruct"));
        // On disk too, and the summary has one row per clip.
        let on_disk = ClipRecord::load(&dir.path().join("bad")).unwrap();
        assert_eq!(on_disk.status, ClipStatus::Failed);
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap()).unwrap();
        assert_eq!(s["clips"].as_array().unwrap().len(), 4);
        assert!(fake.peak.load(Ordering::SeqCst) <= 2);
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 4)]
    async fn semaphore_bounds_concurrency() {
        let dir = tempfile::tempdir().unwrap();
        let m = manifest(&["c0", "c1", "c2", "c3", "c4", "c5"]);
        let gate = Arc::new(tokio::sync::Semaphore::new(0));
        let fake = Arc::new(Fake { gate: Some(gate.clone()), ..Default::default() });
        let o = opts(dir.path(), 3);
        let f2 = fake.clone();
        let task = tokio::spawn(async move { run_batch(&m, f2, &o, std::future::pending()).await.unwrap() });
        // Wait until the first wave is blocked in its stages, then release one stage at a time.
        while fake.running.load(Ordering::SeqCst) < 3 {
            tokio::task::yield_now().await;
        }
        for _ in 0..12 {
            gate.add_permits(1);
            tokio::task::yield_now().await;
        }
        let out = task.await.unwrap();
        assert_eq!(out.exit_code(), 0);
        assert_eq!(fake.peak.load(Ordering::SeqCst), 3);
        assert_eq!(fake.calls.lock().unwrap().len(), 12);
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn resume_skips_finished_stages_and_refuses_without_it() {
        let dir = tempfile::tempdir().unwrap();
        let m = manifest(&["a", "b"]);
        let fake = Arc::new(Fake::default());
        run_batch(&m, fake.clone(), &opts(dir.path(), 1), std::future::pending()).await.unwrap();
        assert_eq!(fake.calls.lock().unwrap().len(), 4);
        // Without --resume, existing workspaces are not touched.
        let e = run_batch(&m, fake.clone(), &opts(dir.path(), 1), std::future::pending()).await.unwrap_err();
        assert!(e.to_string().contains("--resume"), "{e}");
        let mut o = opts(dir.path(), 1);
        o.resume = true;
        fake.calls.lock().unwrap().clear();
        let out = run_batch(&m, fake.clone(), &o, std::future::pending()).await.unwrap();
        // Reconstruct is always asked (it resumes itself, and says it reused); register is skipped.
        let mut calls = fake.calls.lock().unwrap().clone();
        calls.sort();
        assert_eq!(calls, vec![("a".into(), Stage::Reconstruct), ("b".into(), Stage::Reconstruct)]);
        for r in &out.records {
            assert!(r.stages.iter().all(|s| s.reused), "{r:?}");
        }
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn index_runs_one_clip_and_checks_range() {
        let dir = tempfile::tempdir().unwrap();
        let m = manifest(&["a", "b", "c"]);
        let fake = Arc::new(Fake::default());
        let mut o = opts(dir.path(), 4);
        o.index = Some(1);
        let out = run_batch(&m, fake.clone(), &o, std::future::pending()).await.unwrap();
        assert_eq!(out.records.len(), 1);
        assert_eq!(out.records[0].id, "b");
        assert!(!dir.path().join("a").exists());
        assert!(!dir.path().join("summary.json").exists(), "array tasks leave the summary to --summarize");
        o.index = Some(3);
        let e = run_batch(&m, fake.clone(), &o, std::future::pending()).await.unwrap_err();
        assert!(e.to_string().contains("--index 3 is out of range") && e.to_string().contains("3 clips"), "{e}");
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn cancel_marks_running_clips_interrupted() {
        let dir = tempfile::tempdir().unwrap();
        let m = manifest(&["a", "b"]);
        let gate = Arc::new(tokio::sync::Semaphore::new(0));
        let fake = Arc::new(Fake { gate: Some(gate), ..Default::default() });
        let cancel = async {
            while fake.running.load(Ordering::SeqCst) < 1 {
                tokio::task::yield_now().await;
            }
        };
        let out = run_batch(&m, fake.clone(), &opts(dir.path(), 1), cancel).await.unwrap();
        assert_eq!(out.exit_code(), 130);
        assert!(out.records.iter().all(|r| r.status == ClipStatus::Interrupted), "{:?}", out.records);
        // The clip that had started has its record on disk saying so (jobs = 1: only one).
        let started: Vec<_> = ["a", "b"].iter().filter_map(|id| ClipRecord::load(&dir.path().join(id))).collect();
        assert_eq!(started.len(), 1);
        assert_eq!(started[0].status, ClipStatus::Interrupted);
        // The aborted stage future was dropped.
        while fake.running.load(Ordering::SeqCst) != 0 {
            tokio::task::yield_now().await;
        }
    }
}
