//! `vq3d-colmap reconstruct`: COLMAP features, matching and mapper on a video or a folder of
//! frames, with profiles, validation against the installed COLMAP, resume and cancellation.

use std::path::PathBuf;
use std::time::Duration;

use crate::colmap::profile::Matcher;
use crate::pipeline::reconstruct::options::ChunkStep;
use crate::pipeline::reconstruct::{ReconstructOptions, reconstruct_explained};

/// The arguments, boxed so that the subcommand enum stays small.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub args: Box<ReconstructArgs>,
}

#[derive(clap::Args, Debug)]
pub struct ReconstructArgs {
    /// Video to cut into frames with ffmpeg (into WS/images, named by video frame index).
    #[arg(long, conflicts_with = "images", required_unless_present = "images")]
    pub video: Option<PathBuf>,
    /// Folder of frames, used in place.
    #[arg(long)]
    pub images: Option<PathBuf>,
    /// Workspace folder (database.db, sparse/, logs/, report.json, manifest.json, frames.json).
    #[arg(long)]
    pub workspace: PathBuf,
    /// Built-in profile (see `vq3d-colmap profiles`) or a path to a profile TOML.
    #[arg(long, default_value = "egoloc")]
    pub profile: String,
    /// COLMAP camera model for the single camera (e.g. PINHOLE, RADIAL_FISHEYE).
    #[arg(long)]
    pub camera_model: Option<String>,
    /// Camera parameters in COLMAP's order, comma-separated (e.g. f,cx,cy,k1,k2).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub camera_params: Option<Vec<f64>>,
    /// Ego4D per-scan intrinsics, `scan_to_intrinsics.json` (`{scan_uid: {"('W', 'H')": {f, cx,
    /// cy, k1, k2}}}`): one RADIAL_FISHEYE camera with the parameters of `--scan` at the frames'
    /// resolution, kept fixed by the mapper.
    #[arg(long, requires = "scan", conflicts_with = "camera_params", value_name = "FILE")]
    pub intrinsics: Option<PathBuf>,
    /// Scan uid to look up in `--intrinsics`.
    #[arg(long, requires = "intrinsics", value_name = "UID")]
    pub scan: Option<String>,
    /// Known poses to measure the result against (a COLMAP model or sparse/ folder such as a
    /// synthetic clip's gt/sparse/0, or a poses file): report.json's `ground_truth` gets the
    /// camera-centre RMSE after aligning each sub-model by a similarity.
    #[arg(long, value_name = "PATH")]
    pub ground_truth: Option<PathBuf>,
    /// Threads per COLMAP stage (default: all cores).
    #[arg(long, value_parser = super::values::count)]
    pub threads: Option<usize>,
    /// Use every K-th frame.
    #[arg(long, conflicts_with = "fps", value_parser = super::values::stride)]
    pub stride: Option<usize>,
    /// Use frames at about this rate (video only).
    #[arg(long, value_parser = super::values::fps)]
    pub fps: Option<f64>,
    /// Longest image side for SIFT (overrides the profile).
    #[arg(long)]
    pub max_image_size: Option<u32>,
    /// Matcher (overrides the profile's).
    #[arg(long, value_enum)]
    pub matcher: Option<Matcher>,
    /// Vocabulary tree: turns on the sequential matcher's loop detection.
    #[arg(long)]
    pub vocab_tree: Option<PathBuf>,
    /// Native loop closure without a vocabulary tree: after matching, the K most similar
    /// images of each frame outside its sequential window (tf-idf on a vocabulary trained on the
    /// clip's own SIFT descriptors) are matched and verified by COLMAP (overrides the profile's
    /// `loop_pairs`; 0 = off).
    #[arg(long, value_name = "K")]
    pub loop_pairs: Option<usize>,
    /// After the mapper, match every frame it left in no sub-model with the K registered frames
    /// most like it (tf-idf, outside the sequential window) and register it where COLMAP can
    /// (PnP rounds, no pose moves): fast turns and blurred frames that the sequential pairs
    /// cannot place (docs/retrieval.md; 0 = off).
    #[arg(long, value_name = "K")]
    pub retrieve: Option<usize>,
    /// Match descriptors exactly in Rust (every pair the matcher would try, COLMAP's ratio,
    /// distance and cross-check tests) and verify them with `colmap matches_importer`: the same
    /// images give the same database on every run, which COLMAP 3.8's own CPU matcher does not.
    /// Slower on large images (also the profile's `exact_matching`).
    #[arg(long)]
    pub exact_matching: bool,
    /// Chunked mapping for long clips: map windows of N frames (overlapping by
    /// --chunk-overlap) with one mapper each, merge them natively and bundle-adjust the result
    /// (overrides the profile's [chunking]; 0 = one mapper over the whole clip).
    #[arg(long, value_name = "N")]
    pub chunk_frames: Option<usize>,
    /// Frames each window shares with the next (default 30, or the profile's).
    #[arg(long, value_name = "K")]
    pub chunk_overlap: Option<usize>,
    /// Windows mapped at the same time; the threads are split between them (default 2).
    #[arg(long, value_name = "J", value_parser = super::values::count)]
    pub parallel_chunks: Option<usize>,
    /// Chunked mapping: the windows map every S-th frame (the keyframes; --chunk-frames and
    /// --chunk-overlap count them), and the frames between are registered into the merged
    /// models afterwards by PnP against the keyframes' points (default 1, or the profile's).
    #[arg(long, value_name = "S", value_parser = super::values::count)]
    pub chunk_stride: Option<usize>,
    /// Chunked mapping: skip the final `colmap bundle_adjuster` of the merged models.
    #[arg(long)]
    pub no_final_ba: bool,
    /// Chunked mapping: let every window refine its own intrinsics instead of mapping the
    /// windows after the first with the first window's camera.
    #[arg(long)]
    pub chunk_own_cameras: bool,
    /// Chunked mapping: do not register the frames no window placed into the merged models
    /// (`colmap image_registrator` and `point_triangulator` rounds before the final adjustment).
    #[arg(long)]
    pub no_register_leftovers: bool,
    /// Start even when the workspace's filesystem has less free space than the database and
    /// models are estimated to need (the check refuses, naming both numbers).
    #[arg(long)]
    pub no_space_check: bool,
    /// Cluster runs, step 1: frames, features and matching only; prints the number of windows
    /// (`windows N`) for the array of --only-chunk tasks.
    #[arg(long, conflicts_with_all = ["only_chunk", "chunk_merge"])]
    pub chunk_prepare: bool,
    /// Cluster runs, step 2: map window I of a prepared workspace (shared filesystem; the
    /// database is only read; windows of one workspace may run at the same time).
    #[arg(long, value_name = "I", conflicts_with = "chunk_merge")]
    pub only_chunk: Option<usize>,
    /// Cluster runs, step 3: merge the mapped windows and bundle-adjust (maps nothing).
    #[arg(long)]
    pub chunk_merge: bool,
    /// Stop after this many seconds (kills the running COLMAP stage; exit code 124).
    #[arg(long, value_parser = super::values::timeout, value_name = "SECONDS")]
    pub timeout: Option<Duration>,
    /// Extra COLMAP option for one stage: STAGE:Section.option=VALUE (e.g.
    /// mapper:Mapper.min_num_matches=20). Repeatable.
    #[arg(long = "colmap-option", value_name = "STAGE:NAME=VALUE")]
    pub colmap_option: Vec<String>,
    /// COLMAP executable.
    #[arg(long, default_value = "colmap")]
    pub colmap: PathBuf,
    /// Who runs the stages: `auto` (pycolmap where its Python imports pycolmap >= 4.0 and the run
    /// needs nothing only the binary has, else the binary; report.json says which and why),
    /// `colmap` (the binary: 3.8 on Debian 12, the method's COLMAP) or `pycolmap` (COLMAP 4.x's
    /// Python package; profile options are translated to its names, see docs/engines.md).
    #[arg(long, value_enum, default_value_t = crate::engine::Engine::Auto)]
    pub engine: crate::engine::Engine,
    /// pycolmap's Python interpreter (default: $VQ3D_PYCOLMAP_PYTHON, else
    /// /opt/vq3d-colmap/pycolmap-venv/bin/python as docker/install-deps.sh makes it).
    #[arg(long, value_name = "PATH")]
    pub pycolmap_python: Option<PathBuf>,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// No progress bars.
    #[arg(long)]
    pub no_progress: bool,
}

/// Parses `STAGE:NAME=VALUE`.
pub fn parse_colmap_option(s: &str) -> anyhow::Result<(String, String, String)> {
    let (stage, rest) =
        s.split_once(':').ok_or_else(|| anyhow::anyhow!("--colmap-option {s:?}: expected STAGE:NAME=VALUE"))?;
    let (name, value) =
        rest.split_once('=').ok_or_else(|| anyhow::anyhow!("--colmap-option {s:?}: expected STAGE:NAME=VALUE"))?;
    Ok((stage.to_string(), name.trim_start_matches("--").to_string(), value.to_string()))
}

impl ReconstructArgs {
    pub fn to_options(&self) -> anyhow::Result<ReconstructOptions> {
        let timeout = self.timeout;
        Ok(ReconstructOptions {
            video: self.video.clone(),
            images: self.images.clone(),
            workspace: self.workspace.clone(),
            profile: self.profile.clone(),
            camera_model: self.camera_model.clone(),
            camera_params: self.camera_params.clone(),
            intrinsics: self.intrinsics.clone(),
            scan: self.scan.clone(),
            ground_truth: self.ground_truth.clone(),
            threads: self.threads,
            stride: self.stride,
            fps: self.fps,
            max_image_size: self.max_image_size,
            matcher: self.matcher,
            vocab_tree: self.vocab_tree.clone(),
            loop_pairs: self.loop_pairs,
            retrieve: self.retrieve,
            exact_matching: self.exact_matching,
            chunk_frames: self.chunk_frames,
            chunk_overlap: self.chunk_overlap,
            parallel_chunks: self.parallel_chunks,
            chunk_stride: self.chunk_stride,
            no_final_ba: self.no_final_ba,
            chunk_own_cameras: self.chunk_own_cameras,
            no_register_leftovers: self.no_register_leftovers,
            no_space_check: self.no_space_check,
            chunk_step: match (self.chunk_prepare, self.only_chunk, self.chunk_merge) {
                (true, _, _) => ChunkStep::Prepare,
                (_, Some(i), _) => ChunkStep::Window(i),
                (_, _, true) => ChunkStep::Merge,
                _ => ChunkStep::All,
            },
            timeout,
            extra_options: self.colmap_option.iter().map(|s| parse_colmap_option(s)).collect::<anyhow::Result<_>>()?,
            colmap: self.colmap.clone(),
            engine: self.engine,
            pycolmap_python: self.pycolmap_python.clone(),
            progress: !self.no_progress,
            ..Default::default()
        })
    }
}

/// The command line that [`ReconstructArgs::to_options`] turns back into `opts`: how `demo` (and
/// anyone starting a child `vq3d-colmap reconstruct`) writes it, from the typed options rather
/// than by hand. Settings with no command-line flag (`handle_signals`, the ffmpeg paths) keep
/// the child's defaults.
pub fn to_cli_args(opts: &ReconstructOptions) -> Vec<std::ffi::OsString> {
    use std::ffi::OsString;
    let mut a: Vec<OsString> = vec!["reconstruct".into()];
    let mut flag = |name: &str, v: OsString| {
        a.push(format!("--{name}").into());
        a.push(v);
    };
    if let Some(v) = &opts.video {
        flag("video", v.into());
    }
    if let Some(d) = &opts.images {
        flag("images", d.into());
    }
    flag("workspace", opts.workspace.clone().into());
    flag("profile", opts.profile.clone().into());
    if let Some(m) = &opts.camera_model {
        flag("camera-model", m.into());
    }
    if let Some(p) = &opts.camera_params {
        flag("camera-params", p.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(",").into());
    }
    if let Some(f) = &opts.intrinsics {
        flag("intrinsics", f.into());
    }
    if let Some(s) = &opts.scan {
        flag("scan", s.into());
    }
    if let Some(g) = &opts.ground_truth {
        flag("ground-truth", g.into());
    }
    if let Some(t) = opts.threads {
        flag("threads", t.to_string().into());
    }
    if let Some(s) = opts.stride {
        flag("stride", s.to_string().into());
    }
    if let Some(f) = opts.fps {
        flag("fps", f.to_string().into());
    }
    if let Some(m) = opts.max_image_size {
        flag("max-image-size", m.to_string().into());
    }
    if let Some(m) = opts.matcher {
        let name = clap::ValueEnum::to_possible_value(&m).map(|p| p.get_name().to_string()).unwrap_or_default();
        flag("matcher", name.into());
    }
    if let Some(v) = &opts.vocab_tree {
        flag("vocab-tree", v.into());
    }
    if let Some(k) = opts.loop_pairs {
        flag("loop-pairs", k.to_string().into());
    }
    if let Some(k) = opts.retrieve {
        flag("retrieve", k.to_string().into());
    }
    if let Some(n) = opts.chunk_frames {
        flag("chunk-frames", n.to_string().into());
    }
    if let Some(k) = opts.chunk_overlap {
        flag("chunk-overlap", k.to_string().into());
    }
    if let Some(j) = opts.parallel_chunks {
        flag("parallel-chunks", j.to_string().into());
    }
    if let Some(s) = opts.chunk_stride {
        flag("chunk-stride", s.to_string().into());
    }
    if let ChunkStep::Window(i) = opts.chunk_step {
        flag("only-chunk", i.to_string().into());
    }
    if let Some(t) = opts.timeout {
        flag("timeout", t.as_secs_f64().to_string().into());
    }
    for (stage, name, value) in &opts.extra_options {
        flag("colmap-option", format!("{stage}:{name}={value}").into());
    }
    if opts.engine != crate::engine::Engine::Auto {
        flag("engine", opts.engine.name().into());
    }
    if let Some(p) = &opts.pycolmap_python {
        flag("pycolmap-python", p.into());
    }
    flag("colmap", opts.colmap.clone().into());
    match opts.chunk_step {
        ChunkStep::Prepare => a.push("--chunk-prepare".into()),
        ChunkStep::Merge => a.push("--chunk-merge".into()),
        ChunkStep::All | ChunkStep::Window(_) => {}
    }
    if opts.exact_matching {
        a.push("--exact-matching".into());
    }
    if opts.no_final_ba {
        a.push("--no-final-ba".into());
    }
    if opts.chunk_own_cameras {
        a.push("--chunk-own-cameras".into());
    }
    if opts.no_register_leftovers {
        a.push("--no-register-leftovers".into());
    }
    if opts.no_space_check {
        a.push("--no-space-check".into());
    }
    if !opts.progress {
        a.push("--no-progress".into());
    }
    a
}

pub async fn run(args: Args) -> anyhow::Result<u8> {
    let args = args.args;
    let opts = args.to_options()?;
    match reconstruct_explained(&opts).await {
        Ok(report) => {
            if args.json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else if report.chunk_windows > 0 && report.model.is_none() {
                // --chunk-prepare / --only-chunk: what a cluster script reads.
                for w in report.chunked.iter().flat_map(|c| &c.windows) {
                    println!(
                        "window {} frames {}..{}: {}/{} registered in {} sub-model(s), {:.1} s{}",
                        w.index,
                        w.start,
                        w.end,
                        w.registered,
                        w.frames,
                        w.submodels,
                        w.wall_s,
                        if w.reused { " (reused)" } else { "" }
                    );
                }
                println!("windows {}", report.chunk_windows);
            } else {
                for s in &report.stages {
                    println!("{:<18} {:>8.1} s  {}", s.name, s.wall_s, if s.reused { "reused" } else { "ran" });
                }
                if let Some(m) = &report.model {
                    let subs: Vec<String> =
                        m.sub_models.iter().map(|s| format!("{}: {}", s.name, s.registered)).collect();
                    println!(
                        "registered {}/{} frames ({:.1}%) in {} sub-model(s) [{}]; report {}",
                        m.registered_total,
                        m.num_frames,
                        100.0 * m.fraction_posed,
                        m.sub_models.len(),
                        subs.join(", "),
                        report.workspace.join(crate::pipeline::reconstruct::REPORT).display()
                    );
                }
                if let Some(g) = &report.ground_truth {
                    match g.centre_rmse {
                        Some(r) => println!(
                            "ground truth {}: centre RMSE {r:.6} over {} frames ({:.3}% of the {:.3} path; sim3 per sub-model)",
                            g.path.display(),
                            g.matched,
                            100.0 * g.centre_rmse_fraction_of_path.unwrap_or(f64::NAN),
                            g.path_length
                        ),
                        None => println!("ground truth {}: no sub-model could be aligned", g.path.display()),
                    }
                }
            }
            Ok(0)
        }
        Err(f) => {
            // A failed stage: one line naming it, why, and what to do; the details follow.
            match &f.cause {
                Some(c) => {
                    eprintln!("error: {}", c.one_line());
                    for l in f.error.to_string().lines() {
                        eprintln!("  {l}");
                    }
                }
                None => eprintln!("error: {}", f.error),
            }
            Ok(f.error.exit_code())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(subcommand)]
        cmd: Cmd,
    }

    #[derive(clap::Subcommand)]
    enum Cmd {
        Reconstruct(Args),
    }

    #[test]
    fn the_generated_command_line_parses_back_to_the_same_options() {
        let opts = ReconstructOptions {
            images: Some("/clips/a b/images".into()),
            workspace: "/ws".into(),
            profile: "fast".into(),
            camera_model: Some("PINHOLE".into()),
            camera_params: Some(vec![320.5, 160.0, 120.0, -0.25]),
            ground_truth: Some("/gt/sparse/0".into()),
            threads: Some(3),
            stride: Some(2),
            max_image_size: Some(640),
            matcher: Some(crate::colmap::profile::Matcher::Exhaustive),
            timeout: Some(Duration::from_millis(12_500)),
            loop_pairs: Some(3),
            extra_options: vec![("mapper".into(), "Mapper.min_num_matches".into(), "20".into())],
            engine: crate::engine::Engine::Pycolmap,
            pycolmap_python: Some("/venv/bin/python".into()),
            progress: false,
            chunk_frames: Some(80),
            chunk_overlap: Some(20),
            parallel_chunks: Some(3),
            no_final_ba: true,
            exact_matching: true,
            chunk_own_cameras: true,
            no_register_leftovers: true,
            no_space_check: true,
            chunk_step: ChunkStep::Window(2),
            ..Default::default()
        };
        for step in [ChunkStep::All, ChunkStep::Prepare, ChunkStep::Merge] {
            let o = ReconstructOptions { chunk_step: step, ..opts.clone() };
            let mut argv = vec![std::ffi::OsString::from("vq3d-colmap")];
            argv.extend(to_cli_args(&o));
            let Cmd::Reconstruct(a) = Cli::try_parse_from(argv).unwrap().cmd;
            assert_eq!(a.args.to_options().unwrap().chunk_step, step);
        }
        let mut argv = vec![std::ffi::OsString::from("vq3d-colmap")];
        argv.extend(to_cli_args(&opts));
        let Cmd::Reconstruct(a) = Cli::try_parse_from(argv).unwrap().cmd;
        let back = a.args.to_options().unwrap();
        assert_eq!(serde_json::to_value(&back).unwrap(), serde_json::to_value(&opts).unwrap());
        let video = ReconstructOptions { video: Some("/v.mp4".into()), images: None, fps: Some(2.5), ..opts };
        let mut argv = vec![std::ffi::OsString::from("vq3d-colmap")];
        argv.extend(to_cli_args(&ReconstructOptions { stride: None, ..video.clone() }));
        let Cmd::Reconstruct(a) = Cli::try_parse_from(argv).unwrap().cmd;
        assert_eq!(
            serde_json::to_value(a.args.to_options().unwrap()).unwrap(),
            serde_json::to_value(ReconstructOptions { stride: None, ..video }).unwrap()
        );
    }
}
