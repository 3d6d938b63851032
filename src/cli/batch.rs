//! `vq3d-colmap batch`: run the pipeline over the clips of a manifest, or rebuild a summary.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;

use crate::pipeline::batch::{self, BatchOptions, Manifest, summary};

#[derive(clap::Args, Debug)]
#[command(after_help = "Exit status: 0 every clip succeeded, 2 some clip failed (see the summary), \
1 the batch itself could not run, 130 interrupted. See docs/batch.md for the manifest format.")]
pub struct Args {
    /// The manifest (TOML, or JSON when it ends in .json) listing the clips.
    #[arg(required_unless_present = "summarize")]
    pub manifest: Option<PathBuf>,
    /// Clips processed at the same time [default: cores / threads-per-job, else 1].
    #[arg(long, value_name = "N", value_parser = super::values::count)]
    pub jobs: Option<usize>,
    /// Threads for each clip's stages [default: cores / jobs].
    #[arg(long, value_name = "T", value_parser = super::values::count)]
    pub threads_per_job: Option<usize>,
    /// Run only the clip at this 0-based position (one task of a scheduler array).
    #[arg(long, value_name = "I")]
    pub index: Option<usize>,
    /// Continue existing workspaces: finished stages are not redone.
    #[arg(long)]
    pub resume: bool,
    /// Output folder: one workspace per clip and the summary [default: the manifest's `out`].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Only check the manifest and print how many clips it lists (for job-array sizes).
    #[arg(long, conflicts_with_all = ["jobs", "threads_per_job", "index", "resume", "out"])]
    pub count: bool,
    /// Only rebuild summary.{json,csv,md} from the workspaces in DIR.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["manifest", "count", "jobs", "threads_per_job", "index", "resume", "out"])]
    pub summarize: Option<PathBuf>,
}

/// (jobs, threads per job) from the options and the core count.
pub fn split_cores(jobs: Option<usize>, threads: Option<usize>, cores: usize) -> (usize, usize) {
    match (jobs, threads) {
        (Some(j), Some(t)) => (j, t),
        (Some(j), None) => (j, (cores / j.max(1)).max(1)),
        (None, Some(t)) => ((cores / t.max(1)).max(1), t),
        (None, None) => (1, cores.max(1)),
    }
}

async fn interrupted() {
    use tokio::signal::unix::{SignalKind, signal};
    // SIGTERM is what Slurm sends on scancel or at the time limit.
    let mut term = match signal(SignalKind::terminate()) {
        Ok(s) => s,
        Err(_) => return std::future::pending().await,
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {},
        _ = term.recv() => {},
    }
}

pub async fn run(args: Args) -> anyhow::Result<u8> {
    if let Some(dir) = args.summarize {
        let s = summary::write_summary(&dir).with_context(|| format!("cannot summarize {}", dir.display()))?;
        print!("{}", summary::to_markdown(&s));
        eprintln!("summary written to {}/summary.{{json,csv,md}}", dir.display());
        return Ok(if s.failed + s.other == 0 { 0 } else { 2 });
    }
    let path = args.manifest.expect("clap requires MANIFEST without --summarize");
    let manifest = Manifest::load(&path)?;
    if args.count {
        println!("{}", manifest.clips.len());
        return Ok(0);
    }
    let out = args
        .out
        .or_else(|| manifest.out.clone())
        .with_context(|| format!("no output folder: pass --out DIR or set `out = \"DIR\"` in {}", path.display()))?;
    let (jobs, threads_per_job) = split_cores(args.jobs, args.threads_per_job, crate::process::cores());
    let opts = BatchOptions { out: out.clone(), jobs, threads_per_job, index: args.index, resume: args.resume };
    let runner = Arc::new(batch::stages::PipelineRunner::from_env().context("cannot find the vq3d-colmap binary")?);
    tracing::info!(
        "batch: {} clip(s) of {}, {jobs} at a time, {threads_per_job} thread(s) each, into {}",
        args.index.map_or(manifest.clips.len(), |_| 1),
        path.display(),
        out.display()
    );
    let outcome = batch::run_batch(&manifest, runner, &opts, interrupted()).await?;
    if args.index.is_none() {
        let s = summary::summarize(&out)?;
        print!("{}", summary::to_markdown(&s));
        eprintln!("summary written to {}/summary.{{json,csv,md}}", out.display());
    } else {
        for r in &outcome.records {
            match (&r.failed_stage, &r.error) {
                (Some(st), Some(e)) => println!("{}: {} at {st}: {e}", r.id, r.status.name()),
                _ => println!("{}: {} in {:.1} s", r.id, r.status.name(), r.seconds),
            }
        }
    }
    Ok(outcome.exit_code())
}

#[cfg(test)]
mod tests {
    #[test]
    fn split_cores_defaults() {
        use super::split_cores;
        assert_eq!(split_cores(None, None, 8), (1, 8));
        assert_eq!(split_cores(Some(2), None, 8), (2, 4));
        assert_eq!(split_cores(None, Some(3), 8), (2, 3));
        assert_eq!(split_cores(Some(4), Some(1), 2), (4, 1));
        assert_eq!(split_cores(Some(4), None, 2), (4, 1));
    }
}
