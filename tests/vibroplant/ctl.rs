//! `vibroplant ctl` against a real server: an invalid `set` is refused and
//! changes nothing; `pause`, `resume` and `reset` behave as documented, seen in
//! the state stream.

use crate::support::{
    HOSTILE_VALUES, PATIENCE, Served, assert_no_residue, assert_replays_bit_identically, forces,
    run, run_bounded, serial, server, state_where,
};
use vibroplant_client::flags;
use vibroplant_client::testing::Resources;

type TestResult = Result<(), Box<dyn core::error::Error>>;

fn ctl(prefix: &str, args: &[&str]) -> std::process::Output {
    let mut all = vec!["ctl", "--prefix", prefix];
    all.extend_from_slice(args);
    run(&all)
}

/// `vibroplant ctl status` on `prefix` exits 0.
fn ctl_status_answers(prefix: &str) {
    let out = ctl(prefix, &["status"]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn an_invalid_set_is_refused_and_changes_nothing() -> TestResult {
    let n = 2000;
    let sent = forces(n, 600.0);
    let mut server = Served::start(server().set("excitation.source", "external").record())?;
    let prefix = server.prefix().to_owned();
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
                server.resources.add_now();
            }
            assert_eq!(state.tick, k as u64);
        }
    }
    let exit = server.stop(&[])?;
    // Nothing changed: the whole run replays bit for bit on the original plant.
    assert_replays_bit_identically(&exit);
    Ok(())
}

#[test]
fn pause_resume_and_reset_are_seen_in_the_state_stream() -> TestResult {
    let mut server = Served::start(server().set("server.mode", "realtime"))?;
    let prefix = server.prefix().to_owned();
    {
        let mut client = server.client()?;
        let first = state_where(&mut client, |s| s.tick > 2000)?;
        server.resources.add_now();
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
    server.stop(&[])?;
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
    let mut server = Served::start(server().set("server.mode", "realtime"))?;
    let prefix = server.prefix().to_owned();
    {
        let _client = server.connected_client()?;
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
        ctl_status_answers(&prefix);
    }
    server.stop(&[])?;
    Ok(())
}

/// `ctl set` of every numeric key a running server takes (`plant.*`, `excitation.*`)
/// at every hostile value, on a lockstep server: each is applied (exit 0) or refused
/// with one line naming the key (exit 1), never a panic, never a hang (the harness
/// kills a `ctl` that outlives its limit); the server then still ticks.
#[test]
fn ctl_set_of_every_numeric_key_at_hostile_values_is_applied_or_refused_never_a_panic() -> TestResult
{
    let _serial = serial();
    let server = server().set("excitation.source", "external").spawn()?;
    let (prefix, pid) = (server.prefix().to_owned(), server.pid());
    let mut resources = Resources::capture(&prefix);
    let defaults = serde_json::to_value(vibroplant::Config::default())?;
    let (mut applied, mut refused) = (0, 0);
    let set = |pair: &str| {
        let args = ["ctl", "--prefix", &prefix, "set", pair];
        run_bounded(&args.map(str::to_owned))
    };
    for section in ["plant", "excitation"] {
        for (field, default) in defaults[section].as_object().expect("a table") {
            if !default.is_number() {
                continue;
            }
            let key = format!("{section}.{field}");
            for value in HOSTILE_VALUES {
                let out = set(&format!("{key}={value}"));
                let err = String::from_utf8_lossy(&out.stderr);
                match out.status.code() {
                    Some(0) => {
                        applied += 1;
                        // Back to the default, so each value is tried on the same plant.
                        let back = set(&format!("{key}={default}"));
                        assert!(
                            back.status.success(),
                            "{key}={default}: {}",
                            String::from_utf8_lossy(&back.stderr)
                        );
                    }
                    Some(1) => {
                        refused += 1;
                        assert_eq!(err.trim_end().lines().count(), 1, "{key}={value}: {err}");
                        assert!(err.contains("refused") && err.contains(section), "{err}");
                        assert!(err.len() < 600, "{key}={value}: {err}");
                    }
                    _ => panic!("{key}={value}: {:?}: {err}", out.status),
                }
            }
        }
        resources.add_now();
    }
    assert!(
        applied > 10 && refused > 100,
        "applied {applied}, refused {refused}"
    );
    {
        // Not wedged: the lockstep plant still runs tick by tick.
        let mut client = server.client()?;
        resources.add_now();
        for k in 0..100u64 {
            client.send_force_for_tick(k, 100.0)?;
            assert_eq!(client.next_state(PATIENCE)?.tick, k);
        }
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
    let mut server = Served::start(server().set("server.mode", "realtime"))?;
    let prefix = server.prefix().to_owned();
    {
        let _client = server.connected_client()?;
        // One process holding 8 control clients (iceoryx2's default limit) locked
        // `vibroplant ctl` out before.
        let mut held = Vec::new();
        for _ in 0..8 {
            held.push(ControlClient::builder().prefix(&prefix).create()?);
        }
        ctl_status_answers(&prefix);
        while held.len() < CONTROL_MAX_CLIENTS {
            held.push(ControlClient::builder().prefix(&prefix).create()?);
        }
        server.resources.add_now();
        let out = ctl(&prefix, &["status"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(err.contains("busy") && err.contains("64 clients"), "{err}");
        // Every held client is still answered.
        for c in &mut held {
            assert!(c.status()?.is_ok());
        }
    }
    server.stop(&[])?;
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
    // Real time: the loop competes with the supervisor for the CPUs.
    let mut server = Served::start(server().set("server.mode", "realtime"))?;
    let prefix = server.prefix().to_owned();
    let mut unanswered = Vec::new();
    let mut answered = 0;
    {
        let control = ControlClient::builder().prefix(&prefix).create()?;
        server.resources.add_now();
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
    let exit = server.stop(&[])?;
    assert!(!exit.stderr.contains("could not answer"), "{}", exit.stderr);
    Ok(())
}
