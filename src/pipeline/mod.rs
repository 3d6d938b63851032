//! Pipelines over COLMAP: frame extraction, `reconstruct` (stages, resume manifest), `batch`.
