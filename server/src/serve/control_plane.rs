//! The control plane: `pause`, `resume`, `reset`, `set KEY=VALUE` and `status`, served
//! off the RT thread (iceoryx2 request–response on `<prefix>/control`, polled by the
//! supervisor) and applied by the loop at a tick boundary.
//!
//! Everything expensive happens here: a `set` is validated with the configuration's own
//! rules (same one-line messages) and discretized (the matrix exponential) before the
//! loop sees it. The loop receives plain data by value through a bounded channel
//! (`try_recv` once per tick) and acknowledges with the tick it applied the command at.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TrySendError};
use vibroplant_schemas::{ControlRequest, ControlResponse, SCHEMA_VERSION, op, run_state};

use super::channels::{Ack, Action, Command, LoopCounters, Retune};
use super::recorder::append_change;
use super::schedule::with_set;
use crate::config::Config;

/// How long a request waits for the loop to apply it.
const ACK_TIMEOUT: Duration = Duration::from_secs(1);

/// Answers control requests; owns the live configuration.
#[derive(Debug)]
pub(crate) struct ControlPlane {
    config: Config,
    commands: Sender<Command>,
    acks: Receiver<Ack>,
    next_id: u64,
    /// The running recording's `.meta.toml`: every applied `set` is appended there.
    record_meta: Option<PathBuf>,
    /// Why the recording no longer replays as a whole, if it does not.
    not_replayable: Option<String>,
}

impl ControlPlane {
    pub(crate) fn new(
        config: Config,
        commands: Sender<Command>,
        acks: Receiver<Ack>,
        record_meta: Option<PathBuf>,
    ) -> Self {
        Self {
            config,
            commands,
            acks,
            next_id: 1,
            record_meta,
            not_replayable: None,
        }
    }

    /// The answer to one request (blocks up to a second for the loop's acknowledgement).
    pub(crate) fn handle(
        &mut self,
        request: &ControlRequest,
        counters: &LoopCounters,
        controllers: u32,
    ) -> ControlResponse {
        if request.schema_version != SCHEMA_VERSION {
            return ControlResponse::failure(&format!(
                "schema_version {} refused: this server speaks {SCHEMA_VERSION}",
                request.schema_version
            ));
        }
        match request.op {
            op::PAUSE => self.command(Action::Pause, |tick| format!("paused at tick {tick}")),
            op::RESUME => self.command(Action::Resume, |tick| format!("resumed at tick {tick}")),
            op::RESET => {
                let recording = self.record_meta.is_some();
                let response = self.command(Action::Reset, |tick| {
                    let note = if recording {
                        format!(" (the recording's tick column restarts after tick {tick}: only the rows before replay)")
                    } else {
                        String::new()
                    };
                    format!("reset: the plant is at rest at tick 0{note}")
                });
                if recording && response.is_ok() && self.not_replayable.is_none() {
                    self.not_replayable = Some("the run was reset (ctl reset)".into());
                }
                response
            }
            op::SET => self.set(request),
            op::STATUS => ControlResponse::success(&status_line(
                counters,
                controllers,
                self.config.integration.dt_s,
            )),
            other => ControlResponse::failure(&format!(
                "unknown op {other}: expected PAUSE (1), RESUME (2), RESET (3), SET (4) or STATUS (5)"
            )),
        }
    }

    fn set(&mut self, request: &ControlRequest) -> ControlResponse {
        let (Ok(key), Ok(value)) = (request.key(), request.value()) else {
            return ControlResponse::failure("key and value must be UTF-8");
        };
        let (key, value) = (key.trim(), value.trim());
        if !(key.starts_with("plant.") || key.starts_with("excitation.")) {
            return ControlResponse::failure(&format!(
                "`{key}` cannot be set while running: only plant.* and excitation.* keys (server.* and integration.* need a restart)"
            ));
        }
        let config = match with_set(&self.config, key, value) {
            Ok(config) => config,
            Err(message) => return ControlResponse::failure(&message),
        };
        let retune = match Retune::new(&config) {
            Ok(retune) => retune.with_what(&format!("{key}={value}")),
            Err(e) => return ControlResponse::failure(&e.to_string()),
        };
        let meta = self.record_meta.clone();
        let physics = config.physics_sets();
        let response = self.command(Action::Retune(retune), |tick| {
            let what = format!("{key}={value}");
            let note = match meta.map(|m| append_change(&m, tick, &physics, &what)) {
                None => String::new(),
                Some(Ok(())) => " (added to the recording's .meta.toml: its replay applies it at this tick)".to_owned(),
                Some(Err(e)) => format!(
                    " (could not be added to the recording's .meta.toml: {e}; its replay will stop at this tick and say so)"
                ),
            };
            format!("{key} = {value} from tick {tick}{note}")
        });
        if response.is_ok() {
            if self.record_meta.is_some()
                && config.excitation.source != self.config.excitation.source
                && self.not_replayable.is_none()
            {
                self.not_replayable = Some(format!("excitation.source changed ({key} = {value})"));
            }
            self.config = config;
        }
        response
    }

    /// Why the recording does not replay as a whole, if it does not.
    pub(crate) fn not_replayable(&self) -> Option<&str> {
        self.not_replayable.as_deref()
    }

    /// Sends `action` to the loop and waits for it to be applied.
    fn command(&mut self, action: Action, done: impl FnOnce(u64) -> String) -> ControlResponse {
        let id = self.next_id;
        self.next_id += 1;
        match self.commands.try_send(Command { id, action }) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                return ControlResponse::failure("busy: earlier commands are not applied yet");
            }
            Err(TrySendError::Disconnected(_)) => {
                return ControlResponse::failure("the loop has stopped");
            }
        }
        let deadline = Instant::now() + ACK_TIMEOUT;
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            match self.acks.recv_timeout(left) {
                Ok(ack) if ack.id == id => return ControlResponse::success(&done(ack.tick)),
                Ok(_) => continue,
                Err(_) => break,
            }
        }
        ControlResponse::failure(
            "sent, but the loop did not apply it within 1 s (it applies at its next tick boundary)",
        )
    }
}

/// `running, tick 12345 (t = 1.2345 s), 1 controller, overruns 0, rejected 0, saturated 0, input losses 0, overflowed 0, orphaned 0`
pub(crate) fn status_line(counters: &LoopCounters, controllers: u32, dt_s: f64) -> String {
    use std::sync::atomic::Ordering::Relaxed;
    let state = match counters.run_state.load(Relaxed) {
        run_state::PAUSED => "paused",
        run_state::FAULTED => "FAULTED",
        run_state::STOPPING => "stopping",
        _ => "running",
    };
    let tick = counters.sim_tick.load(Relaxed);
    format!(
        "{state}, tick {tick} (t = {:.4} s), {controllers} controller(s), overruns {}, rejected {}, saturated {}, input losses {}, overflowed {}, orphaned {}",
        tick as f64 * dt_s,
        counters.overruns.load(Relaxed),
        counters.rejected_inputs.load(Relaxed),
        counters.saturated_inputs.load(Relaxed),
        counters.input_loss_events.load(Relaxed),
        counters.overflowed_commands.load(Relaxed),
        counters.orphaned_commands.load(Relaxed),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crossbeam_channel::bounded;

    fn plane() -> (ControlPlane, Receiver<Command>, Sender<Ack>) {
        let (commands, commands_rx) = bounded(super::super::channels::COMMAND_CAPACITY);
        let (acks_tx, acks) = bounded(super::super::channels::COMMAND_CAPACITY);
        (
            ControlPlane::new(Config::default(), commands, acks, None),
            commands_rx,
            acks_tx,
        )
    }

    #[test]
    fn an_invalid_set_is_refused_with_the_config_message_and_nothing_is_sent() {
        let (mut plane, commands, _acks) = plane();
        let counters = LoopCounters::new();
        for (key, value, expected) in [
            ("plant.m_a", "-3", "plant.m_a"),
            ("plant.nope", "1", "unknown key `plant.nope`"),
            ("server.rate_hz", "5000", "cannot be set while running"),
            ("excitation.source", "\"sideways\"", "excitation"),
        ] {
            let request = ControlRequest::set_config(key, value).unwrap();
            let response = plane.handle(&request, &counters, 0);
            assert!(!response.is_ok(), "{key}={value}");
            let message = response.message().unwrap();
            assert!(message.contains(expected), "{key}={value}: {message}");
        }
        assert!(commands.is_empty());
        assert_eq!(plane.config, Config::default());
    }

    #[test]
    fn a_valid_set_is_applied_when_the_loop_acknowledges_it() {
        let (mut plane, commands, acks) = plane();
        let loop_thread = std::thread::spawn(move || {
            let command = commands.recv().unwrap();
            assert!(matches!(command.action, Action::Retune(_)));
            acks.send(Ack {
                id: command.id,
                tick: 42,
            })
            .unwrap();
        });
        let request = ControlRequest::set_config("plant.m_a", "70").unwrap();
        let response = plane.handle(&request, &LoopCounters::new(), 0);
        loop_thread.join().unwrap();
        assert!(response.is_ok(), "{:?}", response.message());
        assert_eq!(response.message().unwrap(), "plant.m_a = 70 from tick 42");
        assert_eq!(plane.config.plant.m_a, 70.0);
    }

    #[test]
    fn a_foreign_schema_version_is_refused_naming_both() {
        let (mut plane, _commands, _acks) = plane();
        let mut request = ControlRequest::new(op::STATUS);
        request.schema_version = SCHEMA_VERSION + 1;
        let response = plane.handle(&request, &LoopCounters::new(), 0);
        let message = response.message().unwrap().to_owned();
        assert!(!response.is_ok());
        assert!(
            message.contains(&format!("{}", SCHEMA_VERSION + 1))
                && message.contains(&SCHEMA_VERSION.to_string()),
            "{message}"
        );
    }
}
