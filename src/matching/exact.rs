//! Exact nearest neighbours between two images' SIFT descriptors, with COLMAP's tests.
//!
//! COLMAP 3.8's CPU matcher finds neighbours with FLANN's randomised k-d trees, which draw
//! from the C library's `rand()`; its verifier threads reseed that generator at moments that
//! depend on scheduling, so the same database matches differently on every run (measured:
//! 455 of 686 pairs differ, one thread). Here every descriptor of one image is compared with
//! every descriptor of the other, as COLMAP's own brute-force path does
//! (`ComputeSiftDistanceMatrix`, `FindBestMatchesBruteForce`): similarity is the dot product
//! of the u8 descriptors, the angle is `acos(dot / 512²)`, a match must be within
//! `max_distance`, its angle below `max_ratio` × the second best, and with `cross_check` the
//! best in both directions. The result depends only on the descriptors.
//!
//! The products are one f32 matrix product per pair (`matrixmultiply` through nalgebra). It
//! is exact: every product of two u8 is at most 65,025 and a 128-term sum at most 8,323,200,
//! below 2²⁴, so every partial sum is an integer that f32 holds exactly, in any order.

use nalgebra::DMatrix;

/// COLMAP's matching tests (`SiftMatching.max_ratio`, `.max_distance`, `.cross_check`).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ExactOptions {
    pub max_ratio: f32,
    pub max_distance: f32,
    pub cross_check: bool,
}

impl Default for ExactOptions {
    /// COLMAP 3.8's defaults.
    fn default() -> Self {
        Self { max_ratio: 0.8, max_distance: 0.7, cross_check: true }
    }
}

/// One image's descriptors as a `dim × n` matrix (each descriptor one column). A pair's
/// product needs one side as rows: that side is transposed per pair (n × 128 values against
/// the n² × 128 of the product), so a batch holds each image's descriptors once.
pub struct DescriptorMatrix {
    cols: DMatrix<f32>,
}

impl DescriptorMatrix {
    /// From `n × dim` row-major u8 values.
    pub fn new(data: &[u8], dim: usize) -> Self {
        let n = data.len().checked_div(dim).unwrap_or(0);
        Self { cols: DMatrix::from_fn(dim, n, |j, i| data[i * dim + j] as f32) }
    }

    pub fn len(&self) -> usize {
        self.cols.ncols()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn dim(&self) -> usize {
        self.cols.nrows()
    }
}

/// The best and second-best similarity of one query, and the best's index.
#[derive(Clone, Copy)]
struct Best {
    index: i64,
    best: f32,
    second: f32,
}

impl Best {
    const NONE: Best = Best { index: -1, best: 0.0, second: 0.0 };

    /// COLMAP's update: a strictly larger similarity becomes the best (so ties keep the
    /// lower index), anything else larger than the second becomes the second.
    fn push(&mut self, index: usize, dot: f32) {
        if dot > self.best {
            self.index = index as i64;
            self.second = self.best;
            self.best = dot;
        } else if dot > self.second {
            self.second = dot;
        }
    }

    /// The best's index if it passes the distance and ratio tests.
    fn accepted(&self, o: &ExactOptions) -> Option<usize> {
        if self.index < 0 {
            return None;
        }
        const NORM: f32 = 1.0 / (512.0 * 512.0);
        let best = (NORM * self.best).min(1.0).acos();
        if best > o.max_distance {
            return None;
        }
        let second = (NORM * self.second).min(1.0).acos();
        // `>=` as COLMAP has it: equal best and second is ambiguous.
        if best >= o.max_ratio * second {
            return None;
        }
        Some(self.index as usize)
    }
}

/// Matches `[index in a, index in b]`, in order of the index in `a`.
pub fn match_pair(a: &DescriptorMatrix, b: &DescriptorMatrix, o: &ExactOptions) -> Vec<[u32; 2]> {
    if a.is_empty() || b.is_empty() || a.dim() != b.dim() {
        return Vec::new();
    }
    // n_a × n_b similarities, column-major: column j is every descriptor of `a` against
    // descriptor j of `b`.
    let dots = a.cols.transpose() * &b.cols;
    let (na, nb) = (a.len(), b.len());
    let mut best_a = vec![Best::NONE; na];
    let mut best_b = vec![Best::NONE; nb];
    for (j, col) in dots.column_iter().enumerate() {
        let bj = &mut best_b[j];
        for (i, &d) in col.iter().enumerate() {
            best_a[i].push(j, d);
            bj.push(i, d);
        }
    }
    let b_to_a: Vec<Option<usize>> =
        if o.cross_check { best_b.iter().map(|b| b.accepted(o)).collect() } else { Vec::new() };
    best_a
        .iter()
        .enumerate()
        .filter_map(|(i, best)| {
            let j = best.accepted(o)?;
            if o.cross_check && b_to_a[j] != Some(i) {
                return None;
            }
            Some([i as u32, j as u32])
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A descriptor of norm about 512: group g (bins 16g..16g+16) gets weight w.
    fn desc(groups: &[(usize, f32)]) -> Vec<u8> {
        let mut v = vec![0f32; 128];
        for &(g, w) in groups {
            v[g * 16..g * 16 + 16].iter_mut().for_each(|x| *x += w);
        }
        let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        v.iter().map(|x| (x / n * 512.0).round().min(255.0) as u8).collect()
    }

    fn mat(ds: &[Vec<u8>]) -> DescriptorMatrix {
        DescriptorMatrix::new(&ds.concat(), 128)
    }

    #[test]
    fn mutual_nearest_neighbours_pass_and_ambiguous_ones_do_not() {
        // Clipping at 255 keeps these from norm 512; use small entries spread over axes.
        let spread = |seed: usize| -> Vec<u8> {
            (0..128).map(|k| if (k * 7 + seed * 13).is_multiple_of(5) { 90 } else { 0 }).collect()
        };
        let a = mat(&[spread(1), spread(2), spread(3)]);
        let b = mat(&[spread(2), spread(1), spread(3), spread(3)]);
        let m = match_pair(&a, &b, &ExactOptions::default());
        // 0 ↔ 1 and 1 ↔ 0 are unique; 2 has two equal neighbours in b (ratio test: equal).
        assert_eq!(m, vec![[0, 1], [1, 0]]);
    }

    #[test]
    fn cross_check_and_distance_are_colmaps() {
        let a = mat(&[desc(&[(0, 1.0), (1, 0.1)])]);
        let b = mat(&[desc(&[(0, 1.0), (1, 0.1)]), desc(&[(5, 1.0), (6, 0.1)])]);
        assert_eq!(match_pair(&a, &b, &ExactOptions::default()), vec![[0, 0]]);
        // Orthogonal to both: no neighbour at all.
        let far = mat(&[desc(&[(3, 1.0)])]);
        assert!(match_pair(&far, &b, &ExactOptions::default()).is_empty());
        // 0.55 rad away: beyond a max_distance of 0.5, within 0.7.
        let near = mat(&[desc(&[(0, 1.0), (2, 0.6)])]);
        let tight = ExactOptions { max_distance: 0.5, ..Default::default() };
        assert!(match_pair(&near, &a, &tight).is_empty());
        assert_eq!(match_pair(&near, &a, &ExactOptions::default()), vec![[0, 0]]);
        // Both rows of b2 pick a's only row; a picks b2's row 0, so the cross check keeps only
        // that one.
        let b2 = mat(&[desc(&[(0, 1.0), (1, 0.1)]), desc(&[(0, 1.0), (2, 0.6)])]);
        let o = ExactOptions { max_ratio: 1.0, max_distance: 1.6, cross_check: true };
        assert_eq!(match_pair(&a, &b2, &o), vec![[0, 0]]);
        assert_eq!(match_pair(&b2, &a, &o), vec![[0, 0]]);
        let one_way = ExactOptions { cross_check: false, ..o };
        assert_eq!(match_pair(&b2, &a, &one_way), vec![[0, 0], [1, 0]]);
        // The ratio test: a's row against two equally near rows is ambiguous.
        let twins = mat(&[desc(&[(0, 1.0), (1, 0.1)]), desc(&[(0, 1.0), (1, 0.1)])]);
        assert!(match_pair(&a, &twins, &ExactOptions::default()).is_empty());
    }

    #[test]
    fn products_are_exact_integers() {
        let a: Vec<u8> = (0..128).map(|k| 255 - (k % 3) as u8).collect();
        let m = DescriptorMatrix::new(&a, 128);
        let dot = (m.cols.transpose() * &m.cols)[(0, 0)];
        let exact: u64 = a.iter().map(|&x| x as u64 * x as u64).sum();
        assert_eq!(dot as u64, exact);
        assert!(match_pair(&m, &DescriptorMatrix::new(&[], 128), &ExactOptions::default()).is_empty());
    }
}
