//! Histograms and latency summaries.
