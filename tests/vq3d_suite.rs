//! `vq3d-colmap demo --suite hard` end to end on one short clip (100 frames) with the real
//! COLMAP 3.8 and pycolmap 4.2.1: every row of the suite's table is there and scores the same queries, and the
//! rows that only add to another one answer at least as many (gap filling and the depth anchor
//! add poses, a real pose always wins), and the gap study (cubic and linear motion) behind the default `--fill-gaps` fills at least the
//! gaps the rows fill; every unanswered query is labelled by the hazard at the frames it lacks.
//! The table's numbers at the suite's full size come from
//! `cargo bench --bench vq3d_suite`.

mod common;

use serde_json::Value;

#[test]
fn the_hard_suite_scores_every_configuration_on_the_same_queries() {
    if !common::require_colmap("the_hard_suite_scores_every_configuration_on_the_same_queries") {
        return;
    }
    if common::require_pycolmap("the_hard_suite_scores_every_configuration_on_the_same_queries").is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("suite");
    let stdout = common::run_ok([
        "demo",
        "--suite",
        "hard",
        "--clips",
        "1",
        "--frames",
        "100",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    let v: Value = serde_json::from_str(&stdout).expect("demo --suite --json prints JSON");
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 13, "{stdout}");
    let row = |prefix: &str| {
        rows.iter()
            .find(|r| r["name"].as_str().unwrap().starts_with(prefix))
            .unwrap_or_else(|| panic!("no row {prefix}"))
    };
    let queries = v["queries"].as_u64().unwrap();
    assert!(queries >= 10, "{queries} queries");
    for r in rows {
        assert_eq!(r["scores"]["total"].as_u64(), Some(queries), "{}", r["name"]);
    }
    let qwp = |r: &Value| r["scores"]["qwp"].as_f64().unwrap();
    let (method, gaps, engine, loops) = (
        row("the method"),
        row("method + gap filling"),
        row("method + default engine"),
        row("default engine + loop pairs"),
    );
    let (engine_gaps, loops_gaps, ours) =
        (row("default engine + gap filling"), row("default engine + loop pairs + gap filling"), row("ours"));
    eprintln!(
        "QwP: baseline {:.1}, method {:.1}, +gaps {:.1}, +engine {:.1}, engine + loops {:.1}, ours {:.1}",
        qwp(row("baseline")),
        qwp(method),
        qwp(gaps),
        qwp(engine),
        qwp(loops),
        qwp(ours)
    );
    for (without, with) in
        [(method, gaps), (engine, engine_gaps), (loops, loops_gaps), (method, row("method + depth anchor"))]
    {
        assert!(qwp(with) >= qwp(without), "an addition lost answers: {} -> {}", without["name"], with["name"]);
    }
    // The rows without gap filling interpolate nothing; the method's COLMAP reports its models.
    assert_eq!(method["interpolated_frames"], 0);
    assert!(method["registered_fraction"].as_f64().unwrap() > 0.0);
    assert!(method["sub_models"].as_u64().unwrap() >= 1);
    assert!(row("baseline")["registered_fraction"].is_null());
    // An interpolated frame is measured against the truth, by the gap it filled.
    let by_gap = gaps["interpolated_by_gap"].as_array().unwrap();
    let counted: u64 = by_gap.iter().map(|g| g["frames"].as_u64().unwrap()).sum();
    assert_eq!(counted, gaps["interpolated_frames"].as_u64().unwrap());
    let fill = v["options"]["fill_gaps"].as_u64().unwrap();
    assert!(by_gap.iter().all(|g| g["gap"].as_u64().unwrap() <= fill), "{by_gap:?}");
    // The gap study fills every gap of up to its maximum in the method's reconstruction (and
    // ours'): at least the frames the method's gap-filling row filled, at each gap length.
    let study = &v["gap_study"];
    let max_gap = study["max_gap"].as_u64().unwrap();
    assert!(max_gap > fill);
    let study_frames = |gap: u64| {
        study["by_gap"]
            .as_array()
            .unwrap()
            .iter()
            .find(|g| g["gap"] == gap)
            .map_or(0, |g| g["frames"].as_u64().unwrap())
    };
    for g in by_gap {
        let gap = g["gap"].as_u64().unwrap();
        assert!(study_frames(gap) >= g["frames"].as_u64().unwrap(), "gap {gap}: {study}");
    }
    assert!(study["largest_gap_within_limit"].as_u64().unwrap() <= max_gap);
    // The linear motion fills the same gaps (only the poses differ).
    let frames_by_gap = |k: &str| -> Vec<(u64, u64)> {
        study[k]
            .as_array()
            .unwrap()
            .iter()
            .map(|g| (g["gap"].as_u64().unwrap(), g["frames"].as_u64().unwrap()))
            .collect()
    };
    assert_eq!(frames_by_gap("by_gap"), frames_by_gap("linear_by_gap"));
    // Every unanswered query is labelled once by the hazard at the frames it lacks, and every
    // query frame by its own.
    let sum = |m: &Value| m.as_object().unwrap().values().map(|n| n.as_u64().unwrap()).sum::<u64>();
    assert_eq!(sum(&v["query_frame_hazards"]), queries, "{}", v["query_frame_hazards"]);
    for r in rows {
        let answered = (qwp(r) * queries as f64 / 100.0).round() as u64;
        assert_eq!(sum(&r["unanswered_by_hazard"]), queries - answered, "{}: {}", r["name"], r["unanswered_by_hazard"]);
    }
    // The table the demo wrote names every row.
    let table = std::fs::read_to_string(out.join("table.md")).unwrap();
    for r in rows {
        assert!(table.contains(r["name"].as_str().unwrap()), "{table}");
    }
}
