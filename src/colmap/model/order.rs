//! The order in which COLMAP 3.8 writes records. COLMAP 3.8 keeps cameras, images and points in
//! `std::unordered_map`s and writes them in the map's iteration order, which (with libstdc++,
//! as in Debian's package) depends on the ids and on the order they were inserted, i.e. the
//! order of the file it read. [`colmap38_iteration_order`] reproduces that order exactly by
//! replaying libstdc++'s `_Hashtable` insertions (identity hash, prime bucket counts, maximum
//! load factor 1), so that a conversion done here can be byte-identical to `model_converter`'s.

/// Bucket counts libstdc++'s `_Prime_rehash_policy` chooses from (its `__prime_list` from 17 on;
/// smaller requests use its `__fast_bkt` table).
const PRIMES: &[u64] = &[
    17,
    19,
    23,
    29,
    31,
    37,
    41,
    43,
    47,
    53,
    59,
    61,
    67,
    71,
    73,
    79,
    83,
    89,
    97,
    103,
    109,
    113,
    127,
    137,
    139,
    149,
    157,
    167,
    179,
    193,
    199,
    211,
    227,
    241,
    257,
    277,
    293,
    313,
    337,
    359,
    383,
    409,
    439,
    467,
    503,
    541,
    577,
    619,
    661,
    709,
    761,
    823,
    887,
    953,
    1031,
    1109,
    1193,
    1289,
    1381,
    1493,
    1613,
    1741,
    1879,
    2029,
    2179,
    2357,
    2549,
    2753,
    2971,
    3209,
    3469,
    3739,
    4027,
    4349,
    4703,
    5087,
    5503,
    5953,
    6427,
    6949,
    7517,
    8123,
    8783,
    9497,
    10273,
    11113,
    12011,
    12983,
    14033,
    15173,
    16411,
    17749,
    19183,
    20753,
    22447,
    24281,
    26267,
    28411,
    30727,
    33223,
    35933,
    38873,
    42043,
    45481,
    49201,
    53201,
    57557,
    62233,
    67307,
    72817,
    78779,
    85229,
    92203,
    99733,
    107897,
    116731,
    126271,
    136607,
    147793,
    159871,
    172933,
    187091,
    202409,
    218971,
    236897,
    256279,
    277261,
    299951,
    324503,
    351061,
    379787,
    410857,
    444487,
    480881,
    520241,
    562841,
    608903,
    658753,
    712697,
    771049,
    834181,
    902483,
    976369,
    1056323,
    1142821,
    1236397,
    1337629,
    1447153,
    1565659,
    1693859,
    1832561,
    1982627,
    2144977,
    2320627,
    2510653,
    2716249,
    2938679,
    3179303,
    3439651,
    3721303,
    4026031,
    4355707,
    4712381,
    5098259,
    5515729,
    5967347,
    6456007,
    6984629,
    7556579,
    8175383,
    8844859,
    9569143,
    10352717,
    11200489,
    12117689,
    13109983,
    14183539,
    15345007,
    16601593,
    17961079,
    19431899,
    21023161,
    22744717,
    24607243,
    26622317,
    28802401,
    31160981,
    33712729,
    36473443,
    39460231,
    42691603,
    46187573,
    49969847,
    54061849,
    58488943,
    63278561,
    68460391,
    74066549,
    80131819,
    86693767,
    93793069,
    101473717,
    109783337,
    118773397,
    128499677,
    139022417,
    150406843,
    162723577,
    176048909,
    190465427,
    206062531,
    222936881,
    241193053,
    260944219,
    282312799,
    305431229,
    330442829,
    357502601,
    386778277,
    418451333,
    452718089,
    489790921,
    529899637,
    573292817,
    620239453,
    671030513,
    725980837,
    785430967,
    849749479,
    919334987,
    994618837,
    1076067617,
    1164186217,
    1259520799,
    1362662261,
    1474249943,
    1594975441,
    1725587117,
    1866894511,
    2019773507,
    2185171673,
    2364114217,
    2557710269,
    2767159799,
    2993761039,
    3238918481,
    3504151727,
    3791104843,
    4101556399,
    4294967291,
    6442450933,
    8589934583,
    12884901857,
    17179869143,
    25769803693,
    34359738337,
    51539607367,
    68719476731,
    103079215087,
    137438953447,
    206158430123,
    274877906899,
    412316860387,
    549755813881,
    824633720731,
    1099511627689,
    1649267441579,
];

const FAST_BKT: [u64; 14] = [2, 2, 2, 3, 5, 5, 7, 7, 11, 11, 11, 11, 13, 13];
const NONE: usize = usize::MAX;

struct Policy {
    next_resize: u64,
}

impl Policy {
    fn next_bkt(&mut self, n: u64) -> u64 {
        if n < FAST_BKT.len() as u64 {
            if n == 0 {
                return 1;
            }
            let b = FAST_BKT[n as usize];
            self.next_resize = b;
            return b;
        }
        let i = PRIMES.partition_point(|&p| p < n);
        if i + 1 >= PRIMES.len() {
            self.next_resize = u64::MAX;
            return PRIMES[PRIMES.len() - 1];
        }
        self.next_resize = PRIMES[i];
        PRIMES[i]
    }

    /// `_M_need_rehash(n_bkt, n_elt, 1)`: the new bucket count, if any.
    fn need_rehash(&mut self, n_bkt: u64, n_elt: u64) -> Option<u64> {
        if n_elt + 1 > self.next_resize {
            let min_bkts = (n_elt + 1).max(if self.next_resize == 0 { 11 } else { 0 }) as f64;
            if min_bkts >= n_bkt as f64 {
                return Some(self.next_bkt((min_bkts.floor() as u64 + 1).max(n_bkt * 2)));
            }
            self.next_resize = n_bkt;
        }
        None
    }
}

/// The iteration order of a libstdc++ `std::unordered_map` with integer keys after inserting
/// `keys` in the given order (a key seen before is ignored, as `emplace` does).
pub fn colmap38_iteration_order(keys: &[u64]) -> Vec<u64> {
    let n = keys.len();
    let sentinel = n; // `_M_before_begin`
    let mut next = vec![NONE; n + 1];
    let mut bucket_count: u64 = 1;
    let mut buckets: Vec<usize> = vec![NONE; 1];
    let mut policy = Policy { next_resize: 0 };
    let mut seen = std::collections::HashSet::with_capacity(n);
    let mut count: u64 = 0;
    for (i, &key) in keys.iter().enumerate() {
        if !seen.insert(key) {
            continue;
        }
        if let Some(nb) = policy.need_rehash(bucket_count, count) {
            // `_M_rehash_aux(nb, true_type)`.
            let mut new_buckets = vec![NONE; nb as usize];
            let mut p = next[sentinel];
            next[sentinel] = NONE;
            let mut bbegin_bkt = 0usize;
            while p != NONE {
                let following = next[p];
                let bkt = (keys[p] % nb) as usize;
                if new_buckets[bkt] == NONE {
                    next[p] = next[sentinel];
                    next[sentinel] = p;
                    new_buckets[bkt] = sentinel;
                    if next[p] != NONE {
                        new_buckets[bbegin_bkt] = p;
                    }
                    bbegin_bkt = bkt;
                } else {
                    next[p] = next[new_buckets[bkt]];
                    next[new_buckets[bkt]] = p;
                }
                p = following;
            }
            buckets = new_buckets;
            bucket_count = nb;
        }
        // `_M_insert_bucket_begin(bkt, node)`.
        let bkt = (key % bucket_count) as usize;
        if buckets[bkt] != NONE {
            next[i] = next[buckets[bkt]];
            next[buckets[bkt]] = i;
        } else {
            next[i] = next[sentinel];
            next[sentinel] = i;
            if next[i] != NONE {
                buckets[(keys[next[i]] % bucket_count) as usize] = i;
            }
            buckets[bkt] = sentinel;
        }
        count += 1;
    }
    let mut out = Vec::with_capacity(count as usize);
    let mut p = next[sentinel];
    while p != NONE {
        out.push(keys[p]);
        p = next[p];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_orders_observed_from_colmap_3_8() {
        // `colmap model_converter` (Debian 3.8) on cameras written in this order.
        assert_eq!(colmap38_iteration_order(&[3, 1, 7, 2, 9]), vec![9, 2, 7, 1, 3]);
        assert_eq!(colmap38_iteration_order(&[]), Vec::<u64>::new());
        assert_eq!(colmap38_iteration_order(&[5, 5]), vec![5]);
    }
}
