-- Calibrations of the bond laws (`POST /api/calibrations`): queued and run by the same
-- workers as the cases, one job each. A calibration runs many tensile tests, but it is one
-- unit of work: it holds its worker until it ends.

CREATE TABLE calibrations (
    id           INTEGER PRIMARY KEY,
    name         TEXT    NOT NULL,
    -- The submitted spec, as parsed (JSON): `calibration::CalibrationSpec`.
    spec         TEXT    NOT NULL,
    status       TEXT    NOT NULL DEFAULT 'queued'
                 CHECK (status IN ('queued', 'running', 'done', 'failed', 'cancelled')),
    -- The server run (`runs::ServerRun`) and worker running it: a calibration whose run has
    -- died goes back to the queue.
    lease_run    TEXT,
    lease_owner  TEXT,
    -- Rounds of tensile tests finished, for the progress bar.
    rounds       INTEGER NOT NULL DEFAULT 0,
    -- The engine's `Calibration` (JSON), when done, or failed with a best fit.
    result       TEXT,
    last_error   TEXT,
    created_at   REAL    NOT NULL,
    started_at   REAL,
    finished_at  REAL
);

CREATE INDEX calibrations_claim ON calibrations (status, id);
