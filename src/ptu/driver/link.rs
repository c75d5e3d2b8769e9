//! The byte pipe a driver talks through: a serial port, or the emulator.
//!
//! The driver is written against [`Link`] so that the same code talks to a
//! real PTU-D46 over RS-232 (`SerialLink`, wall clock) and to the emulator
//! in virtual time (`EmulatorLink`, deterministic tests).

use std::io::{self, Read, Write};
use std::time::{Duration, Instant};

use crate::ptu::emulator::core::{EmulatorCore, EmulatorSettings, Fault};

#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("cannot open {port}: {source}")]
    Open {
        port: String,
        source: serialport::Error,
    },
    /// The device went away (unplugged cable, vanished /dev/tty*).
    #[error("the link is gone: {0}")]
    Gone(io::Error),
}

/// A byte pipe with a clock.
pub trait Link {
    /// Writes all of `bytes`.
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError>;
    /// Reads what has arrived, waiting at most `timeout`; 0 on a timeout.
    fn receive(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, LinkError>;
    /// Time since the link was opened.
    fn now(&self) -> Duration;
    /// Lets `duration` pass without reading: what arrives meanwhile waits
    /// for the next read.
    fn pause(&mut self, duration: Duration) {
        std::thread::sleep(duration);
    }
}

/// A real serial port (serialport, without its default features).
pub struct SerialLink {
    port: Box<dyn serialport::SerialPort>,
    opened: Instant,
}

impl SerialLink {
    /// Opens `path` at `baud`, 8N1, no flow control, and drops whatever the
    /// port had buffered.
    pub fn open(path: &str, baud: u32) -> Result<SerialLink, LinkError> {
        let port = serialport::new(path, baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .timeout(Duration::from_millis(100))
            .open()
            .map_err(|source| LinkError::Open {
                port: path.to_string(),
                source,
            })?;
        // Clearing may fail on a pseudo-terminal; the driver resynchronises anyway.
        let _ = port.clear(serialport::ClearBuffer::All);
        Ok(SerialLink {
            port,
            opened: Instant::now(),
        })
    }
}

impl Link for SerialLink {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        self.port.write_all(bytes).map_err(LinkError::Gone)?;
        self.port.flush().map_err(LinkError::Gone)
    }

    fn receive(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, LinkError> {
        self.port
            .set_timeout(timeout.max(Duration::from_millis(1)))
            .map_err(|e| LinkError::Gone(io::Error::other(e)))?;
        match self.port.read(buf) {
            Ok(0) => Err(LinkError::Gone(io::Error::new(
                io::ErrorKind::UnexpectedEof,
                "the port closed",
            ))),
            Ok(n) => Ok(n),
            Err(e) if e.kind() == io::ErrorKind::TimedOut => Ok(0),
            Err(e) if e.kind() == io::ErrorKind::Interrupted => Ok(0),
            Err(e) => Err(LinkError::Gone(e)),
        }
    }

    fn now(&self) -> Duration {
        self.opened.elapsed()
    }
}

/// The emulator, reached in virtual time: waiting for bytes advances the
/// emulator's clock instead of sleeping. Faults can be scheduled at times.
pub struct EmulatorLink {
    core: EmulatorCore,
    now: Duration,
    byte_time: Duration,
    faults: Vec<(Duration, Fault)>,
    /// When set, the link behaves as an unplugged cable.
    unplugged: bool,
}

impl EmulatorLink {
    /// A unit powered up at time 0.
    pub fn new(settings: EmulatorSettings) -> EmulatorLink {
        let byte_time = settings.byte_time();
        EmulatorLink {
            core: EmulatorCore::new(settings, Duration::ZERO),
            now: Duration::ZERO,
            byte_time,
            faults: Vec::new(),
            unplugged: false,
        }
    }

    pub fn core(&self) -> &EmulatorCore {
        &self.core
    }

    /// The unit, to look at or record its motion; driving it is the link's job.
    pub fn core_mut(&mut self) -> &mut EmulatorCore {
        &mut self.core
    }

    /// Injects `fault` when the clock reaches `at`.
    pub fn schedule(&mut self, at: Duration, fault: Fault) {
        self.faults.push((at, fault));
        self.faults.sort_by_key(|(t, _)| *t);
    }

    /// Lets time pass until `t` without reading: what the unit sends
    /// meanwhile waits on the line for the next read.
    pub fn idle_until(&mut self, t: Duration) {
        if t > self.now {
            self.fire_faults(t);
            self.core.advance(t);
            self.now = t;
        }
    }

    pub fn set_unplugged(&mut self, unplugged: bool) {
        self.unplugged = unplugged;
    }

    fn fire_faults(&mut self, until: Duration) {
        while self.faults.first().is_some_and(|(t, _)| *t <= until) {
            let (t, fault) = self.faults.remove(0);
            self.core.inject(t, fault);
        }
    }

    fn check_plugged(&self) -> Result<(), LinkError> {
        if self.unplugged {
            Err(LinkError::Gone(io::Error::new(
                io::ErrorKind::NotFound,
                "unplugged",
            )))
        } else {
            Ok(())
        }
    }
}

impl Link for EmulatorLink {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        self.check_plugged()?;
        self.fire_faults(self.now);
        // The core spaces the bytes by the byte time; the host's UART is
        // busy for as long.
        self.core.receive(self.now, bytes);
        self.now += self.byte_time * u32::try_from(bytes.len()).unwrap_or(u32::MAX);
        Ok(())
    }

    fn receive(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, LinkError> {
        self.check_plugged()?;
        let deadline = self.now + timeout;
        loop {
            self.fire_faults(self.now);
            let bytes = self.core.take_output(self.now);
            if !bytes.is_empty() {
                let n = bytes.len().min(buf.len());
                buf[..n].copy_from_slice(&bytes[..n]);
                // Bytes that do not fit are lost, as in a full UART buffer;
                // drivers read with buffers far larger than one reply.
                return Ok(n);
            }
            let next = self.core.next_event();
            let next_fault = self.faults.first().map(|(t, _)| *t);
            let wake = [next, next_fault].into_iter().flatten().min();
            match wake {
                Some(t) if t <= deadline => self.now = t.max(self.now + Duration::from_micros(1)),
                _ => {
                    self.now = deadline;
                    return Ok(0);
                }
            }
        }
    }

    fn now(&self) -> Duration {
        self.now
    }

    fn pause(&mut self, duration: Duration) {
        let until = self.now + duration;
        self.idle_until(until);
    }
}
