//! The stop: halt the unit now, whatever the link is doing (issue 19, point 3).
//!
//! A stop must not wait on the link: the exchange in flight is abandoned
//! (its reply may be late, lost or garbled), the halt goes at once (ASCII:
//! spaces end a half-typed command, then `H`; binary: the halt opcode 168)
//! and is sent again every [`repeat_after`] until one is acknowledged or the
//! bound passes. Which reply acknowledges it: the unit answers in order, so
//! the abandoned exchange's reply comes first and is counted off (in ASCII a
//! bare `*` or a `!` line, a query's value line cannot be the halt's; in
//! binary the bytes it still owed), and the first acknowledgement after it
//! is a halt's (any of them: each halts both axes). A stop that cannot tell
//! says so ([`HaltReport::acknowledged`] false), never claims a halt.

use std::time::Duration;

use crate::messages::LinkProtocol;
use crate::ptu::ascii::reply::LineReply;
use crate::ptu::binary::command::BinaryCommand;
use crate::ptu::binary::status::{Event, is_event};
use crate::ptu::driver::link::Link;

use super::{InFlight, Session};

/// What a stop did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HaltReport {
    /// The unit acknowledged a halt (it is decelerating to a stop).
    pub acknowledged: bool,
    /// Halts sent.
    pub(crate) sent: u32,
    /// From the stop to the acknowledgement, or to the bound.
    pub(crate) took: Duration,
}

/// A halt not acknowledged after this goes again: one command slot of the
/// protocol (the unit may still be busy with the abandoned command) and a
/// fifth for the reply.
pub(crate) fn repeat_after(commands_per_s: f64) -> Duration {
    Duration::from_secs_f64(1.2 / commands_per_s.max(1.0))
}

impl<L: Link> Session<L> {
    /// Halts the unit now (see the module's comment), within `bound`.
    pub fn stop(&mut self, bound: Duration) -> HaltReport {
        let start = self.link.now();
        let deadline = start + bound;
        let binary = self.protocol == LinkProtocol::Binary;
        let halt = if binary {
            BinaryCommand::Halt.encode()
        } else {
            b"  H ".to_vec()
        };
        let repeat = repeat_after(self.soft.budget_per_s(binary));
        // Replies (ASCII lines) or bytes (binary) the abandoned exchange owes.
        let mut owed = match self.in_flight.take() {
            Some(InFlight::Ascii { bare: true }) => 1,
            Some(InFlight::Binary { owed }) => owed,
            _ => 0,
        };
        let mut sent = 0;
        let mut next_send = start;
        let mut buf = [0u8; 256];
        let report = |acknowledged: bool, sent: u32, now: Duration| HaltReport {
            acknowledged,
            sent,
            took: now.saturating_sub(start),
        };
        loop {
            let now = self.link.now();
            if now >= deadline {
                return report(false, sent, now);
            }
            if now >= next_send {
                if self.link.send(&halt).is_err() {
                    return report(false, sent, now);
                }
                sent += 1;
                next_send = self.link.now() + repeat;
            }
            let wait = deadline.min(next_send).saturating_sub(self.link.now());
            let n = if self.backlog.is_empty() {
                match self.link.receive(&mut buf, wait) {
                    Ok(n) => n,
                    Err(_) => return report(false, sent, self.link.now()),
                }
            } else {
                let n = self.backlog.len().min(buf.len());
                buf[..n].copy_from_slice(&self.backlog[..n]);
                self.backlog.drain(..n);
                n
            };
            let acknowledged = if binary {
                self.binary_acknowledged(&buf[..n], &mut owed)
            } else {
                self.ascii_acknowledged(&buf[..n], &mut owed)
            };
            if acknowledged {
                return report(true, sent, self.link.now());
            }
        }
    }

    fn ascii_acknowledged(&mut self, bytes: &[u8], owed: &mut usize) -> bool {
        for &byte in bytes {
            let Some(line) = self.parser.push(byte) else {
                continue;
            };
            self.events.extend(&line.events);
            match line.reply {
                LineReply::Ok(text) if text.is_empty() => {
                    if *owed == 0 {
                        return true;
                    }
                    *owed -= 1;
                }
                LineReply::Error(_) => *owed = owed.saturating_sub(1),
                LineReply::Ok(_) => {} // a query's late value
                LineReply::Other(text) => self.unsolicited(&text),
            }
        }
        false
    }

    fn binary_acknowledged(&mut self, bytes: &[u8], owed: &mut usize) -> bool {
        for &byte in bytes {
            if is_event(byte) {
                if let Some(event) = Event::from_byte(byte) {
                    self.note_events(&[event]);
                }
                continue;
            }
            if *owed > 0 {
                *owed -= 1;
            } else if byte == 0 {
                return true;
            }
        }
        false
    }
}
