//! Real time only: keeps the net impulse of the applied force what the
//! controller intended, when commands arrive late.
//!
//! # Why
//! In real time a command that misses its tick is not lost: the server holds
//! the previous one for another tick (zero-order hold, `INPUT_STALE`), and a
//! command overtaken by a newer one before any tick took it is never applied.
//! Each such hold or skip applies an impulse error of about one tick's force
//! times `dt`. With the paper's free armature (c2 = 0) the net impulse becomes
//! the armature's drift velocity, and the frame–tray pair on the isolators gets
//! the opposite momentum, which rings in the nearly undamped bounce mode
//! (≈ 4.5 Hz) for the rest of the run. Holds are not random: a host's periodic
//! housekeeping (say every 10 ms) lands at the same drive phases for seconds at
//! a time, so the errors add up — a few N·s in seconds, metres per second of
//! armature drift and millimetres of bounce on a busy machine.
//!
//! # What counts as an error
//! Every state echoes the force actually applied and the `seq` of the command it
//! came from (`applied_seq`), so the error is known once the state is back.
//! The balance pairs each applied tick with the command behind it, not with the
//! tick the command was computed for: a command computed after the state of
//! tick k carries the forces intended up to tick k + 1; when the server first
//! applies it, the intended impulse of every controller tick up to k + 1 not
//! yet accounted for is due (one tick normally; two or more when commands were
//! skipped or states came in a batch), and a tick that holds an already applied
//! command is due nothing. A constant command latency — a bridge's round trip of
//! two or three ticks, say — is then no error at all: each command is applied
//! once, only later. (Pairing by tick, as this module did first, counted such a
//! latency as a hold on every tick: an error at the drive frequency of about
//! `latency · P`, which at three ticks reached the 0.1 N·s at which the sum is
//! dropped; the drops, always at the same phase, left a correction with a DC
//! part, a steady force on the free armature.)
//!
//! [`ImpulseBalance`] sums the error and subtracts a fraction of the sum from
//! the following commands, spreading the correction over a few ticks. The
//! drive-frequency content is unchanged; in lockstep every command is applied
//! exactly and the balance is not used.

use vibroplant_schemas::{PlantState, flags};

/// Ticks of intended forces, and commands, remembered.
const RING: usize = 64;
/// Fraction of the summed error corrected per tick.
const GAIN: f64 = 0.1;
/// Largest correction added to one command. Unit: N.
const MAX_CORRECTION_N: f64 = 50.0;
/// A larger summed error is not the controller's to correct (a long loss,
/// a fault): it is dropped. Unit: N·s.
const MAX_ERROR_N_S: f64 = 0.1;
/// States with these flags reset the sum: the server, not the timing, decided
/// the applied force.
const RESETTING: u32 = flags::INPUT_LOST
    | flags::RESET
    | flags::PAUSED
    | flags::FAULTED
    | flags::INPUT_SATURATED
    | flags::INPUT_REJECTED;

/// The summed impulse error of the applied force and its correction.
#[derive(Debug, Clone)]
pub struct ImpulseBalance {
    dt_s: f64,
    /// `(tick, intended force)` by `tick % RING`.
    intended: [(u64, f64); RING],
    /// `(seq, tick)` of the commands sent, by `seq % RING`: the last controller
    /// tick whose intended force the command carries.
    sent: [(u64, u64); RING],
    /// The last state observed: its tick, the command applied over it and the
    /// controller tick up to which the intended impulse is accounted for.
    last: Option<Accounted>,
    error_n_s: f64,
    /// Largest |summed error| seen. Unit: N·s.
    worst_n_s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Accounted {
    state_tick: u64,
    seq: u64,
    intended_tick: u64,
}

impl ImpulseBalance {
    pub fn new(dt_s: f64) -> Self {
        Self {
            dt_s,
            intended: [(u64::MAX, 0.0); RING],
            sent: [(0, 0); RING],
            last: None,
            error_n_s: 0.0,
            worst_n_s: 0.0,
        }
    }

    /// The controller's force for `tick`, before correction.
    pub fn intend(&mut self, tick: u64, force_n: f64) {
        self.intended[(tick % RING as u64) as usize] = (tick, force_n);
    }

    /// The command `seq` was sent with the forces intended up to `tick`.
    pub fn sent(&mut self, seq: u64, tick: u64) {
        self.sent[(seq % RING as u64) as usize] = (seq, tick);
    }

    /// The controller tick command `seq` was sent for, if it is remembered.
    fn tick_of(&self, seq: u64) -> Option<u64> {
        let (known, tick) = self.sent[(seq % RING as u64) as usize];
        (seq != 0 && known == seq).then_some(tick)
    }

    /// The summed intended force over the controller ticks `(after, upto]`, if all
    /// are remembered. Unit: N (times `dt` for the impulse).
    fn intended_over(&self, after: u64, upto: u64) -> Option<f64> {
        if upto - after > RING as u64 {
            return None;
        }
        (after + 1..=upto).try_fold(0.0, |sum, tick| {
            let (known, force_n) = self.intended[(tick % RING as u64) as usize];
            (known == tick).then_some(sum + force_n)
        })
    }

    /// Adds the error of the force applied over `state`'s tick.
    pub fn observe(&mut self, state: &PlantState) {
        if state.flags & RESETTING != 0 {
            self.error_n_s = 0.0;
            self.last = None;
            return;
        }
        let Some(intended_tick) = self.tick_of(state.applied_seq) else {
            // Before the first command, or one too far back: nothing to pair with.
            self.last = None;
            return;
        };
        let here = Accounted {
            state_tick: state.tick,
            seq: state.applied_seq,
            intended_tick,
        };
        let due_n = match self.last {
            // A state seen twice.
            Some(last) if last.state_tick >= state.tick => return,
            // A state in between missed: what was applied there is unknown.
            Some(last) if last.state_tick + 1 != state.tick => None,
            // The same command again: a hold, due nothing.
            Some(last) if last.seq == state.applied_seq => Some(0.0),
            Some(last) if intended_tick > last.intended_tick => {
                self.intended_over(last.intended_tick, intended_tick)
            }
            // An older command after a newer one: not the server's way; start over.
            Some(_) => None,
            // The first paired state: the command's own tick.
            None => self.intended_over(intended_tick - 1, intended_tick),
        };
        match due_n {
            Some(due_n) => {
                self.error_n_s += (state.force_applied_n - due_n) * self.dt_s;
                self.worst_n_s = self.worst_n_s.max(self.error_n_s.abs());
                if self.error_n_s.abs() > MAX_ERROR_N_S {
                    self.error_n_s = 0.0;
                }
                self.last = Some(here);
            }
            None => {
                // Not comparable: the sum so far stands, pairing restarts here.
                self.last = Some(Accounted {
                    intended_tick: intended_tick.max(self.last.map_or(0, |l| l.intended_tick)),
                    ..here
                });
            }
        }
    }

    /// The command for an intended force: minus a share of the summed error.
    pub fn command(&self, intended_n: f64) -> f64 {
        let correction =
            (GAIN * self.error_n_s / self.dt_s).clamp(-MAX_CORRECTION_N, MAX_CORRECTION_N);
        intended_n - correction
    }

    /// Largest |summed error| so far, N·s.
    pub fn worst_n_s(&self) -> f64 {
        self.worst_n_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1e-4;

    fn intended(k: u64) -> f64 {
        400.0 * (314.0 * k as f64 * DT).sin()
    }

    /// What a real-time server does with commands that arrive late: the command
    /// sent after the state of tick k arrives before tick `k + latency(k)` runs (1:
    /// on time); each tick applies the newest command arrived, or holds the last.
    struct Run {
        balance: ImpulseBalance,
        /// `(arrives before tick, seq, force)`, in sending order.
        in_flight: Vec<(u64, u64, f64)>,
        applied: (u64, f64),
        seq: u64,
        /// Σ applied − Σ intended over the ticks run, N·s.
        net_error_n_s: f64,
        /// Σ |sent − intended| and Σ (sent − intended), N.
        corrections_n: (f64, f64),
    }

    impl Run {
        fn new() -> Self {
            Self {
                balance: ImpulseBalance::new(DT),
                in_flight: Vec::new(),
                applied: (0, 0.0),
                seq: 0,
                net_error_n_s: 0.0,
                corrections_n: (0.0, 0.0),
            }
        }

        /// Ticks `0..ticks`; the drive answers every state, or (`batched(k)`) only
        /// the next one with it.
        fn ticks(
            &mut self,
            ticks: u64,
            latency: impl Fn(u64) -> u64,
            batched: impl Fn(u64) -> bool,
        ) {
            for k in 0..ticks {
                if let Some(newest) = self.in_flight.iter().rposition(|c| c.0 <= k) {
                    let (_, seq, force) = self.in_flight[newest];
                    self.applied = (seq, force);
                    self.in_flight.drain(..=newest);
                }
                let (seq, force) = self.applied;
                // The intended trajectory starts with the first command.
                if seq != 0 {
                    self.net_error_n_s += (force - intended(k)) * DT;
                }
                let state = PlantState {
                    tick: k,
                    force_applied_n: force,
                    applied_seq: seq,
                    ..PlantState::default()
                };
                self.balance.observe(&state);
                self.balance.intend(k + 1, intended(k + 1));
                if batched(k) {
                    continue;
                }
                let sent = self.balance.command(intended(k + 1));
                self.seq += 1;
                self.balance.sent(self.seq, k + 1);
                self.in_flight.push((k + latency(k), self.seq, sent));
                let c = sent - intended(k + 1);
                self.corrections_n.0 += c.abs();
                self.corrections_n.1 += c;
            }
        }

        /// `what` made an impulse error, and the run paid it back in full.
        fn assert_paid_back(&self, what: &str) {
            assert!(self.balance.worst_n_s() > 1e-4, "{what} made an error");
            assert!(
                self.net_error_n_s.abs() < 1e-9,
                "net impulse error {} N s",
                self.net_error_n_s
            );
        }

        /// Every command went out as intended: no error, no correction.
        fn assert_sent_unchanged(&self) {
            assert_eq!(self.corrections_n, (0.0, 0.0));
            assert_eq!(self.balance.worst_n_s(), 0.0);
        }
    }

    #[test]
    fn a_held_tick_is_paid_back_over_the_following_ticks() {
        let mut run = Run::new();
        // The commands sent after ticks 100..=105 arrive only before tick 107.
        run.ticks(
            400,
            |k| if (100..=105).contains(&k) { 107 - k } else { 1 },
            |_| false,
        );
        run.assert_paid_back("the holds");
    }

    #[test]
    fn states_handled_in_a_batch_are_paid_back_like_holds() {
        let mut run = Run::new();
        run.ticks(400, |_| 1, |k| (200..203).contains(&k));
        run.assert_paid_back("the batch");
    }

    #[test]
    fn on_time_commands_are_sent_unchanged() {
        let mut run = Run::new();
        run.ticks(1000, |_| 1, |_| false);
        run.assert_sent_unchanged();
    }

    /// The bug this pins: a bridge's constant round trip of three ticks was an
    /// impulse error on every tick (pairing by tick), corrected at the drive
    /// frequency and dropped at 0.1 N·s, which left a DC force on the free
    /// armature. Each command is applied once, only later: no error.
    #[test]
    fn a_constant_latency_of_three_ticks_is_no_impulse_error_and_no_dc_force() {
        let mut run = Run::new();
        run.ticks(30_000, |_| 3, |_| false);
        run.assert_sent_unchanged();
    }

    #[test]
    fn a_jittering_latency_leaves_no_dc_force() {
        // 2 to 5 ticks, the same pattern every 10 ms: holds and skips at the same
        // drive phases, run after run.
        let mut run = Run::new();
        let latency = |k: u64| 2 + (k * 7 % 100) / 30;
        run.ticks(300_000, latency, |k| k % 100 == 50);
        let mean_correction_n = run.corrections_n.1 / 300_000.0;
        eprintln!(
            "jitter: worst error {:.4} N·s, mean correction {mean_correction_n:.3e} N, mean |correction| {:.3} N",
            run.balance.worst_n_s(),
            run.corrections_n.0 / 300_000.0
        );
        assert!(run.balance.worst_n_s() < MAX_ERROR_N_S, "never dropped");
        assert!(mean_correction_n.abs() < 1e-3, "{mean_correction_n} N");
    }

    #[test]
    fn a_lost_input_clears_the_sum() {
        let mut balance = ImpulseBalance::new(1e-4);
        balance.intend(1, 100.0);
        balance.sent(1, 1);
        balance.observe(&PlantState {
            tick: 0,
            applied_seq: 1,
            force_applied_n: 0.0,
            ..PlantState::default()
        });
        assert!(balance.command(0.0) > 0.0);
        balance.observe(&PlantState {
            tick: 1,
            flags: flags::INPUT_LOST,
            ..PlantState::default()
        });
        assert_eq!(balance.command(0.0), 0.0);
    }
}
