//! vibroplant: a deterministic real-time plant server for hardware-in-the-loop
//! rigs — the three-mass vibratory conveyer of Korendiy et al., integrated
//! exactly at 10 kHz and served over zero-copy iceoryx2.
//!
//! This facade re-exports the types most programs need, flat; the member crates
//! are here too for the rest: [`plant`] (physics, no I/O), [`schemas`] (the wire
//! contract), [`server`] (the real-time server), [`client`] (controllers, the
//! monitor, the control plane). `docs/architecture.md` says which owns what.
//!
//! ```
//! use vibroplant::{Config, PlantState, Rig};
//!
//! // The server's default configuration: the paper's plant under P sin ωt.
//! let config = Config::default();
//! let mut rig = Rig::new(&config.physics()).unwrap();
//! let ticks: Vec<_> = (0..3).map(|_| rig.step(0.0)).collect();
//!
//! // Tick k: the state at t_k and the force applied over [t_k, t_{k+1}).
//! assert_eq!(ticks[0].x_m, [0.0; 3]);
//! assert_eq!(ticks[2].t_s, 2.0 * config.integration.dt_s);
//! assert!(ticks[2].force_n > 0.0);
//!
//! // The wire sample a controller receives for the same tick.
//! let state = PlantState { tick: ticks[2].tick, x_m: ticks[2].x_m, ..PlantState::default() };
//! assert_eq!(state.tick, 2);
//! ```

pub use vibroplant_client as client;
pub use vibroplant_plant as plant;
pub use vibroplant_schemas as schemas;
pub use vibroplant_server as server;

pub use vibroplant_client::{ClientError, PlantClient, RoundTrip, WaitMode};
pub use vibroplant_plant::{
    ExciterConfig, ExciterKind, Integrator, MassState, Model, PlantConfig, PlantParams, Rig,
    SensorConfig, Source, Stepper, Tick,
};
pub use vibroplant_schemas::{
    ControlRequest, ControlResponse, ForceCommand, PlantState, SCHEMA_VERSION, ServerStatus,
    ServiceNames, VoltageCommand, flags,
};
pub use vibroplant_server::config::Config;
