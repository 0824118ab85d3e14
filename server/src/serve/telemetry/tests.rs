use super::*;

#[test]
fn stats_json_has_exactly_the_pinned_keys() {
    let stats = StatsJson {
        totals: Totals {
            ticks: 1,
            overruns: 2,
            missed_ticks: 3,
            rejected_inputs: 4,
            saturated_inputs: 5,
            input_loss_events: 6,
            telemetry_drops: 7,
            overflowed_commands: 8,
            orphaned_commands: 9,
        },
        lateness_ns: LatencySummary::default(),
        period_ns: LatencySummary::default(),
        step_ns: LatencySummary::default(),
        input_age_ns: LatencySummary::default(),
        compute_ns: LatencySummary::default(),
        idle_ns: LatencySummary::default(),
        inputs_ns: LatencySummary::default(),
        integrate_ns: LatencySummary::default(),
        publish_ns: LatencySummary::default(),
        notify_ns: LatencySummary::default(),
        handoff_ns: LatencySummary::default(),
        compute_without_notify_ns: LatencySummary::default(),
    };
    let json: serde_json::Value = serde_json::to_value(stats).unwrap();
    let keys: Vec<&str> = crate::object_keys(&json);
    let mut pinned = [
        "ticks",
        "overruns",
        "missed_ticks",
        "rejected_inputs",
        "saturated_inputs",
        "input_loss_events",
        "telemetry_drops",
        "lateness_ns",
        "period_ns",
        "step_ns",
        "input_age_ns",
        // Added by the execution-time monitor (issue 12); the keys above never change.
        "compute_ns",
        "idle_ns",
        "inputs_ns",
        "integrate_ns",
        "publish_ns",
        "notify_ns",
        "handoff_ns",
        // Added with the notification split (issue 12 item 4).
        "compute_without_notify_ns",
        // Added with the counts of commands dropped before the input's rules.
        "overflowed_commands",
        "orphaned_commands",
    ];
    let mut keys = keys.clone();
    keys.sort_unstable();
    pinned.sort_unstable();
    assert_eq!(keys, pinned);
    let summary_keys: Vec<&str> = json["lateness_ns"]
        .as_object()
        .unwrap()
        .keys()
        .map(|k| k.as_str())
        .collect();
    assert_eq!(summary_keys.len(), 7);
    for k in ["count", "min", "p50", "p90", "p99", "p999", "max"] {
        assert!(summary_keys.contains(&k), "{k}");
    }
}

#[test]
fn a_set_or_scheduled_drive_frequency_moves_the_lock_in() {
    assert_eq!(omega_in("excitation.omega_rad_s=300"), Some(300.0));
    assert_eq!(
        omega_in("t = 2 s: plant.m_a=70, excitation.omega_rad_s=305.5"),
        Some(305.5)
    );
    assert_eq!(omega_in("plant.m_a=70"), None);
    assert_eq!(omega_in("excitation.omega_rad_s=abc"), None);
}

#[test]
fn amplitude_is_half_the_peak_to_peak() {
    let mut w = AmplitudeWindow::new(314.0, 1e-4);
    assert!(w.amplitude_m().is_none());
    for x in [-1.0, 0.5, 3.0] {
        w.record(&TickSample {
            tick: 0,
            x_m: [x, 2.0 * x, 0.0],
            flags: flags::INPUT_STALE,
            measured: true,
            lateness_ns: None,
            period_ns: None,
            step_ns: 0,
            input_age_ns: None,
            phases: Default::default(),
        });
    }
    assert_eq!(w.amplitude_m(), Some([2.0, 4.0, 0.0]));
    assert_eq!(w.stale, 3);
}
