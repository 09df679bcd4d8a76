//! Where queued cases run.

pub mod slurm;
