//! Pure science shared by the table emulator, the IMU emulator and the navigation client.
//! No IO, no allocation on hot paths.
//!
//! - [`earth`]: WGS-84 ellipsoid, normal gravity (Somigliana with height term), Earth rate.
//! - [`rotation`]: rotations about axes, skew matrices, orthonormality checks.
//! - [`quadrature`]: Gauss–Legendre quadrature with node count chosen from the
//!   integrand's time scale, accurate to ~1e-15 relative on smooth pieces.
//! - [`units`]: degree conversions, used only at the edges.
//! - [`clock`]: sample index ↔ time in s and ns ([`clock::SampleClock`]).
//! - [`delays`]: the per-axis delays of the two triads ([`delays::TriadDelays`]).
//!
//! Frames: `enu` is the local-level East-North-Up frame at the site, `body` the
//! instrument frame; a matrix named `nav_from_body` maps body components to ENU.

pub mod clock;
pub mod delays;
pub mod earth;
pub mod quadrature;
pub mod rotation;
pub mod units;

pub use nalgebra::{Matrix3, UnitQuaternion, Vector3};
