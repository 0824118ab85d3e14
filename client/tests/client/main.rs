//! The client library's integration tests, one binary: `PlantClient` against a
//! stand-in server (`common`), `ControlClient`, `PlantMonitor` and voltages against
//! a real `vibroplant serve`. (`alloc_free` is a binary of its own: it counts
//! allocations with its own `#[global_allocator]`.)

#[path = "../common/mod.rs"]
mod common;

mod client;
mod control;
mod monitor;
mod voltage;
