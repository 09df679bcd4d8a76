//! Where a study runs its cases, and what their outputs say: the designs of sensitivity
//! studies on the unit cube ([`sampling`]: Morris trajectories, Saltelli's matrices from a
//! Sobol sequence), the indices their outputs give with bootstrap intervals and a noise floor
//! ([`indices`]), and the noisy root search of a target sweep ([`root_search`]). Nothing here
//! does I/O: the service maps the unit cube onto a sweep's ranges, runs the cases and hands
//! their metrics back. The one tie to the service is the search's `State`, which derives its
//! OpenAPI schema (`utoipa`) because the service's answers contain it.

pub mod indices;
pub mod root_search;
pub mod sampling;
