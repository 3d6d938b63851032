//! Pipelines over COLMAP: frame extraction, `reconstruct` (stages, resume manifest), `batch`.

pub mod batch;
pub mod chunked;
pub mod error;
pub mod failure;
pub mod frames;
pub mod intrinsics;
pub mod limits;
pub mod lock;
pub mod reconstruct;
pub mod retrieve;
pub mod sharpness;
pub mod space;
