//! The harness's own iceoryx2 resources, and their removal.
//!
//! The raw ping-pong rows run under a private iceoryx2 [`Config`]: file prefix
//! `iox2_vpbench<pid>_` (still matching `/dev/shm/iox2_*`) and root path
//! `/tmp/vibroplant-bench-<pid>`, where `<pid>` is the measuring process's. Nothing another
//! process uses can match, so [`remove_own_resources`] removes exactly what a killed peer may
//! have left. The server rows use the default config (the server's); `TestServer` sends the
//! server SIGTERM and removes the stale resources of its pid.

use std::path::PathBuf;

use iceoryx2::prelude::*;

/// The private config of the run measured by process `owner_pid`.
pub fn config_of(owner_pid: u32) -> Config {
    let mut config = Config::default();
    config.global.prefix = FileName::new(file_prefix(owner_pid).as_bytes())
        .expect("iox2_vpbench<pid>_ is a valid file name");
    let root = root_dir(owner_pid);
    config.global.set_root_path(
        &Path::new(root.to_string_lossy().as_bytes())
            .expect("/tmp/vibroplant-bench-<pid> is valid"),
    );
    config
}

fn file_prefix(owner_pid: u32) -> String {
    format!("iox2_vpbench{owner_pid}_")
}

fn root_dir(owner_pid: u32) -> PathBuf {
    PathBuf::from(format!("/tmp/vibroplant-bench-{owner_pid}"))
}

/// Removes every file of this run's private config (after all its nodes are gone).
pub fn remove_own_resources() {
    let pid = std::process::id();
    let prefix = file_prefix(pid);
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        for entry in entries.flatten() {
            if entry.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }
    let _ = std::fs::remove_dir_all(root_dir(pid));
}
