//! [`Rig`]: the plant tick by tick, under the one sample convention every output
//! shares.
//!
//! Tick k takes the state at t_k = k·dt and the external force held over
//! [t_k, t_{k+1}); it yields a [`Tick`] — that state, the accelerations at t_k
//! (eq. 7) and the total force p applied from t_k (built-in source plus external)
//! — and leaves the plant at t_{k+1}. The rows of `simulate --csv`, the rows of
//! `serve --record` and the wire `PlantState` are all built from a [`Tick`]
//! (rows through [`Tick::write_csv`]), so a replay can match them to the bit.

use std::io::{self, Write};

use crate::config::PlantConfig;
use crate::coupled::{CoilSample, Strike};
use crate::model::MassState;
use crate::params::RangeError;
use crate::sensors::{Sensed, SensorConfig};
use crate::stepper::Stepper;

/// The columns of [`Tick::write_csv`] (`simulate --csv`; a recording adds `flags`).
pub const CSV_HEADER: &str = "tick,t_s,x1_m,x2_m,x3_m,v1_m_s,v2_m_s,v3_m_s,force_n";

/// The columns an electromagnet plant's rows add after [`CSV_HEADER`]'s: the coil
/// voltages applied from t_k, currents, flux linkages, gaps, and the sensors.
pub const COIL_COLUMNS: &str =
    "u_a_v,u_b_v,i_a_a,i_b_a,psi_a_wb,psi_b_wb,gap_a_m,gap_b_m,accel_v,i_a_sensed_a,i_b_sensed_a";

/// The header of an electromagnet plant's rows: [`CSV_HEADER`] then [`COIL_COLUMNS`].
pub fn csv_header(electromagnet: bool) -> String {
    if electromagnet {
        format!("{CSV_HEADER},{COIL_COLUMNS}")
    } else {
        CSV_HEADER.to_owned()
    }
}

/// What the sample of tick k carries: the state at t_k and the force over
/// [t_k, t_{k+1}).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tick {
    pub tick: u64,
    /// `t_k = k · dt`, s.
    pub t_s: f64,
    /// Displacements (tray, frame, armature), m.
    pub x_m: [f64; 3],
    /// Velocities, m/s.
    pub v_m_s: [f64; 3],
    /// Accelerations at t_k under `force_n`, m/s² (eq. 7).
    pub a_m_s2: [f64; 3],
    /// Total force p applied from t_k (built-in source plus external), N. For an
    /// electromagnet plant the magnets' net force at t_k (it varies over the tick).
    pub force_n: f64,
    /// The coils at t_k, for an electromagnet plant.
    pub coil: Option<CoilSample>,
    /// The tray accelerometer and current sensors at t_k.
    pub sensed: Sensed,
}

impl Tick {
    /// Writes the row in [`CSV_HEADER`]'s columns, then `flags` when given (the
    /// recording's extra column). Floats print as the shortest text that parses
    /// back to the same `f64`.
    pub fn write_csv(&self, out: &mut (impl Write + ?Sized), flags: Option<u32>) -> io::Result<()> {
        let (x, v) = (&self.x_m, &self.v_m_s);
        write!(
            out,
            "{},{},{},{},{},{},{},{},{}",
            self.tick, self.t_s, x[0], x[1], x[2], v[0], v[1], v[2], self.force_n
        )?;
        if let Some(c) = &self.coil {
            let s = &self.sensed;
            write!(
                out,
                ",{},{},{},{},{},{},{},{},{},{},{}",
                c.voltage_v[0],
                c.voltage_v[1],
                c.current_a[0],
                c.current_a[1],
                c.flux_wb[0],
                c.flux_wb[1],
                c.gap_m[0],
                c.gap_m[1],
                s.accel_v,
                s.current_a[0],
                s.current_a[1]
            )?;
        }
        match flags {
            Some(flags) => writeln!(out, ",{flags}"),
            None => writeln!(out),
        }
    }
}

/// A plant stepped tick by tick: the stepper (which owns its model), the state,
/// and a fault latch. Plain fixed-size data: moving a `Rig` or a new
/// [`Stepper`] into a real-time loop never allocates, and neither does
/// [`Rig::step`].
#[derive(Debug, Clone)]
pub struct Rig {
    stepper: Stepper,
    state: MassState,
    faulted: bool,
    /// Why it faulted, when the armature struck the core.
    strike: Option<Strike>,
    sensors: SensorConfig,
}

impl Rig {
    /// The configured plant at rest at tick 0 (discretizes: call off any real-time thread).
    pub fn new(config: &PlantConfig) -> Result<Self, RangeError> {
        let mut rig = Self::with_stepper(Stepper::from_config(config)?);
        rig.sensors = config.sensors;
        Ok(rig)
    }

    /// A plant at rest at tick 0, stepped by `stepper`, with the default sensors.
    pub fn with_stepper(stepper: Stepper) -> Self {
        Self {
            stepper,
            state: MassState::default(),
            faulted: false,
            strike: None,
            sensors: SensorConfig::default(),
        }
    }

    /// True for an electromagnet plant (its input is [`Rig::step_coil`]'s voltages).
    pub fn is_electromagnet(&self) -> bool {
        self.stepper.coupled().is_some()
    }

    /// The gap and group of the strike that faulted the rig, if one did.
    pub fn strike(&self) -> Option<Strike> {
        self.strike
    }

    /// The tick the next [`Rig::step`] runs.
    pub fn tick(&self) -> u64 {
        self.state.tick
    }

    pub fn dt_s(&self) -> f64 {
        self.stepper.dt_s()
    }

    pub fn stepper(&self) -> &Stepper {
        &self.stepper
    }

    /// The state the next [`Rig::step`] starts from.
    pub fn state(&self) -> &MassState {
        &self.state
    }

    /// True once a step would have left the finite range (see [`Rig::step`]).
    pub fn is_faulted(&self) -> bool {
        self.faulted
    }

    /// Runs tick k with `external_force_n` held over it and returns its sample. A
    /// step that would leave a non-finite state is not taken: the rig latches
    /// faulted, stays at tick k and returns the frozen state ([`Rig::hold`]).
    #[inline]
    pub fn step(&mut self, external_force_n: f64) -> Tick {
        if self.is_electromagnet() {
            return self.step_coil([0.0; 2]);
        }
        let before = self.state;
        let mut after = before;
        let force_n = self.stepper.step(&mut after, external_force_n);
        if after.is_finite() && force_n.is_finite() {
            self.state = after;
            self.sample(&before, force_n)
        } else {
            self.faulted = true;
            self.hold()
        }
    }

    /// Runs tick k of an electromagnet plant with the coil voltages `voltage_v`
    /// (groups A, B) held over it, and returns its sample. A strike of the armature
    /// on the core (a gap below `exciter.min_gap_m`) or a non-finite step latches
    /// the fault like [`Rig::step`]; [`Rig::strike`] says which.
    #[inline]
    pub fn step_coil(&mut self, voltage_v: [f64; 2]) -> Tick {
        let before = self.state;
        let Some(coil) = self.stepper.coil_sample(&before, voltage_v) else {
            return self.step(0.0);
        };
        let mut after = before;
        match self.stepper.step_coil(&mut after, voltage_v) {
            Ok(()) if after.is_finite() && coil.force_n.is_finite() => {
                self.state = after;
                self.sample_coil(&before, coil)
            }
            outcome => {
                self.strike = outcome.err();
                self.faulted = true;
                self.hold()
            }
        }
    }

    /// The current state with no force applied: what a paused or faulted plant shows.
    #[inline]
    pub fn hold(&self) -> Tick {
        match self.stepper.coil_sample(&self.state, [0.0; 2]) {
            Some(coil) => {
                let mut tick = self.sample_coil(&self.state, coil);
                tick.force_n = 0.0;
                let v = tick.v_m_s;
                let a = self
                    .stepper
                    .model()
                    .acceleration(&self.state.x(), &v.into(), 0.0);
                // The tray's acceleration does not depend on p (the magnets act on
                // frame and armature), so the accelerometer read above agrees.
                tick.a_m_s2 = [a[0], a[1], a[2]];
                tick
            }
            None => self.sample(&self.state, 0.0),
        }
    }

    /// The current state with the force the next [`Rig::step`] would apply under
    /// `external_force_n`: the last row of a run.
    pub fn peek(&mut self, external_force_n: f64) -> Tick {
        if let Some(coil) = self.stepper.coil_sample(&self.state, [0.0; 2]) {
            return self.sample_coil(&self.state, coil);
        }
        let force_n = self.stepper.internal_force_n(self.state.tick) + external_force_n;
        self.sample(&self.state, force_n)
    }

    /// Back to rest at tick 0; clears a fault.
    pub fn reset(&mut self) {
        self.state = MassState::default();
        self.faulted = false;
        self.strike = None;
    }

    /// [`Rig::peek`] for an electromagnet plant under the voltages `voltage_v`.
    pub fn peek_coil(&mut self, voltage_v: [f64; 2]) -> Tick {
        match self.stepper.coil_sample(&self.state, voltage_v) {
            Some(coil) => self.sample_coil(&self.state, coil),
            None => self.peek(0.0),
        }
    }

    /// Takes a new discretization (a parameter change while running), keeping the
    /// state and the tick.
    pub fn retune(&mut self, stepper: Stepper) {
        self.stepper = stepper;
    }

    /// Puts the plant at `state` (tests: a state whose next step overflows).
    pub fn set_state(&mut self, state: MassState) {
        self.state = state;
    }

    #[inline]
    fn sample(&self, state: &MassState, force_n: f64) -> Tick {
        let (x, v) = (state.x(), state.v());
        let a = self.stepper.model().acceleration(&x, &v, force_n);
        Tick {
            tick: state.tick,
            t_s: state.tick as f64 * self.stepper.dt_s(),
            x_m: [x[0], x[1], x[2]],
            v_m_s: [v[0], v[1], v[2]],
            a_m_s2: [a[0], a[1], a[2]],
            force_n,
            coil: None,
            sensed: self.sensors.read(state.tick, a[0], [0.0; 2]),
        }
    }

    #[inline]
    fn sample_coil(&self, state: &MassState, coil: CoilSample) -> Tick {
        let mut tick = self.sample(state, coil.force_n);
        tick.sensed = self
            .sensors
            .read(state.tick, tick.a_m_s2[0], coil.current_a);
        tick.coil = Some(coil);
        tick
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_finite_step_latches_the_fault_and_freezes_the_state() {
        let mut rig = Rig::new(&PlantConfig::default()).unwrap();
        rig.step(1.0);
        let tick = rig.tick();
        rig.step(f64::MAX);
        rig.step(f64::MAX);
        let s = rig.step(f64::INFINITY);
        assert!(rig.is_faulted());
        assert!(s.x_m.iter().all(|x| x.is_finite()));
        assert!(rig.tick() <= tick + 2);
        let frozen = rig.hold();
        assert!(frozen.x_m.iter().all(|x| x.is_finite()));
        assert_eq!(frozen.force_n, 0.0);
        rig.reset();
        assert!(!rig.is_faulted());
        assert_eq!(rig.tick(), 0);
    }

    #[test]
    fn a_tick_carries_the_state_before_the_step_and_the_force_over_it() {
        let mut rig = Rig::new(&PlantConfig::default()).unwrap();
        let first = rig.step(0.0);
        assert_eq!((first.tick, first.x_m, first.force_n), (0, [0.0; 3], 0.0));
        let second = rig.step(0.0);
        assert_eq!(second.tick, 1);
        assert_eq!(second.t_s, 1.0 * rig.dt_s());
        // P sin(ω t_1), from the exactly rotated oscillator.
        assert!((second.force_n - 480.0 * (314.0 * 1e-4f64).sin()).abs() < 1e-9);
        assert!(second.x_m[2] > 0.0, "the armature moved under +p");
    }

    #[test]
    fn csv_row_has_the_header_columns_and_optional_flags() {
        let mut rig = Rig::new(&PlantConfig::default()).unwrap();
        rig.step(0.0);
        let tick = rig.step(2.5);
        let mut plain = Vec::new();
        tick.write_csv(&mut plain, None).unwrap();
        let plain = String::from_utf8(plain).unwrap();
        assert_eq!(
            plain.trim_end().split(',').count(),
            CSV_HEADER.split(',').count()
        );
        let mut flagged = Vec::new();
        tick.write_csv(&mut flagged, Some(5)).unwrap();
        assert_eq!(
            String::from_utf8(flagged).unwrap(),
            format!("{},5\n", plain.trim_end())
        );
        let fields: Vec<f64> = plain
            .trim_end()
            .split(',')
            .map(|f| f.parse().unwrap())
            .collect();
        assert_eq!(fields[2].to_bits(), tick.x_m[0].to_bits());
        assert_eq!(fields[8].to_bits(), tick.force_n.to_bits());
    }

    #[test]
    fn a_held_electromagnet_tick_senses_the_acceleration_it_shows() {
        let mut config = PlantConfig::default();
        config.exciter.kind = crate::ExciterKind::Electromagnet;
        config.plant.c2 = crate::exciter::DEFAULT_C2_N_M;
        let mut rig = Rig::new(&config).unwrap();
        for _ in 0..50 {
            rig.step_coil([100.0, 0.0]);
        }
        let stepped = rig.peek_coil([0.0; 2]);
        let held = rig.hold();
        let coil = held.coil.expect("the coils of an electromagnet plant");
        assert!(coil.current_a[0] > 0.0 && stepped.force_n > 0.0, "{coil:?}");
        assert_eq!(held.force_n, 0.0);
        // Held: no force on frame and armature; the tray's acceleration (and so the
        // accelerometer) is the same either way, p does not act on the tray.
        let g = 9.806_65;
        let want_v = held.a_m_s2[0] / g * config.sensors.accel_v_per_g;
        assert!(
            (held.sensed.accel_v - want_v).abs() <= 1e-12 * want_v.abs().max(1e-9),
            "{} V vs {want_v} V",
            held.sensed.accel_v
        );
        assert_eq!(held.a_m_s2[0], stepped.a_m_s2[0]);
        assert_ne!(held.a_m_s2[1], stepped.a_m_s2[1]);
        assert_eq!(held.sensed.current_a, coil.current_a);
    }
}
