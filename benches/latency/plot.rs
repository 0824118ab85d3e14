//! The latency-by-percentile plot, laid out like HdrHistogram's plotter: x is
//! 1/(1 − percentile) on a log axis labelled in percent (0 %, 90 %, 99 %, 99.9 %, …), y is
//! the latency on a log axis, one line per row.

use std::path::Path;

use plotters::prelude::*;
use vibroplant::server::plot::{draw_legend, legend_line};

/// The rows drawn: every latency row but the 64 B twins (on top of their 128 B rows) and the
/// tick periods (≈ 100 µs by construction).
pub const PLOTTED: [&str; 14] = [
    "iox_raw_rtt_ns",
    "iox_raw_event_rtt_ns",
    "iox_raw_event_one_way_ns",
    "lockstep_rtt_ns",
    "lockstep_event_rtt_ns",
    "udp_poll_rtt_ns",
    "udp_blocking_rtt_ns",
    "realtime_state_latency_ns",
    "realtime_knobs_state_latency_ns",
    "realtime_lateness_ns",
    "realtime_alone_lateness_ns",
    "bare_timer_lateness_ns",
    "realtime_knobs_lateness_ns",
    "bare_timer_knobs_lateness_ns",
];

const SIZE_PX: (u32, u32) = (1100, 700);
const FONT: &str = "sans-serif";
const COLORS: [RGBColor; 14] = [
    RGBColor(31, 119, 180),
    RGBColor(174, 199, 232),
    RGBColor(120, 160, 200),
    RGBColor(214, 39, 40),
    RGBColor(255, 152, 150),
    RGBColor(44, 160, 44),
    RGBColor(152, 223, 138),
    RGBColor(148, 103, 189),
    RGBColor(197, 176, 213),
    RGBColor(255, 127, 14),
    RGBColor(255, 187, 120),
    RGBColor(127, 127, 127),
    RGBColor(140, 86, 75),
    RGBColor(23, 190, 207),
];

/// Writes the plot of `curves` (label, points (1/(1 − percentile), ns)) to `path`.
pub fn percentile_svg(path: &Path, curves: &[(String, Vec<(f64, f64)>)]) -> Result<(), String> {
    let points = curves.iter().flat_map(|(_, c)| c.iter());
    let (mut x_max, mut y_min, mut y_max) = (10.0_f64, f64::INFINITY, 0.0_f64);
    for &(x, y) in points {
        x_max = x_max.max(x);
        if y > 0.0 {
            y_min = y_min.min(y);
            y_max = y_max.max(y);
        }
    }
    if !y_min.is_finite() {
        (y_min, y_max) = (100.0, 1e6);
    }
    let x_max = 10f64.powf(x_max.log10().ceil());
    let decades = x_max.log10().round() as usize;
    let (y_min, y_max) = (
        10f64.powf(y_min.log10().floor()),
        10f64.powf(y_max.log10().ceil()),
    );
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE_PX).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Latency by percentile (one run, rows one after another)",
                (FONT, 20),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(80)
            .build_cartesian_2d(
                (1.0..x_max).log_scale(),
                (y_min / 1e3..y_max / 1e3).log_scale(),
            )
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_labels(decades + 1)
            .x_desc("percentile")
            .y_desc("latency, µs")
            .x_label_formatter(&|x| percent_label(*x))
            .y_label_formatter(&|y| {
                if *y >= 1.0 {
                    format!("{y:.0}")
                } else {
                    format!("{y}")
                }
            })
            .label_style((FONT, 14))
            .draw()
            .map_err(|e| e.to_string())?;
        for ((label, curve), color) in curves.iter().zip(COLORS.iter().cycle()) {
            let color = *color;
            let line: Vec<(f64, f64)> = curve
                .iter()
                .filter(|(x, y)| *x >= 1.0 && *y > 0.0)
                .map(|&(x, y)| (x, y / 1e3))
                .collect();
            chart
                .draw_series(LineSeries::new(line, color.stroke_width(2)))
                .map_err(|e| e.to_string())?
                .label(label.as_str())
                .legend(legend_line(color));
        }
        draw_legend(&mut chart, SeriesLabelPosition::LowerRight, 12).map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    std::fs::write(path, svg).map_err(|e| e.to_string())
}

/// 1 → "0%", 10 → "90%", 100 → "99%", 1000 → "99.9%", …
fn percent_label(x: f64) -> String {
    let decades = x.log10().round() as i32;
    match decades {
        0 => "0%".to_owned(),
        1 => "90%".to_owned(),
        d => format!("99.{}%", "9".repeat((d - 2) as usize)).replace("99.%", "99%"),
    }
}
