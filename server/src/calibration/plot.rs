//! The Fig. 7-style plot of a calibration: tensile strength (top) and modulus (bottom)
//! against water content, with the targets, the tensile tests with the start laws ("before")
//! and with the calibrated laws ("after", the check on the cases' own packings), each point
//! the mean over the seeds with a bar from the lowest to the highest seed. Before a
//! calibration has results, the targets alone.

use mudcrack_charts::{Chart, LegendAt, Marker, Series, Style};
use mudcrack_engine::calibrate::{Calibration, Iteration, PointResult, Spread, TargetPoint};

/// Both panels of a finished calibration, stacked, as one PNG.
pub fn fig7_png(cal: &Calibration) -> anyhow::Result<Vec<u8>> {
    fig7_of(&cal.targets, Some(cal))
}

/// The targets alone (a calibration that has not ended).
pub fn targets_png(targets: &[TargetPoint]) -> anyhow::Result<Vec<u8>> {
    fig7_of(targets, None)
}

fn fig7_of(targets: &[TargetPoint], cal: Option<&Calibration>) -> anyhow::Result<Vec<u8>> {
    let sigma = panel(
        targets,
        cal,
        "Tensile strength against water content (Fig. 7a)",
        "sigma_t (kPa)",
        |t| t.sigma_t_kpa,
        |p| &p.sigma_t_kpa,
    );
    let modulus = panel(
        targets,
        cal,
        "Modulus against water content (Fig. 7b)",
        "E (MPa)",
        |t| t.e_mpa,
        |p| &p.e_mpa,
    );
    Ok(Chart::stacked_png(&[sigma, modulus])?)
}

fn panel(
    targets: &[TargetPoint],
    cal: Option<&Calibration>,
    title: &str,
    y_label: &str,
    target: impl Fn(&TargetPoint) -> f64,
    measured: impl Fn(&PointResult) -> &Spread,
) -> Chart {
    let mut chart = Chart::new(title, "w (%)", y_label);
    chart.height_px = 450;
    chart.legend = LegendAt::TopRight;
    let mut by_w: Vec<&TargetPoint> = targets.iter().collect();
    by_w.sort_by(|a, b| a.w_pct.total_cmp(&b.w_pct));
    chart.series.push(
        Series::new("target", Style::LineMarkers)
            .marker(Marker::Cross)
            .color([0, 0, 0])
            .dashed()
            .with_points(by_w.iter().map(|t| (t.w_pct, target(t)))),
    );
    let Some(cal) = cal else {
        return chart;
    };
    let spread = |it: &Iteration| {
        it.points
            .iter()
            .map(|p| {
                let s = measured(p);
                (p.target.w_pct, s.mean, s.min, s.max)
            })
            .collect::<Vec<_>>()
    };
    chart.series.push(
        Series::new("before (start laws)", Style::Markers)
            .marker(Marker::Square)
            .with_error_points(spread(cal.start())),
    );
    chart.series.push(
        Series::new("after (calibrated laws)", Style::Markers)
            .marker(Marker::Circle)
            .with_error_points(spread(&cal.check)),
    );
    chart
}
