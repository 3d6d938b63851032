//! Ego4D's own file formats, shared by the pipeline and by scoring: the VQ clip metadata and
//! its frame numbering ([`clip`]) and the per-scan intrinsics `scan_to_intrinsics.json`
//! ([`intrinsics`]). The npy pose pair is one of the pose formats
//! ([`crate::poses::formats::npy`]), next to the other pose files it is read with.

pub mod clip;
pub mod intrinsics;
