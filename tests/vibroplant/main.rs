//! The top-level integration tests, one binary: the programs end to end (`serve`,
//! `ctl`, recordings, the drive controllers, iceoryx2 domains, the offline commands)
//! and every README example. They run the binaries of `vibroplant-cli`
//! ([`support::bin`]) and talk to them with the client library; none needs the
//! facade crate.

mod support;

mod controllers;
mod ctl;
mod domain;
mod plant_cli;
mod readme;
mod recording;
mod serve;
