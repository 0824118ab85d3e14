//! The latency histogram of every vibroplant process, and its summary.
//!
//! The client library's `RoundTrip` and the server's telemetry (lateness,
//! period, step, input age) record into the same histogram, so their
//! percentiles have the same precision and compare directly.

use hdrhistogram::Histogram;
use serde::ser::SerializeStruct;
use serde::{Deserialize, Serialize, Serializer};

/// Lowest value [`new_histogram`] tells apart from 0: 1 ns.
pub const HISTOGRAM_LOWEST_NS: u64 = 1;
/// Highest value [`new_histogram`] tracks: 10 s.
pub const HISTOGRAM_HIGHEST_NS: u64 = 10_000_000_000;
/// Significant decimal digits [`new_histogram`] keeps: values are exact to 1 part in 1000.
pub const HISTOGRAM_SIGNIFICANT_DIGITS: u8 = 3;

/// A latency histogram in ns: 1 ns .. 10 s at 3 significant digits (~190 KiB), no
/// auto-resize, so recording never allocates.
///
/// Record with [`Histogram::saturating_record`]: values beyond 10 s are saturated to the
/// top of the range instead of being dropped (a stall that long is already fatal to the
/// loop, so its exact size does not matter, but its count does).
pub fn new_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(
        HISTOGRAM_LOWEST_NS,
        HISTOGRAM_HIGHEST_NS,
        HISTOGRAM_SIGNIFICANT_DIGITS,
    )
    .expect("constant histogram bounds are valid")
}

/// Percentiles of a latency histogram, ns. All 0 when nothing was recorded.
///
/// Values are the histogram's equivalent-value bounds: `min_ns` the lowest,
/// the percentiles and `max_ns` the highest value of their bucket.
///
/// As JSON (the server's `--stats-json`, `vibroplant doctor`, the latency bench)
/// the keys are short — `count`, `min`, `p50`, `p90`, `p99`, `p999`, `max` — the
/// unit being in the enclosing key (`lateness_ns`); [`LatencySummary::serialize_ns_keys`]
/// writes the field names instead (`min_ns`, …: a drive's `--json` summary).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct LatencySummary {
    /// Recorded values. Unit: count.
    pub count: u64,
    /// Smallest value. Unit: ns.
    #[serde(rename = "min", alias = "min_ns")]
    pub min_ns: u64,
    /// Median. Unit: ns.
    #[serde(rename = "p50", alias = "p50_ns")]
    pub p50_ns: u64,
    /// 90th percentile. Unit: ns.
    #[serde(rename = "p90", alias = "p90_ns")]
    pub p90_ns: u64,
    /// 99th percentile. Unit: ns.
    #[serde(rename = "p99", alias = "p99_ns")]
    pub p99_ns: u64,
    /// 99.9th percentile. Unit: ns.
    #[serde(rename = "p999", alias = "p999_ns")]
    pub p999_ns: u64,
    /// Largest value. Unit: ns.
    #[serde(rename = "max", alias = "max_ns")]
    pub max_ns: u64,
}

impl LatencySummary {
    /// Serializes under the field names (`count`, `min_ns`, `p50_ns`, …), for
    /// `#[serde(serialize_with = "LatencySummary::serialize_ns_keys")]`.
    pub fn serialize_ns_keys<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut out = serializer.serialize_struct("LatencySummary", 7)?;
        out.serialize_field("count", &self.count)?;
        out.serialize_field("min_ns", &self.min_ns)?;
        out.serialize_field("p50_ns", &self.p50_ns)?;
        out.serialize_field("p90_ns", &self.p90_ns)?;
        out.serialize_field("p99_ns", &self.p99_ns)?;
        out.serialize_field("p999_ns", &self.p999_ns)?;
        out.serialize_field("max_ns", &self.max_ns)?;
        out.end()
    }
}

impl From<&Histogram<u64>> for LatencySummary {
    fn from(histogram: &Histogram<u64>) -> Self {
        if histogram.is_empty() {
            return Self::default();
        }
        Self {
            count: histogram.len(),
            min_ns: histogram.min(),
            p50_ns: histogram.value_at_quantile(0.5),
            p90_ns: histogram.value_at_quantile(0.9),
            p99_ns: histogram.value_at_quantile(0.99),
            p999_ns: histogram.value_at_quantile(0.999),
            max_ns: histogram.max(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_of_known_values() {
        let mut histogram = new_histogram();
        for ns in 1..=1_000 {
            histogram.saturating_record(ns);
        }
        assert_eq!(
            LatencySummary::from(&histogram),
            LatencySummary {
                count: 1_000,
                min_ns: 1,
                p50_ns: 500,
                p90_ns: 900,
                p99_ns: 990,
                p999_ns: 999,
                max_ns: 1_000,
            }
        );
        assert_eq!(
            LatencySummary::from(&new_histogram()),
            LatencySummary::default()
        );
    }

    #[test]
    fn json_keys_are_short_or_carry_the_unit() {
        let summary = LatencySummary {
            count: 1,
            min_ns: 2,
            p50_ns: 3,
            p90_ns: 4,
            p99_ns: 5,
            p999_ns: 6,
            max_ns: 7,
        };
        let short = r#"{"count":1,"min":2,"p50":3,"p90":4,"p99":5,"p999":6,"max":7}"#;
        assert_eq!(serde_json::to_string(&summary).unwrap(), short);
        let mut ns = Vec::new();
        summary
            .serialize_ns_keys(&mut serde_json::Serializer::new(&mut ns))
            .unwrap();
        let ns = String::from_utf8(ns).unwrap();
        assert_eq!(
            ns,
            r#"{"count":1,"min_ns":2,"p50_ns":3,"p90_ns":4,"p99_ns":5,"p999_ns":6,"max_ns":7}"#
        );
        for text in [short, ns.as_str()] {
            assert_eq!(
                serde_json::from_str::<LatencySummary>(text).unwrap(),
                summary
            );
        }
    }

    #[test]
    fn histogram_saturates_beyond_ten_seconds() {
        let mut histogram = new_histogram();
        histogram.saturating_record(u64::MAX);
        assert!(histogram.equivalent(histogram.max(), HISTOGRAM_HIGHEST_NS));
    }
}
