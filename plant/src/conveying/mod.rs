//! The product on the tray: one representative point particle (stick, slide, flight)
//! on the tray's motion, with one-way coupling (the product does not load the masses;
//! the tray mass `m_a` includes its mean load). The model and its equations:
//! docs/conveying.md.
//!
//! [`Particle::step`] advances the particle over one tick of the tray's motion
//! ([`TrayTick`], from x1, ẋ1, ẍ1 at both ends): every phase is integrated in closed
//! form and every phase change (lift-off, landing, stick ↔ slide, a slide's stop) is
//! located inside the tick, so the result does not depend on the tick beyond the
//! tray's interpolation (O((ω dt)⁶)). [`KinematicRun`] runs it on an exact sine tray
//! and measures the mean conveying speed, the throw number and the regime.
//!
//! ```
//! use vibroplant_plant::conveying::{ConveyingConfig, KinematicRun, Regime};
//!
//! // 0.5 mm at 50 Hz, β = 25°: Γ ≈ 2.1, the product is thrown once a period.
//! let run = KinematicRun { amplitude_m: 0.5e-3, frequency_hz: 50.0, dt_s: 1e-4, settle_periods: 20, periods: 20 };
//! let point = run.run(&ConveyingConfig::default());
//! assert!((point.throw_number - 2.127).abs() < 1e-3);
//! assert_eq!(point.regime, Regime::Throw);
//! assert!(point.mean_speed_m_s > 0.05);
//! ```

mod config;
mod kinematic;
mod particle;
mod poly;
mod tray;

pub use config::{CONVEYING_KEYS, CONVEYING_SECTION, ConveyingConfig, Landing, MAX_FRICTION};
pub use kinematic::{
    ConveyingPoint, KinematicRun, LONG_FLIGHT_PERIODS, MIN_TICKS_PER_PERIOD, Regime, throw_number,
};
pub use particle::{Contact, G_M_S2, MAX_EVENTS_PER_TICK, Particle, Surface, TickPhases};
pub use poly::{Poly, first_crossing};
pub use tray::{TrayPoint, TrayTick};
