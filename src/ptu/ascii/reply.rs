//! PTU-D46 ASCII replies: a byte-at-a-time parser with no I/O.
//!
//! Replies end in CR LF in practice; the parser reads up to `\n` and ignores
//! `\r`. A line holds, in order:
//! - possibly the echo of what was typed (echo enabled) or line noise,
//! - possibly asynchronous limit events `!P` / `!T` (pan / tilt limit hit),
//!   which can come at any time, also glued to a reply (`!T!T!P!P*` after a
//!   reset),
//! - the reply itself: `*` (success), `* <value>` (a query, terse or verbose),
//!   `! <message>` (failure).
//!
//! A line with none of these (the power-up banner, noise) is [`LineReply::Other`].
//! It is an invariant that [`ReplyParser::push`] never fails and never holds
//! more than [`MAX_LINE`] bytes: a flood of garbage without a newline is cut
//! into `Other` lines instead of growing a buffer.

use crate::messages::Axis;
use crate::ptu::ascii::error::UnitError;

/// The longest line kept; beyond it the line is delivered as `Other`.
pub(crate) const MAX_LINE: usize = 256;

/// What one line from the unit said.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Line {
    /// Limit events found in the line, in order.
    pub(crate) events: Vec<Axis>,
    pub(crate) reply: LineReply,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) enum LineReply {
    /// `*` with the text after it (trimmed; empty for a bare `*`).
    Ok(String),
    /// `! <message>`.
    Error(UnitError),
    /// No reply in this line: banner, noise, or only events.
    Other(String),
}

#[derive(Debug, Clone, Default)]
pub(crate) struct ReplyParser {
    buffer: Vec<u8>,
}

impl ReplyParser {
    pub(crate) fn new() -> ReplyParser {
        ReplyParser::default()
    }

    /// Feeds one byte; returns a line when one is complete.
    pub(crate) fn push(&mut self, byte: u8) -> Option<Line> {
        match byte {
            b'\n' => Some(self.take_line()),
            b'\r' => None,
            _ => {
                self.buffer.push(byte);
                (self.buffer.len() >= MAX_LINE).then(|| self.take_line())
            }
        }
    }

    /// Whether a partial line is pending.
    pub(crate) fn is_mid_line(&self) -> bool {
        !self.buffer.is_empty()
    }

    /// Forgets a partial line (after a resynchronisation).
    pub(crate) fn clear(&mut self) {
        self.buffer.clear();
    }

    fn take_line(&mut self) -> Line {
        let text = String::from_utf8_lossy(&self.buffer).into_owned();
        self.buffer.clear();
        classify(&text)
    }
}

/// Classifies one line (without its line ending).
pub(crate) fn classify(text: &str) -> Line {
    let mut events = Vec::new();
    let bytes = text.as_bytes();
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'*' => {
                // An event can also come inside the reply (`* 12!P34`):
                // taken out, the reply is whole again and the event kept.
                let rest = strip_events(&text[i + 1..], &mut events);
                return Line {
                    events,
                    reply: LineReply::Ok(rest.trim().to_string()),
                };
            }
            b'!' => match bytes.get(i + 1) {
                Some(b'P' | b'p') => {
                    events.push(Axis::Pan);
                    i += 2;
                    continue;
                }
                Some(b'T' | b't') => {
                    events.push(Axis::Tilt);
                    i += 2;
                    continue;
                }
                _ => {
                    return Line {
                        events,
                        reply: LineReply::Error(UnitError::from_message(text[i + 1..].trim())),
                    };
                }
            },
            _ => i += 1,
        }
    }
    Line {
        events,
        reply: LineReply::Other(text.trim().to_string()),
    }
}

/// `text` without the `!P` / `!T` events in it, which go to `events`.
fn strip_events(text: &str, events: &mut Vec<Axis>) -> String {
    let mut rest = String::with_capacity(text.len());
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        if c == '!' {
            let axis = match chars.peek() {
                Some('P' | 'p') => Some(Axis::Pan),
                Some('T' | 't') => Some(Axis::Tilt),
                _ => None,
            };
            if let Some(axis) = axis {
                events.push(axis);
                chars.next();
                continue;
            }
        }
        rest.push(c);
    }
    rest
}

/// The value of a query reply: the terse form is the number itself; the
/// verbose form ends with it ("Current pan position is 1234").
pub(crate) fn integer_value(text: &str) -> Option<i64> {
    text.split_whitespace()
        .last()?
        .trim_end_matches('.')
        .parse()
        .ok()
}

/// A decimal value (resolution: "185.1428"; verbose: "... is 185.1428 seconds arc per position").
pub(crate) fn decimal_value(text: &str) -> Option<f64> {
    text.split_whitespace()
        .filter_map(|word| word.trim_end_matches(['.', ',']).parse::<f64>().ok())
        .find(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn lines(bytes: &[u8]) -> Vec<Line> {
        let mut parser = ReplyParser::new();
        bytes.iter().filter_map(|&b| parser.push(b)).collect()
    }

    #[test]
    fn terse_and_verbose_query_replies() {
        let got = lines(b"* 1234\r\n* Current pan position is -56\r\n*\r\n");
        assert_eq!(got[0].reply, LineReply::Ok("1234".into()));
        assert_eq!(integer_value("1234"), Some(1234));
        assert_eq!(integer_value("Current pan position is -56"), Some(-56));
        assert_eq!(got[2].reply, LineReply::Ok(String::new()));
    }

    #[test]
    fn errors_are_typed() {
        let got = lines(b"! Maximum allowable Pan position is 3090\r\n");
        assert_eq!(
            got[0].reply,
            LineReply::Error(UnitError::PositionAboveMax {
                axis: Axis::Pan,
                limit: 3090
            })
        );
    }

    #[test]
    fn limit_events_are_taken_out_of_a_reply() {
        let got = lines(b"!T!T!P!P*\r\n");
        assert_eq!(
            got[0].events,
            vec![Axis::Tilt, Axis::Tilt, Axis::Pan, Axis::Pan]
        );
        assert_eq!(got[0].reply, LineReply::Ok(String::new()));
        let only = lines(b"!P\r\n");
        assert_eq!(only[0].events, vec![Axis::Pan]);
        assert!(matches!(only[0].reply, LineReply::Other(_)));
    }

    /// Issue 19, point 6: a `!P` inside a reply made it rejected and lost the event.
    #[test]
    fn a_limit_event_inside_a_reply_is_kept_and_the_reply_read() {
        for bytes in [&b"* -1!P234\r\n"[..], b"* !P-1234\r\n", b"* -1234!T\r\n"] {
            let got = lines(bytes);
            assert_eq!(got[0].reply, LineReply::Ok("-1234".into()), "{bytes:?}");
            assert_eq!(got[0].events.len(), 1);
            assert_eq!(integer_value("-1234"), Some(-1234));
        }
        assert_eq!(lines(b"* -1!P234\r\n")[0].events, vec![Axis::Pan]);
    }

    #[test]
    fn an_echo_before_the_reply_is_skipped() {
        let got = lines(b"PP * 1234\r\n");
        assert_eq!(got[0].reply, LineReply::Ok("1234".into()));
    }

    #[test]
    fn a_banner_is_other() {
        let got = lines(b"Pan-Tilt Controller v2.12.1, (C)1988-2006 DPerception\r\n");
        assert!(matches!(&got[0].reply, LineReply::Other(t) if t.starts_with("Pan-Tilt")));
    }

    #[test]
    fn resolution_values() {
        assert_eq!(decimal_value("185.1428"), Some(185.1428));
        assert_eq!(
            decimal_value("185.1428 seconds arc per position"),
            Some(185.1428)
        );
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic_and_lines_stay_bounded(bytes in proptest::collection::vec(any::<u8>(), 0..4096)) {
            let mut parser = ReplyParser::new();
            for &b in &bytes {
                if let Some(line) = parser.push(b) {
                    if let LineReply::Other(t) | LineReply::Ok(t) = &line.reply {
                        prop_assert!(t.len() <= 4 * MAX_LINE);
                    }
                }
                prop_assert!(parser.buffer.len() < MAX_LINE);
            }
        }

        #[test]
        fn a_reply_survives_any_garbage_line_before_it(garbage in proptest::collection::vec(any::<u8>(), 0..300), value in any::<i32>()) {
            let mut stream: Vec<u8> = garbage.into_iter().filter(|&b| b != b'\n').collect();
            stream.extend_from_slice(b"\r\n");
            stream.extend_from_slice(format!("* {value}\r\n").as_bytes());
            let got = lines(&stream);
            let last = got.last().unwrap();
            prop_assert_eq!(&last.reply, &LineReply::Ok(value.to_string()));
        }
    }
}
