//! [`render_text`]: the design report as a table for people.

use std::fmt::Write as _;

use super::DesignReport;
use super::evaluate::num;

/// A human-readable table of the report: equation, quantity, ours beside the
/// paper's printed value, the verdict, each row's inputs, the isolation check
/// and the notes.
pub fn render_text(report: &DesignReport) -> String {
    let mut s = String::new();
    // Writing into a String cannot fail.
    let _ = writeln!(s, "Design calculator, eq. (12)-(20) of Korendiy et al.");
    if !report.paper_inputs {
        let _ = writeln!(
            s,
            "NOTE: inputs differ from the paper's; the paper column and verdicts do not apply."
        );
    }
    let _ = writeln!(
        s,
        "{:<6} {:<18} {:<7} {:>14} {:>14} {:>10}  verdict",
        "eq.", "quantity", "unit", "ours", "paper", "rel. diff"
    );
    for r in &report.rows {
        let _ = writeln!(
            s,
            "({:<2})   {:<18} {:<7} {:>14} {:>14} {:>9.3}%  {}",
            r.equation,
            r.quantity,
            r.unit,
            num(r.ours),
            r.paper_printed,
            100.0 * r.relative_difference,
            r.verdict
        );
        let _ = writeln!(s, "       inputs: {}", r.inputs);
    }
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "Isolation: computed {} rad/s vs required (eq. 18) {} rad/s ({:+.2} %); \
         ω/Ω_is = {}, transmissibility {}; well below ω (ratio ≥ z_iso = {}): {}",
        num(report.isolation_computed_rad_s),
        num(report.isolation_required_rad_s),
        100.0 * report.isolation_relative_difference,
        num(report.isolation_frequency_ratio),
        num(report.isolation_transmissibility),
        num(report.inputs.z_iso),
        if report.isolation_well_below_forced {
            "yes"
        } else {
            "no"
        }
    );
    let _ = writeln!(s);
    let _ = writeln!(s, "Notes:");
    for r in report.rows.iter().filter(|r| !r.note.is_empty()) {
        let _ = writeln!(s, "({}) {}: {}", r.equation, r.quantity, r.note);
    }
    s
}
