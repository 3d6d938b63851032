//! The one fingerprint scheme: SHA-256 over tagged, length-prefixed fields. `reconstruct`'s
//! resume manifest and `batch`'s stage records both use it (a stage whose fingerprint is
//! unchanged is not run again); the encoding must stay as it is, or every stored fingerprint
//! stops matching and every stage reruns once.

use sha2::{Digest, Sha256};

/// Incremental SHA-256 over tagged fields (each field length-prefixed, so that field
/// boundaries cannot be confused).
#[derive(Clone, Default)]
pub struct Fingerprint(Sha256);

impl Fingerprint {
    pub fn new(tag: &str) -> Self {
        let mut f = Self(Sha256::new());
        f.field(tag);
        f
    }

    pub fn field(&mut self, s: &str) -> &mut Self {
        self.field_bytes(s.as_bytes())
    }

    /// A field of raw bytes (an OS string), encoded exactly like a text field.
    pub fn field_bytes(&mut self, b: &[u8]) -> &mut Self {
        self.0.update((b.len() as u64).to_le_bytes());
        self.0.update(b);
        self
    }

    pub fn finish(self) -> String {
        self.0.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingerprints_separate_fields() {
        let a = {
            let mut f = Fingerprint::new("x");
            f.field("ab").field("c");
            f.finish()
        };
        let b = {
            let mut f = Fingerprint::new("x");
            f.field("a").field("bc");
            f.finish()
        };
        assert_ne!(a, b);
        assert_eq!(a.len(), 64);
    }

    /// The encoding stored manifests depend on, against Python's hashlib over the same bytes
    /// (`u64` little-endian length, then the bytes, per field).
    #[test]
    fn encoding_is_stable() {
        let mut f = Fingerprint::new("mapper");
        f.field("--Mapper.ba_refine_focal_length").field_bytes(b"0");
        assert_eq!(f.finish(), "db36133fc1116e06fe07bcb2822c3797bcf258a100e002489cb0c2ba174701a7");
    }
}
