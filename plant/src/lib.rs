//! The plant core of vibroplant: the three-mass vibratory conveyer of V. M. Korendiy,
//! O. Yu. Kachur, Yu. Ya. Novitskyi, V. A. Mazuryk and V. A. Sereda ("Substantiation
//! of parameters and modelling the operation of three-mass vibratory conveyer with
//! directed oscillations of the working element", Lviv Polytechnic National University):
//! tray `m_a` (x1), frame `m_n` (x2), reactive armature `m_p` (x3).
//!
//! Physics only — no I/O, no transport: the model of eq. (7) ([`model`]), its
//! exact fixed-step integration ([`Stepper`]), one tick under the sample
//! convention every output shares ([`Rig`], [`Tick`]), steady state and modes
//! (eq. 9–11, [`analysis`]), the design calculator (eq. 12–20, [`design`]) and
//! offline runs ([`simulate`]).
//!
//! ```
//! use vibroplant_plant::{PlantConfig, Rig, analysis};
//!
//! // The paper's plant under P sin ωt, damped: mu1 (2 % of the working mode)
//! // and mu_i3 (the isolators, which damp the 4.6 Hz tray+frame mode).
//! let mut config = PlantConfig::default();
//! config.plant.mu1 = 290.0;
//! config.plant.mu_i3 = 500.0;
//! let mut rig = Rig::new(&config).unwrap();
//! let omega = config.excitation.omega_rad_s;
//!
//! // Two seconds at 10 kHz; the tray's amplitude at ω by lock-in over the last
//! // ten drive periods.
//! let window = (10.0 * std::f64::consts::TAU / omega / config.integration.dt_s).round() as u64;
//! let (mut i, mut q) = (0.0, 0.0);
//! for _ in 0..20_000 {
//!     let tick = rig.step(0.0); // no external force: only the built-in sine
//!     if tick.tick >= 20_000 - window {
//!         i += tick.x_m[0] * (omega * tick.t_s).sin();
//!         q += tick.x_m[0] * (omega * tick.t_s).cos();
//!     }
//! }
//! let simulated_m = 2.0 / window as f64 * i.hypot(q);
//!
//! // The analytic steady state (eq. 9–11 with damping) agrees.
//! let steady = analysis::steady_state(&config.plant, 480.0, omega).unwrap();
//! assert!((simulated_m / steady.amplitude_m[0] - 1.0).abs() < 0.01);
//! assert!((steady.amplitude_m[0] * 1e3 - 0.544).abs() < 0.001); // mm
//! ```

pub mod analysis;
pub mod config;
pub mod conveying;
pub mod coupled;
pub mod design;
pub mod exciter;
mod expm;
pub mod lockin;
pub mod model;
pub mod params;
pub mod rig;
pub mod sensors;
pub mod simulate;
pub mod stepper;
pub mod stimulus;
#[cfg(test)]
mod verification;

pub use config::{ConfigError, Excitation, Integration, PlantConfig, Source};
pub use coupled::{CoilSample, Strike};
pub use exciter::{ExciterConfig, ExciterKind, Supply};
pub use model::{MassState, Model};
pub use params::{PlantParams, RangeError};
pub use rig::{CSV_HEADER, Rig, Tick};
pub use sensors::{Sensed, SensorConfig};
pub use stepper::{Integrator, Sine, Stepper};
pub use stimulus::{EstimatedPoint, Stimulus, StimulusForce, Sweep, estimate_response};
