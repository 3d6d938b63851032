//! A visual vocabulary trained on the clip's own SIFT descriptors: a two-level k-means tree
//! (B top clusters, each split into up to B words), so that quantizing a descriptor costs 2·B
//! distances instead of B². Training is k-means++ seeding and Lloyd iterations, assignments in
//! parallel; the result depends only on the sample and the seed (ties go to the lower index,
//! sums are taken in a fixed order).

use rayon::prelude::*;

use crate::synth::rng::Rng;

/// Descriptor length (SIFT).
pub const DIM: usize = 128;

/// Squared Euclidean distance between two descriptors (8-wide partial sums, which the
/// compiler vectorizes).
#[inline]
pub fn dist2(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    for (ca, cb) in a.chunks_exact(8).zip(b.chunks_exact(8)) {
        for k in 0..8 {
            let d = ca[k] - cb[k];
            acc[k] += d * d;
        }
    }
    acc.iter().sum()
}

/// Index and squared distance of the centroid (rows of `centroids`) nearest to `x`.
#[inline]
fn nearest(centroids: &[f32], x: &[f32]) -> (usize, f32) {
    let mut best = (0, f32::INFINITY);
    for (i, c) in centroids.chunks_exact(DIM).enumerate() {
        let d = dist2(c, x);
        if d < best.1 {
            best = (i, d);
        }
    }
    best
}

/// k-means on `data` (rows of DIM): at most `k` centroids (fewer when there are fewer distinct
/// points), `iters` Lloyd iterations after k-means++ seeding.
pub fn kmeans(data: &[f32], k: usize, iters: usize, rng: &mut Rng) -> Vec<f32> {
    let n = data.len() / DIM;
    if n == 0 || k == 0 {
        return Vec::new();
    }
    let row = |i: usize| &data[i * DIM..(i + 1) * DIM];
    // k-means++: each new centre drawn with probability proportional to the squared distance
    // to the nearest centre so far.
    let mut centroids: Vec<f32> = row(rng.below(n)).to_vec();
    let mut d2: Vec<f32> = (0..n).into_par_iter().map(|i| dist2(row(i), &centroids[..DIM])).collect();
    while centroids.len() / DIM < k {
        let total: f64 = d2.iter().map(|&d| d as f64).sum();
        if total <= 0.0 {
            break;
        }
        let mut r = rng.f64() * total;
        let mut pick = n - 1;
        for (i, &d) in d2.iter().enumerate() {
            r -= d as f64;
            if r < 0.0 {
                pick = i;
                break;
            }
        }
        let c = row(pick).to_vec();
        d2.par_iter_mut().enumerate().for_each(|(i, d)| *d = d.min(dist2(row(i), &c)));
        centroids.extend_from_slice(&c);
    }
    let kk = centroids.len() / DIM;
    for _ in 0..iters {
        let assign: Vec<usize> = (0..n).into_par_iter().map(|i| nearest(&centroids, row(i)).0).collect();
        let mut sums = vec![0.0f64; kk * DIM];
        let mut counts = vec![0usize; kk];
        for (i, &a) in assign.iter().enumerate() {
            counts[a] += 1;
            for (s, &v) in sums[a * DIM..(a + 1) * DIM].iter_mut().zip(row(i)) {
                *s += v as f64;
            }
        }
        let mut moved = false;
        for c in 0..kk {
            if counts[c] == 0 {
                continue; // an empty cluster keeps its centre
            }
            for d in 0..DIM {
                let v = (sums[c * DIM + d] / counts[c] as f64) as f32;
                moved |= v != centroids[c * DIM + d];
                centroids[c * DIM + d] = v;
            }
        }
        if !moved {
            break;
        }
    }
    centroids
}

/// A two-level vocabulary tree.
#[derive(Clone, Debug)]
pub struct Vocabulary {
    pub branching: usize,
    top: Vec<f32>,
    /// Per top cluster, its words' centroids.
    leaves: Vec<Vec<f32>>,
    /// First word id of each top cluster's words.
    offsets: Vec<usize>,
    pub num_words: usize,
}

impl Vocabulary {
    /// Trains on `sample` (rows of DIM).
    pub fn train(sample: &[f32], branching: usize, iters: usize, seed: u64) -> Vocabulary {
        let mut rng = Rng::stream(seed, "vocabulary-top");
        let top = kmeans(sample, branching, iters, &mut rng);
        let n = sample.len() / DIM;
        let assign: Vec<usize> =
            (0..n).into_par_iter().map(|i| nearest(&top, &sample[i * DIM..(i + 1) * DIM]).0).collect();
        let ntop = top.len() / DIM;
        let mut members: Vec<Vec<f32>> = vec![Vec::new(); ntop];
        for (i, &a) in assign.iter().enumerate() {
            members[a].extend_from_slice(&sample[i * DIM..(i + 1) * DIM]);
        }
        let leaves: Vec<Vec<f32>> = members
            .iter()
            .enumerate()
            .map(|(c, m)| {
                let mut rng = Rng::stream(seed, &format!("vocabulary-{c}"));
                let l = kmeans(m, branching, iters, &mut rng);
                // A top cluster without members is one word: its own centre.
                if l.is_empty() { top[c * DIM..(c + 1) * DIM].to_vec() } else { l }
            })
            .collect();
        let mut offsets = Vec::with_capacity(ntop);
        let mut num_words = 0;
        for l in &leaves {
            offsets.push(num_words);
            num_words += l.len() / DIM;
        }
        Vocabulary { branching, top, leaves, offsets, num_words }
    }

    /// The word of descriptor `x`.
    #[inline]
    pub fn word(&self, x: &[f32]) -> u32 {
        let (t, _) = nearest(&self.top, x);
        let (l, _) = nearest(&self.leaves[t], x);
        (self.offsets[t] + l) as u32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points around `centres`, `per` each, with small noise.
    fn blobs(centres: &[[f32; 2]], per: usize, rng: &mut Rng) -> Vec<f32> {
        let mut out = Vec::new();
        for c in centres {
            for _ in 0..per {
                let mut v = vec![0.0f32; DIM];
                v[0] = c[0] + rng.normal() as f32;
                v[1] = c[1] + rng.normal() as f32;
                out.extend(v);
            }
        }
        out
    }

    #[test]
    fn kmeans_finds_separated_clusters_and_is_deterministic() {
        let centres = [[0.0, 0.0], [100.0, 0.0], [0.0, 100.0], [100.0, 100.0]];
        let data = blobs(&centres, 50, &mut Rng::new(1));
        let c1 = kmeans(&data, 4, 10, &mut Rng::new(5));
        let c2 = kmeans(&data, 4, 10, &mut Rng::new(5));
        assert_eq!(c1, c2);
        for c in centres {
            let best = c1
                .chunks_exact(DIM)
                .map(|k| ((k[0] - c[0]).powi(2) + (k[1] - c[1]).powi(2)).sqrt())
                .fold(f32::MAX, f32::min);
            assert!(best < 1.0, "no centroid near {c:?} (nearest {best})");
        }
        // Fewer distinct points than k: no duplicate centres.
        let few = blobs(&[[5.0, 5.0]], 1, &mut Rng::new(2));
        assert_eq!(kmeans(&few, 8, 3, &mut Rng::new(3)).len(), DIM);
    }

    #[test]
    fn tree_words_separate_clusters() {
        let centres: Vec<[f32; 2]> = (0..16).map(|i| [(i % 4) as f32 * 50.0, (i / 4) as f32 * 50.0]).collect();
        let data = blobs(&centres, 30, &mut Rng::new(4));
        let v = Vocabulary::train(&data, 4, 10, 9);
        assert!(v.num_words <= 16 && v.num_words >= 12, "{} words", v.num_words);
        // Points of one blob share a word far more often than points of different blobs.
        let words: Vec<u32> = data.chunks_exact(DIM).map(|x| v.word(x)).collect();
        let mut same_blob_same_word = 0;
        let mut other_blob_same_word = 0;
        for i in 0..words.len() {
            for j in i + 1..words.len() {
                let same_blob = i / 30 == j / 30;
                if words[i] == words[j] {
                    if same_blob { same_blob_same_word += 1 } else { other_blob_same_word += 1 }
                }
            }
        }
        assert!(
            same_blob_same_word > 10 * other_blob_same_word.max(1),
            "{same_blob_same_word} vs {other_blob_same_word}"
        );
    }
}
