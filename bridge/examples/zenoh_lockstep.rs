//! A lockstep controller with zenoh alone (no iceoryx2 ports, no shared
//! memory): drives an exposed plant with `P sin(ω k dt)` and prints the
//! command → state round trip.
//!
//! ```sh
//! vibroplant-bridge credentials                                # once: the rig's credentials
//! vibroplant serve --set server.mode=lockstep --set excitation.source=external --prefix rig2
//! vibroplant-bridge expose --prefix rig2                       # listens on tcp/127.0.0.1:7447
//! cargo run --release -p vibroplant-bridge --example zenoh_lockstep -- rig2 tcp/127.0.0.1:7447 10000
//! ```
//!
//! It connects with the rig's credentials from their default file
//! ([`ZenohPlant::connect`]).

use std::time::Duration;

use vibroplant_bridge::zenoh_plant::ZenohPlant;

fn main() -> Result<(), Box<dyn core::error::Error>> {
    let mut args = std::env::args().skip(1);
    let prefix = args.next().unwrap_or_else(|| "vibroplant".into());
    let endpoint = args.next().unwrap_or_else(|| "tcp/127.0.0.1:7447".into());
    let ticks: u64 = args.next().map_or(Ok(10_000), |t| t.parse())?;
    let (amplitude_n, omega_rad_s, dt_s) = (480.0, 314.0, 1e-4);

    let mut plant = ZenohPlant::connect(&prefix, &[endpoint])?;
    // A server that already ran: continue after its newest state (none: tick 0).
    let first = plant
        .newest_state(Duration::from_secs(5))?
        .map_or(0, |state| state.tick + 1);
    let mut rtt_ns = Vec::with_capacity(ticks as usize);
    for tick in first..first + ticks {
        let force_n = amplitude_n * (omega_rad_s * tick as f64 * dt_s).sin();
        let sent = vibroplant_schemas::monotonic_ns();
        // Until expose has matched this publisher, the first command may be lost:
        // it is resent every 0.2 s, up to 50 times.
        let (tries, timeout) = if tick == first {
            (50, Duration::from_millis(200))
        } else {
            (1, Duration::from_secs(5))
        };
        let mut state =
            Err(vibroplant_bridge::zenoh_plant::ZenohPlantError::Timeout { tick, timeout });
        for _ in 0..tries {
            plant.send_force_for_tick(tick, force_n)?;
            state = plant.state_of_tick(tick, timeout);
            if state.is_ok() {
                break;
            }
        }
        let state = state?;
        rtt_ns.push(vibroplant_schemas::monotonic_ns() - sent);
        if tick + 1 == first + ticks {
            println!(
                "tick {}: tray {:.6} mm, force {:.3} N",
                state.tick,
                state.x_m[0] * 1e3,
                state.force_applied_n
            );
        }
    }
    rtt_ns.sort_unstable();
    let at = |q: f64| rtt_ns[((rtt_ns.len() - 1) as f64 * q) as usize] as f64 / 1e3;
    println!(
        "{ticks} lockstep ticks over zenoh: round trip p50 {:.1} µs, p99 {:.1} µs",
        at(0.5),
        at(0.99)
    );
    plant.close();
    Ok(())
}
