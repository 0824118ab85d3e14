//! The samples of the 10 kHz loop: [`ForceCommand`] or [`VoltageCommand`] in,
//! [`PlantState`] and [`ServerStatus`] out.
//!
//! Every type is `#[repr(C)]`, built only from fixed-size integers and floats,
//! and carries explicit `_pad…` fields wherever the C layout would otherwise
//! insert padding, so C++ and Python peers can mirror it field for field.

use iceoryx2::prelude::ZeroCopySend;

/// Version of the wire contract; every sample carries it in `schema_version`.
///
/// Bump it whenever a field is added, removed, moved or changes meaning.
/// Receivers drop samples whose version differs from theirs.
pub const SCHEMA_VERSION: u32 = 2;

/// Indices of the three masses in the `[f64; 3]` arrays of [`PlantState`],
/// in the generalized coordinates x1, x2, x3 of eq. (7).
pub mod mass {
    /// x1: the tray (active mass `m_a`).
    pub const TRAY: usize = 0;
    /// x2: the frame (intermediate mass `m_n`).
    pub const FRAME: usize = 1;
    /// x3: the electromagnet armature (reactive mass `m_p`).
    pub const ARMATURE: usize = 2;
}

/// Bits of [`PlantState::flags`]. A bit describes the tick of the sample that
/// carries it; bits not listed here are reserved and sent as 0.
pub mod flags {
    /// No fresh [`ForceCommand`](crate::ForceCommand) was available for this
    /// tick: `force_applied_n` is the server's fallback and `applied_seq`
    /// names the older command it came from.
    pub const INPUT_STALE: u32 = 1 << 0;
    /// A command taken this tick was rejected and not applied (wrong
    /// `schema_version`, non-finite `force_n`, or a lockstep `target_tick` in
    /// the past or missing); the last valid force is held.
    pub const INPUT_REJECTED: u32 = 1 << 1;
    /// The commanded `force_n` exceeded the server's force limit and was
    /// clamped: `force_applied_n` is the clamped value.
    pub const INPUT_SATURATED: u32 = 1 << 2;
    /// This tick started one period or more after its deadline; ticks may
    /// have been missed, see `ServerStatus::missed_ticks`.
    pub const OVERRUN: u32 = 1 << 3;
    /// The server is faulted: the state is frozen and no force is applied
    /// until a RESET.
    pub const FAULTED: u32 = 1 << 4;
    /// The simulation is paused by the control plane: `tick` and
    /// `sim_time_s` do not advance.
    pub const PAUSED: u32 = 1 << 5;
    /// The controller was lost (its last valid command is older than
    /// `server.input_timeout_ms`, or its iceoryx2 node died or disconnected):
    /// the server applies `server.on_input_loss` (zero, hold or ramp) until a
    /// valid command arrives.
    pub const INPUT_LOST: u32 = 1 << 6;
    /// The plant was reset to its initial conditions on this tick
    /// (`tick` restarts at 0).
    pub const RESET: u32 = 1 << 7;
    /// Union of every bit defined above.
    pub const KNOWN: u32 = INPUT_STALE
        | INPUT_REJECTED
        | INPUT_SATURATED
        | OVERRUN
        | FAULTED
        | PAUSED
        | INPUT_LOST
        | RESET;
}

/// Values of [`ServerStatus::run_state`]. 0 is never sent.
pub mod run_state {
    /// The loop steps the plant every tick.
    pub const RUNNING: u32 = 1;
    /// The loop runs but the plant is frozen (control-plane PAUSE).
    pub const PAUSED: u32 = 2;
    /// The server detected a fault and froze the plant until a RESET.
    pub const FAULTED: u32 = 3;
    /// The server is shutting down; this is its last status.
    pub const STOPPING: u32 = 4;
}

/// One force command, controller → server, on the `force` service.
///
/// The server applies it as the input p(t) of eq. (7): −p on the frame and
/// +p on the armature (eqs. 4, 5).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("vibroplant::ForceCommand")]
pub struct ForceCommand {
    /// Wire contract version, [`SCHEMA_VERSION`]. Unit: none.
    pub schema_version: u32,
    /// Explicit padding, always 0. Unit: none.
    pub _pad0: u32,
    /// Sequence number chosen by the controller, increasing by one per
    /// command and starting at 1 (0 means "no command"). Unit: count.
    pub seq: u64,
    /// When the controller sent the command, `CLOCK_MONOTONIC`. Unit: ns.
    pub sent_at_ns: u64,
    /// The force p(t) of eq. (7). Unit: N.
    pub force_n: f64,
    /// Lockstep: the tick this command is meant for, or
    /// [`ForceCommand::NOT_LOCKSTEP`] when the server should apply it as soon
    /// as it arrives. Unit: tick.
    pub target_tick: u64,
}

/// `new`, `for_tick` and `is_lockstep` of a command to the server: its header, its
/// own field (`$payload`) and the tick it is for, the same in every command.
macro_rules! command_methods {
    ($(#[$new_doc:meta])* $payload:ident: $ty:ty) => {
        $(#[$new_doc])*
        pub const fn new(seq: u64, sent_at_ns: u64, $payload: $ty) -> Self {
            Self {
                schema_version: SCHEMA_VERSION,
                _pad0: 0,
                seq,
                sent_at_ns,
                $payload,
                target_tick: ForceCommand::NOT_LOCKSTEP,
            }
        }

        /// The same command, bound to `target_tick`: for lockstep operation (or, in
        /// real time, sent ahead for that tick).
        pub const fn for_tick(mut self, target_tick: u64) -> Self {
            self.target_tick = target_tick;
            self
        }

        /// Whether the command is bound to a tick (lockstep, or sent ahead in real
        /// time).
        pub const fn is_lockstep(&self) -> bool {
            self.target_tick != ForceCommand::NOT_LOCKSTEP
        }
    };
}

const _: () = assert!(size_of::<ForceCommand>() == 40);
const _: () = assert!(align_of::<ForceCommand>() == 8);

impl ForceCommand {
    /// The `target_tick` sentinel meaning "not lockstep": apply on arrival.
    pub const NOT_LOCKSTEP: u64 = u64::MAX;

    command_methods! {
        /// A free-running (not lockstep) command of `force_n` newtons.
        force_n: f64
    }
}

impl Default for ForceCommand {
    /// Sequence 0 ("no command"), zero force, not lockstep.
    fn default() -> Self {
        Self::new(0, 0, 0.0)
    }
}

/// Coil voltages for an electromagnet plant (`exciter.kind = electromagnet`,
/// `excitation.source = external`), controller → server, on the `voltage` service.
///
/// Applied like a [`ForceCommand`] (same lockstep, watchdog, rejection and
/// saturation rules, the limit being `exciter.max_voltage_v`), held over the tick.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("vibroplant::VoltageCommand")]
pub struct VoltageCommand {
    /// Wire contract version, [`SCHEMA_VERSION`]. Unit: none.
    pub schema_version: u32,
    /// Explicit padding, always 0. Unit: none.
    pub _pad0: u32,
    /// Sequence number, as [`ForceCommand::seq`]. Unit: count.
    pub seq: u64,
    /// When the controller sent the command, `CLOCK_MONOTONIC`. Unit: ns.
    pub sent_at_ns: u64,
    /// Coil voltages of magnet groups A (pulls the armature towards +x) and B. Unit: V.
    pub voltage_v: [f64; 2],
    /// Lockstep tick, or [`ForceCommand::NOT_LOCKSTEP`]. Unit: tick.
    pub target_tick: u64,
}

const _: () = assert!(size_of::<VoltageCommand>() == 48);
const _: () = assert!(align_of::<VoltageCommand>() == 8);

impl VoltageCommand {
    command_methods! {
        /// A free-running (not lockstep) command of `voltage_v` volts.
        voltage_v: [f64; 2]
    }
}

impl Default for VoltageCommand {
    fn default() -> Self {
        Self::new(0, 0, [0.0; 2])
    }
}

/// The plant after one tick, server → controllers, on the `state` service.
///
/// Arrays are indexed by [`mass`]: tray, frame, armature.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("vibroplant::PlantState")]
pub struct PlantState {
    /// Wire contract version, [`SCHEMA_VERSION`]. Unit: none.
    pub schema_version: u32,
    /// Bitfield of [`flags`] describing this tick. Unit: bits.
    pub flags: u32,
    /// Step index since the last reset; `sim_time_s = tick · dt`. Unit: tick.
    pub tick: u64,
    /// Simulated time since the last reset. Unit: s.
    pub sim_time_s: f64,
    /// Displacements x1, x2, x3 (tray, frame, armature). Unit: m.
    pub x_m: [f64; 3],
    /// Velocities (tray, frame, armature). Unit: m/s.
    pub v_m_s: [f64; 3],
    /// Accelerations (tray, frame, armature). Unit: m/s².
    pub a_m_s2: [f64; 3],
    /// The force p(t) actually applied during this tick, after fallback and
    /// clamping. Unit: N.
    pub force_applied_n: f64,
    /// `seq` of the command `force_applied_n` came from; 0 if none. Unit: count.
    pub applied_seq: u64,
    /// `sent_at_ns` of that command, `CLOCK_MONOTONIC`; 0 if none. Unit: ns.
    pub applied_sent_at_ns: u64,
    /// When the server published this sample, `CLOCK_MONOTONIC`. Unit: ns.
    pub published_at_ns: u64,
    /// Electromagnet plant (0 otherwise): coil voltages applied from this tick,
    /// groups A, B. Unit: V.
    pub coil_voltage_v: [f64; 2],
    /// Coil currents at this tick, groups A, B. Unit: A.
    pub coil_current_a: [f64; 2],
    /// Flux linkages of the magnet groups. Unit: Wb.
    pub flux_linkage_wb: [f64; 2],
    /// Air gaps `δ0 ∓ (x3 − x2)`. Unit: m.
    pub gap_m: [f64; 2],
    /// Tray accelerometer output (`sensors.accel_v_per_g`, range, noise); sent
    /// for every plant. Unit: V.
    pub accel_sensor_v: f64,
    /// Coil currents as the current sensors read them (with their noise). Unit: A.
    pub coil_current_sensed_a: [f64; 2],
}

const _: () = assert!(size_of::<PlantState>() == 216);
const _: () = assert!(align_of::<PlantState>() == 8);

impl Default for PlantState {
    /// The plant at rest at tick 0, no flags, no command applied.
    fn default() -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            flags: 0,
            tick: 0,
            sim_time_s: 0.0,
            x_m: [0.0; 3],
            v_m_s: [0.0; 3],
            a_m_s2: [0.0; 3],
            force_applied_n: 0.0,
            applied_seq: 0,
            applied_sent_at_ns: 0,
            published_at_ns: 0,
            coil_voltage_v: [0.0; 2],
            coil_current_a: [0.0; 2],
            flux_linkage_wb: [0.0; 2],
            gap_m: [0.0; 2],
            accel_sensor_v: 0.0,
            coil_current_sensed_a: [0.0; 2],
        }
    }
}

/// Health and timing of the server, on the `status` service (a few times
/// per second). Counters count since server start; percentiles cover the
/// server's current reporting window.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("vibroplant::ServerStatus")]
pub struct ServerStatus {
    /// Wire contract version, [`SCHEMA_VERSION`]. Unit: none.
    pub schema_version: u32,
    /// One of [`run_state`]. Unit: enum.
    pub run_state: u32,
    /// Ticks stepped. Unit: count.
    pub ticks: u64,
    /// Ticks that started one period or more after their deadline. Unit: count.
    pub overruns: u64,
    /// Periods skipped entirely because of overruns. Unit: count.
    pub missed_ticks: u64,
    /// Commands rejected (see [`flags::INPUT_REJECTED`]). Unit: count.
    pub rejected_inputs: u64,
    /// Commands clamped (see [`flags::INPUT_SATURATED`]). Unit: count.
    pub saturated_inputs: u64,
    /// Times the controller was lost (see [`flags::INPUT_LOST`]). Unit: count.
    pub input_loss_events: u64,
    /// Tick samples and events the telemetry thread never got (the loop does
    /// not wait for it). Unit: count.
    pub telemetry_drops: u64,
    /// Force publishers currently connected. Unit: count.
    pub connected_controllers: u32,
    /// Explicit padding, always 0. Unit: none.
    pub _pad0: u32,
    /// Wake-up lateness (actual − scheduled tick start), median. Unit: ns.
    pub lateness_p50_ns: u64,
    /// Wake-up lateness, 99th percentile. Unit: ns.
    pub lateness_p99_ns: u64,
    /// Wake-up lateness, 99.9th percentile. Unit: ns.
    pub lateness_p999_ns: u64,
    /// Wake-up lateness, maximum. Unit: ns.
    pub lateness_max_ns: u64,
    /// Duration of one tick's work (read, step, publish), median. Unit: ns.
    pub step_p50_ns: u64,
    /// Duration of one tick's work, 99th percentile. Unit: ns.
    pub step_p99_ns: u64,
    /// Duration of one tick's work, maximum. Unit: ns.
    pub step_max_ns: u64,
    /// Measured interval between tick starts, median. Unit: ns.
    pub period_p50_ns: u64,
    /// Measured interval between tick starts, 99th percentile. Unit: ns.
    pub period_p99_ns: u64,
    /// Age of the applied command at apply time
    /// (apply time − `sent_at_ns`), median. Unit: ns.
    pub input_age_p50_ns: u64,
    /// Age of the applied command at apply time, 99th percentile. Unit: ns.
    pub input_age_p99_ns: u64,
    /// When the server published this sample, `CLOCK_MONOTONIC`. Unit: ns.
    pub published_at_ns: u64,
    /// Simulated time at publication. Unit: s.
    pub sim_time_s: f64,
    /// Execution-time monitor (TET): one tick's computation time, wake-up to
    /// the end of the hand-off (the `state_event` notification included),
    /// median. Unit: ns.
    pub compute_p50_ns: u64,
    /// Computation time per tick, 99th percentile. Unit: ns.
    pub compute_p99_ns: u64,
    /// Computation time per tick, maximum. Unit: ns.
    pub compute_max_ns: u64,
    /// The `state_event` notification's part of the computation time
    /// (a system call when a listener waits), median. Unit: ns.
    pub notify_p50_ns: u64,
    /// The notification's part of the computation time, 99th percentile.
    /// Unit: ns.
    pub notify_p99_ns: u64,
    /// Idle time per tick (end of one tick's hand-off to the next wake-up),
    /// median. Unit: ns.
    pub idle_p50_ns: u64,
    /// Idle time per tick, minimum (the tightest headroom). Unit: ns.
    pub idle_min_ns: u64,
    /// Real step size (interval between tick starts), maximum; its median
    /// and 99th percentile are `period_p50_ns` and `period_p99_ns`. Unit: ns.
    pub period_max_ns: u64,
}

const _: () = assert!(size_of::<ServerStatus>() == 240);
const _: () = assert!(align_of::<ServerStatus>() == 8);

impl Default for ServerStatus {
    /// All counters and percentiles 0, `run_state` [`run_state::RUNNING`].
    fn default() -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            run_state: run_state::RUNNING,
            ticks: 0,
            overruns: 0,
            missed_ticks: 0,
            rejected_inputs: 0,
            saturated_inputs: 0,
            input_loss_events: 0,
            telemetry_drops: 0,
            connected_controllers: 0,
            _pad0: 0,
            lateness_p50_ns: 0,
            lateness_p99_ns: 0,
            lateness_p999_ns: 0,
            lateness_max_ns: 0,
            step_p50_ns: 0,
            step_p99_ns: 0,
            step_max_ns: 0,
            period_p50_ns: 0,
            period_p99_ns: 0,
            input_age_p50_ns: 0,
            input_age_p99_ns: 0,
            published_at_ns: 0,
            sim_time_s: 0.0,
            compute_p50_ns: 0,
            compute_p99_ns: 0,
            compute_max_ns: 0,
            notify_p50_ns: 0,
            notify_p99_ns: 0,
            idle_p50_ns: 0,
            idle_min_ns: 0,
            period_max_ns: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flag_bits_are_distinct_and_known() {
        let all = [
            flags::INPUT_STALE,
            flags::INPUT_REJECTED,
            flags::INPUT_SATURATED,
            flags::OVERRUN,
            flags::FAULTED,
            flags::PAUSED,
            flags::INPUT_LOST,
            flags::RESET,
        ];
        let mut union = 0;
        for bit in all {
            assert_eq!(bit.count_ones(), 1);
            assert_eq!(union & bit, 0, "bit {bit:#x} used twice");
            union |= bit;
        }
        assert_eq!(union, flags::KNOWN);
    }

    #[test]
    fn force_command_defaults_to_not_lockstep() {
        let cmd = ForceCommand::new(7, 123, -2.5);
        assert_eq!(cmd.schema_version, SCHEMA_VERSION);
        assert!(!cmd.is_lockstep());
        let cmd = cmd.for_tick(42);
        assert!(cmd.is_lockstep());
        assert_eq!(cmd.target_tick, 42);
        assert_eq!(ForceCommand::default().seq, 0);
    }

    #[test]
    fn defaults_carry_schema_version() {
        assert_eq!(PlantState::default().schema_version, SCHEMA_VERSION);
        assert_eq!(ServerStatus::default().schema_version, SCHEMA_VERSION);
    }
}
