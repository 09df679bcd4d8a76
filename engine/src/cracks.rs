//! Micro-cracks -> cracks -> metrics.
//!
//! A run logs every broken bond as a [`MicroCrack`]. This module groups the soil-soil ones into
//! cracks, picks the main cracks and measures them (initiation, angle, height, length,
//! opening), and sums a case up in [`CaseMetrics`], flat enough for the service to store one
//! row per case (the cracks go to their own table).
//!
//! Choices, all in mean particle diameters `D = 2 * PackingInfo::mean_radius_m` (the mean soil
//! diameter as prepared, at the initial water content, so the rules do not drift as the
//! particles shrink by up to ~8 %):
//!
//! - Only soil-soil breaks make cracks. Soil-base breaks are debonding along the interface
//!   and soil-wall breaks are detachment from a side wall (Fig. 10); both are counted on their
//!   own, never clustered.
//! - Two micro-cracks are connected when they share a particle or their points lie within
//!   `CrackRules::link_diameters` D (DESIGN.md: in a packing of about 4 bonds per particle a
//!   crack crosses unbonded gaps wider than one diameter). A cell grid of that size finds the
//!   close pairs, so clustering is O(n) for the 10^4 breaks of a run.
//! - Clusters are cut at the basal band: the layer within `CrackRules::base_band_diameters` D
//!   above the base top (y = 0); a micro-crack is in the band when its point is. Under a
//!   strong interface (d >= 1) the bottom soil layer breaks all along the bar, and through
//!   those breaks every crack standing on the base would connect to its neighbours: the
//!   connected components would be a few long, nearly horizontal clusters instead of the
//!   vertical cracks. So the clusters are built in three steps:
//!   1. the micro-cracks above the band cluster into connected components;
//!   2. each band micro-crack joins the above-band cluster it is connected to (the one whose
//!      connected micro-crack is nearest when there are several; ties: the cluster whose
//!      first micro-crack comes first in the log). Band micro-cracks are not connected
//!      through each other in this step, so a row of them cannot join two clusters. A
//!      crack's foot in the band, where a bottom-initiated crack starts, stays with it as
//!      far as it connects to the crack's part above the band directly; band micro-cracks
//!      reached only through other band micro-cracks are left to step 3;
//!   3. the band micro-cracks left over cluster among themselves: basal damage.
//! - Geometry is measured in the snapshot analysed: a micro-crack's point is the point between
//!   its two particles there (as the engine logs it: on the line of centres, mid-gap), so a
//!   crack's outline matches the picture of that snapshot and its widths. If either particle is
//!   missing from the snapshot, the logged point (at break time) is used. Micro-cracks logged
//!   after the snapshot's time are ignored: analysing an earlier snapshot gives the cracks as
//!   they were then.
//! - A cluster is a main crack when its extent along its principal axis is at least
//!   `CrackRules::main_min_length_diameters` D, it rises at least
//!   `CrackRules::main_min_rise_diameters` D (highest minus lowest point), and it reaches
//!   above the basal band. The rise rule keeps a run of short breaks along the bottom soil
//!   layers (each bottom particle pulled off its neighbours: basal damage beside the
//!   debonding, reading close to +-90 deg) from counting as a crack; the band rule says the
//!   same of the band's own clusters whatever the thresholds (with the defaults, rise 3 D >
//!   band 2 D, the rise rule alone already does). Such clusters are counted with the minor
//!   clusters.
//! - The principal axis is the total-least-squares line through the points (the major
//!   eigenvector of their covariance). Its angle is measured from +y, positive when the crack
//!   leans to the right going up (the paper's Fig. 11: edge cracks -61 and 57.5 deg, the middle
//!   one 0), in (-90, 90]; a horizontal cluster reads 90.
//! - Initiation is the cluster's first micro-crack (earliest time, then log order), at its
//!   logged point; the crack is bottom-initiated when that point lies within
//!   `CrackRules::base_band_diameters` D above the base top (y = 0).
//! - Main cracks get ids 1, 2, ... in order of initiation (the paper's "Crack 1" is the
//!   first).
//! - Soil particles are the snapshot's particles that are not `fixed` (base particles are;
//!   in a tensile test so are the grips).
//! - A soil particle has left the sample when its centre lies more than
//!   [`LEFT_MARGIN_DIAMETERS`] D outside the sample's box (x from 0 to the sample's length, y
//!   from the base's lowest point to the sample's height): a bond's elastic release can throw
//!   a corner particle off the end of the base, and nothing below the base stops its fall
//!   (case 213 of the radial ablation was 2.8 m down at the end). Such a particle counts as
//!   missing from the snapshot: its micro-cracks keep their logged points, and the widths of
//!   its broken bonds are not measured. Inside the sample a particle never comes near the
//!   margin: the soil shrinks inward, and the corners curl up by about 1 mm.
//!
use std::collections::HashMap;

use serde::{Deserialize, Serialize};

use crate::Outcome;
use crate::laws::Material;
use crate::outcome::{
    BreakMode, LinkKind, LinkState, MicroCrack, PackingInfo, ParticleId, Snapshot,
};
use crate::scene::{CrackRules, Scene};

/// How many particles at each bottom corner give the edge curling.
pub const CURL_PARTICLES: usize = 3;

/// How far (mean diameters D) outside the sample's box a soil particle's centre must lie for
/// the particle to count as having left the sample (module documentation).
pub const LEFT_MARGIN_DIAMETERS: f64 = 2.0;

/// One main crack.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Crack {
    /// 1, 2, ... in order of initiation.
    pub id: u32,
    /// Time and mean water content of the sample at the crack's first micro-crack.
    pub initiation_time_s: f64,
    pub initiation_w_pct: f64,
    /// Where the first micro-crack broke (logged point, at break time), m.
    pub initiation_x_m: f64,
    pub initiation_y_m: f64,
    /// The first micro-crack lies within `base_band_diameters` D of the base.
    pub bottom_initiated: bool,
    /// Angle of the principal axis from vertical, degrees in (-90, 90]; positive when the
    /// crack leans to the right going up.
    pub angle_deg: f64,
    /// Angle from vertical (same sign) of the line that joins the crack's lowest and highest
    /// micro-cracks: the paper's reading of Fig. 11, which joins "the top and bottom
    /// particles" of each crack. It weighs the two ends only, where `angle_deg` weighs every
    /// micro-crack. Summaries written before engine 0.3.0 lack it and read NaN until
    /// `mudcrack reanalyse` recomputes their cracks.
    #[serde(default = "not_recorded")]
    pub ends_angle_deg: f64,
    /// Highest point of the crack over the sample's thickness (the nominal height scaled by
    /// the shrinkage of the mean radius), clipped to at most 1.
    pub height_fraction: f64,
    /// Extent of the points along the principal axis, mm.
    pub length_mm: f64,
    /// Surface gap across the crack's broken bonds in the snapshot (clipped at 0: a closed
    /// bond counts as zero opening), mean and max, mm. `None` when none of its bonds is in
    /// the snapshot's link list.
    pub mean_width_mm: Option<f64>,
    pub max_width_mm: Option<f64>,
    /// Micro-cracks in the crack, and how they broke.
    pub microcracks: u32,
    pub tension_breaks: u32,
    pub shear_breaks: u32,
    /// Ends of the principal-axis segment covering the points (lower end first), m: what a
    /// picture draws as the crack's outline.
    pub bottom_x_m: f64,
    pub bottom_y_m: f64,
    pub top_x_m: f64,
    pub top_y_m: f64,
}

/// The cracks found in one snapshot, with the per-micro-crack assignment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CrackSet {
    /// The main cracks, by id.
    pub cracks: Vec<Crack>,
    /// For each entry of the micro-crack log: the id of the main crack it belongs to
    /// (`None`: debonding, a minor cluster, or logged after the snapshot).
    pub crack_of: Vec<Option<u32>>,
    /// Clusters of soil-soil micro-cracks too short to be main cracks.
    pub minor_clusters: u32,
    /// Soil-soil micro-cracks considered, by mode.
    pub tension: u32,
    pub shear: u32,
    /// Soil-base breaks (debonding from the base).
    pub base_debonding: u32,
    /// Soil-wall breaks (detachment from a side wall).
    pub wall_debonding: u32,
    /// Index in the log of the first soil-soil micro-crack.
    pub first_crack: Option<usize>,
    /// Index in the log of the first soil-base break.
    pub first_debonding: Option<usize>,
}

/// One case summed up. Lengths a person reads are in mm, positions in m (the frame of the
/// micro-crack log); `None` where the quantity is undefined (no crack, no series, ...).
// `Default` gives every field's name to whoever lists the metrics (the service's target
// sweeps check a metric's name against it).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CaseMetrics {
    pub main_cracks: u32,
    pub bottom_initiated_cracks: u32,
    pub minor_clusters: u32,
    /// Mean over main cracks of each crack's mean width, and the largest width of any, mm.
    pub mean_width_mm: Option<f64>,
    pub max_width_mm: Option<f64>,
    /// The first soil-soil micro-crack (debonding does not count).
    pub first_microcrack_time_s: Option<f64>,
    pub first_microcrack_w_pct: Option<f64>,
    pub first_microcrack_x_m: Option<f64>,
    pub first_microcrack_y_m: Option<f64>,
    /// Mean water content at the first soil-base break.
    pub first_debonding_w_pct: Option<f64>,
    /// Mean water content at the initiation of the first and the second main crack, in
    /// order of initiation (the paper's Fig. 8: 24.5 % and 24.1 %). Summaries written
    /// before these two existed lack them and read null until `mudcrack reanalyse`
    /// recomputes them.
    #[serde(default)]
    pub first_main_crack_w_pct: Option<f64>,
    #[serde(default)]
    pub second_main_crack_w_pct: Option<f64>,
    /// Soil-soil micro-cracks, all and by mode (debonding is not counted here). Summaries
    /// written before these names read under the old ones.
    #[serde(alias = "microcracks")]
    pub microcracks_soil_soil: u32,
    #[serde(alias = "tension_microcracks")]
    pub microcracks_soil_soil_tension: u32,
    #[serde(alias = "shear_microcracks")]
    pub microcracks_soil_soil_shear: u32,
    /// Soil-base plus soil-wall breaks, and the soil-wall part alone.
    pub debonding: u32,
    pub wall_debonding: u32,
    /// Horizontal strain of the bottom and top layers at the end (last time-series row).
    pub bottom_strain: Option<f64>,
    pub top_strain: Option<f64>,
    /// Uplift of the bottom corners between the first and the final snapshot, mm: the mean
    /// over both sides, and each side (the [`CURL_PARTICLES`] leftmost / rightmost particles
    /// of the bottom layer of the first snapshot, followed by id).
    pub edge_curling_mm: Option<f64>,
    pub left_curling_mm: Option<f64>,
    pub right_curling_mm: Option<f64>,
    /// Mean soil particle radius at the end, mm.
    pub final_mean_radius_mm: Option<f64>,
    /// 1 - final soil particle area / initial soil particle area (the area of the disks, not
    /// of the sample's outline: equals Eq. 9 under uniform drying).
    pub volumetric_strain: Option<f64>,
    /// Saturated density at the final mean water content (Eq. 11), kg/m^3.
    pub final_density_kg_m3: f64,
    pub w_final_pct: f64,
    /// The packing.
    pub bonds_per_particle: f64,
    pub area_fraction: f64,
    /// The run's cost.
    pub particles: u32,
    pub steps: u64,
    pub dt_min_s: f64,
    pub dt_max_s: f64,
    pub wall_seconds: f64,
    /// The main cracks (stored as their own table by the service).
    pub cracks: Vec<Crack>,
}

/// Analyses a finished case: cracks in the final snapshot, and the case's metrics.
pub fn analyse(scene: &Scene, outcome: &Outcome) -> CaseMetrics {
    let empty = Snapshot {
        w_pct: outcome.w_final_pct,
        time_s: f64::INFINITY,
        step: 0,
        particles: Vec::new(),
        links: Vec::new(),
    };
    let last = outcome.snapshots.last().unwrap_or(&empty);
    let set = find_cracks(&outcome.microcracks, last, &outcome.packing, &scene.cracks);
    let log = &outcome.microcracks;
    let first = set.first_crack.map(|k| &log[k]);
    let widths: Vec<f64> = set.cracks.iter().filter_map(|c| c.mean_width_mm).collect();
    let max_width = set
        .cracks
        .iter()
        .filter_map(|c| c.max_width_mm)
        .reduce(f64::max);
    let series_end = outcome.series.last();
    let curl = outcome
        .snapshots
        .first()
        .and_then(|first| edge_curling(first, last));
    let soil = || last.particles.iter().filter(|p| !p.fixed);
    let n_soil = soil().count();
    let final_mean_radius = if n_soil > 0 {
        Some(soil().map(|p| p.radius_m).sum::<f64>() / n_soil as f64)
    } else {
        series_end.map(|s| s.mean_radius_m)
    };
    let p = &outcome.packing;
    let area0 = p.area_fraction * p.length_m * p.height_m;
    let area1: f64 = soil()
        .map(|p| std::f64::consts::PI * p.radius_m * p.radius_m)
        .sum();
    CaseMetrics {
        main_cracks: set.cracks.len() as u32,
        bottom_initiated_cracks: set.cracks.iter().filter(|c| c.bottom_initiated).count() as u32,
        minor_clusters: set.minor_clusters,
        mean_width_mm: mean(&widths),
        max_width_mm: max_width,
        first_microcrack_time_s: first.map(|m| m.time_s),
        first_microcrack_w_pct: first.map(|m| m.w_pct),
        first_microcrack_x_m: first.map(|m| m.x_m),
        first_microcrack_y_m: first.map(|m| m.y_m),
        first_debonding_w_pct: set.first_debonding.map(|k| log[k].w_pct),
        first_main_crack_w_pct: set.cracks.first().map(|c| c.initiation_w_pct),
        second_main_crack_w_pct: set.cracks.get(1).map(|c| c.initiation_w_pct),
        microcracks_soil_soil: set.tension + set.shear,
        microcracks_soil_soil_tension: set.tension,
        microcracks_soil_soil_shear: set.shear,
        debonding: set.base_debonding + set.wall_debonding,
        wall_debonding: set.wall_debonding,
        bottom_strain: series_end.map(|s| s.bottom_strain),
        top_strain: series_end.map(|s| s.top_strain),
        edge_curling_mm: curl.map(|c| 0.5 * (c.0 + c.1)),
        left_curling_mm: curl.map(|c| c.0),
        right_curling_mm: curl.map(|c| c.1),
        final_mean_radius_mm: final_mean_radius.map(|r| r * 1e3),
        volumetric_strain: (n_soil > 0 && area0 > 0.0).then(|| 1.0 - area1 / area0),
        final_density_kg_m3: Material::new(scene).density(outcome.w_final_pct),
        w_final_pct: outcome.w_final_pct,
        bonds_per_particle: p.bonds_per_particle,
        area_fraction: p.area_fraction,
        particles: outcome.cost.particles,
        steps: outcome.cost.steps,
        dt_min_s: outcome.cost.dt_min_s,
        dt_max_s: outcome.cost.dt_max_s,
        wall_seconds: outcome.cost.wall_seconds,
        cracks: set.cracks,
    }
}

/// Groups the micro-cracks logged up to `snapshot.time_s` into cracks and measures the main
/// ones in that snapshot (see the module documentation for every rule).
pub fn find_cracks(
    log: &[MicroCrack],
    snapshot: &Snapshot,
    packing: &PackingInfo,
    rules: &CrackRules,
) -> CrackSet {
    let d = 2.0 * packing.mean_radius_m;
    let mut set = CrackSet {
        cracks: Vec::new(),
        crack_of: vec![None; log.len()],
        minor_clusters: 0,
        tension: 0,
        shear: 0,
        base_debonding: 0,
        wall_debonding: 0,
        first_crack: None,
        first_debonding: None,
    };
    // The soil-soil micro-cracks of the snapshot's time, as indices into the log.
    let mut items: Vec<usize> = Vec::new();
    for (k, m) in log.iter().enumerate() {
        if m.time_s > snapshot.time_s {
            continue;
        }
        match m.kind {
            LinkKind::SoilSoil => {
                items.push(k);
                match m.mode {
                    BreakMode::Tension => set.tension += 1,
                    BreakMode::Shear => set.shear += 1,
                }
            }
            LinkKind::SoilBase => set.base_debonding += 1,
            LinkKind::SoilWall => set.wall_debonding += 1,
        }
    }
    let earlier = |a: usize, b: usize| (log[a].time_s, a) < (log[b].time_s, b);
    set.first_crack = items
        .iter()
        .copied()
        .reduce(|a, b| if earlier(b, a) { b } else { a });
    set.first_debonding = (0..log.len())
        .filter(|&k| log[k].kind == LinkKind::SoilBase && log[k].time_s <= snapshot.time_s)
        .reduce(|a, b| if earlier(b, a) { b } else { a });

    let view = SnapshotView::new(snapshot, packing.length_m, packing.height_m, d);
    let points: Vec<[f64; 2]> = items.iter().map(|&k| view.point(&log[k])).collect();
    let band_top = rules.base_band_diameters * d;
    let clusters = clusters_cut_at_band(&items, &points, log, rules.link_diameters * d, band_top);

    // Thickness now: the nominal height shrinks with the mean radius (free vertically).
    let shrink = match view.mean_soil_radius() {
        Some(r) if packing.mean_radius_m > 0.0 => r / packing.mean_radius_m,
        _ => 1.0,
    };
    let thickness = packing.height_m * shrink;
    let mut mains: Vec<Crack> = Vec::new();
    let mut members: Vec<Vec<usize>> = Vec::new();
    for c in clusters {
        let pts: Vec<[f64; 2]> = c.iter().map(|&q| points[q]).collect();
        let axis = principal_axis(&pts);
        // The lowest and highest micro-cracks (the first in the log on a tie): the crack's
        // rise, its height, and the ends its `ends_angle_deg` joins.
        let lowest = pts
            .iter()
            .copied()
            .reduce(|a, b| if b[1] < a[1] { b } else { a })
            .expect("a cluster is never empty");
        let highest = pts
            .iter()
            .copied()
            .reduce(|a, b| if b[1] > a[1] { b } else { a })
            .expect("a cluster is never empty");
        let (y_lo, y_hi) = (lowest[1], highest[1]);
        if axis.length < rules.main_min_length_diameters * d
            || y_hi - y_lo < rules.main_min_rise_diameters * d
            || y_hi <= band_top
        {
            set.minor_clusters += 1;
            continue;
        }
        let logs: Vec<usize> = c.iter().map(|&q| items[q]).collect();
        let first = logs
            .iter()
            .copied()
            .reduce(|a, b| if earlier(b, a) { b } else { a })
            .expect("a cluster is never empty");
        let m0 = &log[first];
        let gaps: Vec<f64> = logs
            .iter()
            .filter_map(|&k| view.broken_gap(log[k].i, log[k].j))
            .map(|g| g.max(0.0) * 1e3)
            .collect();
        let ends_angle_deg = (highest[0] - lowest[0])
            .atan2(highest[1] - lowest[1])
            .to_degrees();
        let count = |mode| logs.iter().filter(|&&k| log[k].mode == mode).count() as u32;
        mains.push(Crack {
            id: 0,
            initiation_time_s: m0.time_s,
            initiation_w_pct: m0.w_pct,
            initiation_x_m: m0.x_m,
            initiation_y_m: m0.y_m,
            bottom_initiated: m0.y_m <= band_top,
            angle_deg: axis.angle_deg,
            ends_angle_deg,
            height_fraction: if thickness > 0.0 {
                (y_hi / thickness).min(1.0)
            } else {
                0.0
            },
            length_mm: axis.length * 1e3,
            mean_width_mm: mean(&gaps),
            max_width_mm: gaps.iter().copied().reduce(f64::max),
            microcracks: logs.len() as u32,
            tension_breaks: count(BreakMode::Tension),
            shear_breaks: count(BreakMode::Shear),
            bottom_x_m: axis.bottom[0],
            bottom_y_m: axis.bottom[1],
            top_x_m: axis.top[0],
            top_y_m: axis.top[1],
        });
        members.push(logs);
    }
    // Ids in order of initiation (ties: log order, which is the engine's break order).
    let mut order: Vec<usize> = (0..mains.len()).collect();
    order.sort_by(|&a, &b| {
        let (ta, tb) = (mains[a].initiation_time_s, mains[b].initiation_time_s);
        ta.total_cmp(&tb)
            .then(members[a].iter().min().cmp(&members[b].iter().min()))
    });
    for (rank, &c) in order.iter().enumerate() {
        let id = rank as u32 + 1;
        mains[c].id = id;
        for &k in &members[c] {
            set.crack_of[k] = Some(id);
        }
    }
    mains.sort_by_key(|c| c.id);
    set.cracks = mains;
    set
}

/// Clusters of soil-soil micro-cracks (each a sorted list of indices into `items`), ordered
/// by their first member, cut at the basal band (the module documentation gives the rule):
/// the micro-cracks above `band_top` cluster among themselves, each band micro-crack joins
/// the nearest above-band cluster it connects to, and the rest of the band clusters alone.
fn clusters_cut_at_band(
    items: &[usize],
    points: &[[f64; 2]],
    log: &[MicroCrack],
    link: f64,
    band_top: f64,
) -> Vec<Vec<usize>> {
    let (band, above): (Vec<usize>, Vec<usize>) =
        (0..items.len()).partition(|&q| points[q][1] <= band_top);
    let mut clusters = cluster(&above, items, points, log, link);
    let mut lone = Vec::new();
    for (q, home) in band
        .iter()
        .zip(attach(&band, &above, &clusters, items, points, log, link))
    {
        match home {
            Some(c) => clusters[c].push(*q),
            None => lone.push(*q),
        }
    }
    clusters.extend(cluster(&lone, items, points, log, link));
    for c in &mut clusters {
        c.sort_unstable();
    }
    clusters.sort_by_key(|c| c[0]);
    clusters
}

/// For each of `band`: the index in `clusters` (clusters of `above`) of the cluster it
/// connects to (a shared particle, or points within `link`), the nearest one by point
/// distance when it connects to several (ties: the lower index); `None` when it connects
/// to none. Band micro-cracks do not connect through one another: a band row touching two
/// clusters must not become a bridge between them.
fn attach(
    band: &[usize],
    above: &[usize],
    clusters: &[Vec<usize>],
    items: &[usize],
    points: &[[f64; 2]],
    log: &[MicroCrack],
    link: f64,
) -> Vec<Option<usize>> {
    let mut cluster_of = vec![usize::MAX; items.len()];
    for (c, members) in clusters.iter().enumerate() {
        for &q in members {
            cluster_of[q] = c;
        }
    }
    let mut at_particle: HashMap<ParticleId, Vec<usize>> = HashMap::new();
    for &q in above {
        let m = &log[items[q]];
        for p in [m.i, m.j] {
            at_particle.entry(p).or_default().push(q);
        }
    }
    let grid = PointGrid::new(above, points, link);
    band.iter()
        .map(|&q| {
            let m = &log[items[q]];
            let sharing = [m.i, m.j]
                .into_iter()
                .flat_map(|p| at_particle.get(&p).into_iter().flatten().copied());
            sharing
                .chain(grid.near(points[q]))
                .map(|r| (distance(points[q], points[r]), cluster_of[r]))
                .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))
                .map(|(_, c)| c)
        })
        .collect()
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Connected components of `subset` (indices into `items`), each in increasing order, in
/// order of their first member. Two micro-cracks connect when they share a particle or
/// their points lie within `link`.
fn cluster(
    subset: &[usize],
    items: &[usize],
    points: &[[f64; 2]],
    log: &[MicroCrack],
    link: f64,
) -> Vec<Vec<usize>> {
    let mut uf = UnionFind::new(items.len());
    // Shared particle: the first micro-crack seen at each particle id.
    let mut seen: HashMap<ParticleId, usize> = HashMap::new();
    for &q in subset {
        let m = &log[items[q]];
        for p in [m.i, m.j] {
            match seen.get(&p) {
                Some(&first) => uf.union(first, q),
                None => {
                    seen.insert(p, q);
                }
            }
        }
    }
    let grid = PointGrid::new(subset, points, link);
    for &q in subset {
        for r in grid.near(points[q]) {
            uf.union(q, r);
        }
    }
    let mut sorted = subset.to_vec();
    sorted.sort_unstable();
    let mut slot_of_root: HashMap<usize, usize> = HashMap::new();
    let mut out: Vec<Vec<usize>> = Vec::new();
    for q in sorted {
        let root = uf.find(q);
        let slot = *slot_of_root.entry(root).or_insert_with(|| {
            out.push(Vec::new());
            out.len() - 1
        });
        out[slot].push(q);
    }
    out
}

/// The points of some micro-cracks on a grid of cells of size `link`, to find the ones
/// within `link` of a point in O(1). Non-finite points are left out (they are near
/// nothing), as is everything when `link` is not a positive finite length.
struct PointGrid<'a> {
    points: &'a [[f64; 2]],
    link: f64,
    cells: HashMap<(i64, i64), Vec<usize>>,
}

impl<'a> PointGrid<'a> {
    fn new(subset: &[usize], points: &'a [[f64; 2]], link: f64) -> Self {
        let mut grid = PointGrid {
            points,
            link,
            cells: HashMap::new(),
        };
        if link > 0.0 && link.is_finite() {
            for &q in subset {
                if let Some(cell) = grid.cell(points[q]) {
                    grid.cells.entry(cell).or_default().push(q);
                }
            }
        }
        grid
    }

    fn cell(&self, p: [f64; 2]) -> Option<(i64, i64)> {
        (p[0].is_finite() && p[1].is_finite()).then(|| {
            (
                (p[0] / self.link).floor() as i64,
                (p[1] / self.link).floor() as i64,
            )
        })
    }

    /// The gridded micro-crack indices whose points lie within `link` of `p`.
    fn near(&self, p: [f64; 2]) -> impl Iterator<Item = usize> + '_ {
        let around = self.cell(p).into_iter().flat_map(|(cx, cy)| {
            (cx - 1..=cx + 1).flat_map(move |gx| (cy - 1..=cy + 1).map(move |gy| (gx, gy)))
        });
        around
            .filter_map(|c| self.cells.get(&c))
            .flatten()
            .copied()
            .filter(move |&r| {
                let (dx, dy) = (self.points[r][0] - p[0], self.points[r][1] - p[1]);
                dx * dx + dy * dy <= self.link * self.link
            })
    }
}

/// Disjoint sets with path halving and union by size.
#[derive(Debug)]
struct UnionFind {
    parent: Vec<usize>,
    size: Vec<usize>,
}

impl UnionFind {
    fn new(n: usize) -> Self {
        UnionFind {
            parent: (0..n).collect(),
            size: vec![1; n],
        }
    }

    fn find(&mut self, mut a: usize) -> usize {
        while self.parent[a] != a {
            self.parent[a] = self.parent[self.parent[a]];
            a = self.parent[a];
        }
        a
    }

    fn union(&mut self, a: usize, b: usize) {
        let (mut a, mut b) = (self.find(a), self.find(b));
        if a == b {
            return;
        }
        if self.size[a] < self.size[b] {
            std::mem::swap(&mut a, &mut b);
        }
        self.parent[b] = a;
        self.size[a] += self.size[b];
    }
}

/// A cluster's principal axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Axis {
    /// From +y, degrees in (-90, 90], positive leaning right going up.
    pub angle_deg: f64,
    /// Extent of the points along the axis, m.
    pub length: f64,
    /// Ends of the segment covering the points' projections, lower first.
    pub bottom: [f64; 2],
    pub top: [f64; 2],
}

/// Total-least-squares line through the points: the direction of the major eigenvector of
/// their covariance, at angle `0.5 atan2(2 sxy, sxx - syy)` from +x.
pub fn principal_axis(points: &[[f64; 2]]) -> Axis {
    let n = points.len().max(1) as f64;
    let cx = points.iter().map(|p| p[0]).sum::<f64>() / n;
    let cy = points.iter().map(|p| p[1]).sum::<f64>() / n;
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in points {
        let (dx, dy) = (p[0] - cx, p[1] - cy);
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
    }
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let (mut ux, mut uy) = (theta.cos(), theta.sin());
    // theta is in (-90, 90] deg from +x; point the axis upwards (uy >= 0). A horizontal
    // axis stays +x and reads +90 from vertical, so the angle is in (-90, 90].
    if uy < 0.0 {
        (ux, uy) = (-ux, -uy);
    }
    let angle = ux.atan2(uy).to_degrees();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in points {
        let t = (p[0] - cx) * ux + (p[1] - cy) * uy;
        lo = lo.min(t);
        hi = hi.max(t);
    }
    if points.is_empty() {
        (lo, hi) = (0.0, 0.0);
    }
    Axis {
        angle_deg: angle,
        length: hi - lo,
        bottom: [cx + lo * ux, cy + lo * uy],
        top: [cx + hi * ux, cy + hi * uy],
    }
}

/// Lookups into one snapshot: particles by id, broken links by pair.
struct SnapshotView<'a> {
    snapshot: &'a Snapshot,
    /// Index into `snapshot.particles` by particle id; `None` for the particles that have
    /// left the sample.
    index: Vec<Option<u32>>,
    broken: HashMap<(ParticleId, ParticleId), f64>,
}

/// The largest `coord(p) + radius` of the snapshot's soil particles (0 without any): the
/// sample's length or height at the start of drying.
fn soil_extent(snapshot: &Snapshot, coord: impl Fn(&crate::outcome::ParticleState) -> f64) -> f64 {
    snapshot
        .particles
        .iter()
        .filter(|p| !p.fixed)
        .map(|p| coord(p) + p.radius_m)
        .fold(0.0, f64::max)
}

impl<'a> SnapshotView<'a> {
    /// The view of a sample `length` by `height` (m) whose soil has the mean diameter `d`.
    fn new(snapshot: &'a Snapshot, length: f64, height: f64, d: f64) -> Self {
        let mut index = snapshot.index_by_id();
        let base_bottom = snapshot
            .particles
            .iter()
            .filter(|p| p.fixed)
            .map(|p| p.y_m - p.radius_m)
            .fold(0.0, f64::min);
        let margin = LEFT_MARGIN_DIAMETERS * d;
        for p in snapshot.particles.iter().filter(|p| !p.fixed) {
            let inside = (-margin..=length + margin).contains(&p.x_m)
                && (base_bottom - margin..=height + margin).contains(&p.y_m);
            if !inside && let Some(slot) = index.get_mut(p.id as usize) {
                *slot = None;
            }
        }
        let broken = snapshot
            .links
            .iter()
            .filter(|l| l.state == LinkState::Broken && l.kind == LinkKind::SoilSoil)
            .map(|l| ((l.i.min(l.j), l.i.max(l.j)), l.gap_m))
            .collect();
        SnapshotView {
            snapshot,
            index,
            broken,
        }
    }

    fn particle(&self, id: ParticleId) -> Option<&crate::outcome::ParticleState> {
        let k = (*self.index.get(id as usize)?)?;
        self.snapshot.particles.get(k as usize)
    }

    /// A soil-soil micro-crack's point in this snapshot: on the line of centres, in the
    /// middle of the surface gap; the logged point when a particle is missing.
    fn point(&self, m: &MicroCrack) -> [f64; 2] {
        if let (Some(a), Some(b)) = (self.particle(m.i), self.particle(m.j)) {
            let (dx, dy) = (b.x_m - a.x_m, b.y_m - a.y_m);
            let dist = (dx * dx + dy * dy).sqrt();
            if dist > 0.0 {
                let gap = dist - a.radius_m - b.radius_m;
                let s = (a.radius_m + 0.5 * gap) / dist;
                return [a.x_m + s * dx, a.y_m + s * dy];
            }
        }
        [m.x_m, m.y_m]
    }

    /// The surface gap of a broken bond in this snapshot; `None` when it is not listed or
    /// either particle has left the sample.
    fn broken_gap(&self, i: ParticleId, j: ParticleId) -> Option<f64> {
        self.particle(i)?;
        self.particle(j)?;
        self.broken.get(&(i.min(j), i.max(j))).copied()
    }

    fn mean_soil_radius(&self) -> Option<f64> {
        let soil: Vec<f64> = self
            .snapshot
            .particles
            .iter()
            .filter(|p| !p.fixed)
            .map(|p| p.radius_m)
            .collect();
        mean(&soil)
    }
}

/// Uplift (mm) of the bottom corners from `first` to `last`: the [`CURL_PARTICLES`] leftmost
/// and rightmost soil particles whose centres lie within one of their mean diameters of the
/// lowest soil centre in `first`, followed by id. Returns (left, right); `None` without such
/// particles. Under uniform shrinkage alone a bottom particle sinks by the loss of its
/// radius (~0.02 mm); curling lifts the corners by far more.
pub fn edge_curling(first: &Snapshot, last: &Snapshot) -> Option<(f64, f64)> {
    let soil: Vec<_> = first.particles.iter().filter(|p| !p.fixed).collect();
    let y_min = soil.iter().map(|p| p.y_m).fold(f64::INFINITY, f64::min);
    let d = 2.0 * mean(&soil.iter().map(|p| p.radius_m).collect::<Vec<_>>())?;
    let mut bottom: Vec<_> = soil.into_iter().filter(|p| p.y_m < y_min + d).collect();
    bottom.sort_by(|a, b| a.x_m.total_cmp(&b.x_m).then(a.id.cmp(&b.id)));
    let n = CURL_PARTICLES.min(bottom.len() / 2);
    if n == 0 {
        return None;
    }
    let length = soil_extent(first, |p| p.x_m);
    let height = soil_extent(first, |p| p.y_m);
    let view = SnapshotView::new(last, length, height, d);
    let uplift = |ps: &[&crate::outcome::ParticleState]| {
        let du: Vec<f64> = ps
            .iter()
            .filter_map(|p| view.particle(p.id).map(|q| (q.y_m - p.y_m) * 1e3))
            .collect();
        mean(&du)
    };
    Some((uplift(&bottom[..n])?, uplift(&bottom[bottom.len() - n..])?))
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// A value an older summary did not record.
fn not_recorded() -> f64 {
    f64::NAN
}
