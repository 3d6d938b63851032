//! Errors of the model readers and writers. Each names the file, where in it (byte offset or
//! line), the record (kind, index in the file, id when known) and what was expected.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A record that cannot be parsed or is not valid.
    #[error("{}: {location}, {record}: {message}", path.display())]
    Invalid { path: PathBuf, location: String, record: String, message: String },
    /// The folder holds no (complete) COLMAP model.
    #[error("{}: {message}", path.display())]
    NotAModel { path: PathBuf, message: String },
    /// The reconstruction given to a writer cannot be written in this format.
    #[error("cannot write {}: {record}: {message}", path.display())]
    Unwritable { path: PathBuf, record: String, message: String },
}

impl ModelError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        ModelError::Io { path: path.into(), source }
    }
}
