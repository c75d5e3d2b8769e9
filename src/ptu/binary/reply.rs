//! Decoding binary replies with asynchronous event bytes stripped (pure).
//!
//! A reply is a sequence of fields: status bytes and raw big-endian 16-bit
//! values (several when commands are pipelined). Event bytes 220-239 can
//! come anywhere, also between the two bytes of a value, where the vendor's
//! library takes them for part of the value. Here:
//! - at a status position a byte 220-239 is an event (no status is);
//! - at the first byte of a value it is an event when no value in the
//!   field's range starts with it (positions and speeds of the D46 lie
//!   within about +-3100, whose high bytes are 0x00-0x0C and 0xF3-0xFF);
//! - at the second byte it may be either: every reading is followed, and
//!   a reading stands only if it accounts for every byte received, data or
//!   event. When readings with different values remain, the reply is
//!   [`Decode::Ambiguous`] and the caller asks again: a value is never
//!   guessed;
//! - a reading that stands only by taking a byte between the two bytes of a
//!   value for an event is ambiguous too: a noise byte after a value whose
//!   low byte is 220-239 fits it just as well (pan -1050 is `FB E6`; `FB`,
//!   event 230, then a noise byte as the low byte reads 12 degrees off), and
//!   a binary reply has no checksum to tell them apart. The limit events
//!   such readings found are still reported with the ambiguity (a lost limit
//!   event hides a limit hit; a doubtful one costs a warning).
//!
//! Whether more bytes may still come is the caller's to say (`quiet`: the
//! line has been quiet long enough); until then a reading that more bytes
//! could change is [`Decode::Incomplete`].

use crate::ptu::binary::status::{Event, Status, is_event};

/// One field of a reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Field {
    Status,
    /// A signed 16-bit value known to lie in `min..=max`.
    Value {
        min: i16,
        max: i16,
    },
}

impl Field {
    pub(crate) fn len(&self) -> usize {
        match self {
            Field::Status => 1,
            Field::Value { .. } => 2,
        }
    }
}

/// The fields of a reply, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Datum {
    Status(Status),
    Value(i16),
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Decoded {
    pub(crate) data: Vec<Datum>,
    pub(crate) events: Vec<Event>,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Decode {
    /// More bytes are needed (or quiet, to be sure no more come).
    Incomplete,
    Done(Decoded),
    /// Readings with different values fit the bytes, or the only readings
    /// that fit took a byte inside a value for an event: ask again. The
    /// limit events those readings found (they may be real).
    Ambiguous {
        events: Vec<Event>,
    },
    /// No reading fits: the line is out of step (resynchronise).
    Invalid,
}

/// Beyond this many readings at once the reply is called ambiguous (it
/// takes a flood of event bytes; the bound keeps the work small).
const MAX_READINGS: usize = 64;

#[derive(Debug, Clone, PartialEq, Eq)]
struct Reading {
    field: usize,
    high: Option<u8>,
    data: Vec<Datum>,
    events: Vec<Event>,
    /// An event byte was taken from between the two bytes of a value.
    stripped_inside: bool,
}

/// Whether some value in `min..=max` has `high` as its first byte.
fn high_fits(high: u8, min: i16, max: i16) -> bool {
    let base = i32::from(high as i8) * 256;
    base + 255 >= i32::from(min) && base <= i32::from(max)
}

/// Decodes `bytes` (everything received since the command went) as `shape`.
pub(crate) fn decode(shape: &[Field], bytes: &[u8], quiet: bool) -> Decode {
    let expected: usize = shape.iter().map(Field::len).sum();
    // More bytes than data and every one of them an event is the most a
    // reply can hold; anything longer is out of step.
    if bytes.len() > expected + 64 {
        return Decode::Invalid;
    }
    let mut readings = vec![Reading {
        field: 0,
        high: None,
        data: Vec::new(),
        events: Vec::new(),
        stripped_inside: false,
    }];
    for &byte in bytes {
        let mut next: Vec<Reading> = Vec::new();
        for reading in readings {
            let mut push = |r: Reading| {
                if !next.iter().any(|n| {
                    n.field == r.field
                        && n.high == r.high
                        && n.data == r.data
                        && n.stripped_inside == r.stripped_inside
                }) {
                    next.push(r);
                }
            };
            if let Some(event) = Event::from_byte(byte) {
                let mut as_event = reading.clone();
                as_event.events.push(event);
                as_event.stripped_inside |= reading.high.is_some();
                push(as_event);
            }
            let Some(field) = shape.get(reading.field) else {
                continue; // all fields read: only events may follow
            };
            match (*field, reading.high) {
                (Field::Status, _) if !is_event(byte) => {
                    let mut r = reading;
                    r.data.push(Datum::Status(Status::from_byte(byte)));
                    r.field += 1;
                    push(r);
                }
                (Field::Status, _) => {}
                (Field::Value { min, max }, None) => {
                    if high_fits(byte, min, max) {
                        let mut r = reading;
                        r.high = Some(byte);
                        push(r);
                    }
                }
                (Field::Value { min, max }, Some(high)) => {
                    let value = i16::from_be_bytes([high, byte]);
                    if (min..=max).contains(&value) {
                        let mut r = reading;
                        r.high = None;
                        r.data.push(Datum::Value(value));
                        r.field += 1;
                        push(r);
                    }
                }
            }
        }
        if next.is_empty() {
            return Decode::Invalid;
        }
        if next.len() > MAX_READINGS {
            return Decode::Ambiguous { events: Vec::new() };
        }
        readings = next;
    }
    let (complete, partial): (Vec<Reading>, Vec<Reading>) =
        readings.into_iter().partition(|r| r.field == shape.len());
    if complete.is_empty() {
        return Decode::Incomplete;
    }
    // A partial reading could still win with more bytes: wait for quiet.
    if !partial.is_empty() && !quiet {
        return Decode::Incomplete;
    }
    let first = &complete[0];
    let clean = complete.iter().find(|r| !r.stripped_inside);
    match clean {
        Some(clean) if complete.iter().all(|r| r.data == first.data) => Decode::Done(Decoded {
            data: clean.data.clone(),
            events: clean.events.clone(),
        }),
        _ => {
            let mut events: Vec<Event> = Vec::new();
            for event in complete.iter().flat_map(|r| &r.events) {
                if matches!(event, Event::Limit(_)) && !events.contains(event) {
                    events.push(*event);
                }
            }
            Decode::Ambiguous { events }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::Axis;
    use proptest::prelude::*;

    const POSITION: Field = Field::Value {
        min: -3090,
        max: 3090,
    };
    const SPEED: Field = Field::Value {
        min: -2902,
        max: 2902,
    };
    const FOUR: [Field; 4] = [POSITION, POSITION, SPEED, SPEED];

    fn values(bytes: &[u8], shape: &[Field]) -> Decode {
        decode(shape, bytes, true)
    }

    fn done(data: Vec<Datum>, events: Vec<Event>) -> Decode {
        Decode::Done(Decoded { data, events })
    }

    #[test]
    fn a_status_with_events_around_it() {
        assert_eq!(
            values(&[220, 0, 221], &[Field::Status]),
            done(
                vec![Datum::Status(Status::Ok)],
                vec![Event::Limit(Axis::Pan), Event::Limit(Axis::Tilt)]
            )
        );
        assert_eq!(
            values(&[4], &[Field::Status]),
            done(vec![Datum::Status(Status::BadSpeed)], vec![])
        );
        assert_eq!(values(&[222], &[Field::Status]), Decode::Incomplete);
    }

    #[test]
    fn an_event_in_the_middle_of_a_value_is_ambiguous_and_its_limit_event_kept() {
        // 1234 = 0x04D2; the vendor's library would read 0x04DC = 1244. The
        // bytes equally fit 0x04DC followed by a noise byte: ask again.
        assert_eq!(
            values(&[0x04, 220, 0xD2], &[POSITION]),
            Decode::Ambiguous {
                events: vec![Event::Limit(Axis::Pan)]
            }
        );
        // Not yet quiet: 0x04DC could be the value or 0x04 then an event.
        assert_eq!(decode(&[POSITION], &[0x04, 220], false), Decode::Incomplete);
        // Quiet: only 0x04DC = 1244 accounts for the bytes.
        assert_eq!(
            decode(&[POSITION], &[0x04, 220], true),
            done(vec![Datum::Value(1244)], vec![])
        );
    }

    /// Issue 19's case: pan -1050 is `FB E6`, and E6 (230) is an event byte.
    /// A noise byte after it made the old decoder read pan -1280 (`FB 00`)
    /// and a shifted tilt. (A noise byte before the value shifts every
    /// field and can fit: the session's plausibility check is for that.)
    #[test]
    fn a_noise_byte_after_a_low_byte_that_looks_like_an_event_is_never_read_as_a_value() {
        let clean = encode_four([-1050, 63, 0, 0]);
        let truth: Vec<Datum> = [-1050, 63, 0, 0].into_iter().map(Datum::Value).collect();
        for at in 2..=clean.len() {
            for noise in 0..=255u8 {
                let mut bytes = clean.clone();
                bytes.insert(at, noise);
                if let Decode::Done(d) = decode(&FOUR, &bytes, true) {
                    assert_eq!(d.data, truth, "noise {noise:#04x} at {at}");
                }
            }
        }
        let mut issue = clean.clone();
        issue.insert(2, 0x00);
        assert_eq!(
            decode(&FOUR, &issue, true),
            Decode::Ambiguous { events: vec![] }
        );
    }

    #[test]
    fn a_value_whose_low_byte_looks_like_an_event_and_an_event_after_it_is_ambiguous() {
        // 0x04DC then event 221, or 0x04 + event 220 + low byte 221.
        assert_eq!(
            values(&[0x04, 220, 221], &[POSITION]),
            Decode::Ambiguous {
                events: vec![Event::Limit(Axis::Pan), Event::Limit(Axis::Tilt)]
            }
        );
        // The same event twice is not: the value is 0x04DC either way.
        assert_eq!(
            values(&[0x04, 220, 220], &[POSITION]),
            done(vec![Datum::Value(0x04DC)], vec![Event::Limit(Axis::Pan)])
        );
    }

    #[test]
    fn out_of_step_bytes_are_invalid() {
        // 0x70 cannot start a position within +-3090.
        assert_eq!(values(&[0x70, 0x00], &[POSITION]), Decode::Invalid);
        // A non-event byte after the reply is not this reply's.
        assert_eq!(values(&[0, 5], &[Field::Status]), Decode::Invalid);
    }

    fn encode_four(v: [i16; 4]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_be_bytes()).collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..80), quiet in any::<bool>()) {
            let _ = decode(&FOUR, &bytes, quiet);
            let _ = decode(&[Field::Status, POSITION], &bytes, quiet);
        }

        /// An event byte at every position of a four-value reply: the
        /// values are either right or the reply is called ambiguous, never
        /// wrong, and the event is reported when they are right.
        #[test]
        fn an_event_anywhere_never_corrupts_a_value(
            pan in -3090i16..=3090, tilt in -3090i16..=3090,
            pan_speed in -2902i16..=2902, tilt_speed in -2902i16..=2902,
            event in 220u8..=239, at in 0usize..=8,
        ) {
            let mut bytes = encode_four([pan, tilt, pan_speed, tilt_speed]);
            bytes.insert(at, event);
            let truth: Vec<Datum> = [pan, tilt, pan_speed, tilt_speed].into_iter().map(Datum::Value).collect();
            match decode(&FOUR, &bytes, true) {
                Decode::Done(d) => {
                    prop_assert_eq!(d.data, truth);
                    prop_assert_eq!(d.events, vec![Event::from_byte(event).unwrap_or(Event::Other(event))]);
                }
                Decode::Ambiguous { events } => {
                    // Only an event between a value's two bytes is ambiguous,
                    // unless a value's own byte looks like an event too.
                    let lookalike = bytes.iter().filter(|b| is_event(**b)).count() > 1;
                    prop_assert!(at % 2 == 1 || lookalike, "event at {} of {:?}", at, bytes);
                    if at % 2 == 1 && (220..=221).contains(&event) {
                        prop_assert!(events.contains(&Event::from_byte(event).unwrap_or(Event::Other(event))));
                    }
                }
                other => prop_assert!(false, "{:?}", other),
            }
        }

        #[test]
        fn a_reply_without_events_is_read_exactly(
            pan in -3090i16..=3090, tilt in -3090i16..=3090,
            pan_speed in -2902i16..=2902, tilt_speed in -2902i16..=2902,
        ) {
            let bytes = encode_four([pan, tilt, pan_speed, tilt_speed]);
            let truth: Vec<Datum> = [pan, tilt, pan_speed, tilt_speed].into_iter().map(Datum::Value).collect();
            prop_assert_eq!(decode(&FOUR, &bytes, true), Decode::Done(Decoded { data: truth, events: vec![] }));
        }
    }

    #[test]
    fn an_event_at_every_position_of_pipelined_status_and_values() {
        // 234's status, then 223's values, with an event at each position.
        let shape = [Field::Status, POSITION, POSITION, SPEED, SPEED];
        let mut clean = vec![0u8];
        clean.extend(encode_four([-3000, 17, 2900, -5]));
        let truth = vec![
            Datum::Status(Status::Ok),
            Datum::Value(-3000),
            Datum::Value(17),
            Datum::Value(2900),
            Datum::Value(-5),
        ];
        for at in 0..=clean.len() {
            let mut bytes = clean.clone();
            bytes.insert(at, 222);
            // Between the two bytes of a value (offsets 2, 4, 6, 8 after the
            // status byte) it is ambiguous; anywhere else it is stripped.
            let inside = at >= 2 && at % 2 == 0 && at < clean.len();
            let expected = if inside {
                Decode::Ambiguous { events: vec![] }
            } else {
                done(truth.clone(), vec![Event::CableDisconnected])
            };
            assert_eq!(decode(&shape, &bytes, true), expected, "event at {at}");
        }
    }
}
