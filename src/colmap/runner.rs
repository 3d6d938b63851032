//! Running the COLMAP binary: version detection, option validation against the installed
//! binary's own `-h` listing (with translation of options renamed between versions), and one
//! stage as a child process.
//!
//! Every child runs in its own process group, so that cancellation (Ctrl-C, a timeout, or the
//! future being dropped) ends COLMAP and anything it started. Its stdout and stderr go to a
//! per-stage log file; progress is parsed from COLMAP's own stdout lines into an indicatif bar.

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::process::{self, Cancel, CancelReason};

/// What went wrong while talking to COLMAP.
#[derive(Debug, thiserror::Error)]
pub enum RunnerError {
    #[error("cannot run `{program}`: {source} (is COLMAP installed and on PATH?)")]
    Spawn { program: String, source: std::io::Error },
    #[error("`{program} -h` printed no version line (first line: {line:?}); expected `COLMAP X.Y …`")]
    Version { program: String, line: String },
    #[error(
        "option `--{option}` is not an option of `colmap {command}` ({version}){}{}",
        super::options_version::added_in(option).map(|(a, b)| format!(", which predates COLMAP {a}.{b} that added it")).unwrap_or_default(),
        suggestion.as_ref().map(|s| format!("; did you mean `--{s}`?")).unwrap_or_default()
    )]
    UnknownOption { command: String, option: String, suggestion: Option<String>, version: String },
    #[error(
        "option `--{option}` of `colmap {command}` is ambiguous: it is a prefix of {}; did you mean `--{suggestion}`? (give the full option name)",
        candidates.iter().map(|c| format!("`--{c}`")).collect::<Vec<_>>().join(", ")
    )]
    AmbiguousOption { command: String, option: String, candidates: Vec<String>, suggestion: String },
    #[error("option `--{option}` of `colmap {command}` is an abbreviation of `--{full}`: give the full option name")]
    AbbreviatedOption { command: String, option: String, full: String },
    #[error("`colmap {command} -h` listed no options; is `{command}` a COLMAP command?")]
    NoOptions { command: String },
    #[error("{stage}: writing the log {}: {source}", path.display())]
    Log { stage: String, path: PathBuf, source: std::io::Error },
    #[error("{stage}: COLMAP failed ({status}); log {}; last lines:\n{tail}", log.display())]
    Failed {
        stage: String,
        status: String,
        log: PathBuf,
        tail: String,
        /// How the child ended, for the failure's cause (boxed: errors stay small).
        end: Box<ChildEnd>,
    },
    #[error("{stage}: interrupted ({reason}); COLMAP's process group was killed")]
    Cancelled { stage: String, reason: CancelReason },
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// How a failed child ended, beyond its exit status.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ChildEnd {
    /// The signal that ended the child (the status says it too).
    pub signal: Option<i32>,
    /// The child's peak resident set (see [`process::Finished::peak_rss_bytes`]).
    pub peak_rss_bytes: Option<u64>,
    /// The log could not be written while the child ran (a full disk).
    pub log_error: Option<String>,
}

/// The installed COLMAP's version, from the first line of `colmap -h`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ColmapVersion {
    pub major: u32,
    pub minor: u32,
    pub patch: u32,
    /// Whether the build has CUDA (`without CUDA` in the banner means it has not).
    pub cuda: bool,
    /// The banner line as printed.
    pub banner: String,
}

impl ColmapVersion {
    /// Parses `COLMAP 3.8 -- Structure-from-Motion …` / `COLMAP 3.12.3 (Commit …)`.
    pub fn parse(text: &str) -> Option<Self> {
        let line = text.lines().map(str::trim).find(|l| !l.is_empty())?;
        let rest = line.strip_prefix("COLMAP")?.trim_start();
        let ver: String = rest.chars().take_while(|c| c.is_ascii_digit() || *c == '.').collect();
        let mut parts = ver.split('.').filter(|s| !s.is_empty()).map(|s| s.parse::<u32>());
        let major = parts.next()?.ok()?;
        let minor = parts.next().unwrap_or(Ok(0)).ok()?;
        let patch = parts.next().unwrap_or(Ok(0)).ok()?;
        let cuda = text.contains("with CUDA") && !text.contains("without CUDA");
        Some(Self { major, minor, patch, cuda, banner: line.to_string() })
    }

    pub fn at_least(&self, major: u32, minor: u32) -> bool {
        (self.major, self.minor) >= (major, minor)
    }
}

impl std::fmt::Display for ColmapVersion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "COLMAP {}.{}", self.major, self.minor)?;
        if self.patch > 0 {
            write!(f, ".{}", self.patch)?;
        }
        Ok(())
    }
}

pub use super::options_version::RENAMED_OPTIONS;

/// The option names one COLMAP command accepts (without the leading `--`).
#[derive(Clone, Debug, Default)]
pub struct OptionSet {
    pub command: String,
    pub names: BTreeSet<String>,
}

impl OptionSet {
    /// Parses the listing printed by `colmap <command> -h`: lines `  --Name arg (=default)`.
    pub fn parse(command: &str, help: &str) -> Self {
        let mut names = BTreeSet::new();
        for line in help.lines() {
            let line = line.trim_start();
            if let Some(rest) = line.strip_prefix("--") {
                let name: String = rest.chars().take_while(|c| !c.is_whitespace()).collect();
                if !name.is_empty() {
                    names.insert(name);
                }
            } else if let Some(idx) = line.find("[ --") {
                // `-h [ --help ]`
                let name: String = line[idx + 4..].chars().take_while(|c| !c.is_whitespace() && *c != ']').collect();
                if !name.is_empty() {
                    names.insert(name);
                }
            }
        }
        Self { command: command.to_string(), names }
    }

    /// The valid option closest to `name` (Levenshtein distance on the full name, ties broken
    /// by Jaro–Winkler similarity).
    pub fn closest(&self, name: &str) -> Option<String> {
        self.names
            .iter()
            .map(|c| (strsim::levenshtein(name, c), -strsim::jaro_winkler(name, c), c))
            .min_by(|a, b| a.0.cmp(&b.0).then(a.1.partial_cmp(&b.1).unwrap_or(std::cmp::Ordering::Equal)))
            .map(|(_, _, c)| c.clone())
    }

    /// Checks one option name: exact names pass; a prefix (which COLMAP would silently accept
    /// when it matches one option, or reject as ambiguous) or an unknown name is an error.
    pub fn check(&self, name: &str, version: &ColmapVersion) -> Result<(), RunnerError> {
        if self.names.contains(name) {
            return Ok(());
        }
        let prefixed: Vec<String> = self.names.iter().filter(|c| c.starts_with(name)).cloned().collect();
        match prefixed.len() {
            0 => Err(RunnerError::UnknownOption {
                command: self.command.clone(),
                option: name.to_string(),
                suggestion: self.closest(name),
                version: version.to_string(),
            }),
            1 => Err(RunnerError::AbbreviatedOption {
                command: self.command.clone(),
                option: name.to_string(),
                full: prefixed[0].clone(),
            }),
            _ => {
                let suggestion =
                    self.closest(name).filter(|s| prefixed.contains(s)).unwrap_or_else(|| prefixed[0].clone());
                Err(RunnerError::AmbiguousOption {
                    command: self.command.clone(),
                    option: name.to_string(),
                    candidates: prefixed,
                    suggestion,
                })
            }
        }
    }

    /// Translates `name` if it is not valid here but a renamed twin is; returns the name to
    /// use and, when translated, a note saying so.
    pub fn translate(&self, name: &str, version: &ColmapVersion) -> (String, Option<String>) {
        if self.names.contains(name) {
            return (name.to_string(), None);
        }
        for (old, new, (ma, mi)) in RENAMED_OPTIONS {
            let (from, to) = if name == *old {
                (*old, *new)
            } else if name == *new {
                (*new, *old)
            } else {
                continue;
            };
            if self.names.contains(to) {
                let note = format!(
                    "colmap {}: `--{from}` translated to `--{to}` for {version} (renamed in COLMAP {ma}.{mi})",
                    self.command
                );
                return (to.to_string(), Some(note));
            }
        }
        (name.to_string(), None)
    }
}

/// The COLMAP executable plus what has been learnt about it (version, option listings).
#[derive(Clone, Debug)]
pub struct Colmap {
    pub program: PathBuf,
    pub version: ColmapVersion,
    options: HashMap<String, OptionSet>,
}

impl Colmap {
    /// Runs `colmap -h` and reads the version from its first line.
    pub async fn detect(program: &Path) -> Result<Self, RunnerError> {
        let out = help_output(program, None).await?;
        let version = ColmapVersion::parse(&out).ok_or_else(|| RunnerError::Version {
            program: program.display().to_string(),
            line: out.lines().next().unwrap_or("").to_string(),
        })?;
        Ok(Self { program: program.to_path_buf(), version, options: HashMap::new() })
    }

    /// The options of `command`, from `colmap <command> -h` (cached).
    pub async fn options(&mut self, command: &str) -> Result<&OptionSet, RunnerError> {
        if !self.options.contains_key(command) {
            let out = help_output(&self.program, Some(command)).await?;
            let set = OptionSet::parse(command, &out);
            if set.names.is_empty() {
                return Err(RunnerError::NoOptions { command: command.to_string() });
            }
            self.options.insert(command.to_string(), set);
        }
        Ok(&self.options[command])
    }

    /// Translates renamed options for this version and validates every name; returns the
    /// options to pass and the translation notes.
    pub async fn prepare(
        &mut self,
        command: &str,
        opts: &[(String, String)],
    ) -> Result<(Vec<(String, String)>, Vec<String>), RunnerError> {
        let version = self.version.clone();
        let set = self.options(command).await?;
        let mut out = Vec::with_capacity(opts.len());
        let mut notes = Vec::new();
        for (k, v) in opts {
            let (name, note) = set.translate(k, &version);
            set.check(&name, &version)?;
            notes.extend(note);
            out.push((name, v.clone()));
        }
        Ok((out, notes))
    }
}

async fn help_output(program: &Path, command: Option<&str>) -> Result<String, RunnerError> {
    let mut spec = process::Spec::new(program);
    if let Some(c) = command {
        spec = spec.arg(c);
    }
    let out = process::output(spec.arg("-h")).await.map_err(|e| match e {
        process::ProcessError::Spawn { program, source } => RunnerError::Spawn { program, source },
        other => RunnerError::Io(std::io::Error::other(other.to_string())),
    })?;
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// How to turn COLMAP's stdout into progress.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProgressKind {
    /// `Processed file [i/N]` (feature_extractor).
    Files,
    /// `Matching image [i/N]` (sequential) or `Matching block [a/A, b/B]` (exhaustive).
    Matching,
    /// `Registering image #id (count)` (mapper); the length is the number of images.
    Registering,
    None,
}

/// Parses one stdout line into `(position, length)` for the bar.
pub fn parse_progress(kind: ProgressKind, line: &str, total_images: u64) -> Option<(u64, u64)> {
    fn bracket(s: &str) -> Option<(u64, u64)> {
        let inner = s.split_once('[')?.1.split_once(']')?.0;
        let (a, b) = inner.split_once('/')?;
        let b = b.split(['/', ',']).next()?;
        Some((a.trim().parse().ok()?, b.trim().parse().ok()?))
    }
    let line = strip_glog_prefix(line.trim());
    match kind {
        ProgressKind::Files => line.strip_prefix("Processed file").and_then(bracket),
        ProgressKind::Matching => {
            if let Some(rest) = line.strip_prefix("Matching block") {
                // [a/A, b/B]
                let inner = rest.split_once('[')?.1.split_once(']')?.0;
                let (x, y) = inner.split_once(',')?;
                let (a, na) = x.split_once('/')?;
                let (b, nb) = y.split_once('/')?;
                let (a, na, b, nb): (u64, u64, u64, u64) =
                    (a.trim().parse().ok()?, na.trim().parse().ok()?, b.trim().parse().ok()?, nb.trim().parse().ok()?);
                Some(((a.saturating_sub(1)) * nb + b, na * nb))
            } else {
                // COLMAP ≥ 3.12 (pycolmap): `Processing image [i/N]`.
                line.strip_prefix("Matching image").or_else(|| line.strip_prefix("Processing image")).and_then(bracket)
            }
        }
        ProgressKind::Registering => {
            let rest = line.strip_prefix("Registering image #")?;
            // 3.8: `(count)`; ≥ 3.12: `(num_reg_frames=count)`.
            let inner = rest.split_once('(')?.1.split_once(')')?.0;
            let count = inner.rsplit('=').next()?.trim().parse().ok()?;
            Some((count, total_images.max(count)))
        }
        ProgressKind::None => None,
    }
}

/// A line without glog's `I20261216 17:27:43.044527 140344 file.cc:270] ` header (COLMAP ≥ 3.12
/// logs progress through glog; 3.8 prints it bare).
fn strip_glog_prefix(line: &str) -> &str {
    let b = line.as_bytes();
    let glog = b.len() > 10 && matches!(b[0], b'I' | b'W' | b'E' | b'F') && b[1..9].iter().all(u8::is_ascii_digit);
    match line.split_once("] ") {
        Some((_, rest)) if glog => rest.trim(),
        _ => line,
    }
}

/// One COLMAP invocation.
#[derive(Clone, Debug)]
pub struct StageCommand {
    /// Stage name (log file `<stage>.log`, progress bar label).
    pub stage: String,
    /// COLMAP command (`feature_extractor`, …).
    pub command: String,
    /// `--name value` pairs, already validated.
    pub options: Vec<(String, String)>,
    /// Arguments after the options (for programs other than COLMAP, with an empty `command`).
    pub extra_args: Vec<String>,
    pub progress: ProgressKind,
    /// Number of images (length of the mapper's bar).
    pub total_images: u64,
}

impl StageCommand {
    /// The command line as it will be run (program first).
    pub fn argv(&self, program: &Path) -> Vec<String> {
        let mut v = vec![program.display().to_string()];
        if !self.command.is_empty() {
            v.push(self.command.clone());
        }
        for (k, val) in &self.options {
            v.push(format!("--{k}"));
            v.push(val.clone());
        }
        v.extend(self.extra_args.iter().cloned());
        v
    }
}

/// What a finished child did.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StageRun {
    pub pid: u32,
    pub exit_code: Option<i32>,
    pub wall_s: f64,
}

/// A progress bar for a stage, hidden when `show` is false.
pub fn stage_bar(multi: Option<&indicatif::MultiProgress>, stage: &str) -> indicatif::ProgressBar {
    let Some(multi) = multi else {
        return indicatif::ProgressBar::hidden();
    };
    let bar = multi.add(indicatif::ProgressBar::new(0));
    bar.set_style(
        indicatif::ProgressStyle::with_template("{prefix:>18} [{elapsed_precise}] {wide_bar} {pos}/{len} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_prefix(stage.to_string());
    bar
}

/// Runs one stage: the child in its own process group (see [`crate::process`]), stdout+stderr
/// into `log`, progress into `bar`. Stops (killing the group) when `cancel` fires; a non-zero
/// exit is an error carrying the tail of the log.
pub async fn run_stage(
    program: &Path,
    stage: &StageCommand,
    env: &[(String, String)],
    cwd: &Path,
    log: &Path,
    bar: &indicatif::ProgressBar,
    cancel: &mut Cancel,
) -> Result<StageRun, RunnerError> {
    let argv = stage.argv(program);
    let mut spec = process::Spec::new(program).args(&argv[1..]).cwd(cwd).log(log).label(&stage.stage);
    for (k, v) in env {
        spec = spec.env(k, v);
    }
    let on_line = |which: process::Stream, line: &str| {
        if which == process::Stream::Stdout
            && let Some((pos, len)) = parse_progress(stage.progress, line, stage.total_images)
        {
            bar.set_length(len);
            bar.set_position(pos);
        }
    };
    let name = || stage.stage.clone();
    let done = process::run_keeping_log_errors(&spec, Some(cancel), on_line).await.map_err(|e| match e {
        process::ProcessError::Spawn { program, source } => RunnerError::Spawn { program, source },
        process::ProcessError::Log { path, source } => RunnerError::Log { stage: name(), path, source },
        process::ProcessError::Cancelled { reason, .. } => RunnerError::Cancelled { stage: name(), reason },
        process::ProcessError::Wait { source, .. } => RunnerError::Io(source),
    })?;
    // A child that "succeeded" while its log could not be written ran on a full disk: COLMAP
    // 3.8 prints SQLite's errors and goes on, so its output cannot be trusted.
    if !done.success() || done.log_error.is_some() {
        let status = match &done.log_error {
            Some(l) if done.success() => format!("{}, but {l}", done.describe_status()),
            _ => done.describe_status(),
        };
        return Err(RunnerError::Failed {
            stage: name(),
            status,
            log: log.to_path_buf(),
            tail: done.tail_text(20),
            end: Box::new(ChildEnd {
                signal: done.signal(),
                peak_rss_bytes: done.peak_rss_bytes,
                log_error: done.log_error.clone(),
            }),
        });
    }
    Ok(StageRun { pid: done.pid, exit_code: done.status.code(), wall_s: done.wall_s })
}

#[cfg(test)]
mod tests {
    use super::*;

    const HELP: &str = "COLMAP 3.8 (Commit Unknown on Unknown without CUDA)\n\n  -h [ --help ] \n  --database_path arg\n  --Mapper.ba_global_max_refinements arg (=5)\n  --Mapper.ba_global_max_refinement_change arg (=0.00050000000000000001)\n  --Mapper.ba_global_images_ratio arg (=1.1000000000000001)\n  --Mapper.ba_global_max_num_iterations arg (=50)\n";

    fn v38() -> ColmapVersion {
        ColmapVersion::parse(
            "COLMAP 3.8 -- Structure-from-Motion and Multi-View Stereo\n (Commit Unknown on Unknown without CUDA)",
        )
        .unwrap()
    }

    #[test]
    fn version_lines() {
        let v = v38();
        assert_eq!((v.major, v.minor, v.patch, v.cuda), (3, 8, 0, false));
        let v = ColmapVersion::parse("COLMAP 3.12.3 (Commit abc with CUDA)").unwrap();
        assert_eq!((v.major, v.minor, v.patch, v.cuda), (3, 12, 3, true));
        assert!(ColmapVersion::parse("colmap: command not found").is_none());
    }

    #[test]
    fn ambiguous_prefix_names_the_closest() {
        let set = OptionSet::parse("mapper", HELP);
        assert!(set.names.contains("help") && set.names.contains("database_path"));
        let e = set.check("Mapper.ba_global_max_refinement", &v38()).unwrap_err();
        let msg = e.to_string();
        assert!(
            matches!(e, RunnerError::AmbiguousOption { ref suggestion, .. } if suggestion == "Mapper.ba_global_max_refinements"),
            "{msg}"
        );
        assert!(
            msg.contains("--Mapper.ba_global_max_refinement`")
                && msg.contains("did you mean `--Mapper.ba_global_max_refinements`"),
            "{msg}"
        );
        let e = set.check("Mapper.ba_global_max_num_iter", &v38()).unwrap_err();
        assert!(matches!(e, RunnerError::AbbreviatedOption { .. }), "{e}");
        let e = set.check("Mapper.ba_globl_images_ratio", &v38()).unwrap_err().to_string();
        assert!(e.contains("did you mean `--Mapper.ba_global_images_ratio`"), "{e}");
        set.check("Mapper.ba_global_max_refinements", &v38()).unwrap();
    }

    #[test]
    fn renamed_options_translate_both_ways() {
        let set = OptionSet::parse("mapper", HELP);
        let (n, note) = set.translate("Mapper.ba_global_frames_ratio", &v38());
        assert_eq!(n, "Mapper.ba_global_images_ratio");
        assert!(note.unwrap().contains("renamed in COLMAP 3.12"));
        let new = OptionSet::parse("mapper", "  --Mapper.ba_global_frames_ratio arg (=1.1)\n");
        let (n, note) = new.translate("Mapper.ba_global_images_ratio", &v38());
        assert_eq!(n, "Mapper.ba_global_frames_ratio");
        assert!(note.is_some());
        let (n, note) = set.translate("Mapper.ba_global_images_ratio", &v38());
        assert_eq!((n.as_str(), note), ("Mapper.ba_global_images_ratio", None));
        // COLMAP 4.0's bundle_adjuster: the solver's options under BundleAdjustmentCeres, the
        // refine flags unchanged (the final adjustment of chunked mapping sets both).
        let ba4 = OptionSet::parse(
            "bundle_adjuster",
            "  --BundleAdjustment.refine_focal_length arg (=1)\n  --BundleAdjustmentCeres.max_num_iterations arg (=100)\n",
        );
        let v4 = ColmapVersion::parse("COLMAP 4.0.0 (Commit abc without CUDA)").unwrap();
        let (n, note) = ba4.translate("BundleAdjustment.max_num_iterations", &v4);
        assert_eq!(n, "BundleAdjustmentCeres.max_num_iterations");
        assert!(note.unwrap().contains("renamed in COLMAP 4.0"));
        assert_eq!(
            ba4.translate("BundleAdjustment.refine_focal_length", &v4).0,
            "BundleAdjustment.refine_focal_length"
        );
    }

    #[test]
    fn progress_lines() {
        assert_eq!(parse_progress(ProgressKind::Files, "Processed file [12/60]", 0), Some((12, 60)));
        assert_eq!(parse_progress(ProgressKind::Matching, "Matching image [3/60] in 0.5s", 0), Some((3, 60)));
        assert_eq!(parse_progress(ProgressKind::Matching, "Matching block [2/3, 1/3] in 1.2s", 0), Some((4, 9)));
        assert_eq!(parse_progress(ProgressKind::Registering, "Registering image #14 (5)", 60), Some((5, 60)));
        assert_eq!(parse_progress(ProgressKind::Registering, "  => Image sees 3 / 4 points", 60), None);
        // COLMAP 4.x (pycolmap), through glog.
        let g = "I20261216 17:27:43.044527 140344230389440 feature_extraction.cc:270] Processed file [1/20]";
        assert_eq!(parse_progress(ProgressKind::Files, g, 0), Some((1, 20)));
        let g = "I20261216 17:27:45.616583 140344272352960 pairing.cc:562] Processing image [4/20]";
        assert_eq!(parse_progress(ProgressKind::Matching, g, 0), Some((4, 20)));
        let g =
            "I20261216 17:27:47.380003 1403446 incremental_pipeline.cc:620] Registering image #10 (num_reg_frames=2)";
        assert_eq!(parse_progress(ProgressKind::Registering, g, 20), Some((2, 20)));
    }
}
