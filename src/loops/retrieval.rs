//! Retrieval pairs for the frames the mapper left in no sub-model (`reconstruct --retrieve K`):
//! each such frame is paired with the `K` registered frames whose tf-idf bag of words is most
//! like its own, outside its sequential window. A frame inside a fast head turn or a blurred
//! stretch rarely matches its sequential neighbours (they are blurred, or look elsewhere), but
//! the part of the room it looks at is often seen sharp at another time of the clip: on the
//! 140-frame `--fast-turns 4` test clip, frames held 80° aside matched frames 100 frames later
//! with 114–132 verified inliers. Matched and verified, those pairs let COLMAP's registrator
//! place the frame by PnP against the later frames' points (`crate::pipeline::retrieve`).
//!
//! Unlike loop candidates, no ratio to the frame's own sequential scores is asked for: a
//! blurred frame scores low against everything, and the verification decides.

use std::collections::{BTreeMap, BTreeSet, HashSet};
use std::path::Path;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::{Candidate, LoopError, LoopOptions, read_clip, score_clip};
use crate::colmap::database::{Database, pair_id};

/// What the retrieval found (`report.json`'s `retrieval.pairs_*`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RetrievalPairs {
    /// Frames in no sub-model that got candidates, and how many frames were offered at all.
    pub frames: usize,
    pub unposed: usize,
    /// Candidate pairs (each once), in name order.
    #[serde(skip)]
    pub candidates: Vec<Candidate>,
    pub num_candidates: usize,
    pub seconds: f64,
}

/// For every image of `db_path` named in `unposed`, its `opts.top_k` best-scoring images named
/// in `posed` more than `opts.window` places away in name order, not already matched.
pub fn retrieval_pairs(
    db_path: &Path,
    opts: &LoopOptions,
    unposed: &HashSet<String>,
    posed: &HashSet<String>,
) -> Result<RetrievalPairs, LoopError> {
    opts.validate()?;
    let t0 = Instant::now();
    let db = Database::open(db_path)?;
    let clip = read_clip(&db)?;
    let matched: BTreeSet<u64> = db.match_counts()?.iter().map(|p| pair_id(p.image_id1, p.image_id2)).collect();
    let mut out = RetrievalPairs { unposed: unposed.len(), ..Default::default() };
    let Some(scores) = score_clip(&clip, opts).scores else {
        out.seconds = t0.elapsed().as_secs_f64();
        return Ok(out);
    };
    let n = clip.ids.len();
    let is_posed: Vec<bool> = clip.names.iter().map(|name| posed.contains(name)).collect();
    let mut chosen: BTreeMap<(usize, usize), Candidate> = BTreeMap::new();
    for i in (0..n).filter(|&i| unposed.contains(&clip.names[i])) {
        let mut others: Vec<(usize, f32)> = (0..n)
            .filter(|&j| is_posed[j] && j.abs_diff(i) > opts.window)
            .filter(|&j| !matched.contains(&pair_id(clip.ids[i], clip.ids[j])))
            .map(|j| (j, scores[i][j]))
            .filter(|&(_, s)| s > 0.0)
            .collect();
        // Best first; ties to the earlier image, so that the list is the same on every run.
        others.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        if !others.is_empty() {
            out.frames += 1;
        }
        for &(j, score) in others.iter().take(opts.top_k) {
            let (a, b) = if i < j { (i, j) } else { (j, i) };
            chosen.entry((a, b)).or_insert_with(|| clip.candidate(a, b, score, 1.0));
        }
    }
    out.candidates = chosen.into_values().collect();
    out.num_candidates = out.candidates.len();
    out.seconds = t0.elapsed().as_secs_f64();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unposed_frame_gets_the_registered_frames_of_its_place() {
        // Frames 0–9 see place A, 10–19 place B, 20–29 place A again; the second visit is
        // unposed and the rest registered.
        let dir = tempfile::tempdir().unwrap();
        let db = super::super::tests::revisit_db(dir.path());
        let name = |i: usize| format!("frame_{i:06}.jpg");
        let unposed: HashSet<String> = (20..30).map(name).collect();
        let posed: HashSet<String> = (0..20).map(name).collect();
        let opts = LoopOptions { window: 3, branching: 8, top_k: 2, sample_per_image: 60, ..Default::default() };
        let found = retrieval_pairs(&db, &opts, &unposed, &posed).unwrap();
        assert_eq!((found.unposed, found.frames), (10, 10));
        assert!(found.candidates.len() <= 20 && found.candidates.len() >= 10, "{:?}", found.candidates);
        let index = |n: &str| n[6..12].parse::<usize>().unwrap();
        let mut best = std::collections::BTreeMap::new();
        for c in &found.candidates {
            let (a, b) = (index(&c.image1), index(&c.image2));
            assert!(posed.contains(&c.image1) && unposed.contains(&c.image2), "{c:?}: one posed, one not");
            assert!(b - a > 3, "{c:?} inside the window");
            let e = best.entry(b).or_insert((a, c.score));
            if c.score > e.1 {
                *e = (a, c.score);
            }
        }
        // Each frame's best match is the first visit's frame that saw the same stretch of A.
        for (&b, &(a, _)) in &best {
            assert!(a < 10 && (a as i64 - (29 - b as i64)).abs() <= 2, "frame {b}: best {a}");
        }
        assert_eq!(retrieval_pairs(&db, &opts, &unposed, &posed).unwrap().candidates, found.candidates);
        // Nothing unposed: nothing to retrieve.
        assert!(retrieval_pairs(&db, &opts, &HashSet::new(), &posed).unwrap().candidates.is_empty());
    }
}
