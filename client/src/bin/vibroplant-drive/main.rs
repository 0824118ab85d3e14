//! `vibroplant-drive`: example drive controllers coupled to a vibroplant server.

mod amplitude;
mod controller;
mod estimator;
mod resonance;
#[cfg(test)]
mod sim;
mod sine;

fn main() {}
