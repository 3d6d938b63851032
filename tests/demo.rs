//! `vq3d-colmap demo --quick` end to end with real COLMAP: more poses → more answered queries.
//! The numbers are re-scored here with `evaluate --json` on the predictions the demo wrote,
//! not read from its printed table.

mod common;

use serde_json::Value;

fn evaluate(pred: &str) -> Value {
    let out = common::run_ok(["evaluate", "--results", pred, "--convention", "egoloc", "--json"]);
    serde_json::from_str(&out).expect("evaluate --json prints JSON")
}

fn num(v: &Value, key: &str) -> f64 {
    let s = v.get("scores").unwrap_or(v);
    s[key].as_f64().unwrap_or_else(|| panic!("no number `{key}` in {s}"))
}

#[test]
fn demo_quick_more_poses_answer_more_queries() {
    if !common::require_colmap("demo_quick_more_poses_answer_more_queries") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let stdout = common::run_ok(["demo", "--quick", "--out", out.to_str().unwrap()]);
    assert!(stdout.contains("COLMAP + registration"), "{stdout}");

    let results: Value = serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    let rows = results["rows"].as_array().unwrap();
    let row = |name: &str| rows.iter().find(|r| r["name"] == name).unwrap_or_else(|| panic!("no row {name}"));
    let base = evaluate(row("Baseline poses only")["results"].as_str().unwrap());
    let colmap = evaluate(row("COLMAP + registration")["results"].as_str().unwrap());
    eprintln!("baseline: {base}\nCOLMAP + registration: {colmap}");
    let (qb, qc) = (num(&base, "qwp"), num(&colmap, "qwp"));
    assert!(qc > 0.0 && qc >= 2.0 * qb, "QwP: COLMAP + registration {qc} vs baseline {qb}");
    let sb = base.get("scores").unwrap_or(&base)["succ"].as_f64().unwrap_or(0.0);
    assert!(num(&colmap, "succ") > sb, "Succ: COLMAP + registration vs baseline {sb}");
    // Every Table-1 row is there, and the report shows the table and both pictures.
    for name in [
        "COLMAP + registration, reference without filtering",
        "COLMAP + registration, mean",
        "COLMAP + registration, median",
    ] {
        row(name);
    }
    // COLMAP 3.8 makes one to three sub-models of the three rooms on these machines (the last
    // landed build too: 2 here, 1 in a CI check, 3 in earlier runs): how many rooms start
    // a model varies run to run. What must hold is that COLMAP's registered sub-models pose
    // more frames than the baseline does.
    let registered = results["registered_submodels"].as_u64().unwrap();
    assert!(registered >= 1, "no sub-model was registered into the world frame: {results}");
    let colmap_frames = results["colmap_registered_frames"].as_u64().unwrap();
    let base_posed = row("Baseline poses only")["posed_frames"].as_u64().unwrap();
    assert!(colmap_frames > base_posed, "COLMAP posed {colmap_frames} frames, the baseline {base_posed}");
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("<table") && html.matches("<svg").count() >= 2, "report.html lacks the table or plots");
}
