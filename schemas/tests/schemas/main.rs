//! The wire contract's integration tests, one binary: every type through real
//! iceoryx2 services, the pinned byte layout and `LAYOUT.md`.

mod iceoryx2_payload;
// The layout as JSON needs the `json` feature.
#[cfg(feature = "json")]
mod layout;
mod layout_md;
