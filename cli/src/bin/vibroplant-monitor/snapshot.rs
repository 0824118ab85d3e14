//! [`Snapshot`]: what one window of states shows, the object `--json` prints (its
//! keys are pinned).

use serde::Serialize;
use vibroplant_client::{ServerStatus, flags};
use vibroplant_schemas::run_state;

/// What one window of states shows of one mass.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct MassView {
    /// Half the peak-to-peak displacement over the window. Unit: m.
    pub half_peak_to_peak_m: f64,
    /// Mean displacement over the window. Unit: m.
    pub mean_m: f64,
    /// Newest displacement. Unit: m.
    pub x_m: f64,
    /// Newest velocity. Unit: m/s.
    pub v_m_s: f64,
    /// Amplitude at the drive frequency (the lock-in of the server's status line, over
    /// the window's whole drive periods, drift removed); `None` without a drive
    /// frequency (fewer than two upward zero crossings of the force). Unit: m.
    pub drive_amplitude_m: Option<f64>,
    /// Phase of that component against `sin ωt`. Unit: rad.
    pub drive_phase_rad: Option<f64>,
    /// The linear drift removed with it. Unit: m/s.
    pub drift_m_s: Option<f64>,
}

/// The applied force over the window.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct ForceView {
    /// Largest |p|. Unit: N.
    pub peak_n: f64,
    /// Root mean square. Unit: N.
    pub rms_n: f64,
    /// From the upward zero crossings; `None` with fewer than two. Unit: Hz.
    pub frequency_hz: Option<f64>,
    /// Newest applied force. Unit: N.
    pub last_n: f64,
}

/// Command → state latency over the window, from the states' echo. Unit: ns.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct LatencyView {
    pub count: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
}

/// States of the window carrying each flag. Unit: count.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct FlagView {
    pub input_stale: u64,
    pub input_rejected: u64,
    pub input_saturated: u64,
    pub overrun: u64,
    pub faulted: u64,
    pub paused: u64,
    pub input_lost: u64,
    pub reset: u64,
}

pub const FLAG_NAMES: [(u32, &str); 8] = [
    (flags::INPUT_STALE, "INPUT_STALE"),
    (flags::INPUT_REJECTED, "INPUT_REJECTED"),
    (flags::INPUT_SATURATED, "INPUT_SATURATED"),
    (flags::OVERRUN, "OVERRUN"),
    (flags::FAULTED, "FAULTED"),
    (flags::PAUSED, "PAUSED"),
    (flags::INPUT_LOST, "INPUT_LOST"),
    (flags::RESET, "RESET"),
];

impl FlagView {
    pub fn add(&mut self, bits: u32) {
        let fields = [
            &mut self.input_stale,
            &mut self.input_rejected,
            &mut self.input_saturated,
            &mut self.overrun,
            &mut self.faulted,
            &mut self.paused,
            &mut self.input_lost,
            &mut self.reset,
        ];
        for ((bit, _), n) in FLAG_NAMES.iter().zip(fields) {
            *n += u64::from(bits & bit != 0);
        }
    }
}

/// The newest [`ServerStatus`], with `run_state` spelled out.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct StatusView {
    pub run_state: &'static str,
    pub sim_time_s: f64,
    pub ticks: u64,
    pub overruns: u64,
    pub missed_ticks: u64,
    pub rejected_inputs: u64,
    pub saturated_inputs: u64,
    pub input_loss_events: u64,
    pub telemetry_drops: u64,
    pub connected_controllers: u32,
    pub lateness_p50_ns: u64,
    pub lateness_p99_ns: u64,
    pub lateness_p999_ns: u64,
    pub lateness_max_ns: u64,
    pub step_p50_ns: u64,
    pub step_p99_ns: u64,
    pub step_max_ns: u64,
    pub period_p50_ns: u64,
    pub period_p99_ns: u64,
    pub input_age_p50_ns: u64,
    pub input_age_p99_ns: u64,
    /// The execution-time monitor: computation time per tick (TET), with the
    /// `state_event` notification's part of it, idle time, real step size.
    pub compute_p50_ns: u64,
    pub compute_p99_ns: u64,
    pub compute_max_ns: u64,
    pub notify_p50_ns: u64,
    pub notify_p99_ns: u64,
    pub idle_p50_ns: u64,
    pub idle_min_ns: u64,
    pub period_max_ns: u64,
    /// Age of this status when the snapshot was taken. Unit: ns.
    pub age_ns: u64,
}

fn run_state_name(state: u32) -> &'static str {
    match state {
        run_state::RUNNING => "running",
        run_state::PAUSED => "paused",
        run_state::FAULTED => "faulted",
        run_state::STOPPING => "stopping",
        _ => "unknown",
    }
}

impl StatusView {
    pub fn new(s: &ServerStatus, now_ns: u64) -> Self {
        Self {
            run_state: run_state_name(s.run_state),
            sim_time_s: s.sim_time_s,
            ticks: s.ticks,
            overruns: s.overruns,
            missed_ticks: s.missed_ticks,
            rejected_inputs: s.rejected_inputs,
            saturated_inputs: s.saturated_inputs,
            input_loss_events: s.input_loss_events,
            telemetry_drops: s.telemetry_drops,
            connected_controllers: s.connected_controllers,
            lateness_p50_ns: s.lateness_p50_ns,
            lateness_p99_ns: s.lateness_p99_ns,
            lateness_p999_ns: s.lateness_p999_ns,
            lateness_max_ns: s.lateness_max_ns,
            step_p50_ns: s.step_p50_ns,
            step_p99_ns: s.step_p99_ns,
            step_max_ns: s.step_max_ns,
            period_p50_ns: s.period_p50_ns,
            period_p99_ns: s.period_p99_ns,
            input_age_p50_ns: s.input_age_p50_ns,
            input_age_p99_ns: s.input_age_p99_ns,
            compute_p50_ns: s.compute_p50_ns,
            compute_p99_ns: s.compute_p99_ns,
            compute_max_ns: s.compute_max_ns,
            notify_p50_ns: s.notify_p50_ns,
            notify_p99_ns: s.notify_p99_ns,
            idle_p50_ns: s.idle_p50_ns,
            idle_min_ns: s.idle_min_ns,
            period_max_ns: s.period_max_ns,
            age_ns: now_ns.saturating_sub(s.published_at_ns),
        }
    }
}

/// One snapshot: what `--json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct Snapshot {
    pub prefix: String,
    /// The window asked for, simulated time. Unit: s.
    pub window_s: f64,
    /// States in the window. Unit: count.
    pub states: u64,
    /// Ticks the monitor did not see (it fell behind the server). Unit: count.
    pub missed_by_monitor: u64,
    pub first_tick: Option<u64>,
    pub last_tick: Option<u64>,
    /// Simulated time of the newest state. Unit: s.
    pub sim_time_s: Option<f64>,
    pub tray: Option<MassView>,
    pub frame: Option<MassView>,
    pub armature: Option<MassView>,
    pub force: Option<ForceView>,
    pub latency: LatencyView,
    pub flags: FlagView,
    /// Flags of the newest state, by name.
    pub current_flags: Vec<&'static str>,
    pub status: Option<StatusView>,
}
