//! The outputs of a comparison besides its JSON: the per-frame CSV, the text summary and the
//! top-down trajectory plot.

use std::path::Path;

use nalgebra::Vector3;

use super::{CompareReport, FrameRow, SideSummary};

/// Writes every matched frame's errors as CSV.
pub fn write_per_frame_csv(report: &CompareReport, path: &Path) -> std::io::Result<()> {
    crate::io_util::write_atomic(path, |w| {
        let mut c = csv::Writer::from_writer(w);
        c.write_record([
            "name",
            "frame",
            "a_submodel",
            "b_submodel",
            "aligned",
            "inlier",
            "position_error",
            "rotation_error_deg",
            "a_x",
            "a_y",
            "a_z",
            "b_x",
            "b_y",
            "b_z",
        ])?;
        let opt = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x}"));
        for r in &report.rows {
            let b = r.b_center;
            c.write_record([
                r.name.clone(),
                r.frame.map_or(String::new(), |f| f.to_string()),
                r.a_submodel.clone(),
                r.b_submodel.clone(),
                r.aligned.to_string(),
                r.inlier.to_string(),
                opt(r.position_error),
                opt(r.rotation_error_deg),
                format!("{}", r.a_center[0]),
                format!("{}", r.a_center[1]),
                format!("{}", r.a_center[2]),
                opt(b.map(|b| b[0])),
                opt(b.map(|b| b[1])),
                opt(b.map(|b| b[2])),
            ])?;
        }
        c.flush()?;
        Ok(())
    })
}

/// A human-readable report.
pub fn summary_text(r: &CompareReport) -> String {
    use std::fmt::Write;
    let f = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.6}"));
    let mut s = String::new();
    let side = |s: &mut String, label: &str, x: &SideSummary| {
        let _ = write!(
            s,
            "{label}: {} ({:?}), {} posed in {} sub-model(s)",
            x.path.display(),
            x.kind,
            x.posed,
            x.submodels.len()
        );
        if let (Some(p), Some(e)) = (x.points3d, x.mean_reprojection_error_px) {
            let _ = write!(s, ", {p} points, mean reprojection error {e:.4} px");
        }
        let _ = writeln!(s);
    };
    side(&mut s, "A", &r.a);
    side(&mut s, "B", &r.b);
    let _ = writeln!(
        s,
        "matched by {}: {} in both, {} only in A, {} only in B",
        r.matched_by, r.posed_in_both, r.only_in_a, r.only_in_b
    );
    for g in &r.groups {
        let _ = write!(s, "A:{} × B:{}: {} pairs", g.a_submodel, g.b_submodel, g.pairs);
        match (&g.alignment, &g.reason) {
            (Some(al), _) => {
                let t = &al.a_from_b;
                let _ = writeln!(
                    s,
                    ", a_from_b scale {:.6}, rotation {:.4}°, translation [{:.4}, {:.4}, {:.4}], {} inliers; ATE RMSE {} max {}, rotation mean {}°, RPE(Δ{}) {}",
                    t.scale,
                    g.a_from_b.map_or(0.0, |x| x.rotation.angle().to_degrees()),
                    t.translation[0],
                    t.translation[1],
                    t.translation[2],
                    al.inliers,
                    f(g.ate.rmse),
                    f(g.ate.max),
                    f(g.rotation_error_deg.mean),
                    g.rpe.delta,
                    f(g.rpe.translation.rmse)
                );
            }
            (None, Some(why)) => {
                let _ = writeln!(s, ": not aligned ({why})");
            }
            _ => {
                let _ = writeln!(s);
            }
        }
    }
    let _ = writeln!(
        s,
        "ATE (align {:?}): RMSE {}  mean {}  median {}  max {}  over {} pairs",
        r.align,
        f(r.ate.rmse),
        f(r.ate.mean),
        f(r.ate.median),
        f(r.ate.max),
        r.ate.count
    );
    let _ = writeln!(
        s,
        "rotation error (deg): mean {}  median {}  max {}",
        f(r.rotation_error_deg.mean),
        f(r.rotation_error_deg.median),
        f(r.rotation_error_deg.max)
    );
    let _ = writeln!(
        s,
        "RPE over Δ{} frames ({} pairs): translation RMSE {}  rotation mean {}°",
        r.rpe.delta,
        r.rpe.pairs,
        f(r.rpe.translation.rmse),
        f(r.rpe.rotation_deg.mean)
    );
    s
}

/// The top-down plot of a report: both trajectories projected on the two principal directions
/// of A's camera centres (for a walk, the floor plane), B after alignment and coloured by error.
pub fn plot(report: &CompareReport, unit: &str) -> crate::report::svg::TrajectoryPlot {
    use crate::report::svg::{Track, TrajectoryPlot};
    let pts: Vec<Vector3<f64>> =
        report.a_tracks.iter().flat_map(|(_, t)| t.iter().map(|p| Vector3::new(p[0], p[1], p[2]))).collect();
    let mu = if pts.is_empty() { Vector3::zeros() } else { pts.iter().sum::<Vector3<f64>>() / pts.len() as f64 };
    let mut cov = nalgebra::Matrix3::zeros();
    for p in &pts {
        cov += (p - mu) * (p - mu).transpose();
    }
    let eig = cov.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let (e1, e2) = if pts.len() >= 3 {
        let e1: Vector3<f64> = eig.eigenvectors.column(order[0]).into_owned();
        let e3: Vector3<f64> = eig.eigenvectors.column(order[2]).into_owned();
        // Right-handed view, looking down the least-spread axis.
        (e1, e3.cross(&e1))
    } else {
        (Vector3::x(), Vector3::y())
    };
    let proj = |p: &[f64; 3]| {
        let d = Vector3::new(p[0], p[1], p[2]) - mu;
        [d.dot(&e1), d.dot(&e2)]
    };
    let a_tracks = report
        .a_tracks
        .iter()
        .map(|(name, t)| Track { label: name.clone(), points: t.iter().map(proj).collect(), errors: None })
        .collect();
    let mut b_tracks: Vec<Track> = Vec::new();
    let mut rows: Vec<&FrameRow> = report.rows.iter().filter(|r| r.b_center.is_some()).collect();
    rows.sort_by(|x, y| {
        (&x.b_submodel, &x.a_submodel, x.frame, &x.name).cmp(&(&y.b_submodel, &y.a_submodel, y.frame, &y.name))
    });
    for r in rows {
        let label = if report.a.submodels.len() > 1 {
            format!("{} (on A:{})", r.b_submodel, r.a_submodel)
        } else {
            r.b_submodel.clone()
        };
        if b_tracks.last().is_none_or(|t| t.label != label) {
            b_tracks.push(Track { label, points: Vec::new(), errors: Some(Vec::new()) });
        }
        let t = b_tracks.last_mut().unwrap();
        t.points.push(proj(&r.b_center.unwrap()));
        t.errors.as_mut().unwrap().push(r.position_error.unwrap_or(f64::NAN));
    }
    let fmt = |v: Option<f64>| v.map_or("-".into(), |x| format!("{x:.4}"));
    TrajectoryPlot {
        title: format!(
            "Top-down view, B aligned to A ({:?}): ATE RMSE {} {unit}, {} frames in both",
            report.align,
            fmt(report.ate.rmse),
            report.posed_in_both
        ),
        a_label: report.a.path.display().to_string(),
        b_label: report.b.path.display().to_string(),
        unit: unit.to_string(),
        a_tracks,
        b_tracks,
    }
}
