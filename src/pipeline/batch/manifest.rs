//! The batch manifest: which clips to run, with which inputs and which stages.
//!
//! A manifest is TOML or JSON (chosen by the file extension, `.json` → JSON, anything else →
//! TOML). It has an optional output folder, optional `defaults` applied to every clip, and a
//! list of clips (`[[clip]]` in TOML, `"clips": [...]` in JSON; both keys are accepted in both).
//! Relative paths are relative to the manifest's folder. Unknown keys are errors (a typo must
//! not silently drop an input), and every error names the manifest and the clip.
//!
//! ```toml
//! out = "runs"
//! [defaults]
//! profile = "fast"
//! [[clip]]
//! id = "kitchen_01"
//! video = "videos/kitchen_01.mp4"      # or: images = "frames/kitchen_01"
//! reference = "baseline/kitchen_01/poses.json"
//! annotations = "vq3d_val.json"
//! tracks = "vq2d/kitchen_01.json"
//! depth = "depth/kitchen_01"
//! intrinsics = "scan_to_intrinsics.json"
//! scan = "unict_Baker_32"               # reconstruct with that scan's fixed fisheye camera
//! ground_truth = "gt/sparse/0"          # reconstruct --ground-truth: centre RMSE in the summary
//! loop_pairs = 3                        # reconstruct --loop-pairs: native loop-closure pairs
//! retrieve = 20                         # reconstruct --retrieve: frames the mapper left, registered
//! fill_gaps = 3                         # register --fill-gaps 3 --database WS/database.db
//! depth_anchor = true                   # register --depth <depth>: sub-models on one frame's depth
//! # vocab_tree = "trees/vocab.bin"      # or COLMAP's own loop detection with a tree
//! # exact_matching = true               # reconstruct --exact-matching: reproducible database
//! # no_space_check = true               # reconstruct --no-space-check: start on a tight disk
//! chunk_frames = 120                    # reconstruct --chunk-frames: chunked mapping (long clips)
//! chunk_overlap = 30                    # --chunk-overlap; parallel_chunks = 2: --parallel-chunks
//! # chunk_stride = 2                    # --chunk-stride: windows map every second frame
//! stages = ["reconstruct", "register", "localize", "evaluate"]
//! ```

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::colmap::profile::Matcher;
use crate::register::Method;
use crate::vq3d::localize::{DepthSource, FrameChoice};
use crate::vq3d::metrics::Convention;

/// The pipeline stages a batch can run for a clip, in their only possible order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    Reconstruct,
    Register,
    Localize,
    Evaluate,
}

impl Stage {
    pub const ALL: [Stage; 4] = [Stage::Reconstruct, Stage::Register, Stage::Localize, Stage::Evaluate];

    pub fn name(self) -> &'static str {
        match self {
            Stage::Reconstruct => "reconstruct",
            Stage::Register => "register",
            Stage::Localize => "localize",
            Stage::Evaluate => "evaluate",
        }
    }

    pub fn from_name(s: &str) -> Option<Stage> {
        Stage::ALL.into_iter().find(|st| st.name() == s)
    }
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Camera parameters: `"f,cx,cy,k1,k2"` or a list of numbers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum CameraParams {
    Text(String),
    List(Vec<f64>),
}

impl CameraParams {
    pub fn to_text(&self) -> String {
        match self {
            CameraParams::Text(s) => s.clone(),
            CameraParams::List(v) => v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(","),
        }
    }
}

/// One clip as written in the manifest (also the `defaults` table): every field optional.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClipFields {
    pub id: Option<String>,
    pub video: Option<PathBuf>,
    pub images: Option<PathBuf>,
    pub profile: Option<String>,
    /// `reconstruct --engine`: `auto` (default), `colmap` or `pycolmap`.
    pub engine: Option<crate::engine::Engine>,
    pub camera_model: Option<String>,
    pub camera_params: Option<CameraParams>,
    pub stride: Option<u32>,
    pub fps: Option<f64>,
    pub max_image_size: Option<u32>,
    pub matcher: Option<Matcher>,
    /// Seconds for the whole reconstruction of this clip.
    pub timeout: Option<f64>,
    /// Reference poses (ours, EgoLoc JSON, or the folder of the Ego4D npy pair).
    pub reference: Option<PathBuf>,
    /// `register --method`.
    pub register_method: Option<Method>,
    /// `register --fill-gaps N --database WS/database.db` (0 = off).
    pub fill_gaps: Option<usize>,
    /// `depth_anchor = true`: `register --depth` with the clip's `depth` folder.
    #[serde(default)]
    pub depth_anchor: Option<bool>,
    pub annotations: Option<PathBuf>,
    pub tracks: Option<PathBuf>,
    pub depth: Option<PathBuf>,
    pub intrinsics: Option<PathBuf>,
    /// Scan uid in `intrinsics` (a `scan_to_intrinsics.json`): `reconstruct --intrinsics FILE
    /// --scan UID`, the scan's RADIAL_FISHEYE camera fixed in the mapper.
    pub scan: Option<String>,
    /// Known poses for `reconstruct --ground-truth` (a COLMAP model, sparse/ folder or poses file).
    pub ground_truth: Option<PathBuf>,
    /// `reconstruct --loop-pairs K`: K native loop-closure candidates per image after
    /// sequential matching (0 turns off a profile's `loop_pairs`).
    pub loop_pairs: Option<usize>,
    /// `reconstruct --retrieve K`: the frames the mapper left, matched with their K most
    /// similar registered frames and registered where COLMAP can (0 = off).
    pub retrieve: Option<usize>,
    /// `reconstruct --vocab-tree FILE`: COLMAP's own loop detection with that tree.
    pub vocab_tree: Option<PathBuf>,
    /// `exact_matching = true`: `reconstruct --exact-matching` (reproducible databases).
    #[serde(default)]
    pub exact_matching: Option<bool>,
    /// `no_space_check = true`: `reconstruct --no-space-check`.
    #[serde(default)]
    pub no_space_check: Option<bool>,
    /// `reconstruct --chunk-frames N` (0 turns off a profile's chunking).
    pub chunk_frames: Option<usize>,
    /// `reconstruct --chunk-overlap K`.
    pub chunk_overlap: Option<usize>,
    /// `reconstruct --parallel-chunks J`.
    pub parallel_chunks: Option<usize>,
    /// `reconstruct --chunk-stride S`.
    pub chunk_stride: Option<usize>,
    /// `localize --frame`.
    pub query_frame: Option<FrameChoice>,
    /// `localize --depth-source`.
    pub depth_source: Option<DepthSource>,
    /// `evaluate --convention`.
    pub convention: Option<Convention>,
    pub stages: Option<Vec<Stage>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ManifestFile {
    out: Option<PathBuf>,
    #[serde(default)]
    defaults: ClipFields,
    #[serde(alias = "clip", default)]
    clips: Vec<ClipFields>,
}

/// The input of a clip's reconstruction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClipInput {
    Video(PathBuf),
    Images(PathBuf),
}

/// A clip with defaults applied, paths made absolute and stages decided.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClipSpec {
    pub id: String,
    pub input: ClipInput,
    pub profile: String,
    #[serde(default)]
    pub engine: crate::engine::Engine,
    pub camera_model: Option<String>,
    pub camera_params: Option<String>,
    pub stride: Option<u32>,
    pub fps: Option<f64>,
    pub max_image_size: Option<u32>,
    pub matcher: Option<Matcher>,
    pub timeout: Option<f64>,
    pub reference: Option<PathBuf>,
    pub register_method: Option<Method>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fill_gaps: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_anchor: Option<bool>,
    pub annotations: Option<PathBuf>,
    pub tracks: Option<PathBuf>,
    pub depth: Option<PathBuf>,
    pub intrinsics: Option<PathBuf>,
    pub scan: Option<String>,
    pub ground_truth: Option<PathBuf>,
    pub loop_pairs: Option<usize>,
    pub retrieve: Option<usize>,
    pub vocab_tree: Option<PathBuf>,
    #[serde(default)]
    pub exact_matching: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub no_space_check: Option<bool>,
    #[serde(default)]
    pub chunk_frames: Option<usize>,
    #[serde(default)]
    pub chunk_overlap: Option<usize>,
    #[serde(default)]
    pub parallel_chunks: Option<usize>,
    #[serde(default)]
    pub chunk_stride: Option<usize>,
    pub query_frame: Option<FrameChoice>,
    pub depth_source: Option<DepthSource>,
    pub convention: Option<Convention>,
    pub stages: Vec<Stage>,
}

/// A parsed, validated manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub path: PathBuf,
    /// The output folder named in the manifest (absolute), if any.
    pub out: Option<PathBuf>,
    pub clips: Vec<ClipSpec>,
}

#[derive(Debug, thiserror::Error)]
pub enum ManifestError {
    #[error("cannot read manifest {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("manifest {path} is not valid {format}: {message}")]
    Syntax { path: PathBuf, format: &'static str, message: String },
    #[error("manifest {path}: {what}")]
    Invalid { path: PathBuf, what: String },
}

const DEFAULT_PROFILE: &str = "egoloc";

impl Manifest {
    /// Reads and validates a manifest file.
    pub fn load(path: &Path) -> Result<Manifest, ManifestError> {
        let text =
            std::fs::read_to_string(path).map_err(|source| ManifestError::Read { path: path.to_owned(), source })?;
        let is_json = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("json"));
        Self::parse(&text, is_json, path)
    }

    /// Parses manifest text; `path` names it in errors and anchors relative paths.
    pub fn parse(text: &str, is_json: bool, path: &Path) -> Result<Manifest, ManifestError> {
        let file: ManifestFile = if is_json {
            serde_json::from_str(text).map_err(|e| ManifestError::Syntax {
                path: path.to_owned(),
                format: "JSON",
                message: e.to_string(),
            })?
        } else {
            toml::from_str(text).map_err(|e| ManifestError::Syntax {
                path: path.to_owned(),
                format: "TOML",
                message: e.to_string(),
            })?
        };
        let base = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        let base = std::path::absolute(base).unwrap_or_else(|_| base.to_owned());
        let invalid = |what: String| ManifestError::Invalid { path: path.to_owned(), what };
        if file.defaults.id.is_some() {
            return Err(invalid("`defaults` cannot set `id`".into()));
        }
        if file.clips.is_empty() {
            return Err(invalid("no clips (expected at least one `[[clip]]` table or a `clips` list)".into()));
        }
        let mut seen = HashSet::new();
        let mut clips = Vec::with_capacity(file.clips.len());
        for (i, c) in file.clips.iter().enumerate() {
            let spec = resolve_clip(i, c, &file.defaults, &base).map_err(invalid)?;
            if !seen.insert(spec.id.clone()) {
                return Err(invalid(format!("clip {i}: duplicate id `{}`", spec.id)));
            }
            clips.push(spec);
        }
        Ok(Manifest { path: path.to_owned(), out: file.out.map(|o| abs(&base, &o)), clips })
    }
}

fn abs(base: &Path, p: &Path) -> PathBuf {
    if p.is_absolute() { p.to_owned() } else { base.join(p) }
}

/// A clip id becomes a folder name: letters, digits, `.`, `_`, `-`, not starting with `.`.
fn check_id(id: &str) -> Result<(), String> {
    if id.is_empty() {
        return Err("empty id".into());
    }
    if id.starts_with('.') {
        return Err(format!("id `{id}` must not start with `.`"));
    }
    if let Some(bad) = id.chars().find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'))) {
        return Err(format!("id `{id}` contains `{bad}` (allowed: letters, digits, `.`, `_`, `-`)"));
    }
    Ok(())
}

fn resolve_clip(i: usize, c: &ClipFields, d: &ClipFields, base: &Path) -> Result<ClipSpec, String> {
    let id = c.id.clone().ok_or_else(|| format!("clip {i}: missing `id`"))?;
    check_id(&id).map_err(|e| format!("clip {i}: {e}"))?;
    let who = format!("clip {i} (`{id}`)");
    macro_rules! pick {
        ($f:ident) => {
            c.$f.clone().or_else(|| d.$f.clone())
        };
    }
    let p = |v: Option<PathBuf>| v.map(|x| abs(base, &x));
    let input = match (c.video.as_ref(), c.images.as_ref()) {
        (Some(_), Some(_)) => return Err(format!("{who}: give either `video` or `images`, not both")),
        (Some(v), None) => ClipInput::Video(abs(base, v)),
        (None, Some(im)) => ClipInput::Images(abs(base, im)),
        (None, None) => return Err(format!("{who}: missing `video` or `images`")),
    };
    if d.video.is_some() || d.images.is_some() {
        return Err("`defaults` cannot set `video` or `images` (they are per clip)".into());
    }
    let stride = pick!(stride);
    let fps = pick!(fps);
    if stride.is_some() && fps.is_some() {
        return Err(format!("{who}: give either `stride` or `fps`, not both"));
    }
    if stride == Some(0) {
        return Err(format!("{who}: `stride` must be at least 1"));
    }
    if let Some(f) = fps {
        crate::pipeline::limits::check_fps(f).map_err(|e| format!("{who}: `fps` {e}"))?;
    }
    if let Some(t) = pick!(timeout) {
        crate::pipeline::limits::timeout_from_secs(t).map_err(|e| format!("{who}: `timeout` {e}"))?;
    }
    if let Some(scan) = pick!(scan) {
        if scan.trim().is_empty() {
            return Err(format!("{who}: `scan` is empty (expected a scan uid of the `intrinsics` file)"));
        }
        if pick!(intrinsics).is_none() {
            return Err(format!(
                "{who}: `scan = \"{scan}\"` needs an `intrinsics` file (a scan_to_intrinsics.json holding that scan)"
            ));
        }
        if pick!(camera_params).is_some() {
            return Err(format!(
                "{who}: give `camera_params` or `scan` (with `intrinsics`), not both: both set the camera parameters"
            ));
        }
        if let Some(m) = pick!(camera_model)
            && !m.eq_ignore_ascii_case("RADIAL_FISHEYE")
        {
            return Err(format!("{who}: `scan` sets a RADIAL_FISHEYE camera; `camera_model = \"{m}\"` contradicts it"));
        }
    }
    if let Some(k) = pick!(loop_pairs) {
        crate::pipeline::limits::check_loop_pairs(k).map_err(|e| format!("{who}: `loop_pairs` {e}"))?;
    }
    if pick!(depth_anchor) == Some(true) && pick!(depth).is_none() {
        return Err(format!("{who}: `depth_anchor = true` needs `depth`, the folder of the clip's depth maps"));
    }
    if let Some(k) = pick!(retrieve) {
        crate::pipeline::limits::check_loop_pairs(k).map_err(|e| format!("{who}: `retrieve` {e}"))?;
    }
    // The chunking numbers on their own; against each other (and a profile's `[chunking]`)
    // when reconstruct resolves them.
    if let Some(n) = pick!(chunk_frames)
        && n != 0
        && n < 10
    {
        return Err(format!(
            "{who}: `chunk_frames` {n} is too small: a window needs at least 10 frames (0 turns chunking off)"
        ));
    }
    if pick!(chunk_overlap) == Some(0) {
        return Err(format!("{who}: `chunk_overlap` must be at least 1"));
    }
    if pick!(parallel_chunks) == Some(0) {
        return Err(format!("{who}: `parallel_chunks` must be at least 1"));
    }
    if let Some(s) = pick!(chunk_stride)
        && !(1..=crate::pipeline::chunked::windows::MAX_STRIDE).contains(&s)
    {
        return Err(format!(
            "{who}: `chunk_stride` {s} must be between 1 and {}",
            crate::pipeline::chunked::windows::MAX_STRIDE
        ));
    }
    if let (Some(n), Some(k)) = (pick!(chunk_frames), pick!(chunk_overlap))
        && n != 0
        && k > n / 2
    {
        return Err(format!("{who}: `chunk_overlap` {k} must be at most half of `chunk_frames` {n}"));
    }
    if pick!(vocab_tree).is_some() && pick!(matcher) == Some(Matcher::Exhaustive) {
        // COLMAP's loop detection is an option of the sequential matcher only.
        return Err(format!("{who}: `vocab_tree` is for the sequential matcher, not `matcher = \"exhaustive\"`"));
    }
    if pick!(vocab_tree).is_some() && pick!(exact_matching) == Some(true) {
        return Err(format!(
            "{who}: `exact_matching` has no vocabulary-tree loop detection (`vocab_tree`): use `loop_pairs`"
        ));
    }
    let mut spec = ClipSpec {
        id: id.clone(),
        input,
        profile: pick!(profile).unwrap_or_else(|| DEFAULT_PROFILE.to_string()),
        engine: pick!(engine).unwrap_or_default(),
        camera_model: pick!(camera_model),
        camera_params: pick!(camera_params).map(|c| c.to_text()),
        stride,
        fps,
        max_image_size: pick!(max_image_size),
        matcher: pick!(matcher),
        timeout: pick!(timeout),
        reference: p(pick!(reference)),
        register_method: pick!(register_method),
        fill_gaps: pick!(fill_gaps).filter(|&n| n > 0),
        depth_anchor: pick!(depth_anchor).filter(|&on| on),
        annotations: p(pick!(annotations)),
        tracks: p(pick!(tracks)),
        depth: p(pick!(depth)),
        intrinsics: p(pick!(intrinsics)),
        scan: pick!(scan),
        ground_truth: p(pick!(ground_truth)),
        loop_pairs: pick!(loop_pairs),
        retrieve: pick!(retrieve),
        vocab_tree: p(pick!(vocab_tree)),
        exact_matching: pick!(exact_matching),
        no_space_check: pick!(no_space_check),
        chunk_frames: pick!(chunk_frames),
        chunk_overlap: pick!(chunk_overlap),
        parallel_chunks: pick!(parallel_chunks),
        chunk_stride: pick!(chunk_stride),
        query_frame: pick!(query_frame),
        depth_source: pick!(depth_source),
        convention: pick!(convention),
        stages: Vec::new(),
    };
    spec.stages = decide_stages(&spec, pick!(stages), &who)?;
    Ok(spec)
}

/// The clip's stages: the listed ones, each with its inputs, or every leading stage whose
/// inputs the clip has.
fn decide_stages(spec: &ClipSpec, listed: Option<Vec<Stage>>, who: &str) -> Result<Vec<Stage>, String> {
    let Some(list) = listed else {
        return Ok(Stage::ALL.into_iter().take_while(|st| missing_inputs(spec, *st).is_empty()).collect());
    };
    check_stages(&list).map_err(|e| format!("{who}: {e}"))?;
    for st in &list {
        let missing = missing_inputs(spec, *st);
        if !missing.is_empty() {
            return Err(format!("{who}: stage `{st}` needs {}", missing.join(", ")));
        }
    }
    Ok(list)
}

/// Stages must start with `reconstruct` and follow the pipeline order without gaps.
fn check_stages(list: &[Stage]) -> Result<(), String> {
    if list.is_empty() {
        return Err("`stages` is empty".into());
    }
    for (k, st) in list.iter().enumerate() {
        if *st != Stage::ALL[k] {
            let expected: Vec<&str> = Stage::ALL[..list.len().min(4)].iter().map(|s| s.name()).collect();
            return Err(format!(
                "`stages` must be a leading part of reconstruct, register, localize, evaluate in that order \
                 (expected {expected:?}, got `{st}` at position {k})"
            ));
        }
    }
    Ok(())
}

/// The manifest fields a stage needs that this clip does not give.
fn missing_inputs(c: &ClipSpec, st: Stage) -> Vec<&'static str> {
    let mut m = Vec::new();
    match st {
        Stage::Reconstruct => {}
        Stage::Register => {
            if c.reference.is_none() {
                m.push("`reference`");
            }
        }
        Stage::Localize => {
            for (name, v) in
                [("`annotations`", &c.annotations), ("`tracks`", &c.tracks), ("`intrinsics`", &c.intrinsics)]
            {
                if v.is_none() {
                    m.push(name);
                }
            }
        }
        Stage::Evaluate => {
            if c.annotations.is_none() {
                m.push("`annotations`");
            }
        }
    }
    m
}

#[cfg(test)]
#[path = "manifest_tests.rs"]
mod tests;
