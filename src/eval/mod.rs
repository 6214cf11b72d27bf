//! Disparity metrics and the evaluation protocol of spec §19: EPE, bad-τ and KITTI D1 over a
//! valid set ([`metrics`]), and the per-dataset valid rules and aggregations ([`protocol`]).

pub mod downscale;
pub mod metrics;
pub mod protocol;

pub use metrics::{Counts, Metrics};
pub use protocol::{Aggregation, Protocol};
