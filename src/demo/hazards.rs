//! What the suite's unanswered queries are up against: the synthetic hazard, from the clip's
//! `clip.json` (the generator's truth), at the frames a query lacks a pose for — its query
//! frame, or its response track when no track frame has one. A tool cannot see these labels;
//! the suite prints them beside each row's reasons so that a reader can tell a frame no SfM
//! pipeline poses (a blurred fast head turn whose frames match nothing outside it) from one a
//! better configuration could have posed (no hazard at all).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use anyhow::Context;

use crate::vq3d::annotations::AnnotationFile;

/// The hazard kinds, in the order a frame with several is labelled by.
const KINDS: [(&str, &str); 5] = [
    ("breaks", "break"),
    ("fast_turn_frames", "fast turn"),
    ("bare_frames", "bare"),
    ("occluded_frames", "occluded"),
    ("blurred_frames", "blurred"),
];

/// A clip's hazard per frame and its queries' frames.
pub struct ClipHazards {
    kind: Vec<&'static str>,
    /// `dataset_uid` → (query frame, first and last response-track frame).
    queries: HashMap<String, (usize, usize, usize)>,
}

fn frame_list(v: &serde_json::Value, key: &str) -> anyhow::Result<Vec<usize>> {
    let a = v[key].as_array().with_context(|| format!("no `{key}` list"))?;
    if key == "breaks" {
        // [[start, end), …]
        let mut out = Vec::new();
        for r in a {
            let (s, e) = (r[0].as_u64(), r[1].as_u64());
            let (Some(s), Some(e)) = (s, e) else { anyhow::bail!("`breaks` holds {r}, expected [start, end]") };
            out.extend(s as usize..e as usize);
        }
        return Ok(out);
    }
    a.iter().map(|f| f.as_u64().map(|f| f as usize).with_context(|| format!("`{key}` holds {f}"))).collect()
}

impl ClipHazards {
    /// Reads `clip/clip.json` (as `synth` writes it).
    pub fn read(clip: &Path) -> anyhow::Result<Self> {
        let path = clip.join("clip.json");
        let v = super::read_json(&path)?;
        let n = v["frames"].as_u64().with_context(|| format!("{}: no `frames` count", path.display()))? as usize;
        let mut kind = vec!["none"; n];
        for (key, name) in KINDS.iter().rev() {
            for f in frame_list(&v, key).with_context(|| path.display().to_string())? {
                if let Some(k) = kind.get_mut(f) {
                    *k = name;
                }
            }
        }
        let mut queries = HashMap::new();
        for q in v["queries"].as_array().with_context(|| format!("{}: no `queries` list", path.display()))? {
            let uid = q["dataset_uid"].as_str().unwrap_or_default().to_string();
            let qf = q["query_frame"].as_u64();
            let (s, e) = (q["response_track"][0].as_u64(), q["response_track"][1].as_u64());
            let (Some(qf), Some(s), Some(e)) = (qf, s, e) else {
                anyhow::bail!("{}: query {uid} has no query_frame or response_track [first, last]", path.display());
            };
            queries.insert(uid, (qf as usize, s as usize, e as usize));
        }
        Ok(Self { kind, queries })
    }

    fn at(&self, f: usize) -> &'static str {
        self.kind.get(f).copied().unwrap_or("none")
    }

    /// The label of an unanswered query from its reasons: `query frame: <hazard>`, `track:
    /// <hazard most of its frames show>`, or `other: <reason>`.
    pub fn label(&self, dataset_uid: &str, reasons: &[&str]) -> String {
        let Some(&(qf, s, e)) = self.queries.get(dataset_uid) else {
            return "other: query not in clip.json".into();
        };
        if reasons.contains(&"no_posed_track_frame") {
            let mut count: BTreeMap<&str, usize> = BTreeMap::new();
            for f in s..=e {
                *count.entry(self.at(f)).or_default() += 1;
            }
            // The most frequent; a tie goes to the earlier kind in KINDS, then "none".
            let rank = |k: &str| KINDS.iter().position(|(_, n)| *n == k).unwrap_or(KINDS.len());
            let top = count.iter().max_by_key(|(k, n)| (**n, std::cmp::Reverse(rank(k)))).map_or("none", |(k, _)| k);
            return format!("track: {top}");
        }
        match reasons.iter().find(|r| r.starts_with("query_frame")) {
            Some(_) => format!("query frame: {}", self.at(qf)),
            None => format!("other: {}", reasons.first().copied().unwrap_or("?")),
        }
    }

    /// The hazard at every query's query frame (the suite's make-up, whatever a row answers).
    pub fn add_query_frames(&self, into: &mut BTreeMap<String, usize>) {
        for &(qf, _, _) in self.queries.values() {
            *into.entry(self.at(qf).to_string()).or_default() += 1;
        }
    }
}

/// Adds the label of every unanswered query of `predictions` (one clip's) to `into`.
pub fn add_unanswered(predictions: &AnnotationFile, hz: &ClipHazards, into: &mut BTreeMap<String, usize>) {
    for (_, q) in predictions.queries() {
        let reasons: Vec<&str> = q
            .get("localize_reasons")
            .and_then(serde_json::Value::as_array)
            .into_iter()
            .flatten()
            .filter_map(serde_json::Value::as_str)
            .collect();
        if reasons.is_empty() {
            continue;
        }
        let uid = q.get("dataset_uid").and_then(serde_json::Value::as_str).unwrap_or_default();
        *into.entry(hz.label(uid, &reasons)).or_default() += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clip() -> ClipHazards {
        let mut kind = vec!["none"; 20];
        kind[3..8].fill("fast turn");
        kind[10] = "bare";
        let queries = [("q1".to_string(), (5, 0, 2)), ("q2".to_string(), (12, 3, 7)), ("q3".to_string(), (10, 11, 12))];
        ClipHazards { kind, queries: queries.into_iter().collect() }
    }

    #[test]
    fn a_query_is_labelled_by_the_frames_it_lacks() {
        let hz = clip();
        assert_eq!(hz.label("q1", &["query_frame_unregistered"]), "query frame: fast turn");
        assert_eq!(hz.label("q2", &["no_posed_track_frame"]), "track: fast turn");
        assert_eq!(hz.label("q3", &["query_frame_outside_gaps"]), "query frame: bare");
        assert_eq!(hz.label("q3", &["no_posed_track_frame"]), "track: none");
        assert_eq!(hz.label("q1", &["no_depth"]), "other: no_depth");
        assert_eq!(hz.label("q9", &["no_depth"]), "other: query not in clip.json");
        let mut all = BTreeMap::new();
        hz.add_query_frames(&mut all);
        assert_eq!(
            all,
            BTreeMap::from([("fast turn".to_string(), 1), ("bare".to_string(), 1), ("none".to_string(), 1)])
        );
    }
}
