//! A byte-level emulator of the PTU-D46, for tests and for the bench.
//!
//! `core` is the unit itself, pure: bytes in at a time, bytes out with the
//! times they leave the unit. `ptu::driver::link::EmulatorLink` connects a
//! driver to it in virtual time (deterministic tests); `pty` serves it on a pseudo-terminal, so the
//! real serial driver can talk to it through the kernel's tty layer.

pub mod core;
pub mod pty;
