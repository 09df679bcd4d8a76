-- Attempts cut short by the death of the process (kill -9, a crash, the OOM killer, a power
-- loss, a Slurm node failure) are interruptions, not failures of the case: they give the case
-- back to the queue without using up `max_attempts`.

-- Every interruption of the case, for the record.
ALTER TABLE jobs ADD COLUMN interruptions INTEGER NOT NULL DEFAULT 0;
-- Interruptions since the case's last attempt that ended by itself: at the service's
-- `--max-interruptions` in a row the case is failed, as one that kills its process would
-- otherwise be retried for ever.
ALTER TABLE jobs ADD COLUMN interruptions_in_row INTEGER NOT NULL DEFAULT 0;
-- The server run (`runs::ServerRun`) whose worker holds the lease: a run that no longer
-- lives is known at once by its lock file, without waiting for the lease to expire.
ALTER TABLE jobs ADD COLUMN lease_run TEXT;
