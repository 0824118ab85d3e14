//! The vibroplant real-time plant server: the plant of `vibroplant-plant` served
//! at a fixed rate over zero-copy iceoryx2 (`serve`), its configuration file
//! (`config`), real-time pacing and knobs (`rt`), telemetry and plots.

pub mod config;
pub mod doctor;
pub mod histogram;
pub mod plot;
pub mod rt;
pub mod serve;

/// The keys of a JSON object, in its order: what the pinned-keys tests compare.
#[cfg(test)]
fn object_keys(json: &serde_json::Value) -> Vec<&str> {
    json.as_object()
        .expect("a JSON object")
        .keys()
        .map(String::as_str)
        .collect()
}
