//! The electromagnet plant against an independent reference: the coupled ODE of
//! issue 13 written again here from its pinned equations (nothing of
//! `coupled.rs` is called), integrated by `ode_solvers::Dop853` at rtol 1e-12,
//! tick by tick. A held external voltage is constant over each tick; the built-in
//! half-wave is integrated as the continuous `U·max(±sin ωt, 0)`, each tick split
//! at the zero crossings of `sin ωt`. The series diodes: a coil at ψ = 0 whose
//! voltage is not positive stays at ψ = 0; the instant a coil's flux reaches zero
//! is found by root finding on the integration itself and the piece is cut there.
//!
//! Compared at every tick boundary over 0.5 s with `Rig::step_coil`: the largest
//! deviation of each component group (positions, velocities, fluxes) must stay
//! within 1e-7 of that group's peak.

use nalgebra::SVector;
use ode_solvers::{Dop853, System};
use std::f64::consts::PI;
use vibroplant_plant::exciter::{ExciterKind, operating_point};
use vibroplant_plant::{ExciterConfig, PlantConfig, PlantParams, Rig, Source};

/// μ0, H/m (pinned: 4π·1e-7).
const MU0: f64 = 4.0e-7 * PI;

/// The reference state is scaled to O(1) so one absolute tolerance fits all
/// components: positions in mm, velocities in units of 0.1 m/s, flux in 0.1 Wb.
const X_SCALE: f64 = 1e-3;
const V_SCALE: f64 = 0.1;
const PSI_SCALE: f64 = 0.1;
const RTOL: f64 = 1e-12;
const ATOL: f64 = 1e-16;

/// The piece's own clock as a ninth state (in units of T_SCALE), see [`Plant`].
const T_SCALE: f64 = 1e-4;

type Y = SVector<f64, 9>;

/// Where the coil voltages come from over one piece of a tick.
#[derive(Clone, Copy, Debug)]
enum Drive {
    /// Held over the tick (a controller's voltages), V.
    Held([f64; 2]),
    /// `u_A = U·max(sin ωt, 0)`, `u_B = U·max(−sin ωt, 0)`.
    HalfWave { u: f64, omega: f64 },
}

impl Drive {
    fn at(&self, t: f64) -> [f64; 2] {
        match *self {
            Drive::Held(u) => u,
            Drive::HalfWave { u, omega } => {
                let s = u * (omega * t).sin();
                [s.max(0.0), (-s).max(0.0)]
            }
        }
    }
}

/// The pinned equations, with the coils in `blocked` held at ψ = 0.
///
/// Integrated as an autonomous system: time is the ninth state (`t = t_origin +
/// T_SCALE·y[8]`, `ẏ[8] = 1/T_SCALE`) and the solver's own time argument is
/// ignored. ode_solvers 0.6.2's DOP853 tableau has the node `c_12 = 0` instead
/// of 1 (srenevey/ode-solvers PR #42), which corrupts non-autonomous systems
/// (here: steps shrinking with atol until `StiffnessDetected`); the `a`
/// coefficients are right, so an autonomous system is integrated correctly.
#[derive(Clone, Copy, Debug)]
struct Plant {
    t_origin: f64,
    p: PlantParams,
    /// μ0·N²·A_p, H·m.
    k: f64,
    delta0: f64,
    r: f64,
    l_sigma: f64,
    drive: Drive,
    blocked: [bool; 2],
}

impl Plant {
    fn new(p: &PlantParams, e: &ExciterConfig, drive: Drive) -> Self {
        Self {
            t_origin: 0.0,
            p: *p,
            k: MU0 * e.turns * e.turns * e.pole_area_m2,
            delta0: e.air_gap_m,
            r: e.resistance_ohm,
            l_sigma: e.leakage_inductance_h,
            drive,
            blocked: [false; 2],
        }
    }

    /// `dy/dt` in physical units: y = (x1, x2, x3, v1, v2, v3, ψA, ψB).
    fn derivative(&self, t: f64, y: &[f64; 8]) -> [f64; 8] {
        let p = &self.p;
        let [x1, x2, x3, v1, v2, v3, psi_a, psi_b] = *y;
        let s = x3 - x2;
        let gaps = [self.delta0 - s, self.delta0 + s];
        let inductance = |gap: f64| self.k / (2.0 * gap) + self.l_sigma;
        // The smooth continuation i = ψ/L also below ψ = 0 (only ever seen while a
        // piece is integrated past a blocking instant it is then cut at).
        let i = [psi_a / inductance(gaps[0]), psi_b / inductance(gaps[1])];
        let force = |j: usize| self.k * i[j] * i[j] / (4.0 * gaps[j] * gaps[j]);
        let net = force(0) - force(1);
        let f12 = p.c1 * (x1 - x2) + p.mu1 * (v1 - v2);
        let f23 = p.c2 * (x2 - x3) + p.mu2 * (v2 - v3);
        let f_ground = p.c_i3 * x2 + p.mu_i3 * v2;
        let a1 = -f12 / p.m_a;
        let a2 = (f12 - f23 - f_ground - net) / p.m_n;
        let a3 = (f23 + net) / p.m_p;
        let u = self.drive.at(t);
        let coil = |j: usize| {
            if self.blocked[j] {
                0.0
            } else {
                u[j] - self.r * i[j]
            }
        };
        [v1, v2, v3, a1, a2, a3, coil(0), coil(1)]
    }
}

fn scale() -> [f64; 8] {
    [
        X_SCALE, X_SCALE, X_SCALE, V_SCALE, V_SCALE, V_SCALE, PSI_SCALE, PSI_SCALE,
    ]
}

fn to_scaled(y: &[f64; 8]) -> Y {
    let s = scale();
    Y::from_fn(|r, _| if r < 8 { y[r] / s[r] } else { 0.0 })
}

fn from_scaled(y: &Y) -> [f64; 8] {
    let s = scale();
    std::array::from_fn(|r| y[r] * s[r])
}

impl System<f64, Y> for Plant {
    fn system(&self, _t: f64, y: &Y, dy: &mut Y) {
        let t = self.t_origin + T_SCALE * y[8];
        let d = self.derivative(t, &from_scaled(y));
        let s = scale();
        for r in 0..8 {
            dy[r] = d[r] / s[r];
        }
        dy[8] = 1.0 / T_SCALE;
    }
}

/// DOP853 from `(t0, y0)` over `h`.
fn integrate(mut plant: Plant, t0: f64, y0: &[f64; 8], h: f64) -> [f64; 8] {
    if h <= 0.0 {
        return *y0;
    }
    plant.t_origin = t0;
    let mut solver = Dop853::new(plant, 0.0, h, h, to_scaled(y0), RTOL, ATOL);
    solver.set_output(ode_solvers::dop_shared::OutputType::Sparse);
    solver.integrate().expect("DOP853");
    from_scaled(solver.y_out().last().expect("an output"))
}

/// One piece `[t0, t1]` on which the drive is smooth, with the diodes.
fn piece(template: Plant, t0: f64, t1: f64, y: &mut [f64; 8]) {
    let mut plant = template;
    let u_mid = plant.drive.at(0.5 * (t0 + t1));
    for j in 0..2 {
        plant.blocked[j] = y[6 + j] <= 0.0 && u_mid[j] <= 0.0;
        if plant.blocked[j] {
            y[6 + j] = 0.0;
        }
    }
    let mut t = t0;
    loop {
        let end = integrate(plant, t, y, t1 - t);
        // A coil whose flux went through zero: its diode blocked on the way.
        let crossing = (0..2).find(|&j| !plant.blocked[j] && y[6 + j] > 0.0 && end[6 + j] < 0.0);
        let Some(j) = crossing else {
            *y = end;
            break;
        };
        // Illinois regula falsi on the blocking instant, safeguarded by bisection.
        let (mut a, mut fa) = (0.0, y[6 + j]);
        let (mut b, mut fb) = (t1 - t, end[6 + j]);
        let mut side = 0;
        let mut at = end;
        let mut h = b;
        for _ in 0..200 {
            h = (a * fb - b * fa) / (fb - fa);
            if !(h > a && h < b) {
                h = 0.5 * (a + b);
            }
            at = integrate(plant, t, y, h);
            let f = at[6 + j];
            if f.abs() <= 1e-17 || b - a <= 1e-19 {
                break;
            }
            if f > 0.0 {
                (a, fa) = (h, f);
                if side == 1 {
                    fb *= 0.5;
                }
                side = 1;
            } else {
                (b, fb) = (h, f);
                if side == -1 {
                    fa *= 0.5;
                }
                side = -1;
            }
        }
        *y = at;
        y[6 + j] = 0.0;
        plant.blocked[j] = true;
        t += h;
    }
}

/// One tick `[t0, t0 + dt]`, cut at the zero crossings of `sin ωt` for the half-wave.
fn tick(template: Plant, t0: f64, dt: f64, y: &mut [f64; 8]) {
    let t1 = t0 + dt;
    let mut from = t0;
    if let Drive::HalfWave { omega, .. } = template.drive {
        let mut m = (omega * t0 / PI).floor() + 1.0;
        loop {
            let crossing = m * PI / omega;
            if crossing >= t1 {
                break;
            }
            if crossing > from {
                piece(template, from, crossing, y);
                from = crossing;
            }
            m += 1.0;
        }
    }
    piece(template, from, t1, y);
}

/// A small deterministic PRNG (SplitMix64).
struct Prng(u64);

impl Prng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in [lo, hi).
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next() >> 11) as f64 / (1u64 << 53) as f64)
    }
}

/// Random valid exciter and plant parameters around the defaults; `c2` is set
/// 2–4 times the magnets' negative stiffness (above the static check's bound).
fn random_config(rng: &mut Prng, damped: bool, source: Source) -> PlantConfig {
    let mut c = PlantConfig::default();
    let e = &mut c.exciter;
    e.kind = ExciterKind::Electromagnet;
    e.turns = rng.uniform(250.0, 550.0).round();
    e.pole_area_m2 = rng.uniform(4e-4, 9e-4);
    e.air_gap_m = rng.uniform(1.2e-3, 2.5e-3);
    e.resistance_ohm = rng.uniform(5.0, 20.0);
    e.leakage_inductance_h = rng.uniform(0.0, 10e-3);
    e.voltage_amplitude_v = rng.uniform(40.0, 120.0);
    c.excitation.omega_rad_s = rng.uniform(250.0, 380.0);
    c.excitation.source = source;
    let p = &mut c.plant;
    p.m_a *= rng.uniform(0.7, 1.3);
    p.m_n *= rng.uniform(0.7, 1.3);
    p.m_p *= rng.uniform(0.7, 1.3);
    p.c1 *= rng.uniform(0.7, 1.3);
    p.c_i3 *= rng.uniform(0.7, 1.3);
    if damped {
        p.mu1 = rng.uniform(100.0, 500.0);
        p.mu2 = rng.uniform(0.0, 100.0);
        p.mu_i3 = rng.uniform(200.0, 800.0);
    }
    p.c2 = 0.0;
    let op = operating_point(&c.exciter, &c.plant, c.excitation.omega_rad_s);
    c.plant.c2 = rng.uniform(2.0, 4.0) * op.negative_stiffness_n_m;
    c
}

/// A controller's voltage sequence, held per tick: a bipolar sine with an offset
/// and a per-tick jitter, so both diodes block (flux driven to zero by negative
/// voltage) and stay blocked for a while each period.
fn external_voltages(
    rng: &mut Prng,
    amplitude: f64,
    omega: f64,
    ticks: usize,
    dt: f64,
) -> Vec<[f64; 2]> {
    let bias = rng.uniform(-0.3, 0.1) * amplitude;
    let phase = rng.uniform(0.0, 2.0 * PI);
    (0..ticks)
        .map(|k| {
            let s = amplitude * (omega * k as f64 * dt + phase).sin();
            let jitter = 0.1 * amplitude;
            [
                s + bias + rng.uniform(-jitter, jitter),
                -s + bias + rng.uniform(-jitter, jitter),
            ]
        })
        .collect()
}

/// The largest deviation per group relative to the group's peak, over the run.
#[derive(Debug, Default, Clone, Copy)]
struct Deviation {
    err: [f64; 3],
    peak: [f64; 3],
}

impl Deviation {
    fn add(&mut self, sim: &[f64; 8], reference: &[f64; 8]) {
        for (r, (s, q)) in sim.iter().zip(reference).enumerate() {
            let g = match r {
                0..=2 => 0,
                3..=5 => 1,
                _ => 2,
            };
            self.err[g] = self.err[g].max((s - q).abs());
            self.peak[g] = self.peak[g].max(q.abs());
        }
    }
    fn relative(&self) -> [f64; 3] {
        std::array::from_fn(|g| self.err[g] / self.peak[g])
    }
}

/// Steps the reference `y` over tick `k` and returns the coil voltages the
/// simulation under test gets for it: `voltages[k]`, held, or (`None`) none, the
/// reference driving its own half-wave at the configured amplitude and frequency.
fn step_reference(
    config: &PlantConfig,
    voltages: Option<&[[f64; 2]]>,
    k: usize,
    y: &mut [f64; 8],
) -> [f64; 2] {
    let dt = config.integration.dt_s;
    let e = &config.exciter;
    let (u, drive) = match voltages {
        Some(v) => (v[k], Drive::Held(v[k])),
        None => (
            [0.0; 2],
            Drive::HalfWave {
                u: e.voltage_amplitude_v,
                omega: config.excitation.omega_rad_s,
            },
        ),
    };
    tick(Plant::new(&config.plant, e, drive), k as f64 * dt, dt, y);
    u
}

/// Runs the rig and the reference side by side for `ticks`; returns the
/// deviations and how many ticks ended with a blocked (ψ = 0) coil.
fn compare(
    config: &PlantConfig,
    voltages: Option<&[[f64; 2]]>,
    ticks: usize,
) -> (Deviation, usize) {
    let mut rig = Rig::new(config).expect("a valid, stable electromagnet plant");
    assert!(rig.is_electromagnet());
    let mut y = [0.0; 8];
    let mut dev = Deviation::default();
    let mut blocked_ticks = 0;
    for k in 0..ticks {
        let u = step_reference(config, voltages, k, &mut y);
        rig.step_coil(u);
        assert!(!rig.is_faulted(), "tick {k}: {:?}", rig.strike());
        let s = rig.state();
        let sim: [f64; 8] = std::array::from_fn(|r| if r < 6 { s.z[r] } else { s.flux_wb[r - 6] });
        dev.add(&sim, &y);
        if y[6] == 0.0 || y[7] == 0.0 {
            blocked_ticks += 1;
        }
    }
    (dev, blocked_ticks)
}

const TICKS: usize = 5000; // 0.5 s at dt = 1e-4
const TOLERANCE: f64 = 1e-7;

fn check(name: &str, config: &PlantConfig, voltages: Option<&[[f64; 2]]>) -> [f64; 3] {
    let (dev, blocked) = compare(config, voltages, TICKS);
    let rel = dev.relative();
    eprintln!(
        "{name}: max|state − ref|/peak: positions {:.2e}, velocities {:.2e}, fluxes {:.2e} \
         (peaks {:.3e} m, {:.3e} m/s, {:.3e} Wb; {blocked} ticks ending with a blocked coil)",
        rel[0], rel[1], rel[2], dev.peak[0], dev.peak[1], dev.peak[2]
    );
    assert!(
        rel.iter().all(|&r| r <= TOLERANCE),
        "{name}: {rel:?} of peak ({config:?})"
    );
    if voltages.is_some() {
        assert!(
            blocked > 100,
            "{name}: the diodes must block ({blocked} ticks)"
        );
    }
    rel
}

#[test]
fn default_electromagnet_plant_matches_dop853_under_the_half_wave_and_a_bipolar_sequence() {
    for damped in [false, true] {
        let mut c = PlantConfig::default();
        c.exciter.kind = ExciterKind::Electromagnet;
        c.plant.c2 = vibroplant_plant::exciter::DEFAULT_C2_N_M;
        if damped {
            c.plant.mu1 = 290.0;
            c.plant.mu_i3 = 500.0;
        }
        check(&format!("default half-wave damped={damped}"), &c, None);
        c.excitation.source = Source::External;
        let mut rng = Prng(99);
        let v = external_voltages(&mut rng, 80.0, 314.0, TICKS, c.integration.dt_s);
        check(&format!("default external damped={damped}"), &c, Some(&v));
    }
}

/// True when the rig runs `voltages` (or its built-in supply) for `ticks`
/// without the armature striking the core.
fn stays_off_the_core(config: &PlantConfig, voltages: Option<&[[f64; 2]]>, ticks: usize) -> bool {
    let mut rig = match Rig::new(config) {
        Ok(rig) => rig,
        Err(refused) => {
            eprintln!("drawn again: refused at start: {refused}");
            return false;
        }
    };
    for k in 0..ticks {
        rig.step_coil(voltages.map_or([0.0; 2], |v| v[k]));
        if rig.is_faulted() {
            let op = operating_point(
                &config.exciter,
                &config.plant,
                config.excitation.omega_rad_s,
            );
            eprintln!(
                "drawn again: {:?}, damped = {}, margin {:.2}: struck at tick {k} ({:?})",
                config.excitation.source,
                !config.plant.is_undamped(),
                op.stiffness_margin,
                rig.strike()
            );
            return false;
        }
    }
    true
}

#[test]
fn random_electromagnet_plants_match_dop853_for_both_supplies_damped_and_undamped() {
    let mut rng = Prng(0x5eed_e1ec);
    let mut worst = [0.0f64; 3];
    let mut struck = 0;
    for case in 0..4 {
        for damped in [false, true] {
            for source in [Source::Internal, Source::External] {
                // Statically stable (Rig::new accepts it) is not enough for every
                // drive: a draw whose armature strikes the core within the run (a
                // bipolar drive near a resonance) is drawn again, and counted.
                let (c, voltages) = loop {
                    let c = random_config(&mut rng, damped, source);
                    let voltages = (source == Source::External).then(|| {
                        let omega = c.excitation.omega_rad_s * rng.uniform(0.8, 1.2);
                        external_voltages(
                            &mut rng,
                            c.exciter.voltage_amplitude_v,
                            omega,
                            TICKS,
                            c.integration.dt_s,
                        )
                    });
                    if stays_off_the_core(&c, voltages.as_deref(), TICKS) {
                        break (c, voltages);
                    }
                    struck += 1;
                    assert!(struck < 16, "too many draws strike the core");
                };
                let rel = check(
                    &format!("case {case} {source:?} damped={damped}"),
                    &c,
                    voltages.as_deref(),
                );
                for g in 0..3 {
                    worst[g] = worst[g].max(rel[g]);
                }
            }
        }
    }
    eprintln!(
        "worst over 16 random cases (positions, velocities, fluxes): {:.2e} {:.2e} {:.2e}; \
         {struck} draws struck the core and were drawn again",
        worst[0], worst[1], worst[2]
    );
}

/// Max deviation per group relative to the group's peak of `Coupled` with
/// `substeps` RK4 substeps per tick against the reference, over `ticks`.
fn substep_error(
    config: &PlantConfig,
    voltages: Option<&[[f64; 2]]>,
    substeps: u32,
    ticks: usize,
) -> f64 {
    use vibroplant_plant::coupled::Coupled;
    use vibroplant_plant::{MassState, Model};
    let dt = config.integration.dt_s;
    let e = &config.exciter;
    let omega = voltages.is_none().then_some(config.excitation.omega_rad_s);
    let coupled = Coupled::with_substeps(&Model::new(&config.plant), *e, omega, dt, substeps);
    let mut state = MassState::default();
    let mut y = [0.0; 8];
    let mut dev = Deviation::default();
    for k in 0..ticks {
        let u = step_reference(config, voltages, k, &mut y);
        coupled.step(&mut state, u).expect("no strike");
        state.tick += 1;
        let sim: [f64; 8] = std::array::from_fn(|r| {
            if r < 6 {
                state.z[r]
            } else {
                state.flux_wb[r - 6]
            }
        });
        dev.add(&sim, &y);
    }
    dev.relative().into_iter().fold(0.0, f64::max)
}

#[test]
fn rk4_substeps_converge_to_the_reference_at_fourth_order() {
    use vibroplant_plant::Model;
    use vibroplant_plant::coupled::Coupled;
    let mut c = PlantConfig::default();
    c.exciter.kind = ExciterKind::Electromagnet;
    c.plant.c2 = vibroplant_plant::exciter::DEFAULT_C2_N_M;
    c.plant.mu1 = 290.0;
    c.plant.mu_i3 = 500.0;
    let auto = Coupled::auto_substeps(&Model::new(&c.plant), &c.exciter, c.integration.dt_s);
    let ticks = 2000;
    let v = external_voltages(&mut Prng(7), 80.0, 314.0, ticks, c.integration.dt_s);
    for (name, voltages) in [("half-wave", None), ("external bipolar", Some(&v[..]))] {
        let errors: Vec<(u32, f64)> = [1, 2, 4, 8, auto]
            .iter()
            .map(|&n| (n, substep_error(&c, voltages, n, ticks)))
            .collect();
        let orders: Vec<f64> = errors
            .windows(2)
            .take(3)
            .map(|w| (w[0].1 / w[1].1).log2())
            .collect();
        eprintln!(
            "{name}: max error / peak after 0.2 s with n substeps per tick: {} (auto = {auto}); observed orders {:.2?}",
            errors
                .iter()
                .map(|(n, e)| format!("n={n}: {e:.2e}"))
                .collect::<Vec<_>>()
                .join(", "),
            orders
        );
        assert!(orders.iter().all(|&o| o > 3.5), "{name}: {errors:?}");
        assert!(errors.last().unwrap().1 < TOLERANCE);
    }
}
