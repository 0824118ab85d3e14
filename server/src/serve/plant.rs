//! The plant as the loop sees it: the discretized model (built off the RT thread), the
//! state at the current tick, and the fault latch.
//!
//! One tick k takes the state at t_k and the external force held over [t_k, t_{k+1}),
//! returns what the sample of tick k carries (state, accelerations and total force at
//! t_k: the `simulate --csv` row convention) and leaves the state at t_{k+1}.

use crate::config::Config;
use crate::model::{Model, PlantState};
use crate::params::RangeError;
use crate::stepper::Stepper;

/// The state of tick k and the force over [t_k, t_{k+1}).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TickState {
    pub tick: u64,
    /// Displacements (tray, frame, armature), m.
    pub x_m: [f64; 3],
    /// Velocities, m/s.
    pub v_m_s: [f64; 3],
    /// Accelerations at t_k under `force_n`, m/s² (eq. 7).
    pub a_m_s2: [f64; 3],
    /// Total force p applied from t_k (built-in source plus external), N.
    pub force_n: f64,
}

/// Stepper, model and state. Everything is plain fixed-size data: moving a `Plant`
/// (or a new [`Stepper`]) into the loop never allocates.
#[derive(Debug, Clone)]
pub(crate) struct Plant {
    stepper: Stepper,
    model: Model,
    state: PlantState,
    dt_s: f64,
    faulted: bool,
}

impl Plant {
    /// Discretizes the configured plant (the matrix exponential: call off the RT thread).
    pub(crate) fn new(config: &Config) -> Result<Self, RangeError> {
        let dt_s = config.integration.dt_s;
        let stepper = Stepper::new(
            &config.plant,
            dt_s,
            config.integration.integrator,
            config.excitation.sine(),
        )?;
        Ok(Self {
            stepper,
            model: Model::new(&config.plant),
            state: PlantState::default(),
            dt_s,
            faulted: false,
        })
    }

    /// The tick the next [`Plant::step`] runs.
    pub(crate) fn tick(&self) -> u64 {
        self.state.tick
    }

    pub(crate) fn dt_s(&self) -> f64 {
        self.dt_s
    }

    pub(crate) fn is_faulted(&self) -> bool {
        self.faulted
    }

    /// Runs tick k with `external_force_n` held over it. A step that would leave a
    /// non-finite state is not taken: the plant latches faulted, stays at tick k and
    /// the frozen state ([`Plant::hold`]) is returned.
    #[inline]
    pub(crate) fn step(&mut self, external_force_n: f64) -> TickState {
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

    /// The frozen state of a faulted (or paused) plant: tick k with no force applied.
    #[inline]
    pub(crate) fn hold(&self) -> TickState {
        self.sample(&self.state, 0.0)
    }

    /// Back to rest at tick 0; clears a fault.
    pub(crate) fn reset(&mut self) {
        self.state = PlantState::default();
        self.faulted = false;
    }

    /// Takes a new discretization (a `set` of the control plane), keeping the state.
    pub(crate) fn replace_stepper(&mut self, stepper: Stepper, model: Model) {
        self.dt_s = stepper.dt_s();
        self.stepper = stepper;
        self.model = model;
    }

    /// Puts the plant at `z` (tests: a state whose next step overflows).
    #[cfg(test)]
    pub(crate) fn set_z(&mut self, z: [f64; 6]) {
        self.state.z = nalgebra::Vector6::from_column_slice(&z);
    }

    fn sample(&self, state: &PlantState, force_n: f64) -> TickState {
        let x = state.x();
        let v = state.v();
        let a = self.model.acceleration(&x, &v, force_n);
        TickState {
            tick: state.tick,
            x_m: [x[0], x[1], x[2]],
            v_m_s: [v[0], v[1], v[2]],
            a_m_s2: [a[0], a[1], a[2]],
            force_n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::{self, NoForce};

    #[test]
    fn ticks_match_simulate_rows_bit_for_bit() {
        let config = Config::default();
        let mut rows = Vec::new();
        simulate::run(&config, 50, &mut NoForce, Some(&mut rows), 0).unwrap();
        let rows = String::from_utf8(rows).unwrap();
        let mut plant = Plant::new(&config).unwrap();
        for line in rows.lines().take(50) {
            let s = plant.step(0.0);
            let ours = format!(
                "{},{},{},{},{},{},{},{},{}",
                s.tick,
                s.tick as f64 * plant.dt_s(),
                s.x_m[0],
                s.x_m[1],
                s.x_m[2],
                s.v_m_s[0],
                s.v_m_s[1],
                s.v_m_s[2],
                s.force_n
            );
            assert_eq!(ours, line);
        }
    }

    #[test]
    fn non_finite_step_latches_the_fault_and_freezes_the_state() {
        let mut plant = Plant::new(&Config::default()).unwrap();
        plant.step(1.0);
        let tick = plant.tick();
        plant.step(f64::MAX);
        plant.step(f64::MAX);
        let s = plant.step(f64::INFINITY);
        assert!(plant.is_faulted());
        assert!(s.x_m.iter().all(|x| x.is_finite()));
        assert!(plant.tick() <= tick + 2);
        let frozen = plant.hold();
        assert!(frozen.x_m.iter().all(|x| x.is_finite()));
        assert_eq!(frozen.force_n, 0.0);
        plant.reset();
        assert!(!plant.is_faulted());
        assert_eq!(plant.tick(), 0);
    }
}
