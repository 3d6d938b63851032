//! The integration tests, as one test binary (one link on a 2-core CI machine instead of one per
//! file). Each module is one area; `common` holds the helpers (finding COLMAP and the fixtures,
//! running the real binary, the per-run cache of generated clips and reconstructions).

mod common;
mod docker_support;
mod register_support;

mod batch;
mod compare;
mod database;
mod demo;
mod docker;
mod ego4d_fixed_intrinsics;
mod ego4d_frames;
mod ego4d_intrinsics_files;
mod ego4d_numbering;
mod fuzz_corpus;
mod intrinsics_synth;
mod loops_colmap;
mod model_io;
mod model_io_v312;
mod model_pycolmap;
mod readme;
mod reconstruct;
mod reconstruct_colmap;
mod register;
mod register_cli;
mod register_matterport;
mod reliability;
mod slurm;
mod synth;
mod synth_colmap;
mod synth_hard;
mod vq3d_evaluate;
mod vq3d_formats;
mod vq3d_localize;
mod vq3d_synth;
