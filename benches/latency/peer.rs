//! The second process of a ping-pong pair: this bench binary, re-executed with
//! [`PEER_ARG`] and a role. It dies with the measuring process (`PR_SET_PDEATHSIG`).

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::affinity::{PEER_CPU, PEER_CPU_ENV};
use crate::args::PEER_ARG;

/// The longest wait for the peer to exit.
const TIMEOUT: Duration = Duration::from_secs(10);

/// A re-executed copy of the bench binary playing one peer role.
pub struct Peer {
    child: Child,
}

impl Peer {
    /// Starts the peer; with `pin` it pins itself to [`PEER_CPU`].
    pub fn spawn(args: &[&str], pin: bool) -> Result<Self, String> {
        let exe = std::env::current_exe().map_err(|e| format!("current_exe: {e}"))?;
        let mut command = Command::new(exe);
        command.arg(PEER_ARG).args(args).stdin(Stdio::null());
        if pin {
            command.env(PEER_CPU_ENV, PEER_CPU.to_string());
        }
        let child = command
            .spawn()
            .map_err(|e| format!("spawn the {} peer: {e}", args[0]))?;
        Ok(Self { child })
    }

    pub fn is_alive(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    pub fn check_alive(&mut self) -> Result<(), String> {
        match self.child.try_wait() {
            Ok(None) => Ok(()),
            Ok(Some(status)) => Err(format!("the peer exited early ({status})")),
            Err(e) => Err(format!("the peer: {e}")),
        }
    }

    /// Waits for a clean exit; kills the peer after [`TIMEOUT`].
    pub fn wait(&mut self) -> Result<(), String> {
        let started = Instant::now();
        loop {
            match self.child.try_wait() {
                Ok(Some(status)) if status.success() => return Ok(()),
                Ok(Some(status)) => return Err(format!("the peer failed ({status})")),
                Ok(None) if started.elapsed() > TIMEOUT => {
                    let _ = self.child.kill();
                    let _ = self.child.wait();
                    return Err("the peer did not exit within 10 s".into());
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(1)),
                Err(e) => return Err(format!("the peer: {e}")),
            }
        }
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        if self.is_alive() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
