//! The batch summary, rebuilt from the workspaces alone: `OUT/summary.json`, `summary.csv`,
//! `summary.md`, one row per clip.
//!
//! Sources, per workspace `OUT/<id>/`: `batch.json` (status, failed stage, error, log, time per
//! stage), reconstruct's `report.json` (frames, registered frames, sub-models, time per COLMAP
//! stage) with `sparse/*/images.bin` as a fallback, `register/poses.json` (frames with a world
//! pose) and `evaluate/metrics.json` (`evaluate --json`: QwP, Succ, Succ*, L2, angle). The clip
//! list comes from `OUT/batch-manifest.json` when present (so clips that never started are
//! rows too), plus every folder holding a `batch.json`.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::pipeline::reconstruct::ReconstructReport;

use super::{BATCH_MANIFEST, BatchManifestCopy, CLIP_RECORD, ClipRecord, Stage};

/// VQ3D metrics of a clip, as `evaluate --json` prints them (percentages for succ/qwp).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Vq3dMetrics {
    pub total: Option<f64>,
    pub with_estimate: Option<f64>,
    pub with_query_pose: Option<f64>,
    pub qwp: Option<f64>,
    pub succ: Option<f64>,
    pub succ_star: Option<f64>,
    pub l2: Option<f64>,
    pub angle: Option<f64>,
}

/// One clip of the summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SummaryRow {
    pub id: String,
    /// ok, failed, interrupted, running, or `not run` when the workspace has no record.
    pub status: String,
    pub failed_stage: Option<String>,
    pub error: Option<String>,
    pub log: Option<PathBuf>,
    pub stages: Vec<String>,
    pub reused: Vec<String>,
    pub frames: Option<u64>,
    pub registered: Option<u64>,
    pub registered_fraction: Option<f64>,
    pub sub_models: Option<u64>,
    /// Frames with a world pose after `register`.
    pub world_posed: Option<u64>,
    /// Seconds per batch stage (`reconstruct`, `register`, …) and per COLMAP stage inside
    /// reconstruct (`reconstruct.<stage>`, from its report).
    pub seconds: BTreeMap<String, f64>,
    pub total_seconds: Option<f64>,
    /// With `ground_truth`: reconstruct's camera-centre RMSE after a similarity per sub-model
    /// (in the ground truth's units, metres for synthetic clips and Ego4D) …
    #[serde(default)]
    pub gt_rmse_m: Option<f64>,
    /// … and that RMSE in percent of the ground-truth path length.
    #[serde(default)]
    pub gt_rmse_pct_of_path: Option<f64>,
    pub vq3d: Option<Vq3dMetrics>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub clips: Vec<SummaryRow>,
    pub ok: usize,
    pub failed: usize,
    pub other: usize,
}

/// Builds the summary of `out` from what is on disk.
pub fn summarize(out: &Path) -> std::io::Result<Summary> {
    let mut ids: Vec<String> = Vec::new();
    if let Ok(text) = std::fs::read_to_string(out.join(BATCH_MANIFEST)) {
        let copy: BatchManifestCopy = serde_json::from_str(&text).map_err(|e| {
            std::io::Error::other(format!("{}: not a batch manifest copy: {e}", out.join(BATCH_MANIFEST).display()))
        })?;
        ids.extend(copy.clips.into_iter().map(|c| c.id));
    }
    let mut extra = Vec::new();
    for entry in std::fs::read_dir(out)? {
        let entry = entry?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if entry.path().join(CLIP_RECORD).is_file() && !ids.contains(&name) {
            extra.push(name);
        }
    }
    extra.sort();
    ids.extend(extra);
    if ids.is_empty() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::NotFound,
            format!("{} holds no batch workspace (no {BATCH_MANIFEST}, no */{CLIP_RECORD})", out.display()),
        ));
    }
    let clips: Vec<SummaryRow> = ids.iter().map(|id| row(&out.join(id), id)).collect();
    let ok = clips.iter().filter(|r| r.status == "ok").count();
    let failed = clips.iter().filter(|r| r.status == "failed").count();
    Ok(Summary { other: clips.len() - ok - failed, ok, failed, clips })
}

/// Builds and writes `summary.json`, `summary.csv` and `summary.md` into `out`.
pub fn write_summary(out: &Path) -> std::io::Result<Summary> {
    let s = summarize(out)?;
    crate::io_util::write_json_atomic(&out.join("summary.json"), &s)?;
    crate::io_util::write_bytes_atomic(&out.join("summary.csv"), to_csv(&s)?.as_bytes())?;
    crate::io_util::write_bytes_atomic(&out.join("summary.md"), to_markdown(&s).as_bytes())?;
    Ok(s)
}

fn read_json(p: &Path) -> Option<Value> {
    serde_json::from_str(&std::fs::read_to_string(p).ok()?).ok()
}

fn row(ws: &Path, id: &str) -> SummaryRow {
    let rec = ClipRecord::load(ws);
    let mut r = SummaryRow {
        id: id.to_string(),
        status: rec.as_ref().map_or("not run", |r| r.status.name()).to_string(),
        failed_stage: rec.as_ref().and_then(|r| r.failed_stage).map(|s| s.name().to_string()),
        error: rec.as_ref().and_then(|r| r.error.clone()),
        log: rec.as_ref().and_then(|r| r.log.clone()),
        stages: rec.as_ref().map(|r| r.clip.stages.iter().map(|s| s.name().to_string()).collect()).unwrap_or_default(),
        reused: Vec::new(),
        frames: None,
        registered: None,
        registered_fraction: None,
        sub_models: None,
        world_posed: None,
        seconds: BTreeMap::new(),
        total_seconds: rec.as_ref().map(|r| r.seconds),
        gt_rmse_m: None,
        gt_rmse_pct_of_path: None,
        vq3d: None,
    };
    if let Some(rec) = &rec {
        for s in &rec.stages {
            r.seconds.insert(s.stage.name().to_string(), s.seconds);
            if s.reused {
                r.reused.push(s.stage.name().to_string());
            }
        }
    }
    let done = |st: Stage| rec.as_ref().is_some_and(|r| r.stages.iter().any(|s| s.stage == st && s.error.is_none()));
    if let Ok(report) = ReconstructReport::read(&ws.join(crate::pipeline::reconstruct::REPORT)) {
        reconstruct_stats(&report, &mut r);
    }
    if (r.sub_models.is_none() || r.registered.is_none())
        && let Some(models) = sparse_counts(&ws.join("sparse"))
    {
        r.sub_models.get_or_insert(models.len() as u64);
        r.registered.get_or_insert(models.iter().sum());
    }
    if r.frames.is_none() {
        r.frames = read_json(&ws.join("frames.json")).and_then(|v| count_frames(&v));
    }
    if r.registered_fraction.is_none()
        && let (Some(reg), Some(fr)) = (r.registered, r.frames)
        && fr > 0
    {
        r.registered_fraction = Some(reg as f64 / fr as f64);
    }
    if done(Stage::Register) {
        r.world_posed = posed_count(&ws.join("register").join("poses.json"));
    }
    if done(Stage::Evaluate)
        && let Some(v) = read_json(&ws.join("evaluate").join("metrics.json"))
    {
        let g = |k: &str| v.get(k).and_then(Value::as_f64);
        r.vq3d = Some(Vq3dMetrics {
            total: g("total"),
            with_estimate: g("with_estimate"),
            with_query_pose: g("with_query_pose"),
            qwp: g("qwp"),
            succ: g("succ"),
            succ_star: g("succ_star"),
            l2: g("l2"),
            angle: g("angle"),
        });
    }
    r
}

/// Frames, registered frames, sub-models and COLMAP stage timings from reconstruct's report.
fn reconstruct_stats(report: &ReconstructReport, r: &mut SummaryRow) {
    if report.num_frames > 0 {
        r.frames = Some(report.num_frames as u64);
    }
    if let Some(m) = &report.model {
        r.registered = Some(m.registered_total as u64);
        r.sub_models = Some(m.sub_models.len() as u64);
        if m.num_frames > 0 {
            r.frames = Some(m.num_frames as u64);
            r.registered_fraction = Some(m.fraction_posed);
        }
    }
    for s in &report.stages {
        r.seconds.insert(format!("reconstruct.{}", s.name), s.wall_s);
    }
    if let Some(g) = &report.ground_truth {
        r.gt_rmse_m = g.centre_rmse;
        r.gt_rmse_pct_of_path = g.centre_rmse_fraction_of_path.map(|f| 100.0 * f);
    }
}

/// Registered images per sub-model from the header of each `sparse/<k>/images.bin` (its first
/// 8 bytes are the image count), in numeric model order.
fn sparse_counts(sparse: &Path) -> Option<Vec<u64>> {
    let mut models: Vec<(u64, u64)> = Vec::new();
    for e in std::fs::read_dir(sparse).ok()?.flatten() {
        let Some(k) = e.file_name().to_str().and_then(|n| n.parse::<u64>().ok()) else { continue };
        let mut buf = [0u8; 8];
        let Ok(mut f) = std::fs::File::open(e.path().join("images.bin")) else { continue };
        if std::io::Read::read_exact(&mut f, &mut buf).is_ok() {
            models.push((k, u64::from_le_bytes(buf)));
        }
    }
    models.sort();
    Some(models.into_iter().map(|(_, n)| n).collect())
}

fn count_frames(v: &Value) -> Option<u64> {
    match v {
        Value::Array(a) => Some(a.len() as u64),
        Value::Object(o) => o.get("frames").and_then(Value::as_array).map(|a| a.len() as u64),
        _ => None,
    }
}

/// Frames with a pose in our poses JSON (a `frames` list or map; entries without a pose, or
/// with `"pose": null`, do not count).
/// Poses in `register`'s output, through the one pose reader (`None` when it cannot be read).
fn posed_count(path: &Path) -> Option<u64> {
    let source = crate::poses::PoseSource::read(path, &Default::default()).ok()?;
    Some(source.records.len() as u64)
}

fn seconds_columns(s: &Summary) -> Vec<String> {
    let mut cols: Vec<String> = Stage::ALL.iter().map(|s| s.name().to_string()).collect();
    let mut inner: Vec<String> =
        s.clips.iter().flat_map(|r| r.seconds.keys().cloned()).filter(|k| !cols.contains(k)).collect();
    inner.sort();
    inner.dedup();
    cols.extend(inner);
    cols
}

fn opt<T: ToString>(v: &Option<T>) -> String {
    v.as_ref().map(|x| x.to_string()).unwrap_or_default()
}

fn fmt_f(v: Option<f64>, digits: usize) -> String {
    v.map(|x| format!("{x:.digits$}")).unwrap_or_default()
}

/// CSV with a fixed set of columns plus one `seconds_<stage>` per stage seen.
pub fn to_csv(s: &Summary) -> std::io::Result<String> {
    let secs = seconds_columns(s);
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header: Vec<String> = [
        "id",
        "status",
        "failed_stage",
        "error",
        "log",
        "frames",
        "registered",
        "registered_fraction",
        "sub_models",
        "world_posed",
        "gt_rmse_m",
        "gt_rmse_pct_of_path",
        "total_seconds",
    ]
    .iter()
    .map(|x| x.to_string())
    .collect();
    header.extend(secs.iter().map(|c| format!("seconds_{c}")));
    header.extend(
        ["reused", "vq3d_total", "with_estimate", "with_query_pose", "qwp", "succ", "succ_star", "l2", "angle"]
            .iter()
            .map(|x| x.to_string()),
    );
    w.write_record(&header).map_err(std::io::Error::other)?;
    for r in &s.clips {
        let m = r.vq3d.clone().unwrap_or_default();
        let mut rec = vec![
            r.id.clone(),
            r.status.clone(),
            opt(&r.failed_stage),
            opt(&r.error),
            r.log.as_ref().map(|p| p.display().to_string()).unwrap_or_default(),
            opt(&r.frames),
            opt(&r.registered),
            opt(&r.registered_fraction),
            opt(&r.sub_models),
            opt(&r.world_posed),
            opt(&r.gt_rmse_m),
            opt(&r.gt_rmse_pct_of_path),
            opt(&r.total_seconds),
        ];
        rec.extend(secs.iter().map(|c| opt(&r.seconds.get(c))));
        rec.push(r.reused.join(";"));
        for v in [m.total, m.with_estimate, m.with_query_pose, m.qwp, m.succ, m.succ_star, m.l2, m.angle] {
            rec.push(opt(&v));
        }
        w.write_record(&rec).map_err(std::io::Error::other)?;
    }
    let bytes = w.into_inner().map_err(|e| std::io::Error::other(e.to_string()))?;
    String::from_utf8(bytes).map_err(std::io::Error::other)
}

fn md_cell(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

/// A Markdown table for humans (errors shortened to their first line).
pub fn to_markdown(s: &Summary) -> String {
    let secs = seconds_columns(s);
    let mut o = Vec::new();
    let _ = writeln!(
        o,
        "# Batch summary\n\n{} clips: {} ok, {} failed, {} other.\n",
        s.clips.len(),
        s.ok,
        s.failed,
        s.other
    );
    let mut head = vec![
        "clip",
        "status",
        "frames",
        "registered",
        "fraction",
        "sub-models",
        "world-posed",
        "GT RMSE (m)",
        "GT RMSE % path",
    ]
    .into_iter()
    .map(String::from)
    .collect::<Vec<_>>();
    head.extend(secs.iter().map(|c| format!("{c} (s)")));
    head.extend(["QwP %", "Succ %", "Succ* %", "L2 (m)", "angle (rad)", "error"].iter().map(|x| x.to_string()));
    let _ = writeln!(o, "| {} |", head.join(" | "));
    let _ = writeln!(o, "|{}", "---|".repeat(head.len()));
    for r in &s.clips {
        let m = r.vq3d.clone().unwrap_or_default();
        let mut cells = vec![
            md_cell(&r.id),
            r.status.clone(),
            opt(&r.frames),
            opt(&r.registered),
            fmt_f(r.registered_fraction, 3),
            opt(&r.sub_models),
            opt(&r.world_posed),
            fmt_f(r.gt_rmse_m, 4),
            fmt_f(r.gt_rmse_pct_of_path, 2),
        ];
        cells.extend(secs.iter().map(|c| fmt_f(r.seconds.get(c).copied(), 1)));
        cells.extend([fmt_f(m.qwp, 1), fmt_f(m.succ, 1), fmt_f(m.succ_star, 1), fmt_f(m.l2, 3), fmt_f(m.angle, 3)]);
        let err = match (&r.failed_stage, &r.error) {
            (Some(st), Some(e)) => format!("{st}: {}", e.lines().next().unwrap_or("")),
            (None, Some(e)) => e.lines().next().unwrap_or("").to_string(),
            _ => String::new(),
        };
        cells.push(md_cell(&err));
        let _ = writeln!(o, "| {} |", cells.join(" | "));
    }
    String::from_utf8(o).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sparse_header_counts_and_pose_counts() {
        let d = tempfile::tempdir().unwrap();
        for (k, n) in [(1u64, 7u64), (0, 30), (10, 2)] {
            let m = d.path().join(k.to_string());
            std::fs::create_dir_all(&m).unwrap();
            std::fs::write(m.join("images.bin"), n.to_le_bytes()).unwrap();
        }
        std::fs::create_dir_all(d.path().join("junk")).unwrap();
        assert_eq!(sparse_counts(d.path()), Some(vec![30, 7, 2]));
        let mut t = crate::poses::PoseTable::with_len(5);
        for f in [1, 3] {
            let p = crate::poses::FramePose {
                cam_from_world: crate::geometry::Rigid3::identity(),
                good: f == 1,
                source: "r".into(),
            };
            t.set(f, p);
        }
        let poses = d.path().join("poses.json");
        t.write_json(&poses).unwrap();
        assert_eq!(posed_count(&poses), Some(2));
        std::fs::write(&poses, r#"{"frames":[{"cam_from_world":[1]}]}"#).unwrap();
        assert_eq!(posed_count(&poses), None);
    }

    #[test]
    fn ground_truth_rmse_columns() {
        use crate::pipeline::reconstruct::ground_truth::GroundTruthStats;
        let d = tempfile::tempdir().unwrap();
        for (id, gt) in [("with_gt", true), ("without", false)] {
            let ws = d.path().join(id);
            std::fs::create_dir_all(&ws).unwrap();
            let report = ReconstructReport {
                num_frames: 60,
                ground_truth: gt.then(|| GroundTruthStats {
                    path: "gt/sparse/0".into(),
                    alignment: "sim3 per sub-model".into(),
                    matched: 58,
                    unmatched: 0,
                    centre_rmse: Some(0.0123),
                    centre_mean: Some(0.01),
                    centre_max: Some(0.03),
                    path_length: 4.1,
                    centre_rmse_fraction_of_path: Some(0.0123 / 4.1),
                    sub_models: vec![],
                }),
                ..Default::default()
            };
            crate::io_util::write_json_atomic(&ws.join(crate::pipeline::reconstruct::REPORT), &report).unwrap();
            std::fs::write(ws.join(CLIP_RECORD), "not a record").unwrap();
        }
        let s = summarize(d.path()).unwrap();
        assert_eq!(s.clips.iter().map(|r| r.id.as_str()).collect::<Vec<_>>(), ["with_gt", "without"]);
        let r = &s.clips[0];
        assert_eq!(r.frames, Some(60));
        assert_eq!(r.gt_rmse_m, Some(0.0123));
        assert!((r.gt_rmse_pct_of_path.unwrap() - 100.0 * 0.0123 / 4.1).abs() < 1e-12);
        assert_eq!((s.clips[1].gt_rmse_m, s.clips[1].gt_rmse_pct_of_path), (None, None));

        let json = serde_json::to_value(&s).unwrap();
        assert_eq!(json["clips"][0]["gt_rmse_m"], 0.0123);
        assert!(json["clips"][1]["gt_rmse_m"].is_null());

        let csv = to_csv(&s).unwrap();
        let mut rd = csv::Reader::from_reader(csv.as_bytes());
        let head = rd.headers().unwrap().clone();
        let col = |name: &str| head.iter().position(|h| h == name).unwrap_or_else(|| panic!("{name} in {head:?}"));
        let rows: Vec<csv::StringRecord> = rd.records().map(|r| r.unwrap()).collect();
        assert_eq!(&rows[0][col("gt_rmse_m")], "0.0123");
        assert!((rows[0][col("gt_rmse_pct_of_path")].parse::<f64>().unwrap() - 0.3).abs() < 1e-3);
        assert_eq!(&rows[1][col("gt_rmse_m")], "");

        let md = to_markdown(&s);
        let lines: Vec<&str> = md.lines().filter(|l| l.starts_with('|')).collect();
        let cells = |l: &str| l.split(" | ").map(|c| c.trim_matches(['|', ' ']).to_string()).collect::<Vec<_>>();
        let h = cells(lines[0]);
        let k = h.iter().position(|c| c == "GT RMSE (m)").unwrap();
        assert_eq!(h[k + 1], "GT RMSE % path");
        let row0 = cells(lines[2]);
        assert_eq!((row0[k].as_str(), row0[k + 1].as_str()), ("0.0123", "0.30"));
        assert_eq!(cells(lines[3])[k], "");
    }

    #[test]
    fn empty_folder_is_an_error_naming_it() {
        let d = tempfile::tempdir().unwrap();
        let e = summarize(d.path()).unwrap_err().to_string();
        assert!(e.contains(&d.path().display().to_string()) && e.contains("no batch workspace"), "{e}");
    }
}
