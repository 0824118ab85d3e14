//! [`Publishers`]: what the input knows of each publisher, to count the commands
//! that never reach it.
//!
//! - **Overflowed**: a publisher numbers its commands 1, 2, 3, … (`seq`, see
//!   `schemas/LAYOUT.md`); the server's `force` subscriber keeps
//!   [`FORCE_BUFFER`](vibroplant_ipc::FORCE_BUFFER) commands per publisher between two
//!   reads and overwrites the oldest beyond that (iceoryx2's safe overflow, which tells
//!   neither side). A jump in a publisher's `seq` is what was overwritten. Its
//!   numbering is known from the first command read of it (a publisher may start
//!   anywhere: a client that reconnected numbers on), so what was overwritten before
//!   that is not counted; nor is a publisher whose `seq` goes back (an expose bridge
//!   forwarding several remote controllers on one publisher, whose numbers interleave).
//! - **Orphaned**: iceoryx2 still delivers what a publisher sent before it left
//!   (a killed drive's commands queued while the server was stopped). Once the
//!   supervisor has reported the departure, such a command is dropped and counted:
//!   a controller that is gone does not drive the plant.
//!
//! Fixed tables, no allocation: the loop calls this for every command.

use vibroplant_ipc::FORCE_MAX_PUBLISHERS;

use super::command::Origin;

/// Publishers tracked at once: every force and voltage publisher the services allow.
const TRACKED: usize = 2 * FORCE_MAX_PUBLISHERS;
/// Departed publishers remembered (their last commands may still be queued).
const DEPARTED: usize = 2 * FORCE_MAX_PUBLISHERS;

#[derive(Debug, Clone, Copy)]
struct Numbering {
    origin: Origin,
    last_seq: u64,
    /// `seq` went back once: several senders share the publisher; gaps are not counted.
    interleaved: bool,
}

/// What became of one arriving command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Admission {
    /// Its publisher has left: drop it.
    Orphaned,
    /// Admitted; `overflowed` commands of the same publisher were lost before it.
    Admitted { overflowed: u64 },
}

/// The publishers seen, and the ones that left.
#[derive(Debug)]
pub(super) struct Publishers {
    numbering: [Option<Numbering>; TRACKED],
    /// Replaced round-robin when the table is full (a departure report was lost).
    next_replaced: usize,
    departed: [Option<Origin>; DEPARTED],
    next_departed: usize,
}

impl Publishers {
    pub(super) fn new() -> Self {
        Self {
            numbering: [None; TRACKED],
            next_replaced: 0,
            departed: [None; DEPARTED],
            next_departed: 0,
        }
    }

    /// Whether `origin` has been reported gone.
    pub(super) fn has_left(&self, origin: Origin) -> bool {
        self.departed.contains(&Some(origin))
    }

    /// Books one command of `origin` numbered `seq`.
    pub(super) fn admit(&mut self, origin: Origin, seq: u64) -> Admission {
        if self.has_left(origin) {
            return Admission::Orphaned;
        }
        let found = self
            .numbering
            .iter_mut()
            .flatten()
            .find(|n| n.origin == origin);
        let Some(n) = found else {
            let entry = Some(Numbering {
                origin,
                last_seq: seq,
                interleaved: false,
            });
            match self.numbering.iter_mut().find(|n| n.is_none()) {
                Some(free) => *free = entry,
                None => {
                    self.numbering[self.next_replaced] = entry;
                    self.next_replaced = (self.next_replaced + 1) % TRACKED;
                }
            }
            return Admission::Admitted { overflowed: 0 };
        };
        let overflowed = if seq <= n.last_seq {
            n.interleaved = true;
            0
        } else if n.interleaved {
            0
        } else {
            seq - n.last_seq - 1
        };
        n.last_seq = n.last_seq.max(seq);
        Admission::Admitted { overflowed }
    }

    /// `origin` left: forget its numbering, drop what it still has queued.
    pub(super) fn left(&mut self, origin: Origin) {
        for n in &mut self.numbering {
            if n.is_some_and(|n| n.origin == origin) {
                *n = None;
            }
        }
        if !self.has_left(origin) {
            self.departed[self.next_departed] = Some(origin);
            self.next_departed = (self.next_departed + 1) % DEPARTED;
        }
    }
}
