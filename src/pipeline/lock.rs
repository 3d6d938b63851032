//! One run per workspace: an advisory `flock` on `WS/.lock`, held for the whole run and released
//! by the kernel when the process ends, however it ends. A second `reconstruct`, `intrinsics` or
//! batch clip on a locked workspace fails at once, naming the holder, and touches nothing else.
//! The file itself stays (a stale file from a dead process never blocks: only a live holder's
//! lock does); it records who holds it so that the refusal can say so.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

pub const LOCK_FILE: &str = ".lock";

#[derive(Debug, thiserror::Error)]
pub enum LockError {
    #[error(
        "workspace {} is in use by another run ({holder}); wait for it to finish or stop it, or choose another workspace",
        ws.display()
    )]
    Held { ws: PathBuf, holder: String },
    #[error("workspace {}: cannot lock {}: {source}", ws.display(), path.display())]
    Io { ws: PathBuf, path: PathBuf, source: std::io::Error },
}

/// A held workspace lock; dropping it releases the lock.
#[derive(Debug)]
pub struct WorkspaceLock {
    _file: File,
    pub path: PathBuf,
}

/// Locks `ws` (created if missing) for this process, or says who holds it.
pub fn lock_workspace(ws: &Path, what: &str) -> Result<WorkspaceLock, LockError> {
    let path = ws.join(LOCK_FILE);
    let io = |source| LockError::Io { ws: ws.to_path_buf(), path: path.clone(), source };
    std::fs::create_dir_all(ws).map_err(io)?;
    let mut file = OpenOptions::new().read(true).write(true).create(true).truncate(false).open(&path).map_err(io)?;
    match file.try_lock() {
        Ok(()) => {}
        Err(TryLockError::WouldBlock) => {
            let mut text = String::new();
            let _ = file.read_to_string(&mut text);
            let holder = text.trim();
            let holder = if holder.is_empty() { "a process that has not yet written its name" } else { holder };
            return Err(LockError::Held { ws: ws.to_path_buf(), holder: holder.to_string() });
        }
        Err(TryLockError::Error(e)) => return Err(io(e)),
    }
    // Ours: say who we are for whoever is refused next.
    let started = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default();
    let info = format!("{what}, pid {} on host {}, started at unix time {started}\n", std::process::id(), host.trim());
    file.set_len(0).map_err(io)?;
    file.rewind().map_err(io)?;
    file.write_all(info.as_bytes()).map_err(io)?;
    Ok(WorkspaceLock { _file: file, path })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_is_refused_naming_the_holder_and_released_on_drop() {
        let d = tempfile::tempdir().unwrap();
        let ws = d.path().join("ws");
        let first = lock_workspace(&ws, "reconstruct").unwrap();
        let e = lock_workspace(&ws, "reconstruct").unwrap_err().to_string();
        assert!(e.contains(&format!("pid {}", std::process::id())) && e.contains("in use"), "{e}");
        drop(first);
        // A lock file left behind by a finished holder never blocks.
        assert!(ws.join(LOCK_FILE).is_file());
        lock_workspace(&ws, "reconstruct").unwrap();
    }
}
