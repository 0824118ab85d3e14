//! `vibroplant design | response | modes | simulate`: the paper reproduced through
//! the real binary, pinned output formats, determinism, and bad input.

use crate::support::{HOSTILE_VALUES, bin, run_bounded, simulate_force_from};
use serde_json::Value;
use std::path::PathBuf;
use std::process::{Command, Output};

fn run(args: &[&str]) -> Output {
    Command::new(bin()).args(args).output().unwrap()
}

/// Runs the binary and fails with its stderr unless it exits 0.
fn run_ok(args: &[&str]) -> Output {
    let out = run(args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn json(args: &[&str]) -> Value {
    serde_json::from_slice(&run_ok(args).stdout).unwrap()
}

fn tmp_dir() -> PathBuf {
    std::env::temp_dir().join(format!("vibroplant-cli-{}", std::process::id()))
}

/// The test binary removes its scratch directory when it exits.
extern "C" fn remove_tmp_dir() {
    let _ = std::fs::remove_dir_all(tmp_dir());
}

fn tmp(name: &str) -> PathBuf {
    static REGISTER: std::sync::Once = std::sync::Once::new();
    // SAFETY: atexit with a plain `extern "C" fn()` that only removes a directory.
    REGISTER.call_once(|| unsafe {
        libc::atexit(remove_tmp_dir);
    });
    let dir = tmp_dir();
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A failing run: exit code ≠ 0 and exactly one line on stderr containing `needles`.
fn refused(args: &[&str], needles: &[&str]) {
    let out = run(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{args:?} succeeded");
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "{args:?}: not one line: {err}"
    );
    for n in needles {
        assert!(err.contains(n), "{args:?}: `{n}` not in: {err}");
    }
}

/// An object's keys, sorted (JSON objects are unordered).
fn keys(v: &Value) -> Vec<String> {
    let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
    k.sort();
    k
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap()
}

#[test]
fn response_json_has_the_pinned_shape_and_keeps_omega_order() {
    let v = json(&[
        "response", "--omega", "628", "--omega", "157", "--omega", "314", "--json",
    ]);
    assert_eq!(keys(&v), ["natural_frequencies_hz", "points"]);
    let nat: Vec<f64> = v["natural_frequencies_hz"]
        .as_array()
        .unwrap()
        .iter()
        .map(f)
        .collect();
    assert!(
        nat.windows(2).all(|w| w[0] <= w[1]),
        "not ascending: {nat:?}"
    );
    let points = v["points"].as_array().unwrap();
    let omegas: Vec<f64> = points.iter().map(|p| f(&p["omega_rad_s"])).collect();
    assert_eq!(omegas, [628.0, 157.0, 314.0]);
    for p in points {
        assert_eq!(
            keys(p),
            ["amplitude_m", "frequency_hz", "omega_rad_s", "phase_rad"]
        );
        assert_eq!(p["amplitude_m"].as_array().unwrap().len(), 3);
    }
}

#[test]
fn modes_json_has_the_pinned_shape_and_the_paper_plants_frequencies() {
    let v = json(&["modes", "--json"]);
    assert_eq!(keys(&v), ["modes", "natural_frequencies_hz"]);
    for m in v["modes"].as_array().unwrap() {
        assert_eq!(keys(m), ["frequency_hz", "shape"]);
    }
    let nat: Vec<f64> = v["natural_frequencies_hz"]
        .as_array()
        .unwrap()
        .iter()
        .map(f)
        .collect();
    // c2 = 0: the free armature (0 Hz), the tray and frame together on the
    // isolators, and the tray against the frame just above 50 Hz (z ≈ 0.97).
    assert_eq!(nat[0], 0.0);
    let (m_a, m_n, c1, c_i3) = (56.742f64, 36.055f64, 2.313e6f64, 77000.0f64);
    // Two-mass closed form: ω² = roots of m_a m_n ω⁴ − (c1 (m_a + m_n) + c_i3 m_a) ω² + c1 c_i3 = 0.
    let (a, b, c) = (m_a * m_n, -(c1 * (m_a + m_n) + c_i3 * m_a), c1 * c_i3);
    let disc = (b * b - 4.0 * a * c).sqrt();
    let hz = |w2: f64| w2.sqrt() / (2.0 * std::f64::consts::PI);
    let (lo, hi) = (hz((-b - disc) / (2.0 * a)), hz((-b + disc) / (2.0 * a)));
    assert!((nat[1] - lo).abs() < 1e-9 * lo, "{} vs {lo}", nat[1]);
    assert!((nat[2] - hi).abs() < 1e-9 * hi, "{} vs {hi}", nat[2]);
    let z = 314.0 / (2.0 * std::f64::consts::PI) / nat[2];
    assert!((0.95..0.98).contains(&z), "z = {z}");
    let modes = v["modes"].as_array().unwrap();
    assert_eq!(modes[0]["shape"], serde_json::json!([0.0, 0.0, 1.0]));
    let modes_stderr = String::from_utf8_lossy(&run(&["modes"]).stderr).to_string();
    assert!(modes_stderr.contains("armature is free"), "{modes_stderr}");
}

#[test]
fn design_reproduces_the_papers_printed_values() {
    let v = json(&["design", "--json"]);
    let rows = v["rows"].as_array().unwrap();
    let ours = |q: &str| f(&rows.iter().find(|r| r["quantity"] == q).unwrap()["ours"]);
    assert!((ours("m_p") - 3.858).abs() < 5e-4);
    assert!((ours("c_1") - 2.313e6).abs() < 5e2);
    assert!((ours("c_11") - 2.891e5).abs() < 50.0);
    assert!((ours("Omega_is") - 62.8).abs() < 0.05);
    assert!((ours("c_is") - 77000.0).abs() < 0.5);
    assert!((ours("Omega_is_computed") - 61.85).abs() < 0.005);
}

#[test]
fn design_exciter_gives_the_operating_point_and_the_verdict_serve_would_give() {
    let stable = json(&["design", "--json", "--exciter", "--set", "plant.c2=1e6"]);
    let e = &stable["exciter"];
    // The half-wave's mean current is U/(pi R) whatever the gap (docs/exciter.md).
    let (u, r) = (86.0, 10.0);
    assert!((f(&e["mean_current_a"]) - u / (std::f64::consts::PI * r)).abs() < 1e-12);
    assert!((f(&e["stiffness_margin"]) - 1e6 / f(&e["negative_stiffness_n_m"])).abs() < 1e-9);
    assert_eq!(e["stable"], true, "{e}");
    assert!(e["refusal"].is_null(), "{e}");
    assert!(stable["rows"].is_array(), "the design's own keys stay");

    // The paper's c2 ~ 0: the armature would strike the core; refused as serve does.
    let free = json(&["design", "--json", "--exciter"]);
    assert_eq!(free["exciter"]["stable"], false);
    let refusal = free["exciter"]["refusal"].as_str().unwrap();
    assert!(refusal.contains("plant.c2"), "{refusal}");
    let simulated = run(&[
        "simulate",
        "--set",
        "exciter.kind=electromagnet",
        "--duration",
        "0.01",
    ]);
    assert!(!simulated.status.success());
    assert!(
        String::from_utf8_lossy(&simulated.stderr).contains("plant.c2"),
        "{}",
        String::from_utf8_lossy(&simulated.stderr)
    );

    let text = run(&["design", "--exciter", "--set", "plant.c2=1e6"]);
    let text = String::from_utf8(text.stdout).unwrap();
    assert!(text.contains("Design calculator"), "{text}");
    assert!(text.contains("mean current U/(pi R)"), "{text}");
    assert!(text.contains("verdict: stable"), "{text}");
    // Without --exciter, the design table alone (its output is unchanged).
    let plain = String::from_utf8(run(&["design"]).stdout).unwrap();
    assert!(!plain.contains("exciter"), "{plain}");
}

#[test]
fn simulate_csv_is_byte_identical_across_runs_and_starts_at_rest() {
    let (a, b) = (tmp("det_a.csv"), tmp("det_b.csv"));
    for p in [&a, &b] {
        run_ok(&[
            "simulate",
            "--duration",
            "0.3",
            "--csv",
            p.to_str().unwrap(),
        ]);
    }
    let (ta, tb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert_eq!(ta, tb);
    let text = String::from_utf8(ta).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("tick,t_s,x1_m,x2_m,x3_m,v1_m_s,v2_m_s,v3_m_s,force_n")
    );
    assert_eq!(lines.next(), Some("0,0,0,0,0,0,0,0,0"));
    assert_eq!(text.lines().count(), 1 + 3001);
}

#[test]
fn replaying_a_simulate_csv_with_an_external_source_is_bit_identical() {
    // Internal run → CSV; the same forces replayed as an external, held force are
    // NOT the internal sine (that is integrated exactly), so replay an external
    // staircase instead: simulate → replay → same bits.
    let src = tmp("replay_src.csv");
    run_ok(&[
        "simulate",
        "--set",
        "excitation.source=\"external\"",
        "--duration",
        "0.05",
        "--csv",
        src.to_str().unwrap(),
    ]);
    // Write a force column by hand: a staircase of held forces.
    let text = std::fs::read_to_string(&src).unwrap();
    let mut forced = String::from("tick,force_n\n");
    for k in 0..text.lines().count() - 1 {
        forced += &format!("{k},{}\n", ((k / 37) as f64 * 0.731).sin() * 300.0);
    }
    let forces = tmp("replay_forces.csv");
    std::fs::write(&forces, forced).unwrap();
    let (a, b) = (tmp("replay_a.csv"), tmp("replay_b.csv"));
    for p in [&a, &b] {
        simulate_force_from(&forces, p);
    }
    let a_text = std::fs::read_to_string(&a).unwrap();
    assert_eq!(a_text, std::fs::read_to_string(&b).unwrap());
    // Replaying the replay's own output reproduces it bit for bit.
    let c = tmp("replay_c.csv");
    simulate_force_from(&a, &c);
    let c_text = std::fs::read_to_string(&c).unwrap();
    let states = |t: &str| {
        t.lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_owned())
            .collect::<Vec<_>>()
    };
    assert_eq!(states(&a_text), states(&c_text));
    assert!(a_text.lines().nth(100).unwrap().split(',').nth(2).unwrap() != "0");
}

#[test]
fn cases_a_and_b_scale_every_amplitude_with_p_and_c_d_lower_the_tray_and_frame() {
    let peaks = |case: &str| -> Vec<f64> {
        let v = json(&["simulate", "--case", case, "--duration", "1.6", "--json"]);
        v["peak_abs_x_last_0_1_s_m"]
            .as_array()
            .unwrap()
            .iter()
            .map(f)
            .collect()
    };
    let nominal = peaks("nominal");
    for (case, ratio) in [("a", 0.5), ("b", 1.5)] {
        let p = peaks(case);
        for i in 0..3 {
            let r = p[i] / nominal[i];
            assert!((r - ratio).abs() < 1e-12, "case {case} mass {i}: ratio {r}");
        }
    }
    // Case d (100 Hz) is far from every mode: lower tray and frame peaks even with
    // the undamped transients. Case c (25 Hz) is not, from rest: the undamped
    // 4.56 Hz mode it excites never decays (docs/paper-reproduction.md), so the
    // paper's claim holds for c in the steady state only.
    let d = peaks("d");
    assert!(
        d[0] < nominal[0] && d[1] < nominal[1],
        "case d: {d:?} vs {nominal:?}"
    );
    let c = peaks("c");
    assert!(c[0] > nominal[0], "case c: {c:?} vs {nominal:?}");
    // The steady state (eq. 11): lower for both c and d.
    let v = json(&[
        "response", "--omega", "157", "--omega", "314", "--omega", "628", "--json",
    ]);
    let a = |i: usize, m: usize| f(&v["points"][i]["amplitude_m"][m]);
    for m in 0..2 {
        assert!(a(0, m) < a(1, m) && a(2, m) < a(1, m));
    }
}

#[test]
fn bad_input_is_refused_with_one_line_naming_the_field_and_range() {
    refused(
        &["modes", "--set", "plant.m_a=-1"],
        &["plant.m_a", "-1", "> 0"],
    );
    refused(
        &["response", "--set", "plant.m_n=nan"],
        &["plant.m_n", "NaN", "> 0"],
    );
    refused(
        &["simulate", "--set", "plant.mu1=-3"],
        &["plant.mu1", ">= 0"],
    );
    refused(
        &["modes", "--set", "plant.bogus=1"],
        &["plant.bogus", "valid keys", "plant.m_a"],
    );
    refused(
        &["modes", "--set", "nosuch.key=1"],
        &["nosuch.key", "valid keys"],
    );
    refused(&["modes", "--set", "plant.m_a"], &["KEY=VALUE"]);
    refused(
        &[
            "simulate",
            "--integrator",
            "rk4",
            "--set",
            "integration.dt_s=0.01",
        ],
        &["integration.dt_s", "0.01", "stability region"],
    );
    let unknown = tmp("unknown.toml");
    std::fs::write(&unknown, "[plant]\nm_a = 50\nspring = 3\n").unwrap();
    refused(
        &["modes", "--config", unknown.to_str().unwrap()],
        &["plant.spring", "valid keys"],
    );
    let malformed = tmp("malformed.toml");
    std::fs::write(&malformed, "[plant]\nm_a = = 5\n").unwrap();
    refused(
        &["modes", "--config", malformed.to_str().unwrap()],
        &["malformed TOML", "line 2"],
    );
    let negative = tmp("negative.toml");
    std::fs::write(&negative, "[plant]\nm_p = -3.858\n").unwrap();
    refused(
        &["modes", "--config", negative.to_str().unwrap()],
        &["plant.m_p", "-3.858", "finite and > 0 and <= 1e6 (kg)"],
    );
    let wrong_type = tmp("wrong_type.toml");
    std::fs::write(&wrong_type, "[plant]\nm_p = \"heavy\"\n").unwrap();
    refused(
        &["modes", "--config", wrong_type.to_str().unwrap()],
        &["plant"],
    );
}

#[test]
fn set_overrides_one_key_of_the_file() {
    let file = tmp("override.toml");
    std::fs::write(&file, "[plant]\nc2 = 10\nm_a = 70\n").unwrap();
    let from_file = json(&["modes", "--config", file.to_str().unwrap(), "--json"]);
    let overridden = json(&[
        "modes",
        "--config",
        file.to_str().unwrap(),
        "--set",
        "plant.c2=1500",
        "--json",
    ]);
    let direct = json(&[
        "modes",
        "--set",
        "plant.m_a=70",
        "--set",
        "plant.c2=1500",
        "--json",
    ]);
    assert_ne!(from_file, overridden);
    assert_eq!(overridden, direct);
}

#[test]
fn plots_are_written() {
    let afc = tmp("afc.svg");
    let th = tmp("th.svg");
    assert!(
        run(&[
            "response",
            "--from-hz",
            "1",
            "--to-hz",
            "100",
            "--points",
            "500",
            "--plot",
            afc.to_str().unwrap()
        ])
        .status
        .success()
    );
    assert!(
        run(&[
            "simulate",
            "--duration",
            "0.5",
            "--plot",
            th.to_str().unwrap()
        ])
        .status
        .success()
    );
    for p in [afc, th] {
        assert!(std::fs::read_to_string(&p).unwrap().starts_with("<svg"));
    }
}

#[test]
fn simulate_with_a_subnormal_mass_is_refused_not_a_hang() {
    refused(&["simulate", "--set", "plant.m_a=1e-310"], &["plant.m_a"]);
    refused(&["simulate", "--set", "plant.m_p=4e-324"], &["plant.m_p"]);
    refused(
        &[
            "simulate",
            "--set",
            "plant.m_a=1e-300",
            "--set",
            "plant.c1=1e10",
        ],
        &["plant", "‖A·dt‖₁"],
    );
}

#[test]
fn simulate_with_huge_stiffness_or_drive_frequency_is_refused_not_nan_rows() {
    refused(
        &["simulate", "--set", "plant.c1=1e308", "--json"],
        &["plant.c1 = 1e308", "<= 1e10 (N/m)"],
    );
    // In range, but far too stiff for its mass at this step.
    refused(
        &[
            "simulate",
            "--set",
            "plant.c1=1e10",
            "--set",
            "plant.m_a=1e-3",
            "--json",
        ],
        &["plant", "‖A·dt‖₁"],
    );
    refused(
        &[
            "simulate",
            "--set",
            "excitation.omega_rad_s=1e308",
            "--json",
        ],
        &["excitation.omega_rad_s"],
    );
}

#[test]
fn simulate_that_overflows_stops_at_the_tick_and_writes_no_non_finite_row() {
    let csv = tmp("overflow.csv");
    // A force no configuration allows (excitation.amplitude_n <= 1e6 N), given as a
    // stimulus: the step at 10 ms overflows the armature at once.
    let out = run(&[
        "simulate",
        "--stimulus",
        "step",
        "--stimulus-n",
        "1e308",
        "--step-at-s",
        "0.01",
        "--set",
        "plant.m_p=1e-6",
        "--duration",
        "1",
        "--csv",
        csv.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "overflow accepted: {err}");
    assert!(err.contains("finite range"), "{err}");
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(
        text.lines().count() > 50,
        "the rows before the step are written"
    );
    for line in text.lines().skip(1) {
        assert!(
            line.split(',')
                .all(|v| v.parse::<f64>().is_ok_and(f64::is_finite)),
            "{line}"
        );
    }
}

#[test]
fn output_into_a_closed_pipe_ends_quietly() {
    use std::io::Read;
    use std::os::unix::process::ExitStatusExt;
    use std::process::Stdio;
    // Megabytes of JSON on stdout, read by a consumer that stops after one byte
    // (`| head -c 1`): the writes after that hit a closed pipe.
    let mut child = Command::new(bin())
        .args([
            "response",
            "--from-hz",
            "1",
            "--to-hz",
            "100",
            "--points",
            "200000",
            "--json",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = child.stdout.take().unwrap();
    let mut one = [0u8; 1];
    stdout.read_exact(&mut one).unwrap();
    drop(stdout);
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(
        out.status.signal(),
        Some(libc::SIGPIPE),
        "{:?}: {err}",
        out.status
    );
}

#[test]
fn a_bad_set_value_names_its_key_and_never_blames_the_default_config() {
    refused(
        &["modes", "--set", "plant.m_a=abc"],
        &["--set plant.m_a=abc", "plant.m_a", "expected a number"],
    );
    refused(
        &["modes", "--set", "excitation.source=bogus"],
        &["excitation.source", "internal"],
    );
    let out = run(&["modes", "--set", "plant.m_a=abc"]);
    assert!(!String::from_utf8_lossy(&out.stderr).contains("default config"));
}

#[test]
fn an_unknown_key_in_a_file_names_the_file_and_line_and_the_nearest_key() {
    let file = tmp("typo.toml");
    std::fs::write(&file, "[plant]\nm_a = 50\nc3 = 3\n").unwrap();
    let path = file.to_str().unwrap();
    refused(
        &["modes", "--config", path],
        &[
            &format!("{path} line 3"),
            "plant.c3",
            "did you mean `plant.c",
        ],
    );
    refused(
        &["modes", "--set", "plant.mu=1"],
        &["--set", "did you mean `plant.mu1`"],
    );
    let wrong = tmp("wrong_type_line.toml");
    std::fs::write(&wrong, "# a rig\n[plant]\nm_p = \"heavy\"\n").unwrap();
    let path = wrong.to_str().unwrap();
    refused(
        &["modes", "--config", path],
        &[&format!("{path} line 3"), "plant.m_p", "expected a number"],
    );
}

#[test]
fn negative_numbers_are_values_that_get_the_range_message() {
    refused(
        &["simulate", "--duration", "-1"],
        &["--duration -1", ">= 0"],
    );
    refused(&["serve", "--duration", "-1"], &["--duration -1", "> 0"]);
    refused(&["response", "--omega", "-5"], &["omega"]);
}

#[test]
fn an_empty_or_invalid_prefix_is_refused_with_the_allowed_characters() {
    for prefix in ["", "a b", "/lead", "trail/", "two//slashes"] {
        refused(
            &["serve", "--prefix", prefix, "--duration", "1"],
            &["--prefix", "letters, digits"],
        );
    }
}

#[test]
fn response_from_a_simulated_chirp_matches_the_analytic_afc_within_2_percent_near_resonance() {
    let v = json(&[
        "response",
        "--set",
        "plant.mu1=290",
        "--set",
        "plant.mu_i3=500",
        "--from-hz",
        "48",
        "--to-hz",
        "56",
        "--points",
        "9",
        "--from-sim",
        "chirp",
        "--json",
    ]);
    let analytic = v["points"].as_array().unwrap();
    let sim = v["from_sim"]["points"].as_array().unwrap();
    assert!(
        v["from_sim"]["stimulus"]
            .as_str()
            .unwrap()
            .contains("log chirp")
    );
    assert_eq!(analytic.len(), sim.len());
    for (a, s) in analytic.iter().zip(sim) {
        assert_eq!(f(&a["omega_rad_s"]), f(&s["omega_rad_s"]));
        for i in 0..2 {
            let (exact, est) = (f(&a["amplitude_m"][i]), f(&s["amplitude_m"][i]));
            assert!((est / exact - 1.0).abs() < 0.02, "{a} vs {s}");
        }
        // The armature is free (c2 = 0): no estimate.
        assert!(s["amplitude_m"][2].is_null(), "{s}");
    }
    // Without --from-sim the pinned document is unchanged.
    let plain = json(&["response", "--omega", "314", "--json"]);
    assert_eq!(keys(&plain), ["natural_frequencies_hz", "points"]);
}

#[test]
fn chirp_step_and_multisine_runs_replay_bit_identically() {
    for (kind, extra) in [
        (
            "chirp",
            &["--from-hz", "30", "--to-hz", "70", "--sweep", "linear"][..],
        ),
        ("step", &["--stimulus-n", "150", "--step-at-s", "0.01"][..]),
        ("multisine", &["--lines", "5"][..]),
    ] {
        let (a, b) = (tmp(&format!("{kind}_a.csv")), tmp(&format!("{kind}_b.csv")));
        for p in [&a, &b] {
            let args = [
                &[
                    "simulate",
                    "--stimulus",
                    kind,
                    "--duration",
                    "0.05",
                    "--csv",
                    p.to_str().unwrap(),
                ][..],
                extra,
            ]
            .concat();
            let out = run(&args);
            assert!(
                out.status.success(),
                "{args:?}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        let (ta, tb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        assert_eq!(ta, tb, "{kind}: two runs differ");
        // The recording replays row by row, checked against it.
        let replayed = tmp(&format!("{kind}_replay.csv"));
        let out = run(&[
            "simulate",
            "--force-from",
            a.to_str().unwrap(),
            "--assume-defaults",
            "--set",
            "excitation.source=\"external\"",
            "--csv",
            replayed.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{kind}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert_eq!(
            std::fs::read(&replayed).unwrap(),
            ta,
            "{kind}: replay differs"
        );
        let text = String::from_utf8(ta).unwrap();
        let forces: Vec<f64> = text
            .lines()
            .skip(1)
            .map(|l| l.rsplit(',').next().unwrap().parse().unwrap())
            .collect();
        match kind {
            "step" => {
                assert_eq!(forces[99], 0.0);
                assert_eq!(forces[100], 150.0);
            }
            _ => assert!(forces.iter().any(|p| *p != 0.0), "{kind}: no force"),
        }
    }
}

#[test]
fn plot_draws_the_panels_of_a_simulate_csv_and_refuses_a_foreign_csv() {
    let csv = tmp("plot_run.csv");
    run_ok(&[
        "simulate",
        "--duration",
        "0.2",
        "--csv",
        csv.to_str().unwrap(),
    ]);
    let svg = tmp("plot_run.svg");
    run_ok(&[
        "plot",
        csv.to_str().unwrap(),
        "--out",
        svg.to_str().unwrap(),
    ]);
    let text = std::fs::read_to_string(&svg).unwrap();
    for panel in [
        "1 tray (m_a)",
        "2 frame (m_n)",
        "3 armature (m_p) - drift",
        "force p",
        "2001 ticks",
    ] {
        assert!(text.contains(panel), "{panel}");
    }
    assert!(
        !text.contains("flags: share"),
        "a simulate CSV has no flags column"
    );
    let foreign = tmp("plot_foreign.csv");
    std::fs::write(&foreign, "a,b\n1,2\n").unwrap();
    refused(&["plot", foreign.to_str().unwrap()], &["no column t_s"]);
}

/// Every numeric key of the configuration (`section.key`), found in the defaults
/// so that a key added later is covered too.
fn numeric_keys() -> Vec<String> {
    let defaults = serde_json::to_value(vibroplant::Config::default()).unwrap();
    let mut keys = Vec::new();
    for (section, table) in defaults.as_object().unwrap() {
        for (key, value) in table.as_object().unwrap() {
            if value.is_number() {
                keys.push(format!("{section}.{key}"));
            }
        }
    }
    keys
}

/// Refusals by a rule between keys, which name the rule's key instead of the one
/// that was set: the discretization (`plant`), the electromagnet's stability
/// (`plant.c2`), the tick rate, the exciter's voltage and gap, the sine's turn
/// per step, the step's own limits; and a file TOML cannot read.
const CROSS_KEY_RULES: [&str; 8] = [
    "plant = ",
    "plant.c2 = ",
    "server.rate_hz = ",
    "exciter.voltage_amplitude_v = ",
    "exciter.min_gap_m = ",
    "excitation.omega_rad_s = ",
    "integration.dt_s = ",
    "malformed TOML",
];

/// Exit 0 (true) or exit 2 with one short line naming `key` (false); anything else
/// (a panic's 101, a signal) fails.
fn accepted_or_refused(args: &[String], key: &str) -> bool {
    let out = run_bounded(args);
    let err = String::from_utf8_lossy(&out.stderr);
    match out.status.code() {
        Some(0) => true,
        Some(2) => {
            let line = err.trim_end();
            assert_eq!(line.lines().count(), 1, "{args:?}: not one line: {err}");
            assert!(line.len() <= 600, "{args:?}: {} bytes: {line}", line.len());
            assert!(
                line.contains(key) || CROSS_KEY_RULES.iter().any(|r| line.contains(r)),
                "{args:?}: does not name {key}: {line}"
            );
            false
        }
        _ => panic!(
            "{args:?}: {:?} (never a panic or a signal): {err}",
            out.status
        ),
    }
}

/// The bound after `marker` (`<= ` or `>= `) in a refusal, when it is a number.
fn bound_after(message: &str, marker: &str) -> Option<String> {
    let rest = &message[message.find(marker)? + marker.len()..];
    let token: String = rest
        .chars()
        .take_while(|c| !c.is_whitespace() && *c != ')' && *c != ',')
        .collect();
    token.parse::<f64>().is_ok().then_some(token)
}

fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|a| a.to_string()).collect()
}

#[test]
fn every_numeric_key_at_hostile_values_exits_0_or_2_never_panics_or_hangs() {
    use vibroplant_client::testing::{residue, unique_prefix};
    let keys = numeric_keys();
    assert!(
        keys.len() >= 39,
        "only {} numeric keys: {keys:?}",
        keys.len()
    );
    let file = tmp("hostile.toml");
    let mut served = 0;
    for key in &keys {
        let (section, field) = key.split_once('.').unwrap();
        // The exciter's keys matter most where the exciter runs.
        let base: &[&str] = if section == "exciter" {
            &[
                "--set",
                "exciter.kind=electromagnet",
                "--set",
                "plant.c2=1e6",
            ]
        } else {
            &[]
        };
        let simulate = |extra: &[String]| {
            let mut args = strings(&["simulate", "--duration", "0.01"]);
            args.extend(strings(base));
            args.extend_from_slice(extra);
            args
        };
        for value in HOSTILE_VALUES {
            let set = format!("{key}={value}");
            let by_set = accepted_or_refused(&simulate(&strings(&["--set", &set])), key);
            std::fs::write(&file, format!("[{section}]\n{field} = {value}\n")).unwrap();
            let config = file.to_str().unwrap();
            let by_file = accepted_or_refused(&simulate(&strings(&["--config", config])), key);
            // TOML has no NaN spelled `NaN` and no integer above i64::MAX: a file
            // with one is malformed where `--set` reads it as a word. Both refuse.
            assert_eq!(by_set, by_file, "{set}: --set and the file disagree");
            if by_set && section == "server" {
                // Accepted: the server applies it (timers, knobs, status period); the
                // physics keys run the same plant in `simulate` as in `serve`.
                let prefix = unique_prefix("hostile");
                let mut args = strings(&["serve", "--prefix", &prefix, "--duration", "0.01"]);
                args.extend(strings(base));
                args.extend(strings(&["--set", &set]));
                accepted_or_refused(&args, key);
                assert!(residue(&prefix).is_empty(), "{set}: {:?}", residue(&prefix));
                served += 1;
            }
        }
    }
    assert!(
        served > 20,
        "only {served} hostile values were accepted and served"
    );
}

#[test]
fn every_numeric_key_has_a_finite_range_whose_ends_are_accepted() {
    use vibroplant_client::testing::{residue, unique_prefix};
    let mut ends = 0;
    for key in numeric_keys() {
        let integer = matches!(
            key.as_str(),
            "server.max_catch_up_ticks"
                | "server.grace_ticks"
                | "server.cpu"
                | "server.fifo_priority"
                | "server.timer_slack_ns"
                | "server.max_overruns"
                | "sensors.seed"
        );
        let (huge, tiny) = if integer {
            ("9223372036854775807", "-9223372036854775808")
        } else {
            ("1e308", "-1e308")
        };
        let mut refusals = Vec::new();
        for value in [huge, tiny] {
            let args = strings(&[
                "simulate",
                "--duration",
                "0",
                "--set",
                &format!("{key}={value}"),
            ]);
            let out = run_bounded(&args);
            let err = String::from_utf8_lossy(&out.stderr).trim_end().to_owned();
            if key == "sensors.seed" && value == huge {
                // Any 64-bit seed is valid.
                assert_eq!(out.status.code(), Some(0), "{args:?}: {err}");
                continue;
            }
            assert_eq!(
                out.status.code(),
                Some(2),
                "{args:?}: accepted: no finite range"
            );
            assert!(err.contains(&key), "{args:?}: {err}");
            // No float prints as hundreds of digits.
            assert!(!err.contains("00000000000"), "{args:?}: {err}");
            refusals.push(err);
        }
        // The ends the message states are inside the range.
        let stated: std::collections::BTreeSet<String> = refusals
            .iter()
            .flat_map(|message| [bound_after(message, "<= "), bound_after(message, ">= ")])
            .flatten()
            .collect();
        for end in stated {
            let set = format!("{key}={end}");
            let args = strings(&["simulate", "--duration", "0.01", "--set", &set]);
            let out = run_bounded(&args);
            let err = String::from_utf8_lossy(&out.stderr);
            // Accepted, or refused by a rule between keys (an air gap at its least
            // is below the default strike gap): never by its own range.
            let own = format!("{key} = {end} is invalid");
            assert!(
                out.status.code() == Some(0)
                    || (out.status.code() == Some(2) && !err.contains(&own)),
                "{set}: the stated end is refused: {err}"
            );
            ends += 1;
            if out.status.code() != Some(0) || !key.starts_with("server.") {
                continue;
            }
            let prefix = unique_prefix("range-end");
            let serve = strings(&[
                "serve",
                "--prefix",
                &prefix,
                "--duration",
                "0.01",
                "--set",
                &set,
            ]);
            accepted_or_refused(&serve, &key);
            assert!(residue(&prefix).is_empty(), "{set}: {:?}", residue(&prefix));
        }
    }
    assert!(ends > 40, "only {ends} range ends were stated and tried");
}

#[test]
fn error_lines_cut_long_values_and_print_huge_floats_in_e_notation() {
    // One command-line argument holds at most 128 KiB: 2 MB values come in a file.
    let file = tmp("long_values.toml");
    let path = file.to_str().unwrap();
    let digits = "9".repeat(2 << 20);
    let word = "x".repeat(2 << 20);
    for (text, key) in [
        (format!("[plant]\nm_a = {digits}\n"), "line 2"),
        (format!("[plant]\nm_a = \"{word}\"\n"), "plant.m_a"),
        (
            format!("[excitation]\nsource = \"{word}\"\n"),
            "excitation.source",
        ),
        (format!("[server]\nmode = \"{word}\"\n"), "server.mode"),
    ] {
        std::fs::write(&file, text).unwrap();
        let out = run(&["simulate", "--config", path]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{}", &err[..err.len().min(300)]);
        assert!(err.len() < 600, "{key}: {} bytes echoed", err.len());
        assert!(err.contains(key), "{err}");
    }
    let long = "x".repeat(100_000);
    for set in [
        format!("plant.m_a={long}"),
        format!("excitation.source={long}"),
        format!("plant.{long}=1"),
        long.clone(),
    ] {
        let out = run(&["simulate", "--set", &set]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{}", &err[..err.len().min(300)]);
        assert!(err.len() < 2000, "{} bytes echoed", err.len());
        assert!(err.contains('…'), "{err}");
    }
    refused(
        &["simulate", "--set", "plant.c1=1e308"],
        &["plant.c1 = 1e308 is invalid", "<= 1e10"],
    );
    refused(
        &[
            "simulate",
            "--set",
            "plant.c1=5e-324",
            "--set",
            "plant.c1=-5e-324",
        ],
        &["-5e-324"],
    );
}

#[test]
fn a_zero_drive_frequency_warns_of_no_drift_not_infinite_drift() {
    let out = run_ok(&[
        "simulate",
        "--duration",
        "0.01",
        "--set",
        "excitation.omega_rad_s=0",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("(here 0.0000 m/s)"), "{err}");
    assert!(!err.contains("inf"), "{err}");
}

#[test]
fn conveying_json_has_the_pinned_shape_and_refuses_bad_values_naming_the_key() {
    let v = json(&[
        "conveying",
        "--amplitude-mm",
        "0.5",
        "--hz",
        "50",
        "--settle-periods",
        "5",
        "--periods",
        "10",
        "--json",
    ]);
    let points = v["points"].as_array().unwrap();
    assert_eq!(points.len(), 1);
    assert_eq!(
        keys(&points[0]),
        [
            "flight_fraction",
            "frequency_hz",
            "mean_speed_m_s",
            "regime",
            "slide_fraction",
            "throw_number",
            "tray_amplitude_m"
        ]
    );
    assert_eq!(points[0]["regime"], "throw");
    assert!(f(&points[0]["mean_speed_m_s"]) > 0.1);
    let base = ["conveying", "--amplitude-mm", "0.5", "--hz", "50", "--set"];
    for (set, needles) in [
        (
            "conveying.throw_angle_deg=90",
            ["conveying.throw_angle_deg", "> 0 and < 90"],
        ),
        (
            "conveying.incline_deg=-45",
            ["conveying.incline_deg", "> -45 and < 45"],
        ),
        (
            "conveying.friction=-1",
            ["conveying.friction", ">= 0 and <= 1e9"],
        ),
        (
            "conveying.landing=bounce",
            ["conveying.landing", "`coulomb` or `stick`"],
        ),
    ] {
        let mut args = base.to_vec();
        args.push(set);
        refused(&args, &needles);
        assert_eq!(run(&args).status.code(), Some(2), "{set}");
    }
    refused(
        &["conveying", "--amplitude-mm", "0.5", "--hz", "0"],
        &["--hz 0 is invalid"],
    );
    refused(
        &["conveying", "--amplitude-mm", "-1", "--hz", "50"],
        &["--amplitude-mm -1 is invalid"],
    );
}
