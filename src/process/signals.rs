//! Where cancellation comes from: Ctrl-C (SIGINT), SIGTERM (Slurm's scancel and time limit),
//! SIGHUP (a closed terminal) and a timeout all feed one [`Cancel`] channel that every child of
//! a run watches.

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::watch;

use super::{Cancel, CancelReason};

/// The sending side of a run's cancellation, with the tasks that watch signals and the clock.
/// Dropping it stops those tasks (the receivers then see a closed channel: nothing can cancel
/// any more).
pub struct CancelSource {
    tx: Arc<watch::Sender<Option<CancelReason>>>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl CancelSource {
    pub fn new() -> (Self, Cancel) {
        let (tx, rx) = watch::channel(None);
        (Self { tx: Arc::new(tx), tasks: Vec::new() }, rx)
    }

    /// Cancels on SIGINT, SIGTERM or SIGHUP (as an interrupt).
    pub fn on_signals(&mut self) {
        let tx = self.tx.clone();
        self.tasks.push(tokio::spawn(async move {
            interrupted().await;
            let _ = tx.send(Some(CancelReason::Interrupt));
        }));
    }

    /// Cancels after `after` (as a timeout).
    pub fn with_timeout(&mut self, after: Duration) {
        let tx = self.tx.clone();
        self.tasks.push(tokio::spawn(async move {
            tokio::time::sleep(after).await;
            let _ = tx.send(Some(CancelReason::Timeout));
        }));
    }

    pub fn cancel(&self, reason: CancelReason) {
        let _ = self.tx.send(Some(reason));
    }
}

impl Drop for CancelSource {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

/// Resolves on the first SIGINT, SIGTERM or SIGHUP (never, if no handler can be installed).
pub async fn interrupted() {
    use tokio::signal::unix::{SignalKind, signal};
    let mut term = signal(SignalKind::terminate()).ok();
    let mut hup = signal(SignalKind::hangup()).ok();
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = recv(term.as_mut()) => {}
        _ = recv(hup.as_mut()) => {}
    }
}

async fn recv(s: Option<&mut tokio::signal::unix::Signal>) {
    match s {
        Some(s) => {
            s.recv().await;
        }
        None => std::future::pending::<()>().await,
    }
}

/// Resolves when the run is cancelled (never, once nothing can cancel it).
pub async fn wait_cancelled(cancel: &mut Cancel) -> CancelReason {
    loop {
        if let Some(r) = *cancel.borrow_and_update() {
            return r;
        }
        if cancel.changed().await.is_err() {
            std::future::pending::<()>().await;
        }
    }
}
