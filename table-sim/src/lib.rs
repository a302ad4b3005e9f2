//! Rate-table emulator library: the exact, analytic motion of a 1-, 2- or 3-axis rate
//! table at a site on the Earth, and the truth of the IMU mounted on it.
//!
//! - [`config`]: serde configuration (`[site]`, `[table]`, `[[plan.segment]]`), validated
//!   into typed values with errors naming the field, the segment and the limit.
//! - [`table`]: geometry (gimbal axes, mounting, lever arms) and the site's gravity.
//! - [`profile`]: closed-form one-axis motions (slews, rocking).
//! - [`plan`]: sequences of segments, checked against the table's limits.
//! - [`scenario`]: a whole scenario file as each process loads it.
//! - [`truth`]: angles, `nav_from_body`, absolute angular rate and its derivative, and the
//!   specific force at the measurement centre(s), at any time.
//!
//! No IO: the `table-sim` binary and the services use this library.

pub mod config;
pub mod error;
pub mod plan;
pub mod profile;
pub mod scenario;
pub mod service;
pub mod table;
pub mod truth;
pub mod wire;

pub use config::BenchConfig;
pub use error::TableError;
pub use plan::{Plan, Segment, SegmentKind};
pub use scenario::{Scenario, ScenarioError};
pub use table::{Site, Table};
pub use truth::{Kinematics, Truth};
