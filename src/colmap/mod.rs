//! Everything that speaks COLMAP: its files (sparse models, `database.db`), its camera models,
//! and running its binaries.

pub mod camera_models;
pub mod database;
pub mod model;
pub mod options_version;
pub mod profile;
pub mod runner;
