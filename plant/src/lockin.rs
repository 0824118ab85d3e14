//! The tray, frame and armature motion at the drive frequency: a lock-in over whole
//! drive periods, with the drift removed — what the server's status line and
//! `vibroplant-monitor` show beside the peak amplitude.
//!
//! # Why not (max − min) / 2
//! On the paper's plant a run from rest also rings in the undamped 4.56 Hz tray+frame
//! mode, and with `c2 = 0` the armature drifts: half the peak-to-peak over a status
//! period includes both. The least-squares fit of
//! `x(t) ≈ m + d·t + a·sin ωt + b·cos ωt` over the whole drive periods of a window gives
//! the drive-frequency amplitude `√(a² + b²)`, its phase `atan2(b, a)` against `sin ωt`
//! (the built-in source's phase), and the drift `d` separately. Over whole periods the
//! mean and the drift do not leak into the amplitude; a mode `Δf` away from the drive
//! leaks about `1 / (π · Δf · T)` of its amplitude over a window of `T` seconds
//! (0.7 % for the 4.56 Hz mode and 1 s windows).
//!
//! [`DriveLockIn`] keeps only sums (no allocation, `Copy`): feed it one sample per
//! tick, read the fit over the drive periods completed so far, [`DriveLockIn::restart`]
//! for the next window.

use std::f64::consts::TAU;

/// One mass's motion at the drive frequency over a window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveComponent {
    /// Amplitude of the drive-frequency component. Unit: m.
    pub amplitude_m: f64,
    /// Its phase against `sin ωt`: `x ≈ A sin(ωt + φ)`. Unit: rad, in (−π, π].
    pub phase_rad: f64,
    /// The linear drift removed with it (the free armature's mean velocity). Unit: m/s.
    pub drift_m_s: f64,
}

/// Sums of the normal equations over one stretch of samples, time relative to the
/// window's first sample.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    n: f64,
    // Basis products: 1, t, s, c (only the upper triangle).
    t: f64,
    tt: f64,
    s: f64,
    c: f64,
    ts: f64,
    tc: f64,
    ss: f64,
    sc: f64,
    cc: f64,
    /// Σ x·[1, t, s, c] per mass.
    x: [[f64; 4]; 3],
}

impl Sums {
    fn add(&mut self, other: &Sums) {
        self.n += other.n;
        self.t += other.t;
        self.tt += other.tt;
        self.s += other.s;
        self.c += other.c;
        self.ts += other.ts;
        self.tc += other.tc;
        self.ss += other.ss;
        self.sc += other.sc;
        self.cc += other.cc;
        for (mine, theirs) in self.x.iter_mut().zip(&other.x) {
            for (a, b) in mine.iter_mut().zip(theirs) {
                *a += b;
            }
        }
    }
}

/// Lock-in of the three displacements at a drive frequency over whole drive periods.
#[derive(Debug, Clone, Copy)]
pub struct DriveLockIn {
    omega_rad_s: f64,
    /// Time of the window's first sample, s (None: empty window).
    start_s: Option<f64>,
    /// Drive period index (⌊ωt / 2π⌋) of the current partial period.
    period: i64,
    /// Whole periods completed in the window.
    periods: u64,
    /// The current partial period began on a period boundary (it will be whole).
    whole: bool,
    done: Sums,
    partial: Sums,
}

impl DriveLockIn {
    /// A lock-in at `omega_rad_s` (> 0, finite; otherwise it never reports).
    pub fn new(omega_rad_s: f64) -> Self {
        Self {
            omega_rad_s,
            start_s: None,
            period: 0,
            periods: 0,
            whole: false,
            done: Sums::default(),
            partial: Sums::default(),
        }
    }

    /// The drive frequency, rad/s.
    pub fn omega_rad_s(&self) -> f64 {
        self.omega_rad_s
    }

    /// Empties the window; a new `omega_rad_s` applies from the next sample.
    pub fn restart(&mut self, omega_rad_s: f64) {
        *self = Self::new(omega_rad_s);
    }

    /// Whole drive periods in the window so far.
    pub fn periods(&self) -> u64 {
        self.periods
    }

    /// One sample: the simulated time `t_s` (the phase of the drive is `ω t_s`) and
    /// the displacements (tray, frame, armature), m.
    pub fn push(&mut self, t_s: f64, x_m: [f64; 3]) {
        if !(self.omega_rad_s.is_finite() && self.omega_rad_s > 0.0) {
            return;
        }
        let theta = self.omega_rad_s * t_s;
        let period = (theta / TAU).floor() as i64;
        if self.start_s.is_none() {
            // The window's first, partial period is dropped unless it starts exactly
            // on a boundary (θ = 0 at tick 0).
            self.start_s = Some(t_s);
            self.period = period;
            self.whole = theta.rem_euclid(TAU) == 0.0;
        }
        if period != self.period {
            if self.whole {
                self.done.add(&self.partial);
                self.periods += 1;
            } else {
                // Whole periods start here: the fit's time origin moves with them.
                self.start_s = Some(t_s);
            }
            self.partial = Sums::default();
            self.period = period;
            self.whole = true;
        }
        let t = t_s - self.start_s.unwrap_or(t_s);
        let (s, c) = theta.sin_cos();
        let p = &mut self.partial;
        p.n += 1.0;
        p.t += t;
        p.tt += t * t;
        p.s += s;
        p.c += c;
        p.ts += t * s;
        p.tc += t * c;
        p.ss += s * s;
        p.sc += s * c;
        p.cc += c * c;
        for (sum, x) in p.x.iter_mut().zip(x_m) {
            sum[0] += x;
            sum[1] += x * t;
            sum[2] += x * s;
            sum[3] += x * c;
        }
    }

    /// The fit over the whole drive periods of the window (tray, frame, armature);
    /// `None` before the first whole period or if the fit is singular.
    pub fn components(&self) -> Option<[DriveComponent; 3]> {
        if self.periods == 0 {
            return None;
        }
        let d = &self.done;
        let g = [
            [d.n, d.t, d.s, d.c],
            [d.t, d.tt, d.ts, d.tc],
            [d.s, d.ts, d.ss, d.sc],
            [d.c, d.tc, d.sc, d.cc],
        ];
        let mut out = [DriveComponent {
            amplitude_m: 0.0,
            phase_rad: 0.0,
            drift_m_s: 0.0,
        }; 3];
        for (o, rhs) in out.iter_mut().zip(d.x) {
            let [_, drift, a, b] = solve4(g, rhs)?;
            *o = DriveComponent {
                amplitude_m: a.hypot(b),
                phase_rad: b.atan2(a),
                drift_m_s: drift,
            };
        }
        Some(out)
    }
}

/// Gaussian elimination with partial pivoting; `None` if singular.
// Index loops: the elimination reads rows and columns of the same matrix.
#[allow(clippy::needless_range_loop)]
fn solve4(mut a: [[f64; 4]; 4], mut b: [f64; 4]) -> Option<[f64; 4]> {
    for col in 0..4 {
        let pivot = (col..4).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() < 1e-300 || !a[pivot][col].is_finite() {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        for row in col + 1..4 {
            let f = a[row][col] / a[col][col];
            for k in col..4 {
                a[row][k] -= f * a[col][k];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; 4];
    for row in (0..4).rev() {
        let mut s = b[row];
        for k in row + 1..4 {
            s -= a[row][k] * x[k];
        }
        x[row] = s / a[row][row];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1e-4;
    const OMEGA: f64 = 314.0;

    fn run(start_tick: u64, ticks: u64, x: impl Fn(f64) -> [f64; 3]) -> DriveLockIn {
        let mut l = DriveLockIn::new(OMEGA);
        for k in start_tick..start_tick + ticks {
            let t = k as f64 * DT;
            l.push(t, x(t));
        }
        l
    }

    #[test]
    fn recovers_amplitude_and_phase_of_an_analytic_sine_with_drift_and_offset() {
        // The paper's steady state at ω = 314: 0.727 mm, phase 0; frame π; plus an
        // armature drift of 0.396 m/s from 2 mm, started mid-period.
        let l = run(1234, 10_000, |t| {
            [
                0.726892e-3 * (OMEGA * t).sin() + 0.1e-3,
                1.031267e-3 * (OMEGA * t + 3.0).sin(),
                1.261885e-3 * (OMEGA * t - 1.0).sin() + 2e-3 + 0.396 * t,
            ]
        });
        let [tray, frame, armature] = l.components().expect("fit");
        assert!(l.periods() >= 48, "{}", l.periods());
        let close = |got: f64, want: f64, tol: f64| {
            assert!((got - want).abs() <= tol, "{got} vs {want}");
        };
        close(tray.amplitude_m, 0.726892e-3, 1e-9);
        close(tray.phase_rad, 0.0, 1e-6);
        close(tray.drift_m_s, 0.0, 1e-9);
        close(frame.amplitude_m, 1.031267e-3, 1e-9);
        close(frame.phase_rad, 3.0, 1e-6);
        close(armature.amplitude_m, 1.261885e-3, 1e-9);
        close(armature.phase_rad, -1.0, 1e-6);
        close(armature.drift_m_s, 0.396, 1e-9);
    }

    #[test]
    fn a_slow_mode_leaks_little_into_the_drive_bin() {
        // 1 mm at 4.56 Hz on top of 0.5 mm at ω, over 1 s: within 1 % of 0.5 mm.
        let l = run(0, 10_000, |t| {
            let x = 0.5e-3 * (OMEGA * t + 0.3).sin() + 1e-3 * (TAU * 4.5561 * t).sin();
            [x, x, x]
        });
        let tray = l.components().expect("fit")[0];
        assert!(
            (tray.amplitude_m - 0.5e-3).abs() < 0.01 * 0.5e-3,
            "{}",
            tray.amplitude_m
        );
    }

    #[test]
    fn reports_nothing_before_a_whole_period_and_restarts_empty() {
        let mut l = run(7, 150, |t| [(OMEGA * t).sin(); 3]);
        assert_eq!(l.components(), None);
        l.restart(OMEGA);
        assert_eq!(l.periods(), 0);
        assert_eq!(DriveLockIn::new(f64::NAN).components(), None);
    }
}
