//! Streaming over an MCAP file's records, with recovery.
//!
//! The [`Walker`] drives the mcap crate's sans-io linear reader over any `Read` with bounded
//! buffers, yielding whole top-level records (chunks whole, so that every record's file
//! offset is known), then opens each chunk itself: uncompressed chunks are checked against
//! their CRC and split in place; compressed ones go through a second sans-io reader that
//! decompresses and validates the CRC before any record is used. A damaged chunk whose
//! framing is intact is skipped and reported; damage in the file's own framing ends the
//! walk, with the byte offset where intact data ended and why.

use std::fmt;
use std::io::{ErrorKind, Read};

use mcap::McapError;
use mcap::records::{self, op};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use serde::{Deserialize, Serialize};

/// Where reading ended and why.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Ending {
    /// The file was read to its footer and closing magic.
    Complete,
    /// The data stopped before the file's proper end; every event before
    /// [`EndedEarly::offset`] was read.
    EndedEarly(EndedEarly),
}

impl Ending {
    /// Whether the file was read to its proper end.
    pub fn is_complete(&self) -> bool {
        matches!(self, Ending::Complete)
    }
}

impl fmt::Display for Ending {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Ending::Complete => f.write_str("complete"),
            Ending::EndedEarly(e) => e.fmt(f),
        }
    }
}

/// An early end: where intact data ended, and why.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EndedEarly {
    /// Byte offset in the file just after the last intact top-level record: everything
    /// before it was read.
    pub offset: u64,
    /// Why reading stopped there.
    pub reason: EndReason,
    /// Whether the data section's end record had been read, so that no messages are
    /// missing (the damage is in the summary or footer).
    pub after_data_end: bool,
}

impl fmt::Display for EndedEarly {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "ended early at byte {}: {}", self.offset, self.reason)?;
        if self.after_data_end {
            f.write_str(" (after the data section: no messages are missing)")?;
        }
        Ok(())
    }
}

/// Why reading stopped early.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", content = "detail", rename_all = "snake_case")]
pub enum EndReason {
    /// The input holds no bytes.
    Empty,
    /// The input does not start with the MCAP magic bytes.
    NotMcap {
        /// It is a Git LFS pointer file instead of the data it points to.
        lfs_pointer: bool,
    },
    /// The input ends at a record boundary without a footer: the writer stopped (or
    /// crashed) before finishing the file.
    Unfinished,
    /// The input ends inside a record.
    Truncated {
        /// How many bytes of that record are present.
        present: u64,
    },
    /// A chunk the writer started but never finished (its header is still the
    /// placeholder): the log was cut while that chunk was being written.
    UnfinishedChunk,
    /// A record's framing cannot be read.
    Damaged(String),
    /// Reading the input failed.
    Io(String),
}

impl fmt::Display for EndReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EndReason::Empty => f.write_str("the file is empty"),
            EndReason::NotMcap { lfs_pointer: true } => f.write_str(
                "not an MCAP file: it is a Git LFS pointer; fetch the real file (git lfs pull)",
            ),
            EndReason::NotMcap { lfs_pointer: false } => {
                f.write_str("not an MCAP file (it does not start with the MCAP magic bytes)")
            }
            EndReason::Unfinished => f.write_str(
                "the log was not closed: it ends after a complete record, with no footer",
            ),
            EndReason::Truncated { present } => write!(
                f,
                "the file is cut inside a record ({present} bytes of it are present)"
            ),
            EndReason::UnfinishedChunk => {
                f.write_str("a chunk was being written when the log was cut")
            }
            EndReason::Damaged(m) => f.write_str(m),
            EndReason::Io(m) => write!(f, "read error: {m}"),
        }
    }
}

/// A damaged part that was skipped while reading went on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Damage {
    /// Byte offset of the damaged record (a chunk's records count from the chunk's start).
    pub offset: u64,
    /// What is wrong with it.
    pub reason: String,
}

impl fmt::Display for Damage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "byte {}: {}", self.offset, self.reason)
    }
}

/// The fixed part of a message record.
#[derive(Debug, Clone, Copy)]
pub(crate) struct MessageHeader {
    pub channel_id: u16,
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
}

/// What the walker hands on.
pub(crate) trait Sink {
    fn header(&mut self, _profile: &str, _library: &str) {}
    fn schema(&mut self, id: u16, name: &str, encoding: &str, data: &[u8]);
    fn channel(&mut self, channel: records::Channel);
    fn message(&mut self, header: &MessageHeader, data: &[u8]);
    /// Before a metadata record is parsed: its name, and what parsing it costs in memory
    /// ([`metadata_cost`]); `false` leaves it unparsed (a sink that needs only the name,
    /// or a record over the sink's budget).
    fn admit_metadata(&mut self, _name: &str, _cost: usize, _at: u64) -> bool {
        true
    }
    fn metadata(&mut self, _metadata: records::Metadata) {}
    fn attachment(&mut self, _header: &records::AttachmentHeader, _data: &[u8]) {}
    fn statistics(&mut self, _statistics: records::Statistics) {}
    fn chunk_start(&mut self) {}
    fn chunk_end(&mut self) {}
    fn damaged(&mut self, damage: Damage);
}

/// Options of the walk.
#[derive(Debug, Clone, Copy)]
pub(crate) struct WalkOptions {
    /// The longest top-level record (cut to the input's size).
    pub max_record_bytes: usize,
    /// The longest chunk, decompressed, and record inside one.
    pub max_chunk_bytes: usize,
    pub read_size: usize,
}

pub(crate) struct Walker<R> {
    input: R,
    outer: LinearReader,
    inner: Option<LinearReader>,
    opts: WalkOptions,
    fed: u64,
    offset: u64,
    records: u64,
    head: Vec<u8>,
    data_end: bool,
    footer: bool,
    ending: Option<Ending>,
    /// Bytes follow the closing magic (another log appended, say): not read.
    trailing: bool,
}

const LFS_PREFIX: &[u8] = b"version https://git-lfs";

impl<R: Read> Walker<R> {
    pub fn new(input: R, opts: WalkOptions) -> Self {
        let outer = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_emit_chunks(true)
                .with_record_length_limit(opts.max_record_bytes),
        );
        Walker {
            input,
            outer,
            inner: None,
            opts,
            fed: 0,
            offset: 0,
            records: 0,
            head: Vec::new(),
            data_end: false,
            footer: false,
            ending: None,
            trailing: false,
        }
    }

    /// Whether bytes follow the log's closing magic (they are not read).
    pub fn trailing(&self) -> bool {
        self.trailing
    }

    /// Bytes read from the input so far.
    pub fn bytes_read(&self) -> u64 {
        self.fed
    }

    /// How the walk ended; `None` while it goes on.
    pub fn ending(&self) -> Option<&Ending> {
        self.ending.as_ref()
    }

    fn end(&mut self, reason: EndReason) {
        self.ending = Some(Ending::EndedEarly(EndedEarly {
            offset: self.offset,
            reason,
            after_data_end: self.data_end,
        }));
    }

    fn classify(&self, err: &McapError) -> EndReason {
        let lfs = self.head.starts_with(LFS_PREFIX);
        match err {
            McapError::BadMagic if self.records == 0 => EndReason::NotMcap { lfs_pointer: lfs },
            McapError::BadMagic => {
                EndReason::Damaged("bad magic bytes after the footer".to_string())
            }
            McapError::UnexpectedEof if self.fed == 0 => EndReason::Empty,
            McapError::UnexpectedEof if self.records == 0 && self.fed < 8 => {
                EndReason::NotMcap { lfs_pointer: lfs }
            }
            McapError::UnexpectedEof if self.fed <= self.offset => EndReason::Unfinished,
            McapError::UnexpectedEof => EndReason::Truncated {
                present: self.fed - self.offset,
            },
            McapError::RecordTooLarge {
                opcode: op::CHUNK,
                len: u64::MAX,
            } => EndReason::UnfinishedChunk,
            McapError::RecordTooLarge { opcode, len } => EndReason::Damaged(format!(
                "a record (opcode 0x{opcode:02x}) declares {len} bytes, over the {}-byte limit \
                 (a damaged length; if the log holds records so large, raise the limit with \
                 --max-memory MIB)",
                self.opts.max_record_bytes
            )),
            other => EndReason::Damaged(format!("unreadable record: {other}")),
        }
    }

    /// Processes the next top-level record; `false` once the walk is over.
    pub fn step<S: Sink>(&mut self, sink: &mut S) -> bool {
        if self.ending.is_some() {
            return false;
        }
        loop {
            let event = match self.outer.next_event() {
                None => {
                    if self.footer {
                        // Read past the closing magic already, or one byte more there?
                        let mut one = [0u8; 1];
                        self.trailing = self.fed > self.offset + 8
                            || matches!(self.input.read(&mut one), Ok(n) if n > 0);
                    }
                    self.ending = Some(if self.footer {
                        Ending::Complete
                    } else {
                        EndedEarly {
                            offset: self.offset,
                            reason: EndReason::Unfinished,
                            after_data_end: self.data_end,
                        }
                        .into()
                    });
                    return false;
                }
                Some(Err(e)) => {
                    let reason = self.classify(&e);
                    self.end(reason);
                    return false;
                }
                Some(Ok(event)) => event,
            };
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    let want = need.max(self.opts.read_size);
                    let buf = self.outer.insert(want);
                    let n = loop {
                        match self.input.read(buf) {
                            Ok(n) => break Ok(n),
                            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                            Err(e) => break Err(e),
                        }
                    };
                    match n {
                        Ok(n) => {
                            if self.head.len() < 64 {
                                let take = n.min(64 - self.head.len());
                                self.head.extend_from_slice(&buf[..take]);
                                if self.offset == 0 && self.head.starts_with(mcap::MAGIC) {
                                    self.offset = 8; // the start magic is intact
                                }
                            }
                            self.outer.notify_read(n);
                            self.fed += n as u64;
                        }
                        Err(e) => {
                            self.outer.notify_read(0);
                            self.end(EndReason::Io(e.to_string()));
                            return false;
                        }
                    }
                }
                LinearReadEvent::Record { opcode: 0, .. } => {
                    // Opcode 0x00 is reserved: zero bytes where a record should start are
                    // padding (a preallocated or zero-filled file), not records. The data
                    // ends here; nothing after it is read.
                    self.end(EndReason::Damaged(
                        "zero bytes where a record should start (opcode 0x00 is reserved): \
                         the rest of the file is padding or damage"
                            .into(),
                    ));
                    return false;
                }
                LinearReadEvent::Record { opcode, data } => {
                    self.records += 1;
                    let at = self.offset;
                    self.offset += 9 + data.len() as u64;
                    match opcode {
                        op::DATA_END => self.data_end = true,
                        op::FOOTER => {
                            self.footer = true;
                        }
                        _ => {}
                    }
                    top_level(
                        opcode,
                        data,
                        at,
                        &mut self.inner,
                        self.opts.max_chunk_bytes,
                        sink,
                    );
                    return true;
                }
            }
        }
    }
}

impl From<EndedEarly> for Ending {
    fn from(e: EndedEarly) -> Self {
        Ending::EndedEarly(e)
    }
}

fn parse_message_header(body: &[u8]) -> Option<(MessageHeader, &[u8])> {
    let (h, data) = body.split_first_chunk::<22>()?;
    let u16_at = |i: usize| u16::from_le_bytes([h[i], h[i + 1]]);
    let u32_at = |i: usize| u32::from_le_bytes([h[i], h[i + 1], h[i + 2], h[i + 3]]);
    let u64_at = |i: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&h[i..i + 8]);
        u64::from_le_bytes(b)
    };
    Some((
        MessageHeader {
            channel_id: u16_at(0),
            sequence: u32_at(2),
            log_time: u64_at(6),
            publish_time: u64_at(14),
        },
        data,
    ))
}

/// A record that may appear inside a chunk (or outside one).
fn content_record<S: Sink>(opcode: u8, body: &[u8], at: u64, sink: &mut S) {
    match opcode {
        op::MESSAGE => match parse_message_header(body) {
            Some((h, data)) => sink.message(&h, data),
            None => sink.damaged(Damage {
                offset: at,
                reason: "a message record shorter than its header".into(),
            }),
        },
        op::SCHEMA | op::CHANNEL => match mcap::parse_record(opcode, body) {
            Ok(records::Record::Schema { header, data }) => {
                sink.schema(header.id, &header.name, &header.encoding, &data)
            }
            Ok(records::Record::Channel(c)) => sink.channel(c),
            Ok(_) => {}
            Err(e) => sink.damaged(Damage {
                offset: at,
                reason: format!("unreadable {} record: {e}", record_name(opcode)),
            }),
        },
        _ => {} // other and unknown records are skipped
    }
}

fn record_name(opcode: u8) -> &'static str {
    match opcode {
        op::SCHEMA => "schema",
        op::CHANNEL => "channel",
        op::METADATA => "metadata",
        op::ATTACHMENT => "attachment",
        op::STATISTICS => "statistics",
        op::CHUNK => "chunk",
        _ => "",
    }
}

/// Bytes a parsed entry of a metadata map takes besides its key and value: the two
/// strings' headers and allocations and the map's node, rounded up.
pub(crate) const METADATA_ENTRY_BYTES: usize = 128;

/// The name of a metadata record and the memory its parsed map takes (the keys' and
/// values' bytes plus [`METADATA_ENTRY_BYTES`] per entry), read from the record's length
/// prefixes without building anything: `name: u32 len + bytes`, then the map's
/// `u32` byte length and its `(u32 len + key, u32 len + value)` entries. `None` when the
/// record is malformed (parsing it then says so).
pub(crate) fn metadata_cost(body: &[u8]) -> Option<(String, usize)> {
    fn field(bytes: &[u8], at: usize) -> Option<(&[u8], usize)> {
        let len = u32::from_le_bytes(bytes.get(at..at.checked_add(4)?)?.try_into().ok()?);
        let start = at + 4;
        let end = start.checked_add(usize::try_from(len).ok()?)?;
        Some((bytes.get(start..end)?, end))
    }
    let (name, at) = field(body, 0)?;
    let (map, _) = field(body, at)?;
    let (mut at, mut cost) = (0, 0usize);
    while at < map.len() {
        let (key, next) = field(map, at)?;
        let (value, next) = field(map, next)?;
        cost = cost.saturating_add(key.len() + value.len() + METADATA_ENTRY_BYTES);
        at = next;
    }
    Some((String::from_utf8_lossy(name).into_owned(), cost))
}

fn top_level<S: Sink>(
    opcode: u8,
    body: &[u8],
    at: u64,
    inner: &mut Option<LinearReader>,
    limit: usize,
    sink: &mut S,
) {
    let parsed = || {
        mcap::parse_record(opcode, body).map_err(|e| Damage {
            offset: at,
            reason: format!("unreadable {} record: {e}", record_name(opcode)),
        })
    };
    match opcode {
        op::CHUNK => chunk(body, at, inner, limit, sink),
        op::HEADER => {
            if let Ok(records::Record::Header(h)) = mcap::parse_record(opcode, body) {
                sink.header(&h.profile, &h.library);
            }
        }
        op::METADATA => {
            if let Some((name, cost)) = metadata_cost(body) {
                if !sink.admit_metadata(&name, cost, at) {
                    return;
                }
            }
            match parsed() {
                Ok(records::Record::Metadata(m)) => sink.metadata(m),
                Ok(_) => {}
                Err(d) => sink.damaged(d),
            }
        }
        op::ATTACHMENT => match parsed() {
            Ok(records::Record::Attachment { header, data, .. }) => sink.attachment(&header, &data),
            Ok(_) => {}
            Err(d) => sink.damaged(d),
        },
        op::STATISTICS => match parsed() {
            Ok(records::Record::Statistics(s)) => sink.statistics(s),
            Ok(_) => {}
            Err(d) => sink.damaged(d),
        },
        _ => content_record(opcode, body, at, sink),
    }
}

struct ChunkHead<'a> {
    uncompressed_size: u64,
    crc: u32,
    compression: &'a [u8],
    records: &'a [u8],
}

fn parse_chunk_head(body: &[u8]) -> Result<ChunkHead<'_>, String> {
    let short = || "a chunk record shorter than its header".to_string();
    let u64_at = |i: usize| -> Result<u64, String> {
        let s = body.get(i..i + 8).ok_or_else(short)?;
        let mut b = [0u8; 8];
        b.copy_from_slice(s);
        Ok(u64::from_le_bytes(b))
    };
    let u32_at = |i: usize| -> Result<u32, String> {
        let s = body.get(i..i + 4).ok_or_else(short)?;
        Ok(u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
    };
    let uncompressed_size = u64_at(16)?;
    let crc = u32_at(24)?;
    let clen = u32_at(28)? as usize;
    let compression = body.get(32..32 + clen).ok_or_else(short)?;
    let csize = u64_at(32 + clen)?;
    let start = 40 + clen;
    let records = usize::try_from(csize)
        .ok()
        .and_then(|n| body.get(start..start.checked_add(n)?))
        .ok_or_else(|| {
            format!(
                "chunk declares {csize} bytes of records but holds {}",
                body.len().saturating_sub(start)
            )
        })?;
    Ok(ChunkHead {
        uncompressed_size,
        crc,
        compression,
        records,
    })
}

fn chunk<S: Sink>(
    body: &[u8],
    at: u64,
    inner: &mut Option<LinearReader>,
    limit: usize,
    sink: &mut S,
) {
    let head = match parse_chunk_head(body) {
        Ok(h) => h,
        Err(reason) => {
            sink.damaged(Damage { offset: at, reason });
            return;
        }
    };
    sink.chunk_start();
    match head.compression {
        b"" => {
            if head.crc != 0 {
                let calculated = crc32fast::hash(head.records);
                if calculated != head.crc {
                    sink.damaged(Damage {
                        offset: at,
                        reason: format!(
                            "chunk CRC mismatch (stored {:08x}, computed {calculated:08x}); chunk skipped",
                            head.crc
                        ),
                    });
                    sink.chunk_end();
                    return;
                }
            }
            let mut pos = 0usize;
            let records = head.records;
            while pos < records.len() {
                let Some(h) = records.get(pos..pos + 9) else {
                    sink.damaged(Damage {
                        offset: at,
                        reason: format!("chunk ends inside a record header at chunk byte {pos}"),
                    });
                    break;
                };
                let opcode = h[0];
                let mut lb = [0u8; 8];
                lb.copy_from_slice(&h[1..9]);
                let len = u64::from_le_bytes(lb);
                let end = usize::try_from(len)
                    .ok()
                    .and_then(|l| (pos + 9).checked_add(l))
                    .filter(|&e| e <= records.len());
                let Some(end) = end else {
                    sink.damaged(Damage {
                        offset: at,
                        reason: format!(
                            "a record at chunk byte {pos} declares {len} bytes, past the chunk's end"
                        ),
                    });
                    break;
                };
                content_record(opcode, &records[pos + 9..end], at, sink);
                pos = end;
            }
        }
        b"zstd" | b"lz4" => {
            if head.uncompressed_size > limit as u64 {
                sink.damaged(Damage {
                    offset: at,
                    reason: format!(
                        "chunk declares {} uncompressed bytes, over the {limit}-byte limit; chunk skipped",
                        head.uncompressed_size
                    ),
                });
                sink.chunk_end();
                return;
            }
            compressed_chunk(body, at, inner, limit, sink);
        }
        other => sink.damaged(Damage {
            offset: at,
            reason: format!(
                "chunk compression {:?} is not supported; chunk skipped",
                crate::text::short(&String::from_utf8_lossy(other))
            ),
        }),
    }
    sink.chunk_end();
}

fn inner_reader(limit: usize) -> LinearReader {
    LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(limit),
    )
}

/// Feeds the chunk record to a sans-io reader that decompresses it and validates its CRC
/// before yielding the records inside.
fn compressed_chunk<S: Sink>(
    body: &[u8],
    at: u64,
    inner: &mut Option<LinearReader>,
    limit: usize,
    sink: &mut S,
) {
    let reader = inner.get_or_insert_with(|| inner_reader(limit));
    let mut prefix = [0u8; 9];
    prefix[0] = op::CHUNK;
    prefix[1..].copy_from_slice(&(body.len() as u64).to_le_bytes());
    let mut fed = false;
    let mut failed = None;
    loop {
        match reader.next_event() {
            None => break,
            Some(Err(e)) => {
                failed = Some(format!("chunk cannot be read: {e}; chunk skipped"));
                break;
            }
            Some(Ok(LinearReadEvent::ReadRequest(_))) => {
                if fed {
                    break; // the chunk is done
                }
                let total = prefix.len() + body.len();
                let dst = reader.insert(total);
                dst[..9].copy_from_slice(&prefix);
                dst[9..total].copy_from_slice(body);
                reader.notify_read(total);
                fed = true;
            }
            Some(Ok(LinearReadEvent::Record { opcode, data })) => {
                content_record(opcode, data, at, sink);
            }
        }
    }
    if let Some(reason) = failed {
        *inner = None; // start the next chunk with a fresh reader
        sink.damaged(Damage { offset: at, reason });
    }
}
