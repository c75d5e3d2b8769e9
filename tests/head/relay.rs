//! A pseudo-terminal between the daemon and a unit that keeps every byte the
//! daemon sent, and every byte the unit answered, with the time the relay
//! passed it on: what proves that a command (halt) reached the unit, or that
//! none went out while it homed.

use std::fs::File;
use std::io::{Read, Write};
use std::os::fd::OwnedFd;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use nix::sys::termios::{SetArg, cfmakeraw, tcgetattr, tcsetattr};

/// Bytes in the order they passed, each chunk with the time it was read.
type Log = Arc<Mutex<Vec<(Instant, Vec<u8>)>>>;

pub struct Relay {
    /// What the daemon opens.
    pub link: PathBuf,
    sent: Log,
    answered: Log,
    /// Held open so the master never reads EIO between the daemon's opens.
    _slave: OwnedFd,
}

impl Relay {
    /// Every byte the daemon has sent so far.
    pub fn sent(&self) -> Vec<u8> {
        self.sent_timed().into_iter().flat_map(|(_, b)| b).collect()
    }

    /// What the daemon has sent so far, in chunks with the time each passed.
    pub fn sent_timed(&self) -> Vec<(Instant, Vec<u8>)> {
        self.sent.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// What the unit has answered so far, in chunks with the time each passed.
    pub fn answered_timed(&self) -> Vec<(Instant, Vec<u8>)> {
        self.answered.lock().map(|s| s.clone()).unwrap_or_default()
    }
}

/// Copies `from` to `to` until either ends, logging every chunk.
fn pass_on(mut from: File, mut to: File, log: Log) {
    let mut buffer = [0u8; 256];
    while let Ok(n) = from.read(&mut buffer) {
        if n == 0 {
            break;
        }
        if let Ok(mut log) = log.lock() {
            log.push((Instant::now(), buffer[..n].to_vec()));
        }
        if to.write_all(&buffer[..n]).is_err() {
            break;
        }
    }
}

fn raw(fd: &impl std::os::fd::AsFd) {
    let mut termios = tcgetattr(fd).expect("a terminal");
    cfmakeraw(&mut termios);
    tcsetattr(fd, SetArg::TCSANOW, &termios).expect("raw mode");
}

/// Relays between a new pty (symlinked at `link`) and the unit at `unit`.
pub fn relay(unit: &Path, link: &Path) -> Relay {
    let pty = nix::pty::openpty(None, None).expect("a pty");
    raw(&pty.slave);
    let name = nix::unistd::ttyname(&pty.slave).expect("the pty's name");
    std::os::unix::fs::symlink(&name, link).expect("a symlink");
    let unit = File::options()
        .read(true)
        .write(true)
        .open(unit)
        .expect("the unit's pty");
    raw(&unit);
    let master = File::from(pty.master);
    let (sent, answered) = (Log::default(), Log::default());
    let (from_daemon, to_daemon) = (master.try_clone().expect("a second handle"), master);
    let (to_unit, from_unit) = (unit.try_clone().expect("a second handle"), unit);
    let log = sent.clone();
    std::thread::spawn(move || pass_on(from_daemon, to_unit, log));
    let log = answered.clone();
    std::thread::spawn(move || pass_on(from_unit, to_daemon, log));
    Relay {
        link: link.to_path_buf(),
        sent,
        answered,
        _slave: pty.slave,
    }
}
