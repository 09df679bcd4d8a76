-- When a sweep was cancelled (`POST /api/sweeps/{id}/cancel`), unix seconds; NULL if never.
-- A target sweep cancelled between two points has no open case to cancel: this is what
-- keeps its driver from adding the next point anyway.
ALTER TABLE sweeps ADD COLUMN cancelled_at REAL;
