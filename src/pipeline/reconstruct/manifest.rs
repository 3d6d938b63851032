//! The resume manifest (`WS/manifest.json`): one record per finished stage with the
//! fingerprint (SHA-256) of everything that determines its output. A rerun skips a stage whose
//! fingerprint is unchanged; fingerprints are chained, so a change reruns that stage and every
//! stage after it.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

pub const MANIFEST: &str = "manifest.json";

/// One finished stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageRecord {
    pub fingerprint: String,
    pub command_line: String,
    pub wall_s: f64,
    pub exit_code: Option<i32>,
    /// Seconds since the Unix epoch.
    pub finished_at: u64,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub version: u32,
    pub stages: BTreeMap<String, StageRecord>,
}

impl Manifest {
    /// Reads `WS/manifest.json`; a missing or unreadable manifest means "nothing finished"
    /// (with a warning for the unreadable case), which is always safe.
    pub fn load(ws: &Path) -> Self {
        let path = ws.join(MANIFEST);
        match std::fs::read(&path) {
            Ok(bytes) => match serde_json::from_slice(&bytes) {
                Ok(m) => m,
                Err(e) => {
                    tracing::warn!("ignoring unreadable {}: {e}; every stage will run", path.display());
                    Self::default()
                }
            },
            Err(_) => Self::default(),
        }
    }

    pub fn save(&self, ws: &Path) -> std::io::Result<()> {
        crate::io_util::write_json_atomic(&ws.join(MANIFEST), self)
    }

    /// True when `stage` finished with exactly this fingerprint.
    pub fn is_done(&self, stage: &str, fingerprint: &str) -> bool {
        self.stages.get(stage).is_some_and(|r| r.fingerprint == fingerprint)
    }
}

pub use crate::fingerprint::Fingerprint;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manifest_roundtrip_and_corrupt_file() {
        let d = tempfile::tempdir().unwrap();
        let mut m = Manifest { version: 1, ..Default::default() };
        m.stages.insert(
            "mapper".into(),
            StageRecord {
                fingerprint: "f".into(),
                command_line: "c".into(),
                wall_s: 1.0,
                exit_code: Some(0),
                finished_at: 0,
            },
        );
        m.save(d.path()).unwrap();
        let r = Manifest::load(d.path());
        assert!(r.is_done("mapper", "f") && !r.is_done("mapper", "g") && !r.is_done("matcher", "f"));
        std::fs::write(d.path().join(MANIFEST), b"{not json").unwrap();
        assert!(Manifest::load(d.path()).stages.is_empty());
    }
}
