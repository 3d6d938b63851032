//! Exact matching (`reconstruct --exact-matching`, profile key `exact_matching = true`): the
//! database's image pairs matched in Rust by exact nearest neighbours, written as the raw
//! match list that `colmap matches_importer --match_type raw` reads, which then runs COLMAP's
//! own geometric verification on one thread.
//!
//! Why: COLMAP 3.8's CPU matcher is not reproducible (see [`exact`]), so two runs on the same
//! images give different databases, models and test results. With exact matching the
//! database is a function of the images: the descriptors are (after
//! `clear_undefined_descriptors`), the pairs are COLMAP's own ([`pairs`]), the matches are
//! exact, and `matches_importer`'s raw mode verifies the pairs in file order on its main
//! thread, whose random generator COLMAP seeds with 0.
//!
//! What it does not do: vocabulary-tree loop detection (`SequentialMatching.loop_detection`;
//! use `loop_pairs`), guided matching, and the verifier options that the raw mode ignores
//! (`multiple_models`, `planar_scene`, `compute_relative_pose`): asking for any of them is an
//! error, not a silent difference.

pub mod exact;
pub mod pairs;

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use crate::colmap::database::{Database, DatabaseError};
use crate::colmap::profile::{Matcher, get_option};
pub use exact::{DescriptorMatrix, ExactOptions, match_pair};
pub use pairs::PairRule;

#[derive(Debug, thiserror::Error)]
pub enum MatchError {
    #[error(transparent)]
    Database(#[from] DatabaseError),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: image {name} (id {id}) has {dim}-dimensional descriptors; exact matching expects 128 (SIFT)", db.display())]
    Dimension { db: PathBuf, name: String, id: u32, dim: usize },
    #[error("exact matching: {0}")]
    Options(String),
    #[error("exact matching stopped")]
    Stopped,
}

/// What exact matching does: which pairs, and COLMAP's tests.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ExactPlan {
    pub rule: PairRule,
    pub options: ExactOptions,
}

impl ExactPlan {
    /// The plan from a matcher's merged option list (`[matching]`, the matcher's table and
    /// overrides), and the options left for `matches_importer`: the `SiftMatching.*` ones,
    /// without the matcher's own table.
    pub fn from_options(
        matcher: Matcher,
        options: &[(String, String)],
    ) -> Result<(Self, Vec<(String, String)>), MatchError> {
        let num = |name: &str, default: f32| -> Result<f32, MatchError> {
            match get_option(options, name) {
                None => Ok(default),
                Some(v) => v
                    .parse::<f32>()
                    .ok()
                    .filter(|x| x.is_finite() && *x > 0.0)
                    .ok_or_else(|| MatchError::Options(format!("{name} must be a positive number, not {v:?}"))),
            }
        };
        let flag = |name: &str, default: bool| -> Result<bool, MatchError> {
            match get_option(options, name) {
                None => Ok(default),
                Some("1" | "true") => Ok(true),
                Some("0" | "false") => Ok(false),
                Some(v) => Err(MatchError::Options(format!("{name} must be 0 or 1, not {v:?}"))),
            }
        };
        let d = ExactOptions::default();
        let exact = ExactOptions {
            max_ratio: num("SiftMatching.max_ratio", d.max_ratio)?,
            max_distance: num("SiftMatching.max_distance", d.max_distance)?,
            cross_check: flag("SiftMatching.cross_check", d.cross_check)?,
        };
        for name in [
            "SiftMatching.guided_matching",
            "SiftMatching.multiple_models",
            "SiftMatching.planar_scene",
            "SiftMatching.compute_relative_pose",
            "SequentialMatching.loop_detection",
        ] {
            if flag(name, false)? {
                return Err(MatchError::Options(format!(
                    "{name} is not supported (matches_importer's raw mode, which verifies exact matches, has no such step); drop it or run without --exact-matching"
                )));
            }
        }
        let rule = match matcher {
            Matcher::Sequential => {
                let overlap = match get_option(options, "SequentialMatching.overlap") {
                    None => 10,
                    Some(v) => v.parse::<usize>().ok().filter(|&k| (1..=1000).contains(&k)).ok_or_else(|| {
                        MatchError::Options(format!(
                            "SequentialMatching.overlap must be an integer in 1..=1000, not {v:?}"
                        ))
                    })?,
                };
                PairRule::Sequential { overlap, quadratic: flag("SequentialMatching.quadratic_overlap", true)? }
            }
            Matcher::Exhaustive => PairRule::Exhaustive,
        };
        let rest = options.iter().filter(|(k, _)| k.starts_with("SiftMatching.")).cloned().collect();
        Ok((ExactPlan { rule, options: exact }, rest))
    }
}

/// What one run of exact matching did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct ExactReport {
    pub images: usize,
    pub pairs: usize,
    pub pairs_with_matches: usize,
    pub matches: u64,
    pub seconds: f64,
}

/// Pairs matched at a time: their images' descriptors are held together (about 26 images for
/// COLMAP's sequential pairs), so memory stays bounded whatever the clip's length.
const BATCH: usize = 64;

/// Which pairs to match.
#[derive(Clone, Debug)]
pub enum PairSource {
    /// The matcher's pairs over the images in name order.
    Rule(PairRule),
    /// Named pairs (loop-closure candidates); a name not in the database is an error.
    Named(Vec<(String, String)>),
}

/// Matches the pairs of `db_path`'s images that `source` names and writes them to `out` in
/// `matches_importer`'s raw format (`name1 name2`, then `i j` per match, then a blank line),
/// on `threads` threads. `stop` is checked between batches. Images without descriptors match
/// nothing, as in COLMAP's matcher.
pub fn write_raw_matches(
    db_path: &Path,
    source: &PairSource,
    options: &ExactOptions,
    out: &Path,
    threads: usize,
    stop: &AtomicBool,
) -> Result<ExactReport, MatchError> {
    let db = Database::open(db_path)?;
    let mut images = db.images()?;
    images.sort_by(|a, b| a.name.cmp(&b.name));
    let pairs = match source {
        PairSource::Rule(rule) => rule.pairs(images.len()),
        PairSource::Named(names) => {
            let index = |n: &str| {
                images.binary_search_by(|im| im.name.as_str().cmp(n)).map_err(|_| {
                    MatchError::Options(format!("pair names image {n}, which {} does not hold", db_path.display()))
                })
            };
            names.iter().map(|(a, b)| Ok((index(a)?, index(b)?))).collect::<Result<Vec<_>, MatchError>>()?
        }
    };
    match_to_file(&db, &images, &pairs, options, out, threads, stop)
}

fn match_to_file(
    db: &Database,
    images: &[crate::colmap::database::DbImage],
    pairs: &[(usize, usize)],
    options: &ExactOptions,
    out: &Path,
    threads: usize,
    stop: &AtomicBool,
) -> Result<ExactReport, MatchError> {
    let t0 = Instant::now();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()
        .map_err(|e| MatchError::Options(format!("thread pool: {e}")))?;
    let io = |source| MatchError::Io { path: out.to_path_buf(), source };
    let mut w = std::io::BufWriter::new(std::fs::File::create(out).map_err(io)?);
    let mut loaded: BTreeMap<usize, DescriptorMatrix> = BTreeMap::new();
    let mut report = ExactReport { images: images.len(), pairs: pairs.len(), ..Default::default() };
    for batch in pairs.chunks(BATCH) {
        if stop.load(Ordering::Relaxed) {
            return Err(MatchError::Stopped);
        }
        let needed: BTreeSet<usize> = batch.iter().flat_map(|&(a, b)| [a, b]).collect();
        loaded.retain(|k, _| needed.contains(k));
        for &k in &needed {
            if loaded.contains_key(&k) {
                continue;
            }
            let im = &images[k];
            let m = match db.descriptors(im.id)? {
                Some(d) if !d.is_empty() && d.cols != 128 => {
                    return Err(MatchError::Dimension {
                        db: db.path().to_path_buf(),
                        name: im.name.clone(),
                        id: im.id,
                        dim: d.cols,
                    });
                }
                Some(d) => DescriptorMatrix::new(&d.data, 128),
                None => DescriptorMatrix::new(&[], 128),
            };
            loaded.insert(k, m);
        }
        let results: Vec<Vec<[u32; 2]>> =
            pool.install(|| batch.par_iter().map(|&(a, b)| match_pair(&loaded[&a], &loaded[&b], options)).collect());
        for (&(a, b), m) in batch.iter().zip(&results) {
            writeln!(w, "{} {}", images[a].name, images[b].name).map_err(io)?;
            for [x, y] in m {
                writeln!(w, "{x} {y}").map_err(io)?;
            }
            writeln!(w).map_err(io)?;
            report.matches += m.len() as u64;
            report.pairs_with_matches += usize::from(!m.is_empty());
        }
    }
    w.flush().map_err(io)?;
    w.into_inner().map_err(|e| io(e.into_error()))?.sync_all().map_err(io)?;
    report.seconds = t0.elapsed().as_secs_f64();
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn o(kv: &[(&str, &str)]) -> Vec<(String, String)> {
        kv.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect()
    }

    #[test]
    fn plan_reads_colmaps_options_and_keeps_siftmatching_for_the_importer() {
        let opts = o(&[
            ("SiftMatching.max_num_matches", "4096"),
            ("SiftMatching.max_ratio", "0.7"),
            ("SequentialMatching.overlap", "5"),
            ("SequentialMatching.quadratic_overlap", "1"),
            ("database_path", "/x/db"),
        ]);
        let (plan, rest) = ExactPlan::from_options(Matcher::Sequential, &opts).unwrap();
        assert_eq!(plan.rule, PairRule::Sequential { overlap: 5, quadratic: true });
        assert_eq!(plan.options, ExactOptions { max_ratio: 0.7, ..Default::default() });
        assert_eq!(rest, o(&[("SiftMatching.max_num_matches", "4096"), ("SiftMatching.max_ratio", "0.7")]));
        // COLMAP 3.8's defaults: overlap 10, quadratic on.
        let (plan, _) = ExactPlan::from_options(Matcher::Sequential, &[]).unwrap();
        assert_eq!(plan.rule, PairRule::Sequential { overlap: 10, quadratic: true });
        let (plan, _) = ExactPlan::from_options(Matcher::Exhaustive, &[]).unwrap();
        assert_eq!(plan.rule, PairRule::Exhaustive);
    }

    /// A COLMAP-shaped database of `n` images (`frame_00000i.jpg`, ids in reverse name order so
    /// that name order is not id order); image i's 40 descriptors are a shared set rotated by i
    /// places, so every pair of images has 40 - |i - j| exact matches; image 9 has none.
    fn db(dir: &Path, n: usize) -> PathBuf {
        let path = dir.join("database.db");
        let conn = rusqlite::Connection::open(&path).unwrap();
        conn.execute_batch(crate::colmap::database::TEST_SCHEMA).unwrap();
        let mut rng = crate::synth::rng::Rng::new(5);
        // Random directions of norm 512, as SIFT's are.
        let shared: Vec<Vec<u8>> = (0..60)
            .map(|_| {
                let v: Vec<f64> = (0..128).map(|_| if rng.f64() < 0.3 { rng.f64() } else { 0.0 }).collect();
                let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
                v.iter().map(|x| (x / n * 512.0).round().min(255.0) as u8).collect()
            })
            .collect();
        for i in 0..n {
            let id = (n - i) as i64;
            conn.execute("INSERT INTO images VALUES (?1, ?2, 1)", rusqlite::params![id, format!("frame_{i:06}.jpg")])
                .unwrap();
            if i == 9 {
                continue;
            }
            let data: Vec<u8> = (0..40).flat_map(|k| shared[i + k].clone()).collect();
            conn.execute("INSERT INTO descriptors VALUES (?1, 40, 128, ?2)", rusqlite::params![id, data]).unwrap();
        }
        path
    }

    #[test]
    fn raw_match_list_names_each_pair_in_colmaps_order_with_its_matches() {
        let dir = tempfile::tempdir().unwrap();
        let path = db(dir.path(), 12);
        let out = dir.path().join("raw.txt");
        let stop = AtomicBool::new(false);
        let rule = PairSource::Rule(PairRule::Sequential { overlap: 3, quadratic: false });
        let r = write_raw_matches(&path, &rule, &ExactOptions::default(), &out, 2, &stop).unwrap();
        let text = std::fs::read_to_string(&out).unwrap();
        let blocks: Vec<&str> = text.split("\n\n").filter(|b| !b.is_empty()).collect();
        assert_eq!((r.images, r.pairs, blocks.len()), (12, 21, 21));
        let (head, rest) = blocks[0].split_once('\n').unwrap();
        assert_eq!(head, "frame_000000.jpg frame_000001.jpg");
        // Image 1's descriptor k is image 0's k + 1: 39 matches, each `k+1 k`.
        let m: Vec<&str> = rest.lines().collect();
        assert_eq!(m.len(), 39);
        assert!(m.iter().enumerate().all(|(k, l)| *l == format!("{} {k}", k + 1)), "{m:?}");
        // Image 9 has no descriptors: its pairs are listed, empty.
        assert!(text.contains("frame_000008.jpg frame_000009.jpg\n\n"), "{text}");
        assert_eq!(r.pairs_with_matches, 21 - 4);
        // The same again, byte for byte, on one thread.
        let out1 = dir.path().join("raw1.txt");
        write_raw_matches(&path, &rule, &ExactOptions::default(), &out1, 1, &stop).unwrap();
        assert_eq!(std::fs::read(&out1).unwrap(), text.as_bytes());
        // Named pairs; an unknown name is named.
        let named = PairSource::Named(vec![("frame_000003.jpg".into(), "frame_000000.jpg".into())]);
        let r = write_raw_matches(&path, &named, &ExactOptions::default(), &out, 1, &stop).unwrap();
        assert_eq!((r.pairs, r.matches), (1, 37));
        let bad = PairSource::Named(vec![("frame_000003.jpg".into(), "nope.jpg".into())]);
        let e = write_raw_matches(&path, &bad, &ExactOptions::default(), &out, 1, &stop).unwrap_err().to_string();
        assert!(e.contains("nope.jpg") && e.contains("database.db"), "{e}");
        // A stop request ends it with an error.
        stop.store(true, Ordering::Relaxed);
        assert!(matches!(
            write_raw_matches(&path, &rule, &ExactOptions::default(), &out, 1, &stop),
            Err(MatchError::Stopped)
        ));
    }

    #[test]
    fn unsupported_or_bad_options_are_named() {
        for (kv, want) in [
            (("SiftMatching.guided_matching", "1"), "SiftMatching.guided_matching is not supported"),
            (("SequentialMatching.loop_detection", "1"), "SequentialMatching.loop_detection is not supported"),
            (("SiftMatching.max_ratio", "-1"), "SiftMatching.max_ratio must be a positive number"),
            (("SiftMatching.cross_check", "yes"), "SiftMatching.cross_check must be 0 or 1"),
            (("SequentialMatching.overlap", "0"), "SequentialMatching.overlap must be an integer"),
        ] {
            let e = ExactPlan::from_options(Matcher::Sequential, &o(&[kv])).unwrap_err().to_string();
            assert!(e.contains(want), "{kv:?}: {e}");
        }
        assert!(ExactPlan::from_options(Matcher::Sequential, &o(&[("SiftMatching.guided_matching", "0")])).is_ok());
    }
}
