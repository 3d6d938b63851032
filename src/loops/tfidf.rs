//! Bag-of-words image vectors with tf-idf weights and their cosine similarities, through an
//! inverted file (each word lists the images that contain it), so that scoring every image
//! against every other costs the shared words only.

/// One image's words: sorted `(word, count)`.
pub type Bag = Vec<(u32, u32)>;

/// The words of a list of word ids, counted.
pub fn bag(mut words: Vec<u32>) -> Bag {
    words.sort_unstable();
    let mut out: Bag = Vec::new();
    for w in words {
        match out.last_mut() {
            Some((lw, c)) if *lw == w => *c += 1,
            _ => out.push((w, 1)),
        }
    }
    out
}

/// Cosine similarities of tf-idf vectors: `scores[i][j]` (symmetric, 0 on the diagonal).
/// tf = count / words in the image, idf = ln(N / images with the word); each vector is
/// L2-normalized. Words in every image get idf 0 and count for nothing.
pub fn similarity(bags: &[Bag], num_words: usize) -> Vec<Vec<f32>> {
    let n = bags.len();
    let mut df = vec![0u32; num_words];
    for b in bags {
        for &(w, _) in b {
            df[w as usize] += 1;
        }
    }
    let idf: Vec<f64> = df.iter().map(|&d| if d == 0 { 0.0 } else { (n as f64 / d as f64).ln() }).collect();
    // Weighted, normalized vectors, and the inverted file.
    let mut inverted: Vec<Vec<(u32, f32)>> = vec![Vec::new(); num_words];
    for (i, b) in bags.iter().enumerate() {
        let total: u32 = b.iter().map(|&(_, c)| c).sum();
        if total == 0 {
            continue;
        }
        let v: Vec<(u32, f64)> = b.iter().map(|&(w, c)| (w, c as f64 / total as f64 * idf[w as usize])).collect();
        let norm = v.iter().map(|(_, x)| x * x).sum::<f64>().sqrt();
        if norm <= 0.0 {
            continue;
        }
        for (w, x) in v {
            if x > 0.0 {
                inverted[w as usize].push((i as u32, (x / norm) as f32));
            }
        }
    }
    let mut scores = vec![vec![0.0f32; n]; n];
    for list in &inverted {
        for (a, &(i, x)) in list.iter().enumerate() {
            for &(j, y) in &list[a + 1..] {
                let s = x * y;
                scores[i as usize][j as usize] += s;
                scores[j as usize][i as usize] += s;
            }
        }
    }
    scores
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_bags_score_one_disjoint_zero_and_common_words_nothing() {
        let bags =
            vec![bag(vec![1, 2, 3, 3, 9]), bag(vec![3, 1, 2, 3, 9]), bag(vec![4, 5, 6, 9]), bag(vec![4, 5, 7, 9])];
        assert_eq!(bags[0], vec![(1, 1), (2, 1), (3, 2), (9, 1)]);
        let s = similarity(&bags, 10);
        assert!((s[0][1] - 1.0).abs() < 1e-6, "{}", s[0][1]);
        // Word 9 is in every image: idf 0, so images 0 and 2 share nothing that counts.
        assert_eq!(s[0][2], 0.0);
        assert!(s[2][3] > 0.0 && s[2][3] < 1.0);
        assert_eq!(s[2][3], s[3][2]);
        assert_eq!(s[1][1], 0.0);
    }
}
