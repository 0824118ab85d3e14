//! `vibroplant serve` end to end: the real binary, real `ipc` services, a
//! real client library, one unique prefix per test, and no iceoryx2 residue
//! (`/dev/shm`, `/tmp/iceoryx2`) after each test.
//!
//! Server tests take a lock ([`support::serial`]) so that only one real-time
//! server runs at a time. No test asserts a maximum runtime: bounds on the
//! server's reaction (the watchdog) are measured in simulated ticks.

use crate::support;
use std::time::{Duration, Instant};

use crate::support::{
    Csv, PATIENCE, STATE_COLUMNS, Served, assert_gone, assert_no_residue,
    assert_replays_bit_identically, child_role, forces, run, serial, server, spawn_child,
    state_where,
};
use vibroplant_client::testing::{Resources, TestServer};
use vibroplant_client::{
    ForceCommand, GoneReason, PlantClient, SCHEMA_VERSION, flags, monotonic_ns,
};
use vibroplant_schemas::run_state;

type TestResult = Result<(), Box<dyn core::error::Error>>;

/// The server's tick: 10 kHz.
const DT_S: f64 = 1e-4;

/// Not a test: the body of the `force_publisher` helper process. Run as a
/// child (`CHILD_ENV = "<prefix>|<force_n>"`), it sends `force_n` every
/// 0.5 ms until it is killed or its parent dies.
#[test]
fn child_force_publisher() {
    let Some(role) = child_role() else {
        return;
    };
    let (prefix, force) = role.split_once('|').expect("prefix|force_n");
    let force_n: f64 = force.parse().expect("force_n");
    // SAFETY: getppid(2) has no preconditions.
    let parent = unsafe { libc::getppid() };
    let mut client = loop {
        match PlantClient::builder()
            .prefix(prefix)
            .node_name("force-publisher")
            .create()
        {
            Ok(client) => break client,
            Err(_) => std::thread::sleep(Duration::from_millis(10)),
        }
    };
    // SAFETY: as above.
    while unsafe { libc::getppid() } == parent {
        let _ = client.send_force(force_n);
        std::thread::sleep(Duration::from_micros(500));
    }
}

#[test]
fn samples_flow_in_real_time_in_tick_order_with_their_time() -> TestResult {
    // Protocol, not speed: the rate is measured by `cargo bench --bench latency`.
    let mut server = Served::start(server().set("server.mode", "realtime"))?;
    {
        let mut client = server.connected_client()?;
        let mut ticks = Vec::with_capacity(5000);
        while ticks.len() < 5000 {
            let state = client.next_state(PATIENCE)?;
            assert_eq!(
                state.sim_time_s,
                state.tick as f64 * 1e-4,
                "tick {}",
                state.tick
            );
            ticks.push(state.tick);
        }
        assert!(
            ticks.windows(2).all(|w| w[1] > w[0]),
            "a state arrived twice or out of order"
        );
    }
    server.stop(&[])?;
    Ok(())
}

#[test]
fn lockstep_states_are_bit_identical_to_simulate_force_from_of_the_same_forces() -> TestResult {
    let n = 5000;
    let sent = forces(n, 800.0);
    let mut server = Served::start(server().set("excitation.source", "external").record())?;
    let mut states = Vec::with_capacity(n);
    {
        let mut client = server.client()?;
        for (k, &force_n) in sent.iter().enumerate() {
            let seq = client.send_force_for_tick(k as u64, force_n)?;
            let state = client.next_state(PATIENCE)?;
            if k == 0 {
                server.resources.add_now();
            }
            assert_eq!(state.tick, k as u64);
            assert_eq!(state.flags, 0, "tick {k}");
            assert_eq!(state.applied_seq, seq);
            assert_eq!(
                state.force_applied_n.to_bits(),
                force_n.to_bits(),
                "tick {k}"
            );
            states.push(state);
        }
    }
    let exit = server.stop(&[])?;

    // The same forces, offline: one row per tick plus the final state.
    let forces_csv = exit.work_dir().join("forces.csv");
    let mut text = String::from("tick,force_n\n");
    for (k, f) in sent.iter().chain([&0.0]).enumerate() {
        text += &format!("{k},{f}\n");
    }
    std::fs::write(&forces_csv, text)?;
    let simulated = exit.work_dir().join("simulated.csv");
    support::simulate_force_from(&forces_csv, &simulated);
    let sim = Csv::read(&simulated);
    assert_eq!(sim.rows.len(), n + 1);
    for (k, state) in states.iter().enumerate() {
        assert_eq!(sim.u64(k, "tick"), k as u64);
        let live = state.x_m.iter().chain(&state.v_m_s);
        for (column, value) in STATE_COLUMNS.iter().zip(live) {
            assert_eq!(sim.bits(k, column), value.to_bits(), "tick {k} {column}");
        }
        assert_eq!(
            sim.bits(k, "force_n"),
            state.force_applied_n.to_bits(),
            "tick {k}"
        );
    }

    // The server's own recording says the same.
    let record = Csv::read(exit.record_path.as_deref().ok_or("no recording")?);
    assert_eq!(record.rows.len(), n);
    for k in 0..n {
        assert_eq!(record.u64(k, "tick"), k as u64);
        for column in STATE_COLUMNS.iter().chain(&["force_n"]) {
            assert_eq!(
                record.bits(k, column),
                sim.bits(k, column),
                "tick {k} {column}"
            );
        }
    }
    Ok(())
}

#[test]
fn a_recorded_real_time_run_on_the_internal_source_replays_bit_identically() -> TestResult {
    let mut server = Served::start(server().set("server.mode", "realtime").record())?;
    {
        let mut client = server.client()?;
        state_where(&mut client, |s| s.tick >= 5000)?;
        server.resources.add_now();
    }
    let exit = server.stop(&[])?;
    let rows = assert_replays_bit_identically(&exit);
    assert!(rows >= 5000, "{rows} rows");
    Ok(())
}

#[test]
fn a_recorded_real_time_run_with_an_external_controller_replays_bit_identically() -> TestResult {
    let mut server = Served::start(
        server()
            .set("server.mode", "realtime")
            .set("excitation.source", "external")
            .record(),
    )?;
    {
        let mut client = server.client()?;
        loop {
            // The paper's drive, sampled by a controller process: 480 sin(314 t).
            let state = client.wait_state(PATIENCE)?;
            client.send_force(480.0 * (314.0 * state.sim_time_s).sin())?;
            // Until the server applied a command of ours (protocol, not a count of
            // ticks: under load the watchdog zeroes many of them, which replay
            // reproduces, flags and all).
            if state.tick >= 5000 && state.applied_seq > 0 {
                break;
            }
        }
        server.resources.add_now();
    }
    let exit = server.stop(&[])?;
    let record = Csv::read(exit.record_path.as_deref().ok_or("no recording")?);
    let forced = (0..record.rows.len())
        .filter(|&k| f64::from_bits(record.bits(k, "force_n")) != 0.0)
        .count();
    eprintln!(
        "{forced} of {} ticks carried the controller's force",
        record.rows.len()
    );
    assert!(forced > 0, "the controller's force never reached the plant");
    assert_replays_bit_identically(&exit);
    Ok(())
}

/// Sends a `ForceCommand` of another schema version, as a peer built from other
/// schemas would. Keep the returned peer until the server has answered.
fn send_foreign_schema_command(
    prefix: &str,
    target_tick: u64,
) -> Result<impl Sized, Box<dyn core::error::Error>> {
    let mut command = ForceCommand::new(1, monotonic_ns(), 50.0).for_tick(target_tick);
    command.schema_version = SCHEMA_VERSION + 1;
    support::send_from_raw_peer(prefix, "foreign-schema-peer", command)
}

#[test]
fn non_finite_huge_and_foreign_schema_forces_are_rejected_or_saturated_counted_and_flagged()
-> TestResult {
    let mut server = Served::start(
        server()
            .set("excitation.source", "external")
            .set("server.max_force_n", 1000)
            .set("server.status_period_ms", 50)
            .stats_json(),
    )?;
    let prefix = server.prefix().to_owned();
    {
        let mut client = server.client()?;
        server.resources.add_now();
        let plan = [
            (10.0, 0, 10.0),
            (f64::NAN, flags::INPUT_REJECTED, 10.0),
            (f64::INFINITY, flags::INPUT_REJECTED, 10.0),
            (f64::NEG_INFINITY, flags::INPUT_REJECTED, 10.0),
            (1e300, flags::INPUT_SATURATED, 1000.0),
            (-1e12, flags::INPUT_SATURATED, -1000.0),
            (20.0, 0, 20.0),
        ];
        let checked = flags::INPUT_REJECTED | flags::INPUT_SATURATED;
        for (k, &(sent, flag, applied)) in plan.iter().enumerate() {
            client.send_force_for_tick(k as u64, sent)?;
            let state = client.next_state(PATIENCE)?;
            assert_eq!(state.tick, k as u64);
            assert_eq!(
                state.flags & checked,
                flag,
                "tick {k}: sent {sent}, {state:?}"
            );
            assert_eq!(state.force_applied_n, applied, "tick {k}: sent {sent}");
            assert!(
                state
                    .x_m
                    .iter()
                    .chain(&state.v_m_s)
                    .chain(&state.a_m_s2)
                    .all(|v| v.is_finite())
            );
        }

        // Tick 7: a command of another schema version first, then a valid one.
        let tick = plan.len() as u64;
        let foreign = send_foreign_schema_command(&prefix, tick)?;
        client.send_force_for_tick(tick, 30.0)?;
        let state = client.next_state(PATIENCE)?;
        drop(foreign);
        assert_eq!(state.tick, tick);
        assert_ne!(state.flags & flags::INPUT_REJECTED, 0, "{state:?}");
        assert_eq!(state.force_applied_n, 30.0);

        // Counted in the status (published every 50 ms).
        let deadline = Instant::now() + PATIENCE;
        loop {
            let status = client.status()?;
            if let Some(s) = status
                && s.rejected_inputs == 4
                && s.saturated_inputs == 2
            {
                break;
            }
            assert!(
                Instant::now() < deadline,
                "status never counted them: {status:?}"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    let exit = server.stop(&[])?;
    let stats: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(
        exit.stats_json_path.as_ref().ok_or("stats")?,
    )?)?;
    assert_eq!(stats["rejected_inputs"], 4, "{stats}");
    assert_eq!(stats["saturated_inputs"], 2, "{stats}");
    assert_eq!(stats["ticks"], 8, "{stats}");
    Ok(())
}

#[test]
fn a_killed_publisher_trips_the_watchdog_and_the_server_keeps_ticking() -> TestResult {
    let (input_timeout_ms, status_period_ms) = (10.0, 100.0);
    let mut server = Served::start(
        server()
            .set("server.mode", "realtime")
            .set("excitation.source", "external")
            .set("server.input_timeout_ms", input_timeout_ms)
            .set("server.status_period_ms", status_period_ms)
            .stats_json(),
    )?;
    let prefix = server.prefix().to_owned();
    let mut publisher = spawn_child("serve::child_force_publisher", &format!("{prefix}|100"));
    let publisher_pid = publisher.0.id();
    {
        let mut client = server.client()?;
        state_where(&mut client, |s| {
            s.force_applied_n == 100.0 && s.flags & flags::INPUT_LOST == 0
        })?;
        server.resources.add_now(); // the publisher's node and ports too

        let killed_at_ns = monotonic_ns();
        publisher.0.kill()?; // SIGKILL
        publisher.0.wait()?;
        let first_after = state_where(&mut client, |s| s.published_at_ns >= killed_at_ns)?;
        let lost = if first_after.flags & flags::INPUT_LOST != 0 {
            first_after
        } else {
            state_where(&mut client, |s| s.flags & flags::INPUT_LOST != 0)?
        };
        let after_s = (lost.tick - first_after.tick) as f64 * DT_S;
        eprintln!(
            "input lost {:.1} ms (simulated) after the kill",
            after_s * 1e3
        );
        assert!(
            after_s <= (input_timeout_ms + status_period_ms) * 1e-3,
            "watchdog tripped {after_s} s after the kill"
        );
        assert_eq!(lost.force_applied_n, 0.0, "on_input_loss = zero");
        assert_ne!(lost.flags & flags::INPUT_STALE, 0);

        // The server keeps ticking, and counts the loss.
        state_where(&mut client, |s| s.tick >= lost.tick + 2000)?;
        let deadline = Instant::now() + PATIENCE;
        while client.status()?.is_none_or(|s| s.input_loss_events < 1) {
            assert!(Instant::now() < deadline, "status never counted the loss");
            std::thread::sleep(Duration::from_millis(10));
        }

        // A new controller takes over.
        let deadline = Instant::now() + PATIENCE;
        loop {
            client.send_force(50.0)?;
            let state = client.wait_state(PATIENCE)?;
            if state.force_applied_n == 50.0 && state.flags & flags::INPUT_LOST == 0 {
                break;
            }
            assert!(
                Instant::now() < deadline,
                "the new controller never took over"
            );
        }
    }
    let exit = server.stop(&[publisher_pid])?;
    let stats: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(
        exit.stats_json_path.as_ref().ok_or("stats")?,
    )?)?;
    assert!(stats["input_loss_events"].as_u64() >= Some(1), "{stats}");
    Ok(())
}

#[test]
fn a_second_server_on_the_same_prefix_is_refused() -> TestResult {
    let mut server = Served::start(server().set("excitation.source", "external"))?;
    let (prefix, pid) = (server.prefix().to_owned(), server.pid());
    let second = run(&[
        "serve",
        "--prefix",
        &prefix,
        "--set",
        "server.mode=lockstep",
    ]);
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("another vibroplant server"), "{stderr}");
    assert!(stderr.contains(&format!("pid {pid}")), "{stderr}");
    assert!(stderr.contains(&prefix), "{stderr}");
    {
        // The first one still serves.
        let mut client = server.client()?;
        client.send_force_for_tick(0, 5.0)?;
        let state = client.next_state(PATIENCE)?;
        assert_eq!((state.tick, state.force_applied_n), (0, 5.0));
        server.resources.add_now();
    }
    server.stop(&[])?;
    Ok(())
}

#[test]
fn sigterm_exits_0_with_a_complete_recording_and_a_final_status() -> TestResult {
    let _serial = serial();
    let server = server()
        .set("server.mode", "realtime")
        .set("server.status_period_ms", 100)
        .record()
        .stats_json()
        .spawn()?;
    let (prefix, pid) = (server.prefix().to_owned(), server.pid());
    let mut resources = Resources::capture(&prefix);
    let mut client = server.client()?;
    state_where(&mut client, |s| s.tick >= 3000)?;
    // A status received before the stop: the client is connected to the status
    // publisher, so the final one reaches it (a subscriber that never read from the
    // publisher before it left gets nothing, however long the run was).
    let deadline = Instant::now() + PATIENCE;
    while client.status()?.is_none() {
        assert!(Instant::now() < deadline, "no status within {PATIENCE:?}");
        std::thread::sleep(Duration::from_millis(5));
    }
    resources.add_now();
    let exit = server.terminate()?;
    assert_eq!(exit.status.code(), Some(0), "{}", exit.stderr);

    let record = Csv::read(exit.record_path.as_deref().ok_or("no recording")?);
    assert_eq!(
        record.header.join(","),
        "tick,t_s,x1_m,x2_m,x3_m,v1_m_s,v2_m_s,v3_m_s,force_n,flags"
    );
    let rows = record.rows.len();
    for k in 0..rows {
        assert_eq!(record.u64(k, "tick"), k as u64, "row {k}");
    }
    let stats: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(
        exit.stats_json_path.as_ref().ok_or("stats")?,
    )?)?;
    assert_eq!(
        stats["ticks"].as_u64(),
        Some(rows as u64),
        "one row per tick: {stats}"
    );
    assert!(
        exit.stderr.contains(&format!("recorded {rows} rows")),
        "{}",
        exit.stderr
    );
    assert!(exit.stderr.contains("(0 lost"), "{}", exit.stderr);

    // The last status says it stopped, and then the client finds it gone.
    let status = client.status()?.ok_or("no status")?;
    assert_eq!(status.run_state, run_state::STOPPING, "{status:?}");
    let err = loop {
        match client.wait_state(PATIENCE) {
            Ok(_) => continue,
            Err(e) => break e,
        }
    };
    assert_gone(&err, &[GoneReason::Stopped]);
    drop(client);
    assert_no_residue(&resources, &[pid]);
    Ok(())
}

#[test]
fn a_killed_server_is_reported_gone_and_the_same_client_continues_after_a_restart() -> TestResult {
    let _serial = serial();
    let first = server().set("excitation.source", "external").spawn()?;
    let prefix = first.prefix().to_owned();
    let mut client = first
        .client_builder()
        .server_timeout(Duration::from_millis(300))
        .create()?;
    client.send_force_for_tick(0, 1.0)?;
    assert_eq!(client.next_state(PATIENCE)?.tick, 0);
    let mut resources = Resources::capture(&prefix);

    let first_pid = first.kill(); // SIGKILL: no cleanup
    let err = client.wait_state(PATIENCE).unwrap_err();
    eprintln!("client after kill -9 of the server: {err}");
    assert_gone(&err, &[GoneReason::NodeDead, GoneReason::Stopped]);

    let second = server()
        .prefix(prefix.clone())
        .set("excitation.source", "external")
        .spawn()?;
    let deadline = Instant::now() + PATIENCE;
    while let Err(e) = client.send_force_for_tick(0, 2.0) {
        assert!(Instant::now() < deadline, "never reconnected: {e}");
        std::thread::sleep(Duration::from_millis(5));
    }
    let state = client.next_state(PATIENCE)?;
    assert_eq!((state.tick, state.force_applied_n), (0, 2.0), "{state:?}");
    resources.add_now();
    drop(client);
    let second_pid = second.pid();
    let exit = second.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
    assert_no_residue(&resources, &[first_pid, second_pid]);
    Ok(())
}

#[test]
fn a_test_server_leaves_nothing_behind_even_when_not_stopped_explicitly() -> TestResult {
    let _serial = serial();
    let server: TestServer = server().set("excitation.source", "external").spawn()?;
    let (prefix, pid) = (server.prefix().to_owned(), server.pid());
    let mut resources = Resources::capture(&prefix);
    assert!(!resources.left().services.is_empty());
    {
        let mut client = server.client()?;
        client.send_force_for_tick(0, 1.0)?;
        client.next_state(PATIENCE)?;
        resources.add_now();
        assert!(!resources.left().files.is_empty());
    }
    drop(server);
    assert_no_residue(&resources, &[pid]);
    Ok(())
}

/// The crate-level example of `vibroplant_client::testing`, as a downstream
/// project would write it (the binary found next to the test executable).
#[test]
fn a_plant_in_the_loop_test_in_ten_lines() {
    let _serial = serial();
    support::bin(); // build it, as `cargo build --workspace --bins` would
    let server = TestServer::builder()
        .set("excitation.source", "external")
        .spawn()
        .unwrap();
    let mut client = server.client().unwrap(); // lockstep by default: ticks from 0
    for tick in 0..1000 {
        client.send_force_for_tick(tick, 100.0).unwrap();
        let state = client.next_state(Duration::from_secs(5)).unwrap();
        assert_eq!((state.tick, state.force_applied_n), (tick, 100.0));
    }
    let mut resources = Resources::capture(server.prefix());
    resources.add_now();
    let pid = server.pid();
    drop(client);
    drop(server); // stops it and removes its iceoryx2 resources
    assert_no_residue(&resources, &[pid]);
}

#[test]
fn lockstep_stray_far_future_command_from_a_second_publisher_never_stalls_the_due_tick()
-> TestResult {
    let mut server = Served::start(server().set("excitation.source", "external").stats_json())?;
    let prefix = server.prefix().to_owned();
    {
        // A second publisher's stray command for tick 1e9, sent before the controller
        // starts, and kept alive (with its publisher) for the whole run.
        let _stray = support::send_from_raw_peer(
            &prefix,
            "stray-peer",
            ForceCommand::new(1, monotonic_ns(), 999.0).for_tick(1_000_000_000),
        )?;
        let mut client = server.client()?;
        for tick in 0..500 {
            client.send_force_for_tick(tick, 1.5)?;
            let state = client.next_state(PATIENCE)?;
            if tick == 0 {
                server.resources.add_now();
            }
            assert_eq!((state.tick, state.force_applied_n), (tick, 1.5));
        }
    }
    let exit = server.stop(&[])?;
    let stats = std::fs::read_to_string(exit.stats_json_path.as_deref().ok_or("no stats")?)?;
    let stats: serde_json::Value = serde_json::from_str(&stats)?;
    assert_eq!(stats["rejected_inputs"], 1, "{stats}");
    assert!(
        exit.stderr.contains("is more than 63 ticks ahead"),
        "{}",
        exit.stderr
    );
    Ok(())
}

#[test]
fn the_readme_controller_damps_the_frame_and_holds_the_tray_bounded() -> TestResult {
    // README's snippet, in lockstep: p = 2000 · v_frame on top of the paper's
    // 480 N sine (source = sum), answering state k with the force of tick k + 1.
    let mut server = Served::start(server().set("excitation.source", "sum"))?;
    let mut tray_peak_m = 0.0f64;
    {
        let mut client = server.client()?;
        let mut force = 0.0;
        for tick in 0..50_000u64 {
            client.send_force_for_tick(tick, force)?;
            let state = client.next_state(PATIENCE)?;
            if tick == 0 {
                server.resources.add_now();
            }
            assert_eq!(state.flags & flags::INPUT_SATURATED, 0, "tick {tick}");
            force = 2000.0 * state.v_m_s[1];
            if tick >= 40_000 {
                tray_peak_m = tray_peak_m.max(state.x_m[0].abs());
            }
        }
    }
    server.stop(&[])?;
    eprintln!(
        "tray peak over the last second: {:.4} mm",
        tray_peak_m * 1e3
    );
    assert!(
        (0.3e-3..0.6e-3).contains(&tray_peak_m),
        "tray peak {tray_peak_m} m"
    );
    Ok(())
}

/// The one start-up line of `server.realtime = "auto"` in `stderr`.
fn auto_line(stderr: &str) -> String {
    let lines: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("realtime auto:"))
        .collect();
    assert_eq!(lines.len(), 1, "one realtime line expected:\n{stderr}");
    assert!(
        !stderr.contains("knob "),
        "auto prints one line, not one per knob:\n{stderr}"
    );
    lines[0].to_owned()
}

#[test]
fn realtime_auto_says_in_one_line_what_it_applied_and_what_it_refused() -> TestResult {
    let _serial = serial();
    let prefix = vibroplant_client::testing::unique_prefix("rt-auto");
    let out = run(&[
        "serve",
        "--prefix",
        &prefix,
        "--duration",
        "0.05",
        "--set",
        "server.realtime=auto",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let line = auto_line(&stderr);
    assert!(
        line.contains("applied ") && line.contains("; refused "),
        "{line}"
    );
    // SAFETY: geteuid has no preconditions.
    let root = unsafe { libc::geteuid() } == 0;
    let two_cpus = std::thread::available_parallelism().map_or(1, |n| n.get()) >= 2;
    if root {
        assert!(line.contains("SCHED_FIFO priority 80"), "{line}");
        assert!(line.contains("mlockall"), "{line}");
        assert!(!line.contains("fifo_priority ("), "{line}");
        if two_cpus {
            assert!(line.contains("pinned to cpu"), "{line}");
        }
    }
    Ok(())
}

/// As root, runs the same server as user `nobody` (`setpriv`), in a directory of its
/// own whose `config/iceoryx2.toml` gives it an iceoryx2 domain it may write: SCHED_FIFO,
/// mlockall and cpu_dma_latency are refused, each with its reason.
#[test]
fn realtime_auto_as_an_unprivileged_user_refuses_what_it_may_not_and_says_why() -> TestResult {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 || !std::path::Path::new("/usr/bin/setpriv").exists() {
        eprintln!("skipped: needs root and setpriv to become nobody");
        return Ok(());
    }
    let _serial = serial();
    let dir = std::env::temp_dir().join(format!("vp-nobody-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let chown = std::process::Command::new("chown")
        .args(["-R", "nobody:nogroup"])
        .arg(&dir)
        .status()?;
    assert!(chown.success());
    // nobody's own iceoryx2 domain, with its root in a directory nobody owns.
    let domain =
        vibroplant_client::Domain::with(&format!("vpnb{}", std::process::id()), dir.join("iox2"))?;
    let out = std::process::Command::new("/usr/bin/setpriv")
        .args(["--reuid=nobody", "--regid=nogroup", "--clear-groups", "--"])
        .arg(support::bin())
        .args([
            "serve",
            "--prefix",
            "rt-auto-nobody",
            "--duration",
            "0.05",
            "--set",
            "server.realtime=auto",
        ])
        .env(vibroplant_client::DOMAIN_ENV, domain.name())
        .env(vibroplant_client::DOMAIN_ROOT_ENV, domain.root())
        .current_dir(&dir)
        .output()?;
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let _ = std::fs::remove_dir_all(&dir);
    for file in domain.shm_files() {
        let _ = std::fs::remove_file(file);
    }
    assert!(out.status.success(), "{stderr}");
    let line = auto_line(&stderr);
    // nobody keeps root's limits (setpriv changes ids only): what it may do follows them.
    let soft_limit = |resource| {
        let mut limit = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        // SAFETY: `limit` is a valid rlimit to write into.
        unsafe { libc::getrlimit(resource, &mut limit) };
        limit.rlim_cur
    };
    if soft_limit(libc::RLIMIT_RTPRIO) == 0 {
        assert!(
            line.contains("fifo_priority (no CAP_SYS_NICE and RLIMIT_RTPRIO = 0"),
            "{line}"
        );
    }
    if soft_limit(libc::RLIMIT_MEMLOCK) != libc::RLIM_INFINITY {
        assert!(line.contains("mlockall (no CAP_IPC_LOCK"), "{line}");
    }
    assert!(
        line.contains("cpu_dma_latency (/dev/cpu_dma_latency is not writable"),
        "{line}"
    );
    assert!(!line.contains("SCHED_FIFO priority 80"), "{line}");
    Ok(())
}

#[test]
fn status_line_shows_the_drive_frequency_tray_amplitude_of_response_on_the_damped_plant() {
    // Issue 11's acceptance: once the transient has decayed (damped working and
    // isolation modes), the status line's lock-in at ω is `vibroplant response`'s
    // amplitude within 1 %; the peak amplitude beside it is kept as it was.
    let _serial = serial();
    let damped = ["--set", "plant.mu1=290", "--set", "plant.mu_i3=500"];
    let response =
        support::run_ok(&[&["response", "--omega", "314", "--json"][..], &damped].concat());
    let json: serde_json::Value = serde_json::from_slice(&response.stdout).expect("response json");
    let analytic_m = json["points"][0]["amplitude_m"][0].as_f64().expect("A1");
    let prefix = vibroplant_client::testing::unique_prefix("status-lockin");
    let out = support::run_ok(
        &[
            &["serve", "--prefix", prefix.as_str(), "--duration", "4"][..],
            &damped,
        ]
        .concat(),
    );
    support::assert_no_residue(&Resources::capture(&prefix), &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let last = stderr
        .lines()
        .rfind(|l| l.starts_with("t=") && l.contains("| at ω tray "))
        .unwrap_or_else(|| panic!("no status line with the lock-in:\n{stderr}"));
    assert!(
        last.contains("  tray ") && last.contains(" mm  frame "),
        "{last}"
    );
    let at_omega_mm: f64 = last
        .split("| at ω tray ")
        .nth(1)
        .and_then(|rest| rest.split(" mm").next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("{last}"));
    let error = at_omega_mm * 1e-3 / analytic_m - 1.0;
    println!(
        "status line at ω {at_omega_mm} mm, response {:.6} mm ({:+.3} %)",
        analytic_m * 1e3,
        100.0 * error
    );
    // Printed with 3 decimals (1 µm): 1 % of 0.544 mm is 5 µm.
    assert!(error.abs() < 0.01, "{last}");
}
