//! Which image pairs a matcher tries, built exactly as COLMAP 3.8's `sequential_matcher` and
//! `exhaustive_matcher` build them (images in name order), so that exact matching tries the
//! same pairs as the matcher it replaces.

/// How pairs are chosen. Indices are into the images sorted by name.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub enum PairRule {
    /// `SequentialMatching.overlap` and `.quadratic_overlap`.
    Sequential {
        overlap: usize,
        quadratic: bool,
    },
    Exhaustive,
}

impl PairRule {
    /// The pairs `(i, j)`, `i < j`, for `n` images, in the order COLMAP matches them, each once.
    pub fn pairs(&self, n: usize) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        match *self {
            PairRule::Sequential { overlap, quadratic } => {
                for i in 0..n {
                    let start = out.len();
                    // COLMAP's loop: offsets 0..overlap (0 is the image itself and skipped),
                    // each followed by 2^offset when quadratic; it stops at the first offset
                    // past the last image, quadratic ones included.
                    for k in 0..overlap {
                        if i + k >= n {
                            break;
                        }
                        let mut push = |j: usize| {
                            if j != i && !out[start..].contains(&(i, j)) {
                                out.push((i, j));
                            }
                        };
                        push(i + k);
                        if quadratic && k < usize::BITS as usize - 1 && i + (1 << k) < n {
                            push(i + (1 << k));
                        }
                    }
                }
            }
            PairRule::Exhaustive => {
                for i in 0..n {
                    for j in i + 1..n {
                        out.push((i, j));
                    }
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequential_pairs_follow_colmap_38() {
        // overlap 5, quadratic: offsets 1, 2, 3, 4 interleaved with 1, 2, 4, 8, 16.
        let r = PairRule::Sequential { overlap: 5, quadratic: true };
        let p = r.pairs(40);
        let from0: Vec<usize> = p.iter().filter(|(i, _)| *i == 0).map(|&(_, j)| j).collect();
        assert_eq!(from0, vec![1, 2, 4, 3, 8, 16], "COLMAP's order (its log of this clip shows it)");
        // Near the end COLMAP stops at the first linear offset past the last image.
        let last: Vec<usize> = p.iter().filter(|(i, _)| *i == 37).map(|&(_, j)| j).collect();
        assert_eq!(last, vec![38, 39]);
        assert!(p.iter().all(|&(i, j)| i < j && j < 40));
        let mut dedup = p.clone();
        dedup.sort();
        dedup.dedup();
        assert_eq!(dedup.len(), p.len(), "each pair once");
        // Without quadratic: offsets 1..overlap-1 only.
        let lin = PairRule::Sequential { overlap: 3, quadratic: false };
        assert_eq!(lin.pairs(4), vec![(0, 1), (0, 2), (1, 2), (1, 3), (2, 3)]);
    }

    #[test]
    fn exhaustive_pairs_are_all_pairs() {
        assert_eq!(PairRule::Exhaustive.pairs(3), vec![(0, 1), (0, 2), (1, 2)]);
        assert_eq!(PairRule::Exhaustive.pairs(0), vec![]);
    }
}
