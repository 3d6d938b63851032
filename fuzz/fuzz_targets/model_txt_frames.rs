#![no_main]
//! Fuzz target `model_txt_frames`: the reader must return, never panic.

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = vq3d_colmap::colmap::model::fuzzing::run_target("model_txt_frames", data);
});
