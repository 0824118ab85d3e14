//! The input's rules, one test each: validation, hold, loss, lockstep window.

use super::*;
use vibroplant_schemas::ForceCommand;

const MS: u64 = 1_000_000;

fn limits(on_loss: InputLossPolicy) -> InputLimits {
    InputLimits {
        uses_force: true,
        kind: InputKind::Force,
        max_force_n: 100.0,
        timeout_ns: 10 * MS,
        on_loss,
        ramp_ticks: 4,
    }
}

fn command(seq: u64, force_n: f64) -> ForceCommand {
    ForceCommand::new(seq, 1, force_n)
}

/// Runs `f` with an event sink and returns the events it produced.
fn events(f: impl FnOnce(&mut dyn FnMut(InputEvent))) -> Vec<InputEvent> {
    let mut out = Vec::new();
    f(&mut |e| out.push(e));
    out
}

#[test]
fn newest_valid_command_wins_and_is_held() {
    let mut input = Input::new(limits(InputLossPolicy::Zero));
    let mut sink = |_| {};
    input.offer(&command(1, 1.0), 7, 0, 0, &mut sink);
    input.offer(&command(2, 2.0), 7, 0, 0, &mut sink);
    let a = input.apply(MS, 0, &mut sink);
    assert_eq!((a.force_n, a.seq, a.flags), (2.0, 2, 0));
    assert_eq!(a.age_ns, Some(MS - 1));
    let a = input.apply(2 * MS, 1, &mut sink);
    assert_eq!((a.force_n, a.seq, a.flags), (2.0, 2, flags::INPUT_STALE));
}

#[test]
fn no_command_yet_is_stale_zero_and_not_a_loss() {
    let mut input = Input::new(limits(InputLossPolicy::Hold));
    let a = input.apply(100 * MS, 0, &mut |_| panic!("no event expected"));
    assert_eq!((a.force_n, a.flags, a.seq), (0.0, flags::INPUT_STALE, 0));
    assert_eq!(input.counts().loss_events, 0);
}

#[test]
fn non_finite_and_wrong_version_are_rejected_and_the_last_valid_held() {
    let mut input = Input::new(limits(InputLossPolicy::Zero));
    let mut sink = |_| {};
    input.offer(&command(1, 5.0), 7, 0, 0, &mut sink);
    input.apply(0, 0, &mut sink);
    let mut wrong = command(3, 9.0);
    wrong.schema_version = SCHEMA_VERSION + 1;
    let got = events(|sink| {
        let mut sink = |e| sink(e);
        input.offer(&command(2, f64::NAN), 7, 0, 1, &mut sink);
        input.offer(&command(2, f64::INFINITY), 7, 0, 1, &mut sink);
        input.offer(&command(2, f64::NEG_INFINITY), 7, 0, 1, &mut sink);
        input.offer(&wrong, 7, 0, 1, &mut sink);
    });
    assert_eq!(got.len(), 4);
    assert!(matches!(
        got[3],
        InputEvent::Rejected {
            rejection: Rejection::SchemaVersion { got },
            ..
        } if got == SCHEMA_VERSION + 1
    ));
    let a = input.apply(0, 1, &mut sink);
    assert_eq!(a.force_n, 5.0);
    assert_eq!(a.flags, flags::INPUT_REJECTED | flags::INPUT_STALE);
    assert_eq!(input.counts().rejected, 4);
    // The flag describes one tick only.
    assert_eq!(input.apply(0, 2, &mut sink).flags, flags::INPUT_STALE);
}

#[test]
fn huge_force_is_saturated_and_flagged_while_held() {
    let mut input = Input::new(limits(InputLossPolicy::Zero));
    let mut sink = |_| {};
    input.offer(&command(1, -1e300), 7, 0, 0, &mut sink);
    let a = input.apply(0, 0, &mut sink);
    assert_eq!((a.force_n, a.flags), (-100.0, flags::INPUT_SATURATED));
    let a = input.apply(0, 1, &mut sink);
    assert_eq!(a.flags, flags::INPUT_SATURATED | flags::INPUT_STALE);
    assert_eq!(input.counts().saturated, 1);
}

#[test]
fn silence_past_the_timeout_is_one_loss_event_and_a_new_command_recovers() {
    let mut input = Input::new(limits(InputLossPolicy::Zero));
    let mut sink = |_| {};
    input.offer(&command(1, 5.0), 7, 0, 0, &mut sink);
    assert_eq!(input.apply(10 * MS, 100, &mut sink).force_n, 5.0);
    let got = events(|sink| {
        let a = input.apply(10 * MS + 1, 101, &mut |e| sink(e));
        assert_eq!(a.force_n, 0.0);
        assert_eq!(a.flags, flags::INPUT_STALE | flags::INPUT_LOST);
        assert_eq!(a.seq, 0);
        input.apply(20 * MS, 102, &mut |e| sink(e));
    });
    assert_eq!(
        got,
        [InputEvent::Lost {
            tick: 101,
            reason: LossReason::Timeout {
                silent_ns: 10 * MS + 1
            }
        }]
    );
    let got = events(|sink| {
        input.offer(&command(2, 3.0), 7, 30 * MS, 110, &mut |e| sink(e));
    });
    assert_eq!(
        got,
        [InputEvent::Recovered {
            tick: 110,
            lost_ticks: 9
        }]
    );
    let a = input.apply(30 * MS, 110, &mut sink);
    assert_eq!((a.force_n, a.flags), (3.0, 0));
    assert_eq!(input.counts().loss_events, 1);
}

#[test]
fn a_dead_publisher_is_a_loss_only_if_it_sent_the_held_command() {
    let mut input = Input::new(limits(InputLossPolicy::Hold));
    let mut sink = |_| {};
    input.offer(&command(1, 5.0), 7, 0, 0, &mut sink);
    input.publisher_left(8, LossReason::PublisherDead, 0, &mut sink);
    assert_eq!(input.apply(0, 0, &mut sink).flags, 0);
    input.publisher_left(7, LossReason::PublisherDead, 1, &mut sink);
    let a = input.apply(0, 1, &mut sink);
    assert_eq!(a.force_n, 5.0, "hold keeps the last force");
    assert_eq!(a.flags, flags::INPUT_STALE | flags::INPUT_LOST);
    assert_eq!(a.seq, 1);
    assert_eq!(input.counts().loss_events, 1);
}

#[test]
fn ramp_goes_linearly_to_zero() {
    let mut input = Input::new(limits(InputLossPolicy::Ramp));
    let mut sink = |_| {};
    input.offer(&command(1, 8.0), 7, 0, 0, &mut sink);
    let forces: Vec<f64> = (0..7)
        .map(|k| input.apply(11 * MS, 10 + k, &mut sink).force_n)
        .collect();
    assert_eq!(forces, [8.0, 6.0, 4.0, 2.0, 0.0, 0.0, 0.0]);
}

#[test]
fn without_external_force_commands_only_count_as_ticks() {
    let mut input = Input::new(InputLimits {
        uses_force: false,
        ..limits(InputLossPolicy::Zero)
    });
    let mut sink = |_| panic!("no event expected");
    input.offer(&command(1, f64::NAN), 7, 0, 0, &mut sink);
    let a = input.apply(100 * MS, 0, &mut sink);
    assert_eq!((a.force_n, a.flags, a.seq), (0.0, 0, 0));
}

fn receive_all(input: &mut Input, commands: &[ForceCommand], tick: u64) {
    for c in commands {
        input.receive(c, 7, 0, tick, true, &mut |_| {});
    }
}

#[test]
fn lockstep_takes_the_command_for_the_tick_and_keeps_later_ones() {
    let mut input = Input::new(limits(InputLossPolicy::Zero));
    let commands = [
        command(1, 1.0).for_tick(0),
        command(2, 2.0),             // not lockstep: rejected
        command(3, 3.0).for_tick(0), // second one for tick 0: rejected
        command(4, 4.0).for_tick(2),
    ];
    receive_all(&mut input, &commands, 0);
    let mut sink = |_| {};
    assert!(input.take_due(0, 0, &mut sink));
    assert_eq!(input.apply(0, 0, &mut sink).force_n, 1.0);
    assert!(!input.take_due(0, 1, &mut sink));
    assert_eq!(input.counts().rejected, 2);
    assert!(!input.take_due(0, 1, &mut sink), "tick 2's command waits");
    receive_all(&mut input, &[command(5, 5.0).for_tick(3)], 1);
    assert!(input.take_due(0, 2, &mut sink));
    assert_eq!(input.apply(0, 2, &mut sink).force_n, 4.0);
    assert!(input.take_due(0, 3, &mut sink));
}

#[test]
fn real_time_commands_sent_ahead_wait_for_their_tick_and_others_apply_at_once() {
    let mut input = Input::new(limits(InputLossPolicy::Zero));
    let mut sink = |_| {};
    let receive = |input: &mut Input, c: ForceCommand, tick: u64| {
        input.receive(&c, 7, tick * MS / 10, tick, false, &mut |_| {});
    };
    receive(&mut input, command(1, 1.0), 0); // no target tick: at once
    receive(&mut input, command(2, 2.0).for_tick(2), 0);
    receive(&mut input, command(3, 3.0).for_tick(3), 0);
    assert!(!input.take_due(0, 0, &mut sink));
    assert_eq!(input.apply(0, 0, &mut sink).force_n, 1.0);
    assert!(!input.take_due(0, 1, &mut sink));
    let a = input.apply(MS / 10, 1, &mut sink);
    assert_eq!((a.force_n, a.flags), (1.0, flags::INPUT_STALE));
    // Tick 2: the command sent ahead for it is fresh, and feeds the watchdog.
    assert!(input.take_due(2 * MS / 10, 2, &mut sink));
    let a = input.apply(2 * MS / 10, 2, &mut sink);
    assert_eq!((a.force_n, a.flags), (2.0, 0));
    assert_eq!(a.age_ns, Some(2 * MS / 10 - 1), "from its sent_at_ns = 1");
    // A late one (for a tick that has run) applies at once, as without a target;
    // the one due this tick is taken after it and wins.
    receive(&mut input, command(4, 4.0).for_tick(1), 3);
    assert!(input.take_due(3 * MS / 10, 3, &mut sink));
    assert_eq!(input.apply(3 * MS / 10, 3, &mut sink).force_n, 3.0);
    receive(&mut input, command(5, 5.0).for_tick(2), 4);
    assert!(!input.take_due(4 * MS / 10, 4, &mut sink));
    assert_eq!(input.apply(4 * MS / 10, 4, &mut sink).force_n, 5.0);
    assert_eq!(input.counts().rejected, 0);
    // The window's limits hold as in lockstep: a second command for a tick, or one
    // LOCKSTEP_WINDOW or more ahead, is rejected and counted.
    receive(&mut input, command(6, 6.0).for_tick(10), 4);
    receive(&mut input, command(7, 7.0).for_tick(10), 4);
    receive(
        &mut input,
        command(8, 8.0).for_tick(4 + LOCKSTEP_WINDOW as u64),
        4,
    );
    assert_eq!(input.counts().rejected, 2);
}

#[test]
fn lockstep_non_finite_force_runs_the_tick_with_the_held_force() {
    let mut input = Input::new(limits(InputLossPolicy::Zero));
    let commands = [
        command(1, 1.0).for_tick(0),
        command(2, f64::NAN).for_tick(1),
    ];
    receive_all(&mut input, &commands, 0);
    let mut sink = |_| {};
    assert!(input.take_due(0, 0, &mut sink));
    input.apply(0, 0, &mut sink);
    assert!(input.take_due(0, 1, &mut sink));
    let a = input.apply(0, 1, &mut sink);
    assert_eq!(a.force_n, 1.0);
    assert_eq!(a.flags, flags::INPUT_REJECTED | flags::INPUT_STALE);
}

#[test]
fn lockstep_stray_far_future_command_is_rejected_and_never_hides_the_due_one() {
    let mut input = Input::new(limits(InputLossPolicy::Zero));
    // A second publisher's stray command, far ahead, arrives first.
    let stray = command(99, 99.0).for_tick(1_000_000_000);
    input.receive(&stray, 8, 0, 0, true, &mut |_| {});
    // One at the window's edge is refused too; one just inside waits.
    let edge = command(98, 98.0).for_tick(LOCKSTEP_WINDOW as u64);
    let inside = command(97, 97.0).for_tick(LOCKSTEP_WINDOW as u64 - 1);
    receive_all(&mut input, &[edge, inside, command(1, 1.0).for_tick(0)], 0);
    let mut events = Vec::new();
    let mut sink = |e| events.push(e);
    assert!(
        input.take_due(0, 0, &mut sink),
        "the due command is not blocked"
    );
    let applied = input.apply(0, 0, &mut sink);
    assert_eq!(applied.force_n, 1.0);
    assert_eq!(applied.flags & flags::INPUT_REJECTED, flags::INPUT_REJECTED);
    assert_eq!(input.counts().rejected, 2);
    for tick in 1..LOCKSTEP_WINDOW as u64 - 1 {
        receive_all(&mut input, &[command(tick + 1, 0.0).for_tick(tick)], tick);
        assert!(input.take_due(0, tick, &mut sink));
        input.apply(0, tick, &mut sink);
    }
    assert!(input.take_due(0, LOCKSTEP_WINDOW as u64 - 1, &mut sink));
    assert_eq!(
        input
            .apply(0, LOCKSTEP_WINDOW as u64 - 1, &mut sink)
            .force_n,
        97.0
    );
}

#[test]
fn lockstep_reset_forgets_waiting_commands() {
    let mut input = Input::new(limits(InputLossPolicy::Zero));
    receive_all(&mut input, &[command(1, 1.0).for_tick(3)], 0);
    input.clear_pending();
    assert!(!input.take_due(0, 3, &mut |_| {}));
}

#[test]
fn lockstep_rejected_force_for_the_due_tick_keeps_the_watchdog_fed() {
    let mut input = Input::new(limits(InputLossPolicy::Zero));
    let mut sink = |_| {};
    receive_all(&mut input, &[command(1, 10.0).for_tick(0)], 0);
    assert!(input.take_due(0, 0, &mut sink));
    assert_eq!(input.apply(0, 0, &mut sink).force_n, 10.0);
    // The NaN for tick 1 arrives a minute later: a slow machine, not a lost link.
    let later = 60_000 * MS;
    receive_all(&mut input, &[command(2, f64::NAN).for_tick(1)], 1);
    assert!(input.take_due(later, 1, &mut sink));
    let applied = input.apply(later, 1, &mut sink);
    assert_eq!(applied.force_n, 10.0, "held, not lost");
    assert_eq!(applied.flags & flags::INPUT_LOST, 0);
    assert_eq!(input.counts().loss_events, 0);
}

#[test]
fn seq_zero_means_no_command_and_is_rejected_and_counted() {
    let mut input = Input::new(limits(InputLossPolicy::Zero));
    let mut sink = |_| {};
    input.receive(&command(1, 5.0), 7, 0, 0, false, &mut sink);
    input.apply(0, 0, &mut sink);
    let got = events(|sink| {
        let mut sink = |e| sink(e);
        input.receive(&command(0, 9.0), 7, 0, 1, false, &mut sink);
        input.receive(&command(0, 9.0).for_tick(2), 7, 0, 1, true, &mut sink);
    });
    let rejection = Rejection::NoCommand;
    assert_eq!(
        got,
        [
            InputEvent::Rejected { tick: 1, rejection },
            InputEvent::Rejected { tick: 1, rejection }
        ]
    );
    let a = input.apply(0, 1, &mut sink);
    assert_eq!(a.force_n, 5.0, "the last valid command is held");
    assert_eq!(a.flags, flags::INPUT_STALE | flags::INPUT_REJECTED);
    assert!(
        !input.take_due(0, 2, &mut sink),
        "nothing was filed for tick 2"
    );
    assert_eq!(input.counts().rejected, 2);
}

/// A drive killed while the server was stopped leaves commands in the server's queue;
/// once its departure is known they are dropped and counted, not applied (which ended
/// the loss it had just caused), and so are those it filed for later ticks.
#[test]
fn a_departed_publishers_queued_and_waiting_commands_are_dropped_and_counted() {
    let mut input = Input::new(limits(InputLossPolicy::Zero));
    let mut sink = |_| {};
    input.receive(&command(1, 208.0), 7, 0, 0, false, &mut sink);
    input.receive(&command(2, 208.0).for_tick(5), 7, 0, 0, false, &mut sink);
    input.receive(&command(1, 3.0).for_tick(6), 8, 0, 0, false, &mut sink);
    input.apply(0, 0, &mut sink);
    let got = events(|sink| {
        let mut sink = |e| sink(e);
        input.publisher_left(7, LossReason::PublisherGone, 1, &mut sink);
        // Still queued in the subscriber after the departure.
        input.receive(&command(3, 208.0), 7, 0, 1, false, &mut sink);
    });
    assert_eq!(
        got,
        [InputEvent::Lost {
            tick: 1,
            reason: LossReason::PublisherGone
        }],
        "no recovery from a gone publisher's command"
    );
    let a = input.apply(0, 1, &mut sink);
    assert_eq!(a.force_n, 0.0);
    assert_eq!(a.flags, flags::INPUT_STALE | flags::INPUT_LOST);
    assert!(!input.take_due(0, 5, &mut sink), "tick 5's command was its");
    assert!(input.take_due(0, 6, &mut sink), "another publisher's stays");
    assert_eq!(input.apply(0, 6, &mut sink).force_n, 3.0);
    assert_eq!(input.counts().orphaned, 2);
    assert_eq!(input.counts().rejected, 0);
}

#[test]
fn gaps_in_a_publishers_seq_count_as_overflowed_unless_its_numbers_interleave() {
    let mut input = Input::new(limits(InputLossPolicy::Zero));
    let mut sink = |_| {};
    for seq in [1, 2, 5, 6, 10] {
        input.receive(&command(seq, 1.0), 7, 0, 0, false, &mut sink);
    }
    // Another publisher starts where it likes (a client that reconnected).
    input.receive(&command(40, 1.0), 8, 0, 0, false, &mut sink);
    input.receive(&command(41, 1.0), 8, 0, 0, false, &mut sink);
    assert_eq!(input.counts().overflowed, 2 + 3);
    // A bridge forwarding two remote controllers on one publisher: numbers go back.
    for seq in [100, 1, 101, 2, 103] {
        input.receive(&command(seq, 1.0), 9, 0, 0, false, &mut sink);
    }
    assert_eq!(
        input.counts().overflowed,
        5,
        "not counted once seq went back"
    );
}
