//! Real time only: keeps the net impulse of the applied force what the
//! controller intended, when commands arrive late.
//!
//! # Why
//! In real time a command that misses its tick is not lost: the server holds
//! the previous one for another tick (zero-order hold, `INPUT_STALE`). Each
//! such hold applies an impulse error `(F_held − F_intended) · dt`. With the
//! paper's free armature (c2 = 0) the net impulse becomes the armature's drift
//! velocity, and the frame–tray pair on the isolators gets the opposite
//! momentum, which rings in the nearly undamped bounce mode (≈ 4.5 Hz) for the
//! rest of the run. Holds are not random: a host's periodic housekeeping (say
//! every 10 ms) lands at the same drive phases for seconds at a time, so the
//! errors add up — a few N·s in seconds, metres per second of armature drift and
//! millimetres of bounce on a busy machine.
//!
//! Every state echoes the force actually applied, so the error is known one
//! tick later: [`ImpulseBalance`] sums it and subtracts a fraction of the sum
//! from the following commands, spreading the correction over a few ticks.
//! The drive-frequency content is unchanged; in lockstep every command is
//! applied exactly and the balance is not used.

use vibroplant_schemas::{PlantState, flags};

/// Ticks of intended forces remembered.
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
    error_n_s: f64,
    /// Largest |summed error| seen. Unit: N·s.
    worst_n_s: f64,
}

impl ImpulseBalance {
    pub fn new(dt_s: f64) -> Self {
        Self {
            dt_s,
            intended: [(u64::MAX, 0.0); RING],
            error_n_s: 0.0,
            worst_n_s: 0.0,
        }
    }

    /// The controller's force for `tick`, before correction.
    pub fn intend(&mut self, tick: u64, force_n: f64) {
        self.intended[(tick % RING as u64) as usize] = (tick, force_n);
    }

    /// Adds the error of the force applied over `state`'s tick.
    pub fn observe(&mut self, state: &PlantState) {
        if state.flags & RESETTING != 0 {
            self.error_n_s = 0.0;
            return;
        }
        let (tick, intended) = self.intended[(state.tick % RING as u64) as usize];
        if tick != state.tick {
            return; // before the first command, or too far back
        }
        self.error_n_s += (state.force_applied_n - intended) * self.dt_s;
        self.worst_n_s = self.worst_n_s.max(self.error_n_s.abs());
        if self.error_n_s.abs() > MAX_ERROR_N_S {
            self.error_n_s = 0.0;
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

    fn applied(tick: u64, force_n: f64) -> PlantState {
        PlantState {
            tick,
            force_applied_n: force_n,
            ..PlantState::default()
        }
    }

    #[test]
    fn a_held_tick_is_paid_back_over_the_following_ticks() {
        let dt = 1e-4;
        let mut balance = ImpulseBalance::new(dt);
        let intended = |k: u64| 400.0 * (314.0 * k as f64 * dt).sin();
        let mut net_error = 0.0;
        let mut last_sent = 0.0;
        for k in 1..400u64 {
            balance.intend(k, intended(k));
            let sent = balance.command(intended(k));
            // Ticks 100..=105 miss their command: the server holds the last one.
            let force = if (100..=105).contains(&k) {
                last_sent
            } else {
                sent
            };
            if !(100..=105).contains(&k) {
                last_sent = sent;
            }
            balance.observe(&applied(k, force));
            net_error += (force - intended(k)) * dt;
        }
        assert!(balance.worst_n_s() > 1e-4, "the holds made an error");
        assert!(net_error.abs() < 1e-9, "net impulse error {net_error} N s");
    }

    #[test]
    fn on_time_commands_are_sent_unchanged() {
        let mut balance = ImpulseBalance::new(1e-4);
        for k in 0..100u64 {
            let f = 3.0 * k as f64;
            balance.intend(k, f);
            let sent = balance.command(f);
            assert_eq!(sent.to_bits(), f.to_bits());
            balance.observe(&applied(k, sent));
        }
    }

    #[test]
    fn a_lost_input_clears_the_sum() {
        let mut balance = ImpulseBalance::new(1e-4);
        balance.intend(1, 100.0);
        balance.observe(&applied(1, 0.0));
        assert!(balance.command(0.0) > 0.0);
        let mut lost = applied(2, 0.0);
        lost.flags = flags::INPUT_LOST;
        balance.observe(&lost);
        assert_eq!(balance.command(0.0), 0.0);
    }
}
