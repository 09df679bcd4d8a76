//! The collected data of a study read back: its cases table (through the store), each
//! case's scene and main cracks.

use super::*;

pub use mudcrack_store::cases_table::{Cell, Table};

/// One case: its row of the cases table, its scene, its main cracks and its directory.
#[derive(Debug, Clone)]
pub struct CaseData {
    pub id: i64,
    pub point: i64,
    pub replicate: i64,
    pub seed: u64,
    pub status: String,
    pub label: String,
    pub scene: Option<Scene>,
    pub row: BTreeMap<String, Cell>,
    pub cracks: Vec<Crack>,
    pub dir: PathBuf,
}

impl CaseData {
    pub(crate) fn done(&self) -> bool {
        self.status == "done"
    }

    pub(crate) fn num(&self, col: &str) -> Option<f64> {
        match self.row.get(col) {
            Some(Cell::Num(v)) if v.is_finite() => Some(*v),
            _ => None,
        }
    }

    /// The value of a metric for this case (`None` when undefined or the case not done).
    pub fn metric(&self, m: Metric) -> Option<f64> {
        if !self.done() {
            return None;
        }
        let mean = |f: &dyn Fn(&Crack) -> f64| {
            (!self.cracks.is_empty())
                .then(|| self.cracks.iter().map(f).sum::<f64>() / self.cracks.len() as f64)
        };
        match m {
            Metric::Column(c) => self.num(c),
            Metric::FirstMainCrackW => self
                .cracks
                .iter()
                .map(|c| c.initiation_w_pct)
                .reduce(f64::max),
            Metric::BottomShrinkagePct | Metric::TopShrinkagePct => {
                m.column().and_then(|c| self.num(c)).map(|s| -100.0 * s)
            }
            Metric::MeanAbsAngle => mean(&|c| c.angle_deg.abs()),
            Metric::MeanHeight => mean(&|c| c.height_fraction),
        }
    }
}

/// The cases of one point of a study, by replicate.
#[derive(Debug, Clone)]
pub struct PointData {
    pub point: i64,
    pub label: String,
    pub cases: Vec<CaseData>,
}

impl PointData {
    pub fn values(&self, m: Metric) -> Vec<f64> {
        self.cases.iter().filter_map(|c| c.metric(m)).collect()
    }

    pub fn stats(&self, m: Metric) -> Option<Stats> {
        Stats::of(&self.values(m))
    }

    pub(crate) fn done(&self) -> usize {
        self.cases.iter().filter(|c| c.done()).count()
    }
}

/// A collected study.
#[derive(Debug, Clone)]
pub struct StudyData {
    pub name: String,
    /// The parameters the sweep varies, by dotted name (`sweep.json`'s `varied`).
    pub varied: Vec<String>,
    /// The columns of the cases table.
    pub columns: BTreeSet<String>,
    pub points: Vec<PointData>,
}

impl StudyData {
    pub(crate) fn at(&self, at: At) -> Option<&PointData> {
        match at {
            At::First => self.points.first(),
            At::Last => self.points.last(),
            At::Label(l) => self.points.iter().find(|p| p.label == l),
        }
    }

    pub(crate) fn cases(&self) -> impl Iterator<Item = &CaseData> {
        self.points.iter().flat_map(|p| p.cases.iter())
    }
}

/// The label of a varied value: numbers as Rust prints them (0.1, 10), strings as they are,
/// an enum object by its variant (`{"bonded": {...}}` -> `bonded`).
pub fn value_label(v: &Value) -> String {
    match v {
        // Rounded to 12 significant digits, so a computed 18.849999999999998 reads 18.85.
        Value::Number(n) => n.as_f64().map_or_else(
            || n.to_string(),
            |f| format!("{}", format!("{f:.11e}").parse::<f64>().unwrap_or(f)),
        ),
        Value::String(s) => s.clone(),
        Value::Object(o) if o.len() == 1 => o.keys().next().cloned().unwrap_or_default(),
        Value::Null => "default".into(),
        other => other.to_string(),
    }
}

pub(crate) fn read_json(path: &Path) -> anyhow::Result<Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not JSON", path.display()))
}

/// Reads a cases table.
pub fn read_parquet(path: &Path) -> anyhow::Result<Table> {
    Ok(mudcrack_store::cases_table::read(path)?)
}

/// Reads one collected study directory.
pub fn load_study(dir: &Path) -> anyhow::Result<StudyData> {
    let sweep = read_json(&dir.join("sweep.json")).unwrap_or(Value::Null);
    let table = read_parquet(&dir.join("results.parquet"))?;
    let mut by_point: BTreeMap<i64, PointData> = BTreeMap::new();
    for row in table.rows {
        let id = match row.get("case_id") {
            Some(Cell::Num(v)) => *v as i64,
            _ => bail!("{}: a row without case_id", dir.display()),
        };
        let case_dir = dir.join("cases").join(id.to_string());
        let case = read_json(&case_dir.join("case.json")).unwrap_or(Value::Null);
        let label = match &case["params"] {
            Value::Object(o) if !o.is_empty() => {
                o.values().map(value_label).collect::<Vec<_>>().join(", ")
            }
            _ => "baseline".to_string(),
        };
        let scene = Scene::from_value(case["scene"].clone()).ok();
        let cracks: Vec<Crack> = std::fs::read_to_string(case_dir.join("cracks.json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or_default();
        let int = |k: &str| match row.get(k) {
            Some(Cell::Num(v)) => *v as i64,
            _ => 0,
        };
        let status = match row.get("status") {
            Some(Cell::Str(s)) => s.clone(),
            _ => "unknown".into(),
        };
        let c = CaseData {
            id,
            point: int("point"),
            replicate: int("replicate"),
            seed: int("seed") as u64,
            status,
            label: label.clone(),
            scene,
            row,
            cracks,
            dir: case_dir,
        };
        by_point
            .entry(c.point)
            .or_insert_with(|| PointData {
                point: c.point,
                label,
                cases: Vec::new(),
            })
            .cases
            .push(c);
    }
    let mut points: Vec<PointData> = by_point.into_values().collect();
    for p in &mut points {
        p.cases.sort_by_key(|c| (c.replicate, c.id));
    }
    Ok(StudyData {
        name: sweep["name"].as_str().unwrap_or_default().to_string(),
        varied: sweep["varied"]
            .as_array()
            .map(|v| {
                v.iter()
                    .filter_map(|k| k.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default(),
        columns: table.columns,
        points,
    })
}

// ---------------------------------------------------------------------------------------
// Claims against data.
