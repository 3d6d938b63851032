//! VQ3D scores, computed exactly as the two evaluation scripts in the wild compute them.
//!
//! - [`Convention::Ego4d`]: Ego4D's `VQ3D/scripts/eval.py` with `VQ3D/API/metrics.py`. A query
//!   has an estimate when it has `pred_3d_vec_world`; L2 = ‖pred_3d_vec_world −
//!   gt_3d_vec_world_1‖; success compares the prediction with `Rz_90 · (c₁ + c₂)/2` (the mean of
//!   the two annotated box centres, turned into the world frame); a query has a query-frame
//!   vector when it has `pred_3d_vec`, and the angle is between `pred_3d_vec` and `gt_3d_vec_1`.
//! - [`Convention::Egoloc`]: the method authors' `eval.py` (Wayne-Mai/EgoLoc). Same presence
//!   test on `pred_3d_vec_world`, but L2 = ‖mp_pred_3d_vec_world − mp_gt_3d_vec_world_1‖,
//!   success against the mean of the two boxes' `mp_center` (middle of the turned corners'
//!   bounds), "has a query-frame pose" = `pred_3d_vec_query_frame` present and not null, angle
//!   between `mp_pred_3d_vec_query_frame` and `mp_gt_3d_vec_1`.
//!
//! Both: success ⇔ ‖c − t‖ < 6·(d_gt + δ), d_gt = ‖c₁ − c₂‖ (annotation frame), δ =
//! exp(−mean(diag₁, diag₂)); Succ* = successes / queries with an estimate; Succ = successes
//! among queries that also have a query-frame vector / all queries; QwP = queries with a
//! query-frame vector / all queries; L2 and angle are means (numpy's pairwise summation) over
//! the queries that have them. A null prediction counts as absent (Ego4D's script would crash).

use std::collections::BTreeMap;

use nalgebra::Vector3;
use serde::Serialize;

use super::annotations::{AnnotationError, AnnotationFile, QueryKey, QuerySet, box3, rz_90_4, vec3};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Convention {
    Ego4d,
    Egoloc,
}

impl std::fmt::Display for Convention {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Convention::Ego4d => "ego4d",
            Convention::Egoloc => "egoloc",
        })
    }
}

/// The score of one query.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct QueryScore {
    pub key: QueryKey,
    pub has_estimate: bool,
    pub has_query_vec: bool,
    pub l2: Option<f64>,
    pub angle: Option<f64>,
    /// The angle with the cosine clamped to [−1, 1] (finite where rounding made `angle` NaN).
    pub angle_clamped: Option<f64>,
    pub success: Option<bool>,
}

/// Aggregated scores (percentages for `succ_star`, `succ`, `qwp`; metres; radians).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Scores {
    pub total: usize,
    pub with_estimate: usize,
    pub with_query_pose: usize,
    /// `None` (JSON null) where numpy's mean of an empty list is NaN.
    pub l2: Option<f64>,
    /// As the scripts compute it: NaN (null) as soon as one cosine rounds past ±1.
    pub angle: Option<f64>,
    /// Mean angle with each cosine clamped to [−1, 1] (not in the scripts; never NaN for
    /// non-zero vectors).
    pub angle_clamped: Option<f64>,
    pub succ_star: Option<f64>,
    pub succ: Option<f64>,
    pub qwp: Option<f64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Evaluation {
    pub convention: Convention,
    #[serde(flatten)]
    pub scores: Scores,
    #[serde(skip)]
    pub queries: Vec<QueryScore>,
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// numpy's `np.add.reduce` for float64 (pairwise summation, blocks of 8 below 128 elements).
pub fn numpy_sum(a: &[f64]) -> f64 {
    fn pairwise(a: &[f64]) -> f64 {
        let n = a.len();
        if n < 8 {
            let mut res = 0.0;
            for x in a {
                res += x;
            }
            res
        } else if n <= 128 {
            let mut r = [0.0; 8];
            r.copy_from_slice(&a[..8]);
            let mut i = 8;
            while i < n - n % 8 {
                for j in 0..8 {
                    r[j] += a[i + j];
                }
                i += 8;
            }
            let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
            while i < n {
                res += a[i];
                i += 1;
            }
            res
        } else {
            let mut n2 = n / 2;
            n2 -= n2 % 8;
            pairwise(&a[..n2]) + pairwise(&a[n2..])
        }
    }
    0.0 + pairwise(a)
}

/// numpy's `np.mean` of a list of floats (NaN when empty).
pub fn numpy_mean(a: &[f64]) -> f64 {
    numpy_sum(a) / a.len() as f64
}

/// `np.linalg.norm` of a 3-vector: √(x² + y² + z²), summed left to right.
pub fn norm3(v: &Vector3<f64>) -> f64 {
    (v.x * v.x + v.y * v.y + v.z * v.z).sqrt()
}

fn dot3(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.x * b.x + a.y * b.y + a.z * b.z
}

/// Angle (radians) between two vectors as `metrics.angularError` computes it (NaN if either
/// is zero or rounding pushes the cosine past ±1, as there).
pub fn angular_error(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    (dot3(a, b) / (norm3(a) * norm3(b))).acos()
}

/// The success criterion ‖c − t‖ < 6·(d_gt + δ) for a prediction `t` against the two boxes.
pub fn success(t: &Vector3<f64>, c: &Vector3<f64>, q: &QuerySet) -> Result<bool, String> {
    let b1 = box3(q, 1)?;
    let b2 = box3(q, 2)?;
    let d = norm3(&(c - t));
    let d_gt = norm3(&(b1.center - b2.center));
    let m = (b1.diagonal() + b2.diagonal()) / 2.0;
    let delta = (-m).exp();
    Ok(d < 6.0 * (d_gt + delta))
}

/// The centre `c` success is measured against, per convention.
pub fn success_center(q: &QuerySet, conv: Convention) -> Result<Vector3<f64>, String> {
    let b1 = box3(q, 1)?;
    let b2 = box3(q, 2)?;
    Ok(match conv {
        Convention::Ego4d => {
            let c = (b1.center + b2.center) / 2.0;
            let r = super::annotations::mat4_vec(&rz_90_4(), &[c.x, c.y, c.z, 1.0]);
            Vector3::new(r[0] / r[3], r[1] / r[3], r[2] / r[3])
        }
        Convention::Egoloc => (b1.mp_center() + b2.mp_center()) / 2.0,
    })
}

fn need(q: &QuerySet, key: &str) -> Result<Vector3<f64>, String> {
    vec3(q, key)?.ok_or_else(|| format!("no '{key}' (needed to score this query)"))
}

/// Scores one query set.
pub fn score_query(key: &QueryKey, q: &QuerySet, conv: Convention) -> Result<QueryScore, AnnotationError> {
    let qerr = |msg: String| AnnotationError::Query { query: key.to_string(), msg };
    let mut s = QueryScore {
        key: key.clone(),
        has_estimate: false,
        has_query_vec: false,
        l2: None,
        angle: None,
        angle_clamped: None,
        success: None,
    };
    if vec3(q, "pred_3d_vec_world").map_err(qerr)?.is_none() {
        return Ok(s);
    }
    s.has_estimate = true;
    let (pred_key, gt_key) = match conv {
        Convention::Ego4d => ("pred_3d_vec_world", "gt_3d_vec_world_1"),
        Convention::Egoloc => ("mp_pred_3d_vec_world", "mp_gt_3d_vec_world_1"),
    };
    let t = need(q, pred_key).map_err(qerr)?;
    let g = need(q, gt_key).map_err(qerr)?;
    s.l2 = Some(norm3(&(t - g)));
    let c = success_center(q, conv).map_err(qerr)?;
    let ok = success(&t, &c, q).map_err(qerr)?;
    s.success = Some(ok);
    let (presence, pv, gv) = match conv {
        Convention::Ego4d => ("pred_3d_vec", "pred_3d_vec", "gt_3d_vec_1"),
        Convention::Egoloc => ("pred_3d_vec_query_frame", "mp_pred_3d_vec_query_frame", "mp_gt_3d_vec_1"),
    };
    if vec3(q, presence).map_err(qerr)?.is_some() {
        s.has_query_vec = true;
        let p = need(q, pv).map_err(qerr)?;
        let gq = need(q, gv).map_err(qerr)?;
        s.angle = Some(angular_error(&p, &gq));
        s.angle_clamped = Some((dot3(&p, &gq) / (norm3(&p) * norm3(&gq))).clamp(-1.0, 1.0).acos());
    }
    Ok(s)
}

/// Aggregates per-query scores the way the scripts do.
pub fn aggregate(scores: &[QueryScore]) -> Scores {
    let total = scores.len();
    let l2: Vec<f64> = scores.iter().filter_map(|s| s.l2).collect();
    let angles: Vec<f64> = scores.iter().filter_map(|s| s.angle).collect();
    let clamped: Vec<f64> = scores.iter().filter_map(|s| s.angle_clamped).collect();
    let with_estimate = scores.iter().filter(|s| s.has_estimate).count();
    let with_query_pose = scores.iter().filter(|s| s.has_query_vec).count();
    let succ_star_n = scores.iter().filter(|s| s.success == Some(true)).count();
    let succ_n = scores.iter().filter(|s| s.success == Some(true) && s.has_query_vec).count();
    let pct = |n: usize, d: usize| finite(n as f64 / d as f64 * 100.0);
    Scores {
        total,
        with_estimate,
        with_query_pose,
        l2: finite(numpy_mean(&l2)),
        angle: finite(numpy_mean(&angles)),
        angle_clamped: finite(numpy_mean(&clamped)),
        succ_star: pct(succ_star_n, with_estimate),
        succ: pct(succ_n, total),
        qwp: pct(with_query_pose, total),
    }
}

/// Scores a whole results file.
pub fn evaluate(file: &AnnotationFile, conv: Convention) -> Result<Evaluation, AnnotationError> {
    let queries = file.queries().map(|(k, q)| score_query(&k, q, conv)).collect::<Result<Vec<_>, _>>()?;
    Ok(Evaluation { convention: conv, scores: aggregate(&queries), queries })
}

impl Evaluation {
    /// Scores per clip, in file order of first appearance.
    pub fn per_clip(&self) -> Vec<(String, Scores)> {
        let mut order: Vec<String> = Vec::new();
        let mut groups: BTreeMap<String, Vec<QueryScore>> = BTreeMap::new();
        for q in &self.queries {
            if !groups.contains_key(&q.key.clip_uid) {
                order.push(q.key.clip_uid.clone());
            }
            groups.entry(q.key.clip_uid.clone()).or_default().push(q.clone());
        }
        order.into_iter().map(|c| (c.clone(), aggregate(&groups[&c]))).collect()
    }
}

impl Scores {
    /// A row for a paper-style table: `| Succ% | Succ*% | L2 (m) | angle (rad) | QwP% |`.
    pub fn table_row(&self, name: &str) -> String {
        let f = |x: Option<f64>| x.map_or("–".to_string(), |v| format!("{v:.2}"));
        format!(
            "| {name} | {} | {} | {} | {} | {} |",
            f(self.succ),
            f(self.succ_star),
            f(self.l2),
            f(self.angle),
            f(self.qwp)
        )
    }

    pub const TABLE_HEADER: &'static str =
        "| method | Succ (%) | Succ* (%) | L2 (m) | angle (rad) | QwP (%) |\n|---|---|---|---|---|---|";
}

/// The reasons `localize` recorded (`localize_reasons`) for the queries without a full answer,
/// summed per clip (a query with two reasons counts in both).
pub fn reasons_per_clip(file: &AnnotationFile) -> BTreeMap<String, BTreeMap<String, usize>> {
    let mut out: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
    for (key, q) in file.queries() {
        let clip = out.entry(key.clip_uid.clone()).or_default();
        let reasons = q.get("localize_reasons").and_then(serde_json::Value::as_array);
        for r in reasons.into_iter().flatten().filter_map(serde_json::Value::as_str) {
            *clip.entry(r.to_string()).or_default() += 1;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numpy_sum_matches_numpy_pairwise_order() {
        // numpy: np.sum([1e16] + [1.0]*199) == 1.0000000000000188e+16 (pairwise blocks keep
        // some of the ones); a left-to-right sum gives exactly 1e16.
        let mut a = vec![1e16];
        a.extend(std::iter::repeat_n(1.0, 199));
        assert_eq!(numpy_sum(&a), 1.0000000000000188e16);
        let naive: f64 = a.iter().sum();
        assert_eq!(naive, 1e16);
        assert!(numpy_mean(&[]).is_nan());
        assert_eq!(numpy_mean(&[1.0, 2.0, 4.0]), 7.0 / 3.0);
    }
}
