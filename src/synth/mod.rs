//! Synthetic egocentric clips with exact ground truth (`vq3d-colmap synth`).
//!
//! A procedurally textured indoor scene (rooms, furniture, query objects), a head-mounted
//! camera walking through it, rendered by exact ray casting; written next to the frames are the
//! true cameras (COLMAP model and pose files), depth maps, Ego4D-layout VQ3D annotations,
//! VQ2D-style response tracks, intrinsics, and a simulated Matterport-matching baseline.
//! Everything is a pure function of [`SynthOptions`]: the same options give byte-identical files.
//!
//! Output layout in the output folder:
//! `images/frame_%06d.jpg`, `depth/frame_%06d.{pfm,npy}`, `gt/sparse/0/*.bin`, `gt/poses.json`,
//! `annotations.json`, `tracks.json`, `vq_queries.json`, `vq2d_annot.json`, `intrinsics.json`,
//! `baseline/{cameras_pnp_triangulation.npy, good_pose_reprojection.npy, poses.json}`,
//! `clip.json`. See `docs/synth.md`.

pub mod baseline;
pub mod camera;
pub mod depth_error;
pub mod groundtruth;
pub mod hazards;
pub mod output;
pub mod path;
pub mod preset;
pub mod render;
pub mod rng;
pub mod scene;
pub mod texture;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::json;
use sha2::{Digest, Sha256};

pub use camera::{Intrinsics, SynthCameraModel};
pub use preset::Preset;

use crate::colmap::model::{Image, Reconstruction};
use crate::geometry::Rigid3;
use crate::io_util;
use crate::poses::{FramePose, PoseTable};

/// Depth files to write.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum DepthFormat {
    Pfm,
    Npy,
    Both,
    None,
}

/// Everything that defines a clip.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SynthOptions {
    pub frames: usize,
    pub width: usize,
    pub height: usize,
    pub fps: f64,
    pub seed: u64,
    pub camera_model: SynthCameraModel,
    /// Fraction of frames with motion blur along the image motion.
    pub blur_fraction: f64,
    /// Number of breaks: a close-up of a bare surface, then a room never seen before.
    pub breaks: usize,
    /// Relative per-frame exposure change (gain uniform in 1 ± x).
    pub exposure_jitter: f64,
    pub queries: usize,
    pub baseline_coverage: f64,
    pub baseline_noise_m: f64,
    pub baseline_noise_deg: f64,
    pub baseline_outliers: f64,
    /// Standard deviation of the noise added to the predicted boxes' edges (pixels).
    pub track_noise_px: f64,
    /// Probability that a predicted-track frame is missing.
    pub track_miss: f64,
    /// n for n×n supersampling.
    pub supersample: usize,
    pub jpeg_quality: u8,
    pub depth_format: DepthFormat,
    /// After the breaks the walk returns to rooms already seen (A → B → A …), on another walk.
    pub revisits: bool,
    /// Fast head turns per 100 frames.
    pub fast_turns: f64,
    /// Glances at a bare surface (2–4 frames) inside a walk, per 100 frames.
    pub bare_glances: f64,
    /// Near-camera occluders crossing the view, per 100 frames.
    pub occluders: f64,
    /// Exposure jumps per 100 frames.
    pub exposure_jumps: f64,
    /// Strength of the monocular-depth-network errors in the depth maps (0 = true depth).
    pub depth_error: f64,
}

impl Default for SynthOptions {
    fn default() -> Self {
        Self {
            frames: 150,
            width: 640,
            height: 480,
            fps: 5.0,
            seed: 1,
            camera_model: SynthCameraModel::Pinhole,
            blur_fraction: 0.0,
            breaks: 0,
            exposure_jitter: 0.0,
            queries: 3,
            baseline_coverage: 0.15,
            baseline_noise_m: 0.05,
            baseline_noise_deg: 1.0,
            baseline_outliers: 0.2,
            track_noise_px: 0.0,
            track_miss: 0.0,
            supersample: 2,
            jpeg_quality: 95,
            depth_format: DepthFormat::Both,
            revisits: false,
            fast_turns: 0.0,
            bare_glances: 0.0,
            occluders: 0.0,
            exposure_jumps: 0.0,
            depth_error: 0.0,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("invalid option {option}: {msg}")]
    Option { option: &'static str, msg: String },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: refusing to overwrite a folder that is not a synth output (no clip.json in it)")]
    NotOurs { path: PathBuf },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> SynthError + '_ {
    move |source| SynthError::Io { path: path.to_path_buf(), source }
}

fn bad(option: &'static str, msg: impl Into<String>) -> SynthError {
    SynthError::Option { option, msg: msg.into() }
}

impl SynthOptions {
    /// Checks every option; the error names the option and the allowed range.
    pub fn validate(&self) -> Result<(), SynthError> {
        if !(16..=8192).contains(&self.width) {
            return Err(bad("--width", format!("{} is not in 16..=8192", self.width)));
        }
        if !(16..=8192).contains(&self.height) {
            return Err(bad("--height", format!("{} is not in 16..=8192", self.height)));
        }
        if !(self.fps.is_finite() && self.fps > 0.0 && self.fps <= 240.0) {
            return Err(bad("--fps", format!("{} is not in (0, 240]", self.fps)));
        }
        if self.frames < 2 || self.frames > 100_000 {
            return Err(bad("--frames", format!("{} is not in 2..=100000", self.frames)));
        }
        if self.breaks > 20 {
            return Err(bad("--breaks", format!("{} is more than 20", self.breaks)));
        }
        if self.breaks > 0 {
            let need = (self.breaks + 1) * 15 + self.breaks * path::break_len(self.frames);
            if self.frames < need {
                return Err(bad(
                    "--breaks",
                    format!("{} breaks need at least {need} frames (15 per part plus the breaks)", self.breaks),
                ));
            }
        }
        for (name, v) in [
            ("--blur-fraction", self.blur_fraction),
            ("--baseline-coverage", self.baseline_coverage),
            ("--baseline-outliers", self.baseline_outliers),
            ("--track-miss", self.track_miss),
            ("--exposure-jitter", self.exposure_jitter),
        ] {
            if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                return Err(bad(name, format!("{v} is not in [0, 1]")));
            }
        }
        for (name, v) in [
            ("--baseline-noise-m", self.baseline_noise_m),
            ("--baseline-noise-deg", self.baseline_noise_deg),
            ("--track-noise-px", self.track_noise_px),
        ] {
            if !(v.is_finite() && (0.0..=1e4).contains(&v)) {
                return Err(bad(name, format!("{v} must be a finite number ≥ 0")));
            }
        }
        if self.revisits && self.breaks < 2 {
            return Err(bad(
                "--revisits",
                format!("needs --breaks 2 or more (a return to a room comes after another room), got {}", self.breaks),
            ));
        }
        for (name, v) in [
            ("--fast-turns", self.fast_turns),
            ("--bare-glances", self.bare_glances),
            ("--occluders", self.occluders),
            ("--exposure-jumps", self.exposure_jumps),
        ] {
            if !(v.is_finite() && (0.0..=50.0).contains(&v)) {
                return Err(bad(name, format!("{v} is not in [0, 50] (events per 100 frames)")));
            }
        }
        if !(self.depth_error.is_finite() && (0.0..=5.0).contains(&self.depth_error)) {
            return Err(bad("--depth-error", format!("{} is not in [0, 5]", self.depth_error)));
        }
        if self.queries > 50 {
            return Err(bad("--queries", format!("{} is more than 50", self.queries)));
        }
        if !(1..=4).contains(&self.supersample) {
            return Err(bad("--supersample", format!("{} is not in 1..=4", self.supersample)));
        }
        if !(1..=100).contains(&self.jpeg_quality) {
            return Err(bad("--jpeg-quality", format!("{} is not in 1..=100", self.jpeg_quality)));
        }
        Ok(())
    }
}

/// What [`generate`] made.
#[derive(Clone, Debug, Serialize)]
pub struct SynthSummary {
    pub out: PathBuf,
    pub clip_uid: String,
    pub video_uid: String,
    pub scan_uid: String,
    pub frames: usize,
    pub path_length_m: f64,
    pub breaks: Vec<[usize; 2]>,
    /// The room each part of the clip walks in (parts are separated by breaks).
    pub part_rooms: Vec<usize>,
    pub queries: usize,
    /// Queries whose query frame is in a later visit of the room of their response track.
    pub cross_visit_queries: usize,
    pub baseline_posed: usize,
    pub baseline_good: usize,
}

fn uid(tag: &str, opts: &SynthOptions) -> String {
    let mut h = Sha256::new();
    h.update(tag.as_bytes());
    h.update(serde_json::to_vec(opts).unwrap_or_default());
    let d = h.finalize();
    let x: String = d.iter().take(16).map(|b| format!("{b:02x}")).collect();
    format!("{}-{}-{}-{}-{}", &x[0..8], &x[8..12], &x[12..16], &x[16..20], &x[20..32])
}

/// File name of video frame `i`.
pub fn frame_name(i: usize) -> String {
    format!("frame_{i:06}.jpg")
}

/// The least image motion (pixels, over the exposure) of a frame listed as blurred.
const MIN_BLUR_PX: f64 = 14.0;

/// The room of each part of the clip: part s in room s, or with revisits in room s mod R with
/// R = max(2, ⌈(breaks+1)/2⌉) rooms (2 breaks: A B A; 3: A B A B; 4: A B C A B).
pub fn part_rooms(opts: &SynthOptions) -> Vec<usize> {
    let parts = opts.breaks + 1;
    if !opts.revisits {
        return (0..parts).collect();
    }
    let rooms = parts.div_ceil(2).max(2);
    (0..parts).map(|s| s % rooms).collect()
}

/// Generates a clip into `out` (replacing an earlier synth output there; refusing any other
/// non-empty folder). Files are written into a staging folder and moved into place at the end.
pub fn generate(opts: &SynthOptions, out: &Path) -> Result<SynthSummary, SynthError> {
    opts.validate()?;
    if out.exists() {
        let non_empty = std::fs::read_dir(out).map_err(io_err(out))?.next().is_some();
        if non_empty && !out.join("clip.json").exists() {
            return Err(SynthError::NotOurs { path: out.to_path_buf() });
        }
    }
    let stage = io_util::staging_dir(out).map_err(io_err(out))?;
    let result = generate_into(opts, &stage, out);
    match result {
        Ok(s) => {
            io_util::commit_dir(&stage, out).map_err(io_err(out))?;
            Ok(s)
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&stage);
            Err(e)
        }
    }
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), SynthError> {
    std::fs::write(path, bytes).map_err(io_err(path))
}

fn write_json(path: &Path, v: &serde_json::Value) -> Result<(), SynthError> {
    let mut s = serde_json::to_string_pretty(v).map_err(|e| io_err(path)(std::io::Error::other(e)))?;
    s.push('\n');
    write(path, s.as_bytes())
}

fn generate_into(opts: &SynthOptions, dir: &Path, final_dir: &Path) -> Result<SynthSummary, SynthError> {
    let n = opts.frames;
    let cam = Intrinsics::for_size(opts.camera_model, opts.width, opts.height);
    let texels_per_m = (cam.focal() as f32 * 0.8).clamp(120.0, 400.0);
    let part_room = part_rooms(opts);
    let rooms = part_room.iter().max().map_or(1, |r| r + 1);
    let per_room = (2 * opts.queries.max(1)).div_ceil(rooms).max(4) + 1;
    let scene = scene::Scene::generate(opts.seed, rooms, per_room, texels_per_m);
    let cpath = path::CameraPath::generate(opts.seed, &scene, n, opts.fps, &part_room, opts.fast_turns);
    let poses: Vec<Rigid3> = (0..n).map(|f| cpath.frame_pose(f)).collect();
    let in_break: Vec<bool> = cpath.frame_room.iter().map(|r| r.is_none()).collect();
    let walking: Vec<bool> = in_break.iter().map(|b| !b).collect();
    let rates = hazards::HazardRates {
        bare_glances: opts.bare_glances,
        occluders: opts.occluders,
        exposure_jumps: opts.exposure_jumps,
    };
    let hz = hazards::plan(opts.seed, &walking, &rates, cam.width, cam.height);

    let (blurred, gains, jerk_dir) = frame_effects(opts, &in_break, &cpath, &hz);

    let images_dir = dir.join("images");
    let depth_dir = dir.join("depth");
    for d in [&images_dir, &depth_dir, &dir.join("gt/sparse/0"), &dir.join("baseline")] {
        std::fs::create_dir_all(d).map_err(io_err(d))?;
    }
    let table = render::RayTable::new(&cam, opts.supersample);
    let rendered: Vec<(Vec<groundtruth::ObjectPixels>, f64)> = (0..n)
        .into_par_iter()
        .map(|f| -> Result<_, SynthError> {
            let exposures =
                if blurred[f] { blur_exposures(&cpath, &cam, opts.fps, f, jerk_dir[f]) } else { vec![poses[f]] };
            let room = if hz.bare[f] { None } else { cpath.frame_room[f] };
            let mut img = render::render(&scene, &table, &exposures, room, gains[f]);
            if let Some(o) = &hz.occluder[f] {
                hazards::draw_occluder(&mut img, o, cam.width, cam.height, gains[f]);
            }
            let depth_scale = depth_error::apply(&mut img.depth, cam.width, cam.height, opts.seed, f, opts.depth_error);
            let jpg = output::jpeg_bytes(&img.rgb, cam.width, cam.height, opts.jpeg_quality)
                .map_err(io_err(&images_dir.join(frame_name(f))))?;
            write(&images_dir.join(frame_name(f)), &jpg)?;
            let stem = format!("frame_{f:06}");
            if matches!(opts.depth_format, DepthFormat::Pfm | DepthFormat::Both) {
                write(
                    &depth_dir.join(format!("{stem}.pfm")),
                    &output::pfm_mm_bytes(&img.depth, cam.width, cam.height),
                )?;
            }
            if matches!(opts.depth_format, DepthFormat::Npy | DepthFormat::Both) {
                let p = depth_dir.join(format!("{stem}.npy"));
                let b = output::npy_m_bytes(&img.depth, cam.width, cam.height).map_err(io_err(&p))?;
                write(&p, &b)?;
            }
            Ok((groundtruth::object_pixels(&img.ids, cam.width, &scene), depth_scale))
        })
        .collect::<Result<_, _>>()?;
    let (pixels, depth_scales): (Vec<_>, Vec<f64>) = rendered.into_iter().unzip();

    // Queries and tracks.
    let usable: Vec<bool> = (0..n).map(|f| !in_break[f] && !hz.bare[f]).collect();
    let visits = groundtruth::Visits { part: &cpath.frame_part, room: &cpath.frame_room, prefer_cross: opts.revisits };
    let queries = groundtruth::choose_queries(
        opts.seed,
        &scene,
        &poses,
        &cam,
        &pixels,
        &usable,
        &visits,
        opts.queries,
        opts.track_noise_px,
        opts.track_miss,
    );
    let cross_visit_queries = queries.iter().filter(|q| visits.is_cross(q)).count();
    if queries.len() < opts.queries {
        tracing::warn!(
            "only {} of {} queries have an object seen and then left before a later frame",
            queries.len(),
            opts.queries
        );
    }
    let ids = groundtruth::Ids {
        video_uid: uid("video", opts),
        clip_uid: uid("clip", opts),
        scan_uid: format!("synth_scan_{}", opts.seed),
    };
    let ann = groundtruth::annotations_json(opts.seed, &ids, &scene, &poses, &queries);
    write_json(&dir.join("annotations.json"), &ann)?;
    let (vq, annot, tracks) = groundtruth::vq2d_json(&ids, &cam, n, opts.fps, &queries);
    write_json(&dir.join("vq_queries.json"), &vq)?;
    write_json(&dir.join("vq2d_annot.json"), &annot)?;
    write_json(&dir.join("tracks.json"), &tracks)?;
    write_json(&dir.join("intrinsics.json"), &groundtruth::intrinsics_json(&ids.scan_uid, &cam))?;

    write_ground_truth(dir, &poses, &cam)?;

    let base = write_baseline(dir, opts, &poses, &usable)?;

    let path_length = path_length(&poses, &in_break);
    let breaks: Vec<[usize; 2]> = cpath.breaks.iter().map(|&(a, b)| [a, b]).collect();
    let query_list = query_list(&scene, &queries, &visits);
    let files = file_patterns(opts.depth_format);
    let clip = json!({
        "clip_uid": ids.clip_uid,
        "video_uid": ids.video_uid,
        "scan_uid": ids.scan_uid,
        "frames": n,
        "fps": opts.fps,
        "width": cam.width,
        "height": cam.height,
        "seed": opts.seed,
        "camera": {"model": cam.model.colmap().name(), "params": cam.params},
        "path_length_m": path_length,
        "breaks": breaks,
        "break_surface_depth_m": render::BREAK_SURFACE_DEPTH,
        "blurred_frames": (0..n).filter(|&f| blurred[f]).collect::<Vec<_>>(),
        "frame_room": cpath.frame_room,
        "frame_part": cpath.frame_part,
        "part_rooms": part_room.clone(),
        "fast_turn_frames": (0..n).filter(|&f| cpath.fast_turn_frames[f]).collect::<Vec<_>>(),
        "bare_frames": (0..n).filter(|&f| hz.bare[f]).collect::<Vec<_>>(),
        "occluded_frames": (0..n).filter(|&f| hz.occluder[f].is_some()).collect::<Vec<_>>(),
        "exposure_gains": gains,
        "depth_scale_bias": if opts.depth_error > 0.0 { json!(depth_scales) } else { json!(null) },
        "cross_visit_queries": cross_visit_queries,
        "queries": query_list,
        "world_from_annotation": [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
        "options": opts,
        "files": files,
        "scene": {"rooms": scene.rooms, "boxes": scene.boxes},
    });
    write_json(&dir.join("clip.json"), &clip)?;
    Ok(SynthSummary {
        out: final_dir.to_path_buf(),
        clip_uid: ids.clip_uid,
        video_uid: ids.video_uid,
        scan_uid: ids.scan_uid,
        frames: n,
        path_length_m: path_length,
        breaks,
        part_rooms: part_room.clone(),
        queries: queries.len(),
        cross_visit_queries,
        baseline_posed: base.num_posed(false),
        baseline_good: base.num_posed(true),
    })
}

/// Which frames are blurred (a share of the walk, and every fast head turn), each frame's
/// exposure gain, and the direction of a head jerk per frame (see MIN_BLUR_PX).
fn frame_effects(
    opts: &SynthOptions,
    in_break: &[bool],
    cpath: &path::CameraPath,
    hz: &hazards::Hazards,
) -> (Vec<bool>, Vec<f32>, Vec<f64>) {
    let n = in_break.len();
    let mut rng = rng::Rng::stream(opts.seed, "frames");
    let mut walk_frames: Vec<usize> = (0..n).filter(|&f| !in_break[f]).collect();
    for i in (1..walk_frames.len()).rev() {
        walk_frames.swap(i, rng.below(i + 1));
    }
    let n_blur = (opts.blur_fraction * walk_frames.len() as f64).round() as usize;
    let mut blurred = vec![false; n];
    for &f in &walk_frames[..n_blur] {
        blurred[f] = true;
    }
    // A fast head turn blurs its frames (the exposure sees the image sweep by).
    for f in 0..n {
        if cpath.fast_turn_frames[f] && !in_break[f] && !hz.bare[f] {
            blurred[f] = true;
        }
    }
    let gains: Vec<f32> =
        (0..n).map(|f| (1.0 + opts.exposure_jitter * rng.range(-1.0, 1.0)) as f32 * hz.gain[f]).collect();
    // The direction of a head jerk per blurred frame (see MIN_BLUR_PX below).
    let jerk_dir: Vec<f64> = (0..n).map(|_| rng.range(0.0, std::f64::consts::TAU)).collect();

    (blurred, gains, jerk_dir)
}

/// Path length over consecutive frames outside breaks.
fn path_length(poses: &[Rigid3], in_break: &[bool]) -> f64 {
    let mut path_length = 0.0;
    for f in 1..poses.len() {
        if !in_break[f] && !in_break[f - 1] {
            path_length += (poses[f].center() - poses[f - 1].center()).norm();
        }
    }
    path_length
}

/// The file patterns `clip.json` names.
fn file_patterns(depth_format: DepthFormat) -> BTreeMap<&'static str, &'static str> {
    let mut files = BTreeMap::new();
    files.insert("images", "images/frame_%06d.jpg");
    files.insert(
        "depth",
        match depth_format {
            DepthFormat::Pfm => "depth/frame_%06d.pfm (millimetres)",
            DepthFormat::Npy => "depth/frame_%06d.npy (metres)",
            DepthFormat::Both => "depth/frame_%06d.pfm (millimetres), depth/frame_%06d.npy (metres)",
            DepthFormat::None => "",
        },
    );
    files
}

/// The poses a blurred frame is exposed at: half a frame interval, sampled finely enough
/// (about 1.5 px apart) that the blur is a smear, not ghosts.
fn blur_exposures(cpath: &path::CameraPath, cam: &Intrinsics, fps: f64, f: usize, jerk_dir: f64) -> Vec<Rigid3> {
    let (a, b) = (cpath.pose_at((f as f64 - 0.25) / fps), cpath.pose_at((f as f64 + 0.25) / fps));
    let angle = crate::geometry::rotation_angle_deg(&(b.rotation * a.rotation.inverse())).to_radians();
    let shift = (b.center() - a.center()).norm();
    let px = (angle + shift) * cam.focal();
    // A blurred frame is a moment of fast head motion: where the walk itself moves the image
    // less than MIN_BLUR_PX during the exposure (a pause, a slow step), a head jerk in a random
    // direction adds the rest, so that every frame listed as blurred is visibly blurred.
    let jerk = (MIN_BLUR_PX - px).max(0.0) / cam.focal();
    let m = ((px.max(MIN_BLUR_PX) / 1.5).ceil() as usize).clamp(4, 32);
    let axis = nalgebra::Unit::new_normalize(nalgebra::Vector3::new(jerk_dir.cos(), jerk_dir.sin(), 0.0));
    (0..m)
        .map(|k| {
            let s = k as f64 / (m - 1) as f64 - 0.5;
            let p = cpath.pose_at((f as f64 + 0.5 * s) / fps);
            let r = nalgebra::UnitQuaternion::from_axis_angle(&axis, jerk * s) * p.rotation;
            Rigid3::new(r, -(r * p.center()))
        })
        .collect()
}

/// Ground truth poses: `gt/poses.json` and the COLMAP model `gt/sparse/0`.
fn write_ground_truth(dir: &Path, poses: &[Rigid3], cam: &Intrinsics) -> Result<(), SynthError> {
    let n = poses.len();
    let mut gt = PoseTable::with_len(n);
    for (f, p) in poses.iter().enumerate() {
        gt.frames[f] = Some(FramePose { cam_from_world: *p, good: true, source: "ground_truth".into() });
    }
    let gt_json = dir.join("gt/poses.json");
    gt.write_json(&gt_json).map_err(|e| io_err(&gt_json)(std::io::Error::other(e.to_string())))?;
    let mut rec = Reconstruction::default();
    rec.cameras.insert(1, cam.colmap_camera());
    for (f, p) in poses.iter().enumerate() {
        let id = f as u32 + 1;
        rec.images.insert(id, Image { id, cam_from_world: *p, camera_id: 1, name: frame_name(f), points2d: vec![] });
    }
    let model_dir = dir.join("gt/sparse/0");
    crate::colmap::model::write_model_bin(&rec, &model_dir)
        .map_err(|e| io_err(&model_dir)(std::io::Error::other(e.to_string())))?;

    Ok(())
}

/// The simulated Matterport-matching baseline, written as the npy pair and `poses.json`.
fn write_baseline(dir: &Path, opts: &SynthOptions, poses: &[Rigid3], usable: &[bool]) -> Result<PoseTable, SynthError> {
    let base = baseline::simulate(
        opts.seed,
        poses,
        usable,
        &baseline::BaselineOptions {
            coverage: opts.baseline_coverage,
            noise_m: opts.baseline_noise_m,
            noise_deg: opts.baseline_noise_deg,
            outliers: opts.baseline_outliers,
        },
    );
    let bdir = dir.join("baseline");
    base.write_npy(&bdir).map_err(|e| io_err(&bdir)(std::io::Error::other(e.to_string())))?;
    let bjson = bdir.join("poses.json");
    base.write_json(&bjson).map_err(|e| io_err(&bjson)(std::io::Error::other(e.to_string())))?;

    Ok(base)
}

/// The queries as `clip.json` lists them.
fn query_list(
    scene: &scene::Scene,
    queries: &[groundtruth::Query],
    visits: &groundtruth::Visits,
) -> Vec<serde_json::Value> {
    queries
        .iter()
        .map(|q| {
            let b = &scene.boxes[q.object as usize - 1];
            json!({
                "query_set": q.query_set,
                "dataset_uid": q.dataset_uid,
                "object_title": q.title,
                "object_id": q.object,
                "center_world": b.center,
                "query_frame": q.query_frame,
                "cross_visit": visits.is_cross(q),
                "response_track": [q.track.first().map(|p| p.fno), q.track.last().map(|p| p.fno)],
            })
        })
        .collect()
}
