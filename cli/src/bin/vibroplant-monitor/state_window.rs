//! [`StateWindow`]: the states of the last `--window-s` of simulated time and the
//! statistics a [`Snapshot`] shows of them (amplitudes, the drive's lock-in, force,
//! latency, flags).

use std::collections::VecDeque;

use vibroplant_client::{PlantState, RoundTrip, ServerStatus, flags};
use vibroplant_plant::lockin::DriveLockIn;

use crate::snapshot::{
    FLAG_NAMES, FlagView, ForceView, LatencyView, MassView, Snapshot, StatusView,
};

/// The states of the current window and the newest status.
pub struct StateWindow {
    window_s: f64,
    states: VecDeque<PlantState>,
    missed: VecDeque<(f64, u64)>,
    pub status: Option<ServerStatus>,
    /// What the view says instead of the last status's `run_state` when the server
    /// went quiet (`stale`) or is known to be gone (`gone`).
    pub liveness: Option<&'static str>,
}

impl StateWindow {
    pub fn new(window_s: f64) -> Self {
        Self {
            window_s,
            states: VecDeque::with_capacity((window_s * 10_500.0) as usize + 16),
            missed: VecDeque::new(),
            status: None,
            liveness: None,
        }
    }

    pub fn push(&mut self, state: PlantState) {
        if let Some(last) = self.states.back() {
            if state.tick < last.tick || state.flags & flags::RESET != 0 {
                self.states.clear();
                self.missed.clear();
            } else if state.tick > last.tick + 1 {
                self.missed
                    .push_back((state.sim_time_s, state.tick - last.tick - 1));
            }
        }
        let from = state.sim_time_s - self.window_s;
        self.states.push_back(state);
        while self.states.front().is_some_and(|s| s.sim_time_s <= from) {
            self.states.pop_front();
        }
        while self.missed.front().is_some_and(|(t, _)| *t <= from) {
            self.missed.pop_front();
        }
    }

    pub fn snapshot(&self, prefix: &str) -> Snapshot {
        let states = &self.states;
        let n = states.len();
        let force = states.back().map(|last| {
            let mut peak: f64 = 0.0;
            let mut square = 0.0;
            let mut crossings = Vec::new();
            let mut previous: Option<&PlantState> = None;
            for s in states {
                peak = peak.max(s.force_applied_n.abs());
                square += s.force_applied_n * s.force_applied_n;
                if let Some(p) = previous
                    && p.force_applied_n < 0.0
                    && s.force_applied_n >= 0.0
                {
                    let frac = -p.force_applied_n / (s.force_applied_n - p.force_applied_n);
                    crossings.push(p.sim_time_s + frac * (s.sim_time_s - p.sim_time_s));
                }
                previous = Some(s);
            }
            let frequency_hz = match (crossings.first(), crossings.last()) {
                (Some(a), Some(b)) if crossings.len() >= 2 && b > a => {
                    Some((crossings.len() - 1) as f64 / (b - a))
                }
                _ => None,
            };
            ForceView {
                peak_n: peak,
                rms_n: (square / n as f64).sqrt(),
                frequency_hz,
                last_n: last.force_applied_n,
            }
        });
        // The drive frequency is the force's: the same lock-in as the server's status line.
        let drive = force.and_then(|f| f.frequency_hz).and_then(|hz| {
            let mut lockin = DriveLockIn::new(std::f64::consts::TAU * hz);
            for s in states {
                lockin.push(s.sim_time_s, s.x_m);
            }
            lockin.components()
        });
        let mass = |i: usize| {
            let last = states.back()?;
            let at_drive = drive.map(|d| d[i]);
            let (mut lo, mut hi, mut sum) = (f64::INFINITY, f64::NEG_INFINITY, 0.0);
            for s in states {
                lo = lo.min(s.x_m[i]);
                hi = hi.max(s.x_m[i]);
                sum += s.x_m[i];
            }
            Some(MassView {
                half_peak_to_peak_m: 0.5 * (hi - lo),
                mean_m: sum / n as f64,
                x_m: last.x_m[i],
                v_m_s: last.v_m_s[i],
                drive_amplitude_m: at_drive.map(|d| d.amplitude_m),
                drive_phase_rad: at_drive.map(|d| d.phase_rad),
                drift_m_s: at_drive.map(|d| d.drift_m_s),
            })
        };
        let mut latency = RoundTrip::new();
        let mut flag_view = FlagView::default();
        for s in states {
            // Command → state publication, one value per command.
            latency.record_at(s, s.published_at_ns);
            flag_view.add(s.flags);
        }
        let l = latency.summary();
        let current_flags = states
            .back()
            .map(|s| {
                FLAG_NAMES
                    .iter()
                    .filter(|(bit, _)| s.flags & bit != 0)
                    .map(|(_, name)| *name)
                    .collect()
            })
            .unwrap_or_default();
        Snapshot {
            prefix: prefix.to_owned(),
            window_s: self.window_s,
            states: n as u64,
            missed_by_monitor: self.missed.iter().map(|(_, m)| m).sum(),
            first_tick: states.front().map(|s| s.tick),
            last_tick: states.back().map(|s| s.tick),
            sim_time_s: states.back().map(|s| s.sim_time_s),
            tray: mass(0),
            frame: mass(1),
            armature: mass(2),
            force,
            latency: LatencyView {
                count: l.count,
                p50_ns: l.p50_ns,
                p99_ns: l.p99_ns,
                max_ns: l.max_ns,
            },
            flags: flag_view,
            current_flags,
            status: self.status.as_ref().map(|s| {
                let mut view = StatusView::new(s, vibroplant_client::monotonic_ns());
                if let Some(liveness) = self.liveness {
                    view.run_state = liveness;
                }
                view
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(tick: u64, x1: f64, force: f64) -> PlantState {
        PlantState {
            tick,
            sim_time_s: tick as f64 * 1e-4,
            x_m: [x1, 0.0, 0.0],
            force_applied_n: force,
            ..PlantState::default()
        }
    }

    /// The snapshot of a 1 s window fed ticks `0..ticks`, each `state_at(k, t_k)`.
    fn snapshot_of(ticks: u64, state_at: impl Fn(u64, f64) -> PlantState) -> Snapshot {
        let mut window = StateWindow::new(1.0);
        for k in 0..ticks {
            window.push(state_at(k, k as f64 * 1e-4));
        }
        window.snapshot("p")
    }

    #[test]
    fn window_keeps_the_last_second_and_measures_it() {
        let w = 314.0;
        let s = snapshot_of(30_000, |k, t| {
            let amplitude = if t < 2.0 { 5e-3 } else { 7e-4 };
            state(k, amplitude * (w * t).sin(), 480.0 * (w * t).sin())
        });
        assert_eq!(s.states, 10_000);
        assert_eq!((s.first_tick, s.last_tick), (Some(20_000), Some(29_999)));
        let tray = s.tray.unwrap();
        assert!(
            (tray.half_peak_to_peak_m / 7e-4 - 1.0).abs() < 1e-3,
            "{tray:?}"
        );
        let force = s.force.unwrap();
        let hz = force.frequency_hz.unwrap();
        assert!(
            (hz / (w / std::f64::consts::TAU) - 1.0).abs() < 1e-3,
            "{hz}"
        );
        assert!((force.peak_n / 480.0 - 1.0).abs() < 1e-3);
        assert_eq!(s.missed_by_monitor, 0);
        // The lock-in at the force's frequency: the same 0.7 mm, in phase with it.
        let at_drive = tray.drive_amplitude_m.unwrap();
        assert!((at_drive / 7e-4 - 1.0).abs() < 1e-3, "{at_drive}");
        assert!(tray.drive_phase_rad.unwrap().abs() < 1e-2);
    }

    #[test]
    fn drive_amplitude_ignores_the_slow_mode_and_the_drift_that_peak_to_peak_includes() {
        // The paper plant from rest: 0.727 mm at ω on the tray plus 1.2 mm of the
        // 4.56 Hz mode; the armature 1.262 mm at ω on a 0.396 m/s drift.
        let w = 314.0;
        let s = snapshot_of(20_000, |k, t| {
            let mut s = state(
                k,
                0.727e-3 * (w * t).sin() + 1.2e-3 * (std::f64::consts::TAU * 4.556 * t).sin(),
                480.0 * (w * t).sin(),
            );
            s.x_m[2] = 1.262e-3 * (w * t + std::f64::consts::PI).sin() + 0.396 * t;
            s
        });
        let (tray, armature) = (s.tray.unwrap(), s.armature.unwrap());
        assert!(tray.half_peak_to_peak_m > 1.5e-3, "{tray:?}");
        let a = tray.drive_amplitude_m.unwrap();
        assert!((a / 0.727e-3 - 1.0).abs() < 0.02, "{a}");
        assert!(armature.half_peak_to_peak_m > 0.1, "{armature:?}");
        let a = armature.drive_amplitude_m.unwrap();
        assert!((a / 1.262e-3 - 1.0).abs() < 1e-3, "{a}");
        assert!((armature.drift_m_s.unwrap() / 0.396 - 1.0).abs() < 1e-6);
    }

    #[test]
    fn window_counts_gaps_and_restarts_on_reset() {
        let mut window = StateWindow::new(1.0);
        window.push(state(10, 0.0, 0.0));
        window.push(state(15, 0.0, 0.0));
        assert_eq!(window.snapshot("p").missed_by_monitor, 4);
        let mut reset = state(0, 0.0, 0.0);
        reset.flags = flags::RESET;
        window.push(reset);
        let s = window.snapshot("p");
        assert_eq!((s.states, s.missed_by_monitor), (1, 0));
        assert_eq!(s.current_flags, vec!["RESET"]);
    }
}
