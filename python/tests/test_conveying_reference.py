"""`vibroplant conveying --json` against the independent event-driven reference
(conveying_reference.py: closed-form phases in the sine, events by brentq to 1e-15 s):
the mean speed within 1e-6 relative (1e-9 m/s near zero), the flight and slide
fractions within 1e-6, on cases covering sliding only, throw with slide, backward
slip, uphill, downhill, frictionless, and both landing models."""

from __future__ import annotations

import json
import math
import subprocess

import pytest

from conveying_reference import Case, Reference

SETTLE, PERIODS = 20, 40

CASES = {
    "sliding_only": Case(0.2e-3, 50.0),
    "sliding_uphill_both_ways": Case(0.15e-3, 50.0, incline_deg=10.0, friction=0.4),
    "backward_slip_flat_throw_angle": Case(0.3e-3, 50.0, throw_angle_deg=10.0, friction=0.3),
    "sliding_downhill": Case(0.15e-3, 50.0, incline_deg=-5.0, friction=0.3),
    "throw_with_slide": Case(0.5e-3, 50.0),
    "throw_flat_throw_angle_coulomb_landing": Case(0.8e-3, 50.0, throw_angle_deg=10.0, friction=0.3),
    "throw_flat_throw_angle_stick_landing": Case(
        0.8e-3, 50.0, throw_angle_deg=10.0, friction=0.3, landing="stick"),
    "throw_uphill": Case(0.6e-3, 50.0, incline_deg=10.0),
    "throw_downhill": Case(0.4e-3, 50.0, incline_deg=-8.0, friction=0.3),
    "throw_high_friction_stick_landing": Case(0.8e-3, 40.0, throw_angle_deg=30.0, friction=2.0, landing="stick"),
}
# Checked against its closed form below (the reference's phase logic chatters on a
# friction of exactly 0, where stick and both slides meet).
FRICTIONLESS = Case(0.2e-3, 50.0, friction=0.0)


def rust_point(vibroplant_bin, case: Case) -> dict:
    cmd = [
        str(vibroplant_bin), "conveying",
        "--amplitude-mm", repr(case.amplitude_m * 1e3),
        "--hz", repr(case.frequency_hz),
        "--settle-periods", str(SETTLE), "--periods", str(PERIODS), "--json",
        "--set", f"conveying.throw_angle_deg={case.throw_angle_deg!r}",
        "--set", f"conveying.incline_deg={case.incline_deg!r}",
        "--set", f"conveying.friction={case.friction!r}",
        "--set", f"conveying.landing={case.landing}",
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    (point,) = json.loads(done.stdout)["points"]
    assert set(point) == {
        "frequency_hz", "tray_amplitude_m", "throw_number", "mean_speed_m_s",
        "regime", "flight_fraction", "slide_fraction",
    }
    return point


@pytest.mark.parametrize("name", list(CASES))
def test_mean_speed_matches_the_event_driven_reference(vibroplant_bin, name):
    case = CASES[name]
    speed, flight, slide, _ = Reference(case).run(SETTLE, PERIODS)
    point = rust_point(vibroplant_bin, case)
    print(f"{name}: reference {speed:.12f} m/s, vibroplant {point['mean_speed_m_s']:.12f} m/s, "
          f"flight {flight:.6f}, slide {slide:.6f}, {point['regime']}")
    assert point["mean_speed_m_s"] == pytest.approx(speed, rel=1e-6, abs=1e-9)
    assert point["flight_fraction"] == pytest.approx(flight, abs=1e-6)
    assert point["slide_fraction"] == pytest.approx(slide, abs=1e-6)
    w = 2 * math.pi * case.frequency_hz
    gamma = case.amplitude_m * w * w * math.sin(math.radians(case.throw_angle_deg)) / (
        9.80665 * math.cos(math.radians(case.incline_deg)))
    assert point["throw_number"] == pytest.approx(gamma, rel=1e-12)
    assert (point["regime"] == "sliding") == (gamma <= 1)


def test_the_cases_cover_what_they_are_named_for():
    """Each case's reference motion has the phases its name says, so that no phase
    goes unchecked because every case avoids it."""
    run = {name: Reference(case).run(SETTLE, PERIODS) for name, case in CASES.items()}
    # (mean speed, flight, slide, slide back)
    assert run["sliding_only"][1] == 0 and run["sliding_only"][2] > 0
    assert run["sliding_uphill_both_ways"][3] > 0 and run["sliding_uphill_both_ways"][2] > run["sliding_uphill_both_ways"][3]
    assert run["backward_slip_flat_throw_angle"][3] > 0.1
    assert run["throw_with_slide"][1] > 0.5 and run["throw_with_slide"][2] > 0.1
    coulomb = run["throw_flat_throw_angle_coulomb_landing"][0]
    stick = run["throw_flat_throw_angle_stick_landing"][0]
    assert coulomb > 0 > stick  # the landing model decides the direction here
    assert run["throw_uphill"][0] > 0 and run["throw_downhill"][0] > 0
    assert run["throw_high_friction_stick_landing"][1] + run["throw_high_friction_stick_landing"][2] < 0.95  # it sticks


def test_frictionless_tray_keeps_the_start_speed(vibroplant_bin):
    """mu = 0, horizontal, Gamma < 1: nothing acts along the surface, so the particle
    keeps the tray's speed at t = 0, A w cos b (closed form)."""
    case = FRICTIONLESS
    w = 2 * math.pi * case.frequency_hz
    exact = case.amplitude_m * w * math.cos(math.radians(case.throw_angle_deg))
    assert rust_point(vibroplant_bin, case)["mean_speed_m_s"] == pytest.approx(exact, rel=1e-9)
