//! What the numbers were measured on.

use serde_json::{Value, json};

#[derive(Debug, Clone)]
pub struct Machine {
    /// UTC date of the run, `YYYY-MM-DD`.
    pub date: String,
    pub cores: usize,
    pub cpu: String,
    pub kernel: String,
    /// `kvm`, `none`, … (the `hypervisor` CPU flag and the DMI vendor), plus `container`
    /// when run inside one.
    pub virtualization: String,
}

impl Machine {
    pub fn probe() -> Self {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let cpu = cpuinfo
            .lines()
            .find_map(|l| l.strip_prefix("model name"))
            .and_then(|l| l.split_once(':'))
            .map_or("unknown".to_owned(), |(_, v)| v.trim().to_owned());
        let hypervisor = cpuinfo
            .lines()
            .find(|l| l.starts_with("flags"))
            .is_some_and(|l| l.split_whitespace().any(|f| f == "hypervisor"));
        let vendor = std::fs::read_to_string("/sys/class/dmi/id/sys_vendor")
            .map(|v| v.trim().to_owned())
            .unwrap_or_default();
        let mut virtualization = match (hypervisor, vendor.as_str()) {
            (false, _) => "none".to_owned(),
            (true, "") => "virtual machine".to_owned(),
            (true, vendor) => format!("virtual machine ({vendor})"),
        };
        if std::path::Path::new("/.dockerenv").exists()
            || std::fs::read_to_string("/proc/1/cgroup").is_ok_and(|c| c.contains("docker"))
        {
            virtualization.push_str(", container");
        }
        Self {
            date: utc_date(),
            cores: std::thread::available_parallelism().map_or(0, |n| n.get()),
            cpu,
            kernel: std::fs::read_to_string("/proc/sys/kernel/osrelease")
                .map(|k| k.trim().to_owned())
                .unwrap_or_default(),
            virtualization,
        }
    }

    pub fn describe(&self) -> String {
        format!(
            "{} cores ({}), Linux {}, virtualization: {}",
            self.cores, self.cpu, self.kernel, self.virtualization
        )
    }

    pub fn json(&self) -> Value {
        json!({
            "cores": self.cores,
            "cpu": self.cpu,
            "kernel": self.kernel,
            "virtualization": self.virtualization,
        })
    }
}

/// `/proc/loadavg`'s three averages.
pub fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|l| l.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}

fn utc_date() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    // Days since 1970-01-01 to a civil date (Howard Hinnant's algorithm).
    let z = (secs / 86_400) as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02}")
}
