//! Hand-written SVG plots (no plotting dependency): a top-down view of two trajectories after
//! alignment, B's frames coloured by their error, sub-models told apart by colour and dash
//! pattern, with a scale bar, a colour bar and a legend.

use std::fmt::Write;

/// One polyline of a trajectory (one sub-model), in plot coordinates (already projected).
#[derive(Clone, Debug)]
pub struct Track {
    pub label: String,
    pub points: Vec<[f64; 2]>,
    /// Per point error (B only); drives the marker colour.
    pub errors: Option<Vec<f64>>,
}

#[derive(Clone, Debug)]
pub struct TrajectoryPlot {
    pub title: String,
    pub a_label: String,
    pub b_label: String,
    /// Unit name for the scale bar and colour bar (`m`, or `units`).
    pub unit: String,
    pub a_tracks: Vec<Track>,
    pub b_tracks: Vec<Track>,
}

/// Escapes text for XML content and attribute values.
pub fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            c if (c as u32) < 0x20 && c != '\n' && c != '\t' => {}
            c => o.push(c),
        }
    }
    o
}

/// Colour for `t` in [0, 1]: dark blue → teal → green → yellow → red.
pub fn ramp(t: f64) -> String {
    let stops: [(f64, [f64; 3]); 5] = [
        (0.0, [49.0, 54.0, 149.0]),
        (0.25, [33.0, 145.0, 140.0]),
        (0.5, [94.0, 201.0, 98.0]),
        (0.75, [253.0, 231.0, 37.0]),
        (1.0, [215.0, 48.0, 39.0]),
    ];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 1.0 };
    let k = stops.iter().position(|s| s.0 >= t).unwrap_or(4).max(1);
    let (t0, c0) = stops[k - 1];
    let (t1, c1) = stops[k];
    let u = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
    let c: Vec<u8> = (0..3).map(|i| (c0[i] + (c1[i] - c0[i]) * u).round() as u8).collect();
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

const PALETTE: [&str; 8] = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22"];
const DASHES: [&str; 4] = ["none", "6 3", "2 3", "8 3 2 3"];

/// A "nice" length (1, 2 or 5 × 10ⁿ) close to `x`.
pub fn nice_length(x: f64) -> f64 {
    if (x.is_nan() || x <= 0.0) || !x.is_finite() {
        return 1.0;
    }
    let e = x.log10().floor();
    let base = 10f64.powf(e);
    let m = x / base;
    let n = if m < 1.5 {
        1.0
    } else if m < 3.5 {
        2.0
    } else if m < 7.5 {
        5.0
    } else {
        10.0
    };
    n * base
}

fn fmt_len(x: f64) -> String {
    if x >= 1.0 {
        format!("{}", (x * 1000.0).round() / 1000.0)
    } else {
        format!("{:.3}", x).trim_end_matches('0').to_string()
    }
}

/// The SVG document.
pub fn trajectory_svg(plot: &TrajectoryPlot) -> String {
    let (w, h) = (960.0, 720.0);
    let (left, top, plot_w, plot_h) = (40.0, 60.0, 640.0, 620.0);
    let all: Vec<[f64; 2]> = plot
        .a_tracks
        .iter()
        .chain(&plot.b_tracks)
        .flat_map(|t| t.points.iter().copied())
        .filter(|p| p[0].is_finite() && p[1].is_finite())
        .collect();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for p in &all {
        x0 = x0.min(p[0]);
        x1 = x1.max(p[0]);
        y0 = y0.min(p[1]);
        y1 = y1.max(p[1]);
    }
    if all.is_empty() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let span = (x1 - x0).max(y1 - y0).max(1e-9);
    let k = (plot_w / span).min(plot_h / span) * 0.95;
    let cx = left + plot_w / 2.0 - k * (x0 + x1) / 2.0;
    let cy = top + plot_h / 2.0 + k * (y0 + y1) / 2.0;
    let px = |p: &[f64; 2]| (cx + k * p[0], cy - k * p[1]);

    let errors: Vec<f64> =
        plot.b_tracks.iter().filter_map(|t| t.errors.as_ref()).flatten().copied().filter(|e| e.is_finite()).collect();
    let emax = {
        let mut v = errors.clone();
        v.sort_by(f64::total_cmp);
        // The 95th percentile keeps one wild frame from washing out the colours.
        v.get(((v.len() as f64 * 0.95) as usize).min(v.len().saturating_sub(1))).copied().unwrap_or(0.0).max(1e-12)
    };

    let mut s = String::new();
    let _ = writeln!(
        s,
        r##"<?xml version="1.0" encoding="UTF-8"?>
<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="13">
<rect x="0" y="0" width="{w}" height="{h}" fill="white"/>
<text x="{left}" y="30" font-size="17" font-weight="bold">{}</text>
<rect x="{left}" y="{top}" width="{plot_w}" height="{plot_h}" fill="none" stroke="#ccc"/>"##,
        escape(&plot.title)
    );
    // A: grey lines, one per sub-model with its own dash pattern.
    let _ = writeln!(s, r##"<g id="trajectory-a">"##);
    for (i, t) in plot.a_tracks.iter().enumerate() {
        if t.points.is_empty() {
            continue;
        }
        let pts: Vec<String> = t.points.iter().map(&px).map(|(x, y)| format!("{x:.2},{y:.2}")).collect();
        let _ = writeln!(
            s,
            r##"<polyline class="traj-a" data-submodel="{}" points="{}" fill="none" stroke="#444" stroke-width="2" stroke-opacity="0.6" stroke-dasharray="{}"/>"##,
            escape(&t.label),
            pts.join(" "),
            DASHES[i % DASHES.len()]
        );
    }
    let _ = writeln!(s, "</g>");
    // B: a thin line in the sub-model's colour, markers coloured by error.
    let _ = writeln!(s, r##"<g id="trajectory-b">"##);
    for (i, t) in plot.b_tracks.iter().enumerate() {
        if t.points.is_empty() {
            continue;
        }
        let colour = PALETTE[i % PALETTE.len()];
        let pts: Vec<String> = t.points.iter().map(&px).map(|(x, y)| format!("{x:.2},{y:.2}")).collect();
        let _ = writeln!(
            s,
            r##"<polyline class="traj-b" data-submodel="{}" points="{}" fill="none" stroke="{colour}" stroke-width="1.2"/>"##,
            escape(&t.label),
            pts.join(" ")
        );
        for (j, p) in t.points.iter().enumerate() {
            let (x, y) = px(p);
            let e = t.errors.as_ref().and_then(|e| e.get(j)).copied().unwrap_or(f64::NAN);
            let _ = writeln!(
                s,
                r##"<circle class="frame-b" cx="{x:.2}" cy="{y:.2}" r="3.2" fill="{}" stroke="{colour}" stroke-width="0.8"><title>{}: error {}</title></circle>"##,
                ramp(e / emax),
                escape(&t.label),
                if e.is_finite() { format!("{e:.4} {}", escape(&plot.unit)) } else { "n/a".into() }
            );
        }
    }
    let _ = writeln!(s, "</g>");
    // Scale bar: a nice length near a fifth of the plot width.
    let len = nice_length(plot_w / k / 5.0);
    let (sx, sy) = (left + 20.0, top + plot_h - 20.0);
    let _ = writeln!(
        s,
        r##"<g id="scale-bar"><line x1="{sx}" y1="{sy}" x2="{:.2}" y2="{sy}" stroke="black" stroke-width="3"/><line x1="{sx}" y1="{:.1}" x2="{sx}" y2="{:.1}" stroke="black"/><line x1="{:.2}" y1="{:.1}" x2="{:.2}" y2="{:.1}" stroke="black"/><text x="{sx}" y="{:.1}">{} {}</text></g>"##,
        sx + k * len,
        sy - 5.0,
        sy + 5.0,
        sx + k * len,
        sy - 5.0,
        sx + k * len,
        sy + 5.0,
        sy - 9.0,
        fmt_len(len),
        escape(&plot.unit)
    );
    legend(&mut s, plot, left + plot_w + 25.0, top + 10.0, emax);
    let _ = writeln!(s, "</svg>");
    s
}

/// The legend (one line per sub-model of each side) and the colour bar of the errors.
fn legend(s: &mut String, plot: &TrajectoryPlot, lx: f64, top: f64, emax: f64) {
    let mut ly = top;
    let _ = writeln!(s, r##"<g id="legend">"##);
    let _ = writeln!(s, r##"<text x="{lx}" y="{ly}" font-weight="bold">A: {}</text>"##, escape(&plot.a_label));
    ly += 20.0;
    for (i, t) in plot.a_tracks.iter().enumerate().take(8) {
        let _ = writeln!(
            s,
            r##"<line x1="{lx}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#444" stroke-width="2" stroke-dasharray="{}"/><text x="{:.1}" y="{ly}">sub-model {}</text>"##,
            ly - 4.0,
            lx + 30.0,
            ly - 4.0,
            DASHES[i % DASHES.len()],
            lx + 38.0,
            escape(&t.label)
        );
        ly += 18.0;
    }
    ly += 10.0;
    let _ =
        writeln!(s, r##"<text x="{lx}" y="{ly}" font-weight="bold">B (aligned): {}</text>"##, escape(&plot.b_label));
    ly += 20.0;
    for (i, t) in plot.b_tracks.iter().enumerate().take(8) {
        let _ = writeln!(
            s,
            r##"<line x1="{lx}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{}" stroke-width="2"/><text x="{:.1}" y="{ly}">sub-model {}</text>"##,
            ly - 4.0,
            lx + 30.0,
            ly - 4.0,
            PALETTE[i % PALETTE.len()],
            lx + 38.0,
            escape(&t.label)
        );
        ly += 18.0;
    }
    ly += 14.0;
    let _ =
        writeln!(s, r##"<text x="{lx}" y="{ly}" font-weight="bold">B frame error ({})</text>"##, escape(&plot.unit));
    ly += 10.0;
    let (bar_h, bar_w) = (200.0, 18.0);
    for i in 0..50 {
        let t = 1.0 - i as f64 / 49.0;
        let _ = writeln!(
            s,
            r##"<rect x="{lx}" y="{:.2}" width="{bar_w}" height="{:.2}" fill="{}"/>"##,
            ly + bar_h * i as f64 / 50.0,
            bar_h / 50.0 + 0.5,
            ramp(t)
        );
    }
    for (frac, label) in [(0.0, format!("≥ {emax:.3}")), (0.5, format!("{:.3}", emax / 2.0)), (1.0, "0".into())] {
        let _ = writeln!(
            s,
            r##"<text x="{:.1}" y="{:.1}">{}</text>"##,
            lx + bar_w + 6.0,
            ly + bar_h * frac + 4.0,
            escape(&label)
        );
    }
    let _ = writeln!(s, "</g>");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_lengths() {
        assert_eq!(nice_length(0.7), 0.5);
        assert_eq!(nice_length(1.2), 1.0);
        assert_eq!(nice_length(3.0), 2.0);
        assert_eq!(nice_length(40.0), 50.0);
        assert_eq!(ramp(0.0), "#313695");
        assert_eq!(ramp(1.0), "#d73027");
        assert_eq!(escape("a<b&\"c\""), "a&lt;b&amp;&quot;c&quot;");
    }
}
