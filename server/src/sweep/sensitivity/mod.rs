//! Sensitivity studies: which factor drives a metric. [`design`] builds the points of a
//! `morris` or `sobol` sweep on the unit cube; [`indices`] turns the outputs of its cases
//! into indices with bootstrap intervals and a noise floor. Both are pure: the sweep spec
//! maps the unit cube onto its ranges (`crate::sweep`), and [`study`] reads a stored
//! sweep's cases into them for the API.

pub mod design;
pub mod indices;
pub mod study;
