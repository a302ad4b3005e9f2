//! Rate-table motion: the exact, analytic motion of a 1-, 2- or 3-axis rate
//! table at a site on the Earth, and the truth of the IMU mounted on it.
//!
//! - [`config`]: serde configuration (`[site]`, `[table]`, `[[plan.segment]]`), validated
//!   into typed values with errors naming the field, the segment and the limit.
//! - [`table`]: geometry (gimbal axes, mounting, lever arms) and the site's gravity.
//! - [`profile`]: closed-form one-axis motions (slews, rocking).
//! - [`plan`]: sequences of segments, checked against the table's limits.
//! - [`track`]: the motion as the encoders logged it (a spline residual from the plan).
//! - [`truth`]: angles, `nav_from_body`, absolute angular rate and its derivative, and the
//!   specific force at the measurement centre(s), at any time.
//!
//! - [`wire`]: conversions to and from the wire schema (`TryFrom` validates).
//!
//! Science only: no IO, no tokio, no zenoh. The `table-sim` service and every consumer
//! of the plan use it.

pub mod config;
pub mod control;
pub mod error;
pub mod plan;
pub mod profile;
pub mod table;
pub mod track;
pub mod truth;
pub mod wire;

pub use config::BenchConfig;
pub use error::TableError;
pub use plan::{Plan, Segment, SegmentKind};
pub use table::{Site, Table};
pub use truth::{Kinematics, Truth};
