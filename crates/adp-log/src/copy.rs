//! Copying a log: [`copy_with_decisions`] copies every record of any MCAP log and adds
//! decision messages, in log-time order (what `adp-cli replay --write` uses). The copy's
//! header keeps the input's profile and library (a `ros2` log stays a `ros2` log).

use std::collections::BTreeMap;
use std::io::{Read, Seek, Write};

use mcap::records::{self, MessageHeader};

use crate::error::{Error, Result};
use crate::event::DecisionEvent;
use crate::format::{GATE_DECISION_JSONSCHEMA, GATE_DECISION_SCHEMA, REPLAY_DECISION_TOPIC};
use crate::position::Positioned;
use crate::reader::ReadOptions;
use crate::reorder::{Reorder, Timed};
use crate::walk::{self, Damage, Ending, Sink, Walker};
use crate::writer::WriterOptions;

/// Options of [`copy_with_decisions`].
#[derive(Debug, Clone)]
pub struct CopyOptions {
    /// Topic of the added decisions (default `/adp/replay/decision`, so that decisions the
    /// log already holds stay apart).
    pub decision_topic: String,
    /// Compression and chunk size of the output (topics and names are not used).
    pub writer: WriterOptions,
    /// Reading limits (topics and fields are not used).
    pub read: ReadOptions,
}

impl Default for CopyOptions {
    fn default() -> Self {
        CopyOptions {
            decision_topic: REPLAY_DECISION_TOPIC.into(),
            writer: WriterOptions::default(),
            read: ReadOptions::default(),
        }
    }
}

/// What [`copy_with_decisions`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct CopyReport {
    /// Messages copied from the input.
    pub messages: u64,
    /// Decision messages added.
    pub decisions: u64,
    /// Schemas and channels copied.
    pub channels: u64,
    /// Metadata records and attachments copied.
    pub other_records: u64,
    /// How reading the input ended.
    pub ending: Ending,
    /// Damage skipped in the input.
    pub damaged: Vec<Damage>,
    /// Messages that came out of order in log time (see [`ReadReport::out_of_order`]).
    ///
    /// [`ReadReport::out_of_order`]: crate::ReadReport::out_of_order
    pub out_of_order: u64,
}

struct RawMessage {
    channel: u16,
    sequence: u32,
    log_time: u64,
    publish_time: u64,
    data: Vec<u8>,
}

impl Timed for RawMessage {
    fn time(&self) -> u64 {
        self.log_time
    }
    fn bytes(&self) -> usize {
        std::mem::size_of::<Self>().saturating_add(self.data.capacity())
    }
}

/// The output: waiting for the input's header (whose profile and library it keeps), then
/// open.
enum Output<W: Write + Seek> {
    Waiting(W, mcap::WriteOptions),
    Open(Box<mcap::Writer<Positioned<W>>>),
    /// Only while [`open`] swaps the two.
    Gone,
}

/// The output's writer, opened now (with `profile` and `library`, or the writer's own
/// library when the input's header was not read) if it is not yet.
fn open<'o, W: Write + Seek>(
    out: &'o mut Output<W>,
    header: Option<(&str, &str)>,
) -> Result<&'o mut mcap::Writer<Positioned<W>>> {
    if let Output::Waiting(..) = out {
        let Output::Waiting(w, options) = std::mem::replace(out, Output::Gone) else {
            unreachable!("matched above")
        };
        let options = match header {
            Some((profile, library)) => options.profile(profile).library(library),
            None => options,
        };
        *out = Output::Open(Box::new(options.create(Positioned::new(w)?)?));
    }
    match out {
        Output::Open(w) => Ok(w),
        _ => Err(Error::Closed("the copy's output could not be created")),
    }
}

struct CopySink<W: Write + Seek> {
    out: Output<W>,
    schema_ids: BTreeMap<u16, u16>,
    channel_ids: BTreeMap<u16, u16>,
    reorder: Reorder<RawMessage>,
    decisions: std::iter::Peekable<std::vec::IntoIter<DecisionEvent>>,
    decision_topic: String,
    decision_channel: Option<u16>,
    decision_seq: u32,
    buf: Vec<u8>,
    error: Option<Error>,
    damaged: Vec<Damage>,
    report_counts: (u64, u64, u64, u64),
    /// The byte budget of the messages waiting to be put in log-time order
    /// ([`ReadOptions::max_memory`](crate::ReadOptions)).
    budget: usize,
}

impl<W: Write + Seek> CopySink<W> {
    fn fail(&mut self, e: impl Into<Error>) {
        if self.error.is_none() {
            self.error = Some(e.into());
        }
    }

    /// The decision channel, declared on first use so that the input's channels come
    /// first in the output.
    fn decision_channel(&mut self) -> Result<u16> {
        if let Some(c) = self.decision_channel {
            return Ok(c);
        }
        let id = open(&mut self.out, None)?.add_schema(
            GATE_DECISION_SCHEMA,
            "jsonschema",
            GATE_DECISION_JSONSCHEMA.as_bytes(),
        )?;
        let c = open(&mut self.out, None)?.add_channel(
            id,
            &self.decision_topic,
            "json",
            &BTreeMap::new(),
        )?;
        self.decision_channel = Some(c);
        Ok(c)
    }

    fn write_decisions_before(&mut self, t: Option<u64>) {
        while let Some(d) = self.decisions.next_if(|d| t.is_none_or(|t| d.log_time < t)) {
            let channel_id = match self.decision_channel() {
                Ok(c) => c,
                Err(e) => {
                    self.fail(e);
                    return;
                }
            };
            self.buf.clear();
            if let Err(e) = serde_json::to_writer(&mut self.buf, &d.decision) {
                self.fail(e);
                return;
            }
            let header = MessageHeader {
                channel_id,
                sequence: self.decision_seq,
                log_time: d.log_time,
                publish_time: d.log_time,
            };
            self.decision_seq = self.decision_seq.wrapping_add(1);
            let written = open(&mut self.out, None)
                .and_then(|w| Ok(w.write_to_known_channel(&header, &self.buf)?));
            if let Err(e) = written {
                self.fail(e);
                return;
            }
            self.report_counts.1 += 1;
        }
    }

    fn drain(&mut self) {
        while let Some(m) = self.reorder.pop() {
            if self.error.is_some() {
                return;
            }
            self.write_decisions_before(Some(m.log_time));
            let header = MessageHeader {
                channel_id: m.channel,
                sequence: m.sequence,
                log_time: m.log_time,
                publish_time: m.publish_time,
            };
            let written = open(&mut self.out, None)
                .and_then(|w| Ok(w.write_to_known_channel(&header, &m.data)?));
            match written {
                Ok(()) => self.report_counts.0 += 1,
                Err(e) => self.fail(e),
            }
        }
    }
}

impl<W: Write + Seek> Sink for CopySink<W> {
    fn header(&mut self, profile: &str, library: &str) {
        if let Err(e) = open(&mut self.out, Some((profile, library))) {
            self.fail(e);
        }
    }

    fn schema(&mut self, id: u16, name: &str, encoding: &str, data: &[u8]) {
        if id == 0 || self.schema_ids.contains_key(&id) {
            return;
        }
        match open(&mut self.out, None).and_then(|w| Ok(w.add_schema(name, encoding, data)?)) {
            Ok(out) => {
                self.schema_ids.insert(id, out);
            }
            Err(e) => self.fail(e),
        }
    }

    fn channel(&mut self, c: records::Channel) {
        if self.channel_ids.contains_key(&c.id) {
            return;
        }
        let schema = match c.schema_id {
            0 => 0,
            id => match self.schema_ids.get(&id) {
                Some(&s) => s,
                None => return, // its schema was never defined: nothing can read it
            },
        };
        let added = open(&mut self.out, None)
            .and_then(|w| Ok(w.add_channel(schema, &c.topic, &c.message_encoding, &c.metadata)?));
        match added {
            Ok(out) => {
                self.channel_ids.insert(c.id, out);
                self.report_counts.2 += 1;
            }
            Err(e) => self.fail(e),
        }
    }

    fn message(&mut self, h: &walk::MessageHeader, data: &[u8]) {
        self.reorder.saw_time(h.log_time);
        let Some(&channel) = self.channel_ids.get(&h.channel_id) else {
            return;
        };
        self.reorder.push(RawMessage {
            channel,
            sequence: h.sequence,
            log_time: h.log_time,
            publish_time: h.publish_time,
            data: data.to_vec(),
        });
        self.drain();
        let held = self.reorder.held_bytes;
        if held > self.budget {
            self.reorder.clear();
            self.fail(Error::OverBudget(format!(
                "the message at log time {} ns on channel {} goes over the copy's memory \
                 budget of {} MiB ({held} bytes of messages waiting to be put in log-time \
                 order); raise it with --max-memory MIB if the log is meant to be so",
                h.log_time,
                h.channel_id,
                self.budget >> 20
            )));
        }
    }

    fn admit_metadata(&mut self, name: &str, cost: usize, at: u64) -> bool {
        if cost <= self.budget {
            return true; // parsed, written and dropped: held one record at a time
        }
        self.fail(Error::OverBudget(format!(
            "the metadata record {} at byte {at} (about {cost} bytes once parsed) goes over the copy's \
             memory budget of {} MiB; raise it with --max-memory MIB if the log is meant to \
             be so",
            crate::text::short(name),
            self.budget >> 20
        )));
        false
    }

    fn metadata(&mut self, m: records::Metadata) {
        match open(&mut self.out, None).and_then(|w| Ok(w.write_metadata(&m)?)) {
            Ok(()) => self.report_counts.3 += 1,
            Err(e) => self.fail(e),
        }
    }

    fn attachment(&mut self, h: &records::AttachmentHeader, data: &[u8]) {
        let a = mcap::Attachment {
            log_time: h.log_time,
            create_time: h.create_time,
            name: h.name.clone(),
            media_type: h.media_type.clone(),
            data: std::borrow::Cow::Borrowed(data),
        };
        match open(&mut self.out, None).and_then(|w| Ok(w.attach(&a)?)) {
            Ok(()) => self.report_counts.3 += 1,
            Err(e) => self.fail(e),
        }
    }

    fn chunk_start(&mut self) {
        self.reorder.chunk_start();
    }

    fn chunk_end(&mut self) {
        self.reorder.chunk_end();
        self.drain();
    }

    fn damaged(&mut self, damage: Damage) {
        if self.damaged.len() < 1000 {
            self.damaged.push(damage);
        }
    }
}

/// Copies every schema, channel, message, metadata record and attachment of `input` to
/// `output`, adding `decisions` as `adp.GateDecision` messages on
/// [`CopyOptions::decision_topic`]; messages come out in log-time order, each decision
/// after the input's messages of the same log time. What `adp-cli replay --write` uses.
///
/// The input is read like [`EventReader`](crate::EventReader) reads it: damage is skipped
/// and reported in the returned [`CopyReport`], never an error. Errors are for the output.
pub fn copy_with_decisions<R: Read, W: Write + Seek>(
    input: R,
    output: W,
    decisions: impl IntoIterator<Item = DecisionEvent>,
    options: &CopyOptions,
) -> Result<(W, CopyReport)> {
    let out = Output::Waiting(output, options.writer.mcap()?);
    let mut decisions: Vec<DecisionEvent> = decisions.into_iter().collect();
    decisions.sort_by_key(|d| d.log_time);
    let mut sink = CopySink {
        out,
        schema_ids: BTreeMap::new(),
        channel_ids: BTreeMap::new(),
        reorder: Reorder::new(options.read.reorder_window),
        decisions: decisions.into_iter().peekable(),
        decision_topic: options.decision_topic.clone(),
        decision_channel: None,
        decision_seq: 0,
        buf: Vec::new(),
        error: None,
        damaged: Vec::new(),
        report_counts: (0, 0, 0, 0),
        budget: options.read.max_memory,
    };
    let mut walker = Walker::new(input, options.read.walk_options()?);
    while walker.step(&mut sink) {
        if let Some(e) = sink.error.take() {
            return Err(e);
        }
    }
    sink.reorder.finish();
    sink.drain();
    sink.write_decisions_before(None);
    if let Some(e) = sink.error.take() {
        return Err(e);
    }
    let out = open(&mut sink.out, None)?;
    out.finish()?;
    let Output::Open(out) = sink.out else {
        unreachable!("opened above")
    };
    let mut output = (*out).into_inner().into_inner();
    output.flush()?;
    let ending = walker.ending().cloned().unwrap_or(Ending::Complete);
    let (messages, decisions, channels, other_records) = sink.report_counts;
    Ok((
        output,
        CopyReport {
            messages,
            decisions,
            channels,
            other_records,
            ending,
            damaged: sink.damaged,
            out_of_order: sink.reorder.out_of_order,
        },
    ))
}
