//! The emulator served on a pseudo-terminal, in wall-clock time.
//!
//! A thread owns the pty's master side and an [`EmulatorCore`]; a driver
//! opens the slave side (`/dev/pts/N`, or a symlink to it given with
//! `--link`) exactly as it opens `/dev/ttyUSB0`, so the code that talks to
//! the real unit, tty layer included, is what the tests run.
//!
//! The thread keeps its own handle on the slave open, so the pty does not
//! hang up between two drivers. Faults are injected through a channel;
//! [`Fault`] plus closing the link ([`PtyEmulator::close`]).

use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
use nix::sys::termios::{SetArg, cfmakeraw, tcgetattr, tcsetattr};

use crate::ptu::emulator::core::{EmulatorCore, EmulatorSettings, Fault};

#[derive(Debug, thiserror::Error)]
pub enum PtyError {
    #[error("cannot create a pseudo-terminal: {0}")]
    Open(nix::Error),
    #[error("cannot link {link} to the pseudo-terminal: {source}")]
    Link {
        link: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot start the emulator thread: {0}")]
    Thread(std::io::Error),
}

/// A running emulator.
pub struct PtyEmulator {
    path: PathBuf,
    link: Option<PathBuf>,
    faults: mpsc::Sender<Fault>,
    stop: Arc<AtomicBool>,
    core: Arc<Mutex<EmulatorCore>>,
    started: Instant,
    thread: Option<JoinHandle<()>>,
}

impl PtyEmulator {
    /// Starts an emulated unit (powering up now) on a new pseudo-terminal,
    /// with a symlink at `link` if given (replacing what is there).
    pub fn spawn(settings: EmulatorSettings, link: Option<&Path>) -> Result<PtyEmulator, PtyError> {
        let pty = nix::pty::openpty(None, None).map_err(PtyError::Open)?;
        let mut termios = tcgetattr(&pty.slave).map_err(PtyError::Open)?;
        cfmakeraw(&mut termios);
        tcsetattr(&pty.slave, SetArg::TCSANOW, &termios).map_err(PtyError::Open)?;
        let path = nix::unistd::ttyname(&pty.slave).map_err(PtyError::Open)?;
        if let Some(link) = link {
            let _ = std::fs::remove_file(link);
            std::os::unix::fs::symlink(&path, link).map_err(|source| PtyError::Link {
                link: link.to_path_buf(),
                source,
            })?;
        }
        let started = Instant::now();
        let core = Arc::new(Mutex::new(EmulatorCore::new(settings, Duration::ZERO)));
        let (faults, fault_rx) = mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (core, stop) = (core.clone(), stop.clone());
            std::thread::Builder::new()
                .name("ptu-emulator".into())
                .spawn(move || serve(pty.master, pty.slave, core, fault_rx, stop, started))
                .map_err(PtyError::Thread)?
        };
        Ok(PtyEmulator {
            path,
            link: link.map(Path::to_path_buf),
            faults,
            stop,
            core,
            started,
            thread: Some(thread),
        })
    }

    /// The device a driver opens.
    pub fn path(&self) -> &Path {
        self.link.as_deref().unwrap_or(&self.path)
    }

    pub fn inject(&self, fault: Fault) {
        // The thread only goes when the emulator is closed.
        let _ = self.faults.send(fault);
    }

    /// Looks at the emulated unit (advanced to now).
    pub fn with_core<T>(&self, look: impl FnOnce(&EmulatorCore) -> T) -> T {
        let mut core = self.core.lock().unwrap_or_else(|p| p.into_inner());
        core.advance(self.started.elapsed());
        look(&core)
    }

    /// Closes the link: the pty disappears, as a vanished /dev/ttyUSB does.
    pub fn close(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
        if let Some(link) = &self.link {
            let _ = std::fs::remove_file(link);
        }
    }
}

impl Drop for PtyEmulator {
    fn drop(&mut self) {
        self.close();
    }
}

fn serve(
    master: OwnedFd,
    _slave: OwnedFd,
    core: Arc<Mutex<EmulatorCore>>,
    faults: mpsc::Receiver<Fault>,
    stop: Arc<AtomicBool>,
    started: Instant,
) {
    let mut buf = [0u8; 512];
    while !stop.load(Ordering::Relaxed) {
        let now = started.elapsed();
        let (output, next) = {
            let mut core = core.lock().unwrap_or_else(|p| p.into_inner());
            while let Ok(fault) = faults.try_recv() {
                core.inject(now, fault);
            }
            (core.take_output(now), core.next_event())
        };
        if !output.is_empty() && nix::unistd::write(&master, &output).is_err() {
            break;
        }
        // Sleep until input arrives or the next byte is due (at most 5 ms, so
        // that faults and stop requests are seen promptly).
        let wait_ms = next.map_or(5, |t| {
            t.saturating_sub(started.elapsed()).as_millis().min(5)
        }) as u16;
        let mut fds = [PollFd::new(master.as_fd(), PollFlags::POLLIN)];
        match poll(&mut fds, PollTimeout::from(wait_ms)) {
            Ok(0) => {}
            Ok(_) => match nix::unistd::read(&master, &mut buf) {
                Ok(n) if n > 0 => {
                    let mut core = core.lock().unwrap_or_else(|p| p.into_inner());
                    core.receive(started.elapsed(), &buf[..n]);
                }
                // EIO when no slave is open cannot happen (we hold one); stop on anything else.
                Ok(_) => {}
                Err(nix::errno::Errno::EAGAIN | nix::errno::Errno::EINTR) => {}
                Err(_) => break,
            },
            Err(nix::errno::Errno::EINTR) => {}
            Err(_) => break,
        }
    }
}
