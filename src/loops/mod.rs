//! Loop-closure candidates found natively, without a downloaded vocabulary tree: a visual
//! vocabulary is trained on a sample of the clip's own SIFT descriptors (read from COLMAP's
//! `database.db`), every image becomes a tf-idf bag of words, and each image's best-scoring
//! images outside its sequential window become candidate pairs. They are written as a pair list
//! for `colmap matches_importer --match_type pairs`, which matches and verifies exactly those
//! pairs into the same database, so that the mapper can join a revisit to the earlier visit.
//!
//! Why not COLMAP's own loop detection: `sequential_matcher --SequentialMatching.loop_detection`
//! needs a vocabulary tree file; Debian ships none, these machines cannot download one, trees
//! built by `vocab_tree_builder` cost minutes, and COLMAP ≥ 3.12 cannot read the older format.
//!
//! A candidate must be among the image's `top_k` scores, outside its window, not a pair already
//! matched, and score at least `min_ratio` × the higher reference score of its two images (an
//! image's reference is the median of its scores with its sequential neighbours, pairs that
//! certainly overlap): the pair then looks about as alike as frames a few steps apart, which
//! is what COLMAP's verification needs.
//! Everything is deterministic for a seed.

pub mod retrieval;
pub mod tfidf;
pub mod vocabulary;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use crate::colmap::database::{Database, DatabaseError, pair_id};
use crate::synth::rng::Rng;
use vocabulary::{DIM, Vocabulary};

/// How candidates are found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LoopOptions {
    /// Candidates per image (the K best outside the window).
    pub top_k: usize,
    /// Images within this many places in name order (COLMAP's sequential order) are the
    /// sequential window: never candidates, and the neighbours whose scores set the reference.
    pub window: usize,
    /// Branching factor of the two-level vocabulary (branching² words at most).
    pub branching: usize,
    /// Descriptors sampled per image for training, and in total at most.
    pub sample_per_image: usize,
    pub max_sample: usize,
    /// Lloyd iterations per k-means.
    pub kmeans_iters: usize,
    /// Least score as a fraction of the image's reference score.
    pub min_ratio: f32,
    /// Skip pairs that already have a row in `matches` (the sequential matcher tried them).
    pub skip_matched: bool,
    /// Of candidates within this many frames of a better one in both images, only the better
    /// is kept: neighbouring frames of two visits all look alike, and a few verified pairs per
    /// stretch join the visits as well as all of them, at a fraction of the matching time.
    pub spacing: usize,
    pub seed: u64,
}

impl Default for LoopOptions {
    fn default() -> Self {
        Self {
            top_k: 3,
            window: 10,
            branching: 64,
            sample_per_image: 150,
            max_sample: 60_000,
            kmeans_iters: 8,
            min_ratio: 0.7,
            skip_matched: true,
            spacing: 2,
            seed: 1,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    #[error(transparent)]
    Database(#[from] DatabaseError),
    #[error("{}: {message}", path.display())]
    Invalid { path: PathBuf, message: String },
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("invalid loop option {option}: {message}")]
    Option { option: &'static str, message: String },
}

impl LoopOptions {
    pub fn validate(&self) -> Result<(), LoopError> {
        let bad = |option, message: String| Err(LoopError::Option { option, message });
        if self.top_k == 0 || self.top_k > 100 {
            return bad("top_k", format!("{} is not in 1..=100", self.top_k));
        }
        if !(2..=256).contains(&self.branching) {
            return bad("branching", format!("{} is not in 2..=256", self.branching));
        }
        if self.sample_per_image == 0 || self.max_sample < self.branching {
            return bad("sample", format!("{} per image, {} in all: too few", self.sample_per_image, self.max_sample));
        }
        if !(self.min_ratio.is_finite() && self.min_ratio >= 0.0) {
            return bad("min_ratio", format!("{} must be a finite number ≥ 0", self.min_ratio));
        }
        Ok(())
    }
}

/// One candidate pair (`image1` before `image2` in name order).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Candidate {
    pub image_id1: u32,
    pub image_id2: u32,
    pub image1: String,
    pub image2: String,
    /// tf-idf cosine similarity.
    pub score: f32,
    /// Score ÷ the higher reference score of the two images.
    pub ratio: f32,
}

/// What the finder did.
#[derive(Clone, Debug, Serialize)]
pub struct LoopCandidates {
    pub options: LoopOptions,
    pub images: usize,
    pub descriptors: usize,
    pub sampled: usize,
    pub words: usize,
    /// Sorted by (image1, image2) in name order; no duplicates.
    pub candidates: Vec<Candidate>,
    pub seconds_read: f64,
    pub seconds_vocabulary: f64,
    pub seconds_score: f64,
}

/// Descriptors as f32 rows, per image in name order.
pub(crate) struct Clip {
    ids: Vec<u32>,
    names: Vec<String>,
    desc: Vec<Vec<f32>>,
}

impl Clip {
    /// The pair of images `a` before `b` (indices in name order) as a candidate.
    pub(crate) fn candidate(&self, a: usize, b: usize, score: f32, ratio: f32) -> Candidate {
        Candidate {
            image_id1: self.ids[a],
            image_id2: self.ids[b],
            image1: self.names[a].clone(),
            image2: self.names[b].clone(),
            score,
            ratio,
        }
    }
}

pub(crate) fn read_clip(db: &Database) -> Result<Clip, LoopError> {
    let mut images = db.images()?;
    images.sort_by(|a, b| a.name.cmp(&b.name));
    let mut clip = Clip { ids: Vec::new(), names: Vec::new(), desc: Vec::new() };
    for im in images {
        let d = db.descriptors(im.id)?;
        let rows: Vec<f32> = match d {
            Some(d) if !d.is_empty() => {
                if d.cols != DIM {
                    return Err(LoopError::Invalid {
                        path: db.path().to_path_buf(),
                        message: format!(
                            "table descriptors, image_id {} ({}): {} columns (expected {DIM}, SIFT)",
                            im.id, im.name, d.cols
                        ),
                    });
                }
                d.data.iter().map(|&v| v as f32).collect()
            }
            _ => Vec::new(),
        };
        clip.ids.push(im.id);
        clip.names.push(im.name);
        clip.desc.push(rows);
    }
    Ok(clip)
}

/// A deterministic sample: `per` descriptors of each image (a partial Fisher–Yates shuffle),
/// thinned evenly over images when the total would pass `max`.
fn sample(clip: &Clip, per: usize, max: usize, seed: u64) -> Vec<f32> {
    let n_img = clip.desc.iter().filter(|d| !d.is_empty()).count().max(1);
    let per = per.min(max / n_img).max(1);
    let mut rng = Rng::stream(seed, "loop-sample");
    let mut out = Vec::new();
    for d in &clip.desc {
        let rows = d.len() / DIM;
        let mut idx: Vec<usize> = (0..rows).collect();
        let take = per.min(rows);
        for i in 0..take {
            let j = i + rng.below(rows - i);
            idx.swap(i, j);
            out.extend_from_slice(&d[idx[i] * DIM..(idx[i] + 1) * DIM]);
        }
    }
    out
}

fn median(mut v: Vec<f32>) -> Option<f32> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f32::total_cmp);
    Some(v[v.len() / 2])
}

/// A clip's tf-idf similarities: `scores[i][j]` between the images `i` and `j` of the clip in
/// name order, `None` when the clip has too few descriptors to train a vocabulary on.
pub(crate) struct Scored {
    pub scores: Option<Vec<Vec<f32>>>,
    pub descriptors: usize,
    pub sampled: usize,
    pub words: usize,
    /// Training and scoring together.
    pub seconds_vocabulary: f64,
}

/// Trains the clip's vocabulary on a sample of its descriptors and scores every image pair.
pub(crate) fn score_clip(clip: &Clip, opts: &LoopOptions) -> Scored {
    let t1 = Instant::now();
    let sample = sample(clip, opts.sample_per_image, opts.max_sample, opts.seed);
    let descriptors: usize = clip.desc.iter().map(|d| d.len() / DIM).sum();
    let sampled = sample.len() / DIM;
    if sampled < opts.branching {
        return Scored { scores: None, descriptors, sampled, words: 0, seconds_vocabulary: 0.0 };
    }
    let vocab = Vocabulary::train(&sample, opts.branching, opts.kmeans_iters, opts.seed);
    let bags: Vec<tfidf::Bag> =
        clip.desc.par_iter().map(|d| tfidf::bag(d.chunks_exact(DIM).map(|x| vocab.word(x)).collect())).collect();
    let scores = tfidf::similarity(&bags, vocab.num_words);
    Scored {
        scores: Some(scores),
        descriptors,
        sampled,
        words: vocab.num_words,
        seconds_vocabulary: t1.elapsed().as_secs_f64(),
    }
}

/// Finds loop candidates in the COLMAP database at `db_path` (read-only).
pub fn find_loop_pairs(db_path: &Path, opts: &LoopOptions) -> Result<LoopCandidates, LoopError> {
    opts.validate()?;
    let t0 = Instant::now();
    let db = Database::open(db_path)?;
    let clip = read_clip(&db)?;
    let matched: BTreeSet<u64> = if opts.skip_matched {
        db.match_counts()?.iter().map(|p| pair_id(p.image_id1, p.image_id2)).collect()
    } else {
        BTreeSet::new()
    };
    let seconds_read = t0.elapsed().as_secs_f64();

    let scored = score_clip(&clip, opts);
    let mut out = LoopCandidates {
        options: opts.clone(),
        images: clip.ids.len(),
        descriptors: scored.descriptors,
        sampled: scored.sampled,
        words: scored.words,
        candidates: Vec::new(),
        seconds_read,
        seconds_vocabulary: scored.seconds_vocabulary,
        seconds_score: 0.0,
    };
    let Some(scores) = scored.scores else {
        return Ok(out); // too few descriptors for a vocabulary: nothing to propose
    };
    let t2 = Instant::now();
    let n = clip.ids.len();
    let w = opts.window;
    // Each image's reference: the median score with its sequential neighbours. An image with
    // little texture (a wall, a blurred turn) has a low one, and against it any image would
    // pass; so a pair is measured against the higher reference of its two images.
    let reference: Vec<f32> = (0..n)
        .map(|i| {
            let nb: Vec<f32> =
                (i.saturating_sub(w)..(i + w + 1).min(n)).filter(|&j| j != i).map(|j| scores[i][j]).collect();
            median(nb).unwrap_or(0.0)
        })
        .collect();
    let mut chosen: BTreeMap<(usize, usize), Candidate> = BTreeMap::new();
    for i in 0..n {
        if reference[i] <= 0.0 {
            continue;
        }
        let mut others: Vec<(usize, f32, f32)> = (0..n)
            .filter(|&j| j.abs_diff(i) > w)
            .filter(|&j| !matched.contains(&pair_id(clip.ids[i], clip.ids[j])))
            .map(|j| (j, scores[i][j], scores[i][j] / reference[i].max(reference[j])))
            .filter(|&(_, s, r)| s > 0.0 && r >= opts.min_ratio)
            .collect();
        // Best first; ties to the earlier image.
        others.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        for &(j, score, ratio) in others.iter().take(opts.top_k) {
            let (a, b) = if i < j { (i, j) } else { (j, i) };
            chosen.entry((a, b)).or_insert_with(|| clip.candidate(a, b, score, ratio));
        }
    }
    // Thinning: best first, a candidate goes when a kept one is within `spacing` frames of it
    // in both images.
    let mut by_score: Vec<((usize, usize), Candidate)> = chosen.into_iter().collect();
    by_score.sort_by(|a, b| b.1.score.total_cmp(&a.1.score).then(a.0.cmp(&b.0)));
    let s = opts.spacing;
    let mut kept: BTreeMap<(usize, usize), Candidate> = BTreeMap::new();
    for ((a, b), c) in by_score {
        if !kept.keys().any(|&(ka, kb)| ka.abs_diff(a) <= s && kb.abs_diff(b) <= s) {
            kept.insert((a, b), c);
        }
    }
    out.candidates = kept.into_values().collect();
    out.seconds_score = t2.elapsed().as_secs_f64();
    Ok(out)
}

/// The pair list `colmap matches_importer --match_type pairs` reads: one `name1 name2` per
/// line. Written atomically (temporary file in the same folder, then renamed).
pub fn write_pair_list(path: &Path, candidates: &[Candidate]) -> Result<(), LoopError> {
    for c in candidates {
        for name in [&c.image1, &c.image2] {
            if name.is_empty() || name.chars().any(char::is_whitespace) {
                return Err(LoopError::Invalid {
                    path: path.to_path_buf(),
                    message: format!(
                        "image name {name:?} cannot go into a pair list (COLMAP splits its lines at whitespace)"
                    ),
                });
            }
        }
    }
    let mut text = String::new();
    for c in candidates {
        text.push_str(&c.image1);
        text.push(' ');
        text.push_str(&c.image2);
        text.push('\n');
    }
    crate::io_util::write_bytes_atomic(path, text.as_bytes())
        .map_err(|source| LoopError::Io { path: path.to_path_buf(), source })
}

/// What COLMAP's verification made of one candidate.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct VerifiedPair {
    pub image1: String,
    pub image2: String,
    pub raw_matches: usize,
    /// Inlier matches in `two_view_geometries` (0 when COLMAP kept none).
    pub inliers: usize,
    pub config: i64,
}

/// Looks up every candidate in the database after `matches_importer` ran.
pub fn verification(db_path: &Path, candidates: &[Candidate]) -> Result<Vec<VerifiedPair>, LoopError> {
    let db = Database::open(db_path)?;
    let raw: BTreeMap<u64, usize> =
        db.match_counts()?.into_iter().map(|p| (pair_id(p.image_id1, p.image_id2), p.rows)).collect();
    let geo: BTreeMap<u64, (usize, i64)> = db
        .two_view_geometry_counts()?
        .into_iter()
        .map(|p| (pair_id(p.image_id1, p.image_id2), (p.rows, p.config)))
        .collect();
    Ok(candidates
        .iter()
        .map(|c| {
            let id = pair_id(c.image_id1, c.image_id2);
            let (inliers, config) = geo.get(&id).copied().unwrap_or((0, 0));
            VerifiedPair {
                image1: c.image1.clone(),
                image2: c.image2.clone(),
                raw_matches: raw.get(&id).copied().unwrap_or(0),
                inliers,
                config,
            }
        })
        .collect())
}

/// The `loop_pairs` entry of `reconstruct`'s `report.json` (also `WS/loop_pairs.json`): the
/// finder's settings and cost, and every candidate with what COLMAP's verification made of it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct LoopPairsReport {
    pub top_k: usize,
    pub window: usize,
    pub words: usize,
    pub sampled_descriptors: usize,
    /// Seconds for reading the database, training the vocabulary, and scoring.
    pub finder_s: f64,
    pub candidates: usize,
    /// Candidates with inlier matches in `two_view_geometries` after `matches_importer`.
    pub verified: usize,
    pub inliers_total: usize,
    pub pairs: Vec<LoopPairEntry>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct LoopPairEntry {
    pub image1: String,
    pub image2: String,
    pub score: f32,
    pub raw_matches: usize,
    pub inliers: usize,
    pub config: i64,
}

impl LoopPairsReport {
    /// The finder's result joined with the verification (same order as the candidates).
    pub fn new(found: &LoopCandidates, verified: &[VerifiedPair]) -> Self {
        let pairs: Vec<LoopPairEntry> = found
            .candidates
            .iter()
            .zip(verified)
            .map(|(c, v)| LoopPairEntry {
                image1: c.image1.clone(),
                image2: c.image2.clone(),
                score: c.score,
                raw_matches: v.raw_matches,
                inliers: v.inliers,
                config: v.config,
            })
            .collect();
        LoopPairsReport {
            top_k: found.options.top_k,
            window: found.options.window,
            words: found.words,
            sampled_descriptors: found.sampled,
            finder_s: found.seconds_read + found.seconds_vocabulary + found.seconds_score,
            candidates: pairs.len(),
            verified: pairs.iter().filter(|p| p.inliers > 0).count(),
            inliers_total: pairs.iter().map(|p| p.inliers).sum(),
            pairs,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cand(a: &str, b: &str) -> Candidate {
        Candidate { image_id1: 1, image_id2: 2, image1: a.into(), image2: b.into(), score: 0.5, ratio: 1.0 }
    }

    #[test]
    fn pair_list_is_names_per_line_and_rejects_whitespace() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("pairs.txt");
        write_pair_list(&p, &[cand("frame_000001.jpg", "frame_000050.jpg"), cand("a/b.jpg", "c.jpg")]).unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "frame_000001.jpg frame_000050.jpg\na/b.jpg c.jpg\n");
        let err = write_pair_list(&dir.path().join("bad.txt"), &[cand("my frame.jpg", "x.jpg")]).unwrap_err();
        assert!(err.to_string().contains("\"my frame.jpg\""), "{err}");
        assert!(!dir.path().join("bad.txt").exists());
    }

    /// A COLMAP-shaped database of 30 images in name order: 0–9 walk through place A, 10–19
    /// through place B, 20–29 through place A again (the same landmarks in the other
    /// direction); each image sees a sliding window of its place's landmarks, with noise.
    pub(super) fn revisit_db(dir: &Path) -> PathBuf {
        let path = dir.join("database.db");
        let conn = rusqlite::Connection::open(&path).unwrap();
        conn.execute_batch(crate::colmap::database::TEST_SCHEMA).unwrap();
        let mut rng = Rng::new(11);
        let place = |rng: &mut Rng| -> Vec<[u8; DIM]> {
            (0..400).map(|_| std::array::from_fn(|_| (rng.f64() * 120.0) as u8)).collect()
        };
        let (a, b) = (place(&mut rng), place(&mut rng));
        for i in 0..30usize {
            let (lm, pos) = match i {
                0..10 => (&a, i),
                10..20 => (&b, i - 10),
                _ => (&a, 29 - i),
            };
            let mut data = Vec::new();
            for k in 0..120 {
                let d = &lm[(pos * 25 + k) % lm.len()];
                data.extend(d.iter().map(|&v| (v as f64 + 6.0 * rng.normal()).clamp(0.0, 255.0) as u8));
            }
            conn.execute(
                "INSERT INTO images (image_id, name, camera_id) VALUES (?1, ?2, 1)",
                rusqlite::params![i as i64 + 1, format!("frame_{i:06}.jpg")],
            )
            .unwrap();
            conn.execute(
                "INSERT INTO descriptors (image_id, rows, cols, data) VALUES (?1, 120, 128, ?2)",
                rusqlite::params![i as i64 + 1, data],
            )
            .unwrap();
        }
        path
    }

    #[test]
    fn candidates_join_the_two_visits_of_a_place_and_are_deterministic() {
        let dir = tempfile::tempdir().unwrap();
        let db = revisit_db(dir.path());
        let opts =
            LoopOptions { window: 3, branching: 8, top_k: 2, sample_per_image: 60, spacing: 0, ..Default::default() };
        let found = find_loop_pairs(&db, &opts).unwrap();
        assert_eq!(found.images, 30);
        assert!(found.words > 8, "{} words", found.words);
        let place = |name: &str| {
            let i: usize = name[6..12].parse().unwrap();
            (i / 10, i)
        };
        let mut revisit = 0;
        for c in &found.candidates {
            let ((pa, ia), (pb, ib)) = (place(&c.image1), place(&c.image2));
            assert!(ib - ia > 3, "{c:?} inside the window");
            assert!((pa, pb) == (0, 2) || pa == pb, "pair across places: {c:?}");
            if pa == 0 && pb == 2 {
                revisit += 1;
                // The same landmarks: image i of the first visit is image 29 - i of the second.
                assert!((ia as i64 - (29 - ib as i64)).abs() <= 2, "{c:?} pairs different stretches");
            }
        }
        assert!(revisit >= 10, "only {revisit} revisit pairs in {:?}", found.candidates);
        let again = find_loop_pairs(&db, &opts).unwrap();
        assert_eq!(again.candidates, found.candidates);
        // Thinned: fewer, none within 2 frames of another in both images, the best kept.
        let thin = find_loop_pairs(&db, &LoopOptions { spacing: 2, ..opts.clone() }).unwrap();
        assert!(thin.candidates.len() < found.candidates.len() && thin.candidates.len() >= 3, "{:?}", thin.candidates);
        let idx = |c: &Candidate| (place(&c.image1).1, place(&c.image2).1);
        for (k, a) in thin.candidates.iter().enumerate() {
            for b in &thin.candidates[k + 1..] {
                let ((a1, a2), (b1, b2)) = (idx(a), idx(b));
                assert!(a1.abs_diff(b1) > 2 || a2.abs_diff(b2) > 2, "{a:?} and {b:?} both kept");
            }
        }
        let best = found.candidates.iter().map(|c| c.score).fold(f32::MIN, f32::max);
        assert!(thin.candidates.iter().any(|c| c.score == best));
        // Pairs already matched are not proposed again.
        let (c0, conn) = (&found.candidates[0], rusqlite::Connection::open(&db).unwrap());
        conn.execute(
            "INSERT INTO matches (pair_id, rows, cols, data) VALUES (?1, 0, 2, x'')",
            [pair_id(c0.image_id1, c0.image_id2) as i64],
        )
        .unwrap();
        let after = find_loop_pairs(&db, &opts).unwrap();
        assert!(!after.candidates.iter().any(|c| (c.image_id1, c.image_id2) == (c0.image_id1, c0.image_id2)));
    }

    #[test]
    fn a_file_without_colmap_tables_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.db");
        rusqlite::Connection::open(&p).unwrap().execute_batch("CREATE TABLE t (a INTEGER);").unwrap();
        let e = find_loop_pairs(&p, &LoopOptions::default()).unwrap_err().to_string();
        assert!(e.contains("not a COLMAP database") && e.contains("x.db"), "{e}");
    }

    #[test]
    fn options_are_checked() {
        assert!(LoopOptions::default().validate().is_ok());
        let e = LoopOptions { top_k: 0, ..Default::default() }.validate().unwrap_err();
        assert!(e.to_string().contains("top_k"), "{e}");
        let e = LoopOptions { min_ratio: f32::NAN, ..Default::default() }.validate().unwrap_err();
        assert!(e.to_string().contains("min_ratio"), "{e}");
    }
}
