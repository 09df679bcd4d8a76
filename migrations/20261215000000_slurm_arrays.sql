-- The Slurm executor (`serve --executor slurm`): the job arrays it submitted and the case
-- attempt each array task runs. A restarted service reads them to re-attach to its arrays.

CREATE TABLE slurm_arrays (
    id           INTEGER PRIMARY KEY,
    -- Absolute directory in the shared directory holding the tasks' scenes and outputs;
    -- its name is also the array's Slurm job name (mudcrack-<name>).
    dir          TEXT    NOT NULL,
    -- Slurm's array job id; NULL from recording the array until sbatch has answered (a
    -- service killed in between finds the array by its job name, or submits it again).
    array_job_id INTEGER,
    task_count   INTEGER NOT NULL,
    created_at   REAL    NOT NULL,
    submitted_at REAL
);

CREATE TABLE slurm_tasks (
    array_id     INTEGER NOT NULL REFERENCES slurm_arrays(id),
    -- SLURM_ARRAY_TASK_ID: the task's scene is <dir>/<task_index>/scene.json.
    task_index   INTEGER NOT NULL,
    case_id      INTEGER NOT NULL REFERENCES jobs(id) ON DELETE CASCADE,
    -- The case's attempt this task is (jobs.attempts when it was submitted).
    attempt      INTEGER NOT NULL,
    -- Mapped from Slurm's JobState: pending, running, completed, failed, cancelled, timed_out.
    state        TEXT    NOT NULL DEFAULT 'pending'
                 CHECK (state IN ('pending', 'running', 'completed', 'failed', 'cancelled',
                                  'timed_out')),
    -- Slurm's own JobState as last seen (PENDING, RUNNING, COMPLETED, OUT_OF_MEMORY ...).
    slurm_state  TEXT,
    exit_code    INTEGER,
    -- 1 once the task's end has been applied to its case (results ingested, the attempt
    -- failed, or cancelled): each task's outcome is applied exactly once.
    settled      INTEGER NOT NULL DEFAULT 0,
    started_at   REAL,
    ended_at     REAL,
    PRIMARY KEY (array_id, task_index)
);

CREATE INDEX slurm_tasks_case ON slurm_tasks (case_id);
CREATE INDEX slurm_tasks_open ON slurm_tasks (settled, array_id);
