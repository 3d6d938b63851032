//! Entry points shared by the `cargo fuzz` targets in `fuzz/` and the corpus-replay test: each
//! parses arbitrary bytes with one reader. They must return (`Ok` or `Err`), never panic, and
//! never allocate more than the input justifies.

use super::{binary, text};

/// Names of the fuzz targets (one per reader), as in `fuzz/fuzz_targets/<name>.rs`.
pub const TARGETS: [&str; 11] = [
    "model_bin_cameras",
    "model_bin_images",
    "model_bin_points3d",
    "model_bin_rigs",
    "model_bin_frames",
    "model_txt_cameras",
    "model_txt_images",
    "model_txt_points3d",
    "model_txt_rigs",
    "model_txt_frames",
    "database",
];

/// Runs fuzz target `name` on `data`; `Ok(records)` when the input parsed, `Err(message)` when
/// it was rejected. Panics only for an unknown target name.
pub fn run_target(name: &str, data: &[u8]) -> Result<usize, String> {
    let s = |e: &dyn std::fmt::Display| e.to_string();
    match name {
        "model_bin_cameras" => binary::parse_cameras(data).map(|m| m.len()).map_err(|e| s(&e)),
        "model_bin_images" => binary::parse_images(data).map(|m| m.len()).map_err(|e| s(&e)),
        "model_bin_points3d" => binary::parse_points3d(data).map(|m| m.len()).map_err(|e| s(&e)),
        "model_bin_rigs" => binary::parse_rigs(data).map(|m| m.len()).map_err(|e| s(&e)),
        "model_bin_frames" => binary::parse_frames(data).map(|m| m.len()).map_err(|e| s(&e)),
        "model_txt_rigs" => text::parse_rigs(data).map(|m| m.len()).map_err(|e| s(&e)),
        "model_txt_frames" => text::parse_frames(data).map(|m| m.len()).map_err(|e| s(&e)),
        "model_txt_cameras" => text::parse_cameras(data).map(|m| m.len()).map_err(|e| s(&e)),
        "model_txt_images" => text::parse_images(data).map(|m| m.len()).map_err(|e| s(&e)),
        "model_txt_points3d" => text::parse_points3d(data).map(|m| m.len()).map_err(|e| s(&e)),
        "database" => crate::colmap::database::read_all_from_bytes(data).map_err(|e| s(&e)),
        other => panic!("unknown fuzz target {other:?}"),
    }
}
