//! The demo's report: `report.md` and a self-contained `report.html` with the Table-1-style
//! table, a timeline of which frames have a pose and from which source, and the top-down
//! trajectory plot that `compare` drew.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;

use super::DemoResults;
use crate::poses::PoseTable;

/// Colours for pose sources; sub-models cycle through the palette.
const PALETTE: [&str; 8] = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22"];
const REFERENCE: &str = "#d62728";
const NONE: &str = "#eeeeee";

pub fn write(out: &Path, results: &DemoResults, clip: &Path, registered: &Path, plot: &Path) -> anyhow::Result<()> {
    let baseline = PoseTable::read_any(&clip.join("baseline"), None).context("reading the baseline poses")?;
    let reg = PoseTable::read_any(&registered.join("poses.json"), None).context("reading the registered poses")?;
    let timeline = timeline_svg(results.frames, &baseline, &reg);
    std::fs::write(out.join("timeline.svg"), &timeline).context("writing timeline.svg")?;
    let table = super::table(results);

    let mut md = String::new();
    let _ = writeln!(md, "# vq3d-colmap demo\n");
    let _ = writeln!(
        md,
        "A synthetic {}-frame clip ({}×{}) with tracking breaks{} and {} queries. COLMAP made {} sub-model(s); \
         {} were registered into the world frame through the simulated baseline, which poses {} frames ({} pass \
         its filter). Scores use the {} evaluator convention.\n",
        results.frames,
        results.width,
        results.height,
        if results.revisits { " (the walk returns to a room it has seen)" } else { "" },
        results.queries,
        results.submodels,
        results.registered_submodels,
        baseline.num_posed(false),
        baseline.num_posed(true),
        results.convention,
    );
    let _ = writeln!(md, "{table}");
    if let Some(loops) = &results.loops {
        let _ = writeln!(
            md,
            "## Loop-closure pairs\n\nThe same features and sequential matches, mapped again with \
             `reconstruct --loop-pairs {}`:\n",
            loops.top_k
        );
        let _ = writeln!(md, "{}", super::loops_table(loops));
    }
    let _ = writeln!(md, "Frames with a pose, by source: ![timeline](timeline.svg)\n");
    let _ = writeln!(md, "Registered trajectory (world frame) against the truth: ![trajectory](trajectory.svg)\n");
    let _ = writeln!(md, "## Commands run\n\n```sh");
    for c in &results.commands {
        let _ = writeln!(md, "{c}");
    }
    let _ = writeln!(md, "```\n\nTotal time: {:.0} s.", results.seconds);
    crate::io_util::write_bytes_atomic(&out.join("report.md"), md.as_bytes()).context("writing report.md")?;

    let plot_svg = std::fs::read_to_string(plot).unwrap_or_else(|_| "<p>(no trajectory plot)</p>".into());
    let mut html = String::new();
    let _ = write!(
        html,
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>vq3d-colmap demo</title>\
         <style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}table{{border-collapse:collapse}}\
         td,th{{border:1px solid #ccc;padding:4px 8px;text-align:right}}td:first-child{{text-align:left}}</style>\
         </head><body><h1>vq3d-colmap demo</h1>"
    );
    let _ = write!(html, "<p>{}</p>", escape(md.lines().nth(2).unwrap_or("")));
    let _ = write!(html, "{}", table_html(results));
    if let Some(loops) = &results.loops {
        let _ = write!(
            html,
            "<h2>Loop-closure pairs</h2><p>The same features and sequential matches, mapped again with \
             <code>reconstruct --loop-pairs {}</code>: {} candidates, {} verified by COLMAP.</p>{}",
            loops.top_k,
            loops.candidates,
            loops.verified,
            html_table(&super::LOOPS_HEADER, &super::loops_cells(loops))
        );
    }
    let _ = write!(html, "<h2>Frames with a pose</h2>{timeline}");
    let _ = write!(html, "<h2>Registered trajectory against the truth (top-down)</h2>{plot_svg}");
    let _ = write!(html, "<h2>Commands run</h2><pre>");
    for c in &results.commands {
        let _ = writeln!(html, "{}", escape(c));
    }
    let _ = writeln!(html, "</pre></body></html>");
    crate::io_util::write_bytes_atomic(&out.join("report.html"), html.as_bytes()).context("writing report.html")?;
    Ok(())
}

pub(super) fn table_html(results: &DemoResults) -> String {
    html_table(&super::TABLE_HEADER, &super::table_cells(results))
}

fn html_table<const N: usize>(header: &[&str; N], rows: &[[String; N]]) -> String {
    let mut s = String::from("<table><tr>");
    for h in header {
        let _ = write!(s, "<th>{}</th>", escape(h));
    }
    s += "</tr>";
    for row in rows {
        s += "<tr>";
        for cell in row {
            let _ = write!(s, "<td>{}</td>", escape(cell));
        }
        s += "</tr>";
    }
    s + "</table>"
}

/// Two lanes over the frames: the baseline's poses (good / rejected by its filter) and the
/// poses after registration, coloured by source (reference, or the sub-model they came from).
pub fn timeline_svg(frames: usize, baseline: &PoseTable, reg: &PoseTable) -> String {
    let n = frames.max(1);
    let (left, width, lane) = (190.0, 860.0, 22.0);
    let w = width / n as f64;
    let mut s = String::new();
    let _ = write!(
        s,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"140\" font-family=\"sans-serif\" font-size=\"12\">",
        left + width + 20.0
    );
    let lanes = [("baseline (Matterport match)", 20.0), ("COLMAP + registration", 60.0)];
    for (label, y) in lanes {
        let _ = write!(s, "<text x=\"4\" y=\"{}\">{}</text>", y + 15.0, escape(label));
    }
    for i in 0..n {
        let x = left + i as f64 * w;
        let b = match baseline.get(i) {
            Some(p) if p.good => REFERENCE,
            Some(_) => "#f4a6a6",
            None => NONE,
        };
        let r = match reg.get(i) {
            Some(p) => source_colour(&p.source),
            None => NONE,
        };
        let _ = write!(s, "<rect x=\"{x:.2}\" y=\"20\" width=\"{:.2}\" height=\"{lane}\" fill=\"{b}\"/>", w.max(0.5));
        let _ = write!(s, "<rect x=\"{x:.2}\" y=\"60\" width=\"{:.2}\" height=\"{lane}\" fill=\"{r}\"/>", w.max(0.5));
    }
    // Legend and frame axis.
    let mut lx = left;
    let mut legend = vec![("reference".to_string(), REFERENCE), ("rejected by filter".into(), "#f4a6a6")];
    let mut subs: Vec<String> =
        reg.frames.iter().flatten().map(|p| p.source.clone()).filter(|s| s.starts_with("submodel")).collect();
    subs.sort();
    subs.dedup();
    for sname in subs {
        let c = source_colour(&sname);
        legend.push((sname, c));
    }
    legend.push(("no pose".into(), NONE));
    for (name, c) in legend {
        let _ = write!(s, "<rect x=\"{lx:.1}\" y=\"100\" width=\"12\" height=\"12\" fill=\"{c}\" stroke=\"#999\"/>");
        let _ = write!(s, "<text x=\"{:.1}\" y=\"110\">{}</text>", lx + 16.0, escape(&name));
        lx += 30.0 + 7.0 * name.len() as f64;
    }
    let _ = write!(s, "<text x=\"{left}\" y=\"130\">frame 0</text>");
    let _ = write!(s, "<text x=\"{}\" y=\"130\" text-anchor=\"end\">frame {}</text>", left + width, n - 1);
    s + "</svg>"
}

fn source_colour(source: &str) -> &'static str {
    match source.strip_prefix("submodel:").and_then(|k| k.parse::<usize>().ok()) {
        Some(k) => PALETTE[k % PALETTE.len()],
        None if source == "reference" => REFERENCE,
        None => "#7f7f7f",
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}
