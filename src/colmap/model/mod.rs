//! COLMAP's sparse model (cameras, images, points3D) as plain Rust values, and its readers and
//! writers for the `.bin` and `.txt` layouts. A `sparse/` folder with sub-models `0`, `1`, … is
//! read as a list of [`Reconstruction`]s.

mod types;
pub use types::*;
