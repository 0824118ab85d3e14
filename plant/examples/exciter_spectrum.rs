//! The half-wave supply's current and force spectrum (docs/exciter.md): the
//! default exciter at 314 rad/s, with the gap held at δ0 (masses of 1e15 kg)
//! and on the default damped plant (c2 = 1e6, mu1 = 290, mu_i3 = 500), both in
//! periodic steady state. Prints a Markdown table of the harmonics and writes
//! an SVG plot.
//!
//! `cargo run -p vibroplant-plant --example exciter_spectrum -- docs/img/exciter-spectrum.svg`

use std::f64::consts::{PI, TAU};
use std::fmt::Write as _;
use vibroplant_plant::exciter::{DEFAULT_C2_N_M, ExciterKind, MU0, operating_point};
use vibroplant_plant::{ExciterConfig, PlantParams, Rig, Stepper};

const OMEGA: f64 = 314.0;
/// Ticks per period: dt = T/200 ≈ 1.0006e-4 s, so whole periods are whole ticks
/// and the DFT has no leakage.
const PER_PERIOD: usize = 200;
const HARMONICS: usize = 8;

/// One period of samples at t_k: u_A, i_A, F_A, F_B, p, δ_A.
struct Period {
    rows: Vec<[f64; 6]>,
}

/// Runs `plant` for `periods` and averages the last `keep` periods sample-wise.
fn steady_period(plant: &PlantParams, periods: usize, keep: usize) -> Period {
    let e = ExciterConfig {
        kind: ExciterKind::Electromagnet,
        ..Default::default()
    };
    let dt = TAU / OMEGA / PER_PERIOD as f64;
    let mut rig = Rig::with_stepper(Stepper::electromagnet(plant, dt, e, Some(OMEGA)).unwrap());
    let magnet = e.magnet();
    let mut rows = vec![[0.0; 6]; PER_PERIOD];
    for period in 0..periods {
        for row in rows.iter_mut() {
            let tick = rig.step_coil([0.0; 2]);
            assert!(!rig.is_faulted(), "{:?}", rig.strike());
            let c = tick.coil.unwrap();
            if period >= periods - keep {
                let fa = magnet.force_n(c.current_a[0], c.gap_m[0]);
                let fb = magnet.force_n(c.current_a[1], c.gap_m[1]);
                let sample = [
                    c.voltage_v[0],
                    c.current_a[0],
                    fa,
                    fb,
                    c.force_n,
                    c.gap_m[0],
                ];
                for (r, s) in row.iter_mut().zip(sample) {
                    *r += s / keep as f64;
                }
            }
        }
    }
    Period { rows }
}

/// Amplitude of harmonic `n` of column `col` (the mean for n = 0).
fn harmonic(p: &Period, col: usize, n: usize) -> f64 {
    let (mut c, mut s) = (0.0, 0.0);
    for (k, row) in p.rows.iter().enumerate() {
        let theta = TAU * (n * k) as f64 / PER_PERIOD as f64;
        c += row[col] * theta.cos();
        s += row[col] * theta.sin();
    }
    let scale = if n == 0 { 1.0 } else { 2.0 };
    scale / PER_PERIOD as f64 * c.hypot(s)
}

/// `max(sin θ, 0)`'s Fourier amplitudes: 1/π, ½, then 2/(π(n² − 1)) for even n.
fn half_wave(n: usize) -> f64 {
    match n {
        0 => 1.0 / PI,
        1 => 0.5,
        n if n % 2 == 0 => 2.0 / (PI * ((n * n) as f64 - 1.0)),
        _ => 0.0,
    }
}

fn main() {
    let svg_path = std::env::args().nth(1);
    let e = ExciterConfig {
        kind: ExciterKind::Electromagnet,
        ..Default::default()
    };
    let heavy = PlantParams {
        m_a: 1e15,
        m_n: 1e15,
        m_p: 1e15,
        ..Default::default()
    };
    let plant = PlantParams {
        c2: DEFAULT_C2_N_M,
        mu1: 290.0,
        mu_i3: 500.0,
        ..Default::default()
    };
    let fixed = steady_period(&heavy, 100, 10); // 2 s ≫ τ = 4.5 ms
    let moving = steady_period(&plant, 300, 100); // 6 s, the last 2 s
    let m = e.magnet();
    let (u, r) = (e.voltage_amplitude_v, e.resistance_ohm);
    let l = m.inductance_h(e.air_gap_m);
    println!(
        "Default exciter at ω = {OMEGA} rad/s (U = {u} V, R = {r} Ω, L(δ0) = {:.4} H, ωL = {:.2} Ω)\n",
        l,
        OMEGA * l
    );
    println!(
        "| n | u_A (V) | i_A fixed gap, Fourier (A) | i_A fixed gap, sim (A) | i_A moving gap (A) | F_A fixed gap (N) | F_A moving gap (N) | p fixed gap (N) | p moving gap (N) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for n in 0..HARMONICS {
        let z = r.hypot(n as f64 * OMEGA * l);
        println!(
            "| {n} | {:.2} | {:.4} | {:.4} | {:.4} | {:.2} | {:.2} | {:.2} | {:.2} |",
            harmonic(&fixed, 0, n),
            u * half_wave(n) / z,
            harmonic(&fixed, 1, n),
            harmonic(&moving, 1, n),
            harmonic(&fixed, 2, n),
            harmonic(&moving, 2, n),
            harmonic(&fixed, 4, n),
            harmonic(&moving, 4, n),
        );
    }
    let op = operating_point(&e, &plant, OMEGA);
    println!(
        "\noperating_point: mean current {:.4} A, rms {:.4} A, mean F_A {:.2} N, p at ω {:.2} N",
        op.mean_current_a, op.rms_current_a, op.mean_force_n, op.force_amplitude_n
    );
    // B = μ0·N·i/(2δ) (the flux crosses two gaps), the copper loss R·i_rms².
    for (name, p) in [("gap held", &fixed), ("gap moving", &moving)] {
        let b = |row: &[f64; 6]| MU0 * e.turns * row[1] / (2.0 * row[5]);
        let i_peak = p.rows.iter().map(|r| r[1]).fold(0.0, f64::max);
        let b_mean = p.rows.iter().map(b).sum::<f64>() / PER_PERIOD as f64;
        let b_peak = p.rows.iter().map(b).fold(0.0, f64::max);
        let i_rms = (p.rows.iter().map(|r| r[1] * r[1]).sum::<f64>() / PER_PERIOD as f64).sqrt();
        let gap_min = p.rows.iter().map(|r| r[5]).fold(f64::INFINITY, f64::min);
        println!(
            "{name}: i_A peak {i_peak:.3} A ({:.0} ampere-turns), rms {i_rms:.3} A (copper loss {:.0} W per group); \
             B mean {b_mean:.3} T, peak {b_peak:.3} T; narrowest δ_A {:.3} mm",
            e.turns * i_peak,
            r * i_rms * i_rms,
            gap_min * 1e3
        );
    }
    if let Some(path) = svg_path {
        std::fs::write(&path, svg(&fixed, &moving)).expect("write the SVG");
        eprintln!("wrote {path}");
    }
}

/// Two panels: one period of F_A, F_B and p (fixed and moving gap), and the
/// harmonic amplitudes of p and F_A as bars.
fn svg(fixed: &Period, moving: &Period) -> String {
    let (w, h) = (980.0, 420.0);
    let mut s = String::new();
    let _ = write!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12">
<rect width="{w}" height="{h}" fill="white"/>
"#
    );
    // Left panel: time traces.
    let (x0, y0, pw, ph) = (60.0, 40.0, 420.0, 320.0);
    let (fmin, fmax) = (-700.0, 700.0);
    let px = |k: usize| x0 + pw * k as f64 / PER_PERIOD as f64;
    let py = |f: f64| y0 + ph * (fmax - f) / (fmax - fmin);
    axes(&mut s, x0, y0, pw, ph);
    horizontal_grid(&mut s, &[-600.0, -300.0, 0.0, 300.0, 600.0], py, x0, pw);
    for (k, label) in [
        (0, "0"),
        (50, "T/4"),
        (100, "T/2"),
        (150, "3T/4"),
        (200, "T"),
    ] {
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle">{label}</text>"#,
            px(k),
            y0 + ph + 16.0
        );
    }
    let trace = |s: &mut String, p: &Period, col: usize, color: &str, dash: &str| {
        let points: Vec<String> = (0..=PER_PERIOD)
            .map(|k| format!("{:.1},{:.1}", px(k), py(p.rows[k % PER_PERIOD][col])))
            .collect();
        let _ = writeln!(
            s,
            r#"<polyline fill="none" stroke="{color}" stroke-width="1.6" stroke-dasharray="{dash}" points="{}"/>"#,
            points.join(" ")
        );
    };
    trace(&mut s, fixed, 2, "#1f77b4", "5,3");
    trace(&mut s, fixed, 3, "#ff7f0e", "5,3");
    trace(&mut s, fixed, 4, "#555555", "5,3");
    trace(&mut s, moving, 2, "#1f77b4", "");
    trace(&mut s, moving, 3, "#ff7f0e", "");
    trace(&mut s, moving, 4, "#000000", "");
    let _ = writeln!(
        s,
        r#"<text x="{}" y="24" text-anchor="middle" font-size="14">One period at 314 rad/s: F_A (blue), F_B (orange), p = F_A − F_B (black), N</text>"#,
        x0 + pw / 2.0
    );
    let _ = writeln!(
        s,
        r#"<text x="{}" y="{}" text-anchor="middle">solid: default plant (gap moving) · dashed: gap held at δ0</text>"#,
        x0 + pw / 2.0,
        y0 + ph + 36.0
    );
    // Right panel: harmonic bars.
    let (x0, pw) = (560.0, 380.0);
    let amax = 700.0;
    let by = |a: f64| y0 + ph * (1.0 - a / amax);
    axes(&mut s, x0, y0, pw, ph);
    horizontal_grid(
        &mut s,
        &[0.0, 100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0],
        by,
        x0,
        pw,
    );
    let slot = pw / HARMONICS as f64;
    let bars = [
        (fixed, 2, "#9ecae1"),
        (moving, 2, "#1f77b4"),
        (fixed, 4, "#bbbbbb"),
        (moving, 4, "#000000"),
    ];
    let bw = slot / (bars.len() as f64 + 1.0);
    for n in 0..HARMONICS {
        for (b, (p, col, color)) in bars.iter().enumerate() {
            let a = harmonic(p, *col, n);
            let x = x0 + slot * n as f64 + bw * (b as f64 + 0.5);
            let _ = writeln!(
                s,
                r#"<rect x="{x:.1}" y="{:.1}" width="{bw:.1}" height="{:.1}" fill="{color}"/>"#,
                by(a),
                y0 + ph - by(a)
            );
        }
        let label = if n == 0 {
            "mean".to_owned()
        } else {
            format!("{n}ω")
        };
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{}" text-anchor="middle">{label}</text>"#,
            x0 + slot * (n as f64 + 0.5),
            y0 + ph + 16.0
        );
    }
    let _ = writeln!(
        s,
        r#"<text x="{}" y="24" text-anchor="middle" font-size="14">Harmonic amplitudes, N</text>"#,
        x0 + pw / 2.0
    );
    let legend = [
        ("#9ecae1", "F_A, gap held"),
        ("#1f77b4", "F_A, gap moving"),
        ("#bbbbbb", "p, gap held"),
        ("#000000", "p, gap moving"),
    ];
    for (i, (color, text)) in legend.iter().enumerate() {
        let lx = x0 + 170.0;
        let ly = y0 + 14.0 + 18.0 * i as f64;
        let _ = writeln!(
            s,
            r#"<rect x="{lx}" y="{}" width="12" height="12" fill="{color}"/><text x="{}" y="{}">{text}</text>"#,
            ly - 10.0,
            lx + 18.0,
            ly
        );
    }
    s.push_str("</svg>\n");
    s
}

/// Horizontal grid lines at `values` (at height `y_of(value)`) across the plot from
/// `x0`, `pw` wide, each labelled at its left end.
fn horizontal_grid(s: &mut String, values: &[f64], y_of: impl Fn(f64) -> f64, x0: f64, pw: f64) {
    for &v in values {
        let _ = writeln!(
            s,
            r##"<line x1="{x0}" y1="{y}" x2="{x1}" y2="{y}" stroke="#ddd"/><text x="{tx}" y="{ty}" text-anchor="end">{v}</text>"##,
            y = y_of(v),
            x1 = x0 + pw,
            tx = x0 - 6.0,
            ty = y_of(v) + 4.0
        );
    }
}

fn axes(s: &mut String, x0: f64, y0: f64, w: f64, h: f64) {
    let _ = writeln!(
        s,
        r#"<rect x="{x0}" y="{y0}" width="{w}" height="{h}" fill="none" stroke="black"/>"#
    );
}
