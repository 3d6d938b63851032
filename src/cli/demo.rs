//! `vq3d-colmap demo`: the method's result reproduced on a generated clip (see `crate::demo`).

use std::path::PathBuf;

use crate::demo::suite::{SuiteOptions, run_suite, table as suite_table};
use crate::demo::{DemoOptions, loops_table, run_demo, table};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output folder (clip, COLMAP workspace, registrations, predictions, report.html).
    #[arg(long, default_value = "vq3d-demo")]
    pub out: PathBuf,
    /// Frames in the generated clip (default: 150 with --quick, 200 without).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Smaller clip and fewer SIFT features: finishes in a few minutes on 2 cores.
    #[arg(long)]
    pub quick: bool,
    /// Seed of the generated clip.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Tracking breaks in the generated clip (each makes COLMAP start a new sub-model).
    #[arg(long, default_value_t = 2)]
    pub breaks: usize,
    /// Loop-closure candidates per image for the loop-pairs row (`reconstruct --loop-pairs K`
    /// on the same features and matches); 0: no such row. Default: 3, or 0 with --quick.
    #[arg(long, value_parser = clap::value_parser!(u64).range(0..=crate::pipeline::limits::MAX_LOOP_PAIRS as u64))]
    pub loop_pairs: Option<u64>,
    /// Without --quick the walk returns to rooms already seen after its breaks (`synth
    /// --revisits`, rooms A B A with 2 breaks); this keeps the rooms disjoint.
    #[arg(long)]
    pub no_revisits: bool,
    /// Print the results as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Instead of the one-clip demo, a suite of clips scored as one table (`hard`: `synth
    /// --preset hard --revisits --depth-error 1` clips under the baseline, the method, each of
    /// our additions alone and ours; docs/demo.md). `--frames` sets the clips' length (default
    /// 480), `--clips` their number (default 2: the first two of the bench's six).
    #[arg(long, value_enum, conflicts_with_all = ["quick", "seed", "breaks", "loop_pairs", "no_revisits"])]
    pub suite: Option<Suite>,
    /// Clips in the suite (seeds 61, 62, …).
    #[arg(long, requires = "suite", value_parser = clap::value_parser!(u64).range(1..=50))]
    pub clips: Option<u64>,
}

/// The suites `demo --suite` runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Suite {
    /// Hard clips: blur, occluders, bare glances, exposure jumps, revisits, predicted depth.
    Hard,
}

/// The suite's options from the demo's arguments.
fn suite_options(args: &Args) -> SuiteOptions {
    let mut o = SuiteOptions::demo(args.out.clone());
    if let Some(f) = args.frames {
        o.frames = f;
    }
    if let Some(k) = args.clips {
        o.seeds = crate::demo::suite::seeds(k);
    }
    o
}

async fn run_suite_cli(args: &Args) -> anyhow::Result<u8> {
    let opts = suite_options(args);
    // Four breaks of rooms A B C A B need 15 frames a part plus the breaks (`synth`).
    anyhow::ensure!(opts.frames >= 100, "--frames must be at least 100 for the suite (got {})", opts.frames);
    let results = run_suite(&opts).await?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&results)?);
    } else {
        print!("\n{}", suite_table(&results));
        println!("\ntable: {}", args.out.join("table.md").display());
    }
    Ok(0)
}

/// The demo's options from its arguments: the loop-pairs row and revisits are on by default
/// without --quick and off with it.
fn options(args: &Args) -> DemoOptions {
    DemoOptions {
        out: args.out.clone(),
        frames: args.frames.unwrap_or(if args.quick { 150 } else { 200 }),
        quick: args.quick,
        seed: args.seed,
        breaks: args.breaks,
        // Revisits need two breaks (a room, another, the first again).
        revisits: !args.quick && !args.no_revisits && args.breaks >= 2,
        loop_pairs: args.loop_pairs.map_or(if args.quick { 0 } else { 3 }, |k| k as usize),
    }
}

pub async fn run(args: Args) -> anyhow::Result<u8> {
    if args.suite.is_some() {
        return run_suite_cli(&args).await;
    }
    let opts = options(&args);
    let results = run_demo(&opts).await?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&results)?);
    } else {
        println!(
            "\n{} frames, {} queries; COLMAP: {} sub-model(s), {} registered into the world frame, {} frames posed by COLMAP\n",
            results.frames,
            results.queries,
            results.submodels,
            results.registered_submodels,
            results.colmap_registered_frames
        );
        print!("{}", table(&results));
        if let Some(loops) = &results.loops {
            print!("\n{}", loops_table(loops));
        }
        println!("\nreport: {}", args.out.join("report.html").display());
    }
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn opts(argv: &[&str]) -> DemoOptions {
        options(&Cli::try_parse_from([&["demo"], argv].concat()).unwrap().args)
    }

    #[test]
    fn loop_row_and_revisits_by_default_only_without_quick() {
        let full = opts(&[]);
        assert_eq!((full.frames, full.revisits, full.loop_pairs), (200, true, 3));
        let quick = opts(&["--quick"]);
        assert_eq!((quick.frames, quick.revisits, quick.loop_pairs), (150, false, 0));
        assert_eq!(opts(&["--quick", "--loop-pairs", "2"]).loop_pairs, 2);
        assert_eq!(opts(&["--loop-pairs", "0"]).loop_pairs, 0);
        assert!(!opts(&["--no-revisits"]).revisits);
        // One break has no room to return to.
        assert!(!opts(&["--breaks", "1"]).revisits);
        assert!(Cli::try_parse_from(["demo", "--loop-pairs", "101"]).is_err());
    }

    #[test]
    fn the_suite_takes_its_clips_and_length_from_the_arguments() {
        let args = |argv: &[&str]| Cli::try_parse_from([&["demo"], argv].concat()).map(|c| c.args);
        let o = suite_options(&args(&["--suite", "hard"]).unwrap());
        assert_eq!((o.seeds.clone(), o.frames), (vec![61, 62], 480));
        let o = suite_options(&args(&["--suite", "hard", "--clips", "2", "--frames", "120"]).unwrap());
        assert_eq!((o.seeds, o.frames), (vec![61, 62], 120));
        assert!(args(&["--clips", "2"]).is_err(), "--clips without --suite");
        assert!(args(&["--suite", "hard", "--clips", "0"]).is_err());
        // The one-clip demo's options mean nothing to the suite: refused, not ignored.
        assert!(args(&["--suite", "hard", "--quick"]).is_err());
        assert!(args(&["--suite", "hard", "--seed", "3"]).is_err());
    }
}
