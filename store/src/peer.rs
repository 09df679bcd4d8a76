//! The files mudcrack exchanges with another DEM code (`peers/yade/`,
//! docs/VERIFICATION.md): a case's start state as JSON, exact cases and their step-by-step
//! traces as CSV, and the other code's run (its broken bonds, final state and cost)
//! imported into a case directory that `mudcrack analyse` reads like any other.
//!
//! Every reader checks all of its input before anything is written, and names the file,
//! the row and the column of what it refuses.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use mudcrack_engine::exchange::peer::{PeerBreak, PeerParticle, PeerRun};
use mudcrack_engine::exchange::trace::{Trace, TraceLink, TraceParticle};
use mudcrack_engine::exchange::{self, ExchangeError, StartState};
use mudcrack_engine::outcome::{BreakMode, LinkState};
use mudcrack_engine::{Control, ENGINE_VERSION, EngineError};
use serde::{Deserialize, Serialize};

use crate::case::{self, Summary};
use crate::results::ResultsError;

/// The files of another code's drying run, in its directory.
pub const BREAKS: &str = "breaks.csv";
pub const END: &str = "end.csv";
pub const RUN: &str = "run.json";
/// Written into an imported case directory beside its tables: who ran it.
pub const PEER: &str = "peer.json";

#[derive(Debug, thiserror::Error)]
pub enum PeerError {
    #[error("{file}: {reason}")]
    Input { file: String, reason: String },
    #[error("{0}")]
    Exchange(#[from] ExchangeError),
    #[error("{0}")]
    Engine(#[from] EngineError),
    #[error(transparent)]
    Results(#[from] ResultsError),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

impl PeerError {
    fn input(file: &Path, reason: impl Into<String>) -> Self {
        PeerError::Input {
            file: file.display().to_string(),
            reason: reason.into(),
        }
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> PeerError + '_ {
    move |source| PeerError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The start state of the finished case in `dir` (a `mudcrack run --out` directory or a
/// service case): its sample prepared again from its scene, through `ctrl`'s packing store.
/// A case that is not finished (no `summary.json`), or one prepared by another engine
/// version, is refused; the packing prepared must be the one the case states.
pub fn start_state_of_case(dir: &Path, ctrl: &Control) -> Result<StartState, PeerError> {
    let summary_path = dir.join(case::SUMMARY);
    if !summary_path.is_file() {
        return Err(PeerError::input(
            &summary_path,
            "missing: the case is not done (its summary is written last)",
        ));
    }
    let summary = case::read_summary(dir)?;
    if summary.engine_version != ENGINE_VERSION {
        return Err(PeerError::input(
            &summary_path,
            format!(
                "engine_version: the case ran on {}, this is {ENGINE_VERSION}: its start \
                 state cannot be rebuilt",
                summary.engine_version
            ),
        ));
    }
    let start = exchange::start_state(&summary.scene, ctrl)?;
    if start.packing != summary.packing {
        return Err(PeerError::input(
            &summary_path,
            "packing: the sample prepared again differs from the one the case states",
        ));
    }
    Ok(start)
}

pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, PeerError> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    let de = &mut serde_json::Deserializer::from_str(&text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let at = e.path().to_string();
        let field = if at == "." {
            String::new()
        } else {
            format!("{at}: ")
        };
        PeerError::input(path, format!("{field}{}", e.inner()))
    })
}

/// Reads a start state and checks it ([`StartState::validate`]).
pub fn read_start_state(path: &Path) -> Result<StartState, PeerError> {
    let start: StartState = read_json(path)?;
    start
        .validate()
        .map_err(|e| PeerError::input(path, e.to_string()))?;
    Ok(start)
}

/// Writes `value` as JSON to `path`, through a temporary name.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), PeerError> {
    let text = serde_json::to_vec(value).expect("exchange types always serialise");
    crate::results::write_bytes(path, &text)?;
    Ok(())
}

/// A CSV file with a header, read whole: the rows as fields, checked against `columns`.
struct Csv {
    path: PathBuf,
    index: HashMap<String, usize>,
    rows: Vec<Vec<String>>,
}

impl Csv {
    fn read(path: &Path, columns: &[&str]) -> Result<Self, PeerError> {
        let text = std::fs::read_to_string(path).map_err(io(path))?;
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        let header: Vec<String> = lines
            .next()
            .ok_or_else(|| PeerError::input(path, "empty: the first line is the header"))?
            .split(',')
            .map(|h| h.trim().to_string())
            .collect();
        let index: HashMap<String, usize> = header
            .iter()
            .enumerate()
            .map(|(k, h)| (h.clone(), k))
            .collect();
        if let Some(missing) = columns.iter().find(|c| !index.contains_key(**c)) {
            return Err(PeerError::input(
                path,
                format!("no column `{missing}` (needs {})", columns.join(",")),
            ));
        }
        let mut rows = Vec::new();
        for (k, line) in lines.enumerate() {
            let row: Vec<String> = line.split(',').map(|f| f.trim().to_string()).collect();
            if row.len() != header.len() {
                return Err(PeerError::input(
                    path,
                    format!(
                        "row {}: {} fields where the header has {}",
                        k + 1,
                        row.len(),
                        header.len()
                    ),
                ));
            }
            rows.push(row);
        }
        Ok(Csv {
            path: path.to_path_buf(),
            index,
            rows,
        })
    }

    fn field<T: std::str::FromStr>(&self, row: usize, column: &str) -> Result<T, PeerError> {
        let text = &self.rows[row][self.index[column]];
        text.parse().map_err(|_| {
            PeerError::input(
                &self.path,
                format!("row {}, column {column}: cannot read `{text}`", row + 1),
            )
        })
    }
}

/// The header and rows of a CSV file.
fn write_csv(
    path: &Path,
    header: &str,
    rows: impl Iterator<Item = String>,
) -> Result<(), PeerError> {
    let mut text = String::from(header);
    text.push('\n');
    for r in rows {
        text.push_str(&r);
        text.push('\n');
    }
    crate::results::write_bytes(path, text.as_bytes())?;
    Ok(())
}

/// The two files of a trace: `PREFIX_particles.csv`, `PREFIX_links.csv`.
pub fn trace_paths(prefix: &Path) -> (PathBuf, PathBuf) {
    let with = |suffix: &str| {
        let mut name = prefix.as_os_str().to_owned();
        name.push(suffix);
        PathBuf::from(name)
    };
    (with("_particles.csv"), with("_links.csv"))
}

fn state_name(s: LinkState) -> &'static str {
    s.as_str()
}

pub fn write_trace(prefix: &Path, trace: &Trace) -> Result<(PathBuf, PathBuf), PeerError> {
    let (pp, pl) = trace_paths(prefix);
    // `{:?}` prints an f64 with the digits that read back to the same bits.
    write_csv(
        &pp,
        "step,id,x,y,vx,vy,omega",
        trace.particles.iter().map(|p| {
            format!(
                "{},{},{:?},{:?},{:?},{:?},{:?}",
                p.step, p.id, p.x, p.y, p.vx, p.vy, p.omega
            )
        }),
    )?;
    write_csv(
        &pl,
        "step,i,j,fn_n,fs_n,state",
        trace.links.iter().map(|l| {
            format!(
                "{},{},{},{:?},{:?},{}",
                l.step,
                l.i,
                l.j,
                l.fn_n,
                l.fs_n,
                state_name(l.state)
            )
        }),
    )?;
    Ok((pp, pl))
}

pub fn read_trace(prefix: &Path) -> Result<Trace, PeerError> {
    let (pp, pl) = trace_paths(prefix);
    let p = Csv::read(&pp, &["step", "id", "x", "y", "vx", "vy", "omega"])?;
    let mut trace = Trace::default();
    for r in 0..p.rows.len() {
        trace.particles.push(TraceParticle {
            step: p.field(r, "step")?,
            id: p.field(r, "id")?,
            x: p.field(r, "x")?,
            y: p.field(r, "y")?,
            vx: p.field(r, "vx")?,
            vy: p.field(r, "vy")?,
            omega: p.field(r, "omega")?,
        });
    }
    let l = Csv::read(&pl, &["step", "i", "j", "fn_n", "fs_n", "state"])?;
    for r in 0..l.rows.len() {
        let state: String = l.field(r, "state")?;
        let state = match state.as_str() {
            "bonded" => LinkState::Bonded,
            "broken" => LinkState::Broken,
            "contact" => LinkState::Contact,
            other => {
                return Err(PeerError::input(
                    &pl,
                    format!(
                        "row {}, column state: `{other}` is not bonded, broken or contact",
                        r + 1
                    ),
                ));
            }
        };
        trace.links.push(TraceLink {
            step: l.field(r, "step")?,
            i: l.field(r, "i")?,
            j: l.field(r, "j")?,
            fn_n: l.field(r, "fn_n")?,
            fs_n: l.field(r, "fs_n")?,
            state,
        });
    }
    Ok(trace)
}

/// `run.json` of another code's drying run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunInfo {
    pub code: String,
    /// The start state's content hash: the case it ran.
    pub content_hash: String,
    pub w_end_pct: f64,
    pub time_s: f64,
    pub steps: u64,
    pub dt_min_s: f64,
    pub dt_max_s: f64,
    pub wall_seconds: f64,
    /// Whether the run reached the final water content.
    pub complete: bool,
    /// Anything else the code reports (kept in `peer.json`).
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

/// Reads another code's drying run from `dir` ([`BREAKS`], [`END`], [`RUN`]).
pub fn read_peer_run(dir: &Path) -> Result<(PeerRun, RunInfo), PeerError> {
    let info: RunInfo = read_json(&dir.join(RUN))?;
    let path = dir.join(BREAKS);
    let b = Csv::read(&path, &["time_s", "w_pct", "x_m", "y_m", "i", "j", "mode"])?;
    let mut breaks = Vec::with_capacity(b.rows.len());
    for r in 0..b.rows.len() {
        let mode: String = b.field(r, "mode")?;
        let mode = match mode.as_str() {
            "tension" => BreakMode::Tension,
            "shear" => BreakMode::Shear,
            other => {
                return Err(PeerError::input(
                    &path,
                    format!(
                        "row {}, column mode: `{other}` is not tension or shear",
                        r + 1
                    ),
                ));
            }
        };
        breaks.push(PeerBreak {
            time_s: b.field(r, "time_s")?,
            w_pct: b.field(r, "w_pct")?,
            x_m: b.field(r, "x_m")?,
            y_m: b.field(r, "y_m")?,
            i: b.field(r, "i")?,
            j: b.field(r, "j")?,
            mode,
        });
    }
    let e = Csv::read(&dir.join(END), &["id", "x", "y", "radius", "vx", "vy"])?;
    let mut end = Vec::with_capacity(e.rows.len());
    for r in 0..e.rows.len() {
        end.push(PeerParticle {
            id: e.field(r, "id")?,
            x: e.field(r, "x")?,
            y: e.field(r, "y")?,
            radius: e.field(r, "radius")?,
            vx: e.field(r, "vx")?,
            vy: e.field(r, "vy")?,
        });
    }
    let run = PeerRun {
        code: info.code.clone(),
        breaks,
        end,
        w_end_pct: info.w_end_pct,
        time_s: info.time_s,
        steps: info.steps,
        dt_min_s: info.dt_min_s,
        dt_max_s: info.dt_max_s,
        wall_seconds: info.wall_seconds,
    };
    Ok((run, info))
}

/// What [`PEER`] holds: the run's own report and the start it ran.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PeerRecord {
    pub run: RunInfo,
    /// The engine that prepared the start state.
    pub start_engine_version: String,
    /// Where the run's files were read from.
    pub imported_from: String,
}

/// Imports another code's run of `start` from `run_dir` into a new case directory `out`,
/// which `mudcrack analyse`, `render` and `export-vtk` then read like any case. Everything
/// is read and checked first; `out` must not exist, and appears whole or not at all. A run
/// that stopped before the final water content is refused unless `stopped_early` allows it
/// (its case then ends at the run's `w_end_pct`).
pub fn import(
    start: &StartState,
    run_dir: &Path,
    out: &Path,
    stopped_early: bool,
) -> Result<Summary, PeerError> {
    if out.exists() {
        return Err(PeerError::input(
            out,
            "exists already: the import makes a new directory",
        ));
    }
    let (run, info) = read_peer_run(run_dir)?;
    if info.content_hash != start.content_hash {
        return Err(PeerError::input(
            &run_dir.join(RUN),
            format!(
                "content_hash: the run is of case {}, the start state of {}",
                info.content_hash, start.content_hash
            ),
        ));
    }
    if !info.complete && !stopped_early {
        return Err(PeerError::input(
            &run_dir.join(RUN),
            "complete: the run did not reach the final water content (--stopped-early \
             imports it)",
        ));
    }
    let outcome = exchange::peer::outcome(start, &run)?;
    let parent = out.parent().filter(|p| !p.as_os_str().is_empty());
    if let Some(p) = parent {
        std::fs::create_dir_all(p).map_err(io(p))?;
    }
    let name = out
        .file_name()
        .ok_or_else(|| PeerError::input(out, "names no directory"))?
        .to_string_lossy()
        .into_owned();
    let tmp = parent
        .unwrap_or(Path::new("."))
        .join(format!(".{name}.importing-{}", std::process::id()));
    let written = (|| {
        std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
        write_json(
            &tmp.join(PEER),
            &PeerRecord {
                run: info,
                start_engine_version: start.engine_version.clone(),
                imported_from: run_dir.display().to_string(),
            },
        )?;
        let summary = case::write_case_dir(&tmp, &start.scene, &outcome)?;
        std::fs::rename(&tmp, out).map_err(io(out))?;
        Ok(summary)
    })();
    if written.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    written
}
