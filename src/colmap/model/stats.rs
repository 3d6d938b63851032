//! Summary numbers of a reconstruction, defined as `colmap model_analyzer` (3.8) defines them,
//! plus the layout and the number of rigs and frames of a COLMAP ≥ 3.12 model.

use serde::Serialize;

use super::{ModelLayout, Reconstruction};

/// What `colmap model_analyzer` prints for a model.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModelStats {
    /// The generation of COLMAP files the model is in (`3.8` or `3.12`).
    pub layout: ModelLayout,
    pub cameras: usize,
    /// Rigs and frames (0 for a model in COLMAP 3.8's layout).
    pub rigs: usize,
    pub frames: usize,
    pub images: usize,
    /// Every image stored in a model file is registered (COLMAP writes only registered ones).
    pub registered_images: usize,
    pub points: usize,
    /// 2D points of registered images that reference a 3D point.
    pub observations: usize,
    /// `observations / points` (0 without points).
    pub mean_track_length: f64,
    /// `observations / registered_images` (0 without images).
    pub mean_observations_per_image: f64,
    /// Mean of the points' `error` over points whose error is not −1 (0 if none), pixels.
    pub mean_reprojection_error: f64,
}

impl Reconstruction {
    /// Number of 2D points (of all images) that reference a 3D point.
    pub fn num_observations(&self) -> usize {
        self.images.values().map(|im| im.points2d.iter().filter(|p| p.has_point3d()).count()).sum()
    }

    /// `model_analyzer`'s numbers.
    pub fn stats(&self) -> ModelStats {
        let observations = self.num_observations();
        let points = self.points3d.len();
        let images = self.images.len();
        let (sum, n) =
            self.points3d.values().filter(|p| p.error != -1.0).fold((0.0, 0usize), |(s, n), p| (s + p.error, n + 1));
        ModelStats {
            layout: self.layout,
            cameras: self.cameras.len(),
            rigs: self.rigs.len(),
            frames: self.frames.len(),
            images,
            registered_images: images,
            points,
            observations,
            mean_track_length: if points == 0 { 0.0 } else { observations as f64 / points as f64 },
            mean_observations_per_image: if images == 0 { 0.0 } else { observations as f64 / images as f64 },
            mean_reprojection_error: if n == 0 { 0.0 } else { sum / n as f64 },
        }
    }
}
