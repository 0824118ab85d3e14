//! vibroplant plant core: the three-mass vibratory conveyer of Korendiy et al.
//! (model eq. 7, steady state eq. 9–11, design eq. 12–20), its exact fixed-step
//! integration, frequency analysis and the real-time plant server.

pub mod design;
pub mod plot;
pub mod rt;
pub mod telemetry;
pub mod model;
pub mod params;
pub mod stepper;
pub mod analysis;
pub mod config;
#[cfg(test)]
mod verification;
mod expm;
pub mod serve;
pub mod simulate;
