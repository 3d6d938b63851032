//! Ego4D VQ3D: formats, localization, metrics.
//!
//! - [`annotations`]: the VQ3D annotation / results layout, boxes, the annotation ↔ world turn.
//! - [`metrics`]: Succ, Succ*, L2, angle, QwP under Ego4D's and the method authors' conventions.
//! - [`tracks`]: VQ2D queries, annotations, predictions and the VQ2D → VQ3D mapping, joined.
//! - [`depth`]: DPT `.pfm` (millimetres) and `.npy` (metres) depth maps.
//! - [`intrinsics`]: a COLMAP camera or Ego4D's per-scan fisheye intrinsics.
//! - [`localize`]: the 3D position of each query object from poses, tracks and depth.
//! - [`reasons`]: why a query has no full answer (`localize_reasons`).

pub mod annotations;
pub mod depth;
pub mod intrinsics;
pub mod localize;
pub mod metrics;
pub mod reasons;
pub mod tracks;
