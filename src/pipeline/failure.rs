//! Why a stage failed, in words a user can act on: the cause (a full disk, a child killed by a
//! signal — with its peak memory against the limit —, a timeout, a cancellation, an exit
//! status), the child's own last error line, and what to do. `report.json` records it as
//! `cause` beside `failed_stage` and `error`; the CLI prints [`Failure::one_line`].
//!
//! A full disk is recognised from our own writes (`ENOSPC` / `EDQUOT` anywhere in the error's
//! source chain) and from the child's log tail (`database or disk is full` is SQLite's,
//! `No space left on device` the C library's); its record carries the space left on the
//! workspace's filesystem and the workspace's own size, so that the user sees how much to free.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::colmap::runner::RunnerError;
use crate::process::CancelReason;
use crate::process::memory::{self, human_bytes};

use super::reconstruct::ReconstructError;

/// What kind of failure it was.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CauseKind {
    DiskFull,
    /// The space check refused to start: the filesystem has less free than the estimate.
    NotEnoughSpace,
    /// Ended by a signal that we did not send (SIGKILL from the kernel's OOM killer, or from
    /// someone else).
    Killed,
    Timeout,
    Cancelled,
    /// The child exited with a non-zero code for a reason of its own.
    ExitStatus,
    #[default]
    Error,
}

/// `report.json`'s `cause`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Failure {
    pub kind: CauseKind,
    /// The stage that failed (a window of chunked mapping is named too: `mapper (chunk_002)`).
    pub stage: String,
    /// One phrase: `disk full: 12 kB free …`, `killed by signal 9 (SIGKILL) …`.
    pub summary: String,
    /// What to do about it.
    pub hint: String,
    /// The child's own last error line (COLMAP's `Check failed`, SQLite's error, a Python
    /// exception), or our own error's first line.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub child_error: Option<String>,
    /// `exit code 1` / `killed by signal 9`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub status: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub signal: Option<i32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub peak_rss_bytes: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub memory_limit_bytes: Option<u64>,
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub likely_out_of_memory: bool,
    /// With a full disk: what is left for us on the workspace's filesystem, and the workspace.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub free_bytes: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub workspace_bytes: Option<u64>,
    /// With the space check's refusal: what the run was estimated to need.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub need_bytes: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub log: Option<PathBuf>,
}

impl Failure {
    /// `stage feature_extractor failed: disk full: … — SQLite error …; free space …`.
    pub fn one_line(&self) -> String {
        let mut s = format!("stage {} failed: {}", self.stage, self.summary);
        if let Some(c) = &self.child_error {
            s.push_str(&format!(" [{}]", c.trim()));
        }
        if let Some(l) = &self.log {
            s.push_str(&format!(" (log {})", l.display()));
        }
        s.push_str(&format!("; {}", self.hint));
        s.replace('\n', " ")
    }
}

/// Phrases of a full disk in a child's output or an error's text.
const DISK_FULL: &[&str] = &["database or disk is full", "No space left on device", "Disk quota exceeded"];

/// Whether any `std::io::Error` in the chain is ENOSPC / EDQUOT.
fn io_disk_full(e: &(dyn std::error::Error + 'static)) -> bool {
    let mut cur: Option<&(dyn std::error::Error + 'static)> = Some(e);
    while let Some(c) = cur {
        if let Some(io) = c.downcast_ref::<std::io::Error>()
            && (matches!(io.raw_os_error(), Some(libc::ENOSPC) | Some(libc::EDQUOT))
                || io.kind() == std::io::ErrorKind::StorageFull)
        {
            return true;
        }
        cur = c.source();
    }
    false
}

/// Whether a text (a log tail, an error message) says the disk is full.
pub fn says_disk_full(text: &str) -> bool {
    DISK_FULL.iter().any(|p| text.contains(p)) || text.contains("os error 28") || text.contains("os error 122")
}

/// The child's own last error line in a tail: COLMAP's `Check failed` or `ERROR:`, SQLite's
/// message, a Python exception (`SomethingError: …`); None when no line reads as an error.
pub fn last_error_line(tail: &str) -> Option<String> {
    let lines: Vec<&str> = tail.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with("# ")).collect();
    let marks =
        ["Check failed", "SQLite error", "ERROR", "Error", "error:", "Exception", "No space left", "disk is full"];
    lines.iter().rev().find(|l| marks.iter().any(|m| l.contains(m))).map(|l| l.chars().take(300).collect())
}

/// Bytes available to us on the filesystem holding `path` (its nearest existing ancestor).
pub fn free_bytes(path: &Path) -> Option<u64> {
    let mut p = path.to_path_buf();
    while !p.exists() {
        if !p.pop() {
            return None;
        }
    }
    let c = std::ffi::CString::new(p.as_os_str().as_encoded_bytes()).ok()?;
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: a valid NUL-terminated path and a zeroed out-struct of the right type.
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
        return None;
    }
    Some(st.f_bavail as u64 * st.f_frsize as u64)
}

/// Disk blocks used by everything under `dir` (symbolic links not followed).
pub fn dir_bytes(dir: &Path) -> u64 {
    use std::os::unix::fs::MetadataExt;
    let Ok(rd) = std::fs::read_dir(dir) else { return 0 };
    rd.flatten()
        .map(|e| match e.metadata() {
            Ok(m) if m.is_dir() => dir_bytes(&e.path()),
            Ok(m) => m.blocks() * 512,
            Err(_) => 0,
        })
        .sum()
}

/// The failure record of `e`, which stopped the stage `failed_stage` of the workspace `ws`.
pub fn classify(e: &ReconstructError, failed_stage: Option<&str>, ws: &Path) -> Failure {
    let text = e.to_string();
    let mut f = Failure { stage: failed_stage.unwrap_or("setup").to_string(), ..Default::default() };
    let mut tail_text = None;
    match e {
        ReconstructError::Runner(RunnerError::Failed { stage, status, log, tail, end }) => {
            let crate::colmap::runner::ChildEnd { signal, peak_rss_bytes, log_error } = &**end;
            if failed_stage.is_none_or(|s| s != stage) && !stage.starts_with("chunk_") {
                f.stage = match failed_stage {
                    Some(s) => format!("{s} ({stage})"),
                    None => stage.clone(),
                };
            }
            f.status = Some(status.clone());
            f.signal = *signal;
            f.peak_rss_bytes = *peak_rss_bytes;
            f.log = Some(log.clone());
            // The first line that says the disk is full explains the rest; else the last error.
            f.child_error = tail
                .lines()
                .find(|l| DISK_FULL.iter().any(|p| l.contains(p)))
                .map(|l| l.trim().chars().take(300).collect())
                .or_else(|| last_error_line(tail))
                .or_else(|| log_error.clone());
            let mut t = tail.clone();
            if let Some(l) = log_error {
                t.push('\n');
                t.push_str(l);
            }
            tail_text = Some(t);
            f.kind = if signal.is_some() { CauseKind::Killed } else { CauseKind::ExitStatus };
        }
        ReconstructError::Runner(RunnerError::Cancelled { stage, reason }) => {
            if failed_stage.is_none() {
                f.stage = stage.clone();
            }
            f.kind = match reason {
                CancelReason::Timeout => CauseKind::Timeout,
                CancelReason::Interrupt => CauseKind::Cancelled,
            };
        }
        ReconstructError::Space(s) => {
            f.kind = CauseKind::NotEnoughSpace;
            f.free_bytes = Some(s.free_bytes);
            f.workspace_bytes = Some(dir_bytes(ws));
            f.need_bytes = Some(s.estimate.need_bytes);
            f.summary = format!(
                "not enough space: {} free on the filesystem of {}, the run is estimated to need {}",
                human_bytes(s.free_bytes),
                ws.display(),
                human_bytes(s.estimate.need_bytes)
            );
            f.hint = "free space there or choose a workspace on a larger filesystem (or pass --no-space-check to start anyway); nothing was run".into();
            return f;
        }
        _ => {
            f.child_error = text.lines().next().map(|l| l.chars().take(300).collect());
            // A check after the child (too few images in the database) may be the first to
            // notice what the child's log says: SQLite's inserts failed on a full disk.
            let log = failed_stage.map(|s| ws.join("logs").join(format!("{s}.log")));
            if let Some(log) = log.filter(|l| l.is_file() && !says_disk_full(&text)) {
                let tail = crate::process::file_tail(&log, 40);
                if let Some(line) = tail.lines().find(|l| DISK_FULL.iter().any(|p| l.contains(p))) {
                    f.child_error = Some(line.trim().chars().take(300).collect());
                    f.log = Some(log);
                    tail_text = Some(tail);
                }
            }
        }
    }
    if f.stage == "mapper" {
        f.stage = chunked_part(e, ws).map_or(f.stage, |part| format!("mapper ({part})"));
    }
    let disk_full = io_disk_full(e) || says_disk_full(&text) || tail_text.as_deref().is_some_and(says_disk_full);
    if disk_full && f.kind != CauseKind::Killed {
        f.kind = CauseKind::DiskFull;
    }
    match f.kind {
        CauseKind::DiskFull => {
            f.free_bytes = free_bytes(ws);
            f.workspace_bytes = Some(dir_bytes(ws));
            f.summary = format!(
                "disk full: {} free on the filesystem of {} once the stage's partial output was removed (the workspace holds {})",
                f.free_bytes.map_or("?".into(), human_bytes),
                ws.display(),
                human_bytes(f.workspace_bytes.unwrap_or(0))
            );
            f.hint = "free space there (or give --workspace a larger filesystem), then run the same command again: it resumes after the last finished stage".into();
        }
        CauseKind::Killed => {
            let sig = f.signal.unwrap_or(0);
            f.summary = format!("killed by signal {sig} ({})", signal_name(sig));
            if let Some(peak) = f.peak_rss_bytes {
                f.summary.push_str(&format!(", peak RSS {}", human_bytes(peak)));
            }
            if sig == libc::SIGKILL
                && let Some((limit, from)) = memory::memory_limit()
            {
                f.memory_limit_bytes = Some(limit);
                f.summary.push_str(&format!(" of a {} memory limit ({from})", human_bytes(limit)));
                f.likely_out_of_memory =
                    f.peak_rss_bytes.is_some_and(|p| p as f64 >= memory::NEAR_LIMIT * limit as f64);
            }
            if f.likely_out_of_memory {
                f.summary.push_str(": likely out of memory");
                f.hint = "give the run more memory (a larger node or --mem), or map in windows (--chunk-frames N) or with fewer --threads; then run the same command again: finished stages are kept".into();
            } else {
                f.hint = "something outside vq3d-colmap stopped the child (the kernel's OOM killer, a scheduler, a user); run the same command again: it resumes after the last finished stage".into();
            }
        }
        CauseKind::Timeout => {
            f.summary = "timeout (--timeout)".into();
            f.hint = "raise --timeout and run the same command again: it resumes after the last finished stage".into();
        }
        CauseKind::Cancelled => {
            f.summary = "cancelled (Ctrl-C / SIGINT / SIGTERM)".into();
            f.hint = "run the same command again: it resumes after the last finished stage".into();
        }
        CauseKind::ExitStatus => {
            f.summary = format!("the child failed ({})", f.status.as_deref().unwrap_or("?"));
            f.hint = "see its log; finished stages are kept, so after the fix the same command resumes".into();
        }
        CauseKind::NotEnoughSpace | CauseKind::Error => {
            f.summary = "error".into();
            f.hint = "see the error above; finished stages are kept, so after the fix the same command resumes".into();
        }
    }
    f
}

/// Which part of a chunked mapper stage failed: `window N` (its mapper `chunk_NNN`, or our
/// writing its database), or `merge` when every window under `WS/chunks/` had finished.
fn chunked_part(e: &ReconstructError, ws: &Path) -> Option<String> {
    let window = |n: &str| n.trim_start_matches('0').parse::<usize>().ok().or(Some(0)).map(|i| format!("window {i}"));
    match e {
        ReconstructError::Runner(RunnerError::Failed { stage, .. }) => stage.strip_prefix("chunk_").and_then(window),
        ReconstructError::Stage { message, .. } if message.starts_with("window ") => {
            message["window ".len()..].split(|c: char| !c.is_ascii_digit()).next().and_then(window)
        }
        _ => {
            let dirs: Vec<PathBuf> =
                std::fs::read_dir(ws.join("chunks")).ok()?.flatten().map(|d| d.path()).filter(|p| p.is_dir()).collect();
            (!dirs.is_empty() && dirs.iter().all(|d| d.join("done.json").is_file())).then(|| "merge".to_string())
        }
    }
}

/// After a failure, the windows of chunked mapping that did not finish (no `done.json`) lose
/// what they half-wrote: their staging folders and their database copy. A window another
/// process is mapping (its lock held, a cluster task) is left alone.
pub fn remove_unfinished_windows(ws: &Path) {
    let Ok(rd) = std::fs::read_dir(ws.join("chunks")) else { return };
    for dir in rd.flatten().map(|e| e.path()).filter(|p| p.is_dir()) {
        if dir.join("done.json").is_file() {
            continue;
        }
        let Ok(_lock) = crate::pipeline::lock::lock_workspace(&dir, "cleaning an unfinished window") else { continue };
        let Ok(inner) = std::fs::read_dir(&dir) else { continue };
        for e in inner.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with(".staging") {
                let _ = std::fs::remove_dir_all(e.path());
            } else if name.starts_with("window.db") {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

fn signal_name(sig: i32) -> &'static str {
    match sig {
        libc::SIGKILL => "SIGKILL",
        libc::SIGTERM => "SIGTERM",
        libc::SIGINT => "SIGINT",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGHUP => "SIGHUP",
        _ => "signal",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn failed(tail: &str, signal: Option<i32>, peak: Option<u64>) -> ReconstructError {
        ReconstructError::Runner(RunnerError::Failed {
            stage: "feature_extractor".into(),
            status: "exit code 1".into(),
            log: "/ws/logs/feature_extractor.log".into(),
            tail: tail.into(),
            end: Box::new(crate::colmap::runner::ChildEnd { signal, peak_rss_bytes: peak, log_error: None }),
        })
    }

    #[test]
    fn sqlite_full_in_the_tail_is_a_full_disk_with_the_child_line() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("a"), vec![0u8; 10_000]).unwrap();
        let tail = "Processed file [3/16]\nF1223 22:50:01 database.cc:1190] SQLite error [...]: database or disk is full\n*** Check failure stack trace: ***";
        let f = classify(&failed(tail, None, None), Some("feature_extractor"), d.path());
        assert_eq!(f.kind, CauseKind::DiskFull);
        assert!(f.child_error.as_deref().unwrap().contains("database or disk is full"), "{f:?}");
        assert!(f.free_bytes.is_some() && f.workspace_bytes.unwrap() >= 10_000, "{f:?}");
        let line = f.one_line();
        assert!(line.contains("stage feature_extractor failed: disk full") && !line.contains('\n'), "{line}");
    }

    #[test]
    fn enospc_from_our_write_and_a_kill_and_a_timeout() {
        let d = tempfile::tempdir().unwrap();
        let e = ReconstructError::Workspace {
            path: "/ws/database.db".into(),
            source: std::io::Error::from_raw_os_error(libc::ENOSPC),
        };
        assert_eq!(classify(&e, Some("matcher"), d.path()).kind, CauseKind::DiskFull);
        let k = classify(&failed("Registering image #3 (3)", Some(9), Some(123_000_000)), Some("mapper"), d.path());
        assert_eq!((k.kind, k.signal), (CauseKind::Killed, Some(9)));
        assert!(k.summary.contains("signal 9 (SIGKILL), peak RSS 123.0 MB"), "{}", k.summary);
        assert!(!k.likely_out_of_memory);
        let huge = classify(&failed("", Some(9), Some(u64::MAX / 2)), Some("mapper"), d.path());
        assert!(huge.likely_out_of_memory && huge.summary.contains("likely out of memory"), "{}", huge.summary);
        let t =
            ReconstructError::Runner(RunnerError::Cancelled { stage: "mapper".into(), reason: CancelReason::Timeout });
        assert_eq!(classify(&t, None, d.path()).kind, CauseKind::Timeout);
        // A check after the child finds the database short; the child's log says why.
        std::fs::create_dir_all(d.path().join("logs")).unwrap();
        let log = "Processed file [2/16]\nSQLite error [./src/base/database.cc, line 989]: database or disk is full\n# exit: exit code 0\n";
        std::fs::write(d.path().join("logs/feature_extractor.log"), log).unwrap();
        let short =
            ReconstructError::Stage { stage: "feature_extractor".into(), message: "14 of 16 images missing".into() };
        let s = classify(&short, Some("feature_extractor"), d.path());
        assert_eq!(s.kind, CauseKind::DiskFull, "{s:?}");
        assert!(s.child_error.unwrap().starts_with("SQLite error"));
        let py =
            "Traceback (most recent call last):\n  File \"x.py\", line 3\nValueError: bad option\n# exit: exit code 1";
        assert_eq!(last_error_line(py).as_deref(), Some("ValueError: bad option"));
    }
}
