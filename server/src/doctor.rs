//! `vibroplant doctor`: checks the machine a rig runs on, then measures a short bare
//! timer loop (the floor of the server's lateness, [`crate::rt::run_bare_timer`]).
//!
//! Every check reads files of `/proc` and `/sys` or asks the OS; nothing is changed.
//! `--json` writes [`DoctorReport`]; its keys are stable (documented in README,
//! pinned by a test): `cpu`, `checks` (one object per [`CHECK_KEYS`] entry with
//! `status`, `value`, `fix`) and `measurement`.

use std::path::Path;

use serde::Serialize;

use crate::histogram::LatencySummary;
use crate::rt::{self, Knobs, Timing};

/// The keys of `checks`, in table order.
pub const CHECK_KEYS: [&str; 15] = [
    "preemption",
    "isolcpus",
    "nohz_full",
    "rcu_nocbs",
    "clocksource",
    "governor",
    "smt_siblings",
    "rt_throttling",
    "irq_affinity",
    "cpu_dma_latency",
    "rlimit_rtprio",
    "rlimit_memlock",
    "dev_shm",
    "iceoryx2_domain",
    "timer_loop",
];

/// How one check came out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// As a rig wants it.
    Ok,
    /// Costs latency or overruns; the fix says what to do.
    Warn,
    /// Not applicable or not readable here.
    Info,
}

/// One line of the table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Check {
    pub status: Status,
    /// What was found.
    pub value: String,
    /// What to do (empty when `ok`).
    pub fix: String,
}

fn check(status: Status, value: impl Into<String>, fix: impl Into<String>) -> Check {
    Check {
        status,
        value: value.into(),
        fix: fix.into(),
    }
}

/// [`Status::Ok`] when `ok`, else a warning with `fix`.
fn ok_or_warn(ok: bool, value: String, fix: &str) -> Check {
    if ok {
        check(Status::Ok, value, "")
    } else {
        check(Status::Warn, value, fix)
    }
}

/// The bare timer run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Measurement {
    pub seconds: f64,
    pub rate_hz: f64,
    pub timing: String,
    /// Ticks measured (after the grace period).
    pub ticks: u64,
    pub lateness_ns: LatencySummary,
    pub overruns: u64,
    pub overruns_per_100k: f64,
}

/// The `--json` document.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DoctorReport {
    /// The CPU checked as the loop's (the one `server.realtime = "auto"` would take).
    pub cpu: usize,
    /// One entry per [`CHECK_KEYS`] key (a `BTreeMap`, so the order is by name).
    pub checks: std::collections::BTreeMap<&'static str, Check>,
    pub measurement: Measurement,
}

/// What to check and how long to measure.
#[derive(Debug, Clone, PartialEq)]
pub struct DoctorOptions {
    /// The loop's CPU; default: the last allowed one.
    pub cpu: Option<usize>,
    /// Length of the timer-loop measurement, s (default 10).
    pub seconds: f64,
    pub rate_hz: f64,
}

impl Default for DoctorOptions {
    fn default() -> Self {
        Self {
            cpu: None,
            seconds: 10.0,
            rate_hz: 10_000.0,
        }
    }
}

fn read(path: impl AsRef<Path>) -> Option<String> {
    std::fs::read_to_string(path)
        .ok()
        .map(|s| s.trim().to_owned())
}

/// Runs every check and the measurement.
pub fn run_doctor(opts: &DoctorOptions) -> DoctorReport {
    let cpu = opts
        .cpu
        .or_else(|| rt::allowed_cpus().last().copied())
        .unwrap_or(0);
    let cmdline = read("/proc/cmdline").unwrap_or_default();
    let mut checks = std::collections::BTreeMap::new();
    checks.insert("preemption", preemption());
    for (key, what) in [
        ("isolcpus", "isolate the loop CPU from the scheduler"),
        ("nohz_full", "stop the scheduler tick on the loop CPU"),
        ("rcu_nocbs", "move RCU callbacks off the loop CPU"),
    ] {
        checks.insert(key, cmdline_cpus(&cmdline, key, cpu, what));
    }
    checks.insert("clocksource", clocksource());
    checks.insert("governor", governor(cpu));
    checks.insert("smt_siblings", smt_siblings(cpu));
    checks.insert("rt_throttling", rt_throttling());
    checks.insert("irq_affinity", irq_affinity(cpu));
    checks.insert("cpu_dma_latency", dma_latency());
    let privileges = rt::Privileges::current();
    checks.insert("rlimit_rtprio", rtprio(&privileges));
    checks.insert("rlimit_memlock", memlock(&privileges));
    checks.insert("dev_shm", dev_shm());
    checks.insert("iceoryx2_domain", iceoryx2_domain());
    let measurement = measure(opts);
    checks.insert("timer_loop", timer_loop(&measurement));
    DoctorReport {
        cpu,
        checks,
        measurement,
    }
}

fn preemption() -> Check {
    let realtime = read("/sys/kernel/realtime").as_deref() == Some("1");
    let version = read("/proc/version").unwrap_or_default();
    let dynamic = read("/sys/kernel/debug/sched/preempt");
    let model = if realtime || version.contains("PREEMPT_RT") {
        "PREEMPT_RT"
    } else if version.contains("PREEMPT_DYNAMIC") {
        "PREEMPT_DYNAMIC"
    } else if version.contains("PREEMPT") {
        "PREEMPT"
    } else {
        "none (server/voluntary)"
    };
    let value = match dynamic {
        Some(d) => format!("{model} (mode {d})"),
        None => model.to_owned(),
    };
    ok_or_warn(
        model == "PREEMPT_RT",
        value,
        "boot a PREEMPT_RT kernel (Debian: apt install linux-image-rt-amd64); or at least preempt=full",
    )
}

/// Whether `cpu` is in a kernel CPU list like `1-3,5`.
fn in_cpu_list(list: &str, cpu: usize) -> bool {
    list.split(',').any(|part| {
        let part = part.trim();
        match part.split_once('-') {
            Some((a, b)) => match (a.parse::<usize>(), b.parse::<usize>()) {
                (Ok(a), Ok(b)) => (a..=b).contains(&cpu),
                _ => false,
            },
            None => part.parse() == Ok(cpu),
        }
    })
}

fn cmdline_cpus(cmdline: &str, key: &str, cpu: usize, what: &str) -> Check {
    let value = cmdline
        .split_whitespace()
        .find_map(|arg| arg.strip_prefix(&format!("{key}=")));
    match value {
        // isolcpus may carry flags first: isolcpus=nohz,domain,2-3
        Some(v) if in_cpu_list(v.rsplit(',').next().unwrap_or(v), cpu) || in_cpu_list(v, cpu) => {
            check(Status::Ok, format!("{key}={v} (includes cpu {cpu})"), "")
        }
        Some(v) => check(
            Status::Warn,
            format!("{key}={v} (not cpu {cpu})"),
            format!("add cpu {cpu} to {key}= on the kernel command line ({what})"),
        ),
        None => check(
            Status::Warn,
            "not set",
            format!("boot with {key}={cpu} ({what}), then server.cpu = {cpu}"),
        ),
    }
}

fn clocksource() -> Check {
    let base = "/sys/devices/system/clocksource/clocksource0";
    let current = read(format!("{base}/current_clocksource")).unwrap_or_default();
    let available = read(format!("{base}/available_clocksource")).unwrap_or_default();
    match current.as_str() {
        "tsc" => check(Status::Ok, "tsc", ""),
        "" => check(Status::Info, "unreadable", ""),
        other => check(
            Status::Warn,
            format!("{other} (available: {available})"),
            "a non-TSC clocksource costs µs per clock read: boot with clocksource=tsc tsc=reliable if the TSC is stable",
        ),
    }
}

fn governor(cpu: usize) -> Check {
    match read(format!(
        "/sys/devices/system/cpu/cpu{cpu}/cpufreq/scaling_governor"
    )) {
        Some(g) if g == "performance" => check(Status::Ok, g, ""),
        Some(g) => check(
            Status::Warn,
            g,
            format!("echo performance > /sys/devices/system/cpu/cpu{cpu}/cpufreq/scaling_governor"),
        ),
        None => check(
            Status::Info,
            "no cpufreq (a VM, or the frequency is fixed)",
            "",
        ),
    }
}

fn smt_siblings(cpu: usize) -> Check {
    match read(format!(
        "/sys/devices/system/cpu/cpu{cpu}/topology/thread_siblings_list"
    )) {
        Some(list) if list == cpu.to_string() => check(Status::Ok, format!("none ({list})"), ""),
        Some(list) => check(
            Status::Warn,
            format!("cpu {cpu} shares a core with {list}"),
            "keep the siblings idle (isolcpus= them too) or disable SMT: echo off > /sys/devices/system/cpu/smt/control",
        ),
        None => check(Status::Info, "unreadable", ""),
    }
}

fn rt_throttling() -> Check {
    match rt::rt_throttling_warning() {
        None => check(Status::Ok, "off (sched_rt_runtime_us = -1)", ""),
        Some(_) => {
            let runtime = read("/proc/sys/kernel/sched_rt_runtime_us").unwrap_or_default();
            let period = read("/proc/sys/kernel/sched_rt_period_us").unwrap_or_default();
            check(
                Status::Info,
                format!("on: {runtime} of {period} µs"),
                "harmless with hybrid or sleep timing; with spin timing under SCHED_FIFO: echo -1 > /proc/sys/kernel/sched_rt_runtime_us",
            )
        }
    }
}

fn irq_affinity(cpu: usize) -> Check {
    let Ok(dir) = std::fs::read_dir("/proc/irq") else {
        return check(Status::Info, "/proc/irq unreadable", "");
    };
    let mut on_cpu = Vec::new();
    let mut total = 0;
    for entry in dir.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.parse::<u32>().is_err() {
            continue;
        }
        total += 1;
        if let Some(list) = read(entry.path().join("effective_affinity_list"))
            .or_else(|| read(entry.path().join("smp_affinity_list")))
            && in_cpu_list(&list, cpu)
        {
            on_cpu.push(name);
        }
    }
    on_cpu.sort_by_key(|n| n.parse::<u32>().unwrap_or(0));
    if on_cpu.is_empty() {
        check(Status::Ok, format!("0 of {total} IRQs on cpu {cpu}"), "")
    } else {
        check(
            Status::Warn,
            format!(
                "{} of {total} IRQs on cpu {cpu} ({})",
                on_cpu.len(),
                on_cpu.join(" ")
            ),
            format!(
                "move them: for i in {}; do echo <other cpus> > /proc/irq/$i/smp_affinity_list; done (or irqaffinity= on the command line)",
                on_cpu.join(" ")
            ),
        )
    }
}

fn dma_latency() -> Check {
    let path = rt::CpuDmaLatency::PATH;
    let privileges = rt::Privileges::current();
    if !Path::new(path).exists() {
        check(
            Status::Info,
            "missing",
            "a kernel with PM QoS (CONFIG_PM) has it",
        )
    } else if privileges.dma_latency_writable {
        check(
            Status::Ok,
            "writable (server.cpu_dma_latency = true holds 0 µs)",
            "",
        )
    } else {
        check(
            Status::Warn,
            "not writable",
            "run as root, or a udev rule giving the rig's group write access",
        )
    }
}

fn limit_text(limit: Option<u64>) -> String {
    limit.map_or("unlimited".to_owned(), |v| v.to_string())
}

fn rtprio(p: &rt::Privileges) -> Check {
    let value = format!(
        "{}{}",
        limit_text(p.rlimit_rtprio),
        if p.cap_sys_nice { ", CAP_SYS_NICE" } else { "" }
    );
    ok_or_warn(
        p.cap_sys_nice || p.rlimit_rtprio != Some(0),
        value,
        "SCHED_FIFO needs it: `@realtime - rtprio 95` in /etc/security/limits.conf (or setcap cap_sys_nice+ep vibroplant)",
    )
}

fn memlock(p: &rt::Privileges) -> Check {
    let value = format!(
        "{}{}",
        p.rlimit_memlock
            .map_or("unlimited".to_owned(), |v| format!("{} KiB", v / 1024)),
        if p.cap_ipc_lock { ", CAP_IPC_LOCK" } else { "" }
    );
    ok_or_warn(
        p.cap_ipc_lock || p.rlimit_memlock.is_none(),
        value,
        "mlockall needs it: `@realtime - memlock unlimited` in /etc/security/limits.conf",
    )
}

fn statvfs(path: &str) -> Option<(u64, u64)> {
    let c = std::ffi::CString::new(path).ok()?;
    // SAFETY: all-zero is a valid statvfs to write into.
    let mut s: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a valid path, `s` valid for writing.
    if unsafe { libc::statvfs(c.as_ptr(), &mut s) } != 0 {
        return None;
    }
    let frsize = s.f_frsize;
    Some((s.f_blocks * frsize, s.f_bavail * frsize))
}

fn dev_shm() -> Check {
    match statvfs("/dev/shm") {
        Some((size, free)) if free >= 64 << 20 => check(
            Status::Ok,
            format!("{} MiB, {} MiB free", size >> 20, free >> 20),
            "",
        ),
        Some((size, free)) => check(
            Status::Warn,
            format!("{} MiB, {} MiB free", size >> 20, free >> 20),
            "iceoryx2 keeps its segments here: mount -o remount,size=512M /dev/shm (docker: --shm-size=512m)",
        ),
        None => check(Status::Warn, "missing", "mount a tmpfs on /dev/shm"),
    }
}

fn iceoryx2_domain() -> Check {
    use std::os::unix::fs::MetadataExt;
    let root = "/tmp/iceoryx2";
    // SAFETY: geteuid has no preconditions.
    let euid = unsafe { libc::geteuid() };
    match std::fs::metadata(root) {
        Err(_) => check(
            Status::Ok,
            format!("{root} not created yet (the first server creates it)"),
            "",
        ),
        Ok(m) if m.uid() == euid || euid == 0 => check(
            Status::Ok,
            format!("{root} owned by uid {} (you are uid {euid})", m.uid()),
            "",
        ),
        Ok(m) => check(
            Status::Warn,
            format!("{root} owned by uid {} (you are uid {euid})", m.uid()),
            "run the server, controllers and monitors as one user (or one group with g+rw on the domain)",
        ),
    }
}

fn measure(opts: &DoctorOptions) -> Measurement {
    let period_ns = (1e9 / opts.rate_hz).round() as u64;
    let grace = 1_000.min((opts.seconds * opts.rate_hz / 10.0) as u64);
    let ticks = ((opts.seconds * opts.rate_hz).round() as u64).max(1) + grace;
    let timing = Timing::default();
    let result = rt::run_bare_timer(period_ns, ticks, grace, timing, &Knobs::default());
    let measured = result.lateness.len();
    Measurement {
        seconds: opts.seconds,
        rate_hz: opts.rate_hz,
        timing: timing.to_string(),
        ticks: measured,
        lateness_ns: LatencySummary::from(&result.lateness),
        overruns: result.overruns,
        overruns_per_100k: if measured == 0 {
            0.0
        } else {
            result.overruns as f64 * 1e5 / measured as f64
        },
    }
}

fn timer_loop(m: &Measurement) -> Check {
    let l = &m.lateness_ns;
    let value = format!(
        "{} ticks at {} Hz: lateness p50 {:.1} p99 {:.1} p99.9 {:.1} max {:.1} µs; {} overruns ({:.1} per 100k)",
        m.ticks,
        m.rate_hz,
        l.p50_ns as f64 / 1e3,
        l.p99_ns as f64 / 1e3,
        l.p999_ns as f64 / 1e3,
        l.max_ns as f64 / 1e3,
        m.overruns,
        m.overruns_per_100k
    );
    ok_or_warn(
        m.overruns == 0,
        value,
        "overruns of a bare timer loop are the machine's: fix the warnings above, try server.realtime = \"auto\"; on a VM the hypervisor's stalls remain",
    )
}

/// The table: `check | status | value`, with the fix under each line that has one.
pub fn format_table(report: &DoctorReport) -> String {
    let mut out = format!("vibroplant doctor: loop cpu {}\n", report.cpu);
    for key in CHECK_KEYS {
        let Some(c) = report.checks.get(key) else {
            continue;
        };
        let status = match c.status {
            Status::Ok => "ok",
            Status::Warn => "WARN",
            Status::Info => "info",
        };
        out += &format!("{key:<16} {status:<5} {}\n", c.value);
        if !c.fix.is_empty() {
            out += &format!("{:<22} fix: {}\n", "", c.fix);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_lists_parse_like_the_kernel_writes_them() {
        assert!(in_cpu_list("1-3,5", 2));
        assert!(in_cpu_list("1-3,5", 5));
        assert!(!in_cpu_list("1-3,5", 4));
        assert!(in_cpu_list("0", 0));
        assert!(!in_cpu_list("", 0));
    }

    #[test]
    fn the_json_has_every_documented_key_and_the_measurement_ran() {
        let report = run_doctor(&DoctorOptions {
            seconds: 0.05,
            ..DoctorOptions::default()
        });
        let json = serde_json::to_value(&report).unwrap();
        let top: Vec<&str> = crate::object_keys(&json);
        assert_eq!(top, ["checks", "cpu", "measurement"]);
        let checks = json["checks"].as_object().unwrap();
        assert_eq!(checks.len(), CHECK_KEYS.len());
        for key in CHECK_KEYS {
            let c = &checks[key];
            for field in ["status", "value", "fix"] {
                assert!(c.get(field).is_some(), "{key}.{field}");
            }
            assert!(
                ["ok", "warn", "info"].contains(&c["status"].as_str().unwrap()),
                "{key}"
            );
        }
        let m = &json["measurement"];
        for field in [
            "seconds",
            "rate_hz",
            "timing",
            "ticks",
            "lateness_ns",
            "overruns",
            "overruns_per_100k",
        ] {
            assert!(m.get(field).is_some(), "measurement.{field}");
        }
        assert_eq!(report.measurement.ticks, 500, "0.05 s at 10 kHz");
        assert_eq!(report.measurement.lateness_ns.count, 500);
        let table = format_table(&report);
        for key in CHECK_KEYS {
            assert!(table.contains(key), "{key} not in the table");
        }
    }
}
