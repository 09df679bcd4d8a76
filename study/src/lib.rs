//! The study tools of mudcrack, run by the `mudcrack` binary: `report` (docs/REPRODUCTION.md
//! from the collected studies), `fidelity` (speed against error of the numerics settings),
//! `bench` (the drying step's throughput). Their charts come from `mudcrack-charts`, which the
//! service's calibration plot shares.
//!
//! The service does not use this crate, and this crate does not depend on the service: the
//! binary that runs both passes in what the tools need of it (a packing store, where
//! fidelity's cases are kept).

pub mod bench;
pub mod fidelity;
pub mod radial;
pub mod report;
pub mod verify;
