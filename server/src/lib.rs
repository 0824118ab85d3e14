//! vibroplant plant core: the three-mass vibratory conveyer of Korendiy et al.
//! (model eq. 7, steady state eq. 9–11, design eq. 12–20), its exact fixed-step
//! integration, frequency analysis and the real-time plant server.

pub mod analysis;
pub mod config;
pub mod ctl;
pub mod design;
mod expm;
pub mod model;
pub mod params;
pub mod plot;
pub mod rt;
pub mod serve;
pub mod simulate;
pub mod stepper;
pub mod telemetry;
#[cfg(test)]
mod verification;
