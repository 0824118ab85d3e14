//! The kinematic conveying run: the tray moves exactly `x1 = A sin(2πF t)` from
//! t = 0, the particle starts on it at rest relative to it, and the mean speed is
//! taken over whole drive periods after a settling time.

use super::config::ConveyingConfig;
use super::particle::{Contact, G_M_S2, Particle, Surface};
use super::tray::{TrayPoint, TrayTick};
use serde::Serialize;
use std::f64::consts::TAU;

/// The fewest ticks a drive period is split into: the tray's quintic within a tick
/// then stays exact to 2e-11 of the amplitude however coarse `dt_s` is.
pub const MIN_TICKS_PER_PERIOD: u64 = 64;

/// A flight this many drive periods long (or longer) makes the run `irregular`.
pub const LONG_FLIGHT_PERIODS: u64 = 4;

/// The particle's motion against the drive, from Γ and the motion's period.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Regime {
    /// Γ ≤ 1: the load never lifts off (the paper's non-detached conveying).
    Sliding,
    /// Γ > 1 and the motion repeats every drive period (detached conveying).
    Throw,
    /// Γ > 1 and the motion repeats every two periods, not every one.
    PeriodDoubled,
    /// Γ > 1 and neither, or a flight of [`LONG_FLIGHT_PERIODS`] periods or more.
    Irregular,
}

impl Regime {
    pub fn name(self) -> &'static str {
        match self {
            Self::Sliding => "sliding",
            Self::Throw => "throw",
            Self::PeriodDoubled => "period_doubled",
            Self::Irregular => "irregular",
        }
    }
}

/// The throw number Γ = A ω² sin β / (g cos α): the tray's peak normal acceleration
/// over gravity's normal part. Above 1 the load lifts off once a period.
pub fn throw_number(config: &ConveyingConfig, amplitude_m: f64, frequency_hz: f64) -> f64 {
    let omega = TAU * frequency_hz;
    amplitude_m * omega * omega * config.throw_angle_deg.to_radians().sin()
        / (G_M_S2 * config.incline_deg.to_radians().cos())
}

/// A kinematic run: tray amplitude and frequency, the longest tick, the periods.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KinematicRun {
    pub amplitude_m: f64,
    /// > 0.
    pub frequency_hz: f64,
    /// The longest tick, s: a period is split into `max(ceil(T / dt_s), 64)` ticks.
    pub dt_s: f64,
    /// Periods before the mean is taken.
    pub settle_periods: u64,
    /// Periods the mean is taken over (≥ 1).
    pub periods: u64,
}

/// One point of the conveying characteristic (the pinned JSON keys).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ConveyingPoint {
    pub frequency_hz: f64,
    pub tray_amplitude_m: f64,
    pub throw_number: f64,
    /// The particle's absolute displacement along the surface over the measured
    /// periods, over their duration, m/s.
    pub mean_speed_m_s: f64,
    pub regime: Regime,
    /// The measured periods' share of time in flight.
    pub flight_fraction: f64,
    /// Their share of time sliding (either way).
    pub slide_fraction: f64,
}

impl KinematicRun {
    /// Ticks per drive period.
    pub fn ticks_per_period(&self) -> u64 {
        let period = 1.0 / self.frequency_hz;
        ((period / self.dt_s).ceil() as u64).max(MIN_TICKS_PER_PERIOD)
    }

    /// Runs the particle on the sine tray and measures it.
    pub fn run(&self, config: &ConveyingConfig) -> ConveyingPoint {
        let surface = Surface::new(config);
        let (a, omega) = (self.amplitude_m, TAU * self.frequency_hz);
        let n = self.ticks_per_period();
        let dt = 1.0 / self.frequency_hz / n as f64;
        // The phase of tick k within its period, exact at every period's start.
        let tray = |k: u64| TrayPoint::sine(a, omega, TAU * k as f64 / n as f64);
        let mut particle = Particle::on_tray(&surface, tray(0));
        let mut repeats = Repeats::new(a, omega);
        let (mut flight_s, mut slide_s, mut start_m) = (0.0, 0.0, 0.0);
        let mut flight_ticks = 0u64;
        let mut long_flight = false;
        for period in 0..self.settle_periods + self.periods {
            let measured = period >= self.settle_periods;
            if period == self.settle_periods {
                start_m = particle.conveyed_m(&surface, tray(0).x_m);
            }
            if measured {
                repeats.push(&particle);
            }
            for k in 0..n {
                let tick = TrayTick::between(tray(k), tray(k + 1), dt);
                let phases = particle.step(&surface, &tick);
                if measured {
                    flight_s += phases.flight_s;
                    slide_s += phases.slide_s;
                }
                flight_ticks = if phases.landings == 0 && particle.contact == Contact::Flight {
                    flight_ticks + 1
                } else {
                    0
                };
                long_flight |= measured && flight_ticks >= LONG_FLIGHT_PERIODS * n;
            }
        }
        repeats.push(&particle);
        let duration_s = self.periods as f64 / self.frequency_hz;
        let end_m = particle.conveyed_m(&surface, tray(n).x_m);
        let throw_number = throw_number(config, a, self.frequency_hz);
        let regime = if throw_number <= 1.0 {
            Regime::Sliding
        } else if long_flight {
            Regime::Irregular
        } else if repeats.every_period {
            Regime::Throw
        } else if repeats.every_second_period {
            Regime::PeriodDoubled
        } else {
            Regime::Irregular
        };
        ConveyingPoint {
            frequency_hz: self.frequency_hz,
            tray_amplitude_m: a,
            throw_number,
            mean_speed_m_s: (end_m - start_m) / duration_s,
            regime,
            flight_fraction: flight_s / duration_s,
            slide_fraction: slide_s / duration_s,
        }
    }
}

/// Whether the particle's state relative to the tray at each period's start repeats
/// after one period, or after two (to 1e-6 of the tray's amplitude and speed).
struct Repeats {
    tol_m: f64,
    tol_m_s: f64,
    last: [Option<Particle>; 2],
    every_period: bool,
    every_second_period: bool,
}

impl Repeats {
    fn new(amplitude_m: f64, omega_rad_s: f64) -> Self {
        Self {
            tol_m: 1e-6 * amplitude_m + 1e-15,
            tol_m_s: 1e-6 * amplitude_m * omega_rad_s + 1e-12,
            last: [None, None],
            every_period: true,
            every_second_period: true,
        }
    }

    fn push(&mut self, p: &Particle) {
        let same = |q: &Option<Particle>| {
            q.is_none_or(|q| {
                q.contact == p.contact
                    && (q.slip_m_s - p.slip_m_s).abs() <= self.tol_m_s
                    && (q.gap_n_m - p.gap_n_m).abs() <= self.tol_m
                    && (q.gap_n_m_s - p.gap_n_m_s).abs() <= self.tol_m_s
            })
        };
        self.every_period &= same(&self.last[1]);
        self.every_second_period &= same(&self.last[0]);
        self.last = [self.last[1], Some(*p)];
    }
}
