//! The document's parts: tables of numbers, radial signatures, charts, Table 2.

use super::*;

pub(crate) fn letter(i: usize) -> char {
    (b'a' + (i % 26) as u8) as char
}

pub(crate) fn cell_text(s: Option<Stats>) -> String {
    match s {
        None => "-".into(),
        Some(s) if s.n < 2 => num(s.mean),
        Some(s) => format!(
            "{} +- {} [{}, {}]",
            num(s.mean),
            num(s.sd),
            num(s.min),
            num(s.max)
        ),
    }
}

/// The main cracks of the done cases of a point, one [`radial::Seed`] per case.
pub(crate) fn radial_seeds(point: Option<&PointData>) -> Vec<radial::Seed<'_>> {
    point.map_or_else(Vec::new, |p| {
        p.cases
            .iter()
            .filter(|c| c.done())
            .map(|c| radial::Seed {
                length_mm: c.scene.as_ref().map_or(90.0, |s| s.sample.length_mm),
                cracks: &c.cracks,
            })
            .collect()
    })
}

pub(crate) fn figure_index(f: Figure) -> usize {
    Figure::ALL.iter().position(|g| *g == f).expect("a figure")
}

/// A value of a figure: shares in percent, the rest to two decimals.
pub(crate) fn figure_text(f: Figure, v: f64) -> String {
    if !v.is_finite() {
        "n/a".into()
    } else if f.is_share() {
        format!("{:.0} %", 100.0 * v)
    } else {
        format!("{v:.2}")
    }
}

pub(crate) fn estimate_text(f: Figure, e: radial::Estimate) -> String {
    match e.interval {
        Some((lo, hi)) => format!(
            "{} ({} to {})",
            figure_text(f, e.value),
            figure_text(f, lo),
            figure_text(f, hi)
        ),
        None => figure_text(f, e.value),
    }
}

/// The radial claim's rule: the figure reaches the target (the correlation with its interval
/// above 0); else the interval reaches it; else it fails. No interval is no data.
pub(crate) fn radial_level(f: Figure, e: radial::Estimate, target: f64) -> Level {
    let Some((lo, hi)) = e.interval else {
        return Level::NoData;
    };
    let above_zero = f != Figure::Correlation || lo > 0.0;
    if e.value >= target && above_zero {
        Level::Holds
    } else if hi >= target {
        Level::Means
    } else {
        Level::Fails
    }
}

/// A point's varied parameters as `name = value` (the last part of each dotted name), for
/// sweeps that vary several together.
pub(crate) fn variant_label(study: &StudyData, p: &PointData) -> String {
    let Some(case) = p.cases.first() else {
        return p.label.clone();
    };
    let parts: Vec<String> = study
        .varied
        .iter()
        .filter(|k| k.as_str() != "seed")
        .filter_map(|k| {
            let v = match case.row.get(k.as_str())? {
                Cell::Num(v) => num(*v),
                Cell::Str(s) => s.clone(),
                Cell::Bool(b) => b.to_string(),
                Cell::Null => return None,
            };
            Some(format!("{} = {v}", k.rsplit('.').next().unwrap_or(k)))
        })
        .collect();
    if parts.is_empty() {
        p.label.clone()
    } else {
        parts.join(", ")
    }
}

/// The radial signature of every point, under both readings of a crack's angle.
pub(crate) fn radial_tables(out: &mut String, study: &StudyData) {
    for reading in [Reading::Axis, Reading::Ends] {
        let _ = writeln!(
            out,
            "The radial signature, angles along the {} (cracks pooled over seeds; 95 % \
             percentile bootstrap over seeds):\n",
            reading.text()
        );
        let _ = writeln!(
            out,
            "| variant | seeds | main cracks | {} |",
            Figure::ALL.map(Figure::label).join(" | ")
        );
        let _ = writeln!(out, "|---|---|---|{}", "---|".repeat(Figure::ALL.len()));
        for p in &study.points {
            let seeds = radial_seeds(Some(p));
            let cracks: usize = seeds.iter().map(|s| s.cracks.len()).sum();
            let cells: Vec<String> = Figure::ALL
                .iter()
                .zip(radial::estimates(&seeds, reading))
                .map(|(f, e)| estimate_text(*f, e))
                .collect();
            let _ = writeln!(
                out,
                "| {} | {} | {cracks} | {} |",
                variant_label(study, p),
                seeds.len(),
                cells.join(" | ")
            );
        }
        let _ = writeln!(out);
    }
}

pub(crate) fn numbers_table(out: &mut String, def: &StudyDef, study: &StudyData) {
    let mut head = vec![
        if def.param_label.is_empty() {
            "point"
        } else {
            def.param_label
        }
        .to_string(),
        "done".into(),
    ];
    if def.key == "calibration" {
        head.extend([
            "sigma_t (kPa)".into(),
            "Eq. 13 (kPa)".into(),
            "E (MPa)".into(),
            "Eq. 14 (MPa)".into(),
        ]);
    } else {
        head.extend(def.columns.iter().map(|m| m.name().to_string()));
    }
    let _ = writeln!(out, "| {} |", head.join(" | "));
    let _ = writeln!(out, "|{}", "---|".repeat(head.len()));
    for p in &study.points {
        let mut row = vec![p.label.clone(), format!("{}/{}", p.done(), p.cases.len())];
        if def.key == "calibration" {
            let w = p
                .cases
                .iter()
                .find_map(|c| c.num("drying.w_initial_pct"))
                .unwrap_or(f64::NAN);
            row.push(cell_text(p.stats(Metric::Column("metrics.sigma_t_kpa"))));
            row.push(num(paper_sigma_t_kpa(w)));
            row.push(cell_text(p.stats(Metric::Column("metrics.e_mpa"))));
            row.push(num(paper_e_mpa(w)));
        } else {
            row.extend(def.columns.iter().map(|m| cell_text(p.stats(*m))));
        }
        let _ = writeln!(out, "| {} |", row.join(" | "));
    }
    let failed: Vec<String> = study
        .cases()
        .filter(|c| !c.done())
        .map(|c| {
            let err = match c.row.get("last_error") {
                Some(Cell::Str(e)) => format!(": {e}"),
                _ => String::new(),
            };
            format!("case {} (seed {}) is {}{err}", c.id, c.seed, c.status)
        })
        .collect();
    let _ = writeln!(out);
    if !failed.is_empty() {
        let _ = writeln!(
            out,
            "Not done, left out of the numbers: {}.\n",
            failed.join("; ")
        );
    }
}

pub(crate) fn calibration_chart(
    study: &StudyData,
    metric: Metric,
    eq: PaperEq,
    title: &str,
    ylabel: &str,
) -> anyhow::Result<Chart> {
    let mut chart = Chart::new(title, "water content w (%)", ylabel);
    let ws: Vec<f64> = study
        .cases()
        .filter_map(|c| c.num("drying.w_initial_pct"))
        .collect();
    let (lo, hi) = ws
        .iter()
        .fold((16.4f64, 26.2f64), |(a, b), w| (a.min(*w), b.max(*w)));
    let curve = (0..=60).map(|k| {
        let w = lo + (hi - lo) * k as f64 / 60.0;
        (w, eq.eval(w))
    });
    chart.series.push(
        Series::new(format!("paper, {eq} (laboratory)"), Style::Line)
            .color([0, 0, 0])
            .with_points(curve),
    );
    let seeds = study
        .cases()
        .filter_map(|c| Some((c.num("drying.w_initial_pct")?, c.metric(metric)?)));
    chart.series.push(
        Series::new("mudcrack, each seed", Style::Markers)
            .color([240, 150, 140])
            .marker(Marker::Cross)
            .with_points(seeds),
    );
    let means = study.points.iter().filter_map(|p| {
        let w = p.cases.iter().find_map(|c| c.num("drying.w_initial_pct"))?;
        let s = p.stats(metric)?;
        let sd = if s.sd.is_finite() { s.sd } else { 0.0 };
        Some((w, s.mean, s.mean - sd, s.mean + sd))
    });
    chart.series.push(
        Series::new("mudcrack, mean +- sd", Style::LineMarkers)
            .color([200, 0, 0])
            .with_error_points(means),
    );
    chart.legend = LegendAt::TopRight;
    Ok(chart)
}

/// Main cracks (mean +- sd over seeds) against a numeric varied parameter.
pub(crate) fn trend_chart(def: &StudyDef, study: &StudyData) -> Option<Chart> {
    let param = def.param?;
    let pts: Vec<(f64, Stats)> = study
        .points
        .iter()
        .filter_map(|p| Some((p.cases.iter().find_map(|c| c.num(param))?, p.stats(MAIN)?)))
        .collect();
    if pts.len() < 2 {
        return None;
    }
    let mut chart = Chart::new(
        format!("Main cracks against {}", def.param_label),
        def.param_label,
        "main cracks",
    );
    let seeds = study
        .cases()
        .filter_map(|c| Some((c.num(param)?, c.metric(MAIN)?)));
    chart.series.push(
        Series::new("each seed", Style::Markers)
            .color([150, 170, 230])
            .marker(Marker::Cross)
            .with_points(seeds),
    );
    chart.series.push(
        Series::new("mean +- sd", Style::LineMarkers)
            .color([0, 60, 200])
            .with_error_points(pts.iter().map(|(x, s)| {
                let sd = if s.sd.is_finite() { s.sd } else { 0.0 };
                (*x, s.mean, s.mean - sd, s.mean + sd)
            })),
    );
    let ymax = study
        .cases()
        .filter_map(|c| c.metric(MAIN))
        .fold(1.0, f64::max);
    chart.y.range = Some((-0.5, ymax + 1.0));
    chart.width_px = 700;
    chart.height_px = 420;
    Some(chart)
}

/// Table 2 of the paper beside the baseline's values.
pub(crate) fn table2(out: &mut String, study: &StudyData) {
    let Some(p) = study.points.first() else {
        return;
    };
    let scene = p
        .cases
        .iter()
        .find_map(|c| c.scene.clone())
        .unwrap_or_default();
    let d = &scene.drying;
    let mat = laws::Material::new(&scene);
    let r0 = (scene.sample.radius_min_mm + scene.sample.radius_max_mm) / 2.0;
    let st = |m: &'static str| cell_text(p.stats(Metric::Column(m)));
    let rows: Vec<[String; 5]> = vec![
        [
            "Particle density (kg/m3)".into(),
            "2008".into(),
            "2195".into(),
            num(mat.density(d.w_initial_pct)),
            format!(
                "{} (Eq. 11 at w {}: {})",
                st("metrics.final_density_kg_m3"),
                num(d.w_final_pct),
                num(mat.density(d.w_final_pct))
            ),
        ],
        [
            "Water content (%)".into(),
            "26.2".into(),
            "16.4".into(),
            num(d.w_initial_pct),
            st("metrics.w_final_pct"),
        ],
        [
            "Average particle radius (mm)".into(),
            "0.300".into(),
            "0.276".into(),
            format!("{r0:.3}"),
            format!(
                "{} (Eq. 8: {:.3})",
                st("metrics.final_mean_radius_mm"),
                r0 * mat.radius_factor(d.w_final_pct)
            ),
        ],
        [
            "Volume strain".into(),
            "0".into(),
            "0.156".into(),
            "0".into(),
            format!(
                "{} (Eq. 12: {:.3})",
                st("metrics.volumetric_strain"),
                laws::final_volumetric_strain(d)
            ),
        ],
        [
            "Shrinkage parameter".into(),
            "0.085".into(),
            "".into(),
            format!("{:.4}", scene.alpha()),
            "".into(),
        ],
        [
            "Effective modulus (MPa)".into(),
            "0.67".into(),
            "2.89".into(),
            format!("{:.2}", mat.ec(d.w_initial_pct) / 1e6),
            format!("{:.2}", mat.ec(d.w_final_pct) / 1e6),
        ],
        [
            "Bond strength (N)".into(),
            "5.84".into(),
            "19.71".into(),
            format!("{:.2}", mat.tn(d.w_initial_pct)),
            format!("{:.2}", mat.tn(d.w_final_pct)),
        ],
        [
            "Interface bond factor".into(),
            "1.0".into(),
            "".into(),
            num(scene.base.bond_factor),
            "".into(),
        ],
        [
            "Friction coefficient".into(),
            "0.25".into(),
            "".into(),
            format!(
                "{} soil, {} base",
                num(scene.soil.friction),
                num(scene.base.friction)
            ),
            "".into(),
        ],
        [
            "Particles".into(),
            "8246".into(),
            "".into(),
            format!("{} soil (+ base row)", st("metrics.soil_particles")),
            "".into(),
        ],
    ];
    let _ = writeln!(
        out,
        "Table 2 beside mudcrack's baseline (inputs from the scene and its laws; final values \
         measured on the finished cases, mean over seeds):\n"
    );
    let _ = writeln!(
        out,
        "| parameter | paper initial | paper final | mudcrack initial | mudcrack final |\n|---|---|---|---|---|"
    );
    for r in rows {
        let _ = writeln!(out, "| {} |", r.join(" | "));
    }
    let _ = writeln!(out);
}

/// The baseline's main cracks, seed by seed, beside Fig. 11's.
pub(crate) fn baseline_cracks(out: &mut String, study: &StudyData) {
    let Some(p) = study.points.first() else {
        return;
    };
    let _ = writeln!(
        out,
        "Main cracks of each seed (position of the lower end along the bar, angle from \
         vertical, initiation w). Paper (Figs. 8, 11): Crack 1 middle 0 deg at w 24.5 %, \
         Crack 2 left -61 deg at 24.1 %, Crack 3 right +57.5 deg.\n"
    );
    let _ = writeln!(
        out,
        "| seed | crack | x (mm) | angle (deg) | initiation w (%) | from base | height / thickness | mean width (mm) |\n|---|---|---|---|---|---|---|---|"
    );
    for c in p.cases.iter().filter(|c| c.done()) {
        if c.cracks.is_empty() {
            let _ = writeln!(out, "| {} | none | | | | | | |", c.seed);
        }
        for k in &c.cracks {
            let _ = writeln!(
                out,
                "| {} | {} | {:.1} | {:+.1} | {:.2} | {} | {:.2} | {} |",
                c.seed,
                k.id,
                k.bottom_x_m * 1e3,
                k.angle_deg,
                k.initiation_w_pct,
                if k.bottom_initiated { "yes" } else { "no" },
                k.height_fraction,
                k.mean_width_mm.map_or("-".into(), |w| format!("{w:.3}"))
            );
        }
    }
    let _ = writeln!(out);
}

/// A link from the Markdown file's directory to `file`: relative when `file` lies below it.
pub(crate) fn relative_link(md_dir: &Path, file: &Path) -> String {
    let abs = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let (d, f) = (abs(md_dir), abs(file));
    match f.strip_prefix(&d) {
        Ok(rel) => rel.display().to_string(),
        Err(_) => f.display().to_string(),
    }
}
