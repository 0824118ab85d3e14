//! SVG plots (plotters): amplitude–frequency characteristic (paper Fig. 6) and
//! time histories of the displacements x_1, x_2, x_3 of the three masses
//! (Figs. 7–9): 1 active mass (tray, m_a), 2 intermediate mass (frame, m_n),
//! 3 reactive mass (armature, m_p).
//!
//! Only the `svg_backend` and `line_series` features of plotters are needed:
//! the SVG backend writes every label as a `<text>` element, so no font files
//! are read (plotters' built-in font metrics only estimate label widths for
//! layout; the viewer renders the text with its own `sans-serif`).
//!
//! # Failure modes
//!
//! | call | error | when |
//! |---|---|---|
//! | [`afc_svg`] | [`PlotError::LengthMismatch`] | `amplitude_m.len() != frequency_hz.len()` |
//! | [`time_history_svg`] | [`PlotError::LengthMismatch`] | `x_m.len() != t_s.len()` |
//! | both | [`PlotError::Plot`] | plotters reports a drawing error |
//! | both | [`PlotError::Io`] | the SVG file cannot be written |
//!
//! Nothing here panics on zero, negative or non-finite data: points that cannot
//! be drawn are skipped, and empty data gives an empty, labelled chart.
//!
//! # Limitations
//!
//! - On the log amplitude axis a zero or non-finite amplitude (e.g. an exact
//!   anti-resonance) breaks the line into separate segments instead of
//!   plunging to −∞.
//! - Frequency markers outside the plotted frequency range are not drawn.

use std::ops::Range;
use std::path::{Path, PathBuf};

use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// Legend labels of the three masses, in the order of `[x_1, x_2, x_3]`.
pub const MASS_LABELS: [&str; 3] = ["1 tray (m_a)", "2 frame (m_n)", "3 armature (m_p)"];

/// Upper bound on the points drawn per line by [`time_history_svg`].
pub const MAX_POINTS_PER_LINE: usize = 4000;

const MASS_COLORS: [RGBColor; 3] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
];
const MARKER_COLOR: RGBColor = RGBColor(90, 90, 90);
const FORCED_COLOR: RGBColor = RGBColor(0, 0, 0);
const SIZE_PX: (u32, u32) = (1000, 600);
const FONT: &str = "sans-serif";

const AFC_TITLE: &str =
    "Fig. 6. Amplitude-frequency characteristics of the three-mass oscillatory system";

/// Why a plot could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// A data slice does not have one entry per abscissa value.
    #[error("{what} has {len} entries, expected {expected} (one per abscissa value)")]
    LengthMismatch {
        what: &'static str,
        len: usize,
        expected: usize,
    },
    /// plotters failed while drawing (its error, as text).
    #[error("plotting failed: {0}")]
    Plot(String),
    /// The SVG file could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for PlotError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        Self::Plot(e.to_string())
    }
}

/// Writes the amplitude–frequency characteristic |X_i|(f) of the three masses
/// (eq. (10)–(11), paper Fig. 6) to `path` as SVG: log amplitude (m) against
/// frequency (Hz), one line per mass, a legend, and vertical dashed markers at
/// `natural_frequencies_hz` and at `forced_hz`.
///
/// `amplitude_m[k]` holds `[X_1, X_2, X_3]` at `frequency_hz[k]`; signed
/// amplitudes are plotted by magnitude. Zero and non-finite amplitudes are
/// skipped; the amplitude axis spans whole decades around the finite positive
/// data.
pub fn afc_svg(
    path: &Path,
    frequency_hz: &[f64],
    amplitude_m: &[[f64; 3]],
    natural_frequencies_hz: &[f64],
    forced_hz: Option<f64>,
) -> Result<(), PlotError> {
    check_len("amplitude_m", amplitude_m.len(), frequency_hz.len())?;
    let curves: [Vec<Vec<(f64, f64)>>; 3] = std::array::from_fn(|i| {
        log_segments(
            frequency_hz
                .iter()
                .zip(amplitude_m)
                .map(|(&f, a)| (f, a[i].abs())),
        )
    });
    let f_range = padded_range(finite_range(frequency_hz.iter().copied()), 0.0..100.0, 0.0);
    let y_range = decade_range(curves.iter().flatten().flatten().map(|&(_, y)| y));

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE_PX).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(AFC_TITLE, (FONT, 20))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(80)
            .build_cartesian_2d(f_range.clone(), y_range.clone().log_scale())?;
        chart
            .configure_mesh()
            .x_desc("frequency f, Hz")
            .y_desc("amplitude |X_i|, m")
            .y_label_formatter(&|y| format!("{y:.0e}"))
            .label_style((FONT, 14))
            .draw()?;

        for ((segments, label), color) in curves.iter().zip(MASS_LABELS).zip(MASS_COLORS) {
            chart
                .draw_series(
                    segments
                        .iter()
                        .map(|s| PathElement::new(s.clone(), color.stroke_width(2))),
                )?
                .label(label)
                .legend(legend_line(color));
        }

        let visible = |f: &f64| f.is_finite() && *f >= f_range.start && *f <= f_range.end;
        let vertical = |f: f64| [(f, y_range.start), (f, y_range.end)];
        // (k, f_k), numbered as given, so a marker off the axis keeps the others' numbers.
        let naturals: Vec<(usize, f64)> = (1..)
            .zip(natural_frequencies_hz.iter().copied())
            .filter(|(_, f)| visible(f))
            .collect();
        if !naturals.is_empty() {
            chart
                .draw_series(
                    naturals
                        .iter()
                        .map(|&(_, f)| DashedPathElement::new(vertical(f), 6, 4, MARKER_COLOR)),
                )?
                .label("natural frequencies f_k")
                .legend(|(x, y)| DashedPathElement::new([(x, y), (x + 20, y)], 4, 3, MARKER_COLOR));
            // Labels along the bottom edge, staggered so close frequencies stay legible.
            let bottom = Pos::new(HPos::Left, VPos::Bottom);
            let decades = (y_range.end / y_range.start).log10();
            chart.draw_series(naturals.iter().enumerate().map(|(i, &(k, f))| {
                let y = y_range.start * 10f64.powf(0.05 * decades * (i % 3) as f64);
                Text::new(
                    format!(" f_{k} = {f:.1} Hz"),
                    (f, y),
                    (FONT, 13).into_font().color(&MARKER_COLOR).pos(bottom),
                )
            }))?;
        }
        if let Some(f) = forced_hz.filter(visible) {
            let style = FORCED_COLOR.stroke_width(2);
            chart
                .draw_series([DashedPathElement::new(vertical(f), 10, 5, style)])?
                .label(format!("forced f = {f:.1} Hz"))
                .legend(move |(x, y)| DashedPathElement::new([(x, y), (x + 20, y)], 6, 3, style));
        }

        draw_legend(&mut chart, SeriesLabelPosition::UpperRight, 14)?;
        root.present()?;
    }
    write_svg(path, &svg)
}

/// Writes the time histories x_1(t), x_2(t), x_3(t) (paper Figs. 7–9) to `path`
/// as SVG: displacement (mm) against time (s), one line per mass, a legend.
///
/// `x_m[k]` holds `[x_1, x_2, x_3]` in metres at `t_s[k]`. Each line is reduced
/// by [`decimate_min_max`] to at most [`MAX_POINTS_PER_LINE`] points, so a run
/// of 10^6 samples still gives a small SVG with its peaks intact. Non-finite
/// samples are skipped.
pub fn time_history_svg(
    path: &Path,
    title: &str,
    t_s: &[f64],
    x_m: &[[f64; 3]],
) -> Result<(), PlotError> {
    check_len("x_m", x_m.len(), t_s.len())?;
    let lines: [Vec<(f64, f64)>; 3] = std::array::from_fn(|i| {
        let x_mm: Vec<f64> = x_m.iter().map(|x| x[i] * 1e3).collect();
        decimate_min_max(t_s, &x_mm, MAX_POINTS_PER_LINE)
    });
    let points = || lines.iter().flatten();
    let t_range = padded_range(finite_range(points().map(|&(t, _)| t)), 0.0..1.0, 0.0);
    let x_range = padded_range(finite_range(points().map(|&(_, x)| x)), -1.0..1.0, 0.05);

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE_PX).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FONT, 20))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(t_range, x_range)?;
        chart
            .configure_mesh()
            .x_desc("time t, s")
            .y_desc("displacement x_i, mm")
            .label_style((FONT, 14))
            .draw()?;
        for ((line, label), color) in lines.iter().zip(MASS_LABELS).zip(MASS_COLORS) {
            chart
                .draw_series(LineSeries::new(line.iter().copied(), color.stroke_width(1)))?
                .label(label)
                .legend(legend_line(color));
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight, 14)?;
        root.present()?;
    }
    write_svg(path, &svg)
}

/// Reduces the samples `(t_s[k], y[k])` to at most `max_points` points (at
/// least 2) that keep the shape of the line: the samples are split into
/// `max_points / 2` consecutive buckets and each bucket contributes its
/// minimum and its maximum, in time order. Every local peak therefore
/// survives, however narrow.
///
/// Samples with a non-finite `t` or `y` are skipped; extra samples of the
/// longer slice are ignored. Inputs that already fit are returned whole.
pub fn decimate_min_max(t_s: &[f64], y: &[f64], max_points: usize) -> Vec<(f64, f64)> {
    let n = t_s.len().min(y.len());
    let finite = |k: &usize| t_s[*k].is_finite() && y[*k].is_finite();
    let point = |k: usize| (t_s[k], y[k]);
    let max_points = max_points.max(2);
    if n <= max_points {
        return (0..n).filter(finite).map(point).collect();
    }
    let bucket_len = n.div_ceil(max_points / 2);
    let mut out = Vec::with_capacity(max_points);
    for start in (0..n).step_by(bucket_len) {
        let mut extremes: Option<(usize, usize)> = None;
        for k in (start..(start + bucket_len).min(n)).filter(finite) {
            extremes = Some(match extremes {
                None => (k, k),
                Some((lo, hi)) => (
                    if y[k] < y[lo] { k } else { lo },
                    if y[k] > y[hi] { k } else { hi },
                ),
            });
        }
        match extremes {
            Some((lo, hi)) if lo == hi => out.push(point(lo)),
            Some((lo, hi)) => {
                out.push(point(lo.min(hi)));
                out.push(point(lo.max(hi)));
            }
            None => {}
        }
    }
    out
}

fn check_len(what: &'static str, len: usize, expected: usize) -> Result<(), PlotError> {
    if len == expected {
        Ok(())
    } else {
        Err(PlotError::LengthMismatch {
            what,
            len,
            expected,
        })
    }
}

/// The legend's sample of a line series drawn in `color`.
pub fn legend_line(color: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2))
}

/// Draws the chart's legend at `position`, its labels `font_px` high, on a
/// translucent white box with a black border.
pub fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    font_px: u32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, font_px))
        .draw()
}

fn write_svg(path: &Path, svg: &str) -> Result<(), PlotError> {
    std::fs::write(path, svg).map_err(|source| PlotError::Io {
        path: path.to_owned(),
        source,
    })
}

/// Splits `(f, a)` into runs of drawable points for a log amplitude axis:
/// a point with non-finite `f`, or `a` that is not finite and positive, ends
/// the current run.
fn log_segments(points: impl Iterator<Item = (f64, f64)>) -> Vec<Vec<(f64, f64)>> {
    let mut segments = Vec::new();
    let mut run = Vec::new();
    for (f, a) in points {
        if f.is_finite() && a.is_finite() && a > 0.0 {
            run.push((f, a));
        } else if !run.is_empty() {
            segments.push(std::mem::take(&mut run));
        }
    }
    if !run.is_empty() {
        segments.push(run);
    }
    segments
}

/// `min..max` of the finite values, if any.
fn finite_range(values: impl Iterator<Item = f64>) -> Option<Range<f64>> {
    values
        .filter(|v| v.is_finite())
        .fold(None, |acc: Option<Range<f64>>, v| match acc {
            None => Some(v..v),
            Some(r) => Some(r.start.min(v)..r.end.max(v)),
        })
}

/// `range` (or `fallback` if there is none) widened by `pad` of its span on
/// each side; an empty span is widened by 1 on each side.
fn padded_range(range: Option<Range<f64>>, fallback: Range<f64>, pad: f64) -> Range<f64> {
    let r = range.unwrap_or(fallback);
    let span = r.end - r.start;
    if span > 0.0 {
        (r.start - pad * span)..(r.end + pad * span)
    } else {
        (r.start - 1.0)..(r.end + 1.0)
    }
}

/// Whole decades `10^a..10^b` enclosing the finite positive values with at
/// least half a decade of headroom above the maximum (room for the legend);
/// `1e-6..1e-2` (m) if there are none.
fn decade_range(values: impl Iterator<Item = f64>) -> Range<f64> {
    let (lo, hi) = match finite_range(values.filter(|&v| v > 0.0)) {
        Some(r) => (r.start.log10().floor(), (r.end.log10() + 0.5).ceil()),
        None => (-6.0, -2.0),
    };
    // Nudged outwards so plotters' rounding of ln(10^k)/ln(10) still puts
    // tick labels on both end decades.
    10f64.powf(lo) * (1.0 - 1e-9)..10f64.powf(hi.max(lo + 1.0)) * (1.0 + 1e-9)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh directory under the system temp dir, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(name: &str) -> Self {
            let nanos = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos());
            let dir = std::env::temp_dir().join(format!(
                "vibroplant-plot-{name}-{}-{nanos}",
                std::process::id()
            ));
            std::fs::create_dir_all(&dir).unwrap();
            Self(dir)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn assert_svg_with_legend(path: &Path) -> String {
        assert!(path.exists(), "{} not written", path.display());
        let svg = std::fs::read_to_string(path).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..svg.len().min(80)]);
        for label in MASS_LABELS {
            assert!(svg.contains(label), "legend label {label:?} missing");
        }
        svg
    }

    /// A two-peak response with an anti-resonance zero, a sign change, a NaN
    /// and an infinity: none of them may panic the log axis.
    fn afc_data() -> (Vec<f64>, Vec<[f64; 3]>) {
        let f: Vec<f64> = (0..=600).map(|k| k as f64 * 0.1).collect();
        let resonance = |f: f64, f0: f64| 1e-4 / ((1.0 - (f / f0).powi(2)).abs() + 0.02);
        let mut a: Vec<[f64; 3]> = f
            .iter()
            .map(|&f| {
                let r = resonance(f, 20.0) + resonance(f, 49.0);
                [-r, 0.8 * r, 1.1 * r]
            })
            .collect();
        a[100] = [0.0, f64::NAN, f64::INFINITY];
        a[101] = [0.0, 0.0, 0.0];
        (f, a)
    }

    #[test]
    fn afc_svg_writes_labelled_log_plot() {
        let dir = TempDir::new("afc");
        let path = dir.0.join("afc.svg");
        let (f, a) = afc_data();
        afc_svg(&path, &f, &a, &[-5.0, 20.0, 49.0, f64::NAN], Some(50.0)).unwrap();
        let svg = assert_svg_with_legend(&path);
        assert!(svg.contains("Fig. 6"));
        assert!(svg.contains("forced f = 50.0 Hz"));
        assert!(svg.contains("natural frequencies f_k"));
        assert!(svg.contains("f_3 = 49.0 Hz"), "f_k numbered as given");
        assert!(!svg.contains("f_1 ="), "off-axis marker drawn");
        assert!(svg.contains("amplitude |X_i|, m"));
    }

    #[test]
    fn afc_svg_survives_data_without_positive_amplitudes() {
        let dir = TempDir::new("afc-empty");
        let zeros = dir.0.join("zeros.svg");
        afc_svg(&zeros, &[1.0, 2.0], &[[0.0; 3], [f64::NAN; 3]], &[], None).unwrap();
        assert_svg_with_legend(&zeros);
        let empty = dir.0.join("empty.svg");
        afc_svg(&empty, &[], &[], &[50.0], Some(50.0)).unwrap();
        assert_svg_with_legend(&empty);
    }

    #[test]
    fn afc_svg_rejects_length_mismatch() {
        let err = afc_svg(
            Path::new("unused.svg"),
            &[1.0, 2.0],
            &[[1e-3; 3]],
            &[],
            None,
        );
        assert!(matches!(
            err,
            Err(PlotError::LengthMismatch {
                len: 1,
                expected: 2,
                ..
            })
        ));
    }

    #[test]
    fn time_history_svg_of_a_million_samples_is_small() {
        let dir = TempDir::new("th");
        let path = dir.0.join("th.svg");
        let n = 1_000_000;
        let dt_s = 1.6 / n as f64;
        let t: Vec<f64> = (0..n).map(|k| k as f64 * dt_s).collect();
        let w = 2.0 * std::f64::consts::PI * 50.0;
        let x: Vec<[f64; 3]> = t
            .iter()
            .map(|&t| {
                let s = (w * t).sin();
                [-3e-3 * s, 2.9e-3 * s, 3.0e-3 * s]
            })
            .collect();
        time_history_svg(&path, "Fig. 8, b. x_i(t), P = 480 N, f = 50 Hz", &t, &x).unwrap();
        let svg = assert_svg_with_legend(&path);
        assert!(svg.contains("Fig. 8, b."));
        assert!(svg.contains("displacement x_i, mm"));
        assert!(svg.len() < 1_000_000, "SVG is {} bytes", svg.len());
    }

    #[test]
    fn time_history_svg_escapes_title_and_skips_non_finite() {
        let dir = TempDir::new("th-nan");
        let path = dir.0.join("th.svg");
        let t = [0.0, 0.1, f64::NAN, 0.3];
        let x = [[0.0; 3], [1e-3, f64::INFINITY, 2e-3], [1e-3; 3], [0.0; 3]];
        time_history_svg(&path, "x_1 < x_2 & more", &t, &x).unwrap();
        let svg = assert_svg_with_legend(&path);
        assert!(svg.contains("x_1 &lt; x_2 &amp; more"));
    }

    #[test]
    fn decade_range_encloses_positive_data_with_headroom() {
        let r = decade_range([0.0, -1.0, f64::NAN, 1.5e-4, 5.6e-3].into_iter());
        assert!(r.start <= 1e-4 && r.start > 0.99e-4, "{r:?}");
        assert!(r.end >= 1e-1 && r.end < 1.01e-1, "{r:?}");
        let single = decade_range([1e-3].into_iter());
        assert!(single.start <= 1e-3 && single.end >= 1e-2, "{single:?}");
        let none = decade_range([0.0, f64::INFINITY].into_iter());
        assert!(none.start > 0.0 && none.start < none.end, "{none:?}");
    }

    #[test]
    fn decimation_of_a_million_samples_keeps_a_single_spike() {
        let n = 1_000_000;
        let t: Vec<f64> = (0..n).map(|k| k as f64 * 1e-6).collect();
        let mut y: Vec<f64> = (0..n).map(|k| (k as f64 * 0.01).sin()).collect();
        y[123_457] = 5.0;
        y[900_001] = -3.0;
        let out = decimate_min_max(&t, &y, MAX_POINTS_PER_LINE);
        assert!(out.len() <= MAX_POINTS_PER_LINE, "{} points", out.len());
        assert!(out.len() >= MAX_POINTS_PER_LINE / 2);
        assert!(out.contains(&(t[123_457], 5.0)));
        assert!(out.contains(&(t[900_001], -3.0)));
        assert!(out.windows(2).all(|w| w[0].0 < w[1].0), "not in time order");
    }

    #[test]
    fn decimation_keeps_min_and_max_of_every_bucket() {
        let n: usize = 10_007;
        let t: Vec<f64> = (0..n).map(|k| k as f64).collect();
        // Deterministic, irregular data.
        let y: Vec<f64> = (0..n)
            .map(|k| ((k * 7919) % 1013) as f64 - 0.3 * ((k * 104_729) % 877) as f64)
            .collect();
        let max_points = 100;
        let out = decimate_min_max(&t, &y, max_points);
        assert!(out.len() <= max_points);
        let bucket_len = n.div_ceil(max_points / 2);
        for (b, chunk) in y.chunks(bucket_len).enumerate() {
            let t0 = (b * bucket_len) as f64;
            let t1 = t0 + chunk.len() as f64;
            let kept: Vec<f64> = out
                .iter()
                .filter(|&&(t, _)| t >= t0 && t < t1)
                .map(|&(_, y)| y)
                .collect();
            let lo = chunk.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = chunk.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            assert!(kept.contains(&lo) && kept.contains(&hi), "bucket {b}");
        }
    }

    #[test]
    fn decimation_returns_short_input_whole_without_non_finite() {
        let t = [0.0, 1.0, 2.0, 3.0];
        let y = [1.0, f64::NAN, -1.0, 2.0];
        assert_eq!(
            decimate_min_max(&t, &y, 10),
            vec![(0.0, 1.0), (2.0, -1.0), (3.0, 2.0)]
        );
        assert_eq!(decimate_min_max(&[], &[], 10), vec![]);
    }
}

/// One line of a panel: its legend label, colour and (t, y) points.
type PanelLine = (String, RGBColor, Vec<(f64, f64)>);

/// One panel of [`panels_svg`]: a title, a unit and the lines over the shared time axis.
struct Panel {
    label: String,
    unit: &'static str,
    lines: Vec<PanelLine>,
}

/// Line colours of the flags panel (overrun, stale input, lost input).
const FLAG_COLORS: [RGBColor; 3] = [
    RGBColor(214, 39, 40),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
];

/// The flag bits of the flags panel, with their labels (`PlantState.flags`).
pub const PLOTTED_FLAGS: [(u32, &str); 3] = [
    (vibroplant_schemas::flags::OVERRUN, "OVERRUN"),
    (vibroplant_schemas::flags::INPUT_STALE, "INPUT_STALE"),
    (vibroplant_schemas::flags::INPUT_LOST, "INPUT_LOST"),
];

/// Least-squares line `a + b t` through the finite samples: `(a, b)`.
fn linear_fit(t_s: &[f64], y: &[f64]) -> (f64, f64) {
    let (mut n, mut st, mut sy, mut stt, mut sty) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (&t, &v) in t_s.iter().zip(y) {
        if t.is_finite() && v.is_finite() {
            n += 1.0;
            st += t;
            sy += v;
            stt += t * t;
            sty += t * v;
        }
    }
    let det = n * stt - st * st;
    if n < 2.0 || det == 0.0 {
        return (if n > 0.0 { sy / n } else { 0.0 }, 0.0);
    }
    ((sy * stt - st * sty) / det, (n * sty - st * sy) / det)
}

/// Writes a run as stacked panels over one time axis (SVG): tray, frame, the armature
/// with its linear drift removed (the drift named in the panel's title: with `c2 = 0`
/// it would flatten everything else), the applied force if given, and, if given, the
/// share of ticks per plotted bucket with each of [`PLOTTED_FLAGS`] (0–1).
///
/// Every line is reduced by [`decimate_min_max`] to at most [`MAX_POINTS_PER_LINE`]
/// points. Non-finite samples are skipped.
pub fn panels_svg(
    path: &Path,
    title: &str,
    t_s: &[f64],
    x_m: &[[f64; 3]],
    force_n: Option<&[f64]>,
    flags: Option<&[u32]>,
) -> Result<(), PlotError> {
    check_len("x_m", x_m.len(), t_s.len())?;
    if let Some(f) = force_n {
        check_len("force_n", f.len(), t_s.len())?;
    }
    if let Some(f) = flags {
        check_len("flags", f.len(), t_s.len())?;
    }
    let mm = |i: usize| -> Vec<f64> { x_m.iter().map(|x| x[i] * 1e3).collect() };
    let mut panels = Vec::new();
    for i in 0..2 {
        panels.push(Panel {
            label: MASS_LABELS[i].to_owned(),
            unit: "mm",
            lines: vec![(
                MASS_LABELS[i].to_owned(),
                MASS_COLORS[i],
                decimate_min_max(t_s, &mm(i), MAX_POINTS_PER_LINE),
            )],
        });
    }
    let armature = mm(2);
    let (a, b) = linear_fit(t_s, &armature);
    let detrended: Vec<f64> = t_s
        .iter()
        .zip(&armature)
        .map(|(t, x)| x - (a + b * t))
        .collect();
    panels.push(Panel {
        label: format!("3 armature (m_p) - drift {:.1} mm/s", b),
        unit: "mm",
        lines: vec![(
            "armature - linear drift".to_owned(),
            MASS_COLORS[2],
            decimate_min_max(t_s, &detrended, MAX_POINTS_PER_LINE),
        )],
    });
    if let Some(f) = force_n {
        panels.push(Panel {
            label: "force p (eq. 7: -p on the frame, +p on the armature)".to_owned(),
            unit: "N",
            lines: vec![(
                "p".to_owned(),
                BLACK,
                decimate_min_max(t_s, f, MAX_POINTS_PER_LINE),
            )],
        });
    }
    if let Some(bits) = flags {
        let bucket = t_s.len().div_ceil(MAX_POINTS_PER_LINE / 2).max(1);
        let lines = PLOTTED_FLAGS
            .iter()
            .zip(FLAG_COLORS)
            .map(|(&(bit, name), color)| {
                let points = t_s
                    .chunks(bucket)
                    .zip(bits.chunks(bucket))
                    .map(|(t, f)| {
                        let set = f.iter().filter(|b| **b & bit != 0).count();
                        (t[0], set as f64 / f.len() as f64)
                    })
                    .collect();
                (name.to_owned(), color, points)
            })
            .collect();
        panels.push(Panel {
            label: "flags: share of ticks".to_owned(),
            unit: "share",
            lines,
        });
    }
    let t_range = padded_range(finite_range(t_s.iter().copied()), 0.0..1.0, 0.0);
    let height = 60 + 220 * panels.len() as u32;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (SIZE_PX.0, height)).into_drawing_area();
        root.fill(&WHITE)?;
        let root = root.titled(title, (FONT, 20))?;
        let areas = root.split_evenly((panels.len(), 1));
        let last = panels.len() - 1;
        for (k, (panel, area)) in panels.iter().zip(&areas).enumerate() {
            let points = panel.lines.iter().flat_map(|l| l.2.iter());
            let y_range = padded_range(finite_range(points.map(|&(_, y)| y)), -1.0..1.0, 0.08);
            let mut chart = ChartBuilder::on(area)
                .caption(&panel.label, (FONT, 15))
                .margin(8)
                .x_label_area_size(if k == last { 40 } else { 20 })
                .y_label_area_size(70)
                .build_cartesian_2d(t_range.clone(), y_range)?;
            let mut mesh = chart.configure_mesh();
            mesh.y_desc(panel.unit).label_style((FONT, 13));
            if k == last {
                mesh.x_desc("time t, s");
            }
            mesh.draw()?;
            for (name, color, line) in &panel.lines {
                let color = *color;
                chart
                    .draw_series(LineSeries::new(line.iter().copied(), color.stroke_width(1)))?
                    .label(name.as_str())
                    .legend(legend_line(color));
            }
            if panel.lines.len() > 1 {
                draw_legend(&mut chart, SeriesLabelPosition::UpperRight, 13)?;
            }
        }
        root.present()?;
    }
    write_svg(path, &svg)
}

#[cfg(test)]
mod panel_tests {
    use super::*;

    #[test]
    fn panels_of_a_drifting_run_remove_the_drift_and_name_it() {
        let dir = std::env::temp_dir().join(format!("vibroplant-panels-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("run.svg");
        let t: Vec<f64> = (0..5000).map(|k| k as f64 * 1e-4).collect();
        let x: Vec<[f64; 3]> = t
            .iter()
            .map(|t| {
                [
                    1e-3 * (314.0 * t).sin(),
                    0.0,
                    0.4 * t + 1e-3 * (314.0 * t).sin(),
                ]
            })
            .collect();
        let f: Vec<f64> = t.iter().map(|t| 480.0 * (314.0 * t).sin()).collect();
        let flags: Vec<u32> = (0..5000)
            .map(|k| if k % 10 == 0 { 1 << 3 } else { 0 })
            .collect();
        panels_svg(&path, "a run", &t, &x, Some(&f), Some(&flags)).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        // The drift is named: 400 mm/s (the sine biases the fit a little).
        let drift: f64 = svg
            .split("- drift ")
            .nth(1)
            .and_then(|rest| rest.split(" mm/s").next())
            .and_then(|v| v.parse().ok())
            .expect("the drift is named");
        assert!((drift - 400.0).abs() < 5.0, "{drift}");
        for text in [
            "1 tray (m_a)",
            "2 frame (m_n)",
            "force p",
            "flags: share of ticks",
            "OVERRUN",
        ] {
            assert!(svg.contains(text), "{text}");
        }
        assert_eq!(
            panels_svg(&path, "x", &t, &x[..10], None, None)
                .unwrap_err()
                .to_string(),
            "x_m has 10 entries, expected 5000 (one per abscissa value)"
        );
    }
}
