//! `vq3d-colmap evaluate`: score a VQ3D results file (Succ, Succ*, L2, angle, QwP) exactly as
//! Ego4D's `eval.py` or the method authors' `eval.py` does.

use std::path::PathBuf;

use anyhow::Context;

use crate::vq3d::annotations::AnnotationFile;
use crate::vq3d::metrics::{self, Convention, Scores};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The results file: a VQ3D annotation file with predictions (what `localize` writes).
    #[arg(long)]
    pub results: PathBuf,
    /// Which evaluation script to reproduce: Ego4D's `VQ3D/scripts/eval.py` (keys
    /// `pred_3d_vec_world`, `pred_3d_vec`) or the method authors' (`mp_*` keys).
    #[arg(long, value_enum, default_value_t = Convention::Ego4d)]
    pub convention: Convention,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Add the scores of each clip.
    #[arg(long)]
    pub per_clip: bool,
    /// Name of the row in the paper-style table.
    #[arg(long, default_value = "vq3d-colmap")]
    pub name: String,
}

fn fmt(x: Option<f64>) -> String {
    x.map_or_else(|| "nan".to_string(), |v| format!("{v}"))
}

fn text(s: &Scores) -> String {
    format!(
        "total number of queries: {}\nqueries with 3D estimation: {}\nqueries with poses for both RT and QF: {}\n\
         L2: {}\nangular: {} (cosine clamped: {})\nSuccess*: {}\nSuccess: {}\nQwP ratio: {}",
        s.total,
        s.with_estimate,
        s.with_query_pose,
        fmt(s.l2),
        fmt(s.angle),
        fmt(s.angle_clamped),
        fmt(s.succ_star),
        fmt(s.succ),
        fmt(s.qwp)
    )
}

pub async fn run(args: Args) -> anyhow::Result<u8> {
    let file = AnnotationFile::read(&args.results)?;
    let ev = metrics::evaluate(&file, args.convention)
        .with_context(|| format!("scoring {} ({} convention)", args.results.display(), args.convention))?;
    let row = ev.scores.table_row(&args.name);
    let reasons = metrics::reasons_per_clip(&file);
    if args.json {
        let mut v = serde_json::to_value(&ev)?;
        v["table_row"] = row.into();
        if args.per_clip {
            v["per_clip"] = ev
                .per_clip()
                .into_iter()
                .map(|(clip, s)| {
                    let mut o = serde_json::to_value(s).unwrap_or_default();
                    o["unanswered_reasons"] = serde_json::to_value(reasons.get(&clip)).unwrap_or_default();
                    o["clip_uid"] = clip.into();
                    o
                })
                .collect::<Vec<_>>()
                .into();
        }
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!("convention: {}", args.convention);
        println!("{}", text(&ev.scores));
        println!("\n{}\n{row}", Scores::TABLE_HEADER);
        if args.per_clip {
            println!("\nper clip:\n| clip | Succ (%) | Succ* (%) | L2 (m) | angle (rad) | QwP (%) | queries |");
            println!("|---|---|---|---|---|---|---|");
            for (clip, s) in ev.per_clip() {
                let r = s.table_row(&clip);
                println!("{r} {} |", s.total);
            }
            let any = reasons.values().any(|m| !m.is_empty());
            if any {
                println!("\nwithout a full answer, by reason (localize_reasons):\n| clip | reason | queries |");
                println!("|---|---|---|");
                for (clip, m) in &reasons {
                    for (code, n) in m {
                        println!("| {clip} | {code} | {n} |");
                    }
                }
            }
        }
    }
    Ok(0)
}
