//! Eq. (12)–(20), one function each: the formulas as the paper writes them (eq. (19)
//! as it substitutes it).

use super::DesignInputs;

/// Eq. (12): reactive mass m_p that sets the resonance correction z, kg.
///
/// Equivalent to z² = m_n·(m_a + m_n + m_p) / ((m_n + m_p)·(m_a + m_n)): with
/// c2 → 0, z is the ratio of the tray's partial frequency against frame and
/// reactive mass moving in phase, √(c1·(1/m_a + 1/(m_n + m_p))), to the one
/// against the frame alone, √(c1·(1/m_a + 1/m_n)).
pub fn reactive_mass_kg(m_a_kg: f64, m_n_kg: f64, z: f64) -> f64 {
    let z2 = z * z;
    m_n_kg * (1.0 - z2) * (m_a_kg + m_n_kg) / (z2 * (m_a_kg + m_n_kg) - m_n_kg)
}

/// Eq. (13): reduced mass m_36 of tray and frame, kg.
pub fn reduced_mass_kg(m_a_kg: f64, m_n_kg: f64) -> f64 {
    m_a_kg * m_n_kg / (m_a_kg + m_n_kg)
}

/// Eq. (14)/(15): stiffness m·(ω/z)² that puts the partial frequency √(c/m) at ω/z, N/m.
///
/// With m = m_36 this is the spring set c1 (eq. 14); with m = m_361 one spring c11 (eq. 15).
pub fn tuned_stiffness_n_m(mass_kg: f64, omega_rad_s: f64, z: f64) -> f64 {
    mass_kg * (omega_rad_s / z).powi(2)
}

/// Eq. (16): minimal length l_c of a flat spring's working zone for the spring set c1, m.
pub fn flat_spring_length_m(inputs: &DesignInputs, c1_n_m: f64) -> f64 {
    let n = f64::from(inputs.n_springs);
    let ratio = c1_n_m * inputs.e_pa.powi(2)
        / (inputs.h_m * n * inputs.k_fix * inputs.sigma_allow_pa.powi(3));
    3.0 * inputs.delta_x_m * inputs.k_con * ratio.cbrt()
}

/// Eq. (17): thickness b of a flat spring for the spring set c1 and length l_c, m.
pub fn flat_spring_thickness_m(inputs: &DesignInputs, c1_n_m: f64, l_c_m: f64) -> f64 {
    let n = f64::from(inputs.n_springs);
    (c1_n_m * l_c_m.powi(3) / (inputs.e_pa * inputs.h_m * n * inputs.k_fix)).cbrt()
}

/// Eq. (18): required natural frequency of the isolators ω / z_iso, rad/s.
pub fn isolation_target_rad_s(omega_rad_s: f64, z_iso: f64) -> f64 {
    omega_rad_s / z_iso
}

/// Eq. (19), as substituted: stiffness G·d⁴ / (8·D³·i) of one coil spring, N/m.
pub fn coil_spring_stiffness_n_m(g_pa: f64, wire_d_m: f64, coil_d_m: f64, i_coils: u32) -> f64 {
    g_pa * wire_d_m.powi(4) / (8.0 * coil_d_m.powi(3) * f64::from(i_coils))
}

/// Eq. (20): natural frequency √(c_is·count / M) of the mass M on the isolators, rad/s.
pub fn isolation_frequency_rad_s(c_is_n_m: f64, n_isolators: u32, m_supported_kg: f64) -> f64 {
    (c_is_n_m * f64::from(n_isolators) / m_supported_kg).sqrt()
}
