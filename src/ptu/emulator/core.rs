//! The emulated unit: the PTU-D46 ASCII protocol over a [`SimPtu`].
//!
//! What it does, per the manual (ptu-d46.md):
//! - power-up: prints a banner and homes for `homing_s`, ignoring input;
//! - every command of [`Command`], terse and verbose replies, echo,
//!   immediate and slaved execution, await (`A`: the reply comes when the
//!   motion ends), reset (`R`: the reply comes after the homing),
//!   independent and pure velocity control, limits enforced or not, with the
//!   manual's messages;
//! - takes its time: commands are processed no faster than
//!   `commands_per_s` (about 10 ASCII commands per second on the D-series)
//!   and every byte out takes 10 bit times at the baud;
//! - faults on demand ([`Fault`]): lost or garbled reply bytes, bytes
//!   (noise, `!P`, event bytes) at a chosen offset of the next reply, an
//!   unsolicited `!P`, a late reply of a chosen length, a unit that goes
//!   silent (power off, the USB adapter still there) and comes back with a
//!   homing of a chosen length, binary event bytes;
//! - speed bounds, base speed and acceleration as registers (`PU`, `PL`,
//!   `PB`, `PA`): power-up loads the saved values (`unit`), a set is
//!   checked against the hardware's range and the motion uses it;
//! - the binary protocol on the same link (`ptu::binary`): a byte >= 128
//!   where no ASCII command is being typed is an opcode, followed by its
//!   fixed-size arguments; binary commands are processed no faster than
//!   `binary_commands_per_s` (about 30 on the D-series), answer status bytes
//!   or raw values, and a command whose arguments stop coming for
//!   `binary_partial_timeout` is dropped (the note says spaces reset a
//!   pending parse; a space can be an argument byte, so the emulator, and
//!   the driver's resynchronisation, rely on the pause: *unconfirmed*).
//!   A unit without it (`binary: false`) takes such bytes as ASCII noise.
//!
//! Time is given by the caller (`Duration` since the emulator was made);
//! nothing here reads a clock.
//!
//! [`SimPtu`]: crate::ptu::motion::unit::SimPtu

use std::collections::VecDeque;
use std::time::Duration;

use crate::config::PtuConfig;
use crate::messages::Axis;
use crate::ptu::ascii::command::{AxisItem, Command, UnitCommand};
use crate::ptu::ascii::error::{UnitError, axis_word};
use crate::ptu::binary::command::{BinaryCommand, DecodeError, argument_len};
use crate::ptu::binary::status::Status;
use crate::ptu::motion::unit::SimPtu;

/// How the emulated unit behaves.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorSettings {
    /// Limits, resolution and speeds of the unit (what it answers to queries).
    pub unit: PtuConfig,
    pub baud: u32,
    /// ASCII commands processed per second.
    pub commands_per_s: f64,
    /// The firmware has the binary protocol.
    pub binary: bool,
    /// Binary commands processed per second.
    pub binary_commands_per_s: f64,
    /// A binary command whose next argument byte is this late is dropped.
    pub binary_partial_timeout: Duration,
    /// Homing time at power-up and on `R`, seconds.
    pub homing_s: f64,
    pub version: String,
    pub supply_v: f64,
    pub temperature_f: f64,
    /// Echo and verbose feedback at power-up (the driver must turn them off).
    pub echo_at_power_up: bool,
    pub verbose_at_power_up: bool,
    /// What the simulated motors really do where it differs from the unit's
    /// figures (`[sim.plant]`, model mismatch); default: the figures.
    pub true_motion: crate::ptu::motion::axis::TrueMotion,
    /// The range `PU`, `PL` and `PA` accept: the highest upper speed bound,
    /// the lowest lower speed bound (the manual's `PL20` -> "cannot be less
    /// than 31"), the highest acceleration.
    pub hardware_max_speed_pos_s: u32,
    pub hardware_min_speed_pos_s: u32,
    pub hardware_max_accel_pos_s2: u32,
}

impl EmulatorSettings {
    /// The example unit of ptu-d46.md at 9600 baud.
    pub fn d46(unit: PtuConfig) -> EmulatorSettings {
        let binary_commands_per_s = unit.binary_command_budget_per_s;
        let (unit_max, unit_min, unit_accel) = (
            unit.max_speed_pos_s,
            unit.min_speed_pos_s,
            unit.accel_pos_s2,
        );
        EmulatorSettings {
            unit,
            baud: 9600,
            commands_per_s: 10.0,
            binary: true,
            binary_commands_per_s,
            binary_partial_timeout: Duration::from_millis(50),
            homing_s: 8.0,
            version: "Pan-Tilt Controller v2.12.1d1(C14/E), (C)1988-2006 DPerception, All Rights Reserved"
                .to_string(),
            supply_v: 30.0,
            temperature_f: 86.0,
            echo_at_power_up: true,
            verbose_at_power_up: true,
            true_motion: crate::ptu::motion::axis::TrueMotion::default(),
            // The manual's example unit: 2902 and 31 (ptu-d46.md); its
            // highest acceleration is not given: *unconfirmed*.
            hardware_max_speed_pos_s: unit_max.max(2902),
            hardware_min_speed_pos_s: unit_min.min(31),
            hardware_max_accel_pos_s2: unit_accel.max(8000),
        }
    }

    /// Time one byte takes on the wire (8N1: 10 bits).
    pub(crate) fn byte_time(&self) -> Duration {
        Duration::from_secs_f64(10.0 / f64::from(self.baud))
    }
}

/// A fault to inject.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fault {
    /// Lose the next `n` bytes of output.
    DropBytes(usize),
    /// Flip bits in the next reply's first byte.
    GarbleNextReply,
    /// An unsolicited limit event, now.
    LimitEvent(Axis),
    /// Hold the next reply back this long.
    DelayNextReply(Duration),
    /// Power off and on: all state lost, banner, homing.
    PowerCycle,
    /// A binary event byte (220-239), now.
    EventByte(u8),
    /// A binary event byte inside the next binary reply, after `after` of its bytes.
    EventInNextReply { byte: u8, after: usize },
    /// `bytes` inside the next reply (ASCII or binary), after `after` of
    /// its bytes: a noise byte, a `!P` inside a line, an event byte.
    InsertInNextReply { bytes: &'static [u8], after: usize },
    /// Lose `n` bytes of the next reply from offset `at` (a digit of a value).
    DropInNextReply { at: usize, n: usize },
    /// Power off for `off` (the USB adapter stays: the port is there, the
    /// unit silent), then on with a homing of `homing`.
    PowerOff { off: Duration, homing: Duration },
}

/// A complete command waiting to be processed.
#[derive(Debug, Clone, PartialEq)]
enum Input {
    Ascii(String),
    Binary(Result<BinaryCommand, DecodeError>),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Modes {
    echo: bool,
    verbose: bool,
    velocity_control: bool,
    slaved: bool,
    limits_enforced: bool,
}

/// Something the unit is doing that holds back the next command.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Busy {
    /// Homing until the given time; `reply` if an `R` asked for it.
    Homing { until: Duration, reply: bool },
    /// `A`: waiting for the motion to end.
    Awaiting,
}

#[derive(Debug, Clone)]
pub struct EmulatorCore {
    settings: EmulatorSettings,
    ptu: SimPtu,
    modes: Modes,
    /// Bytes of the command being typed.
    typed: Vec<u8>,
    /// Complete commands and the time they arrived.
    pending: VecDeque<(Duration, Input)>,
    /// A binary command being received: opcode, arguments so far, and when
    /// the last byte came.
    binary_partial: Option<(u8, Vec<u8>, Duration)>,
    /// An event byte to put inside the next binary reply.
    event_in_next_reply: Option<(u8, usize)>,
    /// Bytes to put inside the next reply.
    insert_in_next_reply: Option<(&'static [u8], usize)>,
    drop_in_next_reply: Option<(usize, usize)>,
    /// Powered off until then, then homing for the given time.
    off: Option<(Duration, Duration)>,
    /// `PU` and `PL` of each axis (pan, tilt).
    speed_bounds: [(i32, i32); 2],
    /// Output bytes and the time each leaves the unit, in order.
    out: VecDeque<(Duration, u8)>,
    /// The next command may be processed from this time.
    ready_at: Duration,
    busy: Option<Busy>,
    /// Slaved mode: position commands held until `A`.
    held: Vec<(Axis, i32)>,
    drop_bytes: usize,
    garble_next: bool,
    delay_next: Duration,
    now: Duration,
    /// The time the last input byte finished arriving: bytes from the host
    /// take their time on the wire too.
    input_free: Duration,
    /// Commands processed since power-up.
    processed: u64,
    /// Half-step resolution scaled by each axis' step mode (pan, tilt).
    step_scale: [f64; 2],
    /// Times `DS` wrote the EEPROM (it wears out: a driver must not loop on it).
    pub(crate) eeprom_writes: u64,
    /// Copies of the motion model after every change (a processed command,
    /// power-up, the end of a homing), when asked for with
    /// [`EmulatorCore::record_motion`]. A driver in virtual time runs each
    /// exchange to its end before the rest of the simulated head catches up;
    /// the copies let the head see the unit's pose at any time in between
    /// (`sim::ptu_emulated::MotionTrack`).
    motion: Option<Vec<SimPtu>>,
}

impl EmulatorCore {
    /// A unit powered up at time `at`.
    pub(crate) fn new(settings: EmulatorSettings, at: Duration) -> EmulatorCore {
        let ptu = SimPtu::new(&settings.unit).with_true_motion(settings.true_motion);
        let mut core = EmulatorCore {
            modes: Modes {
                echo: settings.echo_at_power_up,
                verbose: settings.verbose_at_power_up,
                velocity_control: false,
                slaved: false,
                limits_enforced: true,
            },
            settings,
            ptu,
            typed: Vec::new(),
            pending: VecDeque::new(),
            binary_partial: None,
            event_in_next_reply: None,
            insert_in_next_reply: None,
            drop_in_next_reply: None,
            off: None,
            speed_bounds: [(0, 0); 2],
            out: VecDeque::new(),
            ready_at: at,
            busy: None,
            held: Vec::new(),
            drop_bytes: 0,
            garble_next: false,
            delay_next: Duration::ZERO,
            now: at,
            input_free: at,
            processed: 0,
            step_scale: [1.0, 1.0],
            eeprom_writes: 0,
            motion: None,
        };
        core.power_up(at);
        core
    }

    /// The motion model (for ground truth and tests).
    pub fn ptu(&self) -> &SimPtu {
        &self.ptu
    }

    pub fn commands_processed(&self) -> u64 {
        self.processed
    }

    /// From now on, keeps a copy of the motion model after every change
    /// (the first copy is the model as it is now).
    pub fn record_motion(&mut self) {
        self.motion = Some(vec![self.ptu.clone()]);
    }

    /// The copies kept since the last call, in time order (each at its own
    /// `SimPtu::time`); empty unless [`EmulatorCore::record_motion`] was called.
    pub fn take_motion(&mut self) -> Vec<SimPtu> {
        self.motion.as_mut().map(std::mem::take).unwrap_or_default()
    }

    fn note_motion(&mut self) {
        if let Some(motion) = &mut self.motion {
            motion.push(self.ptu.clone());
        }
    }

    fn power_up(&mut self, at: Duration) {
        self.power_up_homing(at, Duration::from_secs_f64(self.settings.homing_s));
    }

    /// Power-up with a homing of `homing`: the saved settings are loaded.
    fn power_up_homing(&mut self, at: Duration, homing: Duration) {
        self.ptu = SimPtu::new(&self.settings.unit).with_true_motion(self.settings.true_motion);
        let unit = &self.settings.unit;
        let bounds = (
            i32::try_from(unit.max_speed_pos_s).unwrap_or(i32::MAX),
            i32::try_from(unit.min_speed_pos_s).unwrap_or(i32::MAX),
        );
        self.speed_bounds = [bounds; 2];
        self.ptu.advance_to(at);
        self.note_motion();
        self.modes = Modes {
            echo: self.settings.echo_at_power_up,
            verbose: self.settings.verbose_at_power_up,
            velocity_control: false,
            slaved: false,
            limits_enforced: true,
        };
        self.typed.clear();
        self.pending.clear();
        self.binary_partial = None;
        self.held.clear();
        self.out.clear();
        let banner = format!("\r\n{}\r\n", self.settings.version);
        self.emit(at, banner.as_bytes());
        let until = at + homing;
        self.busy = Some(Busy::Homing {
            until,
            reply: false,
        });
        self.ready_at = until;
    }

    /// Bytes the host starts sending at time `t`; each takes one byte time
    /// on the wire, so the last arrives `bytes.len()` byte times later.
    pub(crate) fn receive(&mut self, t: Duration, bytes: &[u8]) {
        self.advance(t);
        if self.off.is_some() || matches!(self.busy, Some(Busy::Homing { .. })) {
            return; // the unit does not listen while it homes
        }
        let byte_time = self.settings.byte_time();
        for &byte in bytes {
            let t = self.input_free.max(t) + byte_time;
            self.input_free = t;
            if self.take_binary(t, byte) {
                continue;
            }
            if self.modes.echo {
                self.emit(t, &[byte]);
            }
            match byte {
                b' ' | b'\r' | b'\n' if !self.typed.is_empty() => {
                    let text = String::from_utf8_lossy(&self.typed).into_owned();
                    self.typed.clear();
                    self.pending.push_back((t, Input::Ascii(text)));
                }
                b' ' | b'\r' | b'\n' => {}
                _ if self.typed.len() < 64 => self.typed.push(byte),
                _ => {} // an overlong command is cut off, as a real buffer would
            }
        }
        self.advance(t);
    }

    /// Takes `byte` (arrived at `t`) as part of a binary command if it is
    /// one; false if it is for the ASCII parser.
    fn take_binary(&mut self, t: Duration, byte: u8) -> bool {
        let timeout = self.settings.binary_partial_timeout;
        if let Some((opcode, mut args, last)) = self.binary_partial.take() {
            if t.saturating_sub(last) <= timeout {
                args.push(byte);
                if Some(args.len()) == argument_len(opcode) {
                    let command = BinaryCommand::decode(opcode, &args);
                    self.pending.push_back((t, Input::Binary(command)));
                } else {
                    self.binary_partial = Some((opcode, args, t));
                }
                return true;
            }
            // Too late: the half-received command is dropped.
        }
        if !self.settings.binary || byte < 128 || !self.typed.is_empty() {
            return false;
        }
        match argument_len(byte) {
            Some(0) => {
                let command = BinaryCommand::decode(byte, &[]);
                self.pending.push_back((t, Input::Binary(command)));
            }
            Some(_) => self.binary_partial = Some((byte, Vec::new(), t)),
            None => self
                .pending
                .push_back((t, Input::Binary(Err(DecodeError::UnknownOpcode(byte))))),
        }
        true
    }

    pub(crate) fn inject(&mut self, t: Duration, fault: Fault) {
        self.advance(t);
        match fault {
            Fault::DropBytes(n) => self.drop_bytes += n,
            Fault::GarbleNextReply => self.garble_next = true,
            Fault::LimitEvent(axis) => {
                let text = if axis == Axis::Pan {
                    "!P\r\n"
                } else {
                    "!T\r\n"
                };
                self.emit(t, text.as_bytes());
            }
            Fault::DelayNextReply(delay) => self.delay_next += delay,
            Fault::PowerCycle => self.power_up(t),
            Fault::EventByte(byte) => self.emit(t, &[byte]),
            Fault::EventInNextReply { byte, after } => {
                self.event_in_next_reply = Some((byte, after));
            }
            Fault::InsertInNextReply { bytes, after } => {
                self.insert_in_next_reply = Some((bytes, after));
            }
            Fault::DropInNextReply { at, n } => self.drop_in_next_reply = Some((at, n)),
            Fault::PowerOff { off, homing } => {
                // What was on the wire is lost with the power; the motion stops.
                self.out.clear();
                self.pending.clear();
                self.typed.clear();
                self.binary_partial = None;
                self.busy = None;
                self.ptu.axis_mut(Axis::Pan).halt();
                self.ptu.axis_mut(Axis::Tilt).halt();
                self.off = Some((t + off, homing));
            }
        }
    }

    /// Output bytes that have left the unit by time `t`.
    pub(crate) fn take_output(&mut self, t: Duration) -> Vec<u8> {
        self.advance(t);
        let mut bytes = Vec::new();
        while self.out.front().is_some_and(|&(at, _)| at <= t) {
            if let Some((_, byte)) = self.out.pop_front() {
                bytes.push(byte);
            }
        }
        bytes
    }

    /// When something next happens without new input: a byte leaves, or a
    /// pending command or wait ends. `None` when idle.
    pub(crate) fn next_event(&self) -> Option<Duration> {
        let output = self.out.front().map(|&(at, _)| at);
        if let Some((on, _)) = self.off {
            return Some(on);
        }
        let work = match self.busy {
            Some(Busy::Homing { until, .. }) => Some(until),
            Some(Busy::Awaiting) => Some(self.now + Duration::from_millis(1)),
            None => self.pending.front().map(|&(at, _)| at.max(self.ready_at)),
        };
        match (output, work) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// Runs the unit up to time `t`.
    pub(crate) fn advance(&mut self, t: Duration) {
        if let Some((on, homing)) = self.off {
            if on > t {
                self.ptu.advance_to(t);
                self.now = self.now.max(t);
                return;
            }
            self.off = None;
            self.ptu.advance_to(on);
            self.power_up_homing(on, homing);
        }
        loop {
            match self.busy {
                Some(Busy::Homing { until, reply }) if until <= t => {
                    self.ptu.advance_to(until);
                    // Homing finds the axes' zero; the registers (`PA`,
                    // `PB`, the move speed) stay as they were set.
                    let kept = [Axis::Pan, Axis::Tilt].map(|a| *self.ptu.axis(a).limits());
                    self.ptu = SimPtu::new(&self.settings.unit)
                        .with_true_motion(self.settings.true_motion);
                    for (axis, limits) in [Axis::Pan, Axis::Tilt].into_iter().zip(kept) {
                        let simulated = self.ptu.axis_mut(axis);
                        simulated.set_max_speed(limits.max_speed_pos_s);
                        simulated.set_base_speed(limits.base_speed_pos_s);
                        simulated.set_accel(limits.accel_pos_s2);
                    }
                    self.ptu.advance_to(until);
                    self.note_motion();
                    self.busy = None;
                    self.ready_at = self.ready_at.max(until);
                    // Homing runs into both limits of both axes.
                    let text = if reply {
                        "!T!T!P!P*\r\n"
                    } else {
                        "!T!T!P!P\r\n"
                    };
                    self.reply(until, text);
                }
                Some(Busy::Homing { .. }) => break,
                Some(Busy::Awaiting) => {
                    if !self.finish_await(t) {
                        break;
                    }
                }
                None => {
                    let Some(&(arrived, _)) = self.pending.front() else {
                        break;
                    };
                    let start = arrived.max(self.ready_at);
                    if start > t {
                        break;
                    }
                    let Some((_, input)) = self.pending.pop_front() else {
                        break;
                    };
                    self.ptu.advance_to(start);
                    let per_s = match input {
                        Input::Ascii(_) => self.settings.commands_per_s,
                        Input::Binary(_) => self.settings.binary_commands_per_s,
                    };
                    self.ready_at = start + Duration::from_secs_f64(1.0 / per_s);
                    self.processed += 1;
                    match input {
                        Input::Ascii(text) => self.execute(start, &text),
                        Input::Binary(command) => self.execute_binary(start, command),
                    }
                    self.note_motion();
                }
            }
        }
        self.ptu.advance_to(t);
        self.now = self.now.max(t);
    }

    /// Ends an await once the motion has stopped; true if it ended by `t`.
    fn finish_await(&mut self, t: Duration) -> bool {
        let mut at = self.ptu.time();
        while at <= t {
            self.ptu.advance_to(at);
            if !self.ptu.is_moving() {
                self.busy = None;
                self.ready_at = self.ready_at.max(at);
                self.reply(at, "*\r\n");
                return true;
            }
            at += Duration::from_millis(1);
        }
        false
    }

    fn execute(&mut self, at: Duration, text: &str) {
        let Some(command) = Command::parse(text) else {
            self.error(at, &UnitError::IllegalCommand);
            return;
        };
        match command {
            Command::Unit(unit) => self.unit_command(at, unit),
            Command::Query(axis, item) => self.query(at, axis, item),
            Command::Set(axis, item, value) => self.set(at, axis, item, value),
            Command::StepMode(axis, mode) => {
                // The resolution it reports changes; the motion model keeps
                // the configured scale (the daemon never changes step modes).
                self.step_scale[usize::from(axis == Axis::Tilt)] = mode.relative_to_half();
                self.reply(at, "*\r\n");
            }
            Command::Baud { rate, .. } => {
                // Answered at the old rate, then the line switches.
                self.reply(at, "*\r\n");
                if rate > 0 {
                    self.settings.baud = rate;
                }
            }
        }
    }

    fn unit_command(&mut self, at: Duration, command: UnitCommand) {
        let modes = &mut self.modes;
        let answer: Option<String> = match command {
            UnitCommand::EchoDisable => {
                modes.echo = false;
                None
            }
            UnitCommand::EchoEnable => {
                modes.echo = true;
                None
            }
            UnitCommand::FeedbackTerse => {
                modes.verbose = false;
                None
            }
            UnitCommand::FeedbackVerbose => {
                modes.verbose = true;
                None
            }
            UnitCommand::ControlIndependent => {
                modes.velocity_control = false;
                // An axis still driven by a speed halts (the manual does
                // not say; see ptu::motion::unit).
                self.ptu.set_velocity_mode(false);
                None
            }
            UnitCommand::ControlVelocity => {
                modes.velocity_control = true;
                self.ptu.set_velocity_mode(true);
                None
            }
            UnitCommand::Immediate => {
                modes.slaved = false;
                None
            }
            UnitCommand::Slaved => {
                modes.slaved = true;
                None
            }
            UnitCommand::LimitsEnable => {
                modes.limits_enforced = true;
                None
            }
            UnitCommand::LimitsDisable => {
                modes.limits_enforced = false;
                None
            }
            UnitCommand::EchoQuery => Some(flag(self.modes.echo, "ECHOING", "NOT ECHOING").into()),
            UnitCommand::FeedbackQuery => Some(flag(self.modes.verbose, "VERBOSE", "TERSE").into()),
            UnitCommand::ControlQuery => {
                Some(flag(self.modes.velocity_control, "PURE VELOCITY", "INDEPENDENT").into())
            }
            UnitCommand::LimitsQuery => {
                Some(flag(self.modes.limits_enforced, "ENABLED", "DISABLED").into())
            }
            UnitCommand::Version => Some(self.settings.version.clone()),
            UnitCommand::Health => Some(format!(
                "Input {:.0} VDC @ {:.0} degF",
                self.settings.supply_v, self.settings.temperature_f
            )),
            UnitCommand::Halt => {
                self.ptu.axis_mut(Axis::Pan).halt();
                self.ptu.axis_mut(Axis::Tilt).halt();
                None
            }
            UnitCommand::HaltPan => {
                self.ptu.axis_mut(Axis::Pan).halt();
                None
            }
            UnitCommand::HaltTilt => {
                self.ptu.axis_mut(Axis::Tilt).halt();
                None
            }
            UnitCommand::Await => {
                for (axis, position) in std::mem::take(&mut self.held) {
                    // Held commands were checked when they arrived.
                    let _ = self.ptu.axis_mut(axis).set_target(position);
                }
                self.busy = Some(Busy::Awaiting);
                return;
            }
            UnitCommand::SaveDefaults => {
                self.eeprom_writes += 1;
                None
            }
            UnitCommand::RestoreDefaults | UnitCommand::FactoryDefaults => {
                let unit = self.settings.unit.clone();
                for axis in [Axis::Pan, Axis::Tilt] {
                    let simulated = self.ptu.axis_mut(axis);
                    simulated.set_max_speed(f64::from(unit.max_speed_pos_s));
                    simulated.set_base_speed(f64::from(unit.base_speed_pos_s));
                    simulated.set_accel(f64::from(unit.accel_pos_s2));
                }
                None
            }
            UnitCommand::Reset => {
                let until = at + Duration::from_secs_f64(self.settings.homing_s);
                self.busy = Some(Busy::Homing { until, reply: true });
                self.ready_at = until;
                return;
            }
        };
        match answer {
            Some(value) => self.reply(at, &format!("* {value}\r\n")),
            None => self.reply(at, "*\r\n"),
        }
    }

    fn query(&mut self, at: Duration, axis: Axis, item: AxisItem) {
        let unit = &self.settings.unit;
        let simulated = self.ptu.axis(axis);
        let limits = simulated.limits();
        let (min, max) = unit.limits_pos(axis);
        let value = match item {
            AxisItem::Position => simulated.position().to_string(),
            AxisItem::Offset => simulated.target_position().to_string(),
            AxisItem::Speed => match simulated.commanded_velocity() {
                Some(v) => (v.round() as i64).to_string(),
                None => (limits.max_speed_pos_s.round() as i64).to_string(),
            },
            AxisItem::CurrentSpeed => (simulated.speed().round() as i64).to_string(),
            AxisItem::Acceleration => (limits.accel_pos_s2.round() as i64).to_string(),
            AxisItem::BaseSpeed => (limits.base_speed_pos_s.round() as i64).to_string(),
            AxisItem::UpperSpeed => self.speed_bounds[usize::from(axis == Axis::Tilt)]
                .0
                .to_string(),
            AxisItem::LowerSpeed => self.speed_bounds[usize::from(axis == Axis::Tilt)]
                .1
                .to_string(),
            AxisItem::MinPosition => min.to_string(),
            AxisItem::MaxPosition => max.to_string(),
            AxisItem::Resolution => format!(
                "{:.4}",
                unit.resolution_arcsec * self.step_scale[usize::from(axis == Axis::Tilt)]
            ),
        };
        let text = if self.modes.verbose {
            format!("* {} is {value}\r\n", describe(item, axis))
        } else {
            format!("* {value}\r\n")
        };
        self.reply(at, &text);
    }

    fn set(&mut self, at: Duration, axis: Axis, item: AxisItem, value: i32) {
        match self.check_set(axis, item, value) {
            Err(error) => self.error(at, &error),
            Ok(()) => {
                self.apply_set(axis, item, value);
                self.reply(at, "*\r\n");
            }
        }
    }

    fn check_set(&self, axis: Axis, item: AxisItem, value: i32) -> Result<(), UnitError> {
        let unit = &self.settings.unit;
        let (min, max) = unit.limits_pos(axis);
        let position = match item {
            AxisItem::Position => Some(value),
            AxisItem::Offset => Some(self.ptu.axis(axis).target_position().saturating_add(value)),
            _ => None,
        };
        if let Some(p) = position {
            if self.modes.limits_enforced && p > max {
                return Err(UnitError::PositionAboveMax { axis, limit: max });
            }
            if self.modes.limits_enforced && p < min {
                return Err(UnitError::PositionBelowMin { axis, limit: min });
            }
        }
        let (upper, lower) = self.speed_bounds[usize::from(axis == Axis::Tilt)];
        let hardware = &self.settings;
        let hardware_max = i32::try_from(hardware.hardware_max_speed_pos_s).unwrap_or(i32::MAX);
        let hardware_min = i32::try_from(hardware.hardware_min_speed_pos_s).unwrap_or(i32::MAX);
        match item {
            AxisItem::UpperSpeed if value > hardware_max => {
                return Err(UnitError::SpeedAboveMax {
                    axis,
                    limit: hardware_max,
                });
            }
            AxisItem::LowerSpeed if value < hardware_min => {
                return Err(UnitError::SpeedBelowMin {
                    limit: hardware_min,
                });
            }
            AxisItem::UpperSpeed | AxisItem::LowerSpeed | AxisItem::BaseSpeed
                if value < 0 || value > hardware_max =>
            {
                return Err(UnitError::Other(format!(
                    "{} speed must lie in 0..{hardware_max} positions/sec",
                    axis_word(axis)
                )));
            }
            AxisItem::Acceleration
                if value <= 0
                    || i64::from(value) > i64::from(hardware.hardware_max_accel_pos_s2) =>
            {
                return Err(UnitError::Other(format!(
                    "{} acceleration must lie in 1..{} positions/sec^2",
                    axis_word(axis),
                    hardware.hardware_max_accel_pos_s2
                )));
            }
            _ => {}
        }
        if item == AxisItem::Speed {
            if value.unsigned_abs() > upper as u32 {
                return Err(UnitError::SpeedAboveMax { axis, limit: upper });
            }
            // Speed 0 is valid in pure velocity mode: it stops the axis.
            let zero_ok = self.modes.velocity_control && value == 0;
            if !zero_ok && (value.unsigned_abs() as i32) < lower {
                return Err(UnitError::SpeedBelowMin { limit: lower });
            }
            if !self.modes.velocity_control && value < 0 {
                return Err(UnitError::Other(
                    "Negative speed is only allowed in pure velocity mode".into(),
                ));
            }
        }
        Ok(())
    }

    fn apply_set(&mut self, axis: Axis, item: AxisItem, value: i32) {
        let velocity_control = self.modes.velocity_control;
        let slaved = self.modes.slaved;
        let target = self.ptu.axis(axis).target_position().saturating_add(value);
        let simulated = self.ptu.axis_mut(axis);
        let v = f64::from(value);
        match item {
            AxisItem::Position | AxisItem::Offset => {
                let goal = if item == AxisItem::Position {
                    value
                } else {
                    target
                };
                if slaved {
                    self.held.push((axis, goal));
                } else {
                    // Checked against this axis' limits in check_set.
                    let _ = simulated.set_target(goal);
                }
            }
            AxisItem::Speed if velocity_control => simulated.set_velocity(v),
            AxisItem::Speed => simulated.set_max_speed(v),
            AxisItem::Acceleration => simulated.set_accel(v.max(1.0)),
            AxisItem::BaseSpeed => simulated.set_base_speed(v.max(0.0)),
            AxisItem::UpperSpeed => self.speed_bounds[usize::from(axis == Axis::Tilt)].0 = value,
            AxisItem::LowerSpeed => self.speed_bounds[usize::from(axis == Axis::Tilt)].1 = value,
            AxisItem::CurrentSpeed
            | AxisItem::MinPosition
            | AxisItem::MaxPosition
            | AxisItem::Resolution => {}
        }
    }

    fn execute_binary(&mut self, at: Duration, command: Result<BinaryCommand, DecodeError>) {
        let status = |s: Status| vec![s.byte()];
        let reply = match command {
            Err(DecodeError::Checksum { .. }) => status(Status::ChecksumError),
            Err(_) => status(Status::IllegalCommand),
            Ok(command) => match self.binary_command(command) {
                Ok(bytes) => bytes,
                Err(s) => status(s),
            },
        };
        self.binary_reply(at, reply);
    }

    /// Runs a binary command: its reply bytes, or the status of a refusal.
    fn binary_command(&mut self, command: BinaryCommand) -> Result<Vec<u8>, Status> {
        let ok = vec![Status::Ok.byte()];
        let check = |core: &EmulatorCore, axis, item, value: i16| {
            core.check_set(axis, item, i32::from(value))
                .map_err(|_| match item {
                    AxisItem::Position => Status::BadPosition,
                    _ => Status::BadSpeed,
                })
        };
        let word = |v: f64| (v.round().clamp(-32768.0, 32767.0) as i16).to_be_bytes();
        match command {
            BinaryCommand::Position(axis, p) => {
                check(self, axis, AxisItem::Position, p)?;
                self.apply_set(axis, AxisItem::Position, i32::from(p));
            }
            BinaryCommand::Speed(axis, v) => {
                check(self, axis, AxisItem::Speed, v)?;
                self.apply_set(axis, AxisItem::Speed, i32::from(v));
            }
            BinaryCommand::QueryPosition(axis) => {
                return Ok(word(f64::from(self.ptu.axis(axis).position())).to_vec());
            }
            BinaryCommand::Halt => {
                self.ptu.axis_mut(Axis::Pan).halt();
                self.ptu.axis_mut(Axis::Tilt).halt();
            }
            BinaryCommand::Version => {
                return Ok(format!("{}\r\n", self.settings.version).into_bytes());
            }
            BinaryCommand::Independent => {
                self.modes.velocity_control = false;
                self.ptu.set_velocity_mode(false);
            }
            BinaryCommand::PureVelocity => {
                self.modes.velocity_control = true;
                self.ptu.set_velocity_mode(true);
            }
            BinaryCommand::PositionsAndSpeeds {
                pan_pos,
                tilt_pos,
                pan_speed,
                tilt_speed,
            } => {
                for (axis, p, v) in [
                    (Axis::Pan, pan_pos, pan_speed),
                    (Axis::Tilt, tilt_pos, tilt_speed),
                ] {
                    check(self, axis, AxisItem::Position, p)?;
                    check(self, axis, AxisItem::Speed, v)?;
                }
                for (axis, p, v) in [
                    (Axis::Pan, pan_pos, pan_speed),
                    (Axis::Tilt, tilt_pos, tilt_speed),
                ] {
                    self.apply_set(axis, AxisItem::Speed, i32::from(v));
                    self.apply_set(axis, AxisItem::Position, i32::from(p));
                }
            }
            BinaryCommand::QueryPositionsAndSpeeds => {
                let (pan, tilt) = (self.ptu.axis(Axis::Pan), self.ptu.axis(Axis::Tilt));
                return Ok([
                    word(f64::from(pan.position())),
                    word(f64::from(tilt.position())),
                    word(pan.speed()),
                    word(tilt.speed()),
                ]
                .concat());
            }
            BinaryCommand::Speeds { pan, tilt } => {
                if !self.modes.velocity_control {
                    return Err(Status::IllegalParameters);
                }
                check(self, Axis::Pan, AxisItem::Speed, pan)?;
                check(self, Axis::Tilt, AxisItem::Speed, tilt)?;
                self.apply_set(Axis::Pan, AxisItem::Speed, i32::from(pan));
                self.apply_set(Axis::Tilt, AxisItem::Speed, i32::from(tilt));
            }
        }
        Ok(ok)
    }

    fn error(&mut self, at: Duration, error: &UnitError) {
        self.reply(at, &format!("! {error}\r\n"));
    }

    /// A reply: subject to the injected delay and garbling.
    fn reply(&mut self, at: Duration, text: &str) {
        self.reply_bytes(at, text.as_bytes().to_vec());
    }

    /// A binary reply: as [`EmulatorCore::reply`], with the injected event byte inside.
    fn binary_reply(&mut self, at: Duration, mut bytes: Vec<u8>) {
        if let Some((byte, after)) = self.event_in_next_reply.take() {
            bytes.insert(after.min(bytes.len()), byte);
        }
        self.reply_bytes(at, bytes);
    }

    fn reply_bytes(&mut self, at: Duration, mut bytes: Vec<u8>) {
        if let Some((inserted, after)) = self.insert_in_next_reply.take() {
            let at = after.min(bytes.len());
            bytes.splice(at..at, inserted.iter().copied());
        }
        if let Some((at, n)) = self.drop_in_next_reply.take() {
            let from = at.min(bytes.len());
            let to = at.saturating_add(n).min(bytes.len());
            bytes.drain(from..to);
        }
        let at = at + std::mem::take(&mut self.delay_next);
        if std::mem::take(&mut self.garble_next) {
            if let Some(first) = bytes.first_mut() {
                *first ^= 0x55;
            }
        }
        self.emit(at, &bytes);
    }

    /// Queues bytes on the wire from `at`, one byte time each.
    fn emit(&mut self, at: Duration, bytes: &[u8]) {
        let byte_time = self.settings.byte_time();
        let mut t = self.out.back().map_or(at, |&(last, _)| last.max(at));
        for &byte in bytes {
            t += byte_time;
            if self.drop_bytes > 0 {
                self.drop_bytes -= 1;
                continue;
            }
            self.out.push_back((t, byte));
        }
    }
}

fn flag(on: bool, yes: &'static str, no: &'static str) -> &'static str {
    if on { yes } else { no }
}

/// The verbose wording of a query reply ("Current pan position is 1234").
fn describe(item: AxisItem, axis: Axis) -> String {
    let axis = axis_word(axis).to_lowercase();
    match item {
        AxisItem::Position => format!("Current {axis} position"),
        AxisItem::Offset => format!("Target {axis} position"),
        AxisItem::Speed => format!("Desired {axis} speed"),
        AxisItem::CurrentSpeed => format!("Current {axis} speed"),
        AxisItem::Acceleration => format!("{axis} acceleration"),
        AxisItem::BaseSpeed => format!("{axis} base speed"),
        AxisItem::UpperSpeed => format!("{axis} upper speed limit"),
        AxisItem::LowerSpeed => format!("{axis} lower speed limit"),
        AxisItem::MinPosition => format!("Minimum {axis} position"),
        AxisItem::MaxPosition => format!("Maximum {axis} position"),
        AxisItem::Resolution => format!("{axis} resolution"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn settings() -> EmulatorSettings {
        let unit = Config::embedded_default().unwrap().sides[0].ptu.clone();
        EmulatorSettings {
            homing_s: 1.0,
            ..EmulatorSettings::d46(unit)
        }
    }

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    /// Sends `text` at `at` and returns everything output until `until`.
    fn exchange(core: &mut EmulatorCore, at: Duration, text: &str, until: Duration) -> String {
        core.receive(at, text.as_bytes());
        String::from_utf8_lossy(&core.take_output(until)).into_owned()
    }

    fn ready() -> EmulatorCore {
        let mut core = EmulatorCore::new(settings(), Duration::ZERO);
        let boot = String::from_utf8_lossy(&core.take_output(ms(1100))).into_owned();
        assert!(boot.contains("Pan-Tilt Controller"), "{boot}");
        assert!(boot.ends_with("!T!T!P!P\r\n"), "{boot}");
        core
    }

    #[test]
    fn input_during_homing_is_ignored() {
        let mut core = EmulatorCore::new(settings(), Duration::ZERO);
        let out = exchange(&mut core, ms(100), "PP ", ms(900));
        assert!(!out.contains('*'));
        assert_eq!(core.commands_processed(), 0);
    }

    #[test]
    fn echo_then_terse_and_verbose_replies() {
        let mut core = ready();
        // Echo is on at power-up: the command comes back before the reply.
        let out = exchange(&mut core, ms(1200), "PP ", ms(1300));
        assert_eq!(out, "PP * Current pan position is 0\r\n");
        let out = exchange(&mut core, ms(1400), "ED ", ms(1500));
        assert_eq!(out, "ED *\r\n");
        let out = exchange(&mut core, ms(1600), "FT ", ms(1700));
        assert_eq!(out, "*\r\n");
        let out = exchange(&mut core, ms(1800), "PR ", ms(1900));
        assert_eq!(out, "* 185.1428\r\n");
    }

    #[test]
    fn limits_are_enforced_with_the_manuals_messages() {
        let mut core = ready();
        exchange(&mut core, ms(1200), "ED FT ", ms(1500));
        assert_eq!(
            exchange(&mut core, ms(1600), "PP3200 ", ms(1700)),
            "! Maximum allowable Pan position is 3090\r\n"
        );
        assert_eq!(
            exchange(&mut core, ms(1800), "TP-908 ", ms(1900)),
            "! Minimum allowable Tilt position is -907\r\n"
        );
        assert_eq!(
            exchange(&mut core, ms(2000), "PS3300 ", ms(2100)),
            "! Pan speed cannot exceed 2902 positions/sec\r\n"
        );
        assert_eq!(
            exchange(&mut core, ms(2200), "PS20 ", ms(2300)),
            "! Motor speed cannot be less than 31 pos/sec\r\n"
        );
        assert_eq!(
            exchange(&mut core, ms(2400), "XYZ ", ms(2500)),
            "! Illegal command\r\n"
        );
        // With limits disabled the same target is accepted.
        exchange(&mut core, ms(2600), "LD ", ms(2700));
        assert_eq!(exchange(&mut core, ms(2800), "PP3200 ", ms(2900)), "*\r\n");
    }

    #[test]
    fn commands_are_rate_limited_and_bytes_take_their_time() {
        let mut core = ready();
        exchange(&mut core, ms(1200), "ED FT ", ms(1500));
        // Ten queries at once: processed at 10 per second.
        core.receive(ms(2000), "PP ".repeat(10).as_bytes());
        let early = core.take_output(ms(2400));
        let replies = early.iter().filter(|&&b| b == b'*').count();
        assert!((4..=5).contains(&replies), "{replies} replies in 400 ms");
        // At 9600 baud a byte takes 1.04 ms: "PP " arrives at 3.1 ms, then
        // "* 0\r\n" leaves at 4.2, 5.2, 6.2, 7.3 and 8.3 ms.
        let mut single = ready();
        exchange(&mut single, ms(1200), "ED FT ", ms(1500));
        single.receive(ms(2000), b"PP ");
        assert_eq!(single.take_output(ms(2004)), b"");
        assert_eq!(single.take_output(ms(2006)), b"* ");
        assert_eq!(single.take_output(ms(2009)), b"0\r\n");
    }

    #[test]
    fn await_replies_when_the_motion_ends() {
        let mut core = ready();
        exchange(&mut core, ms(1200), "ED FT ", ms(1500));
        exchange(&mut core, ms(1600), "PP2000 ", ms(1700));
        core.receive(ms(1800), b"A ");
        assert!(!String::from_utf8_lossy(&core.take_output(ms(2000))).contains('*'));
        let out = String::from_utf8_lossy(&core.take_output(ms(5000))).into_owned();
        assert_eq!(out, "*\r\n");
        assert_eq!(core.ptu().axis(Axis::Pan).position(), 2000);
    }

    #[test]
    fn slaved_commands_wait_for_await() {
        let mut core = ready();
        exchange(&mut core, ms(1200), "ED FT S ", ms(1500));
        exchange(&mut core, ms(1600), "PP1000 ", ms(1700));
        core.advance(ms(2500));
        assert_eq!(core.ptu().axis(Axis::Pan).position(), 0);
        exchange(&mut core, ms(2600), "A ", ms(5000));
        assert_eq!(core.ptu().axis(Axis::Pan).position(), 1000);
    }

    #[test]
    fn velocity_mode_takes_signed_speeds_and_zero() {
        let mut core = ready();
        exchange(&mut core, ms(1200), "ED FT CV ", ms(1500));
        assert_eq!(exchange(&mut core, ms(1600), "PS-500 ", ms(1700)), "*\r\n");
        core.advance(ms(2700));
        let position = core.ptu().axis(Axis::Pan).position();
        assert!((-560..=-440).contains(&position), "{position}");
        assert_eq!(exchange(&mut core, ms(2800), "PS0 ", ms(2900)), "*\r\n");
    }

    #[test]
    fn velocity_mode_ramps_at_the_acceleration_stops_at_the_limit_and_ci_halts() {
        let mut core = ready();
        exchange(&mut core, ms(1200), "ED FT CV ", ms(1500));
        assert_eq!(exchange(&mut core, ms(1600), "PS2500 ", ms(1700)), "*\r\n");
        // Base speed 1000 at once, then the default 2000 pos/s^2: 1500 pos/s
        // 0.25 s later. The command is processed when its 7 bytes have
        // arrived, 7.3 ms on.
        let start = ms(1607);
        core.advance(start + ms(250));
        let speed = core.ptu().axis(Axis::Pan).speed();
        assert!((speed - 1500.0).abs() < 30.0, "{speed}");
        core.advance(ms(6000));
        assert_eq!(core.ptu().axis(Axis::Pan).position(), 3090);
        assert_eq!(core.ptu().axis(Axis::Pan).speed(), 0.0);
        // Back out, then CI: the axis still driven by a speed halts.
        assert_eq!(exchange(&mut core, ms(6100), "PS-600 ", ms(6200)), "*\r\n");
        core.advance(ms(6700));
        assert_eq!(exchange(&mut core, ms(6700), "CI ", ms(6800)), "*\r\n");
        core.advance(ms(8000));
        let stopped = core.ptu().axis(Axis::Pan).position();
        core.advance(ms(9000));
        assert_eq!(core.ptu().axis(Axis::Pan).position(), stopped);
        assert!((2700..3090).contains(&stopped), "{stopped}");
        assert_eq!(
            exchange(&mut core, ms(9100), "C ", ms(9200)),
            "* INDEPENDENT\r\n"
        );
    }

    /// Sends binary `bytes` at `at` and returns everything output until `until`.
    fn binary(core: &mut EmulatorCore, at: Duration, bytes: &[u8], until: Duration) -> Vec<u8> {
        core.receive(at, bytes);
        core.take_output(until)
    }

    #[test]
    fn binary_and_ascii_share_the_link() {
        use crate::ptu::binary::command::BinaryCommand as B;
        let mut core = ready();
        exchange(&mut core, ms(1200), "ED FT ", ms(1500));
        let pan = B::QueryPosition(Axis::Pan).encode();
        assert_eq!(binary(&mut core, ms(1600), &pan, ms(1700)), vec![0, 0]);
        assert_eq!(exchange(&mut core, ms(1800), "PP ", ms(1900)), "* 0\r\n");
        // 234 before CV is refused: illegal parameters.
        let speeds = B::Speeds {
            pan: 300,
            tilt: -300,
        }
        .encode();
        assert_eq!(binary(&mut core, ms(2000), &speeds, ms(2100)), vec![13]);
        assert_eq!(binary(&mut core, ms(2200), &[205], ms(2300)), vec![0]);
        assert_eq!(
            exchange(&mut core, ms(2400), "C ", ms(2500)),
            "* PURE VELOCITY\r\n"
        );
        assert_eq!(binary(&mut core, ms(2600), &speeds, ms(2700)), vec![0]);
        let mut bad = speeds.clone();
        bad[5] ^= 1;
        assert_eq!(binary(&mut core, ms(2800), &bad, ms(2900)), vec![20]);
        // 223: positions and current speeds; pan ran at 300 pos/s for ~0.3 s.
        let all = binary(&mut core, ms(3000), &[223], ms(3100));
        let word = |i: usize| i16::from_be_bytes([all[2 * i], all[2 * i + 1]]);
        assert_eq!(all.len(), 8);
        assert!((80..=130).contains(&word(0)), "{}", word(0));
        assert_eq!(word(1), -word(0));
        assert_eq!((word(2), word(3)), (300, -300));
        assert_eq!(binary(&mut core, ms(3200), &[204], ms(3300)), vec![0]);
        let far = B::Position(Axis::Pan, 3200).encode();
        assert_eq!(binary(&mut core, ms(3400), &far, ms(3500)), vec![3]);
        let fast = B::Speed(Axis::Tilt, 3000).encode();
        assert_eq!(binary(&mut core, ms(3600), &fast, ms(3700)), vec![4]);
        let both = B::PositionsAndSpeeds {
            pan_pos: 1000,
            tilt_pos: -500,
            pan_speed: 2000,
            tilt_speed: 1500,
        }
        .encode();
        assert_eq!(binary(&mut core, ms(3800), &both, ms(3900)), vec![0]);
        core.advance(ms(6000));
        assert_eq!(core.ptu().axis(Axis::Pan).position(), 1000);
        assert_eq!(core.ptu().axis(Axis::Tilt).position(), -500);
        let tilt = B::QueryPosition(Axis::Tilt).encode();
        assert_eq!(
            binary(&mut core, ms(6000), &tilt, ms(6100)),
            (-500i16).to_be_bytes()
        );
        let to = B::Position(Axis::Tilt, 100).encode();
        assert_eq!(binary(&mut core, ms(6200), &to, ms(6300)), vec![0]);
        assert_eq!(binary(&mut core, ms(6400), &[168], ms(6500)), vec![0]);
        assert_eq!(binary(&mut core, ms(6600), &[250], ms(6700)), vec![2]);
        let version = binary(&mut core, ms(6800), &[196], ms(7000));
        assert!(String::from_utf8_lossy(&version).starts_with("Pan-Tilt Controller v2.12"));
    }

    #[test]
    fn binary_commands_are_processed_at_their_own_rate() {
        let mut core = ready();
        exchange(&mut core, ms(1200), "ED FT ", ms(1500));
        core.receive(ms(2000), &[145; 12]);
        let replies = core.take_output(ms(2330)).len() / 2;
        // 30 per second: the first at once, then one every 33 ms.
        assert!((10..=11).contains(&replies), "{replies} replies in 330 ms");
    }

    #[test]
    fn event_bytes_come_alone_and_inside_a_reply() {
        let mut core = ready();
        exchange(&mut core, ms(1200), "ED FT ", ms(1500));
        core.inject(ms(1600), Fault::EventByte(221));
        assert_eq!(core.take_output(ms(1700)), vec![221]);
        core.inject(
            ms(1800),
            Fault::EventInNextReply {
                byte: 220,
                after: 1,
            },
        );
        let all = binary(&mut core, ms(1800), &[223], ms(1900));
        assert_eq!(all, vec![0, 220, 0, 0, 0, 0, 0, 0, 0]);
    }

    #[test]
    fn a_unit_without_binary_takes_opcodes_for_noise_and_a_stalled_command_is_dropped() {
        let mut old = EmulatorCore::new(
            EmulatorSettings {
                binary: false,
                ..settings()
            },
            Duration::ZERO,
        );
        old.take_output(ms(1100));
        exchange(&mut old, ms(1200), "ED FT ", ms(1500));
        assert_eq!(
            String::from_utf8_lossy(&binary(&mut old, ms(1600), &[145, b' '], ms(1700))),
            "! Illegal command\r\n"
        );
        let mut core = ready();
        exchange(&mut core, ms(1200), "ED FT ", ms(1500));
        // Half a position command, then a pause: it is dropped, and ASCII goes on.
        assert!(binary(&mut core, ms(1600), &[129, 0x01], ms(1700)).is_empty());
        assert_eq!(exchange(&mut core, ms(1800), "PP ", ms(1900)), "* 0\r\n");
        core.advance(ms(3000));
        assert_eq!(core.ptu().axis(Axis::Pan).position(), 0);
    }

    #[test]
    fn reset_replies_after_homing() {
        let mut core = ready();
        exchange(&mut core, ms(1200), "ED FT ", ms(1500));
        core.receive(ms(1600), b"R ");
        assert!(core.take_output(ms(2500)).is_empty());
        assert_eq!(
            String::from_utf8_lossy(&core.take_output(ms(2700))),
            "!T!T!P!P*\r\n"
        );
    }

    #[test]
    fn step_modes_change_the_resolution_and_defaults_count_eeprom_writes() {
        let mut core = ready();
        exchange(&mut core, ms(1200), "ED FT ", ms(1500));
        assert_eq!(exchange(&mut core, ms(1600), "WPE ", ms(1700)), "*\r\n");
        assert_eq!(
            exchange(&mut core, ms(1800), "PR ", ms(1900)),
            "* 46.2857\r\n"
        );
        assert_eq!(
            exchange(&mut core, ms(2000), "TR ", ms(2100)),
            "* 185.1428\r\n"
        );
        assert_eq!(exchange(&mut core, ms(2200), "DS ", ms(2300)), "*\r\n");
        assert_eq!(core.eeprom_writes, 1);
        assert_eq!(exchange(&mut core, ms(2400), "DR ", ms(2500)), "*\r\n");
    }

    #[test]
    fn a_baud_change_answers_at_the_old_rate_then_switches() {
        let mut core = ready();
        exchange(&mut core, ms(1200), "ED FT ", ms(1500));
        assert_eq!(
            exchange(&mut core, ms(1600), "@(38400,0,F) ", ms(1700)),
            "*\r\n"
        );
        core.receive(ms(2000), b"PP ");
        // 3 + 5 bytes at 38400 baud: 2.1 ms.
        assert_eq!(core.take_output(ms(2003)), b"* 0\r\n");
    }

    #[test]
    fn faults_do_what_they_say() {
        let mut core = ready();
        exchange(&mut core, ms(1200), "ED FT ", ms(1500));
        core.inject(ms(1600), Fault::LimitEvent(Axis::Pan));
        assert_eq!(core.take_output(ms(1700)), b"!P\r\n");
        core.inject(ms(1800), Fault::DropBytes(2));
        assert_eq!(exchange(&mut core, ms(1800), "PP ", ms(1900)), "0\r\n");
        core.inject(ms(2000), Fault::DelayNextReply(ms(500)));
        assert_eq!(exchange(&mut core, ms(2000), "PP ", ms(2400)), "");
        assert_eq!(
            String::from_utf8_lossy(&core.take_output(ms(2600))),
            "* 0\r\n"
        );
        core.inject(ms(2700), Fault::PowerCycle);
        let out = String::from_utf8_lossy(&core.take_output(ms(3900))).into_owned();
        assert!(out.contains("Pan-Tilt Controller") && out.ends_with("!T!T!P!P\r\n"));
        // Echo and verbose are back at their power-up settings after homing.
        assert_eq!(
            exchange(&mut core, ms(4000), "PP ", ms(4100)),
            "PP * Current pan position is 0\r\n"
        );
    }

    #[test]
    fn inserted_bytes_silence_and_a_chosen_homing() {
        let mut core = ready();
        exchange(&mut core, ms(1200), "ED FT ", ms(1500));
        core.inject(
            ms(1600),
            Fault::InsertInNextReply {
                bytes: b"!P",
                after: 3,
            },
        );
        assert_eq!(exchange(&mut core, ms(1600), "PP ", ms(1800)), "* 0!P\r\n");
        // Off: the unit hears nothing and says nothing, then boots and homes
        // for the chosen time.
        core.inject(
            ms(2000),
            Fault::PowerOff {
                off: ms(3000),
                homing: ms(2000),
            },
        );
        assert_eq!(exchange(&mut core, ms(2100), "PP ", ms(4900)), "");
        let boot = String::from_utf8_lossy(&core.take_output(ms(5100))).into_owned();
        assert!(boot.contains("Pan-Tilt Controller"), "{boot}");
        assert_eq!(exchange(&mut core, ms(6000), "FT PP ", ms(6900)), "");
        let homed = String::from_utf8_lossy(&core.take_output(ms(7100))).into_owned();
        assert_eq!(homed, "!T!T!P!P\r\n");
    }

    #[test]
    fn speed_bounds_and_acceleration_are_registers_checked_against_the_hardware() {
        let mut core = ready();
        exchange(&mut core, ms(1200), "ED FT ", ms(1500));
        let unit = settings().unit;
        assert_eq!(
            exchange(&mut core, ms(1600), "PA ", ms(1800)),
            format!("* {}\r\n", unit.accel_pos_s2)
        );
        assert_eq!(exchange(&mut core, ms(1800), "PA2000 ", ms(2000)), "*\r\n");
        assert_eq!(exchange(&mut core, ms(2000), "PA ", ms(2200)), "* 2000\r\n");
        assert_eq!(core.ptu().axis(Axis::Pan).limits().accel_pos_s2, 2000.0);
        assert_eq!(
            exchange(&mut core, ms(2200), "PL20 ", ms(2400)),
            "! Motor speed cannot be less than 31 pos/sec\r\n"
        );
        assert_eq!(exchange(&mut core, ms(2400), "PU2000 ", ms(2600)), "*\r\n");
        assert_eq!(exchange(&mut core, ms(2600), "PU ", ms(2800)), "* 2000\r\n");
        // The new upper bound is enforced.
        assert_eq!(
            exchange(&mut core, ms(2800), "PS2500 ", ms(3000)),
            "! Pan speed cannot exceed 2000 positions/sec\r\n"
        );
        assert_eq!(
            exchange(&mut core, ms(3000), "PU3000 ", ms(3200)),
            "! Pan speed cannot exceed 2902 positions/sec\r\n"
        );
        // Tilt kept its own.
        assert_eq!(
            exchange(&mut core, ms(3200), "TU ", ms(3400)),
            format!("* {}\r\n", unit.max_speed_pos_s)
        );
    }
}
