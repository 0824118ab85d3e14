//! The drive's phase and a lock-in estimate of the tray motion at the drive
//! frequency, one per drive cycle.
//!
//! # Why a windowed lock-in and not peak-to-peak
//! The tray displacement x1 carries more than the drive-frequency response: the
//! bounce mode of tray and frame on the isolators (mode 2, ≈ 4.5 Hz, shape
//! [1, 0.98, 0]) is damped only through `mu_i3` and rings for as long as the run
//! lasts once a force step, a start or a load change (the server keeps x and v
//! when `m_a` changes, so the tray momentum jumps) has excited it — often by
//! as much as the drive response itself. Half the peak-to-peak over a cycle sees
//! all of it. A least-squares fit of `a sin θ + b cos θ + c` over the drive's
//! own phase θ, weighted by a quadratic B-spline spanning three drive cycles (a
//! cubed sinc in frequency, zero at every multiple of the drive frequency),
//! rejects the 2ω product of the demodulation exactly and attenuates the bounce
//! mode to ≈ 10⁻³, for 30 ms of group delay.

use std::collections::VecDeque;
use std::f64::consts::TAU;

use vibroplant_schemas::{PlantState, mass};

/// Drive cycles spanned by the [`LockIn`] window.
pub const WINDOW_CYCLES: u64 = 3;

/// The drive's phase θ, tick by tick, at an angular frequency that may change
/// between ticks (the phase stays continuous).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Oscillator {
    dt_s: f64,
    omega_rad_s: f64,
    /// The tick `theta_rad` and `cycles` belong to.
    tick: u64,
    /// θ mod 2π at `tick`, rad.
    theta_rad: f64,
    /// Whole cycles completed up to `tick`.
    cycles: u64,
}

impl Oscillator {
    /// θ = 0 at `tick`, advancing `omega_rad_s · dt_s` per tick.
    pub fn new(omega_rad_s: f64, dt_s: f64, tick: u64) -> Self {
        Self {
            dt_s,
            omega_rad_s,
            tick,
            theta_rad: 0.0,
            cycles: 0,
        }
    }

    /// Advances θ to `tick` at the current frequency. Earlier ticks are ignored
    /// (the phase never runs backwards).
    pub fn advance_to(&mut self, tick: u64) {
        if tick <= self.tick {
            return;
        }
        let theta = self.theta_rad + self.omega_rad_s * self.dt_s * (tick - self.tick) as f64;
        let wraps = (theta / TAU).floor();
        self.theta_rad = theta - wraps * TAU;
        self.cycles += wraps as u64;
        self.tick = tick;
    }

    /// Changes the frequency from the current tick on.
    pub fn set_omega(&mut self, omega_rad_s: f64) {
        self.omega_rad_s = omega_rad_s;
    }

    pub fn omega_rad_s(&self) -> f64 {
        self.omega_rad_s
    }

    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// θ mod 2π at [`Oscillator::tick`], rad.
    pub fn theta_rad(&self) -> f64 {
        self.theta_rad
    }

    /// Whole cycles completed up to [`Oscillator::tick`].
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// The unwrapped phase, `2π · cycles + θ`, rad.
    pub fn unwrapped_rad(&self) -> f64 {
        self.cycles as f64 * TAU + self.theta_rad
    }
}

/// The tray's motion at the drive frequency over one window, relative to the
/// force actually applied.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Phasors {
    /// Amplitude of the drive-frequency component of x1. Unit: m.
    pub tray_amplitude_m: f64,
    /// Phase of that component relative to the applied force's fundamental,
    /// as sampled (no zero-order-hold correction); negative = lag. Unit: rad,
    /// in (−π, π].
    pub tray_phase_rad: f64,
    /// Amplitude of the drive-frequency component of the applied force. Unit: N.
    pub force_amplitude_n: f64,
    /// The last drive cycle the window covers (the oscillator's cycle count).
    pub cycle: u64,
}

#[derive(Debug, Clone, Copy)]
struct Sample {
    /// Unwrapped drive phase, rad.
    phase_rad: f64,
    sin: f64,
    cos: f64,
    tray_m: f64,
    force_n: f64,
}

/// Per-cycle lock-in of x1 and the applied force against the drive phase.
///
/// Feed it one sample per tick; when a sample opens a new drive cycle, the
/// window over the [`WINDOW_CYCLES`] cycles before it is fitted. Allocates
/// once (the window's samples), never while running at the expected rate.
#[derive(Debug, Clone)]
pub struct LockIn {
    samples: VecDeque<Sample>,
    /// Cycle of the newest sample.
    cycle: Option<u64>,
    /// Cycle of the oldest sample kept.
    first_cycle: u64,
}

impl LockIn {
    /// Room for a window at `omega_min_rad_s` with step `dt_s`.
    pub fn new(omega_min_rad_s: f64, dt_s: f64) -> Self {
        let per_cycle = TAU / (omega_min_rad_s.max(1.0) * dt_s);
        let capacity = ((WINDOW_CYCLES + 1) as f64 * per_cycle).ceil().min(1e6) as usize;
        Self {
            samples: VecDeque::with_capacity(capacity),
            cycle: None,
            first_cycle: 0,
        }
    }

    /// Forgets every sample (after a plant reset).
    pub fn clear(&mut self) {
        self.samples.clear();
        self.cycle = None;
    }

    /// Adds the sample of one tick: the drive phase of the tick (`oscillator`
    /// advanced to it), the tray displacement x1 and the force applied over the
    /// tick. Returns the fit of the window just completed, if any.
    pub fn push(&mut self, oscillator: &Oscillator, tray_m: f64, force_n: f64) -> Option<Phasors> {
        let cycle = oscillator.cycles();
        let mut done = None;
        match self.cycle {
            None => self.first_cycle = cycle,
            Some(last) if cycle > last => {
                if last + 1 >= self.first_cycle + WINDOW_CYCLES && cycle == last + 1 {
                    done = self.fit(last);
                }
                // Keep the cycles the next window still needs.
                let keep_from = (cycle + 1).saturating_sub(WINDOW_CYCLES);
                let start = keep_from as f64 * TAU;
                while self.samples.front().is_some_and(|s| s.phase_rad < start) {
                    self.samples.pop_front();
                }
                self.first_cycle = self.first_cycle.max(keep_from);
                if cycle > last + 1 {
                    // A gap of a whole cycle or more: start over.
                    self.samples.clear();
                    self.first_cycle = cycle;
                }
            }
            Some(_) => {}
        }
        self.cycle = Some(cycle);
        let (sin, cos) = oscillator.theta_rad().sin_cos();
        self.samples.push_back(Sample {
            phase_rad: oscillator.unwrapped_rad(),
            sin,
            cos,
            tray_m,
            force_n,
        });
        done
    }

    /// Weighted least squares of `a sin θ + b cos θ + c` over cycles
    /// `last + 1 − WINDOW_CYCLES ..= last`, for x1 and the force.
    fn fit(&self, last: u64) -> Option<Phasors> {
        let start = (last + 1 - WINDOW_CYCLES) as f64 * TAU;
        let end = (last + 1) as f64 * TAU;
        let mut m = [[0.0; 3]; 3];
        let mut rx = [0.0; 3];
        let mut rf = [0.0; 3];
        for s in self.samples.iter().filter(|s| s.phase_rad < end) {
            let w = b_spline_window((s.phase_rad - start) / TAU);
            let basis = [s.sin, s.cos, 1.0];
            for i in 0..3 {
                for j in 0..3 {
                    m[i][j] += w * basis[i] * basis[j];
                }
                rx[i] += w * basis[i] * s.tray_m;
                rf[i] += w * basis[i] * s.force_n;
            }
        }
        let x = solve3(&m, &rx)?;
        let f = solve3(&m, &rf)?;
        let tray_phase = x[1].atan2(x[0]);
        let force_phase = f[1].atan2(f[0]);
        Some(Phasors {
            tray_amplitude_m: x[0].hypot(x[1]),
            tray_phase_rad: wrap_pi(tray_phase - force_phase),
            force_amplitude_n: f[0].hypot(f[1]),
            cycle: last,
        })
    }
}

/// The drive's phase bound to the server's ticks, and the lock-in fed from the
/// state stream: what the closed-loop controllers share.
///
/// θ = 0 at the tick after the first state seen (or at the tick given to
/// [`DriveSync::anchor`]). A state whose tick runs backwards (a plant reset)
/// starts the phase and the lock-in over.
#[derive(Debug, Clone)]
pub struct DriveSync {
    oscillator: Oscillator,
    lockin: LockIn,
    anchored: bool,
    anchor_tick: u64,
    last_tick: LastTick,
}

/// The newest tick of a state stream, to tell a new state from a repeated one and
/// from a plant reset (the tick ran backwards).
#[derive(Debug, Clone, Copy, Default)]
pub struct LastTick(Option<u64>);

/// What the tick of a state says against the ones before it.
#[derive(Debug, Clone, Copy)]
pub struct Arrival {
    /// The tick ran backwards: the plant was reset.
    pub restarted: bool,
    /// The same tick again.
    pub duplicate: bool,
}

impl LastTick {
    /// Takes the state of `tick`.
    pub fn arrive(&mut self, tick: u64) -> Arrival {
        let arrival = Arrival {
            restarted: self.0.is_some_and(|last| tick < last),
            duplicate: self.0 == Some(tick),
        };
        self.0 = Some(tick);
        arrival
    }
}

/// What [`DriveSync::observe`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observed {
    /// The window completed by this state, if any.
    pub phasors: Option<Phasors>,
    /// The plant was reset (its tick ran backwards): the caller restarts too.
    pub restarted: bool,
}

impl DriveSync {
    pub fn new(omega_rad_s: f64, omega_min_rad_s: f64, dt_s: f64) -> Self {
        Self {
            oscillator: Oscillator::new(omega_rad_s, dt_s, 0),
            lockin: LockIn::new(omega_min_rad_s.min(omega_rad_s), dt_s),
            anchored: false,
            anchor_tick: 0,
            last_tick: LastTick::default(),
        }
    }

    /// θ = 0 at `tick` (the first command's tick in lockstep).
    pub fn anchor(&mut self, tick: u64) {
        let omega = self.oscillator.omega_rad_s();
        self.oscillator = Oscillator::new(omega, self.oscillator.dt_s(), tick);
        self.lockin.clear();
        self.anchored = true;
        self.anchor_tick = tick;
    }

    /// Ticks from θ = 0 to the oscillator's tick (0 before the first state).
    pub fn elapsed_ticks(&self) -> u64 {
        self.oscillator.tick().saturating_sub(self.anchor_tick)
    }

    /// Takes the state of tick k (x1 and the force applied over the tick) and
    /// leaves the oscillator at tick k + 1, the tick of the next command.
    pub fn observe(&mut self, state: &PlantState) -> Observed {
        let tick = state.tick;
        let Arrival {
            restarted,
            duplicate,
        } = self.last_tick.arrive(tick);
        if !self.anchored || restarted {
            self.anchor(tick + 1);
            return Observed {
                phasors: None,
                restarted,
            };
        }
        let mut phasors = None;
        if !duplicate && tick >= self.oscillator.tick() {
            self.oscillator.advance_to(tick);
            phasors = self.lockin.push(
                &self.oscillator,
                state.x_m[mass::TRAY],
                state.force_applied_n,
            );
        }
        self.oscillator.advance_to(tick + 1);
        Observed { phasors, restarted }
    }

    pub fn oscillator(&self) -> &Oscillator {
        &self.oscillator
    }

    /// Changes the drive frequency from the next command on.
    pub fn set_omega(&mut self, omega_rad_s: f64) {
        self.oscillator.set_omega(omega_rad_s);
    }
}

/// The quadratic B-spline on [0, 3] (three cascaded one-cycle boxcars), `u` in
/// cycles from the window's start.
fn b_spline_window(u: f64) -> f64 {
    if !(0.0..=3.0).contains(&u) {
        0.0
    } else if u < 1.0 {
        0.5 * u * u
    } else if u < 2.0 {
        0.5 * (-2.0 * u * u + 6.0 * u - 3.0)
    } else {
        0.5 * (3.0 - u) * (3.0 - u)
    }
}

/// `m x = r` by Cramer's rule; `None` when `m` is singular (no drive yet).
fn solve3(m: &[[f64; 3]; 3], r: &[f64; 3]) -> Option<[f64; 3]> {
    let det = |a: &[[f64; 3]; 3]| {
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
            - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    };
    let d = det(m);
    let scale = m[0][0] * m[1][1] * m[2][2];
    if !d.is_finite() || d.abs() <= 1e-12 * scale.abs() {
        return None;
    }
    let mut out = [0.0; 3];
    for (col, value) in out.iter_mut().enumerate() {
        let mut a = *m;
        for row in 0..3 {
            a[row][col] = r[row];
        }
        *value = det(&a) / d;
    }
    Some(out)
}

/// `phi` into (−π, π].
pub fn wrap_pi(phi: f64) -> f64 {
    let wrapped = (phi + std::f64::consts::PI).rem_euclid(TAU) - std::f64::consts::PI;
    if wrapped <= -std::f64::consts::PI {
        wrapped + TAU
    } else {
        wrapped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1e-4;

    /// Runs a lock-in at `omega` over `signal(t)` with the force `sin θ`;
    /// returns every estimate.
    fn run(omega: f64, seconds: f64, signal: impl Fn(f64) -> f64) -> Vec<Phasors> {
        let mut osc = Oscillator::new(omega, DT, 0);
        let mut lockin = LockIn::new(omega, DT);
        let mut out = Vec::new();
        for k in 0..(seconds / DT) as u64 {
            osc.advance_to(k);
            let t = k as f64 * DT;
            let force = osc.theta_rad().sin();
            out.extend(lockin.push(&osc, signal(t), force));
        }
        out
    }

    #[test]
    fn pure_sine_amplitude_and_phase_are_exact() {
        let omega = 314.0;
        let est = run(omega, 0.2, |t| 7e-4 * (omega * t - 0.5).sin());
        assert!(est.len() >= 6, "{}", est.len());
        for e in &est {
            assert!((e.tray_amplitude_m - 7e-4).abs() < 1e-12, "{e:?}");
            assert!((e.tray_phase_rad + 0.5).abs() < 1e-9, "{e:?}");
            assert!((e.force_amplitude_n - 1.0).abs() < 1e-12, "{e:?}");
        }
        // One estimate per cycle, the first once three cycles are complete.
        assert_eq!(est[0].cycle, 2);
        assert!(est.windows(2).all(|w| w[1].cycle == w[0].cycle + 1));
    }

    #[test]
    fn bounce_mode_of_equal_size_leaks_less_than_half_a_percent() {
        // Mode 2 of the paper's plant (4.56 Hz) as large as the drive response,
        // at the drive's 50 Hz: the estimate stays within 0.5 %.
        let omega = 314.0;
        let bounce = 2.0 * std::f64::consts::PI * 4.556;
        let est = run(omega, 1.0, |t| {
            7e-4 * (omega * t).sin() + 7e-4 * (bounce * t + 0.3).sin()
        });
        let worst = est
            .iter()
            .map(|e| (e.tray_amplitude_m / 7e-4 - 1.0).abs())
            .fold(0.0, f64::max);
        assert!(worst < 5e-3, "worst relative error {worst:.2e}");
    }

    #[test]
    fn oscillator_phase_is_continuous_across_a_frequency_change() {
        let mut osc = Oscillator::new(300.0, DT, 10);
        osc.advance_to(20);
        let before = osc.unwrapped_rad();
        osc.set_omega(320.0);
        osc.advance_to(21);
        assert!((osc.unwrapped_rad() - before - 320.0 * DT).abs() < 1e-12);
        // Jumps are closed-form and equal to single steps.
        let mut a = Oscillator::new(314.0, DT, 0);
        let mut b = a;
        a.advance_to(12_345);
        for k in 1..=12_345 {
            b.advance_to(k);
        }
        assert_eq!(a.cycles(), b.cycles());
        assert!((a.theta_rad() - b.theta_rad()).abs() < 1e-9);
    }

    #[test]
    fn wrap_pi_maps_into_half_open_interval() {
        use std::f64::consts::PI;
        assert!((wrap_pi(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(-PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(0.25) - 0.25).abs() < 1e-15);
        assert!((wrap_pi(-0.25 - TAU) + 0.25).abs() < 1e-12);
    }
}
