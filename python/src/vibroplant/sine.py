"""The paper's drive force P·sin(ω t) sampled at tick k, computed exactly like the
Rust ``vibroplant-drive sine`` so both give the same f64 bit for bit."""

from __future__ import annotations

import math


def sine_force_n(tick: int, amplitude_n: float, omega_rad_s: float, dt_s: float) -> float:
    """``amplitude_n · sin(omega_rad_s · (tick · dt_s))``, N: the force held over
    [t_k, t_{k+1}) of tick ``tick``.

    The operation order is the contract: ``tick · dt_s`` first (the tick as an
    exactly representable f64), then the product with ω, then ``sin`` (libm's,
    as Rust's ``f64::sin``), then the product with P.
    """
    return amplitude_n * math.sin(omega_rad_s * (float(tick) * dt_s))
