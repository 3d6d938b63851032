//! Poses from COLMAP: a model folder (bin or txt) is one group; a `sparse/` folder is every
//! numbered sub-model, each its own group (its own gauge). Each image is a record keyed by its
//! name; the models themselves are kept for the commands that also look at points.

use std::path::Path;

use crate::colmap::model::Reconstruction;
use crate::poses::{PoseError, PoseRecord, fmt_err};

/// File stems of a COLMAP model folder (any one of them makes a folder look like a model, so
/// that an incomplete model is reported by the model reader, which says what is missing).
const MODEL_FILES: [&str; 5] = ["cameras", "images", "points3D", "rigs", "frames"];

fn looks_like_model(dir: &Path) -> bool {
    MODEL_FILES.iter().any(|n| ["bin", "txt"].iter().any(|e| dir.join(format!("{n}.{e}")).is_file()))
}

/// A model folder, or a folder with at least one numbered sub-folder that is one.
pub fn is_model_or_sparse(dir: &Path) -> bool {
    looks_like_model(dir)
        || std::fs::read_dir(dir).is_ok_and(|rd| {
            rd.flatten().any(|e| {
                e.file_name().to_string_lossy().parse::<u64>().is_ok()
                    && e.path().is_dir()
                    && looks_like_model(&e.path())
            })
        })
}

/// The sub-models (name, model) of a model or `sparse/` folder, through the model reader.
pub fn read_models(dir: &Path) -> Result<Vec<(String, Reconstruction)>, PoseError> {
    crate::colmap::model::read_sparse(dir).map_err(|e| fmt_err(dir, format!("reading the COLMAP model(s): {e}")))
}

/// One record per registered image; `group` is the sub-model's index.
pub fn records(models: &[(String, Reconstruction)]) -> Vec<PoseRecord> {
    let mut out = Vec::new();
    for (g, (name, rec)) in models.iter().enumerate() {
        for im in rec.images.values() {
            let pose = Some(im.cam_from_world);
            let source = format!("submodel:{name}");
            out.push(PoseRecord { group: g, ..PoseRecord::named(&im.name, im.cam_from_world.center(), pose, &source) });
        }
    }
    out
}
