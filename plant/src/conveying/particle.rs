//! The product particle on the tray: stick, slide forward, slide back, flight, with
//! every phase change located inside the tick.
//!
//! Frame on the tray: u along the surface in the conveying direction, n its normal.
//! The tray accelerates a = ẍ1 along the masses' line, (a cos β, a sin β) in (u, n);
//! gravity is (−g sin α, −g cos α). Per unit mass the contact's normal load is
//! N = g cos α + a sin β, the friction sticking needs is F = a cos β + g sin α.

use super::config::{ConveyingConfig, Landing};
use super::poly::{Poly, first_crossing};
use super::tray::{TrayPoint, TrayTick};

/// Standard gravity, m/s².
pub const G_M_S2: f64 = 9.80665;

/// The most phase changes one tick locates; past them the tick ends in its phase
/// (never reached by a physical motion: a tick of 100 µs holds a handful).
pub const MAX_EVENTS_PER_TICK: u32 = 32;

/// The particle's contact with the tray.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Contact {
    /// Moves with the tray: |F| ≤ μ N.
    #[default]
    Stick,
    /// Slides in +u relative to the tray.
    SlideForward,
    /// Slides in −u relative to the tray.
    SlideBack,
    /// Free fall, off the surface.
    Flight,
}

impl Contact {
    /// The name in outputs: `stick`, `slide_forward`, `slide_back`, `flight`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Stick => "stick",
            Self::SlideForward => "slide_forward",
            Self::SlideBack => "slide_back",
            Self::Flight => "flight",
        }
    }
}

/// The surface's constants, from [`ConveyingConfig`] once (no trigonometry per tick).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Surface {
    pub cos_beta: f64,
    pub sin_beta: f64,
    /// g cos α, m/s².
    pub g_n: f64,
    /// g sin α, m/s².
    pub g_u: f64,
    pub friction: f64,
    pub landing: Landing,
}

impl Surface {
    pub fn new(config: &ConveyingConfig) -> Self {
        let (sin_b, cos_b) = config.throw_angle_deg.to_radians().sin_cos();
        let (sin_a, cos_a) = config.incline_deg.to_radians().sin_cos();
        Self {
            cos_beta: cos_b,
            sin_beta: sin_b,
            g_n: G_M_S2 * cos_a,
            g_u: G_M_S2 * sin_a,
            friction: config.friction,
            landing: config.landing,
        }
    }

    /// N = g cos α + a sin β, per unit mass.
    pub fn normal_load(&self, a_m_s2: f64) -> f64 {
        self.g_n + a_m_s2 * self.sin_beta
    }

    /// F = a cos β + g sin α: the friction per unit mass that keeps the particle with
    /// the tray.
    pub fn needed_friction(&self, a_m_s2: f64) -> f64 {
        a_m_s2 * self.cos_beta + self.g_u
    }

    /// The contact a particle at rest on the tray (relative velocity 0) takes when the
    /// tray accelerates at `a_m_s2`.
    pub fn contact_at_rest(&self, a_m_s2: f64) -> Contact {
        self.contact_at_rest_with(self.normal_load(a_m_s2), self.needed_friction(a_m_s2))
    }
}

/// What one tick's phases were: the time spent in each and the events counted.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickPhases {
    /// Time in flight within the tick, s.
    pub flight_s: f64,
    /// Time sliding (either way) within the tick, s.
    pub slide_s: f64,
    pub lift_offs: u32,
    pub landings: u32,
    /// Every phase change located in the tick.
    pub events: u32,
}

/// The particle relative to the tray: plain data, `Copy`, stepped in place.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Particle {
    pub contact: Contact,
    /// s: displacement along u relative to the tray since reset, m.
    pub slip_m: f64,
    /// ṡ: velocity along u relative to the tray, m/s.
    pub slip_m_s: f64,
    /// h: the normal gap to the tray surface, m (0 in contact).
    pub gap_n_m: f64,
    /// ḣ: the normal gap's rate, m/s (0 in contact).
    pub gap_n_m_s: f64,
    /// x1 at reset: where the conveyed distance counts from.
    pub origin_x_m: f64,
}

/// Why a phase ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Event {
    LiftOff,
    /// Stick breaks: F > μ N.
    SlipBack,
    /// Stick breaks: F < −μ N.
    SlipForward,
    /// A slide's relative velocity reaches 0.
    Stop,
    Land,
}

/// One phase's motion from τ0 on, as polynomials of τ.
struct Segment {
    /// ṡ(τ).
    slip_m_s: Poly,
    /// s(τ) − s(τ0) + P(τ0): displacement is `slip.at(τ) − slip.at(τ0)`.
    slip: Poly,
    /// ḣ(τ) (flight only).
    gap_m_s: Poly,
    /// h(τ) − h(τ0) + Q(τ0) (flight only).
    gap: Poly,
}

impl Particle {
    /// At rest on the tray (relative velocity 0) at the tray's motion `tray`; sticks
    /// unless friction cannot hold it.
    pub fn on_tray(surface: &Surface, tray: TrayPoint) -> Self {
        Self {
            contact: surface.contact_at_rest(tray.a_m_s2),
            origin_x_m: tray.x_m,
            ..Self::default()
        }
    }

    /// The distance conveyed along the surface since reset (absolute, m), with the
    /// tray at `tray_x_m`.
    pub fn conveyed_m(&self, surface: &Surface, tray_x_m: f64) -> f64 {
        self.slip_m + (tray_x_m - self.origin_x_m) * surface.cos_beta
    }

    /// The velocity along the surface (absolute, m/s), with the tray at `tray_v_m_s`.
    pub fn conveying_speed_m_s(&self, surface: &Surface, tray_v_m_s: f64) -> f64 {
        self.slip_m_s + tray_v_m_s * surface.cos_beta
    }

    /// Advances the particle over one tick of the tray's motion. Allocation-free and
    /// deterministic: the same particle and tick give bit-identical results.
    pub fn step(&mut self, surface: &Surface, tray: &TrayTick) -> TickPhases {
        let a = tray.acceleration();
        let zero = Poly::default();
        // N(τ), F(τ).
        let n = a.combine(surface.sin_beta, &zero, 0.0, surface.g_n);
        let f = a.combine(surface.cos_beta, &zero, 0.0, surface.g_u);
        let mu = surface.friction;
        let end = tray.dt_s;
        let mut phases = TickPhases::default();
        let mut t = 0.0;
        for _ in 0..MAX_EVENTS_PER_TICK {
            let segment = self.segment(surface, &n, &f, t);
            let next = match self.contact {
                Contact::Stick => earliest(&[
                    (Event::LiftOff, first_crossing(&n, t, end)),
                    (
                        Event::SlipBack,
                        first_crossing(&n.combine(mu, &f, -1.0, 0.0), t, end),
                    ),
                    (
                        Event::SlipForward,
                        first_crossing(&n.combine(mu, &f, 1.0, 0.0), t, end),
                    ),
                ]),
                Contact::SlideForward | Contact::SlideBack => {
                    let d = self.direction();
                    let moving = segment.slip_m_s.combine(d, &zero, 0.0, 0.0);
                    earliest(&[
                        (Event::LiftOff, first_crossing(&n, t, end)),
                        (Event::Stop, first_crossing(&moving, t, end)),
                    ])
                }
                Contact::Flight => earliest(&[(Event::Land, first_crossing(&segment.gap, t, end))]),
            };
            let until = next.map_or(end, |(tau, _)| tau);
            self.advance(&segment, t, until, &mut phases);
            t = until;
            let Some((_, event)) = next else {
                return phases;
            };
            phases.events += 1;
            self.change(event, surface, n.at(t), f.at(t), &segment, t, &mut phases);
        }
        let segment = self.segment(surface, &n, &f, t);
        self.advance(&segment, t, end, &mut phases);
        phases
    }

    fn direction(&self) -> f64 {
        if self.contact == Contact::SlideBack {
            -1.0
        } else {
            1.0
        }
    }

    /// The current phase's motion from τ0 on.
    fn segment(&self, surface: &Surface, n: &Poly, f: &Poly, tau0: f64) -> Segment {
        let zero = Poly::default();
        // The relative tangential acceleration: stick 0, slide −F − d μ N, flight −F.
        let accel = match self.contact {
            Contact::Stick => zero,
            Contact::SlideForward | Contact::SlideBack => {
                f.combine(-1.0, n, -self.direction() * surface.friction, 0.0)
            }
            Contact::Flight => f.combine(-1.0, &zero, 0.0, 0.0),
        };
        let (slip_m_s, slip) = integrate_from(&accel, tau0, self.slip_m_s);
        let (gap_m_s, gap) = if self.contact == Contact::Flight {
            // ḧ = −N.
            let (v, p) = integrate_from(&n.combine(-1.0, &zero, 0.0, 0.0), tau0, self.gap_n_m_s);
            (v, p.plus_line(self.gap_n_m - p.at(tau0), 0.0))
        } else {
            (zero, zero)
        };
        Segment {
            slip_m_s,
            slip,
            gap_m_s,
            gap,
        }
    }

    /// Moves the state along `segment` from τ0 to τ1, booking the time.
    fn advance(&mut self, segment: &Segment, tau0: f64, tau1: f64, phases: &mut TickPhases) {
        let span = tau1 - tau0;
        match self.contact {
            Contact::Stick => return,
            Contact::Flight => {
                phases.flight_s += span;
                self.gap_n_m = segment.gap.at(tau1);
                self.gap_n_m_s = segment.gap_m_s.at(tau1);
            }
            Contact::SlideForward | Contact::SlideBack => phases.slide_s += span,
        }
        self.slip_m += segment.slip.at(tau1) - segment.slip.at(tau0);
        self.slip_m_s = segment.slip_m_s.at(tau1);
    }

    /// The phase after `event` at τ, where the load is `n` and the friction needed `f`.
    #[allow(clippy::too_many_arguments)]
    fn change(
        &mut self,
        event: Event,
        surface: &Surface,
        n: f64,
        f: f64,
        segment: &Segment,
        tau: f64,
        phases: &mut TickPhases,
    ) {
        match event {
            Event::LiftOff => {
                self.contact = Contact::Flight;
                self.gap_n_m = 0.0;
                self.gap_n_m_s = 0.0;
                phases.lift_offs += 1;
            }
            Event::SlipBack => self.start_slide(Contact::SlideBack),
            Event::SlipForward => self.start_slide(Contact::SlideForward),
            Event::Stop => {
                self.slip_m_s = 0.0;
                self.contact = surface.contact_at_rest_with(n, f);
            }
            Event::Land => {
                let impact_m_s = segment.gap_m_s.at(tau);
                self.gap_n_m = 0.0;
                self.gap_n_m_s = 0.0;
                phases.landings += 1;
                self.slip_m_s = match surface.landing {
                    Landing::Stick => 0.0,
                    Landing::Coulomb => {
                        let left =
                            (self.slip_m_s.abs() - surface.friction * impact_m_s.abs()).max(0.0);
                        left.copysign(self.slip_m_s)
                    }
                };
                self.contact = if n < 0.0 {
                    phases.lift_offs += 1;
                    Contact::Flight
                } else if self.slip_m_s > 0.0 {
                    Contact::SlideForward
                } else if self.slip_m_s < 0.0 {
                    Contact::SlideBack
                } else {
                    surface.contact_at_rest_with(n, f)
                };
            }
        }
    }

    fn start_slide(&mut self, contact: Contact) {
        self.contact = contact;
        self.slip_m_s = 0.0;
    }
}

impl Surface {
    /// [`Surface::contact_at_rest`] from the load and the needed friction.
    fn contact_at_rest_with(&self, n: f64, f: f64) -> Contact {
        if n < 0.0 {
            Contact::Flight
        } else if f > self.friction * n {
            Contact::SlideBack
        } else if f < -self.friction * n {
            Contact::SlideForward
        } else {
            Contact::Stick
        }
    }
}

/// The velocity and position polynomials of a motion with acceleration `accel`
/// whose velocity at τ0 is `v0`: v(τ) exact, and a position whose differences are
/// displacements.
fn integrate_from(accel: &Poly, tau0: f64, v0: f64) -> (Poly, Poly) {
    let v = accel.integral();
    let v = v.plus_line(v0 - v.at(tau0), 0.0);
    (v, v.integral())
}

/// The earliest located event, if any.
fn earliest(candidates: &[(Event, Option<f64>)]) -> Option<(f64, Event)> {
    candidates
        .iter()
        .filter_map(|(event, tau)| tau.map(|t| (t, *event)))
        .min_by(|a, b| a.0.total_cmp(&b.0))
}
