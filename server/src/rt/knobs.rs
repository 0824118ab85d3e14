//! Opt-in OS knobs for the real-time thread.
//!
//! Each knob is one function that tries to apply itself and says what happened in a
//! [`KnobReport`]; none of them fails hard, because a server that runs without a knob is
//! still useful (it is just later). [`Knobs`] bundles them for configuration and applies
//! the requested ones to the calling thread.
//!
//! | knob | scope | needs |
//! |------|-------|-------|
//! | [`set_timer_slack_ns`] | calling thread | nothing |
//! | [`pin_current_thread`] | calling thread | the CPU in the allowed set (cgroup/cpuset) |
//! | [`set_sched_fifo`] | calling thread | `CAP_SYS_NICE` or `RLIMIT_RTPRIO` |
//! | [`lock_memory`] | whole process, also future mappings | `CAP_IPC_LOCK` or `RLIMIT_MEMLOCK` |
//! | [`CpuDmaLatency::hold_zero`] | whole machine, while held | write access to `/dev/cpu_dma_latency` |

use std::fs::File;
use std::io::{self, Read, Write};

use serde::{Deserialize, Serialize};

/// What one knob did.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct KnobReport {
    /// The knob's name, as in [`Knobs`]' fields: `timer_slack_ns`, `cpu`, `fifo_priority`,
    /// `mlockall`, `cpu_dma_latency`.
    pub knob: &'static str,
    /// Whether the setting is now in effect.
    pub applied: bool,
    /// What was set, or why not (with the OS error text); never empty.
    pub detail: String,
}

impl KnobReport {
    fn applied(knob: &'static str, detail: String) -> Self {
        KnobReport {
            knob,
            applied: true,
            detail,
        }
    }

    fn refused(knob: &'static str, detail: String) -> Self {
        KnobReport {
            knob,
            applied: false,
            detail,
        }
    }
}

/// The largest timer slack [`set_timer_slack_ns`] sets, ns (10 ms, a whole tick at
/// 100 Hz). Far inside what `PR_GET_TIMERSLACK` can report back (its result is a C `int`),
/// so the read-back confirms every value set; a larger slack would only defer each wake-up
/// further (at 2^63 ns, forever).
pub const MAX_TIMER_SLACK_NS: u64 = 10_000_000;

/// Sets the calling thread's timer slack (`prctl(PR_SET_TIMERSLACK)`), in ns, and reads it
/// back: the report says applied only when the kernel's value is the one asked for.
///
/// The kernel may defer a normal thread's timer expiry by up to its slack (default
/// 50 µs) to batch wake-ups; that slack lands directly on every sleep's lateness. `1` is the
/// minimum; `0` resets the thread to the default slack. Threads under `SCHED_FIFO` ignore
/// the slack. Unprivileged. A slack above [`MAX_TIMER_SLACK_NS`] is refused, not set.
pub fn set_timer_slack_ns(slack_ns: u64) -> KnobReport {
    const KNOB: &str = "timer_slack_ns";
    if slack_ns > MAX_TIMER_SLACK_NS {
        return KnobReport::refused(
            KNOB,
            format!("{slack_ns} ns is above the largest slack, {MAX_TIMER_SLACK_NS} ns"),
        );
    }
    // SAFETY: PR_GET_TIMERSLACK takes no pointer arguments.
    let before = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
    // SAFETY: PR_SET_TIMERSLACK takes the slack by value; the other arguments are unused.
    let rc = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, slack_ns as libc::c_ulong, 0, 0, 0) };
    if rc != 0 {
        return KnobReport::refused(
            KNOB,
            format!(
                "prctl(PR_SET_TIMERSLACK, {slack_ns}) failed: {}",
                io::Error::last_os_error()
            ),
        );
    }
    // SAFETY: as above.
    let after = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
    let detail = format!("timer slack {after} ns (was {before} ns)");
    // 0 asks for the thread's default slack, whatever it is.
    if slack_ns != 0 && u64::try_from(after) != Ok(slack_ns) {
        return KnobReport::refused(KNOB, format!("asked for {slack_ns} ns, got {detail}"));
    }
    KnobReport::applied(KNOB, detail)
}

/// Pins the calling thread to one CPU (`sched_setaffinity`).
pub fn pin_current_thread(cpu: usize) -> KnobReport {
    const KNOB: &str = "cpu";
    let set_size = 8 * std::mem::size_of::<libc::cpu_set_t>();
    if cpu >= set_size {
        return KnobReport::refused(
            KNOB,
            format!("cpu {cpu} is beyond the cpu_set_t size ({set_size} CPUs)"),
        );
    }
    // SAFETY: cpu_set_t is plain bits; all-zero is the empty set.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: `cpu` was checked against the set's capacity above.
    unsafe { libc::CPU_SET(cpu, &mut set) };
    // SAFETY: pid 0 is the calling thread; `set` is valid for its size.
    let rc = unsafe { libc::sched_setaffinity(0, std::mem::size_of_val(&set), &set) };
    if rc != 0 {
        let err = io::Error::last_os_error();
        let hint = if err.raw_os_error() == Some(libc::EINVAL) {
            format!(" (the machine has {} online CPUs)", online_cpus())
        } else {
            String::new()
        };
        return KnobReport::refused(
            KNOB,
            format!("sched_setaffinity(cpu {cpu}) failed: {err}{hint}"),
        );
    }
    KnobReport::applied(KNOB, format!("pinned to cpu {cpu}"))
}

fn online_cpus() -> libc::c_long {
    // SAFETY: sysconf has no memory-safety preconditions.
    unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) }
}

/// Puts the calling thread under `SCHED_FIFO` at `priority` (`pthread_setschedparam`).
///
/// Needs `CAP_SYS_NICE` or an `RLIMIT_RTPRIO` of at least `priority`. A FIFO thread that
/// never sleeps can be stalled by RT throttling; see [`rt_throttling_warning`], whose text is
/// appended to the detail when it applies.
pub fn set_sched_fifo(priority: i32) -> KnobReport {
    const KNOB: &str = "fifo_priority";
    // SAFETY: no memory-safety preconditions.
    let (min, max) = unsafe {
        (
            libc::sched_get_priority_min(libc::SCHED_FIFO),
            libc::sched_get_priority_max(libc::SCHED_FIFO),
        )
    };
    if !(min..=max).contains(&priority) {
        return KnobReport::refused(
            KNOB,
            format!("SCHED_FIFO priority {priority} is outside {min}..={max}"),
        );
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: pthread_self() is the calling thread; `param` is a valid sched_param.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc != 0 {
        // pthread functions return the error number instead of setting errno.
        let err = io::Error::from_raw_os_error(rc);
        let hint = if rc == libc::EPERM {
            " (needs CAP_SYS_NICE or RLIMIT_RTPRIO; inside a cgroup v1 cpu controller also a \
             cpu.rt_runtime_us budget)"
        } else {
            ""
        };
        return KnobReport::refused(
            KNOB,
            format!("pthread_setschedparam(SCHED_FIFO, {priority}) failed: {err}{hint}"),
        );
    }
    let mut detail = format!("SCHED_FIFO priority {priority}");
    if let Some(warning) = rt_throttling_warning() {
        detail.push_str("; warning: ");
        detail.push_str(&warning);
    }
    KnobReport::applied(KNOB, detail)
}

/// Locks all current and future pages of the process in RAM
/// (`mlockall(MCL_CURRENT | MCL_FUTURE)`), so the loop never takes a major page fault.
///
/// Process-wide and permanent for the process (there is no guard): every later allocation
/// is locked too and counts against `RLIMIT_MEMLOCK` unless the process has
/// `CAP_IPC_LOCK`.
pub fn lock_memory() -> KnobReport {
    const KNOB: &str = "mlockall";
    // SAFETY: mlockall has no memory-safety preconditions.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc != 0 {
        let err = io::Error::last_os_error();
        let hint = match err.raw_os_error() {
            Some(libc::EPERM) => " (needs CAP_IPC_LOCK)",
            Some(libc::ENOMEM) => " (RLIMIT_MEMLOCK too small; raise it or grant CAP_IPC_LOCK)",
            _ => "",
        };
        return KnobReport::refused(
            KNOB,
            format!("mlockall(MCL_CURRENT | MCL_FUTURE) failed: {err}{hint}"),
        );
    }
    KnobReport::applied(
        KNOB,
        "all current and future pages locked (mlockall MCL_CURRENT | MCL_FUTURE)".to_owned(),
    )
}

/// A held PM-QoS request for 0 µs CPU wake-up latency: while it lives, idle CPUs stay in
/// shallow C-states, so a sleeping loop wakes up fast. Dropping it closes the file, which
/// releases the request.
///
/// Machine-wide while held (it costs idle power on every CPU). On a VM the guest's request
/// may not reach the host.
#[derive(Debug)]
pub struct CpuDmaLatency {
    _file: File,
}

impl CpuDmaLatency {
    /// The PM-QoS device.
    pub const PATH: &'static str = "/dev/cpu_dma_latency";

    /// Opens [`Self::PATH`] and writes `0i32`; `None` (with the reason in the report) when the
    /// device is missing or not writable.
    pub fn hold_zero() -> (Option<CpuDmaLatency>, KnobReport) {
        const KNOB: &str = "cpu_dma_latency";
        let mut file = match File::options().read(true).write(true).open(Self::PATH) {
            Ok(file) => file,
            Err(err) => {
                let hint = match err.kind() {
                    io::ErrorKind::PermissionDenied => " (needs write access; usually root only)",
                    io::ErrorKind::NotFound => " (kernel without PM QoS support)",
                    _ => "",
                };
                return (
                    None,
                    KnobReport::refused(KNOB, format!("open {} failed: {err}{hint}", Self::PATH)),
                );
            }
        };
        if let Err(err) = file.write_all(&0i32.to_ne_bytes()) {
            return (
                None,
                KnobReport::refused(KNOB, format!("write 0 to {} failed: {err}", Self::PATH)),
            );
        }
        // Reading gives the machine-wide target now in force, which confirms the request.
        let mut current = [0u8; 4];
        let detail = match file.read_exact(&mut current) {
            Ok(()) => format!(
                "holding 0 µs on {} (machine-wide target now {} µs)",
                Self::PATH,
                i32::from_ne_bytes(current)
            ),
            Err(_) => format!("holding 0 µs on {}", Self::PATH),
        };
        (
            Some(CpuDmaLatency { _file: file }),
            KnobReport::applied(KNOB, detail),
        )
    }
}

/// A warning when RT throttling would stall a `SCHED_FIFO` thread that spins 100 % of the
/// time; `None` when throttling is off.
///
/// Reads `/proc/sys/kernel/sched_rt_runtime_us` and `sched_rt_period_us`: unless the
/// runtime is `-1` (or at least the period), RT threads on a CPU get at most `runtime` µs of
/// every `period` µs whenever normal threads want that CPU, so a spinning loop loses the
/// rest in one block (50 ms per second with the defaults 950 000 / 1 000 000).
///
/// Kernels with the fair deadline server (6.12 and later) can still reserve time for normal
/// threads with throttling off (`/sys/kernel/debug/sched/fair_server/cpu*/runtime`); this
/// check does not read debugfs.
pub fn rt_throttling_warning() -> Option<String> {
    const RUNTIME: &str = "/proc/sys/kernel/sched_rt_runtime_us";
    const PERIOD: &str = "/proc/sys/kernel/sched_rt_period_us";
    let read = |path: &str| -> Result<i64, String> {
        let text = std::fs::read_to_string(path).map_err(|err| format!("read {path}: {err}"))?;
        text.trim()
            .parse()
            .map_err(|err| format!("parse {path} ({:?}): {err}", text.trim()))
    };
    match (read(RUNTIME), read(PERIOD)) {
        (Ok(-1), _) => None,
        (Ok(runtime_us), Ok(period_us)) if runtime_us >= period_us => None,
        (Ok(runtime_us), Ok(period_us)) => Some(format!(
            "RT throttling is on (sched_rt_runtime_us = {runtime_us} of sched_rt_period_us = \
             {period_us}): a SCHED_FIFO loop that spins 100 % can be stalled for {} µs every \
             {period_us} µs; `echo -1 > {RUNTIME}` turns throttling off, or use hybrid timing",
            period_us - runtime_us
        )),
        (Err(err), _) | (_, Err(err)) => Some(format!(
            "cannot tell whether RT throttling is on ({err}); assume a SCHED_FIFO loop that \
             spins 100 % can be stalled"
        )),
    }
}

/// The nice value of the server's non-real-time threads (telemetry, recorder).
pub const BACKGROUND_NICE: i32 = 10;

/// Lowers the calling thread to nice [`BACKGROUND_NICE`] (`setpriority` on its tid, which
/// on Linux is per thread), so that on a shared CPU the scheduler prefers the loop over
/// it. Unprivileged (raising one's own nice always is); `false` when it failed.
pub fn background_current_thread() -> bool {
    // SAFETY: gettid has no preconditions.
    let tid = unsafe { libc::gettid() };
    // SAFETY: setpriority takes plain integers.
    unsafe { libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, BACKGROUND_NICE) == 0 }
}

/// The OS knobs for the real-time thread, all opt-in except the timer slack.
///
/// A plain configuration struct; missing keys take the [`Default`] values.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Knobs {
    /// Pin the thread to this CPU.
    pub cpu: Option<usize>,
    /// Run the thread under `SCHED_FIFO` at this priority (1..=99).
    pub fifo_priority: Option<i32>,
    /// Lock all process memory with `mlockall` (process-wide).
    pub mlockall: bool,
    /// Hold a 0 µs request on `/dev/cpu_dma_latency` (machine-wide, until the guard drops).
    pub cpu_dma_latency: bool,
    /// Set the thread's timer slack to this many ns; default `Some(1)`.
    pub timer_slack_ns: Option<u64>,
}

impl Default for Knobs {
    /// Only the timer slack (1 ns), which is unprivileged and costs nothing.
    fn default() -> Self {
        Knobs {
            cpu: None,
            fifo_priority: None,
            mlockall: false,
            cpu_dma_latency: false,
            timer_slack_ns: Some(1),
        }
    }
}

impl Knobs {
    /// No knob at all, not even the timer slack: the OS defaults.
    pub fn none() -> Self {
        Knobs {
            timer_slack_ns: None,
            ..Knobs::default()
        }
    }

    /// Every knob: pinned to `cpu`, `SCHED_FIFO` at `fifo_priority`, memory locked,
    /// `/dev/cpu_dma_latency` held at 0 and the timer slack at 1 ns.
    pub fn all(cpu: usize, fifo_priority: i32) -> Self {
        Knobs {
            cpu: Some(cpu),
            fifo_priority: Some(fifo_priority),
            mlockall: true,
            cpu_dma_latency: true,
            timer_slack_ns: Some(1),
        }
    }

    /// Applies the requested knobs to the calling thread (and, for `mlockall` and
    /// `cpu_dma_latency`, the process and machine), one report per requested knob.
    ///
    /// Order: memory lock, CPU pin, timer slack, DMA latency, and `SCHED_FIFO` last, so the
    /// thread is already on its CPU when it starts to preempt others. Keep the guard alive
    /// as long as the loop runs.
    pub fn apply(&self) -> (KnobGuard, Vec<KnobReport>) {
        let mut reports = Vec::new();
        let mut guard = KnobGuard {
            cpu_dma_latency: None,
        };
        if self.mlockall {
            reports.push(lock_memory());
        }
        if let Some(cpu) = self.cpu {
            reports.push(pin_current_thread(cpu));
        }
        if let Some(slack_ns) = self.timer_slack_ns {
            reports.push(set_timer_slack_ns(slack_ns));
        }
        if self.cpu_dma_latency {
            let (held, report) = CpuDmaLatency::hold_zero();
            guard.cpu_dma_latency = held;
            reports.push(report);
        }
        if let Some(priority) = self.fifo_priority {
            reports.push(set_sched_fifo(priority));
        }
        (guard, reports)
    }
}

/// Keeps the knobs that need an open handle in effect (today the `cpu_dma_latency`
/// request); dropping it releases them. Thread and process settings stay as they are.
#[derive(Debug)]
#[must_use = "dropping the guard releases the cpu_dma_latency request"]
pub struct KnobGuard {
    /// The held 0 µs request, when it was asked for and granted.
    pub cpu_dma_latency: Option<CpuDmaLatency>,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs `f` on a fresh thread so thread-level knobs never leak into other tests.
    fn on_own_thread<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
        std::thread::spawn(f).join().expect("knob thread panicked")
    }

    fn assert_reported(report: &KnobReport, knob: &str) {
        println!("{report:?}");
        assert_eq!(report.knob, knob);
        assert!(!report.detail.is_empty(), "{knob}: empty detail");
    }

    /// `report` refuses `knob`, saying why.
    fn assert_refused(report: KnobReport, knob: &str) {
        assert_reported(&report, knob);
        assert!(!report.applied);
    }

    #[test]
    fn timer_slack_is_set_and_read_back() {
        let (report, slack) = on_own_thread(|| {
            let report = set_timer_slack_ns(1);
            // SAFETY: PR_GET_TIMERSLACK takes no pointer arguments.
            (report, unsafe {
                libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0)
            })
        });
        assert_reported(&report, "timer_slack_ns");
        if report.applied {
            assert_eq!(slack, 1);
        }
    }

    #[test]
    fn timer_slack_reports_applied_exactly_when_the_kernel_holds_it() {
        // 2^32 + 1 once read back as 1 ("NOT applied" though set); 2^63 - 1 as -1 with a
        // loop that never woke up. Both are refused now, without touching the thread.
        for huge in [
            4_294_967_297,
            i64::MAX as u64,
            u64::MAX,
            MAX_TIMER_SLACK_NS + 1,
        ] {
            let (report, slack) = on_own_thread(move || {
                // SAFETY: PR_GET_TIMERSLACK takes no pointer arguments.
                let before = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
                let report = set_timer_slack_ns(huge);
                // SAFETY: as above.
                let after = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
                (report, (before, after))
            });
            assert_reported(&report, "timer_slack_ns");
            assert!(!report.applied, "{huge}: {report:?}");
            assert_eq!(slack.0, slack.1, "{huge}: the slack changed");
        }
        for slack_ns in [1, 50_000, MAX_TIMER_SLACK_NS] {
            let (report, after) = on_own_thread(move || {
                let report = set_timer_slack_ns(slack_ns);
                // SAFETY: PR_GET_TIMERSLACK takes no pointer arguments.
                (report, unsafe {
                    libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0)
                })
            });
            assert_reported(&report, "timer_slack_ns");
            assert_eq!(report.applied, after as u64 == slack_ns, "{report:?}");
        }
    }

    #[test]
    fn pin_reports_applied_or_a_reason() {
        let report = on_own_thread(|| pin_current_thread(0));
        assert_reported(&report, "cpu");
    }

    #[test]
    fn pin_to_a_missing_cpu_is_refused_with_the_reason() {
        assert_refused(on_own_thread(|| pin_current_thread(100_000)), "cpu");
    }

    #[test]
    fn sched_fifo_reports_applied_or_a_reason() {
        let (report, policy) = on_own_thread(|| {
            let report = set_sched_fifo(10);
            // SAFETY: pid 0 is the calling thread.
            (report, unsafe { libc::sched_getscheduler(0) })
        });
        assert_reported(&report, "fifo_priority");
        if report.applied {
            assert_eq!(policy, libc::SCHED_FIFO);
        }
    }

    #[test]
    fn sched_fifo_out_of_range_is_refused() {
        assert_refused(on_own_thread(|| set_sched_fifo(1000)), "fifo_priority");
    }

    #[test]
    fn lock_memory_reports_applied_or_a_reason() {
        let report = lock_memory();
        assert_reported(&report, "mlockall");
        // Undo it so the rest of the test process is not locked.
        // SAFETY: munlockall has no preconditions.
        unsafe { libc::munlockall() };
    }

    #[test]
    fn cpu_dma_latency_holds_while_alive() {
        let (held, report) = CpuDmaLatency::hold_zero();
        assert_reported(&report, "cpu_dma_latency");
        assert_eq!(held.is_some(), report.applied);
        drop(held);
    }

    #[test]
    fn rt_throttling_warning_names_the_sysctl_when_on() {
        if let Some(warning) = rt_throttling_warning() {
            println!("{warning}");
            assert!(warning.contains("sched_rt_runtime_us"));
        }
    }

    #[test]
    fn apply_reports_each_requested_knob() {
        let knobs = Knobs {
            cpu: Some(0),
            fifo_priority: Some(10),
            mlockall: false,
            cpu_dma_latency: true,
            timer_slack_ns: Some(1),
        };
        let (guard, reports) = on_own_thread(move || knobs.apply());
        let names: Vec<_> = reports.iter().map(|r| r.knob).collect();
        assert_eq!(
            names,
            ["cpu", "timer_slack_ns", "cpu_dma_latency", "fifo_priority"]
        );
        for report in &reports {
            assert_reported(report, report.knob);
        }
        assert_eq!(guard.cpu_dma_latency.is_some(), reports[2].applied);
    }

    #[test]
    fn knobs_none_applies_nothing() {
        let (guard, reports) = Knobs::none().apply();
        assert!(reports.is_empty());
        assert!(guard.cpu_dma_latency.is_none());
    }

    #[test]
    fn knobs_default_is_timer_slack_only_and_fills_missing_keys() {
        let knobs: Knobs = serde_json::from_str(r#"{"cpu": 1}"#).unwrap();
        assert_eq!(
            knobs,
            Knobs {
                cpu: Some(1),
                ..Knobs::default()
            }
        );
        assert_eq!(Knobs::default().timer_slack_ns, Some(1));
        assert!(serde_json::from_str::<Knobs>(r#"{"cpus": 1}"#).is_err());
    }
}
