//! Recordings a rig can trust: `kill -9` leaves a file that replays up to its last
//! complete row; a cut or damaged file is named, never replayed as if whole; a run
//! with a schedule and control-plane changes replays bit for bit, and one that cannot
//! be reproduced is refused; a full disk is reported while the server keeps serving
//! (or stops, with `--record-required`); output paths are checked at start; a doubled
//! SIGINT (`timeout -s INT`) is one clean stop. Real servers, real files, real signals.

use crate::support;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use crate::support::{
    Csv, PATIENCE, assert_bit_identical, assert_no_residue, bin, forces, run, serial, server,
};
use vibroplant_client::testing::{
    Resources, ServerExit, TestServer, TestServerBuilder, TestServerError, unique_prefix,
};

type TestResult = Result<(), Box<dyn core::error::Error>>;

/// A directory of the test's own, removed on success.
struct Scratch(PathBuf);

impl Scratch {
    fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("vp-recording-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    /// `schedule.toml` here: one change, the tray mass to 70 kg at 0.05 s.
    fn load_change_at_50_ms(&self) -> std::io::Result<PathBuf> {
        let schedule = self.path("schedule.toml");
        std::fs::write(
            &schedule,
            "[[change]]\nat_s = 0.05\nset = [\"plant.m_a=70\"]\n",
        )?;
        Ok(schedule)
    }

    fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// `simulate --force-from REC --csv OUT`, its output.
fn replay(recording: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "simulate",
        "--force-from",
        recording.to_str().unwrap(),
        "--csv",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    run(&args)
}

/// Spawns `builder`'s server, recording: the server, its pid, the resources of its
/// prefix (captured now) and the path of its recording.
fn spawn_recording(
    builder: TestServerBuilder,
) -> Result<(TestServer, u32, Resources, PathBuf), TestServerError> {
    let server = builder.record().spawn()?;
    let resources = Resources::capture(server.prefix());
    let record_path = server.record_path().expect("recording").to_owned();
    let pid = server.pid();
    Ok((server, pid, resources, record_path))
}

/// The replay of `record_path` (the recording of the server that ended in `exit`)
/// succeeds and equals it bit for bit; `context` leads a failure's message.
fn assert_replays_bit_for_bit(record_path: &Path, exit: &ServerExit, context: &str) {
    let out = exit.work_dir().join("replay.csv");
    let replayed = replay(record_path, &out, &[]);
    assert!(
        replayed.status.success(),
        "{context}{}",
        text(&replayed.stderr)
    );
    assert_bit_identical(record_path, &out);
}

#[test]
fn kill_9_during_record_leaves_a_file_that_replays_up_to_its_last_complete_row() -> TestResult {
    let _serial = serial();
    // Three kills at different moments (fixed, so a failure reproduces).
    for (round, kill_after) in [2_345u64, 4_101, 6_007].into_iter().enumerate() {
        let (mut server, pid, mut resources, record_path) = spawn_recording(
            server()
                .set("server.mode", "realtime")
                .set("excitation.source", "external"),
        )?;
        let last_seen = {
            let mut client = server.client()?;
            let sent = forces(64, 300.0);
            client.wait_state(PATIENCE)?;
            resources.add_now();
            // The controller answers every state, up to the kill.
            let mut k = 0;
            let last = loop {
                let state = client.next_state(PATIENCE)?;
                client.send_force(sent[k % sent.len()])?;
                k += 1;
                if state.tick >= kill_after {
                    break state.tick;
                }
            };
            server.signal(libc::SIGKILL);
            last
        };
        let exit = server.wait_exit(PATIENCE)?;
        assert!(
            !exit.status.success(),
            "round {round}: SIGKILL was not fatal"
        );
        let recording = std::fs::read_to_string(&record_path)?;
        assert!(
            recording.ends_with('\n'),
            "round {round}: the file ends in a cut line"
        );
        let rows = Csv::read(&record_path);
        let last_row = rows.u64(rows.rows.len() - 1, "tick");
        let lost = last_seen.saturating_sub(last_row);
        eprintln!(
            "round {round}: killed after tick {last_seen} seen by the controller; file ends at tick {last_row}: {lost} rows lost"
        );
        // How many rows a kill loses depends on when the recorder last ran (every
        // 50 ms, if the machine lets it): printed, not asserted. That rows reach the
        // file as the server runs is the lockstep test below.
        assert_replays_bit_for_bit(&record_path, &exit, &format!("round {round}: "));
        assert_no_residue(&resources, &[pid]);
    }
    Ok(())
}

/// `simulate EXTRA --duration 0.01 --csv run.csv` in `dir`, which must succeed: the
/// CSV's path and that of a replay beside it.
fn simulate_briefly(dir: &Scratch, extra: &[&str]) -> (PathBuf, PathBuf) {
    let (csv, out) = (dir.path("run.csv"), dir.path("replay.csv"));
    let mut args = vec!["simulate"];
    args.extend_from_slice(extra);
    args.extend(["--duration", "0.01", "--csv", csv.to_str().unwrap()]);
    let made = run(&args);
    assert!(made.status.success(), "{}", text(&made.stderr));
    (csv, out)
}

/// Rows reach the file while the server runs, not when a buffer fills or the server
/// stops: a lockstep server stepped to its last tick and left waiting has every row in
/// its file (the recorder writes every 50 ms; a return of the old 1 MiB buffer, ~7000
/// rows, would hold these 3000 back), so a `kill -9` then loses none. The wait for the
/// file is a hang guard (`PATIENCE`), not a time asserted.
#[test]
fn a_waiting_lockstep_server_has_written_every_row_when_killed() -> TestResult {
    const TICKS: u64 = 3000;
    let _serial = serial();
    let (mut server, pid, mut resources, record_path) =
        spawn_recording(server().set("excitation.source", "external"))?;
    {
        let mut client = server.client()?;
        resources.add_now();
        let sent = forces(64, 300.0);
        for k in 0..TICKS {
            client.send_force_for_tick(k, sent[k as usize % sent.len()])?;
            assert_eq!(client.next_state(PATIENCE)?.tick, k);
        }
        let deadline = std::time::Instant::now() + PATIENCE;
        loop {
            let text = std::fs::read_to_string(&record_path)?;
            if text.ends_with('\n') && text.lines().count() as u64 == 1 + TICKS {
                break;
            }
            assert!(
                std::time::Instant::now() < deadline,
                "{} lines in the file of a server waiting after {TICKS} ticks",
                text.lines().count()
            );
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        server.signal(libc::SIGKILL);
    }
    let exit = server.wait_exit(PATIENCE)?;
    assert!(!exit.status.success(), "SIGKILL was not fatal");
    let rows = Csv::read(&record_path);
    assert_eq!(
        rows.rows.len() as u64,
        TICKS,
        "a kill lost rows already written"
    );
    assert_replays_bit_for_bit(&record_path, &exit, "");
    assert_no_residue(&resources, &[pid]);
    Ok(())
}

#[test]
fn replay_of_a_cut_last_line_stops_before_it_and_says_so() {
    let dir = Scratch::new("cut");
    let (csv, out) = simulate_briefly(&dir, &["--set", "excitation.source=external"]);
    let whole = std::fs::read_to_string(&csv).unwrap();
    let rows = whole.lines().count() - 1;
    // A killed writer's last line: "-43" of a longer number, no newline.
    std::fs::write(&csv, format!("{whole}{rows},0.0101,0.000001,-43")).unwrap();
    let replayed = replay(
        &csv,
        &out,
        &["--assume-defaults", "--set", "excitation.source=external"],
    );
    let err = text(&replayed.stderr);
    assert!(replayed.status.success(), "{err}");
    assert!(
        err.contains(&format!("line {} is cut off", rows + 2)),
        "{err}"
    );
    assert_eq!(
        Csv::read(&out).rows.len(),
        rows,
        "the cut row is not replayed"
    );
}

#[test]
fn replay_of_a_damaged_row_is_refused_with_its_line_number() {
    let dir = Scratch::new("damaged");
    let (csv, out) = simulate_briefly(&dir, &[]);
    let whole = std::fs::read_to_string(&csv).unwrap();
    let damaged: Vec<String> = whole
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i == 3 {
                l.replace(',', ";")
            } else {
                l.to_owned()
            }
        })
        .collect();
    std::fs::write(&csv, damaged.join("\n") + "\n").unwrap();
    let replayed = replay(&csv, &out, &["--assume-defaults"]);
    let err = text(&replayed.stderr);
    assert!(!replayed.status.success());
    assert!(err.contains("line 4"), "{err}");
}

#[test]
fn replay_without_its_meta_toml_is_refused_unless_assume_defaults() {
    let dir = Scratch::new("nometa");
    let (csv, out) = simulate_briefly(&dir, &[]);
    let refused = replay(&csv, &out, &[]);
    let err = text(&refused.stderr);
    assert_eq!(refused.status.code(), Some(2), "{err}");
    assert!(
        err.contains("meta.toml is missing") && err.contains("--assume-defaults"),
        "{err}"
    );
    let assumed = replay(&csv, &out, &["--assume-defaults"]);
    assert!(assumed.status.success(), "{}", text(&assumed.stderr));
}

#[test]
fn a_replay_on_the_wrong_plant_is_refused_at_the_tick_it_diverges() {
    // A recording of a damped plant whose .meta.toml was lost: the defaults are undamped.
    let dir = Scratch::new("wrongplant");
    let (csv, out) = (dir.path("run.csv"), dir.path("replay.csv"));
    let made = run(&[
        "simulate",
        "--set",
        "plant.mu1=290",
        "--duration",
        "0.01",
        "--csv",
        csv.to_str().unwrap(),
    ]);
    assert!(made.status.success());
    let replayed = replay(&csv, &out, &["--assume-defaults"]);
    let err = text(&replayed.stderr);
    assert!(!replayed.status.success(), "a silent divergence: {err}");
    assert!(err.contains("diverges from the recording at tick"), "{err}");
}

#[test]
fn a_run_with_a_schedule_and_two_ctl_sets_replays_bit_identically() -> TestResult {
    let _serial = serial();
    let dir = Scratch::new("changes");
    let schedule = dir.load_change_at_50_ms()?;
    let n = 2_000;
    let sent = forces(n, 400.0);
    let server = server()
        .set("excitation.source", "external")
        .arg("--schedule")
        .arg(schedule.as_os_str())
        .record()
        .spawn()?;
    let (prefix, pid) = (server.prefix().to_owned(), server.pid());
    let mut resources = Resources::capture(&prefix);
    {
        let mut client = server.client()?;
        for (k, &f) in sent.iter().enumerate() {
            for (at, set) in [(300, "plant.mu1=150"), (1_200, "plant.c2=1500")] {
                if k == at {
                    let out = run(&["ctl", "--prefix", &prefix, "set", set]);
                    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
                    assert!(
                        text(&out.stdout).contains(".meta.toml"),
                        "{}",
                        text(&out.stdout)
                    );
                }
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
    support::assert_exit_logs(&exit, "replay: vibroplant simulate");
    let record = exit.record_path.clone().expect("recorded");
    let meta = std::fs::read_to_string(format!("{}.meta.toml", record.display()))?;
    assert_eq!(meta.matches("[[replay.change]]").count(), 3, "{meta}");
    let out = exit.work_dir().join("replay.csv");
    let replayed = replay(&record, &out, &[]);
    assert!(replayed.status.success(), "{}", text(&replayed.stderr));
    assert_bit_identical(&record, &out);
    // The same forces without the changes: a different run, refused as such.
    let bare = exit.work_dir().join("bare.csv");
    std::fs::copy(&record, &bare)?;
    let config_only: String = meta
        .split("[[replay.change]]")
        .next()
        .unwrap_or("")
        .to_owned();
    std::fs::write(format!("{}.meta.toml", bare.display()), config_only)?;
    let refused = replay(&bare, &exit.work_dir().join("bare-replay.csv"), &[]);
    let err = text(&refused.stderr);
    assert!(
        !refused.status.success(),
        "replayed without its changes: {err}"
    );
    // Row 300 is the state at t_300 (before the change) with the same force: the first
    // row the change moves is 301.
    assert!(
        err.contains("diverges from the recording at tick 301"),
        "{err}"
    );
    assert_no_residue(&resources, &[pid]);
    Ok(())
}

/// `serve --duration 5 ARGS` on a fresh prefix of `tag`, which must be refused at
/// start (exit 2); its stderr.
fn refused_at_start(tag: &str, args: &[&str]) -> String {
    let prefix = unique_prefix(tag);
    let mut all = vec!["serve", "--prefix", &prefix, "--duration", "5"];
    all.extend_from_slice(args);
    let out = run(&all);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    err
}

#[test]
fn stats_json_to_a_missing_directory_is_refused_at_start() {
    let err = refused_at_start(
        "statsdir",
        &["--stats-json", "/nonexistent-vibroplant-dir/stats.json"],
    );
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(
        err.contains("--stats-json /nonexistent-vibroplant-dir/stats.json"),
        "{err}"
    );
}

/// The file-size limit of the full-disk tests, bytes.
const LIMIT: u64 = 6_000_000;

/// `vibroplant serve ... --record DIR/run.csv` with the file size limited to
/// `limit_bytes` (RLIMIT_FSIZE, as a full disk: writes past it fail).
fn serve_with_file_size_limit(dir: &Path, limit_bytes: u64, extra: &[&str]) -> Output {
    use std::os::unix::process::CommandExt;
    let record = dir.join("run.csv");
    let mut cmd = Command::new(bin());
    cmd.args(["serve", "--prefix", &unique_prefix("fsize")])
        .arg("--record")
        .arg(&record)
        .args(extra)
        .stdin(Stdio::null());
    // SAFETY: setrlimit is async-signal-safe and touches no memory of the parent.
    unsafe {
        cmd.pre_exec(move || {
            let limit = libc::rlimit {
                rlim_cur: limit_bytes,
                rlim_max: limit_bytes,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &limit) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    cmd.output().expect("run vibroplant serve")
}

#[test]
fn a_full_disk_is_reported_while_the_server_keeps_serving() {
    let _serial = serial();
    let dir = Scratch::new("fsize");
    // The limit covers iceoryx2's shared memory too (its largest segment, the state
    // service's, is ~4.4 MB with the 216-byte PlantState); 100 000 fast ticks write
    // ~16 MB of rows.
    let out = serve_with_file_size_limit(
        &dir.0,
        LIMIT,
        &["--duration", "10", "--set", "server.mode=fast"],
    );
    let err = text(&out.stderr);
    // Served to the end, then exit 1: the recording is incomplete.
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("write failed after"), "{err}");
    assert!(err.contains("the server keeps running"), "{err}");
    assert!(
        err.contains("--duration 10 s reached"),
        "served to the end: {err}"
    );
    let recording = std::fs::read_to_string(dir.path("run.csv")).unwrap();
    assert!(recording.ends_with('\n'), "cut back to a complete row");
    assert!(recording.len() as u64 <= LIMIT);
    // What it kept replays.
    let replayed = replay(&dir.path("run.csv"), &dir.path("replay.csv"), &[]);
    assert!(replayed.status.success(), "{}", text(&replayed.stderr));
}

#[test]
fn with_record_required_a_full_disk_stops_the_server() {
    let _serial = serial();
    let dir = Scratch::new("fsize-required");
    // Real time: ~1.7 MB of rows a second reach the limit after ~3.5 s of 10.
    let out = serve_with_file_size_limit(&dir.0, LIMIT, &["--duration", "10", "--record-required"]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("stopping (--record-required)"), "{err}");
    assert!(!err.contains("--duration 10 s reached"), "{err}");
}

#[test]
fn sigint_twice_at_once_like_timeout_is_one_clean_stop() {
    let _serial = serial();
    let dir = Scratch::new("timeout");
    let stats = dir.path("stats.json");
    let record = dir.path("run.csv");
    // GNU timeout signals the child and its process group: two SIGINTs at once.
    let out = Command::new("timeout")
        .args(["-s", "INT", "1.5"])
        .arg(bin())
        .args([
            "serve",
            "--prefix",
            &unique_prefix("timeout"),
            "--stats-json",
        ])
        .arg(&stats)
        .arg("--record")
        .arg(&record)
        .stdin(Stdio::null())
        .output()
        .expect("run timeout");
    let err = text(&out.stderr);
    // 124: timeout sent its signal; the server itself exited 0 (else 128 + 2).
    assert_eq!(out.status.code(), Some(124), "{err}");
    assert!(err.contains("stopped by SIGINT"), "{err}");
    assert!(err.contains("timing statistics"), "no summary: {err}");
    let json = std::fs::read_to_string(&stats).expect("stats written");
    assert!(json.contains("\"ticks\""), "{json}");
    assert!(std::fs::read_to_string(&record).unwrap().ends_with('\n'));
    let replayed = replay(&record, &dir.path("replay.csv"), &[]);
    assert!(replayed.status.success(), "{}", text(&replayed.stderr));
}

#[test]
fn events_jsonl_has_one_line_per_control_action_and_schedule_change_with_tick_and_time()
-> TestResult {
    let _serial = serial();
    let dir = Scratch::new("events");
    let schedule = dir.load_change_at_50_ms()?;
    let events = dir.path("events.jsonl");
    let server = server()
        .set("excitation.source", "external")
        .arg("--schedule")
        .arg(schedule.as_os_str())
        .arg("--events")
        .arg(events.as_os_str())
        .spawn()?;
    let (prefix, pid) = (server.prefix().to_owned(), server.pid());
    let mut resources = Resources::capture(&prefix);
    {
        let mut client = server.client()?;
        for k in 0..1_000u64 {
            let ctl: &[&[&str]] = match k {
                300 => &[&["set", "plant.mu1=150"]],
                600 => &[&["pause"], &["resume"]],
                _ => &[],
            };
            for args in ctl {
                let out = run(&[&["ctl", "--prefix", prefix.as_str()][..], args].concat());
                assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
            }
            client.send_force_for_tick(k, 100.0)?;
            // While paused the frozen state is published with PAUSED: skip those.
            let state = support::state_where(&mut client, |s| {
                s.flags & vibroplant_client::flags::PAUSED == 0
            })?;
            if k == 0 {
                resources.add_now();
            }
            assert_eq!(state.tick, k);
        }
    }
    let exit = server.terminate()?;
    assert!(exit.status.success(), "{}", exit.stderr);
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&events)?
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l}: {e}")))
        .collect();
    for line in &lines {
        for key in ["tick", "t_s", "kind", "message"] {
            assert!(line.get(key).is_some(), "no {key}: {line}");
        }
        let tick = line["tick"].as_u64().expect("tick");
        let t_s = line["t_s"].as_f64().expect("t_s");
        assert!((t_s - tick as f64 * 1e-4).abs() < 1e-12, "{line}");
    }
    let find = |kind: &str, field: &str, value: &str| {
        let found: Vec<_> = lines
            .iter()
            .filter(|l| l["kind"] == kind && l[field] == value)
            .collect();
        assert_eq!(found.len(), 1, "{kind} {field}={value} in {lines:#?}");
        found[0].clone()
    };
    let scheduled = find("schedule_change", "change", "t = 0.05 s: plant.m_a=70");
    assert_eq!(scheduled["tick"], 500);
    let set = find("control", "set", "plant.mu1=150");
    assert_eq!(set["tick"], 300);
    assert_eq!(set["action"], "set");
    assert_eq!(find("control", "action", "pause")["tick"], 600);
    assert_eq!(find("control", "action", "resume")["tick"], 600);
    // The same events in the server's log, with their ticks.
    for line in [
        "control: set plant.mu1=150 before tick 300",
        "control: paused before tick 600",
        "control: resumed before tick 600",
        "schedule: change 1 applied before tick 500",
    ] {
        assert!(exit.stderr.contains(line), "{line}:\n{}", exit.stderr);
    }
    assert_no_residue(&resources, &[pid]);
    Ok(())
}

#[test]
fn events_to_a_missing_directory_is_refused_at_start() {
    let err = refused_at_start(
        "events-missing",
        &["--events", "/nonexistent-vibroplant-dir/events.jsonl"],
    );
    assert!(
        err.contains("--events") && err.contains("/nonexistent-vibroplant-dir"),
        "{err}"
    );
}
