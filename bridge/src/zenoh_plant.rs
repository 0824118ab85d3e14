//! [`ZenohPlant`]: a controller's connection to an exposed plant with zenoh
//! alone (no iceoryx2, no shared memory): for hosts where shared memory is
//! not an option. Speaks the same keys and bytes as `vibroplant-bridge attach`.
//!
//! ```no_run
//! use std::time::Duration;
//! use vibroplant_bridge::zenoh_plant::ZenohPlant;
//!
//! # fn main() -> Result<(), Box<dyn core::error::Error>> {
//! // The rig's credentials (`vibroplant-bridge credentials`) from their default file.
//! let mut plant = ZenohPlant::connect("rig2", &["tcp/plant-host:7447".into()])?;
//! for tick in 0..1000 {
//!     plant.send_force_for_tick(tick, 100.0)?;
//!     let state = plant.state_of_tick(tick, Duration::from_secs(1))?;
//!     assert_eq!(state.tick, tick);
//! }
//! # Ok(())
//! # }
//! ```

use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, bounded};
use vibroplant_schemas::{ForceCommand, PlantState, flags, monotonic_ns};
use zenoh::Wait;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};

use crate::expose::queue_samples;
use crate::keys::BridgeKeys;
use crate::pump::STATE_QUEUE;
use crate::session::{self, SessionOptions};
use crate::stats::BridgeCounters;
use crate::wire::{encoding, from_bytes, to_bytes};

/// Why a [`ZenohPlant`] call failed.
#[derive(Debug, thiserror::Error)]
pub enum ZenohPlantError {
    /// Opening the session or declaring on it failed.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// No state of the awaited tick within the timeout.
    #[error("no state of tick {tick} within {timeout:?}")]
    Timeout {
        /// The tick waited for.
        tick: u64,
        /// The timeout.
        timeout: Duration,
    },
}

/// A lockstep or real-time controller's zenoh connection to `vibroplant-bridge expose`.
#[derive(Debug)]
pub struct ZenohPlant {
    keys: BridgeKeys,
    force: Publisher<'static>,
    states: Receiver<PlantState>,
    counters: Arc<BridgeCounters>,
    seq: u64,
    spin: bool,
    _state_sub: Subscriber<()>,
    _token: LivelinessToken,
    session: zenoh::Session,
}

impl ZenohPlant {
    /// Connects (zenoh client mode) to an expose bridge at `endpoints` with the rig's
    /// credentials in their default file
    /// ([`credentials::default_file`](crate::credentials::default_file)). Without them
    /// it is refused; for an expose bridge started with `--insecure-listener` open the
    /// session yourself ([`session::open`] with `insecure`) and use [`ZenohPlant::with_session`].
    pub fn connect(prefix: &str, endpoints: &[String]) -> Result<Self, ZenohPlantError> {
        let options = SessionOptions {
            connect: endpoints.to_vec(),
            credentials: crate::credentials::default_file()
                .ok()
                .map(crate::credentials::Credentials::new),
            ..SessionOptions::default()
        };
        Self::with_session(prefix, session::open(&options, "client").map_err(z)?)
    }

    /// Uses an open session (e.g. one from a `--zenoh-config` with TLS).
    pub fn with_session(prefix: &str, session: zenoh::Session) -> Result<Self, ZenohPlantError> {
        let keys = BridgeKeys::new(prefix);
        let counters = Arc::new(BridgeCounters::default());
        let (tx, states) = bounded(STATE_QUEUE);
        let state_sub = queue_samples(&session, &keys.state, tx, &counters).map_err(z)?;
        let force =
            session::sample_publisher(&session, keys.force.clone(), encoding::<ForceCommand>())
                .map_err(z)?;
        let token = session
            .liveliness()
            .declare_token(keys.controller_token(&session.zid().to_string()))
            .wait()
            .map_err(z)?;
        Ok(Self {
            keys,
            force,
            states,
            counters,
            seq: 0,
            spin: false,
            _state_sub: state_sub,
            _token: token,
            session,
        })
    }

    /// The keys in use.
    pub fn keys(&self) -> &BridgeKeys {
        &self.keys
    }

    /// BridgeCounters of refused or dropped states.
    pub fn counters(&self) -> &BridgeCounters {
        &self.counters
    }

    /// Sends `force_n` for tick `tick` (lockstep); returns its `seq`.
    pub fn send_force_for_tick(&mut self, tick: u64, force_n: f64) -> Result<u64, ZenohPlantError> {
        self.send(ForceCommand::new(self.seq + 1, monotonic_ns(), force_n).for_tick(tick))
    }

    /// Sends `force_n`, applied as soon as it arrives (real time).
    pub fn send_force(&mut self, force_n: f64) -> Result<u64, ZenohPlantError> {
        self.send(ForceCommand::new(self.seq + 1, monotonic_ns(), force_n))
    }

    fn send(&mut self, command: ForceCommand) -> Result<u64, ZenohPlantError> {
        self.force
            .put(to_bytes(&command).to_vec())
            .wait()
            .map_err(z)?;
        self.seq = command.seq;
        Ok(self.seq)
    }

    /// Waits by polling (one core busy, the lowest latency) instead of
    /// sleeping on the channel; default off.
    pub fn set_spin(&mut self, spin: bool) {
        self.spin = spin;
    }

    /// The next state in arrival order, or `None` after `timeout`.
    pub fn next_state(&self, timeout: Duration) -> Option<PlantState> {
        if !self.spin {
            return self.states.recv_timeout(timeout).ok();
        }
        let deadline = Instant::now() + timeout;
        loop {
            if let Ok(state) = self.states.try_recv() {
                return Some(state);
            }
            if Instant::now() >= deadline {
                return None;
            }
            core::hint::spin_loop();
        }
    }

    /// Waits for the state of `tick` (skipping older ones, paused or faulted samples).
    pub fn state_of_tick(
        &self,
        tick: u64,
        timeout: Duration,
    ) -> Result<PlantState, ZenohPlantError> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let state = self
                .next_state(left)
                .ok_or(ZenohPlantError::Timeout { tick, timeout })?;
            if state.tick >= tick && state.flags & (flags::PAUSED | flags::FAULTED) == 0 {
                return Ok(state);
            }
        }
    }

    /// The newest state the expose bridge forwarded (a `get` on the state key),
    /// `None` while its server has published none (a fresh lockstep server waits
    /// for tick 0) or after `timeout`. A lockstep controller that joins a server
    /// that already ran continues at its `tick + 1`: no state comes before a command.
    pub fn newest_state(&self, timeout: Duration) -> Result<Option<PlantState>, ZenohPlantError> {
        let replies = self
            .session
            .get(self.keys.state.clone())
            .timeout(timeout)
            .wait()
            .map_err(z)?;
        let mut newest = None;
        while let Ok(reply) = replies.recv() {
            if let Ok(sample) = reply.result() {
                match from_bytes::<PlantState>(&sample.payload().to_bytes()) {
                    Ok(state) => newest = Some(state),
                    Err(e) => self.counters.rejected(e),
                }
            }
        }
        Ok(newest)
    }

    /// Closes the session.
    pub fn close(self) {
        let _ = self.session.close().wait();
    }
}

fn z(e: impl core::fmt::Display) -> ZenohPlantError {
    ZenohPlantError::Zenoh(e.to_string())
}
