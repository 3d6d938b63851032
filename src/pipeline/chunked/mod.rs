//! Chunked mapping for long clips: the frame order is cut into overlapping windows, each window
//! is mapped by its own `colmap mapper --image_list_path` run over a copy of its frames' rows of
//! the clip's one database (so every window shares image ids and keypoints), and the windows'
//! sub-models are merged natively ([`merge`]) and refined by one `colmap bundle_adjuster` per
//! merged model. With `--engine pycolmap` each window is pycolmap's incremental mapping and the
//! final adjustment is pycolmap's ([`crate::engine::Backend`]).
//!
//! Why: COLMAP 3.8's incremental mapper grows about as n^1.9 in the frames of one model (its
//! global bundle adjustments), so many small mappers and one final adjustment cost far less
//! than one mapper over a 2,400-frame clip.
//!
//! [`windows`] cuts the order; [`continuity`] drops frames a window misplaced; [`leftovers`]
//! registers the frames no window placed into the merged models; [`remap`] maps a keyframe
//! window again over every frame where its pieces disagree with a neighbour's; [`adjust`] is the
//! final adjustment of one merged model; [`queue`] runs windows, leftovers and adjustments
//! `--parallel-chunks` at a time; `stage` runs
//! windows, merge and adjustment inside
//! `reconstruct` (resumable per window, also one window at a time for a Slurm array).

pub mod adjust;
pub mod camera;
pub mod continuity;
pub mod heuristics;
pub mod leftovers;
pub mod merge;
pub mod merge_points;
pub mod merge_step;
pub mod queue;
pub mod remap;
pub mod scale;
pub mod stage;
pub mod window_map;
pub mod windows;

pub use windows::{ChunkOptions, WINDOW_INIT_MIN_TRI_ANGLE_DEG, Window, windows};
