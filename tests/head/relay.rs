//! A pseudo-terminal between the daemon and a unit that keeps every byte the
//! daemon sent: what proves that a command (halt) reached the unit.

use std::fs::File;
use std::io::{Read, Write};
use std::os::fd::OwnedFd;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use nix::sys::termios::{SetArg, cfmakeraw, tcgetattr, tcsetattr};

pub struct Relay {
    /// What the daemon opens.
    pub link: PathBuf,
    sent: Arc<Mutex<Vec<u8>>>,
    /// Held open so the master never reads EIO between the daemon's opens.
    _slave: OwnedFd,
}

impl Relay {
    /// Every byte the daemon has sent so far.
    pub fn sent(&self) -> Vec<u8> {
        self.sent.lock().map(|s| s.clone()).unwrap_or_default()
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
    let sent = Arc::new(Mutex::new(Vec::new()));
    let (mut from_daemon, mut to_daemon) = (master.try_clone().expect("a second handle"), master);
    let (mut to_unit, mut from_unit) = (unit.try_clone().expect("a second handle"), unit);
    let log = sent.clone();
    std::thread::spawn(move || {
        let mut buffer = [0u8; 256];
        while let Ok(n) = from_daemon.read(&mut buffer) {
            if n == 0 {
                break;
            }
            if let Ok(mut log) = log.lock() {
                log.extend_from_slice(&buffer[..n]);
            }
            if to_unit.write_all(&buffer[..n]).is_err() {
                break;
            }
        }
    });
    std::thread::spawn(move || {
        let mut buffer = [0u8; 256];
        while let Ok(n) = from_unit.read(&mut buffer) {
            if n == 0 || to_daemon.write_all(&buffer[..n]).is_err() {
                break;
            }
        }
    });
    Relay {
        link: link.to_path_buf(),
        sent,
        _slave: pty.slave,
    }
}
