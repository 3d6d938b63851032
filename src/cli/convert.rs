//! `vq3d-colmap convert IN OUT [--output-type bin|txt] [--write-format 3.8|3.12]`: rewrite a
//! COLMAP model (or every sub-model of a `sparse/` folder) as binary or text files, in COLMAP
//! 3.8–3.11's layout or in COLMAP ≥ 3.12's (rigs and frames), so that a model of COLMAP 4.x or
//! pycolmap can be handed to COLMAP 3.8 tools and back. Like `colmap model_converter`, but
//! across versions; with the layout kept, the files are byte-identical to what that version's
//! `model_converter` writes.

use std::path::{Path, PathBuf};

use anyhow::Context;

use crate::colmap::model::{self, ModelFormat, ModelLayout};

/// `--write-format` values: `3.8` or `3.12` (also `3.9`–`3.11`, `3.13`, `4.x`).
pub fn parse_layout(s: &str) -> Result<ModelLayout, String> {
    ModelLayout::parse(s).ok_or_else(|| {
        format!(
            "unknown model layout {s:?}: expected 3.8 (COLMAP 3.8–3.11 files) or 3.12 (COLMAP ≥ 3.12: rigs, frames)"
        )
    })
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputType {
    Bin,
    Txt,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// A model folder (.bin or .txt, either layout) or a sparse/ folder of sub-models 0/, 1/, ….
    pub input: PathBuf,
    /// Output folder: the model's files, or one numbered folder per sub-model of a sparse/
    /// input. Each model folder is written completely beside its place, then moved into it.
    pub output: PathBuf,
    /// Binary or text files (default: those of the input).
    #[arg(long, value_enum)]
    pub output_type: Option<OutputType>,
    /// `3.8` (cameras, images, points3D) or `3.12` (plus rigs and frames) (default: the input's).
    #[arg(long, value_parser = parse_layout)]
    pub write_format: Option<ModelLayout>,
}

/// Converts the model in `input` into `output` (see [`Args`]); returns the layout written.
pub fn convert_model(
    input: &Path,
    output: &Path,
    output_type: Option<OutputType>,
    layout: Option<ModelLayout>,
) -> anyhow::Result<ModelLayout> {
    let in_format = model::detect_format(input)?;
    let (rec, read_order) = model::read_model_ordered(input)?;
    let format = match output_type {
        Some(OutputType::Bin) => ModelFormat::Binary,
        Some(OutputType::Txt) => ModelFormat::Text,
        None => in_format,
    };
    let layout = layout.unwrap_or(rec.layout);
    // Records in the order the version that writes this layout would write them after reading
    // the input: COLMAP 3.8 follows its hash maps (reproduced), COLMAP ≥ 3.12 sorts.
    let order = (layout == ModelLayout::Colmap38 && rec.layout == ModelLayout::Colmap38)
        .then(|| read_order.colmap38_after_reading());
    let rec = rec.to_layout(layout);
    let staging = crate::io_util::staging_dir(output).with_context(|| format!("staging {}", output.display()))?;
    let written = model::write_model(&rec, &staging, format, order.as_ref());
    if let Err(e) = written {
        let _ = std::fs::remove_dir_all(&staging);
        return Err(e.into());
    }
    crate::io_util::commit_dir(&staging, output)
        .with_context(|| format!("moving the model into {}", output.display()))?;
    Ok(layout)
}

pub async fn run(args: Args) -> anyhow::Result<u8> {
    let input = &args.input;
    if !input.is_dir() {
        anyhow::bail!("{}: no such folder (expected a COLMAP model or sparse/ folder)", input.display());
    }
    if model::detect_format(input).is_ok() {
        let layout = convert_model(input, &args.output, args.output_type, args.write_format)
            .with_context(|| format!("converting {}", input.display()))?;
        println!("{} -> {} (COLMAP {layout} layout)", input.display(), args.output.display());
        return Ok(0);
    }
    // A sparse/ folder: every numbered sub-model, each read completely before anything is written.
    let subs = model::read_sparse(input).with_context(|| format!("reading {}", input.display()))?;
    for (name, _) in &subs {
        let (from, to) = (input.join(name), args.output.join(name));
        let layout = convert_model(&from, &to, args.output_type, args.write_format)
            .with_context(|| format!("converting {}", from.display()))?;
        println!("{} -> {} (COLMAP {layout} layout)", from.display(), to.display());
    }
    Ok(0)
}
