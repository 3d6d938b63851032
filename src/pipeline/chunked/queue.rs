//! A bounded queue of jobs: windows to map, leftover frames to register per model, merged
//! models to adjust all run `--parallel-chunks` at a time with the threads split between them
//! ([`super::stage::ChunkedStage::threads_for`]).

use std::future::Future;

use super::stage::stage_err;
use crate::pipeline::error::ReconstructError;

/// Runs `jobs`, at most `parallel` at a time, calling `on_done` as each finishes. The first
/// failure stops the others: dropping the set aborts their tasks, and dropping a running
/// COLMAP command kills its process group. Returns the results in the order they finished.
pub async fn run_bounded<T, F>(
    parallel: usize,
    jobs: Vec<F>,
    mut on_done: impl FnMut(&T),
) -> Result<Vec<T>, ReconstructError>
where
    T: Send + 'static,
    F: Future<Output = Result<T, ReconstructError>> + Send + 'static,
{
    let mut set = tokio::task::JoinSet::new();
    let mut next = jobs.into_iter();
    for job in next.by_ref().take(parallel.max(1)) {
        set.spawn(job);
    }
    let mut out = Vec::new();
    while let Some(res) = set.join_next().await {
        let r = res.map_err(|e| stage_err(format!("a task failed: {e}")))??;
        on_done(&r);
        out.push(r);
        if let Some(job) = next.next() {
            set.spawn(job);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[tokio::test]
    async fn never_more_than_parallel_jobs_run_and_an_error_stops_the_rest() {
        let running = Arc::new(AtomicUsize::new(0));
        let peak = Arc::new(AtomicUsize::new(0));
        let job = |i: usize| {
            let (running, peak) = (running.clone(), peak.clone());
            async move {
                let now = running.fetch_add(1, Ordering::SeqCst) + 1;
                peak.fetch_max(now, Ordering::SeqCst);
                tokio::task::yield_now().await;
                tokio::time::sleep(std::time::Duration::from_millis(5)).await;
                running.fetch_sub(1, Ordering::SeqCst);
                Ok::<usize, ReconstructError>(i)
            }
        };
        let mut seen = 0;
        let mut out = run_bounded(2, (0..7).map(job).collect(), |_| seen += 1).await.unwrap();
        out.sort();
        assert_eq!(out, (0..7).collect::<Vec<_>>());
        assert_eq!(seen, 7);
        assert_eq!(peak.load(Ordering::SeqCst), 2);

        let started = Arc::new(AtomicUsize::new(0));
        let failing = |i: usize| {
            let started = started.clone();
            async move {
                started.fetch_add(1, Ordering::SeqCst);
                if i == 0 {
                    return Err(ReconstructError::Stage { stage: "mapper".into(), message: "job 0".into() });
                }
                tokio::time::sleep(std::time::Duration::from_millis(50)).await;
                Ok(i)
            }
        };
        let err = run_bounded(1, (0..5).map(failing).collect(), |_| {}).await.unwrap_err();
        assert!(err.to_string().contains("job 0"), "{err}");
        // One at a time: the failure came first and nothing after it started.
        assert_eq!(started.load(Ordering::SeqCst), 1);
    }
}
