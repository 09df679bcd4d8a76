//! The Fig. 7-style plot of a calibration: tensile strength (top) and modulus (bottom)
//! against water content, with the targets, the tensile tests with the start laws ("before")
//! and with the calibrated laws ("after", the check on the cases' own packings), each point
//! the mean over the seeds with a bar from the lowest to the highest seed.

use mudcrack_charts::{Chart, LegendAt, Marker, Series, Style};
use mudcrack_engine::calibrate::{Calibration, Iteration, PointResult, Spread};

/// Both panels, stacked, as one PNG.
pub fn fig7_png(cal: &Calibration) -> anyhow::Result<Vec<u8>> {
    let sigma = panel(
        cal,
        "Tensile strength against water content (Fig. 7a)",
        "sigma_t (kPa)",
        |p| p.target.sigma_t_kpa,
        |p| &p.sigma_t_kpa,
    );
    let modulus = panel(
        cal,
        "Modulus against water content (Fig. 7b)",
        "E (MPa)",
        |p| p.target.e_mpa,
        |p| &p.e_mpa,
    );
    Ok(Chart::stacked_png(&[sigma, modulus])?)
}

fn panel(
    cal: &Calibration,
    title: &str,
    y_label: &str,
    target: impl Fn(&PointResult) -> f64,
    measured: impl Fn(&PointResult) -> &Spread,
) -> Chart {
    let mut chart = Chart::new(title, "w (%)", y_label);
    chart.height_px = 450;
    chart.legend = LegendAt::TopRight;
    let mut by_w: Vec<&PointResult> = cal.check.points.iter().collect();
    by_w.sort_by(|a, b| a.target.w_pct.total_cmp(&b.target.w_pct));
    chart.series.push(
        Series::new("target", Style::LineMarkers)
            .marker(Marker::Cross)
            .color([0, 0, 0])
            .dashed()
            .with_points(by_w.iter().map(|p| (p.target.w_pct, target(p)))),
    );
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
