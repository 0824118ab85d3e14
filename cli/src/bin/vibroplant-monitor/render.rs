//! A [`Snapshot`] for a person (the text view) or for a script (JSON), on stdout.

use std::io::{IsTerminal, Write};

use crate::snapshot::{MassView, Snapshot};

fn mm(v: Option<&MassView>) -> String {
    v.map(|m| format!("{:9.4} mm", m.half_peak_to_peak_m * 1e3))
        .unwrap_or_else(|| "        - mm".into())
}

/// `each` of the tray, the frame and the armature, in that order.
fn per_mass(s: &Snapshot, each: impl Fn(Option<&MassView>) -> String) -> [String; 3] {
    [s.tray.as_ref(), s.frame.as_ref(), s.armature.as_ref()].map(each)
}

fn us(ns: u64) -> String {
    format!("{:.1} us", ns as f64 / 1e3)
}

fn render(s: &Snapshot) -> String {
    let mut out = String::new();
    let line = |out: &mut String, text: String| {
        out.push_str(&text);
        out.push('\n');
    };
    line(
        &mut out,
        format!(
            "vibroplant-monitor  prefix {}  sim time {}  states {} in the last {} s{}",
            s.prefix,
            s.sim_time_s
                .map(|t| format!("{t:.3} s"))
                .unwrap_or_else(|| "-".into()),
            s.states,
            s.window_s,
            if s.missed_by_monitor > 0 {
                format!("  ({} ticks missed by the monitor)", s.missed_by_monitor)
            } else {
                String::new()
            }
        ),
    );
    let [tray, frame, armature] = per_mass(s, mm);
    line(
        &mut out,
        format!("amplitude (half peak-to-peak)  tray {tray}  frame {frame}  armature {armature}"),
    );
    let [tray, frame, armature] = per_mass(s, |v| {
        v.and_then(|m| m.drive_amplitude_m)
            .map_or_else(|| "-".to_owned(), |a| format!("{:.3} mm", a * 1e3))
    });
    line(
        &mut out,
        format!(
            "amplitude at the drive frequency  tray {tray}  frame {frame}  armature {armature}  armature drift {}",
            s.armature
                .and_then(|m| m.drift_m_s)
                .map_or_else(|| "-".to_owned(), |d| format!("{d:.3} m/s"))
        ),
    );
    if let Some(f) = &s.force {
        line(
            &mut out,
            format!(
                "force  peak {:.1} N  rms {:.1} N  frequency {}  now {:+.1} N",
                f.peak_n,
                f.rms_n,
                f.frequency_hz
                    .map(|h| format!("{h:.3} Hz ({:.2} rad/s)", h * std::f64::consts::TAU))
                    .unwrap_or_else(|| "-".into()),
                f.last_n
            ),
        );
    }
    line(
        &mut out,
        if s.latency.count > 0 {
            format!(
                "command -> state  {} commands  p50 {}  p99 {}  max {}",
                s.latency.count,
                us(s.latency.p50_ns),
                us(s.latency.p99_ns),
                us(s.latency.max_ns)
            )
        } else {
            "command -> state  no commands applied in the window".into()
        },
    );
    let f = &s.flags;
    line(
        &mut out,
        format!(
            "flags in window  stale {}  rejected {}  saturated {}  overrun {}  faulted {}  paused {}  lost {}  reset {}   now [{}]",
            f.input_stale,
            f.input_rejected,
            f.input_saturated,
            f.overrun,
            f.faulted,
            f.paused,
            f.input_lost,
            f.reset,
            s.current_flags.join(" ")
        ),
    );
    match &s.status {
        Some(st) => {
            line(
                &mut out,
                format!(
                    "server {}  ticks {}  controllers {}  overruns {}  missed {}  rejected {}  saturated {}  input losses {}  telemetry drops {}",
                    st.run_state,
                    st.ticks,
                    st.connected_controllers,
                    st.overruns,
                    st.missed_ticks,
                    st.rejected_inputs,
                    st.saturated_inputs,
                    st.input_loss_events,
                    st.telemetry_drops
                ),
            );
            line(
                &mut out,
                format!(
                    "  lateness p50 {} p99 {} p99.9 {} max {}  step p50 {} p99 {} max {}",
                    us(st.lateness_p50_ns),
                    us(st.lateness_p99_ns),
                    us(st.lateness_p999_ns),
                    us(st.lateness_max_ns),
                    us(st.step_p50_ns),
                    us(st.step_p99_ns),
                    us(st.step_max_ns)
                ),
            );
            line(
                &mut out,
                format!(
                    "  period p50 {} p99 {}  input age p50 {} p99 {}  (status {:.0} ms old)",
                    us(st.period_p50_ns),
                    us(st.period_p99_ns),
                    us(st.input_age_p50_ns),
                    us(st.input_age_p99_ns),
                    st.age_ns as f64 / 1e6
                ),
            );
            line(
                &mut out,
                format!(
                    "  compute p50 {} p99 {} max {} (notify p50 {} p99 {})  idle p50 {} min {}  step size max {}",
                    us(st.compute_p50_ns),
                    us(st.compute_p99_ns),
                    us(st.compute_max_ns),
                    us(st.notify_p50_ns),
                    us(st.notify_p99_ns),
                    us(st.idle_p50_ns),
                    us(st.idle_min_ns),
                    us(st.period_max_ns)
                ),
            );
        }
        None => line(&mut out, "server status: none received yet".into()),
    }
    out
}

pub fn print_snapshot(s: &Snapshot, json: bool, live: bool) -> Result<(), String> {
    let mut stdout = std::io::stdout().lock();
    let result = if json {
        let text = if live {
            serde_json::to_string(s)
        } else {
            serde_json::to_string_pretty(s)
        }
        .map_err(|e| e.to_string())?;
        writeln!(stdout, "{text}")
    } else if live && std::io::stdout().is_terminal() {
        // Clear the screen and home the cursor.
        write!(stdout, "\x1b[2J\x1b[H{}", render(s))
    } else {
        writeln!(stdout, "{}", render(s))
    };
    result
        .and_then(|()| stdout.flush())
        .map_err(|e| format!("writing to stdout: {e}"))
}
