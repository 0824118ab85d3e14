//! `vibroplant ctl` against a real server: an invalid `set` is refused and
//! changes nothing; `pause`, `resume` and `reset` behave as documented, seen in
//! the state stream.

mod support;

use support::{
    Csv, PATIENCE, STATE_COLUMNS, assert_no_residue, forces, run, run_ok, serial, server,
    state_where,
};
use vibroplant_client::flags;
use vibroplant_client::testing::Resources;

type TestResult = Result<(), Box<dyn core::error::Error>>;

fn ctl(prefix: &str, args: &[&str]) -> std::process::Output {
    let mut all = vec!["ctl", "--prefix", prefix];
    all.extend_from_slice(args);
    run(&all)
}

#[test]
fn an_invalid_set_is_refused_and_changes_nothing() -> TestResult {
    let _serial = serial();
    let n = 2000;
    let sent = forces(n, 600.0);
    let server = server()
        .set("excitation.source", "external")
        .record()
        .spawn()?;
    let (prefix, pid) = (server.prefix().to_owned(), server.pid());
    let mut resources = Resources::capture(&prefix);
    {
        let mut client = server.client()?;
        for (k, &f) in sent.iter().enumerate() {
            if k == n / 2 {
                let out = ctl(&prefix, &["set", "plant.m_a=-5"]);
                let err = String::from_utf8_lossy(&out.stderr);
                assert_eq!(out.status.code(), Some(1), "{err}");
                assert!(err.contains("plant.m_a") && err.contains("> 0"), "{err}");
                let out = ctl(&prefix, &["set", "server.mode=fast"]);
                assert_eq!(out.status.code(), Some(1));
                let out = ctl(&prefix, &["set", "plant.nonsense=1"]);
                assert_eq!(out.status.code(), Some(1));
            }
            client.send_force_for_tick(k as u64, f)?;
            let state = client.next_state(PATIENCE)?;
            if k == 0 {
                resources.add_now();
            }
            assert_eq!(state.tick, k as u64);
        }
    }
    let exit = server.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
    // Nothing changed: the whole run replays bit for bit on the original plant.
    let record_path = exit.record_path.clone().expect("recorded");
    let replay_path = exit.work_dir().join("replay.csv");
    run_ok(&[
        "simulate",
        "--force-from",
        record_path.to_str().expect("path"),
        "--csv",
        replay_path.to_str().expect("path"),
    ]);
    let (record, replay) = (Csv::read(&record_path), Csv::read(&replay_path));
    assert_eq!(record.rows.len(), replay.rows.len());
    for k in 0..record.rows.len() {
        for c in STATE_COLUMNS {
            assert_eq!(record.bits(k, c), replay.bits(k, c), "tick {k} {c}");
        }
    }
    assert_no_residue(&resources, &[pid]);
    Ok(())
}

#[test]
fn pause_resume_and_reset_are_seen_in_the_state_stream() -> TestResult {
    let _serial = serial();
    let server = server().set("server.mode", "realtime").spawn()?;
    let (prefix, pid) = (server.prefix().to_owned(), server.pid());
    let mut resources = Resources::capture(&prefix);
    {
        let mut client = server.client()?;
        let first = state_where(&mut client, |s| s.tick > 2000)?;
        resources.add_now();
        assert_eq!(first.flags & flags::PAUSED, 0);

        let out = ctl(&prefix, &["pause"]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let paused = state_where(&mut client, |s| s.flags & flags::PAUSED != 0)?;
        // Frozen: later samples keep the tick and the state.
        let later = state_where(&mut client, |s| {
            s.flags & flags::PAUSED != 0 && s.published_at_ns > paused.published_at_ns + 20_000_000
        })?;
        assert_eq!(later.tick, paused.tick);
        assert_eq!(later.x_m.map(f64::to_bits), paused.x_m.map(f64::to_bits));

        let out = ctl(&prefix, &["resume"]);
        assert!(out.status.success());
        let resumed = state_where(&mut client, |s| s.flags & flags::PAUSED == 0)?;
        assert!(resumed.tick >= paused.tick);
        // 1 s of ticks before the reset: the stream's restart shows in the ticks even
        // if the one `RESET` sample left the client's 0.1 s queue while `ctl` ran.
        let before = state_where(&mut client, |s| s.tick > (resumed.tick + 100).max(10_000))?;

        let out = ctl(&prefix, &["reset"]);
        assert!(out.status.success());
        let reset = state_where(&mut client, |s| {
            s.flags & flags::RESET != 0 || s.tick < before.tick
        })?;
        assert!(
            reset.tick < before.tick,
            "reset sample at tick {}, after tick {}",
            reset.tick,
            before.tick
        );
        let out = ctl(&prefix, &["status"]);
        assert!(out.status.success());
        assert!(String::from_utf8_lossy(&out.stdout).contains("running"));
    }
    let exit = server.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
    assert_no_residue(&resources, &[pid]);
    Ok(())
}

#[test]
fn ctl_without_a_server_names_the_service_and_exits_2() {
    let out = ctl("vibroplant-test/no-server-here", &["status"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("vibroplant-test/no-server-here/control"),
        "{err}"
    );
}

#[test]
fn ctl_set_of_a_subnormal_mass_is_refused_and_the_server_keeps_answering() -> TestResult {
    let _serial = serial();
    let server = server().set("server.mode", "realtime").spawn()?;
    let (prefix, pid) = (server.prefix().to_owned(), server.pid());
    let mut resources = Resources::capture(&prefix);
    {
        let mut client = server.client()?;
        client.wait_state(PATIENCE)?;
        resources.add_now();
        for set in ["plant.m_a=1e-310", "plant.m_p=4e-324", "plant.c1=1e308"] {
            let out = ctl(&prefix, &["set", set]);
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(1), "{set}: {err}");
            assert!(
                err.contains("refused") && err.contains("plant"),
                "{set}: {err}"
            );
        }
        // The supervisor did not hang: the control plane still answers.
        let out = ctl(&prefix, &["status"]);
        assert_eq!(
            out.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let exit = server.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
    assert_no_residue(&resources, &[pid]);
    Ok(())
}

#[test]
fn serve_with_a_subnormal_mass_is_refused_at_start() {
    let out = run(&["serve", "--set", "plant.m_a=1e-310", "--duration", "1"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("plant.m_a"), "{err}");
}

#[test]
fn ctl_has_room_while_other_clients_hold_connections_and_says_busy_when_full() -> TestResult {
    use vibroplant_client::{CONTROL_MAX_CLIENTS, ControlClient};
    let _serial = serial();
    let server = server().set("server.mode", "realtime").spawn()?;
    let (prefix, pid) = (server.prefix().to_owned(), server.pid());
    let mut resources = Resources::capture(&prefix);
    {
        let mut client = server.client()?;
        client.wait_state(PATIENCE)?;
        resources.add_now();
        // One process holding 8 control clients (iceoryx2's default limit) locked
        // `vibroplant ctl` out before.
        let mut held = Vec::new();
        for _ in 0..8 {
            held.push(ControlClient::builder().prefix(&prefix).create()?);
        }
        let out = ctl(&prefix, &["status"]);
        assert_eq!(
            out.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        while held.len() < CONTROL_MAX_CLIENTS {
            held.push(ControlClient::builder().prefix(&prefix).create()?);
        }
        resources.add_now();
        let out = ctl(&prefix, &["status"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(err.contains("busy") && err.contains("64 clients"), "{err}");
        // Every held client is still answered.
        for c in &mut held {
            assert!(c.status()?.is_ok());
        }
    }
    let exit = server.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
    assert_no_residue(&resources, &[pid]);
    Ok(())
}

/// "1 of 1000 rapid requests was dropped unanswered": back-to-back requests on one
/// client, a fresh client per request (what each `vibroplant ctl` process is), and
/// `vibroplant ctl status` processes. Every request gets its answer; one that did
/// not would be listed here with its error (and the server logs every answer it
/// could not deliver).
#[test]
fn a_thousand_rapid_control_requests_are_each_answered() -> TestResult {
    use vibroplant_client::ControlClient;
    let _serial = serial();
    // Real time: the loop competes with the supervisor for the CPUs.
    let server = server().set("server.mode", "realtime").spawn()?;
    let (prefix, pid) = (server.prefix().to_owned(), server.pid());
    let mut resources = Resources::capture(&prefix);
    let mut unanswered = Vec::new();
    let mut answered = 0;
    {
        let control = ControlClient::builder().prefix(&prefix).create()?;
        resources.add_now();
        for i in 0..1000 {
            match control.status() {
                Ok(r) if r.message().is_ok_and(|m| m.contains("tick")) => answered += 1,
                other => unanswered.push(format!("one client, request {i}: {other:?}")),
            }
        }
    }
    for i in 0..200 {
        let control = ControlClient::builder().prefix(&prefix).create()?;
        match control.status() {
            Ok(_) => answered += 1,
            Err(e) => unanswered.push(format!("fresh client {i}: {e}")),
        }
    }
    for i in 0..20 {
        let out = ctl(&prefix, &["status"]);
        if out.status.success() && String::from_utf8_lossy(&out.stdout).contains("tick") {
            answered += 1;
        } else {
            unanswered.push(format!(
                "ctl process {i}: {:?} {}",
                out.status.code(),
                String::from_utf8_lossy(&out.stderr)
            ));
        }
    }
    assert!(unanswered.is_empty(), "{unanswered:#?}");
    assert_eq!(answered, 1220);
    let exit = server.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
    assert!(!exit.stderr.contains("could not answer"), "{}", exit.stderr);
    assert_no_residue(&resources, &[pid]);
    Ok(())
}
