//! Closed-loop rates that survive other users' stalls: the run is cut into [`WINDOWS`]
//! consecutive windows of equal count, and the median window's rate is reported next to the
//! overall rate. On a shared machine one preemption of a few ms costs a 1 s run a few per
//! cent of its overall rate but moves the median window not at all.

use vibroplant::server::rt::now_ns;

/// Windows per run.
pub const WINDOWS: u64 = 20;

/// Counts events and closes a window every `total / WINDOWS` of them.
#[derive(Debug)]
pub struct RateMeter {
    per_window: u64,
    in_window: u64,
    started_ns: u64,
    window_started_ns: u64,
    count: u64,
    window_rates: Vec<f64>,
}

/// What a [`RateMeter`] measured, per second.
#[derive(Debug, Clone, Copy)]
pub struct Rate {
    /// The median of the window rates.
    pub median_per_s: f64,
    /// Events over the whole run.
    pub overall_per_s: f64,
    pub count: u64,
}

impl RateMeter {
    /// Starts now, for a run of `total` events.
    pub fn start(total: u64) -> Self {
        let now = now_ns();
        Self {
            per_window: (total / WINDOWS).max(1),
            in_window: 0,
            started_ns: now,
            window_started_ns: now,
            count: 0,
            window_rates: Vec::with_capacity(WINDOWS as usize + 1),
        }
    }

    /// One event done.
    #[inline]
    pub fn count(&mut self) {
        self.count += 1;
        self.in_window += 1;
        if self.in_window == self.per_window {
            let now = now_ns();
            let elapsed_s = (now - self.window_started_ns).max(1) as f64 * 1e-9;
            self.window_rates.push(self.in_window as f64 / elapsed_s);
            self.window_started_ns = now;
            self.in_window = 0;
        }
    }

    pub fn finish(mut self) -> Rate {
        let elapsed_s = (now_ns() - self.started_ns).max(1) as f64 * 1e-9;
        self.window_rates.sort_by(f64::total_cmp);
        let median_per_s = match self.window_rates.len() {
            0 => self.count as f64 / elapsed_s,
            n => self.window_rates[n / 2],
        };
        Rate {
            median_per_s,
            overall_per_s: self.count as f64 / elapsed_s,
            count: self.count,
        }
    }
}
