//! Every child process of vq3d-colmap (COLMAP, ffmpeg, ffprobe, pycolmap drivers, a child
//! `vq3d-colmap` of `batch` or `demo`) is started here, and only here.
//!
//! A child runs in its own process group, so that stopping it also stops whatever it started.
//! It is tied to our life three ways: the group is killed when the [`run`] future is dropped
//! (a cancelled task), when a [`Cancel`] fires (Ctrl-C, SIGTERM, SIGHUP, a timeout: first
//! [`Spec::stop_signal`], then SIGKILL after a grace period), and — when vq3d-colmap itself is
//! killed with SIGKILL and can do nothing — by the kernel, through `PR_SET_PDEATHSIG`, which
//! delivers [`Spec::death_signal`] to the child as soon as its parent dies.
//!
//! Output: stderr always, and stdout unless [`Spec::capture_stdout`] keeps it as bytes, are
//! read line by line (invalid UTF-8 is replaced, never fatal: a stopped reader would fill the
//! pipe and hang the child), copied to an optional log file, kept as a tail for error messages,
//! and handed to a callback (progress parsing).

pub mod memory;
pub mod signals;

use std::collections::VecDeque;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{ExitStatus, Stdio};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::sync::watch;

pub use signals::{CancelSource, wait_cancelled};

/// The cores this process may use: the default thread count of every stage, and what `batch`
/// splits between its jobs.
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Why a run was stopped from outside.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CancelReason {
    Interrupt,
    Timeout,
}

impl std::fmt::Display for CancelReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            CancelReason::Interrupt => "Ctrl-C / SIGINT",
            CancelReason::Timeout => "timeout",
        })
    }
}

/// A cancellation signal shared by the children of one run: `None` while running.
pub type Cancel = watch::Receiver<Option<CancelReason>>;

/// Which stream a line came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    Stdout,
    Stderr,
}

/// What went wrong around a child (its own non-zero exit is not an error here: see
/// [`Finished::success`]).
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    #[error("cannot run `{program}`: {source}")]
    Spawn { program: String, source: std::io::Error },
    #[error("writing the log {}: {source}", path.display())]
    Log { path: PathBuf, source: std::io::Error },
    #[error("interrupted ({reason}); the process group of `{program}` was killed")]
    Cancelled { program: String, reason: CancelReason },
    #[error("waiting for `{program}`: {source}")]
    Wait { program: String, source: std::io::Error },
}

/// One child process to run.
#[derive(Clone, Debug)]
pub struct Spec {
    pub program: PathBuf,
    pub args: Vec<OsString>,
    pub cwd: Option<PathBuf>,
    pub env: Vec<(OsString, OsString)>,
    /// Both streams' lines go here (created fresh), after a header with the command line.
    pub log: Option<PathBuf>,
    /// Keep stdout as bytes in [`Finished::stdout`] instead of reading it as lines.
    pub capture_stdout: bool,
    /// First signal to the group on cancellation (SIGKILL follows after `grace`). A child
    /// `vq3d-colmap` gets SIGINT, so that it stops its own children and cleans up.
    pub stop_signal: i32,
    pub grace: Duration,
    /// Delivered by the kernel to the child when this process dies (`PR_SET_PDEATHSIG`).
    pub death_signal: i32,
    /// How many of the last lines to keep for [`Finished::tail`].
    pub tail_lines: usize,
    /// Names the child in its log's header (`# stage NAME pid N`).
    pub label: Option<String>,
}

impl Spec {
    pub fn new(program: impl Into<PathBuf>) -> Self {
        Self {
            program: program.into(),
            args: Vec::new(),
            cwd: None,
            // Headless: COLMAP's Qt must never look for a display.
            env: vec![("QT_QPA_PLATFORM".into(), "offscreen".into())],
            log: None,
            capture_stdout: false,
            stop_signal: libc::SIGTERM,
            grace: Duration::from_secs(2),
            death_signal: libc::SIGKILL,
            tail_lines: 40,
            label: None,
        }
    }

    pub fn arg(mut self, a: impl Into<OsString>) -> Self {
        self.args.push(a.into());
        self
    }

    pub fn args<I, S>(mut self, args: I) -> Self
    where
        I: IntoIterator<Item = S>,
        S: Into<OsString>,
    {
        self.args.extend(args.into_iter().map(Into::into));
        self
    }

    pub fn env(mut self, k: impl Into<OsString>, v: impl Into<OsString>) -> Self {
        self.env.push((k.into(), v.into()));
        self
    }

    pub fn cwd(mut self, dir: impl Into<PathBuf>) -> Self {
        self.cwd = Some(dir.into());
        self
    }

    pub fn log(mut self, path: impl Into<PathBuf>) -> Self {
        self.log = Some(path.into());
        self
    }

    pub fn label(mut self, name: impl Into<String>) -> Self {
        self.label = Some(name.into());
        self
    }

    pub fn capture_stdout(mut self) -> Self {
        self.capture_stdout = true;
        self
    }

    /// Settings for a child `vq3d-colmap`: SIGINT on cancel and SIGTERM on our death, both of
    /// which it handles by stopping its own children and removing its staging folders.
    pub fn orchestrator_child(mut self) -> Self {
        self.stop_signal = libc::SIGINT;
        self.death_signal = libc::SIGTERM;
        self.grace = Duration::from_secs(10);
        self
    }

    /// The command line, shell-quoted where needed (for logs and reports).
    pub fn command_line(&self) -> String {
        let mut v = vec![self.program.display().to_string()];
        v.extend(self.args.iter().map(|a| a.to_string_lossy().into_owned()));
        shell_join(&v)
    }
}

/// A child that ran to its end.
#[derive(Clone, Debug)]
pub struct Finished {
    pub pid: u32,
    pub status: ExitStatus,
    pub wall_s: f64,
    /// The last [`Spec::tail_lines`] lines of both streams (captured stdout excluded).
    pub tail: Vec<String>,
    /// Stdout's bytes with [`Spec::capture_stdout`], else empty.
    pub stdout: Vec<u8>,
    /// The peak resident set in bytes of the child and its descendants ([`memory::tree_rss`],
    /// sampled every 20 ms while it ran; a child killed between two samples may have grown a
    /// little further).
    pub peak_rss_bytes: Option<u64>,
    /// Writing the log failed (a full disk) while the child went on (see
    /// [`run_keeping_log_errors`]; [`run`] returns [`ProcessError::Log`] for a child that
    /// succeeded).
    pub log_error: Option<String>,
}

impl Finished {
    pub fn success(&self) -> bool {
        self.status.success()
    }

    /// `exit code 3` / `killed by signal 6`.
    pub fn describe_status(&self) -> String {
        describe_status(&self.status)
    }

    /// The signal that ended the child, if one did.
    pub fn signal(&self) -> Option<i32> {
        std::os::unix::process::ExitStatusExt::signal(&self.status)
    }

    /// The last `n` non-empty lines, joined.
    pub fn tail_text(&self, n: usize) -> String {
        let lines: Vec<&str> = self.tail.iter().map(String::as_str).filter(|l| !l.trim().is_empty()).collect();
        lines[lines.len().saturating_sub(n)..].join("\n")
    }
}

/// Kills the whole process group of a child unless disarmed (the child was reaped and its
/// group cleaned up).
struct GroupGuard {
    pgid: i32,
    armed: bool,
}

impl GroupGuard {
    fn signal(&self, sig: i32) {
        if self.pgid > 0 {
            // SAFETY: kill(2) has no memory effects; a negative pid addresses the process group
            // that `process_group(0)` made with the child's pid as its id.
            unsafe {
                libc::kill(-self.pgid, sig);
            }
        }
    }
}

impl Drop for GroupGuard {
    fn drop(&mut self) {
        if self.armed {
            self.signal(libc::SIGKILL);
        }
    }
}

/// The tokio command for a spec: own process group, parent-death signal, no stdin.
fn command(spec: &Spec) -> tokio::process::Command {
    let mut cmd = tokio::process::Command::new(&spec.program);
    cmd.args(&spec.args)
        .envs(spec.env.iter().map(|(k, v)| (k, v)))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .process_group(0)
        .kill_on_drop(true);
    if let Some(d) = &spec.cwd {
        cmd.current_dir(d);
    }
    let parent = std::process::id() as libc::pid_t;
    let death_signal = spec.death_signal;
    // SAFETY: the closure runs in the forked child before exec and calls only async-signal-safe
    // functions (prctl, getppid, _exit), touching no memory shared with the parent. The
    // getppid check closes the race where we die between fork and prctl: the child would then
    // already belong to init and never get the signal. Note that the kernel sends the signal
    // when the *thread* that forked exits; children are spawned from tokio's runtime threads,
    // which live as long as the runtime (never from a `spawn_blocking` thread).
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, death_signal as libc::c_ulong, 0, 0, 0) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if libc::getppid() != parent {
                libc::_exit(128 + death_signal);
            }
            Ok(())
        });
    }
    cmd
}

/// Reads a stream line by line into the channel (lossy UTF-8, `\r` stripped).
fn forward_lines<R>(
    r: R,
    which: Stream,
    tx: tokio::sync::mpsc::UnboundedSender<(Stream, String)>,
) -> tokio::task::JoinHandle<()>
where
    R: tokio::io::AsyncRead + Unpin + Send + 'static,
{
    tokio::spawn(async move {
        let mut r = BufReader::new(r);
        let mut buf = Vec::new();
        loop {
            buf.clear();
            match r.read_until(b'\n', &mut buf).await {
                Ok(0) | Err(_) => break,
                Ok(_) => {
                    let line = String::from_utf8_lossy(&buf);
                    let line = line.trim_end_matches(['\n', '\r']).to_string();
                    if tx.send((which, line)).is_err() {
                        break;
                    }
                }
            }
        }
    })
}

/// Runs a child to its end (or until `cancel` fires, which kills its group and returns
/// [`ProcessError::Cancelled`]). `on_line` sees every line as it arrives. A log that could not
/// be written is an error when the child succeeded (see [`run_keeping_log_errors`]).
pub async fn run(
    spec: &Spec,
    cancel: Option<&mut Cancel>,
    on_line: impl FnMut(Stream, &str),
) -> Result<Finished, ProcessError> {
    let (done, log_error) = run_inner(spec, cancel, on_line).await?;
    match log_error {
        Some(e) if done.success() => Err(e),
        _ => Ok(done),
    }
}

/// [`run`], but a log that could not be written (a full disk) is only noted in
/// [`Finished::log_error`]: the caller judges the child by its tail, which is kept in memory.
pub async fn run_keeping_log_errors(
    spec: &Spec,
    cancel: Option<&mut Cancel>,
    on_line: impl FnMut(Stream, &str),
) -> Result<Finished, ProcessError> {
    run_inner(spec, cancel, on_line).await.map(|(done, _)| done)
}

async fn run_inner(
    spec: &Spec,
    mut cancel: Option<&mut Cancel>,
    mut on_line: impl FnMut(Stream, &str),
) -> Result<(Finished, Option<ProcessError>), ProcessError> {
    let program = spec.program.display().to_string();
    let cancelled = |reason| ProcessError::Cancelled { program: program.clone(), reason };
    if let Some(r) = cancel.as_ref().and_then(|c| *c.borrow()) {
        return Err(cancelled(r));
    }
    let mut log = match &spec.log {
        Some(p) => {
            let log_err = |source| ProcessError::Log { path: p.clone(), source };
            if let Some(dir) = p.parent() {
                tokio::fs::create_dir_all(dir).await.map_err(log_err)?;
            }
            Some((tokio::fs::File::create(p).await.map_err(log_err)?, p.clone()))
        }
        None => None,
    };
    let start = Instant::now();
    let mut child = command(spec).spawn().map_err(|source| ProcessError::Spawn { program: program.clone(), source })?;
    let pid = child.id().unwrap_or(0);
    let mut guard = GroupGuard { pgid: pid as i32, armed: pid != 0 };
    let label = spec.label.as_ref().map(|l| format!("stage {l} ")).unwrap_or_default();
    // A log that cannot be written (a full disk) must not kill the child: it is closed, the
    // error kept, and the child's own failure (or, if it succeeds, the log's) reported.
    let mut log_error: Option<ProcessError> = None;
    let header = format!("# {label}pid {pid}\n# {}\n", spec.command_line());
    log_line(&mut log, &mut log_error, &header).await;
    let mut peak_rss = memory::peak_rss(pid);
    let mut sample = tokio::time::interval(Duration::from_millis(20));
    sample.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);

    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
    let mut readers = Vec::new();
    let captured = if spec.capture_stdout {
        child.stdout.take().map(|mut s| {
            tokio::spawn(async move {
                let mut v = Vec::new();
                let _ = s.read_to_end(&mut v).await;
                v
            })
        })
    } else {
        readers.extend(child.stdout.take().map(|s| forward_lines(s, Stream::Stdout, tx.clone())));
        None
    };
    readers.extend(child.stderr.take().map(|s| forward_lines(s, Stream::Stderr, tx.clone())));
    drop(tx);

    let mut tail: VecDeque<String> = VecDeque::with_capacity(spec.tail_lines + 1);
    let mut status = None;
    let mut lines_open = true;
    let mut cancel_live = cancel.is_some();
    let mut stopped = None;
    while status.is_none() || lines_open {
        tokio::select! {
            msg = rx.recv(), if lines_open => match msg {
                Some((which, line)) => {
                    log_line(&mut log, &mut log_error, &format!("{line}\n")).await;
                    on_line(which, &line);
                    if spec.tail_lines > 0 {
                        if tail.len() == spec.tail_lines {
                            tail.pop_front();
                        }
                        tail.push_back(line);
                    }
                }
                None => lines_open = false,
            },
            _ = sample.tick(), if status.is_none() => {
                if let Some(b) = memory::tree_rss(pid) {
                    peak_rss = Some(peak_rss.map_or(b, |p| p.max(b)));
                }
            }
            st = child.wait(), if status.is_none() => {
                let st = st.map_err(|source| ProcessError::Wait { program: program.clone(), source })?;
                // The leader is gone: anything it left in its group goes too.
                guard.signal(libc::SIGKILL);
                guard.armed = false;
                status = Some(st);
            }
            changed = async { cancel.as_mut().expect("cancel_live implies a receiver").changed().await },
                if cancel_live && status.is_none() => {
                match changed {
                    Ok(()) => {
                        let reason = cancel.as_ref().and_then(|c| *c.borrow());
                        if let Some(r) = reason {
                            stopped = Some(r);
                            guard.signal(spec.stop_signal);
                            if tokio::time::timeout(spec.grace, child.wait()).await.is_err() {
                                guard.signal(libc::SIGKILL);
                                let _ = child.wait().await;
                            }
                            guard.signal(libc::SIGKILL);
                            guard.armed = false;
                            break;
                        }
                    }
                    // Sender gone: nothing can cancel this child any more.
                    Err(_) => cancel_live = false,
                }
            }
        }
    }
    for h in readers {
        h.abort();
    }
    let wall_s = start.elapsed().as_secs_f64();
    if let Some(reason) = stopped {
        let _ = write_log(&mut log, &format!("# interrupted: {reason}\n")).await;
        return Err(cancelled(reason));
    }
    let status = status.expect("the loop ends with a status unless cancelled");
    log_line(&mut log, &mut log_error, &format!("# exit: {} after {wall_s:.2} s\n", describe_status(&status))).await;
    if let Some((f, p)) = log.as_mut()
        && let Err(source) = f.flush().await
    {
        log_error.get_or_insert(ProcessError::Log { path: p.clone(), source });
    }
    let stdout = match captured {
        Some(h) => h.await.unwrap_or_default(),
        None => Vec::new(),
    };
    let log_text = log_error.as_ref().map(|e| e.to_string());
    let done =
        Finished { pid, status, wall_s, tail: tail.into(), stdout, peak_rss_bytes: peak_rss, log_error: log_text };
    Ok((done, log_error))
}

/// Runs a short command for its output (`colmap -h`, `ffprobe`, `ffmpeg -version`): stdout
/// captured, stderr kept as the tail.
pub async fn output(spec: Spec) -> Result<Finished, ProcessError> {
    run(&spec.capture_stdout(), None, |_, _| {}).await
}

/// Writes to the log unless it failed before; the first failure closes it and is kept.
async fn log_line(log: &mut Option<(tokio::fs::File, PathBuf)>, error: &mut Option<ProcessError>, text: &str) {
    if let Err(e) = write_log(log, text).await {
        *log = None;
        error.get_or_insert(e);
    }
}

async fn write_log(log: &mut Option<(tokio::fs::File, PathBuf)>, text: &str) -> Result<(), ProcessError> {
    if let Some((f, p)) = log.as_mut() {
        f.write_all(text.as_bytes()).await.map_err(|source| ProcessError::Log { path: p.clone(), source })?;
    }
    Ok(())
}

/// `exit code 3` / `killed by signal 6`.
pub fn describe_status(st: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (st.code(), st.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => st.to_string(),
    }
}

/// Joins arguments into one shell-readable line (quoting only where needed).
pub fn shell_join(argv: &[String]) -> String {
    argv.iter().map(|a| shell_quote(a)).collect::<Vec<_>>().join(" ")
}

/// One argument, quoted for a POSIX shell only where needed.
pub fn shell_quote(a: &str) -> String {
    if !a.is_empty() && a.chars().all(|c| c.is_ascii_alphanumeric() || "-_./=:,+".contains(c)) {
        a.to_string()
    } else {
        format!("'{}'", a.replace('\'', r"'\''"))
    }
}

/// The last `n` non-empty lines of a text file (for error messages about a finished child).
pub fn file_tail(p: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(p).unwrap_or_default();
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sh(script: &str) -> Spec {
        Spec::new("sh").arg("-c").arg(script)
    }

    #[tokio::test]
    async fn lines_reach_log_tail_and_callback_and_stdout_can_be_captured() {
        let d = tempfile::tempdir().unwrap();
        let log = d.path().join("logs/x.log");
        let mut seen = Vec::new();
        let f = run(&sh("echo one; echo two >&2; printf 'bad \\377 utf8\\n'; exit 3").log(&log), None, |w, l| {
            seen.push((w, l.to_string()))
        })
        .await
        .unwrap();
        assert!(!f.success());
        assert_eq!(f.describe_status(), "exit code 3");
        assert_eq!(f.tail.len(), 3, "{:?}", f.tail);
        assert!(seen.contains(&(Stream::Stdout, "one".into())) && seen.contains(&(Stream::Stderr, "two".into())));
        let text = std::fs::read_to_string(&log).unwrap();
        assert!(text.contains("one\n") && text.contains("two\n") && text.contains("# exit: exit code 3"), "{text}");
        let out = output(sh("printf '{\"a\": 1}'; echo err >&2")).await.unwrap();
        assert_eq!(out.stdout, b"{\"a\": 1}");
        assert_eq!(out.tail, vec!["err".to_string()]);
    }

    #[tokio::test]
    async fn cancel_kills_the_whole_group() {
        let d = tempfile::tempdir().unwrap();
        let pidfile = d.path().join("grandchild.pid");
        let (src, mut cancel) = CancelSource::new();
        let script = format!("sleep 300 & echo $! > {}; wait", pidfile.display());
        let spec = sh(&script);
        let task = async { run(&spec, Some(&mut cancel), |_, _| {}).await };
        let stopper = async {
            while !pidfile.is_file() || std::fs::read_to_string(&pidfile).unwrap().trim().is_empty() {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            src.cancel(CancelReason::Timeout);
        };
        let (res, ()) = tokio::join!(task, stopper);
        assert!(matches!(res, Err(ProcessError::Cancelled { reason: CancelReason::Timeout, .. })), "{res:?}");
        let pid: i32 = std::fs::read_to_string(&pidfile).unwrap().trim().parse().unwrap();
        // The grandchild was in the group: it is gone (or a zombie about to be reaped by init).
        let alive = || {
            std::fs::read_to_string(format!("/proc/{pid}/stat"))
                .map(|s| s.split_whitespace().nth(2).is_none_or(|st| st != "Z"))
                .unwrap_or(false)
        };
        for _ in 0..100 {
            if !alive() {
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        assert!(!alive(), "grandchild {pid} survived the cancellation");
    }

    #[tokio::test]
    async fn the_peak_resident_set_of_a_child_is_sampled_while_it_runs() {
        // The leader is a shell; its child holds the memory.
        let script = "python3 -c 'b = bytearray(40 << 20); import time; time.sleep(0.3)'; true";
        let f = run(&sh(script), None, |_, _| {}).await.unwrap();
        assert!(f.success(), "{:?}", f.tail);
        let peak = f.peak_rss_bytes.unwrap();
        assert!(peak > 40 << 20, "peak {peak}");
    }

    #[test]
    fn quoting() {
        assert_eq!(shell_join(&["a".into(), "b c".into(), "it's".into()]), r"a 'b c' 'it'\''s'");
    }
}
