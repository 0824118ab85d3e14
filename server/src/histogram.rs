//! Histograms and latency summaries.
//!
//! Every latency histogram in vibroplant comes from [`new_histogram`] and holds ns. Its
//! bounds and percentiles are the client library's ([`new_histogram`], [`LatencySummary`],
//! re-exported here), so a controller's round trip and the server's lateness are measured
//! alike. It is summarized as a [`LatencySummary`] (its JSON keys are the ones
//! `--stats-json` pins; [`format_summary_line`] for status lines) and written for plotting as a `.hgrm` percentile distribution ([`write_hgrm`]),
//! the text format of HdrHistogram's `outputPercentileDistribution` that the HdrHistogram
//! plotter reads.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;

use hdrhistogram::Histogram;

pub use vibroplant_ipc::{
    HISTOGRAM_HIGHEST_NS, HISTOGRAM_LOWEST_NS, HISTOGRAM_SIGNIFICANT_DIGITS, LatencySummary,
    new_histogram,
};

/// Quantile ticks per half distance to 100 % in [`write_hgrm`], as in HdrHistogram's tools.
pub const HGRM_TICKS_PER_HALF_DISTANCE: u32 = 5;

/// One line for status and exit messages, ns shown as µs with one decimal:
/// `lateness: n=50000 min=0.1 p50=2.3 p90=4.0 p99=9.8 p99.9=25.1 max=130.2 µs`.
pub fn format_summary_line(name: &str, summary: &LatencySummary) -> String {
    let us = |ns: u64| ns as f64 / 1_000.0;
    format!(
        "{name}: n={} min={:.1} p50={:.1} p90={:.1} p99={:.1} p99.9={:.1} max={:.1} µs",
        summary.count,
        us(summary.min_ns),
        us(summary.p50_ns),
        us(summary.p90_ns),
        us(summary.p99_ns),
        us(summary.p999_ns),
        us(summary.max_ns),
    )
}

/// Writes `histogram` to `path` as a `.hgrm` percentile distribution; see [`write_hgrm_to`].
pub fn write_hgrm(
    path: impl AsRef<Path>,
    histogram: &Histogram<u64>,
    unit_ratio: f64,
) -> io::Result<()> {
    let mut out = BufWriter::new(File::create(path)?);
    write_hgrm_to(&mut out, histogram, unit_ratio)?;
    out.flush()
}

/// Writes `histogram` as HdrHistogram's `outputPercentileDistribution` text, with values
/// divided by `unit_ratio` (1000.0 turns ns into µs).
///
/// The rows follow [`Histogram::iter_quantiles`] with
/// [`HGRM_TICKS_PER_HALF_DISTANCE`] ticks, which is the Java iteration: value with as many
/// decimals as the histogram has significant digits, the quantile iterated to, the count
/// up to that value, and `1/(1-quantile)` (left out on the last row, at quantile 1). A
/// `#[Mean …]`, `#[Max …]`, `#[Buckets …]` footer closes it. An empty histogram gives the
/// header and footer only.
pub fn write_hgrm_to(
    mut out: impl Write,
    histogram: &Histogram<u64>,
    unit_ratio: f64,
) -> io::Result<()> {
    let digits = usize::from(histogram.sigfig());
    writeln!(
        out,
        "{:>12} {:>14} {:>10} {:>14}\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    )?;
    if !histogram.is_empty() {
        let mut total_count: u64 = 0;
        for step in histogram.iter_quantiles(HGRM_TICKS_PER_HALF_DISTANCE) {
            total_count += step.count_since_last_iteration();
            let value = step.value_iterated_to() as f64 / unit_ratio;
            let quantile = step.quantile_iterated_to();
            if quantile < 1.0 {
                writeln!(
                    out,
                    "{value:12.digits$} {quantile:2.12} {total_count:10} {:14.2}",
                    1.0 / (1.0 - quantile)
                )?;
            } else {
                writeln!(out, "{value:12.digits$} {quantile:2.12} {total_count:10}")?;
            }
        }
    }
    writeln!(
        out,
        "#[Mean    = {:12.digits$}, StdDeviation   = {:12.digits$}]",
        histogram.mean() / unit_ratio,
        histogram.stdev() / unit_ratio
    )?;
    let max = if histogram.is_empty() {
        0
    } else {
        histogram.max()
    };
    writeln!(
        out,
        "#[Max     = {:12.digits$}, Total count    = {:12}]",
        max as f64 / unit_ratio,
        histogram.len()
    )?;
    writeln!(
        out,
        "#[Buckets = {:12}, SubBuckets     = {:12}]",
        histogram.buckets(),
        sub_bucket_count(histogram.sigfig())
    )
}

/// HdrHistogram's sub-bucket count: 2 · 10^digits rounded up to a power of two (2048 for 3).
fn sub_bucket_count(significant_digits: u8) -> u32 {
    (2 * 10_u32.pow(u32::from(significant_digits))).next_power_of_two()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One parsed `.hgrm` row.
    #[derive(Debug)]
    struct Row {
        value: f64,
        quantile: f64,
        total_count: u64,
        inverse: Option<f64>,
    }

    /// A parsed `.hgrm` file: rows and the footer's numbers.
    #[derive(Debug)]
    struct Hgrm {
        rows: Vec<Row>,
        mean: f64,
        max: f64,
        total_count: u64,
        buckets: u64,
        sub_buckets: u64,
    }

    /// Reads the footer line `#[A = x, B = y]` into (x, y).
    fn footer_pair(line: &str) -> (String, String) {
        let inner = line
            .strip_prefix("#[")
            .and_then(|l| l.strip_suffix(']'))
            .unwrap();
        let mut values = inner
            .split(", ")
            .map(|kv| kv.split_once('=').unwrap().1.trim().to_owned());
        (values.next().unwrap(), values.next().unwrap())
    }

    fn parse_hgrm(text: &str) -> Hgrm {
        let mut lines = text.lines();
        assert_eq!(
            lines.next(),
            Some("       Value     Percentile TotalCount 1/(1-Percentile)")
        );
        assert_eq!(lines.next(), Some(""));
        let mut rows = Vec::new();
        let mut footer = Vec::new();
        for line in lines {
            if line.starts_with("#[") {
                footer.push(footer_pair(line));
                continue;
            }
            assert!(footer.is_empty(), "row after the footer: {line:?}");
            let fields: Vec<&str> = line.split_whitespace().collect();
            assert!(fields.len() == 3 || fields.len() == 4, "{line:?}");
            rows.push(Row {
                value: fields[0].parse().unwrap(),
                quantile: fields[1].parse().unwrap(),
                total_count: fields[2].parse().unwrap(),
                inverse: fields.get(3).map(|f| f.parse().unwrap()),
            });
        }
        assert_eq!(footer.len(), 3, "{text}");
        Hgrm {
            rows,
            mean: footer[0].0.parse().unwrap(),
            max: footer[1].0.parse().unwrap(),
            total_count: footer[1].1.parse().unwrap(),
            buckets: footer[2].0.parse().unwrap(),
            sub_buckets: footer[2].1.parse().unwrap(),
        }
    }

    /// A latency-like histogram: a tight body, a tail, and a few large outliers.
    fn latency_histogram(samples: usize, seed: u64) -> Histogram<u64> {
        let mut state = seed;
        let mut next = || {
            // xorshift64*
            state ^= state >> 12;
            state ^= state << 25;
            state ^= state >> 27;
            state.wrapping_mul(0x2545_f491_4f6c_dd1d)
        };
        let mut histogram = new_histogram();
        for i in 0..samples {
            let r = next();
            let ns = match i % 1000 {
                0 => 1_000_000 + r % 50_000_000,
                1..=20 => 20_000 + r % 200_000,
                _ => 500 + r % 5_000,
            };
            histogram.saturating_record(ns);
        }
        histogram
    }

    fn round_trip(histogram: &Histogram<u64>, unit_ratio: f64) -> Hgrm {
        let mut text = Vec::new();
        write_hgrm_to(&mut text, histogram, unit_ratio).unwrap();
        parse_hgrm(std::str::from_utf8(&text).unwrap())
    }

    /// The ns value of a row, undoing the unit ratio and the 3-decimal rounding.
    fn row_ns(row: &Row, unit_ratio: f64) -> u64 {
        (row.value * unit_ratio).round() as u64
    }

    #[test]
    fn hgrm_round_trip_matches_the_histogram() {
        for (samples, seed, unit_ratio) in [(100_000, 1, 1_000.0), (12_345, 7, 1.0)] {
            let histogram = latency_histogram(samples, seed);
            let hgrm = round_trip(&histogram, unit_ratio);
            let n = histogram.len();

            // Rows: quantiles rise, counts are cumulative, each value is a bucket's top.
            assert!(hgrm.rows.len() > 20, "{} rows", hgrm.rows.len());
            assert_eq!(hgrm.rows[0].quantile, 0.0);
            for pair in hgrm.rows.windows(2) {
                assert!(pair[1].quantile > pair[0].quantile);
                assert!(pair[1].total_count >= pair[0].total_count);
                assert!(pair[1].value >= pair[0].value);
            }
            for row in &hgrm.rows {
                let ns = row_ns(row, unit_ratio);
                assert_eq!(histogram.highest_equivalent(ns), ns, "{row:?}");
                assert_eq!(histogram.count_between(0, ns), row.total_count, "{row:?}");
                assert!(row.total_count as f64 >= row.quantile * n as f64 - 1e-6);
                if let Some(inverse) = row.inverse {
                    // 2 decimals, plus the effect of the quantile's 12-decimal rounding.
                    let expected = 1.0 / (1.0 - row.quantile);
                    let tolerance = 0.005 + 1e-12 * expected * expected;
                    assert!((inverse - expected).abs() <= tolerance, "{row:?}");
                }
            }
            let last = hgrm.rows.last().unwrap();
            assert_eq!(last.quantile, 1.0);
            assert!(last.inverse.is_none());
            assert_eq!(last.total_count, n);
            assert_eq!(row_ns(last, unit_ratio), histogram.max());

            // Each row's value is the histogram's value at the row's quantile, up to the one
            // sample that float rounding of the iterated quantile can move.
            let step = 1.0 / n as f64;
            for row in &hgrm.rows[..hgrm.rows.len() - 1] {
                let ns = row_ns(row, unit_ratio);
                assert!(
                    histogram.value_at_quantile(row.quantile - step) <= ns
                        && ns <= histogram.value_at_quantile(row.quantile + step),
                    "{row:?} vs histogram {}",
                    histogram.value_at_quantile(row.quantile)
                );
            }

            // The summary's percentiles lie between the rows around their quantile.
            let summary = LatencySummary::from(&histogram);
            for (q, expected) in [
                (0.5, summary.p50_ns),
                (0.9, summary.p90_ns),
                (0.99, summary.p99_ns),
                (0.999, summary.p999_ns),
            ] {
                let above = hgrm
                    .rows
                    .iter()
                    .position(|row| row.quantile >= q - 1e-12)
                    .unwrap_or_else(|| panic!("no row at or above quantile {q}"));
                let below = &hgrm.rows[above.saturating_sub(1)];
                assert!(
                    row_ns(below, unit_ratio) <= expected
                        && expected <= row_ns(&hgrm.rows[above], unit_ratio),
                    "q {q}: {expected} not within {below:?} ..= {:?}",
                    hgrm.rows[above]
                );
            }

            // Footer.
            assert_eq!(hgrm.total_count, n);
            assert_eq!(hgrm.max, histogram.max() as f64 / unit_ratio);
            assert!((hgrm.mean - histogram.mean() / unit_ratio).abs() <= 0.0005 + 1e-9);
            assert_eq!(hgrm.buckets, u64::from(histogram.buckets()));
            assert_eq!(hgrm.sub_buckets, 2048);
        }
    }

    #[test]
    fn hgrm_rows_have_the_java_layout() {
        let mut histogram = new_histogram();
        histogram.saturating_record(1_000);
        histogram.saturating_record(3_000);
        let mut text = Vec::new();
        write_hgrm_to(&mut text, &histogram, 1_000.0).unwrap();
        let text = String::from_utf8(text).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(
            lines[2],
            "       1.000 0.000000000000          1           1.00"
        );
        assert_eq!(
            lines[lines.len() - 4],
            "       3.001 1.000000000000          2"
        );
        assert_eq!(
            lines[lines.len() - 2],
            "#[Max     =        3.001, Total count    =            2]"
        );
        assert!(lines[lines.len() - 3].starts_with("#[Mean    =        2.0"));
        assert!(lines[lines.len() - 3].contains(", StdDeviation   =        1.0"));
        assert!(lines[lines.len() - 1].starts_with("#[Buckets = "));
        assert!(lines[lines.len() - 1].ends_with(", SubBuckets     =         2048]"));
    }

    #[test]
    fn hgrm_of_an_empty_histogram_is_header_and_footer() {
        let hgrm = round_trip(&new_histogram(), 1.0);
        assert!(hgrm.rows.is_empty());
        assert_eq!(hgrm.total_count, 0);
        assert_eq!(hgrm.max, 0.0);
    }

    #[test]
    fn write_hgrm_creates_the_file() {
        let histogram = latency_histogram(1_000, 3);
        let path = std::env::temp_dir().join(format!("vibroplant-{}.hgrm", std::process::id()));
        write_hgrm(&path, &histogram, 1_000.0).unwrap();
        let hgrm = parse_hgrm(&std::fs::read_to_string(&path).unwrap());
        std::fs::remove_file(&path).unwrap();
        assert_eq!(hgrm.total_count, 1_000);
    }

    #[test]
    fn histogram_saturates_beyond_ten_seconds() {
        let mut histogram = new_histogram();
        histogram.saturating_record(u64::MAX);
        histogram.saturating_record(0);
        assert_eq!(histogram.len(), 2);
        assert!(histogram.equivalent(histogram.max(), HISTOGRAM_HIGHEST_NS));
        assert_eq!(histogram.min(), 0);
    }

    #[test]
    fn summary_line_is_in_microseconds() {
        let summary = LatencySummary {
            count: 50_000,
            min_ns: 120,
            p50_ns: 2_340,
            p90_ns: 4_000,
            p99_ns: 9_840,
            p999_ns: 25_149,
            max_ns: 130_200,
        };
        assert_eq!(
            format_summary_line("lateness", &summary),
            "lateness: n=50000 min=0.1 p50=2.3 p90=4.0 p99=9.8 p99.9=25.1 max=130.2 µs"
        );
    }
}
