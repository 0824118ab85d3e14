//! `server.realtime = "auto"`: the real-time knobs the process is permitted to use, found
//! before any is tried, and one line saying what was applied and what was refused.
//!
//! | knob | auto applies it when | otherwise |
//! |------|----------------------|-----------|
//! | `cpu` | the allowed CPU set has ≥ 2 CPUs: the loop takes the last one, the other threads the rest | refused: one CPU only |
//! | `fifo_priority` (80) | `CAP_SYS_NICE`, or `RLIMIT_RTPRIO` ≥ 1 (then at most that priority) | refused: no permission |
//! | `mlockall` | `CAP_IPC_LOCK`, or `RLIMIT_MEMLOCK` unlimited | refused: with `MCL_FUTURE` a small limit makes later allocations and iceoryx2 mappings fail |
//! | `cpu_dma_latency` | `/dev/cpu_dma_latency` is writable | refused: not writable / missing |
//!
//! A knob set explicitly in `[server]` wins over auto's choice (`server.cpu = 0`,
//! `server.fifo_priority = 50`).

use super::knobs::{CpuDmaLatency, KnobReport, Knobs};

/// The SCHED_FIFO priority auto asks for (cyclictest's and the ROS 2 demo's habit:
/// below the kernel's threaded IRQs at 50 would starve them; 80 is above them).
pub const AUTO_FIFO_PRIORITY: i32 = 80;

/// Capability bits of `/proc/self/status` `CapEff`.
const CAP_IPC_LOCK: u32 = 14;
const CAP_SYS_NICE: u32 = 23;

/// What the process may do, read once from the OS.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Privileges {
    pub cap_sys_nice: bool,
    pub cap_ipc_lock: bool,
    /// `RLIMIT_RTPRIO` soft limit (`None`: unlimited).
    pub rlimit_rtprio: Option<u64>,
    /// `RLIMIT_MEMLOCK` soft limit, bytes (`None`: unlimited).
    pub rlimit_memlock: Option<u64>,
    pub dma_latency_writable: bool,
    /// The CPUs this thread may run on.
    pub allowed_cpus: Vec<usize>,
}

impl Privileges {
    /// Reads capabilities, limits, `/dev/cpu_dma_latency` access and the affinity mask.
    pub fn current() -> Self {
        let cap_eff = effective_capabilities();
        Self {
            cap_sys_nice: cap_eff >> CAP_SYS_NICE & 1 == 1,
            cap_ipc_lock: cap_eff >> CAP_IPC_LOCK & 1 == 1,
            rlimit_rtprio: rlimit(libc::RLIMIT_RTPRIO),
            rlimit_memlock: rlimit(libc::RLIMIT_MEMLOCK),
            dma_latency_writable: writable(CpuDmaLatency::PATH),
            allowed_cpus: allowed_cpus(),
        }
    }
}

/// The knobs to apply and the ones auto refused before trying.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AutoPlan {
    pub knobs: Knobs,
    pub refused: Vec<KnobReport>,
}

/// Auto's knobs on top of `explicit` (the `[server]` knobs), given `privileges`.
pub fn plan_auto(explicit: &Knobs, privileges: &Privileges) -> AutoPlan {
    let p = privileges;
    let mut knobs = explicit.clone();
    let mut refused = Vec::new();
    let mut refuse = |knob: &'static str, detail: String| {
        refused.push(KnobReport {
            knob,
            applied: false,
            detail,
        })
    };
    if knobs.cpu.is_none() {
        match p.allowed_cpus.as_slice() {
            [.., _, last] => knobs.cpu = Some(*last),
            _ => refuse(
                "cpu",
                format!(
                    "only {} CPU allowed ({:?}): no CPU to keep the other threads on",
                    p.allowed_cpus.len(),
                    p.allowed_cpus
                ),
            ),
        }
    }
    if knobs.fifo_priority.is_none() {
        if p.cap_sys_nice {
            knobs.fifo_priority = Some(AUTO_FIFO_PRIORITY);
        } else {
            match p.rlimit_rtprio {
                None => knobs.fifo_priority = Some(AUTO_FIFO_PRIORITY),
                Some(0) => refuse(
                    "fifo_priority",
                    "no CAP_SYS_NICE and RLIMIT_RTPRIO = 0 (raise it in /etc/security/limits.conf: `@realtime - rtprio 95`)".to_owned(),
                ),
                Some(max) => {
                    knobs.fifo_priority = Some(AUTO_FIFO_PRIORITY.min(max as i32));
                }
            }
        }
    }
    if !knobs.mlockall {
        if p.cap_ipc_lock || p.rlimit_memlock.is_none() {
            knobs.mlockall = true;
        } else {
            refuse(
                "mlockall",
                format!(
                    "no CAP_IPC_LOCK and RLIMIT_MEMLOCK = {} KiB: with MCL_FUTURE every later allocation and iceoryx2 mapping would count against it (set `memlock unlimited`)",
                    p.rlimit_memlock.unwrap_or(0) / 1024
                ),
            );
        }
    }
    if !knobs.cpu_dma_latency {
        if p.dma_latency_writable {
            knobs.cpu_dma_latency = true;
        } else {
            refuse(
                "cpu_dma_latency",
                format!(
                    "{} is not writable (root only by default)",
                    CpuDmaLatency::PATH
                ),
            );
        }
    }
    AutoPlan { knobs, refused }
}

/// The one start-up line of `realtime = "auto"`:
/// `realtime auto: applied cpu 1, SCHED_FIFO 80, …; refused: mlockall (…)`.
pub fn auto_line(reports: &[KnobReport]) -> String {
    let short = |r: &KnobReport| match r.knob {
        "fifo_priority" => r.detail.split(';').next().unwrap_or(&r.detail).to_owned(),
        "cpu" => r.detail.clone(),
        "mlockall" => "mlockall".to_owned(),
        "cpu_dma_latency" => "cpu_dma_latency 0 µs".to_owned(),
        _ => r.detail.clone(),
    };
    let applied: Vec<String> = reports.iter().filter(|r| r.applied).map(short).collect();
    let refused: Vec<String> = reports
        .iter()
        .filter(|r| !r.applied)
        .map(|r| format!("{} ({})", r.knob, r.detail))
        .collect();
    let list = |v: &[String]| {
        if v.is_empty() {
            "none".to_owned()
        } else {
            v.join(", ")
        }
    };
    format!(
        "realtime auto: applied {}; refused {}",
        list(&applied),
        list(&refused)
    )
}

fn effective_capabilities() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|text| {
            text.lines()
                .find_map(|l| l.strip_prefix("CapEff:"))
                .and_then(|hex| u64::from_str_radix(hex.trim(), 16).ok())
        })
        .unwrap_or(0)
}

/// The soft limit; `None` when unlimited.
pub fn rlimit(resource: libc::__rlimit_resource_t) -> Option<u64> {
    let mut limit = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: `limit` is a valid rlimit to write into.
    if unsafe { libc::getrlimit(resource, &mut limit) } != 0 {
        return Some(0);
    }
    (limit.rlim_cur != libc::RLIM_INFINITY).then_some(limit.rlim_cur)
}

fn writable(path: &str) -> bool {
    let Ok(c) = std::ffi::CString::new(path) else {
        return false;
    };
    // SAFETY: `c` is a valid NUL-terminated path.
    unsafe { libc::access(c.as_ptr(), libc::W_OK) == 0 }
}

/// The CPUs the calling thread may run on.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: cpu_set_t is plain bits; the call writes `set`, valid for its size.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of_val(&set), &mut set) != 0 {
            return Vec::new();
        }
        (0..8 * std::mem::size_of_val(&set))
            .filter(|&cpu| libc::CPU_ISSET(cpu, &set))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn root() -> Privileges {
        Privileges {
            cap_sys_nice: true,
            cap_ipc_lock: true,
            rlimit_rtprio: Some(0),
            rlimit_memlock: Some(8 << 20),
            dma_latency_writable: true,
            allowed_cpus: vec![0, 1],
        }
    }

    /// As [`root`], without its capabilities and the DMA latency device.
    fn nobody() -> Privileges {
        Privileges {
            cap_sys_nice: false,
            cap_ipc_lock: false,
            dma_latency_writable: false,
            ..root()
        }
    }

    #[test]
    fn as_root_auto_asks_for_every_knob_on_the_last_cpu() {
        let plan = plan_auto(&Knobs::default(), &root());
        assert!(plan.refused.is_empty(), "{:?}", plan.refused);
        assert_eq!(plan.knobs.cpu, Some(1));
        assert_eq!(plan.knobs.fifo_priority, Some(AUTO_FIFO_PRIORITY));
        assert!(plan.knobs.mlockall && plan.knobs.cpu_dma_latency);
        assert_eq!(plan.knobs.timer_slack_ns, Some(1));
    }

    #[test]
    fn unprivileged_auto_pins_only_and_says_why_the_rest_is_refused() {
        let plan = plan_auto(&Knobs::default(), &nobody());
        assert_eq!(plan.knobs.cpu, Some(1));
        assert_eq!(plan.knobs.fifo_priority, None);
        assert!(!plan.knobs.mlockall && !plan.knobs.cpu_dma_latency);
        let refused: Vec<_> = plan.refused.iter().map(|r| r.knob).collect();
        assert_eq!(refused, ["fifo_priority", "mlockall", "cpu_dma_latency"]);
        let line = auto_line(&plan.refused);
        assert!(line.starts_with("realtime auto: applied none; refused fifo_priority (no CAP_SYS_NICE and RLIMIT_RTPRIO = 0"), "{line}");
        assert!(line.contains("RLIMIT_MEMLOCK = 8192 KiB"), "{line}");
    }

    #[test]
    fn an_rtprio_limit_caps_the_priority_and_explicit_knobs_win() {
        let mut p = nobody();
        p.rlimit_rtprio = Some(40);
        p.allowed_cpus = vec![3];
        let explicit = Knobs {
            cpu_dma_latency: true,
            ..Knobs::default()
        };
        let plan = plan_auto(&explicit, &p);
        assert_eq!(plan.knobs.fifo_priority, Some(40));
        assert_eq!(plan.knobs.cpu, None, "one CPU: not pinned");
        assert!(plan.knobs.cpu_dma_latency, "asked for explicitly");
        assert_eq!(plan.refused[0].knob, "cpu");
    }

    #[test]
    fn the_current_privileges_are_read() {
        let p = Privileges::current();
        assert!(!p.allowed_cpus.is_empty());
        println!("{p:?}");
    }
}
