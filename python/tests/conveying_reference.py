"""An event-driven reference for the conveying particle, written apart from the Rust
model: the tray moves x1 = A sin(wt); each phase (stick, slide forward/back, flight)
is integrated in closed form in the sine, and every event (lift-off, landing,
stick <-> slide, a slide's stop) is a root found by scipy's brentq to 1e-15 s.

The physics is the one docs/conveying.md states: frame (u, n) on the tray, tray
acceleration a (a cos b, a sin b) in (u, n), gravity (-g sin al, -g cos al); normal
load N = g cos al + a sin b, the friction sticking needs F = a cos b + g sin al.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

G = 9.80665
XTOL_S = 1e-15
# Scan of the time after an event: a root is bracketed at the first grid point where
# the phase's condition fails.
GRID_PER_PERIOD = 2000


@dataclass
class Case:
    amplitude_m: float
    frequency_hz: float
    throw_angle_deg: float = 25.0
    incline_deg: float = 0.0
    friction: float = 0.5
    landing: str = "coulomb"


class Reference:
    def __init__(self, case: Case):
        self.c = case
        self.A = case.amplitude_m
        self.w = 2 * math.pi * case.frequency_hz
        self.T = 1.0 / case.frequency_hz
        b = math.radians(case.throw_angle_deg)
        al = math.radians(case.incline_deg)
        self.cb, self.sb = math.cos(b), math.sin(b)
        self.gn, self.gu = G * math.cos(al), G * math.sin(al)
        self.mu = case.friction

    # The tray, exactly.
    def x(self, t):
        return self.A * np.sin(self.w * t)

    def v(self, t):
        return self.A * self.w * np.cos(self.w * t)

    def a(self, t):
        return -self.A * self.w * self.w * np.sin(self.w * t)

    def normal(self, t):
        return self.gn + self.a(t) * self.sb

    def needed(self, t):
        return self.a(t) * self.cb + self.gu

    # A relative motion with acceleration ca * a(t) + c0 from (t0, p0, v0).
    def velocity(self, ca, c0, t0, v0, t):
        return v0 + ca * (self.v(t) - self.v(t0)) + c0 * (t - t0)

    def position(self, ca, c0, t0, p0, v0, t):
        d = t - t0
        return p0 + v0 * d + ca * (self.x(t) - self.x(t0) - self.v(t0) * d) + c0 * d * d / 2

    def slide_coefficients(self, d):
        # s'' = -F - d mu N = -(cos b + d mu sin b) a - (g sin al + d mu g cos al)
        return -(self.cb + d * self.mu * self.sb), -(self.gu + d * self.mu * self.gn)

    def at_rest(self, t):
        n, f = self.normal(t), self.needed(t)
        if n < 0:
            return "flight"
        if f > self.mu * n:
            return "back"
        if f < -self.mu * n:
            return "forward"
        return "stick"

    def first_root(self, f, t0, t1):
        """The first t in (t0, t1] where f(t) <= 0, f taken positive just after t0."""
        step = self.T / GRID_PER_PERIOD
        lo = t0
        while lo < t1:
            hi_end = min(lo + step * GRID_PER_PERIOD, t1)
            n = max(1, int(math.ceil((hi_end - lo) / step)))
            grid = lo + (hi_end - lo) * np.arange(1, n + 1) / n
            values = f(grid)
            bad = np.nonzero(values <= 0)[0]
            if bad.size:
                j = bad[0]
                right = grid[j]
                left = grid[j - 1] if j > 0 else lo
                if j == 0:
                    # Just after the previous event: find a point where f is positive.
                    k, left = 1, None
                    while k < 60:
                        trial = lo + (right - lo) * 2.0 ** -k
                        if f(np.array([trial]))[0] > 0:
                            left = trial
                            break
                        k += 1
                    if left is None:
                        return lo
                if f(np.array([right]))[0] == 0:
                    return right
                return brentq(lambda t: f(np.array([t]))[0], left, right, xtol=XTOL_S)
            lo = hi_end
        return None

    def run(self, settle: int, periods: int):
        """Mean speed over periods settle .. settle+periods, and the fractions of that
        time in flight, sliding (either way) and sliding back."""
        t, phase = 0.0, self.at_rest(0.0)
        s, sd, h, hd = 0.0, 0.0, 0.0, 0.0
        t_start, t_end = settle * self.T, (settle + periods) * self.T
        u_start = None
        flight, slide, back = 0.0, 0.0, 0.0
        mu = self.mu
        while True:
            stop_at = t_start if u_start is None else t_end
            if phase == "stick":
                events = [
                    ("lift", self.first_root(self.normal, t, stop_at)),
                    ("back", self.first_root(lambda q: mu * self.normal(q) - self.needed(q), t, stop_at)),
                    ("forward", self.first_root(lambda q: mu * self.normal(q) + self.needed(q), t, stop_at)),
                ]
            elif phase in ("forward", "back"):
                d = 1.0 if phase == "forward" else -1.0
                ca, c0 = self.slide_coefficients(d)
                t0, v0 = t, sd
                events = [
                    ("lift", self.first_root(self.normal, t, stop_at)),
                    ("stop", self.first_root(lambda q: d * self.velocity(ca, c0, t0, v0, q), t, stop_at)),
                ]
            else:
                t0, h0, hd0 = t, h, hd
                events = [("land", self.first_root(lambda q: self.position(-self.sb, -self.gn, t0, h0, hd0, q), t, stop_at))]
            found = [(te, name) for name, te in events if te is not None]
            te, name = min(found) if found else (stop_at, None)
            # Move the state to te in the current phase.
            if phase in ("forward", "back"):
                d = 1.0 if phase == "forward" else -1.0
                ca, c0 = self.slide_coefficients(d)
                s, sd = self.position(ca, c0, t, s, sd, te), self.velocity(ca, c0, t, sd, te)
            elif phase == "flight":
                s, sd = self.position(-self.cb, -self.gu, t, s, sd, te), self.velocity(-self.cb, -self.gu, t, sd, te)
                h, hd = self.position(-self.sb, -self.gn, t, h, hd, te), self.velocity(-self.sb, -self.gn, t, hd, te)
            if t >= t_start:
                if phase == "flight":
                    flight += te - t
                elif phase != "stick":
                    slide += te - t
                    back += (te - t) if phase == "back" else 0.0
            t = te
            if name is None:
                u = s + self.x(t) * self.cb
                if u_start is None:
                    u_start = u
                    continue
                duration = periods * self.T
                return (u - u_start) / duration, flight / duration, slide / duration, back / duration
            # The phase after the event.
            if name == "lift":
                phase, h, hd = "flight", 0.0, 0.0
            elif name in ("back", "forward"):
                phase, sd = name, 0.0
            elif name == "stop":
                sd = 0.0
                phase = self.at_rest(t)
            else:  # land
                impact = hd
                h, hd = 0.0, 0.0
                if self.c.landing == "stick":
                    sd = 0.0
                else:
                    sd = math.copysign(max(abs(sd) - mu * abs(impact), 0.0), sd)
                if self.normal(t) < 0:
                    phase = "flight"
                elif sd > 0:
                    phase = "forward"
                elif sd < 0:
                    phase = "back"
                else:
                    phase = self.at_rest(t)
