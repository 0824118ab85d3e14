//! Polynomials of the time within one tick, and the event search on them.
//!
//! Inside a tick the tray's motion is a quintic ([`super::TrayTick`]), so every phase's
//! motion is one too: its relative acceleration is a cubic in the tray's, integrated in
//! closed form. Events are the first time one of these polynomials stops being
//! positive, located by sampling the rest of the tick and bisecting to the last bit.

/// A polynomial of degree ≤ 5 in τ (s since the tick's start): `c[0] + c[1] τ + …`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Poly(pub [f64; 6]);

impl Poly {
    /// The constant `c`.
    pub fn constant(c: f64) -> Self {
        let mut p = [0.0; 6];
        p[0] = c;
        Self(p)
    }

    /// The value at τ (Horner).
    pub fn at(&self, tau: f64) -> f64 {
        self.0.iter().rev().fold(0.0, |acc, c| acc * tau + c)
    }

    /// The derivative.
    pub fn derivative(&self) -> Self {
        let mut d = [0.0; 6];
        for k in 1..6 {
            d[k - 1] = self.0[k] * k as f64;
        }
        Self(d)
    }

    /// The antiderivative that is 0 at τ = 0. The degree must be ≤ 4.
    pub fn integral(&self) -> Self {
        debug_assert_eq!(self.0[5], 0.0, "integral of a quintic");
        let mut p = [0.0; 6];
        for k in 0..5 {
            p[k + 1] = self.0[k] / (k + 1) as f64;
        }
        Self(p)
    }

    /// `a·self + b·other + c`.
    pub fn combine(&self, a: f64, other: &Self, b: f64, c: f64) -> Self {
        let mut p = [0.0; 6];
        for (k, out) in p.iter_mut().enumerate() {
            *out = a * self.0[k] + b * other.0[k];
        }
        p[0] += c;
        Self(p)
    }

    /// `self` plus the line `c0 + c1 τ`.
    pub fn plus_line(mut self, c0: f64, c1: f64) -> Self {
        self.0[0] += c0;
        self.0[1] += c1;
        self
    }
}

/// Samples of the rest of the tick an event search looks at. A polynomial that dips
/// below 0 and back between two samples (a graze shorter than a quarter of the
/// tick's rest) is not an event.
const SAMPLES: u32 = 4;

/// The first τ in (`from`, `to`] where `f` is ≤ 0, or `None`. `f` is taken to be
/// positive just after `from` (the phase holds there; its value at `from` itself is
/// the previous event's root, 0 up to rounding). The root is bisected until no
/// float lies between the bracket's ends; the returned τ is the bracket's end where
/// `f` ≤ 0.
pub fn first_crossing(f: &Poly, from: f64, to: f64) -> Option<f64> {
    let mut lo = from;
    for j in 1..=SAMPLES {
        let hi = if j == SAMPLES {
            to
        } else {
            from + (to - from) * j as f64 / SAMPLES as f64
        };
        if f.at(hi) <= 0.0 {
            return Some(bisect(f, lo, hi));
        }
        lo = hi;
    }
    None
}

fn bisect(f: &Poly, mut lo: f64, mut hi: f64) -> f64 {
    loop {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            return hi;
        }
        if f.at(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
}
