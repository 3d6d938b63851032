//! `vq3d-colmap inspect PATH [--json]`: summarise a COLMAP model folder, a `sparse/` folder (one
//! row per sub-model) or a `database.db`, with the definitions `colmap model_analyzer` uses.
//! Models in COLMAP 3.8's and in COLMAP ≥ 3.12's layout (rigs, frames) are both read.

use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::Serialize;

use crate::colmap::database::{Database, DatabaseStats};
use crate::colmap::model::{self, ModelStats};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// A model folder (cameras/images/points3D .bin or .txt), a sparse/ folder with numbered
    /// sub-models, or a COLMAP database file.
    pub path: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// One sub-model's row.
#[derive(Clone, Debug, Serialize)]
pub struct ModelRow {
    pub name: String,
    #[serde(flatten)]
    pub stats: ModelStats,
}

/// What `inspect` found at a path.
#[derive(Clone, Debug, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Report {
    Model {
        path: PathBuf,
        format: String,
        #[serde(flatten)]
        stats: ModelStats,
    },
    Sparse {
        path: PathBuf,
        models: Vec<ModelRow>,
    },
    Database {
        path: PathBuf,
        user_version: i64,
        #[serde(flatten)]
        stats: DatabaseStats,
    },
}

/// Inspects `path` (see [`Args::path`]).
pub fn inspect(path: &Path) -> anyhow::Result<Report> {
    if path.is_file() {
        let db = Database::open(path)?;
        let stats = db.stats()?;
        return Ok(Report::Database { path: path.to_path_buf(), user_version: db.user_version(), stats });
    }
    if !path.exists() {
        anyhow::bail!("{}: no such file or folder", path.display());
    }
    match model::detect_format(path) {
        Ok(format) => {
            let rec = model::read_model(path)?;
            let format = match format {
                model::ModelFormat::Binary => "bin",
                model::ModelFormat::Text => "txt",
            };
            Ok(Report::Model { path: path.to_path_buf(), format: format.into(), stats: rec.stats() })
        }
        Err(_) => {
            let models = model::read_sparse(path)?
                .into_iter()
                .map(|(name, rec)| ModelRow { name, stats: rec.stats() })
                .collect();
            Ok(Report::Sparse { path: path.to_path_buf(), models })
        }
    }
}

fn print_model(s: &ModelStats) {
    // The lines and formatting of `colmap model_analyzer` (3.8), and for a newer model its
    // rigs and frames.
    println!("Cameras: {}", s.cameras);
    if s.layout == model::ModelLayout::Colmap312 {
        println!("Rigs: {}", s.rigs);
        println!("Frames: {}", s.frames);
    }
    println!("Images: {}", s.images);
    println!("Registered images: {}", s.registered_images);
    println!("Points: {}", s.points);
    println!("Observations: {}", s.observations);
    println!("Mean track length: {:.6}", s.mean_track_length);
    println!("Mean observations per image: {:.6}", s.mean_observations_per_image);
    println!("Mean reprojection error: {:.6}px", s.mean_reprojection_error);
}

pub async fn run(args: Args) -> anyhow::Result<u8> {
    let report = inspect(&args.path).with_context(|| format!("inspecting {}", args.path.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(0);
    }
    match &report {
        Report::Model { path, format, stats } => {
            println!("Model: {} ({format}, COLMAP {} layout)", path.display(), stats.layout);
            print_model(stats);
        }
        Report::Sparse { path, models } => {
            println!("Sparse folder: {} ({} sub-models)", path.display(), models.len());
            println!(
                "{:>6} {:>8} {:>8} {:>10} {:>10} {:>12} {:>10} {:>12} {:>10}",
                "model",
                "cameras",
                "images",
                "registered",
                "points",
                "observations",
                "track_len",
                "obs/image",
                "error_px"
            );
            for m in models {
                let s = &m.stats;
                println!(
                    "{:>6} {:>8} {:>8} {:>10} {:>10} {:>12} {:>10.6} {:>12.6} {:>10.6}",
                    m.name,
                    s.cameras,
                    s.images,
                    s.registered_images,
                    s.points,
                    s.observations,
                    s.mean_track_length,
                    s.mean_observations_per_image,
                    s.mean_reprojection_error
                );
            }
        }
        Report::Database { path, user_version, stats: s } => {
            println!("Database: {} (user_version {user_version})", path.display());
            println!("Cameras: {}", s.cameras);
            println!("Images: {}", s.images);
            println!(
                "Keypoints: {} total, {:.6} mean, {} min per image",
                s.keypoints_total, s.keypoints_mean, s.keypoints_min
            );
            println!("Matched pairs: {}", s.matched_pairs);
            println!("Verified pairs: {}", s.verified_pairs);
            println!("Mean inlier matches per verified pair: {:.6}", s.mean_inliers_per_verified_pair);
            println!("Images without a verified pair: {}", s.images_without_verified_pair);
        }
    }
    Ok(0)
}
