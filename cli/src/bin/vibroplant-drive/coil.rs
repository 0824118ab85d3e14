//! `coil`: what a commercial feeder controller does on an electromagnet plant
//! (`exciter.kind = "electromagnet"`), sensing only what a drive sees — the tray
//! accelerometer (`accel_sensor_v`) and its own coil currents
//! (`coil_current_sensed_a`), never a position.
//!
//! - **Half-wave output** at a free drive frequency f, sampled per tick:
//!   `u_A = U·max(sin θ, 0)`, `u_B = U·max(−sin θ, 0)`, θ = 2π f t.
//! - **Soft start**: U ramps from 0 to `start_voltage_v` over `soft_start_s`.
//! - **Resonance search**: f steps across the band at the held U; after
//!   `settle_s` at each step, the amplitude per ampere (accelerometer amplitude at
//!   f, per RMS sensed coil current) is measured over `measure_periods` whole
//!   periods. The best step and its neighbours give the peak by a parabola; the
//!   drive holds that frequency.
//! - **Amplitude regulation** while holding: a PI on U (clamped to
//!   `[0, max_voltage_v]`) makes the accelerometer's amplitude at f equal to
//!   `(2π f)²·target_tray_m`, once per measuring window.
//! - **Re-search**: once regulated, the amplitude per ampere² (the force goes as
//!   the current squared, so it does not move with U) is remembered; when it
//!   drops by more than `research_drop` (a load change detunes the plant), U is
//!   frozen at its regulated value and the band is swept again.

use std::f64::consts::TAU;

use vibroplant_schemas::PlantState;

pub use crate::controller::CoilPhase;
use crate::controller::{CoilReport, Controller, Report};
use crate::estimator::{LastTick, Oscillator};

/// Standard gravity, m/s² (the accelerometer's g).
pub const G: f64 = 9.806_65;

/// Settings of a [`CoilDrive`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoilConfig {
    /// Step of the server. Unit: s.
    pub dt_s: f64,
    /// Tray displacement amplitude to hold at the drive frequency. Unit: m.
    pub target_tray_m: f64,
    /// Drive frequency without a search (and after the soft start's ramp when
    /// searching, until the sweep begins). Unit: Hz.
    pub frequency_hz: f64,
    /// Resonance search band, lowest and highest frequency. Unit: Hz.
    pub band_hz: (f64, f64),
    /// Search the band (otherwise hold `frequency_hz`). Unit: bool.
    pub search: bool,
    /// Frequency step of the sweep. Unit: Hz.
    pub step_hz: f64,
    /// Time at each sweep step before measuring. Unit: s.
    pub settle_s: f64,
    /// Whole drive periods per measuring window. Unit: count.
    pub measure_periods: u32,
    /// The soft start's ramp of U. Unit: s.
    pub soft_start_s: f64,
    /// U at the end of the soft start (the voltage of the first search). Unit: V.
    pub start_voltage_v: f64,
    /// The regulator's largest U. Unit: V.
    pub max_voltage_v: f64,
    /// Proportional gain, V per g of acceleration amplitude error. Unit: V/g.
    pub kp_v_per_g: f64,
    /// Integral gain, V per g·s of acceleration amplitude error. Unit: V/(g·s).
    pub ki_v_per_g_s: f64,
    /// Relative drop of the amplitude per ampere² that starts a new search. Unit: none.
    pub research_drop: f64,
    /// The accelerometer's sensitivity (`sensors.accel_v_per_g`). Unit: V/g.
    pub accel_v_per_g: f64,
    /// Real time: ticks ahead the voltages are sent (0: on arrival). Unit: ticks.
    pub lead_ticks: u64,
}

impl CoilConfig {
    pub const DEFAULT_TARGET_MM: f64 = 0.4;
    pub const DEFAULT_FREQUENCY_HZ: f64 = 50.0;
    pub const DEFAULT_BAND_HZ: (f64, f64) = (45.0, 55.0);
    pub const DEFAULT_STEP_HZ: f64 = 0.5;
    pub const DEFAULT_SETTLE_S: f64 = 0.4;
    pub const DEFAULT_MEASURE_PERIODS: u32 = 5;
    pub const DEFAULT_SOFT_START_S: f64 = 0.5;
    pub const DEFAULT_START_VOLTAGE_V: f64 = 50.0;
    pub const DEFAULT_MAX_VOLTAGE_V: f64 = 120.0;
    pub const DEFAULT_KP_V_PER_G: f64 = 3.0;
    pub const DEFAULT_KI_V_PER_G_S: f64 = 20.0;
    pub const DEFAULT_RESEARCH_DROP: f64 = 0.2;
    pub const DEFAULT_ACCEL_V_PER_G: f64 = 0.3;
    /// 4.8 ms at 10 kHz: a controller descheduled for less keeps the half-wave
    /// going; below the server's 64-tick window.
    pub const DEFAULT_LEAD_TICKS: u64 = 48;

    /// The defaults with `target_tray_m`.
    pub fn new(target_tray_m: f64) -> Self {
        Self {
            dt_s: 1e-4,
            target_tray_m,
            frequency_hz: Self::DEFAULT_FREQUENCY_HZ,
            band_hz: Self::DEFAULT_BAND_HZ,
            search: true,
            step_hz: Self::DEFAULT_STEP_HZ,
            settle_s: Self::DEFAULT_SETTLE_S,
            measure_periods: Self::DEFAULT_MEASURE_PERIODS,
            soft_start_s: Self::DEFAULT_SOFT_START_S,
            start_voltage_v: Self::DEFAULT_START_VOLTAGE_V,
            max_voltage_v: Self::DEFAULT_MAX_VOLTAGE_V,
            kp_v_per_g: Self::DEFAULT_KP_V_PER_G,
            ki_v_per_g_s: Self::DEFAULT_KI_V_PER_G_S,
            research_drop: Self::DEFAULT_RESEARCH_DROP,
            accel_v_per_g: Self::DEFAULT_ACCEL_V_PER_G,
            lead_ticks: Self::DEFAULT_LEAD_TICKS,
        }
    }

    /// The sweep's frequencies: from the band's low end in `step_hz` up to its
    /// high end (included when the band is a whole number of steps).
    pub fn sweep_hz(&self, index: usize) -> Option<f64> {
        let (lo, hi) = self.band_hz;
        let f = lo + index as f64 * self.step_hz;
        (f <= hi + 1e-9 * hi).then_some(f)
    }
}

/// One measuring window over whole drive periods: the accelerometer's lock-in at
/// the drive phase, and the mean square of the sensed currents.
#[derive(Debug, Clone, Copy, Default)]
struct CoilWindow {
    /// The cycle count at which the window opened; `None` until the next cycle
    /// boundary opens it.
    from_cycle: Option<u64>,
    sin: f64,
    cos: f64,
    square_current: f64,
    samples: u64,
    /// Tick of the first sample.
    start_tick: u64,
}

/// A completed window.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Measured {
    accel_m_s2: f64,
    current_rms_a: f64,
    /// Tick of the window's first sample.
    start_tick: u64,
}

impl CoilWindow {
    /// Adds the sample at phase `oscillator` (advanced to the sample's tick);
    /// returns the window when it spans `periods` whole periods.
    fn push(
        &mut self,
        osc: &Oscillator,
        periods: u32,
        accel: f64,
        current: [f64; 2],
    ) -> Option<Measured> {
        let cycle = osc.cycles();
        let Some(from) = self.from_cycle else {
            // Open at the first sample of a new cycle.
            self.from_cycle = Some(cycle + 1);
            return None;
        };
        if cycle < from {
            return None;
        }
        let mut done = None;
        if cycle >= from + u64::from(periods) {
            if self.samples > 0 {
                let n = self.samples as f64;
                done = Some(Measured {
                    accel_m_s2: 2.0 * self.sin.hypot(self.cos) / n,
                    current_rms_a: (self.square_current / n).sqrt(),
                    start_tick: self.start_tick,
                });
            }
            *self = Self {
                from_cycle: Some(cycle),
                ..Self::default()
            };
        }
        if self.samples == 0 {
            self.start_tick = osc.tick();
        }
        let (s, c) = osc.theta_rad().sin_cos();
        self.sin += accel * s;
        self.cos += accel * c;
        self.square_current += 0.5 * (current[0] * current[0] + current[1] * current[1]);
        self.samples += 1;
        done
    }

    /// Starts over at the next cycle boundary.
    fn restart(&mut self) {
        *self = Self::default();
    }
}

/// The peak of a parabola through `(x−h, a)`, `(x, b)`, `(x+h, c)` with `b` the
/// largest: `x + h·(a − c) / (2(a − 2b + c))`, kept within `[x − h/2, x + h/2]`.
pub fn parabola_peak(x: f64, h: f64, a: f64, b: f64, c: f64) -> f64 {
    let den = a - 2.0 * b + c;
    if den >= 0.0 {
        return x;
    }
    x + (h * (a - c) / (2.0 * den)).clamp(-0.5 * h, 0.5 * h)
}

/// The drive; see the module's documentation.
#[derive(Debug, Clone)]
pub struct CoilDrive {
    config: CoilConfig,
    osc: Oscillator,
    anchored: bool,
    /// Tick of θ = 0 (the soft start's start).
    anchor_tick: u64,
    last_tick: LastTick,
    phase: CoilPhase,
    /// Half-wave amplitude. Unit: V.
    u_v: f64,
    window: CoilWindow,
    last: Option<Measured>,
    /// Search: index of the step, its first tick, and the metric of every step.
    step: usize,
    step_from_tick: u64,
    metrics: Vec<f64>,
    searches: u32,
    search_voltage_v: Option<f64>,
    best_hz: Option<f64>,
    searched_at_s: Option<f64>,
    /// Hold: the PI's previous error (g), consecutive regulated windows, the
    /// remembered amplitude per ampere² and consecutive windows below it.
    last_error_g: Option<f64>,
    regulated: u32,
    reference: Option<f64>,
    reference_voltage_v: f64,
    dropped: u32,
    /// Hold: windows to skip after entering (the frequency just changed).
    skip: u32,
    voltages: [f64; 2],
}

impl CoilDrive {
    pub fn new(config: CoilConfig) -> Self {
        let f0 = if config.search {
            config.band_hz.0
        } else {
            config.frequency_hz
        };
        let steps = ((config.band_hz.1 - config.band_hz.0) / config.step_hz).floor() as usize + 1;
        Self {
            config,
            osc: Oscillator::new(TAU * f0, config.dt_s, 0),
            anchored: false,
            anchor_tick: 0,
            last_tick: LastTick::default(),
            phase: CoilPhase::SoftStart,
            u_v: 0.0,
            window: CoilWindow::default(),
            last: None,
            step: 0,
            step_from_tick: 0,
            metrics: Vec::with_capacity(steps),
            searches: 0,
            search_voltage_v: None,
            best_hz: None,
            searched_at_s: None,
            last_error_g: None,
            regulated: 0,
            reference: None,
            reference_voltage_v: config.start_voltage_v,
            dropped: 0,
            skip: 0,
            voltages: [0.0; 2],
        }
    }

    pub fn frequency_hz(&self) -> f64 {
        self.osc.omega_rad_s() / TAU
    }

    fn set_frequency(&mut self, hz: f64) {
        self.osc.set_omega(TAU * hz);
        self.window.restart();
    }

    /// Target acceleration amplitude at the current frequency, m/s².
    fn accel_target(&self) -> f64 {
        let w = self.osc.omega_rad_s();
        w * w * self.config.target_tray_m
    }

    fn elapsed_s(&self) -> f64 {
        self.osc.tick().saturating_sub(self.anchor_tick) as f64 * self.config.dt_s
    }

    /// (Re)starts at θ = 0 at `tick`: soft start from U = 0.
    fn anchor(&mut self, tick: u64) {
        let fresh = Self::new(self.config);
        let metrics = std::mem::take(&mut self.metrics);
        *self = fresh;
        self.metrics = metrics;
        self.metrics.clear();
        self.osc = Oscillator::new(self.osc.omega_rad_s(), self.config.dt_s, tick);
        self.anchored = true;
        self.anchor_tick = tick;
    }

    fn start_search(&mut self, voltage_v: f64) {
        self.phase = CoilPhase::Search;
        self.u_v = voltage_v;
        self.searches += 1;
        self.search_voltage_v = Some(voltage_v);
        self.step = 0;
        self.metrics.clear();
        self.step_from_tick = self.osc.tick();
        self.set_frequency(self.config.band_hz.0);
    }

    fn enter_hold(&mut self, hz: f64) {
        self.phase = CoilPhase::Hold;
        self.set_frequency(hz);
        self.last_error_g = None;
        self.regulated = 0;
        self.reference = None;
        self.dropped = 0;
        self.skip = 1;
    }

    /// The voltages of the oscillator's tick.
    fn output(&mut self) -> [f64; 2] {
        self.voltages = self.half_wave(self.osc.theta_rad());
        self.voltages
    }

    /// `(U·max(sin θ, 0), U·max(−sin θ, 0))` at the current U.
    fn half_wave(&self, theta_rad: f64) -> [f64; 2] {
        let s = theta_rad.sin();
        [self.u_v * s.max(0.0), self.u_v * (-s).max(0.0)]
    }

    fn on_window(&mut self, m: Measured) {
        self.last = Some(m);
        let c = self.config;
        match self.phase {
            CoilPhase::SoftStart => {}
            CoilPhase::Search => {
                let settled_ticks = (c.settle_s / c.dt_s).round() as u64;
                if m.start_tick < self.step_from_tick + settled_ticks {
                    return;
                }
                let metric = if m.current_rms_a > 0.0 {
                    m.accel_m_s2 / m.current_rms_a
                } else {
                    0.0
                };
                self.metrics.push(metric);
                self.step += 1;
                self.step_from_tick = self.osc.tick();
                match c.sweep_hz(self.step) {
                    Some(f) => self.set_frequency(f),
                    None => {
                        let best = self.peak();
                        self.best_hz = Some(best);
                        self.searched_at_s = Some(self.osc.tick() as f64 * c.dt_s);
                        self.enter_hold(best);
                    }
                }
            }
            CoilPhase::Hold => {
                if self.skip > 0 {
                    self.skip -= 1;
                    return;
                }
                let target = self.accel_target();
                let error_g = (target - m.accel_m_s2) / G;
                let window_s = f64::from(c.measure_periods) / self.frequency_hz();
                let delta = c.kp_v_per_g * (error_g - self.last_error_g.unwrap_or(error_g))
                    + c.ki_v_per_g_s * error_g * window_s;
                self.last_error_g = Some(error_g);
                self.u_v = (self.u_v + delta).clamp(0.0, c.max_voltage_v);
                if !c.search || m.current_rms_a <= 0.0 {
                    return;
                }
                let per_square = m.accel_m_s2 / (m.current_rms_a * m.current_rms_a);
                match self.reference {
                    None => {
                        if (error_g * G / target).abs() < 0.03 {
                            self.regulated += 1;
                        } else {
                            self.regulated = 0;
                        }
                        if self.regulated >= 3 {
                            self.reference = Some(per_square);
                            self.reference_voltage_v = self.u_v;
                        }
                    }
                    Some(reference) => {
                        if per_square < (1.0 - c.research_drop) * reference {
                            self.dropped += 1;
                        } else {
                            self.dropped = 0;
                        }
                        if self.dropped >= 2 {
                            // A load change: sweep again at the voltage that held the
                            // target before it (not at a regulator's wound-up U).
                            let u = self.reference_voltage_v.min(self.u_v);
                            self.start_search(u);
                        }
                    }
                }
            }
        }
    }

    /// The sweep's best frequency: the largest amplitude per ampere, refined by
    /// a parabola through it and its neighbours.
    fn peak(&self) -> f64 {
        let c = &self.config;
        let m = &self.metrics;
        let best = m
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map_or(0, |(i, _)| i);
        let f = c.sweep_hz(best).unwrap_or(c.band_hz.0);
        if best == 0 || best + 1 >= m.len() {
            return f;
        }
        parabola_peak(f, c.step_hz, m[best - 1], m[best], m[best + 1])
    }

    pub fn coil_report(&self) -> CoilReport {
        let m = self.last;
        CoilReport {
            phase: self.phase,
            frequency_hz: self.frequency_hz(),
            voltage_amplitude_v: self.u_v,
            accel_amplitude_m_s2: m.map(|m| m.accel_m_s2),
            accel_target_m_s2: self.accel_target(),
            current_rms_a: m.map(|m| m.current_rms_a),
            accel_per_ampere: m
                .filter(|m| m.current_rms_a > 0.0)
                .map(|m| m.accel_m_s2 / m.current_rms_a),
            searches: self.searches,
            search_voltage_v: self.search_voltage_v,
            best_frequency_hz: self.best_hz,
            searched_at_s: self.searched_at_s,
            saturated: self.u_v >= self.config.max_voltage_v,
        }
    }
}

impl Controller for CoilDrive {
    fn start(&mut self, tick: u64) -> f64 {
        self.anchor(tick);
        self.output();
        0.0
    }

    fn update(&mut self, state: &PlantState) -> f64 {
        let tick = state.tick;
        let arrival = self.last_tick.arrive(tick);
        if !self.anchored || arrival.restarted {
            self.anchor(tick + 1);
            self.output();
            return 0.0;
        }
        if !arrival.duplicate && tick >= self.osc.tick() {
            self.osc.advance_to(tick);
            let accel = state.accel_sensor_v / self.config.accel_v_per_g * G;
            let periods = self.config.measure_periods;
            if let Some(m) =
                self.window
                    .push(&self.osc, periods, accel, state.coil_current_sensed_a)
            {
                self.on_window(m);
            }
        }
        self.osc.advance_to(tick + 1);
        if self.phase == CoilPhase::SoftStart {
            let c = self.config;
            let ramp = if c.soft_start_s > 0.0 {
                (self.elapsed_s() / c.soft_start_s).min(1.0)
            } else {
                1.0
            };
            self.u_v = c.start_voltage_v * ramp;
            if ramp >= 1.0 {
                if c.search {
                    self.start_search(c.start_voltage_v);
                } else {
                    self.enter_hold(c.frequency_hz);
                }
            }
        }
        self.output();
        0.0
    }

    fn voltages_v(&self) -> Option<[f64; 2]> {
        Some(self.voltages)
    }

    fn lead_ticks(&self) -> u64 {
        self.config.lead_ticks
    }

    /// At the current U and frequency, the phase carried on from the oscillator's
    /// tick.
    fn voltages_at_v(&self, tick: u64) -> [f64; 2] {
        let mut osc = self.osc;
        osc.advance_to(tick);
        self.half_wave(osc.theta_rad())
    }

    fn report(&self) -> Report {
        let w = self.osc.omega_rad_s();
        Report {
            tray_amplitude_m: self.last.map(|m| m.accel_m_s2 / (w * w)),
            tray_phase_rad: None,
            drive_amplitude_n: 0.0,
            omega_rad_s: w,
            natural_omega_rad_s: None,
            saturated: self.u_v >= self.config.max_voltage_v,
            coil: Some(self.coil_report()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{self, CoilRig, DT_S};

    #[test]
    fn parabola_peak_finds_the_vertex() {
        // y = −(x − 1.2)²: samples at 0.5, 1, 1.5 → peak 1.2 within the clamp.
        let y = |x: f64| -(x - 1.2) * (x - 1.2);
        let p = parabola_peak(1.0, 0.5, y(0.5), y(1.0), y(1.5));
        assert!((p - 1.2).abs() < 1e-12, "{p}");
    }

    #[test]
    #[ignore = "a probe: prints the plant's amplitude per ampere over 40-60 Hz"]
    fn probe_accel_per_ampere() {
        for m_a in [56.742, 70.0] {
            let config = sim::electromagnet(m_a);
            for u in [50.0] {
                let mut line = format!("m_a {m_a} U {u}:");
                for i in 0..=20 {
                    let f = 40.0 + i as f64;
                    line += &format!(" {f}:{:.2}", sim::accel_per_ampere(&config, u, f));
                }
                eprintln!("{line}");
            }
        }
    }

    /// Runs the drive offline; returns the samples (t, tray x1) of the last
    /// `tail_s` and the drive.
    fn run_offline(
        config: CoilConfig,
        seconds: f64,
        change: Option<(u64, f64)>,
    ) -> (Vec<f64>, f64, CoilDrive) {
        let mut drive = CoilDrive::new(config);
        let mut rig = CoilRig::new(&sim::electromagnet(56.742));
        let mut tray = Vec::new();
        let ticks = (seconds / DT_S) as u64;
        let mut last_freq = 0.0;
        let mut since = 0;
        let mut t0 = 0.0;
        sim::close_loop(
            &mut drive,
            &mut rig,
            ticks,
            |k, rig| {
                if let Some((at, m_a)) = change
                    && k == at
                {
                    rig.set_config(&sim::electromagnet(m_a));
                }
            },
            |step| {
                let r = step.report.coil.unwrap();
                if step.state.tick % 5000 == 0 && std::env::var_os("COIL_TRACE").is_some() {
                    eprintln!(
                        "t {:6.2} {:?} f {:.3} U {:.2} accel {:?} target {:.3} a/I {:?}",
                        step.state.sim_time_s,
                        r.phase,
                        r.frequency_hz,
                        r.voltage_amplitude_v,
                        r.accel_amplitude_m_s2,
                        r.accel_target_m_s2,
                        r.accel_per_ampere
                    );
                }
                let f = r.frequency_hz;
                if f != last_freq {
                    last_freq = f;
                    since = 0;
                    tray.clear();
                    t0 = step.state.sim_time_s;
                }
                since += 1;
                tray.push(step.state.x_m[0]);
            },
        );
        let f = drive.frequency_hz();
        // The last whole periods at the final frequency.
        let per = (1.0 / (f * DT_S)).round() as usize;
        let periods = (tray.len() / per).min(50);
        let keep = tray.split_off(tray.len() - periods * per);
        let t_keep = t0 + (since - keep.len()) as f64 * DT_S;
        let amp = sim::lock_in(&keep, t_keep, TAU * f);
        (keep, amp, drive)
    }

    #[test]
    fn offline_fixed_frequency_regulates_the_tray_within_2_percent() {
        let config = CoilConfig {
            search: false,
            ..CoilConfig::new(0.4e-3)
        };
        let (_, amp, drive) = run_offline(config, 4.0, None);
        eprintln!("offline 50 Hz: tray {amp:e} m, {:?}", drive.coil_report());
        assert!((amp / 0.4e-3 - 1.0).abs() < 0.02, "{amp}");
    }

    #[test]
    fn offline_search_finds_the_best_frequency_and_searches_again_after_a_load_change() {
        let config = CoilConfig::new(0.4e-3);
        let (_, amp, drive) = run_offline(config, 30.0, Some((160_000, 70.0)));
        let r = drive.coil_report();
        eprintln!("offline search: tray {amp:e} m, {r:?}");
        let u = r.search_voltage_v.unwrap();
        let want = sim::best_frequency_hz(&sim::electromagnet(70.0), u, (45.0, 55.0));
        let before = sim::best_frequency_hz(&sim::electromagnet(56.742), 50.0, (45.0, 55.0));
        eprintln!("reference: 70 kg at {u} V: {want} Hz; 56.742 kg at 50 V: {before} Hz");
        assert_eq!(r.searches, 2, "{r:?}");
        assert!(
            (r.frequency_hz / want - 1.0).abs() < 0.01,
            "{r:?} vs {want}"
        );
        assert!((amp / 0.4e-3 - 1.0).abs() < 0.02, "{amp}");
    }
}
