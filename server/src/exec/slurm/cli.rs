//! Slurm's command-line clients (`sbatch`, `scontrol`, `squeue`, `scancel`): their argument
//! vectors and the parsing of what they print.
//!
//! Every command is spawned with an argument vector, never through a shell, and nothing of a
//! user's request reaches one: the scenes go to files, and the options come from the
//! service's own configuration (checked in [`super::SlurmConfig::check`]).

use std::collections::HashMap;
use std::ffi::OsString;
use std::time::Duration;

use crate::queue::slurm::TaskState;

/// How long a Slurm client may take before it counts as failed (a busy controller answers
/// in well under a second; a dead one makes clients retry for a long time).
const CLIENT_TIMEOUT: Duration = Duration::from_secs(60);

/// A client that could not run or said no.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    #[error("cannot run {program}: {source}")]
    Spawn {
        program: String,
        source: std::io::Error,
    },
    #[error("{program} did not answer within {CLIENT_TIMEOUT:?}")]
    Timeout { program: String },
    #[error("{program} failed ({status}): {stderr}")]
    Failed {
        program: String,
        status: String,
        stderr: String,
    },
    #[error("{program} printed {output:?}, not what was expected")]
    Unexpected { program: String, output: String },
}

/// Runs `program args...`; its stdout on success.
pub async fn run(program: &str, args: &[OsString]) -> Result<String, CliError> {
    let mut cmd = tokio::process::Command::new(program);
    cmd.args(args)
        .stdin(std::process::Stdio::null())
        .kill_on_drop(true);
    let out = tokio::time::timeout(CLIENT_TIMEOUT, cmd.output())
        .await
        .map_err(|_| CliError::Timeout {
            program: program.into(),
        })?
        .map_err(|source| CliError::Spawn {
            program: program.into(),
            source,
        })?;
    if !out.status.success() {
        return Err(CliError::Failed {
            program: program.into(),
            status: out.status.to_string(),
            stderr: String::from_utf8_lossy(&out.stderr).trim().to_string(),
        });
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// `--array=0-N%k`: tasks 0 to `n - 1`, at most `throttle` running at once.
pub fn array_spec(n: usize, throttle: usize) -> String {
    format!("0-{}%{}", n.saturating_sub(1), throttle.max(1))
}

/// The array job id `sbatch --parsable` printed (`123` or `123;cluster`).
pub fn parse_sbatch(out: &str) -> Option<i64> {
    out.trim().split(';').next()?.trim().parse().ok()
}

/// Maps a JobState (`squeue --format=%T`, `scontrol`'s `JobState=`; see
/// <https://slurm.schedmd.com/squeue.html#SECTION_JOB-STATE-CODES>).
pub fn task_state(state: &str) -> TaskState {
    // scontrol may append flags after a '+' in some versions (CANCELLED+, ...).
    let base = state.split('+').next().unwrap_or(state).trim();
    match base {
        "PENDING" | "REQUEUED" | "REQUEUE_HOLD" | "REQUEUE_FED" | "RESV_DEL_HOLD" => {
            TaskState::Pending
        }
        "RUNNING" | "CONFIGURING" | "COMPLETING" | "SUSPENDED" | "STAGE_OUT" | "SIGNALING"
        | "RESIZING" | "STOPPED" => TaskState::Running,
        "COMPLETED" => TaskState::Completed,
        "CANCELLED" | "REVOKED" => TaskState::Cancelled,
        "TIMEOUT" | "DEADLINE" => TaskState::TimedOut,
        // FAILED, NODE_FAIL, BOOT_FAIL, OUT_OF_MEMORY, PREEMPTED (submitted with
        // --no-requeue, so final), SPECIAL_EXIT, and anything newer: a failed attempt.
        _ => TaskState::Failed,
    }
}

/// One task's line of `scontrol show job --oneliner <array>`.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskInfo {
    pub state: String,
    /// The exit status of the batch script (`ExitCode=status:signal`).
    pub exit_code: Option<i64>,
    pub signal: Option<i64>,
    pub reason: Option<String>,
}

/// The `key=value` fields of one `--oneliner` line. A value that holds spaces (a path)
/// keeps the words up to the next `key=`.
fn fields(line: &str) -> HashMap<&str, String> {
    let mut map: HashMap<&str, String> = HashMap::new();
    let mut last: Option<&str> = None;
    for word in line.split_whitespace() {
        match word.split_once('=') {
            // A key never starts with '/' (a path word holding '=' does).
            Some((k, v)) if !k.is_empty() && !k.starts_with('/') => {
                map.insert(k, v.to_string());
                last = Some(k);
            }
            _ => {
                if let Some(k) = last
                    && let Some(v) = map.get_mut(k)
                {
                    v.push(' ');
                    v.push_str(word);
                }
            }
        }
    }
    map
}

/// Task indices of an `ArrayTaskId=` value: `3`, `2-7%2`, `1,3,5-6`, `[2-3%2]`.
fn task_ids(spec: &str) -> Vec<i64> {
    let spec = spec.split('%').next().unwrap_or("");
    let spec = spec.trim_matches(|c| c == '[' || c == ']');
    let mut ids = Vec::new();
    for part in spec.split(',') {
        match part.split_once('-') {
            Some((a, b)) => {
                if let (Ok(a), Ok(b)) = (a.parse::<i64>(), b.parse::<i64>()) {
                    ids.extend(a..=b);
                }
            }
            None => ids.extend(part.parse::<i64>().ok()),
        }
    }
    ids
}

/// The tasks of array job `array_job_id` in `scontrol show job --oneliner` output, by index.
/// The pending remainder of an array is one line covering many indices.
pub fn parse_scontrol(out: &str, array_job_id: i64) -> HashMap<i64, TaskInfo> {
    let mut tasks = HashMap::new();
    for line in out.lines().filter(|l| !l.trim().is_empty()) {
        let f = fields(line);
        if f.get("ArrayJobId").and_then(|v| v.parse::<i64>().ok()) != Some(array_job_id) {
            continue;
        }
        let (Some(ids), Some(state)) = (f.get("ArrayTaskId"), f.get("JobState")) else {
            continue;
        };
        let (exit_code, signal) = match f.get("ExitCode").and_then(|v| v.split_once(':')) {
            Some((c, s)) => (c.parse().ok(), s.parse().ok()),
            None => (None, None),
        };
        let info = TaskInfo {
            state: state.clone(),
            exit_code,
            signal,
            reason: f.get("Reason").filter(|r| *r != "None").cloned(),
        };
        for id in task_ids(ids) {
            tasks.insert(id, info.clone());
        }
    }
    tasks
}

/// Whether Slurm's JobState says the task died through no fault of its case: its node
/// failed or did not boot, or it was preempted. Such an end is an interruption, not a
/// failed attempt. OUT_OF_MEMORY is not one: the case asked for more than `--mem` gives,
/// and will again.
pub fn is_interruption(slurm_state: &str) -> bool {
    let base = slurm_state.split('+').next().unwrap_or(slurm_state).trim();
    matches!(base, "NODE_FAIL" | "BOOT_FAIL" | "PREEMPTED")
}

/// Whether `scontrol show job` failed because the controller has forgotten the array
/// (purged after MinJobAge).
pub fn is_unknown_job(e: &CliError) -> bool {
    matches!(e, CliError::Failed { stderr, .. } if stderr.contains("Invalid job id"))
}

#[cfg(test)]
mod tests {
    use super::*;

    // Lines as Slurm 22.05's `scontrol show job -o` printed them for `--array=0-3%2` on
    // the CI node (abridged: fields the parser does not read removed, paths kept).
    const SHOWN: &str = "\
JobId=1 ArrayJobId=1 ArrayTaskId=2-3%2 ArrayTaskThrottle=2 JobName=mt JobState=PENDING Reason=JobArrayTaskLimit ExitCode=0:0 AllocNode:Sid=localhost:898 Command=/tmp/sl/t.sh WorkDir=/tmp StdErr=/tmp/sl/o-4294967294.out
JobId=3 ArrayJobId=1 ArrayTaskId=1 ArrayTaskThrottle=2 JobName=mt JobState=RUNNING Reason=None ExitCode=0:0 CPUs/Task=1 TRES=cpu=1,node=1,billing=1
JobId=2 ArrayJobId=1 ArrayTaskId=0 ArrayTaskThrottle=2 JobName=mt JobState=FAILED Reason=NonZeroExitCode ExitCode=3:0 Command=/tmp/a dir/t.sh WorkDir=/tmp
JobId=9 ArrayJobId=8 ArrayTaskId=0 JobState=COMPLETED ExitCode=0:0
";

    #[test]
    fn scontrol_lines_give_each_task_its_state_and_exit_code() {
        let t = parse_scontrol(SHOWN, 1);
        assert_eq!(t.len(), 4, "{t:?}");
        assert_eq!(t[&2].state, "PENDING");
        assert_eq!(t[&3].state, "PENDING");
        assert_eq!(t[&2].reason.as_deref(), Some("JobArrayTaskLimit"));
        assert_eq!(t[&1].state, "RUNNING");
        assert_eq!(t[&1].reason, None);
        assert_eq!((t[&0].exit_code, t[&0].signal), (Some(3), Some(0)));
        // Another array's line is not ours.
        assert_eq!(parse_scontrol(SHOWN, 8).len(), 1);
        assert!(parse_scontrol(SHOWN, 5).is_empty());
    }

    #[test]
    fn a_path_with_a_space_stays_in_its_field() {
        let f = fields("JobId=2 Command=/tmp/a dir/t.sh WorkDir=/tmp TRES=cpu=1,node=1");
        assert_eq!(f["Command"], "/tmp/a dir/t.sh");
        assert_eq!(f["WorkDir"], "/tmp");
        assert_eq!(f["TRES"], "cpu=1,node=1");
    }

    #[test]
    fn array_task_id_ranges_lists_and_throttles() {
        assert_eq!(task_ids("3"), vec![3]);
        assert_eq!(task_ids("2-5%2"), vec![2, 3, 4, 5]);
        assert_eq!(task_ids("1,3,5-6"), vec![1, 3, 5, 6]);
        assert_eq!(task_ids("[0-1%4]"), vec![0, 1]);
        assert_eq!(array_spec(8, 2), "0-7%2");
        assert_eq!(array_spec(1, 0), "0-0%1");
    }

    #[test]
    fn job_states_map_onto_the_services_states() {
        use crate::queue::slurm::TaskState::*;
        for (s, want) in [
            ("PENDING", Pending),
            ("REQUEUED", Pending),
            ("RUNNING", Running),
            ("COMPLETING", Running),
            ("COMPLETED", Completed),
            ("FAILED", Failed),
            ("OUT_OF_MEMORY", Failed),
            ("NODE_FAIL", Failed),
            ("PREEMPTED", Failed),
            ("CANCELLED", Cancelled),
            ("CANCELLED+", Cancelled),
            ("TIMEOUT", TimedOut),
            ("DEADLINE", TimedOut),
        ] {
            assert_eq!(task_state(s), want, "{s}");
        }
        // A dead node or a preemption is no fault of the case; running out of memory is.
        for s in ["NODE_FAIL", "BOOT_FAIL", "PREEMPTED", "PREEMPTED+"] {
            assert!(is_interruption(s), "{s}");
        }
        for s in [
            "FAILED",
            "OUT_OF_MEMORY",
            "TIMEOUT",
            "COMPLETED",
            "CANCELLED",
        ] {
            assert!(!is_interruption(s), "{s}");
        }
        assert_eq!(parse_sbatch("42\n"), Some(42));
        assert_eq!(parse_sbatch("42;cluster\n"), Some(42));
        assert_eq!(parse_sbatch("Submitted batch job 42"), None);
    }
}
