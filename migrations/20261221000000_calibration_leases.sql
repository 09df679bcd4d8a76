-- Calibrations hold the same lease as cases (`queue::lease`): an expiry the worker renews,
-- so a calibration whose worker hangs goes back to the queue as a hung case does.
ALTER TABLE calibrations ADD COLUMN lease_expires REAL;
ALTER TABLE calibrations ADD COLUMN heartbeat_at REAL;
