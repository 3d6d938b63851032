//! The hard VQ3D suite's table in Markdown (`table.md`, printed by `demo --suite hard` and the
//! `vq3d_suite` bench): Table 1's columns and the pose columns per row, then the gap study,
//! the frames posed from verified pairs, and the unanswered queries by reason and by hazard.

use std::collections::BTreeMap;

use super::CONVENTION;
use super::suite::{GAP_ROTATION_LIMIT_DEG, SuiteResults};

fn pct(v: Option<f64>) -> String {
    v.map_or("–".into(), |x| format!("{x:.1}"))
}

/// The suite's table in Markdown: Table 1's columns, then the pose columns, then the gaps and
/// the reasons.
pub fn table(r: &SuiteResults) -> String {
    let o = &r.options;
    let mut s = format!(
        "{} clips (seeds {:?}) of {} frames at {}×{}, {} queries; {} convention.\n\n",
        o.seeds.len(),
        o.seeds,
        o.frames,
        o.width,
        o.height,
        r.queries,
        CONVENTION
    );
    s.push_str("| configuration | Succ | Succ* | L2 | angle | QwP | registered (clips) | sub-models | world-posed | interpolated | s per clip |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|\n");
    for row in &r.rows {
        let sc = &row.scores;
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {:.1}% | {} | {} |\n",
            row.name,
            pct(sc.succ),
            pct(sc.succ_star),
            sc.l2.map_or("–".into(), |x| format!("{x:.2}")),
            sc.angle_clamped.map_or("–".into(), |x| format!("{x:.2}")),
            pct(sc.qwp),
            match (row.registered_fraction, row.registered_range) {
                (Some(x), Some([lo, hi])) => format!("{:.1}% ({:.0}–{:.0})", 100.0 * x, 100.0 * lo, 100.0 * hi),
                _ => "–".into(),
            },
            row.sub_models,
            100.0 * row.world_posed_fraction,
            row.interpolated_frames,
            row.wall_per_clip_s.map_or("–".into(), |x| format!("{x:.0}")),
        ));
    }
    let g = &r.gap_study;
    let names: Vec<&str> = g.reconstructions.iter().map(|x| x.dir()).collect();
    s.push_str(&format!(
        "\nInterpolated frames against the truth by gap length, every gap of up to {} frames filled \
         (`register --fill-gaps {}` on the reconstructions {}, pooled; the default cubic motion, and \
         `--gap-motion linear` in the last column):\n\n",
        g.max_gap,
        g.max_gap,
        names.join(" and ")
    ));
    s.push_str("| gap | frames | rotation error: median (mean) | median centre error | linear motion: rotation median (mean), centre |\n");
    s.push_str("|---|---|---|---|---|\n");
    for x in &g.by_gap {
        let l = g.linear_by_gap.iter().find(|l| l.gap == x.gap);
        let lin = l.map_or("–".into(), |l| {
            format!("{:.2}° ({:.2}°), {:.3} m", l.rotation_median_deg, l.rotation_mean_deg, l.center_median_m)
        });
        s.push_str(&format!(
            "| {} | {} | {:.2}° ({:.2}°) | {:.3} m | {lin} |\n",
            x.gap, x.frames, x.rotation_median_deg, x.rotation_mean_deg, x.center_median_m
        ));
    }
    s.push_str(&format!(
        "\nLargest gap length with every median rotation error up to it within {GAP_ROTATION_LIMIT_DEG}°: {} \
         (the rows fill gaps of up to {} frames).\n",
        g.largest_gap_within_limit, o.fill_gaps
    ));
    s.push_str(&format!(
        "\nFrames of gaps longer than {} posed from verified pairs (`register --database`), against the truth:\n\n",
        o.fill_gaps
    ));
    for row in r.rows.iter().filter(|row| row.from_pairs.is_some()) {
        let x = row.from_pairs.as_ref().unwrap();
        s.push_str(&format!(
            "- {}: {} frames, median rotation error {:.2}°, median centre error {:.3} m\n",
            row.name, x.frames, x.rotation_median_deg, x.center_median_m
        ));
    }
    s.push_str("\nUnanswered queries, by reason:\n\n");
    for row in &r.rows {
        let reasons: Vec<String> = row.unanswered.iter().map(|(k, n)| format!("{k} {n}")).collect();
        s.push_str(&format!(
            "- {}: {}\n",
            row.name,
            if reasons.is_empty() { "none".into() } else { reasons.join(", ") }
        ));
    }
    let list = |m: &BTreeMap<String, usize>| {
        let v: Vec<String> = m.iter().map(|(k, n)| format!("{k} {n}")).collect();
        if v.is_empty() { "none".into() } else { v.join(", ") }
    };
    s.push_str(&format!(
        "\nUnanswered queries, by the hazard at the frames they lack a pose for (the generator's truth; \
         the query frames of all {} queries: {}):\n\n",
        r.queries,
        list(&r.query_frame_hazards)
    ));
    for row in &r.rows {
        s.push_str(&format!("- {}: {}\n", row.name, list(&row.unanswered_by_hazard)));
    }
    s
}
