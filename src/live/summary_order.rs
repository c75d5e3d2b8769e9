//! The MCAP summary section in a fixed order.
//!
//! The `mcap` writer (0.25) repeats the schema and channel records in the
//! summary section in the iteration order of a `HashMap`, which differs from
//! one process to the next: two runs of one configuration and seed would then
//! differ in their last kilobytes. This pass sorts each of those two groups by
//! record id and recomputes the footer's summary CRC. The groups keep their
//! offsets and lengths (the same records, reordered), so the summary offsets
//! stay valid. Spec: <https://mcap.dev/spec> (records, summary section, footer).

/// Record opcodes of the MCAP format.
const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_FOOTER: u8 = 0x02;
const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// Footer record: opcode, length (u64), summary_start (u64),
/// summary_offset_start (u64), summary_crc (u32).
const FOOTER_LEN: usize = 1 + 8 + 8 + 8 + 4;

/// What is wrong with a file that should be MCAP.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("not a well-formed MCAP file: {0}")]
pub(crate) struct SummaryOrderError(&'static str);

fn u64_at(bytes: &[u8], at: usize) -> Option<u64> {
    let field = bytes.get(at..at + 8)?;
    Some(u64::from_le_bytes(field.try_into().ok()?))
}

fn u16_at(bytes: &[u8], at: usize) -> Option<u16> {
    let field = bytes.get(at..at + 2)?;
    Some(u16::from_le_bytes(field.try_into().ok()?))
}

/// One record of the summary: where it starts and ends, its opcode, its id
/// (schemas and channels start with a u16 id).
struct RecordSpan {
    start: usize,
    end: usize,
    opcode: u8,
    id: u16,
}

/// The records between `start` and `end`.
fn records(bytes: &[u8], start: usize, end: usize) -> Result<Vec<RecordSpan>, SummaryOrderError> {
    let mut out = Vec::new();
    let mut at = start;
    while at < end {
        let opcode = *bytes
            .get(at)
            .ok_or(SummaryOrderError("summary truncated"))?;
        let len = u64_at(bytes, at + 1).ok_or(SummaryOrderError("record length truncated"))?;
        let len = usize::try_from(len).map_err(|_| SummaryOrderError("record too long"))?;
        let record_end = (at + 9)
            .checked_add(len)
            .filter(|&e| e <= end)
            .ok_or(SummaryOrderError("record runs past the summary"))?;
        let id = u16_at(bytes, at + 9).unwrap_or(0);
        out.push(RecordSpan {
            start: at,
            end: record_end,
            opcode,
            id,
        });
        at = record_end;
    }
    Ok(out)
}

/// Sorts the summary's schema and channel records by id in `bytes` (a whole
/// MCAP file) and rewrites the footer's summary CRC. A file without a summary
/// is left as it is.
pub(crate) fn sort_summary(bytes: &mut [u8]) -> Result<(), SummaryOrderError> {
    let n = bytes.len();
    if n < MAGIC.len() * 2 + FOOTER_LEN || &bytes[n - MAGIC.len()..] != MAGIC {
        return Err(SummaryOrderError("no closing magic"));
    }
    let footer = n - MAGIC.len() - FOOTER_LEN;
    if bytes[footer] != OP_FOOTER {
        return Err(SummaryOrderError("no footer before the closing magic"));
    }
    let summary_start = u64_at(bytes, footer + 9).ok_or(SummaryOrderError("footer truncated"))?;
    if summary_start == 0 {
        return Ok(());
    }
    let summary_start = usize::try_from(summary_start)
        .ok()
        .filter(|&s| s <= footer)
        .ok_or(SummaryOrderError("summary start past the footer"))?;
    let spans = records(bytes, summary_start, footer)?;
    let original = bytes[summary_start..footer].to_vec();
    let mut run_start = 0;
    while run_start < spans.len() {
        let opcode = spans[run_start].opcode;
        let run_end = spans[run_start..]
            .iter()
            .position(|s| s.opcode != opcode)
            .map_or(spans.len(), |k| run_start + k);
        if matches!(opcode, OP_SCHEMA | OP_CHANNEL) {
            let mut group: Vec<&RecordSpan> = spans[run_start..run_end].iter().collect();
            group.sort_by_key(|s| s.id);
            let mut at = spans[run_start].start;
            for span in group {
                let from = span.start - summary_start..span.end - summary_start;
                bytes[at..at + from.len()].copy_from_slice(&original[from.clone()]);
                at += from.len();
            }
        }
        run_start = run_end;
    }
    // The CRC covers the summary and the footer up to (not including) itself.
    let crc_at = n - MAGIC.len() - 4;
    let crc = crc32fast::hash(&bytes[summary_start..crc_at]);
    bytes[crc_at..crc_at + 4].copy_from_slice(&crc.to_le_bytes());
    Ok(())
}

/// [`sort_summary`] on a file in place.
pub(crate) fn sort_summary_of_file(path: &std::path::Path) -> Result<(), String> {
    let mut bytes =
        std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    sort_summary(&mut bytes).map_err(|e| format!("{}: {e}", path.display()))?;
    std::fs::write(path, &bytes).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;
    use std::io::Cursor;

    /// An MCAP file with schemas and channels registered in `order`.
    fn file(order: &[u16]) -> Vec<u8> {
        let mut out = Cursor::new(Vec::new());
        let mut writer = mcap::Writer::new(&mut out).unwrap();
        for &k in order {
            let schema = writer
                .add_schema(&format!("schema{k}"), "jsonschema", b"{}")
                .unwrap();
            let channel = writer
                .add_channel(schema, &format!("/topic{k}"), "json", &BTreeMap::new())
                .unwrap();
            writer
                .write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: channel,
                        sequence: 0,
                        log_time: u64::from(k),
                        publish_time: u64::from(k),
                    },
                    b"{}",
                )
                .unwrap();
        }
        writer.finish().unwrap();
        drop(writer);
        out.into_inner()
    }

    #[test]
    fn the_summary_is_sorted_and_still_reads() {
        let mut bytes = file(&[1, 2, 3, 4, 5, 6, 7, 8]);
        let before = bytes.clone();
        sort_summary(&mut bytes).unwrap();
        // Sorting is idempotent and the file stays a valid MCAP with its CRC.
        let mut again = bytes.clone();
        sort_summary(&mut again).unwrap();
        assert_eq!(again, bytes);
        assert_eq!(before.len(), bytes.len());
        let summary = mcap::read::Summary::read(&bytes).unwrap().unwrap();
        assert_eq!(summary.channels.len(), 8);
        assert_eq!(summary.schemas.len(), 8);
        let footer = mcap::read::footer(&bytes).unwrap();
        let start = usize::try_from(footer.summary_start).unwrap();
        let spans = records(&bytes, start, bytes.len() - MAGIC.len() - FOOTER_LEN).unwrap();
        let ids = |op: u8| -> Vec<u16> {
            spans
                .iter()
                .filter(|s| s.opcode == op)
                .map(|s| s.id)
                .collect()
        };
        let mut sorted = ids(OP_SCHEMA);
        sorted.sort_unstable();
        assert_eq!(ids(OP_SCHEMA), sorted);
        assert_eq!(ids(OP_CHANNEL).len(), 8);
        let messages = mcap::MessageStream::new(&bytes).unwrap().count();
        assert_eq!(messages, 8);
    }

    #[test]
    fn what_is_not_mcap_is_refused() {
        assert!(sort_summary(&mut b"not an mcap file at all, just text".to_vec()).is_err());
        let mut bytes = file(&[1, 2]);
        let n = bytes.len();
        bytes[n - 1] = b'x';
        assert_eq!(
            sort_summary(&mut bytes),
            Err(SummaryOrderError("no closing magic"))
        );
    }
}
