//! COLMAP profiles: named sets of options per stage, stored as TOML in `colmap-profiles/`.
//!
//! ```toml
//! description = "one line: what this profile is for"
//! matcher = "sequential"            # or "exhaustive"
//! mapper_type = "incremental"       # or "global" (COLMAP 4.x's global mapper: --engine pycolmap)
//! [feature_extractor]
//! SiftExtraction.max_num_features = 2048
//! [matching]                        # options for whichever matcher runs (SiftMatching.*)
//! SiftMatching.max_num_matches = 16384
//! [sequential_matcher]
//! SequentialMatching.overlap = 10
//! [exhaustive_matcher]
//! ExhaustiveMatching.block_size = 50
//! [mapper]
//! Mapper.ba_global_max_num_iterations = 30
//! [bundle_adjuster]                 # chunked mapping's final adjustment (default: the mapper's
//! BundleAdjustment.max_num_iterations = 30   # global schedule and refine flags)
//! ```
//! Keys are COLMAP option names without the leading `--` (TOML dotted keys or sub-tables both
//! work); values are passed as `--Section.option value` (booleans as 1/0). The profiles shipped
//! in `colmap-profiles/` are built into the binary; a path to a `.toml` file works as well.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use super::options_version::MapperKind;

/// The profiles shipped with the crate (file name stem, TOML text).
pub const BUILTIN: &[(&str, &str)] = &[
    ("egoloc", include_str!("../../colmap-profiles/egoloc.toml")),
    ("colmap-default", include_str!("../../colmap-profiles/colmap-default.toml")),
    ("exhaustive", include_str!("../../colmap-profiles/exhaustive.toml")),
    ("fast", include_str!("../../colmap-profiles/fast.toml")),
    ("global", include_str!("../../colmap-profiles/global.toml")),
    ("long", include_str!("../../colmap-profiles/long.toml")),
];

/// The stage tables a profile may have.
pub const STAGE_TABLES: &[&str] =
    &["feature_extractor", "matching", "sequential_matcher", "exhaustive_matcher", "mapper", "bundle_adjuster"];

#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    #[error("profile {}: {source}", path.display())]
    Read { path: PathBuf, source: std::io::Error },
    #[error("profile {origin}: invalid TOML: {message}")]
    Toml { origin: String, message: String },
    #[error("profile {origin}: {message}")]
    Invalid { origin: String, message: String },
    #[error("no profile named `{name}` (built in: {}); give a name or a path to a .toml file", known.join(", "))]
    Unknown { name: String, known: Vec<String> },
}

/// Which matcher a profile runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Matcher {
    #[default]
    Sequential,
    Exhaustive,
}

impl Matcher {
    /// The COLMAP command.
    pub fn command(self) -> &'static str {
        match self {
            Matcher::Sequential => "sequential_matcher",
            Matcher::Exhaustive => "exhaustive_matcher",
        }
    }
}

/// One parsed profile.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Profile {
    /// Built-in name or file path it came from.
    pub name: String,
    pub description: String,
    pub matcher: Matcher,
    /// Stage table → ordered `(option, value)` pairs.
    pub stages: BTreeMap<String, Vec<(String, String)>>,
    /// `mapper_type = "global"`: the global mapper (GLOMAP, merged into COLMAP 4.0) instead
    /// of the incremental one.
    #[serde(default)]
    pub mapper_type: MapperKind,
    /// `loop_pairs = K`: after matching, K native loop-closure candidates per image, matched
    /// and verified by `matches_importer` (0 or absent: off). See `docs/loops.md`.
    #[serde(default)]
    pub loop_pairs: Option<usize>,
    /// `exact_matching = true`: match in Rust by exact nearest neighbours and verify with
    /// `matches_importer` (reproducible databases; see `src/matching`).
    #[serde(default)]
    pub exact_matching: Option<bool>,
    /// `[chunking]`: map the clip in overlapping windows and merge them (see
    /// `docs/reconstruct.md`); absent: one mapper over the whole clip.
    #[serde(default)]
    pub chunking: Option<ChunkingTable>,
}

/// A profile's `[chunking]` table; unset keys take `reconstruct`'s defaults.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ChunkingTable {
    pub frames: Option<usize>,
    pub overlap: Option<usize>,
    pub stride: Option<usize>,
    pub parallel: Option<usize>,
    pub min_shared: Option<usize>,
    pub final_ba: Option<bool>,
    pub shared_camera: Option<bool>,
    pub register_leftovers: Option<bool>,
}

impl ChunkingTable {
    fn parse(v: &toml::Value) -> Result<Self, String> {
        let t = v.as_table().ok_or("[chunking] must be a table")?;
        let mut c = ChunkingTable::default();
        for (k, v) in t {
            let count = || {
                v.as_integer()
                    .filter(|n| (0..=1_000_000).contains(n))
                    .map(|n| n as usize)
                    .ok_or_else(|| format!("[chunking] `{k}` must be a non-negative integer, not {v}"))
            };
            match k.as_str() {
                "frames" => c.frames = Some(count()?),
                "overlap" => c.overlap = Some(count()?),
                "stride" => c.stride = Some(count()?),
                "parallel" => c.parallel = Some(count()?),
                "min_shared" => c.min_shared = Some(count()?),
                "final_ba" | "shared_camera" | "register_leftovers" => {
                    let b = v.as_bool().ok_or_else(|| format!("[chunking] `{k}` must be true or false, not {v}"))?;
                    match k.as_str() {
                        "final_ba" => c.final_ba = Some(b),
                        "shared_camera" => c.shared_camera = Some(b),
                        _ => c.register_leftovers = Some(b),
                    }
                }
                other => {
                    return Err(format!(
                        "[chunking] has no key `{other}` (keys: frames, overlap, stride, parallel, min_shared, final_ba, shared_camera, register_leftovers)"
                    ));
                }
            }
        }
        Ok(c)
    }
}

impl Profile {
    /// Parses profile TOML; `origin` names it in errors.
    pub fn parse(origin: &str, text: &str) -> Result<Self, ProfileError> {
        let value: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| ProfileError::Toml { origin: origin.to_string(), message: e.to_string() })?;
        let invalid = |message: String| ProfileError::Invalid { origin: origin.to_string(), message };
        let mut p = Profile { name: origin.to_string(), ..Default::default() };
        for (key, v) in &value {
            match key.as_str() {
                "description" => {
                    p.description =
                        v.as_str().ok_or_else(|| invalid("`description` must be a string".into()))?.to_string()
                }
                "matcher" => {
                    p.matcher = match v.as_str() {
                        Some("sequential") => Matcher::Sequential,
                        Some("exhaustive") => Matcher::Exhaustive,
                        _ => {
                            return Err(invalid(format!(
                                "`matcher` must be \"sequential\" or \"exhaustive\", not {v}"
                            )));
                        }
                    }
                }
                "mapper_type" => {
                    p.mapper_type = match v.as_str() {
                        Some("incremental") => MapperKind::Incremental,
                        Some("global") => MapperKind::Global,
                        _ => {
                            return Err(invalid(format!(
                                "`mapper_type` must be \"incremental\" or \"global\", not {v}"
                            )));
                        }
                    }
                }
                "loop_pairs" => {
                    let k = v
                        .as_integer()
                        .filter(|k| (0..=100).contains(k))
                        .ok_or_else(|| invalid(format!("`loop_pairs` must be an integer in 0..=100, not {v}")))?;
                    p.loop_pairs = Some(k as usize);
                }
                "exact_matching" => {
                    p.exact_matching = Some(
                        v.as_bool()
                            .ok_or_else(|| invalid(format!("`exact_matching` must be true or false, not {v}")))?,
                    );
                }
                "chunking" => p.chunking = Some(ChunkingTable::parse(v).map_err(invalid)?),
                stage if STAGE_TABLES.contains(&stage) => {
                    let table = v.as_table().ok_or_else(|| invalid(format!("[{stage}] must be a table of options")))?;
                    let mut opts = Vec::new();
                    flatten(stage, "", table, &mut opts).map_err(invalid)?;
                    p.stages.insert(stage.to_string(), opts);
                }
                other => {
                    let near = STAGE_TABLES
                        .iter()
                        .chain(
                            ["description", "matcher", "mapper_type", "loop_pairs", "exact_matching", "chunking"]
                                .iter(),
                        )
                        .min_by_key(|c| strsim::levenshtein(other, c))
                        .copied()
                        .unwrap_or("mapper");
                    return Err(invalid(format!("unknown key `{other}` (did you mean `{near}`?)")));
                }
            }
        }
        Ok(p)
    }

    /// A built-in profile by name, or a TOML file by path.
    pub fn load(name_or_path: &str) -> Result<Self, ProfileError> {
        let path = Path::new(name_or_path);
        if name_or_path.ends_with(".toml") || path.components().count() > 1 || path.is_file() {
            let text = std::fs::read_to_string(path)
                .map_err(|source| ProfileError::Read { path: path.to_path_buf(), source })?;
            return Self::parse(name_or_path, &text);
        }
        match BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
            Some((n, text)) => Self::parse(n, text),
            None => Err(ProfileError::Unknown {
                name: name_or_path.to_string(),
                known: BUILTIN.iter().map(|(n, _)| n.to_string()).collect(),
            }),
        }
    }

    /// Every built-in profile.
    pub fn builtins() -> Vec<Self> {
        BUILTIN.iter().filter_map(|(n, t)| Self::parse(n, t).ok()).collect()
    }

    /// The options of one stage table (empty when absent).
    pub fn stage(&self, table: &str) -> &[(String, String)] {
        self.stages.get(table).map(Vec::as_slice).unwrap_or(&[])
    }
}

fn flatten(stage: &str, prefix: &str, table: &toml::Table, out: &mut Vec<(String, String)>) -> Result<(), String> {
    for (k, v) in table {
        let k = k.trim_start_matches("--");
        let name = if prefix.is_empty() { k.to_string() } else { format!("{prefix}.{k}") };
        let value = match v {
            toml::Value::String(s) => s.clone(),
            toml::Value::Integer(i) => i.to_string(),
            toml::Value::Float(f) => f.to_string(),
            toml::Value::Boolean(b) => if *b { "1" } else { "0" }.to_string(),
            toml::Value::Table(t) => {
                flatten(stage, &name, t, out)?;
                continue;
            }
            other => {
                return Err(format!("[{stage}] `{name}`: unsupported value {other} (use a string, number or boolean)"));
            }
        };
        out.push((name, value));
    }
    Ok(())
}

/// Sets `name` to `value` in `opts`, replacing an existing entry.
pub fn set_option(opts: &mut Vec<(String, String)>, name: &str, value: impl Into<String>) {
    let value = value.into();
    match opts.iter_mut().find(|(k, _)| k == name) {
        Some(e) => e.1 = value,
        None => opts.push((name.to_string(), value)),
    }
}

/// The value of `name` in `opts`.
pub fn get_option<'a>(opts: &'a [(String, String)], name: &str) -> Option<&'a str> {
    opts.iter().find(|(k, _)| k == name).map(|(_, v)| v.as_str())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunking_table_is_parsed_and_checked() {
        let head = "description = \"\"\nmatcher = \"sequential\"\n";
        let p =
            Profile::parse("t", &format!("{head}[chunking]\nframes = 80\noverlap = 20\nfinal_ba = false\n")).unwrap();
        let c = p.chunking.unwrap();
        assert_eq!((c.frames, c.overlap, c.parallel, c.final_ba), (Some(80), Some(20), None, Some(false)));
        for (bad, needle) in [
            ("[chunking]\nframes = -3\n", "`frames` must be a non-negative integer"),
            ("[chunking]\nfinal_ba = 1\n", "`final_ba` must be true or false"),
            ("[chunking]\nwindow = 3\n", "[chunking] has no key `window`"),
            ("chunking = 3\n", "[chunking] must be a table"),
        ] {
            let e = Profile::parse("t", &format!("{head}{bad}")).unwrap_err().to_string();
            assert!(e.contains(needle), "{bad}: {e}");
        }
        assert!(Profile::load("long").unwrap().chunking.is_some());
    }

    #[test]
    fn exact_matching_key_is_a_boolean() {
        let p = Profile::parse("t", "description = \"\"\nmatcher = \"sequential\"\nexact_matching = true\n").unwrap();
        assert_eq!(p.exact_matching, Some(true));
        let e = Profile::parse("t", "description = \"\"\nexact_matching = 1\n").unwrap_err().to_string();
        assert!(e.contains("`exact_matching` must be true or false, not 1"), "{e}");
        let e = Profile::parse("t", "description = \"\"\nexact_matchin = true\n").unwrap_err().to_string();
        assert!(e.contains("did you mean `exact_matching`"), "{e}");
    }

    #[test]
    fn loop_pairs_key_is_an_integer_in_range() {
        let p = Profile::parse("t", "description = \"\"\nmatcher = \"sequential\"\nloop_pairs = 3\n").unwrap();
        assert_eq!(p.loop_pairs, Some(3));
        for bad in ["loop_pairs = -1", "loop_pairs = 101", "loop_pairs = \"3\""] {
            let e = Profile::parse("t", &format!("description = \"\"\n{bad}\n")).unwrap_err().to_string();
            assert!(e.contains("`loop_pairs` must be an integer in 0..=100"), "{bad}: {e}");
        }
        let e = Profile::parse("t", "loop_pair = 3\n").unwrap_err().to_string();
        assert!(e.contains("did you mean `loop_pairs`"), "{e}");
    }

    #[test]
    fn builtins_parse_with_descriptions() {
        let all = Profile::builtins();
        assert_eq!(all.len(), BUILTIN.len());
        for p in &all {
            assert!(!p.description.is_empty(), "{} has no description", p.name);
        }
        let ego = Profile::load("egoloc").unwrap();
        let m = ego.stage("mapper");
        assert_eq!(get_option(m, "Mapper.ba_global_max_num_iterations"), Some("30"));
        assert_eq!(get_option(m, "Mapper.ba_global_images_ratio"), Some("1.4"));
        assert_eq!(get_option(m, "Mapper.ba_global_max_refinements"), Some("3"));
        assert_eq!(get_option(m, "Mapper.ba_global_points_freq"), Some("200000"));
        assert_eq!(Profile::load("exhaustive").unwrap().matcher, Matcher::Exhaustive);
    }

    #[test]
    fn dotted_keys_subtables_and_bools() {
        let p = Profile::parse(
            "t",
            "description = \"x\"\n[mapper]\nMapper.multiple_models = true\n[mapper.ImageReader]\ncamera_model = \"PINHOLE\"\n[feature_extractor]\n\"--SiftExtraction.peak_threshold\" = 0.01\n",
        )
        .unwrap();
        assert_eq!(get_option(p.stage("mapper"), "Mapper.multiple_models"), Some("1"));
        assert_eq!(get_option(p.stage("mapper"), "ImageReader.camera_model"), Some("PINHOLE"));
        assert_eq!(get_option(p.stage("feature_extractor"), "SiftExtraction.peak_threshold"), Some("0.01"));
    }

    #[test]
    fn bad_profiles_are_named_errors() {
        let e = Profile::parse("bad.toml", "[maper]\nx = 1\n").unwrap_err().to_string();
        assert!(e.contains("bad.toml") && e.contains("`maper`") && e.contains("`mapper`"), "{e}");
        let e = Profile::parse("bad.toml", "matcher = \"vocab\"\n").unwrap_err().to_string();
        assert!(e.contains("matcher"), "{e}");
        let e = Profile::load("nope").unwrap_err().to_string();
        assert!(e.contains("nope") && e.contains("egoloc"), "{e}");
        let e = Profile::parse("bad.toml", "[mapper\n").unwrap_err().to_string();
        assert!(e.contains("invalid TOML"), "{e}");
    }
}
