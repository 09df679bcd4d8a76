-- Sweeps and their cases (jobs). Times are unix seconds (REAL), written by the server.

CREATE TABLE sweeps (
    id          INTEGER PRIMARY KEY,
    name        TEXT    NOT NULL,
    -- The submitted sweep spec, as parsed (JSON).
    spec        TEXT    NOT NULL,
    -- JSON array of the varied dotted parameter names.
    varied      TEXT    NOT NULL,
    priority    INTEGER NOT NULL DEFAULT 0,
    case_count  INTEGER NOT NULL,
    created_at  REAL    NOT NULL
);

CREATE TABLE jobs (
    id             INTEGER PRIMARY KEY,
    sweep_id       INTEGER NOT NULL REFERENCES sweeps(id) ON DELETE CASCADE,
    -- Position of the case in its sweep's expansion, the point and replicate it stands for.
    idx            INTEGER NOT NULL,
    point          INTEGER NOT NULL,
    replicate      INTEGER NOT NULL,
    -- The full scene (JSON): `mudcrack run --scene` reproduces the case alone.
    scene          TEXT    NOT NULL,
    -- JSON object: the varied parameters' values of this case.
    params         TEXT    NOT NULL,
    scene_hash     TEXT    NOT NULL,
    engine_version TEXT    NOT NULL,
    seed           INTEGER NOT NULL,
    priority       INTEGER NOT NULL DEFAULT 0,
    status         TEXT    NOT NULL DEFAULT 'queued'
                   CHECK (status IN ('queued', 'running', 'done', 'failed', 'cancelled')),
    attempts       INTEGER NOT NULL DEFAULT 0,
    max_attempts   INTEGER NOT NULL DEFAULT 3,
    -- Not claimable before this time (retry backoff).
    run_after      REAL    NOT NULL DEFAULT 0,
    lease_owner    TEXT,
    lease_expires  REAL,
    heartbeat_at   REAL,
    last_error     TEXT,
    progress       REAL    NOT NULL DEFAULT 0,
    -- Directory of the results, relative to the data directory (a reused case points at
    -- the directory of the case it reuses).
    result_dir     TEXT,
    reused_from    INTEGER REFERENCES jobs(id),
    -- JSON objects: case metrics and the run's cost (from summary.json).
    metrics        TEXT,
    cost           TEXT,
    created_at     REAL    NOT NULL,
    started_at     REAL,
    finished_at    REAL,
    UNIQUE (sweep_id, idx)
);

CREATE INDEX jobs_claim ON jobs (status, priority DESC, id);
CREATE INDEX jobs_hash ON jobs (scene_hash, status);
CREATE INDEX jobs_sweep ON jobs (sweep_id, status);
