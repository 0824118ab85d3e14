//! Numeric guards: every accepted parameter combination discretizes to a finite step
//! and simulates to finite states (or faults cleanly, naming the tick), and every
//! refused one says which key and range — never a hang, never NaN rows. Extreme values:
//! subnormals, 1e±308, huge ratios, random combinations of them.

use rand::{Rng, SeedableRng, rngs::StdRng};
use vibroplant_plant::simulate::{self, NoForce, RunError};
use vibroplant_plant::{PlantConfig, Rig};

const EXTREMES: [f64; 12] = [
    0.0, 4e-324, 1e-310, 1e-300, 1e-12, 1.0, 56.742, 2.313e6, 1e12, 1e100, 1e300, 1e308,
];

/// The paper's masses m_a, m_n, m_p, kg.
const PAPER_M: [f64; 3] = [56.742, 36.055, 3.858];
/// The paper's stiffnesses c1, c2, c_i3, N/m.
const PAPER_C: [f64; 3] = [2.313e6, 0.0, 77e3];

fn config_with(
    m: [f64; 3],
    c: [f64; 3],
    mu: [f64; 3],
    amplitude_n: f64,
    omega: f64,
) -> PlantConfig {
    let mut config = PlantConfig::default();
    let p = &mut config.plant;
    (p.m_a, p.m_n, p.m_p) = (m[0], m[1], m[2]);
    (p.c1, p.c2, p.c_i3) = (c[0], c[1], c[2]);
    (p.mu1, p.mu2, p.mu_i3) = (mu[0], mu[1], mu[2]);
    config.excitation.amplitude_n = amplitude_n;
    config.excitation.omega_rad_s = omega;
    config
}

/// Accepted ⇒ a finite run of `ticks` or a clean `NonFinite` fault; refused ⇒ a
/// one-line message naming a key. Returns whether it was accepted.
fn check(config: &PlantConfig, ticks: u64) -> bool {
    match Rig::new(config) {
        Err(e) => {
            let message = e.to_string();
            assert!(
                message.starts_with("plant") || message.starts_with("excitation"),
                "{message}"
            );
            assert!(!message.contains('\n'), "{message}");
            false
        }
        Ok(_) => {
            match simulate::run(config, ticks, &mut NoForce, None, 0) {
                Ok(run) => assert!(
                    run.peak_m.0.iter().all(|x| x.is_finite()),
                    "{config:?}: {:?}",
                    run.peak_m
                ),
                Err(RunError::NonFinite { tick }) => assert!(tick <= ticks),
                Err(e) => panic!("{config:?}: {e}"),
            }
            true
        }
    }
}

#[test]
fn subnormal_masses_are_refused_naming_the_mass() {
    for (i, key) in ["plant.m_a", "plant.m_n", "plant.m_p"].iter().enumerate() {
        for tiny in [4e-324, 1e-310] {
            let mut m = PAPER_M;
            m[i] = tiny;
            let config = config_with(m, PAPER_C, [0.0; 3], 480.0, 314.0);
            let e = Rig::new(&config).unwrap_err();
            assert_eq!(e.field, *key, "{e}");
        }
    }
}

#[test]
fn tiny_mass_with_huge_stiffness_is_refused_not_a_hang() {
    let config = config_with(
        [1e-300, 36.055, 3.858],
        [1e308, 0.0, 77e3],
        [0.0; 3],
        480.0,
        314.0,
    );
    let e = Rig::new(&config).unwrap_err();
    assert_eq!(e.field, "plant", "{e}");
    assert!(e.to_string().contains("‖A·dt‖₁"), "{e}");
}

#[test]
fn huge_stiffness_is_refused_not_nan_rows() {
    let config = config_with(PAPER_M, [1e308, 0.0, 77e3], [0.0; 3], 480.0, 314.0);
    assert_eq!(Rig::new(&config).unwrap_err().field, "plant");
}

#[test]
fn huge_drive_frequency_is_refused_naming_omega() {
    let config = config_with(PAPER_M, PAPER_C, [0.0; 3], 480.0, 1e308);
    assert_eq!(
        Rig::new(&config).unwrap_err().field,
        "excitation.omega_rad_s"
    );
}

#[test]
fn every_extreme_value_alone_ends_finite_or_refused() {
    let mut accepted = 0;
    for slot in 0..11 {
        for &v in &EXTREMES {
            let mut m = PAPER_M;
            let mut c = PAPER_C;
            let mut mu = [0.0; 3];
            let (mut amplitude, mut omega) = (480.0, 314.0);
            match slot {
                0..=2 => m[slot] = v,
                3..=5 => c[slot - 3] = v,
                6..=8 => mu[slot - 6] = v,
                9 => amplitude = v,
                _ => omega = v,
            }
            let config = config_with(m, c, mu, amplitude, omega);
            if config.validate().is_ok() && check(&config, 2_000) {
                accepted += 1;
            }
        }
    }
    assert!(
        accepted > 40,
        "the guards refuse ordinary plants too: {accepted}"
    );
}

#[test]
fn random_extreme_combinations_end_finite_or_refused() {
    let mut rng = StdRng::seed_from_u64(0x5eed);
    let pick = |rng: &mut StdRng| EXTREMES[rng.random_range(0..EXTREMES.len())];
    let (mut accepted, mut refused) = (0, 0);
    for _ in 0..300 {
        let m = [pick(&mut rng), pick(&mut rng), pick(&mut rng)];
        let c = [pick(&mut rng), pick(&mut rng), pick(&mut rng)];
        let mu = [pick(&mut rng), pick(&mut rng), pick(&mut rng)];
        // Beneath the configuration's ranges (which refuse nearly all of these), the
        // stepper's own guards face every combination.
        let config = config_with(m, c, mu, pick(&mut rng), pick(&mut rng));
        if check(&config, 500) {
            accepted += 1;
        } else {
            refused += 1;
        }
    }
    assert!(
        accepted > 0 && refused > 0,
        "accepted {accepted}, refused {refused}"
    );
}
