//! Real-time building blocks: clock, timing strategies, opt-in OS knobs, and the bare
//! timer loop that is the lateness floor for the server.

mod auto;
mod bare_timer;
mod clock;
mod knobs;

pub use auto::{
    AUTO_FIFO_PRIORITY, AutoPlan, Privileges, allowed_cpus, auto_line, plan_auto, rlimit,
};
pub use bare_timer::{BareTimerResult, run_bare_timer};
pub use clock::{DEFAULT_HYBRID_MARGIN_NS, ParseTimingError, Timing, now_ns, sleep_until_ns};
pub use knobs::{
    BACKGROUND_NICE, CpuDmaLatency, KnobGuard, KnobReport, Knobs, MAX_TIMER_SLACK_NS,
    background_current_thread, lock_memory, pin_current_thread, rt_throttling_warning,
    set_sched_fifo, set_timer_slack_ns,
};
