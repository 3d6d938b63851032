//! vq3d-colmap: camera poses for as many frames of an egocentric video as possible (COLMAP run
//! on the video, each sub-model registered into the world frame), and Ego4D VQ3D answers and
//! scores computed from them.
//!
//! Every subcommand of the binary is a library function here; `cli` only parses arguments.

pub mod cli;
pub mod colmap;
pub mod compare;
pub mod demo;
pub mod ego4d;
pub mod engine;
pub mod fingerprint;
pub mod geometry;
pub mod io_util;
pub mod loops;
pub mod matching;
pub mod pipeline;
pub mod poses;
pub mod process;
pub mod register;
pub mod report;
pub mod synth;
pub mod vq3d;
