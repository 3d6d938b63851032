//! Small file helpers shared by every reader and writer: the error of reading one input file
//! ([`FileError`]: which file, and the I/O error or what in it was not as expected), and
//! atomic writes (temporary file in the same folder, then rename) so that an interrupted or
//! failed run never leaves a half-written output.

use std::io::Write;
use std::path::{Path, PathBuf};

/// Reading an input file failed: the file could not be read, or its content is not what was
/// expected (the message says which record and what was expected).
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {msg}")]
    Format { path: PathBuf, msg: String },
}

impl FileError {
    /// For `map_err` on an I/O result about `path`.
    pub fn io(path: &Path) -> impl FnOnce(std::io::Error) -> FileError + '_ {
        move |source| FileError::Io { path: path.to_path_buf(), source }
    }

    pub fn format(path: &Path, msg: impl Into<String>) -> FileError {
        FileError::Format { path: path.to_path_buf(), msg: msg.into() }
    }
}

/// Writes `path` atomically: `f` fills a temporary file next to it, which is renamed over
/// `path` only when `f` succeeds.
pub fn write_atomic<F>(path: &Path, f: F) -> std::io::Result<()>
where
    F: FnOnce(&mut std::io::BufWriter<&mut std::fs::File>) -> std::io::Result<()>,
{
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir)?;
    // tempfile creates 0600 files; outputs get the mode a plain `File::create` would (0666
    // less the umask), so that a report written in a container is readable from the host.
    let mut tmp = tempfile::Builder::new()
        .prefix(".tmp-")
        .permissions(std::os::unix::fs::PermissionsExt::from_mode(0o666))
        .tempfile_in(dir)?;
    {
        let mut w = std::io::BufWriter::new(tmp.as_file_mut());
        f(&mut w)?;
        w.flush()?;
    }
    tmp.as_file().sync_all().ok();
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

/// Atomically writes bytes.
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic(path, |w| w.write_all(bytes))
}

/// Atomically writes pretty JSON.
pub fn write_json_atomic<T: serde::Serialize>(path: &Path, value: &T) -> std::io::Result<()> {
    write_atomic(path, |w| {
        serde_json::to_writer_pretty(&mut *w, value).map_err(std::io::Error::other)?;
        w.write_all(b"\n")
    })
}

/// Creates a fresh temporary sibling directory for `final_dir`; call [`commit_dir`] to move it
/// into place once it is complete.
pub fn staging_dir(final_dir: &Path) -> std::io::Result<PathBuf> {
    let parent = final_dir.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent)?;
    let name = final_dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = tempfile::Builder::new().prefix(&format!(".{name}.tmp-")).tempdir_in(parent)?;
    Ok(tmp.keep())
}

/// Replaces `final_dir` with the completed `staging` directory.
pub fn commit_dir(staging: &Path, final_dir: &Path) -> std::io::Result<()> {
    if final_dir.exists() {
        std::fs::remove_dir_all(final_dir)?;
    }
    std::fs::rename(staging, final_dir)
}

/// `skip_serializing_if` for counts that are left out of a report when zero.
pub(crate) fn is_zero(n: &usize) -> bool {
    *n == 0
}

#[cfg(test)]
mod tests {
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn atomic_writes_get_the_mode_of_a_plain_create() {
        let d = tempfile::tempdir().unwrap();
        let (a, b) = (d.path().join("a.json"), d.path().join("b.json"));
        super::write_bytes_atomic(&a, b"{}").unwrap();
        std::fs::write(&b, b"{}").unwrap();
        let mode = |p: &std::path::Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&a), mode(&b));
        assert_eq!(std::fs::read(&a).unwrap(), b"{}");
    }
}
