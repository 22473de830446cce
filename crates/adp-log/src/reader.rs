//! Reading a log as a stream of typed [`Event`]s in log-time order, with a report of what was
//! read, what was skipped and where the data ended.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::Read;
use std::path::Path;

use mcap::records;

use crate::decode::{self, Binding, Decoder, Overrides, Role, SchemaRef};
use crate::error::{Error, Result};
use crate::event::{ChunkConventions, ChunkEvent, Event, LogMetadata};
use crate::format::{FORMAT_VERSION, METADATA_NAME};
use crate::path::FieldPath;
use crate::reorder::{Reorder, Timed};
use crate::report::{ChannelReport, ChannelUse, EventCounts, MAX_CAUSES, ReadReport, Undecodable};
use crate::text::short;
use crate::walk::{Damage, MessageHeader, Sink, WalkOptions, Walker};

/// What to read and how.
///
/// Topics default to discovery by schema (see [`crate::decode`]); naming a topic binds that
/// channel to the role whatever its schema, and a field path points the decoder at part of
/// its messages (for the channel bound to that role, named or discovered).
#[derive(Debug, Clone)]
pub struct ReadOptions {
    /// Read action chunks from this topic.
    pub actions_topic: Option<String>,
    /// Where the actions are inside each message (e.g. `data`, `command.values`).
    pub actions_field: Option<String>,
    /// Read poses from this topic.
    pub pose_topic: Option<String>,
    /// Where the pose is inside each message (e.g. `pose`, `pose.position`).
    pub pose_field: Option<String>,
    /// Read logged decisions from this topic.
    pub decision_topic: Option<String>,
    /// How many events may wait to be put in log-time order (default 2²⁰; the byte
    /// budget, [`max_memory`](Self::max_memory), bounds them too).
    pub reorder_window: usize,
    /// The largest record (a whole chunk included) the reader accepts, in bytes (default
    /// 256 MiB); a longer one is taken for a damaged length.
    pub max_record_bytes: usize,
    /// Bytes asked of the input per read (default 256 KiB).
    pub read_size: usize,
    /// The most bytes the reader holds besides the record it reads (default 256 MiB,
    /// [`DEFAULT_MAX_MEMORY`]): events waiting to be put in log-time order, schemas and
    /// channels. Past it the reader stops and [`EventReader::over_budget`] says which
    /// record went over.
    pub max_memory: usize,
    /// The input's length when it is a regular file or bytes in memory (`None`: a
    /// stream, or not known), set by [`ReadOptions::for_input`]: no top-level record is
    /// longer than the input, so none is reserved longer.
    pub input_size: Option<u64>,
}

/// The reader's default byte budget ([`ReadOptions::max_memory`]): 256 MiB.
pub const DEFAULT_MAX_MEMORY: usize = 256 << 20;

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            actions_topic: None,
            actions_field: None,
            pose_topic: None,
            pose_field: None,
            decision_topic: None,
            reorder_window: 1 << 20,
            max_record_bytes: 256 << 20,
            read_size: 256 << 10,
            max_memory: DEFAULT_MAX_MEMORY,
            input_size: None,
        }
    }
}

impl ReadOptions {
    fn overrides(&self) -> Result<Overrides> {
        let field = |f: &Option<String>| f.as_deref().map(FieldPath::parse).transpose();
        Ok(Overrides {
            topics: [
                self.actions_topic.clone(),
                self.pose_topic.clone(),
                self.decision_topic.clone(),
            ],
            fields: [field(&self.actions_field)?, field(&self.pose_field)?, None],
        })
    }

    /// These options for an input of `size` bytes (`None`: a stream of unknown length).
    /// The reader reserves a top-level record's declared length before reading it, and
    /// such a record is never longer than the file that holds it: the limit for them is
    /// cut to the size, and for a stream to the default (256 MiB), so that a damaged
    /// length never reserves more than the input could hold, whatever
    /// [`max_record_bytes`](Self::max_record_bytes) was raised to. A chunk's records,
    /// decompressed, keep the whole limit.
    pub fn for_input(&self, size: Option<u64>) -> ReadOptions {
        ReadOptions {
            input_size: size,
            ..self.clone()
        }
    }

    pub(crate) fn walk_options(&self) -> Result<WalkOptions> {
        if self.max_record_bytes < 64 || self.read_size == 0 {
            return Err(Error::invalid(
                "read options",
                "max_record_bytes must be at least 64 and read_size positive",
            ));
        }
        let cap = match self.input_size {
            Some(size) => usize::try_from(size).unwrap_or(usize::MAX).max(64),
            None => ReadOptions::default().max_record_bytes,
        };
        Ok(WalkOptions {
            max_record_bytes: self.max_record_bytes.min(cap),
            max_chunk_bytes: self.max_record_bytes,
            read_size: self.read_size,
        })
    }
}

impl Timed for Event {
    fn time(&self) -> u64 {
        self.log_time()
    }

    fn bytes(&self) -> usize {
        let actions = match self {
            Event::Chunk(c) => std::mem::size_of_val(c.actions.as_slice()),
            _ => 0,
        };
        std::mem::size_of::<Event>() + actions
    }
}

struct SchemaInfo {
    name: String,
    encoding: String,
    data: Vec<u8>,
}

struct ChannelState {
    report: ChannelReport,
    record: records::Channel,
    binding: Option<(Role, Decoder)>,
}

/// The decoding side of the reader: channels, decoders, reordering, counts.
struct EventSink {
    overrides: Overrides,
    schemas: HashMap<u16, SchemaInfo>,
    channels: Vec<ChannelState>,
    by_id: Vec<u32>,
    roles: [Option<usize>; 3],
    reorder: Reorder<Event>,
    events: EventCounts,
    damaged: Vec<Damage>,
    undecodable: Vec<Undecodable>,
    undecodable_total: u64,
    time_range: Option<(u64, u64)>,
    metadata: Option<LogMetadata>,
    other_metadata: Vec<String>,
    conventions: ChunkConventions,
    conventions_done: bool,
    profile: String,
    library: String,
    declared: BTreeMap<u16, u64>,
    /// Messages on channel ids not declared (yet): count and first log time, by id.
    early: BTreeMap<u16, Vec<u64>>,
    notes: Vec<String>,
    /// [`ReadOptions::max_memory`].
    budget: usize,
    /// Bytes of the schemas, channels and adp metadata held.
    held: usize,
    /// Which record went over the budget, once one has.
    over_budget: Option<String>,
    /// The latest log time of a chunk or pose handed out.
    last_input: Option<u64>,
    /// The first chunk or pose handed out before one already handed out: `(its time,
    /// the later time already handed out)`.
    input_out_of_order: Option<(u64, u64)>,
}

/// A decoder's message without its trailing ` at line L column C`, so that messages failing
/// alike at different offsets count as one cause.
fn without_position(message: &str) -> &str {
    let Some(at) = message.rfind(" at line ") else {
        return message;
    };
    let rest = &message[at + " at line ".len()..];
    let mut parts = rest.splitn(3, ' ');
    let number =
        |p: Option<&str>| p.is_some_and(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit()));
    let (line, word, column) = (parts.next(), parts.next(), parts.next());
    if number(line) && word == Some("column") && number(column) {
        &message[..at]
    } else {
        message
    }
}

const MAX_DAMAGE_ENTRIES: usize = 1000;
const MAX_NOTES: usize = 100;

impl EventSink {
    fn new(overrides: Overrides, window: usize, budget: usize) -> Self {
        EventSink {
            overrides,
            schemas: HashMap::new(),
            channels: Vec::new(),
            by_id: Vec::new(),
            roles: [None; 3],
            reorder: Reorder::new(window),
            events: EventCounts::default(),
            damaged: Vec::new(),
            undecodable: Vec::new(),
            undecodable_total: 0,
            time_range: None,
            metadata: None,
            other_metadata: Vec::new(),
            conventions: ChunkConventions::default(),
            conventions_done: false,
            profile: String::new(),
            library: String::new(),
            declared: BTreeMap::new(),
            early: BTreeMap::new(),
            notes: Vec::new(),
            budget,
            held: 0,
            over_budget: None,
            last_input: None,
            input_out_of_order: None,
        }
    }

    /// Counts `bytes` more held for `what` (a record, named), and stops the reader when
    /// that goes over the budget.
    fn hold(&mut self, bytes: usize, what: impl FnOnce() -> String) -> bool {
        self.held = self.held.saturating_add(bytes);
        self.check_budget(what)
    }

    /// Whether what is held fits the budget; if not, says which record went over.
    fn check_budget(&mut self, what: impl FnOnce() -> String) -> bool {
        let total = self.held.saturating_add(self.reorder.held_bytes);
        if total <= self.budget {
            return true;
        }
        if self.over_budget.is_none() {
            self.over_budget = Some(format!(
                "{} goes over the reader's memory budget of {} MiB ({} bytes held: {} of \
                 schemas, channels and metadata, {} of events waiting to be put in log-time order); \
                 raise it with --max-memory MIB if the log is meant to be so",
                what(),
                self.budget >> 20,
                total,
                self.held,
                self.reorder.held_bytes
            ));
        }
        false
    }

    fn note(&mut self, n: String) {
        if self.notes.len() < MAX_NOTES && !self.notes.contains(&n) {
            self.notes.push(n);
        }
    }

    fn channel_index(&self, id: u16) -> Option<usize> {
        match self.by_id.get(usize::from(id)) {
            Some(&i) if i > 0 => Some(i as usize - 1),
            _ => None,
        }
    }

    fn undecodable(&mut self, topic: String, role: Role, cause: &str, t: u64) {
        self.undecodable_total += 1;
        let cause = without_position(cause);
        let same = |u: &&mut Undecodable| u.topic == topic && u.role == role;
        let known = self.undecodable.iter().filter(|u| u.topic == topic).count();
        let cause = if known >= MAX_CAUSES {
            "other causes"
        } else {
            cause
        };
        if let Some(u) = self
            .undecodable
            .iter_mut()
            .filter(same)
            .find(|u| u.cause == cause)
        {
            u.count += 1;
            u.first_log_time = u.first_log_time.min(t);
            return;
        }
        let mut cause = cause.to_string();
        if cause.len() > 300 {
            let mut end = 300;
            while !cause.is_char_boundary(end) {
                end -= 1;
            }
            cause.truncate(end);
            cause.push('…');
        }
        self.undecodable.push(Undecodable {
            topic,
            role,
            cause,
            count: 1,
            first_log_time: t,
        });
    }

    fn pop(&mut self) -> Option<Event> {
        let e = self.reorder.pop()?;
        if !matches!(e, Event::Decision(_)) {
            let t = e.log_time();
            match self.last_input {
                Some(last) if t < last => {
                    self.input_out_of_order.get_or_insert((t, last));
                }
                _ => self.last_input = Some(t),
            }
        }
        match &e {
            // An undecodable chunk is counted with its channel's errors.
            Event::Chunk(c) if c.actions.is_empty() => {}
            Event::Chunk(_) => self.events.chunks += 1,
            Event::Pose(_) => self.events.poses += 1,
            Event::Decision(_) => self.events.decisions += 1,
        }
        Some(e)
    }
}

impl Sink for EventSink {
    fn header(&mut self, profile: &str, library: &str) {
        self.profile = profile.to_string();
        self.library = library.to_string();
    }

    fn schema(&mut self, id: u16, name: &str, encoding: &str, data: &[u8]) {
        if id == 0 {
            self.note("a schema record with the reserved id 0 was ignored".into());
            return;
        }
        match self.schemas.get(&id) {
            Some(s) if s.name == name && s.encoding == encoding && s.data == data => {}
            Some(s) => {
                let n = format!(
                    "schema id {id} is defined twice differently ({} and {}); the first is used",
                    short(&s.name),
                    short(name)
                );
                self.note(n);
            }
            None => {
                let bytes = name.len() + encoding.len() + data.len();
                if !self.hold(bytes, || {
                    format!(
                        "schema record id {id} ({}, {} bytes)",
                        short(name),
                        data.len()
                    )
                }) {
                    return;
                }
                self.schemas.insert(
                    id,
                    SchemaInfo {
                        name: name.to_string(),
                        encoding: encoding.to_string(),
                        data: data.to_vec(),
                    },
                );
            }
        }
    }

    fn channel(&mut self, c: records::Channel) {
        if let Some(i) = self.channel_index(c.id) {
            if self.channels[i].record != c {
                let n = format!(
                    "channel id {} is defined twice differently ({} and {}); the first is used",
                    c.id,
                    short(&self.channels[i].record.topic),
                    short(&c.topic)
                );
                self.note(n);
            }
            return;
        }
        let bytes = 2 * (c.topic.len() + c.message_encoding.len())
            + c.metadata
                .iter()
                .map(|(k, v)| k.len() + v.len())
                .sum::<usize>()
            + std::mem::size_of::<ChannelState>();
        if !self.hold(bytes, || {
            format!("channel record id {} (topic {})", c.id, short(&c.topic))
        }) {
            return;
        }
        let schema = match c.schema_id {
            0 => Ok(None),
            id => self.schemas.get(&id).map(Some).ok_or(id),
        };
        let (schema_name, schema_encoding, binding) = match schema {
            Err(id) => (
                None,
                None,
                Binding::Unknown(format!("its schema (id {id}) is not defined in the log")),
            ),
            Ok(s) => {
                let r = s.map(|s| SchemaRef {
                    name: &s.name,
                    encoding: &s.encoding,
                    data: &s.data,
                });
                let b = decode::bind(&c.topic, &c.message_encoding, r.as_ref(), &self.overrides);
                (s.map(|s| s.name.clone()), s.map(|s| s.encoding.clone()), b)
            }
        };
        let index = self.channels.len();
        // Decisions that `copy_with_decisions` added (a replay's, not the robot's) are never
        // audited against unless named: a copy holds both, whatever their order.
        let binding = match binding {
            Binding::Bound(Role::Decisions, _)
                if c.topic == crate::format::REPLAY_DECISION_TOPIC
                    && self.overrides.topics[Role::Decisions.index()].is_none() =>
            {
                Binding::Unknown(format!(
                    "decisions added by a replay ({}); name the topic to read them",
                    c.topic
                ))
            }
            other => other,
        };
        let (usage, binding) = match binding {
            Binding::Bound(role, d) => match self.roles[role.index()] {
                None => {
                    self.roles[role.index()] = Some(index);
                    (ChannelUse::Used(role), Some((role, d)))
                }
                Some(other) => (
                    ChannelUse::NotUsed(format!(
                        "{role} are already read from {} (channel {}); name a topic to choose",
                        self.channels[other].report.topic, self.channels[other].report.id
                    )),
                    None,
                ),
            },
            Binding::Unreadable(why) | Binding::Unknown(why) => (ChannelUse::NotUsed(why), None),
        };
        let id = usize::from(c.id);
        if self.by_id.len() <= id {
            self.by_id.resize(id + 1, 0);
        }
        self.by_id[id] = index as u32 + 1;
        // Messages logged before their channel record could not be read: on a channel
        // replay uses they are skipped parts (as undecodable ones are), never silently
        // missing from the windows.
        let early = self.early.remove(&c.id);
        let early_messages = early.as_ref().map_or(0, |times| times.len() as u64);
        let mut early_errors = 0;
        if let (Some(times), Some((role, _))) = (&early, &binding) {
            let (role, topic) = (*role, short(&c.topic));
            for &t in times {
                self.undecodable(topic.clone(), role, "logged before its channel record", t);
                if role == Role::Actions {
                    // The chunk's window still exists (SPEC §4): invalid input, in place.
                    self.reorder.push(Event::Chunk(ChunkEvent {
                        log_time: t,
                        index: None,
                        actions: Vec::new(),
                    }));
                }
            }
            early_errors = early_messages;
            // Their times were held while the channel was unknown; the invalid chunks
            // pushed now are the reorder window's to count.
            self.held = self.held.saturating_sub(8 * times.len());
        } else if let Some(count) = early.map(|times| times.len()) {
            self.note(format!(
                "{count} messages on {} came before its channel record and were skipped",
                short(&c.topic)
            ));
        }
        self.channels.push(ChannelState {
            report: ChannelReport {
                id: c.id,
                topic: c.topic.clone(),
                message_encoding: c.message_encoding.clone(),
                schema_name,
                schema_encoding,
                messages: early_messages,
                declared_messages: None,
                usage,
                decoded: 0,
                errors: early_errors,
                first_error: (early_errors > 0).then(|| "logged before its channel record".into()),
            },
            record: c,
            binding,
        });
    }

    fn message(&mut self, h: &MessageHeader, data: &[u8]) {
        if self.over_budget.is_some() {
            return;
        }
        let t = h.log_time;
        self.time_range = Some(match self.time_range {
            None => (t, t),
            Some((a, b)) => (a.min(t), b.max(t)),
        });
        self.reorder.saw_time(t);
        let Some(i) = self.channel_index(h.channel_id) else {
            // Kept until the channel is declared (if ever): its time, counted in the budget.
            if self.hold(8, || format!("the message on channel id {} at log time {t} ns, logged before its channel record", h.channel_id)) {
                self.early.entry(h.channel_id).or_default().push(t);
            }
            return;
        };
        let ch = &mut self.channels[i];
        ch.report.messages += 1;
        let Some((role, decoder)) = &mut ch.binding else {
            return;
        };
        let role = *role;
        match decoder.decode(t, data, &mut self.conventions, &mut self.conventions_done) {
            Ok(event) => {
                ch.report.decoded += 1;
                let actions = match &event {
                    Event::Chunk(c) => Some(c.actions.len()),
                    _ => None,
                };
                self.reorder.push(event);
                if self.held.saturating_add(self.reorder.held_bytes) > self.budget {
                    let topic = short(&self.channels[i].report.topic);
                    let kind = match (actions, role) {
                        (Some(n), _) => format!("an action chunk of {n} actions"),
                        (None, Role::Poses) => "a pose".into(),
                        (None, _) => "a decision".into(),
                    };
                    self.check_budget(|| {
                        format!("the message on {topic} at log time {t} ns ({kind})")
                    });
                }
            }
            Err(e) => {
                ch.report.errors += 1;
                if ch.report.first_error.is_none() {
                    ch.report.first_error = Some(e.message().to_string());
                }
                // Named short: up to MAX_CAUSES entries per topic keep a copy.
                let topic = short(&ch.report.topic);
                self.undecodable(topic, role, e.message(), t);
                if role == Role::Actions {
                    // The chunk's window still exists: it is invalid input (SPEC §4), not a
                    // merge of its neighbours.
                    self.reorder.push(Event::Chunk(ChunkEvent {
                        log_time: t,
                        index: None,
                        actions: Vec::new(),
                    }));
                }
            }
        }
    }

    fn admit_metadata(&mut self, name: &str, cost: usize, at: u64) -> bool {
        if name != METADATA_NAME {
            // Only its name is kept: the map is never parsed.
            if self.other_metadata.len() < MAX_NOTES {
                self.other_metadata.push(short(name));
            }
            return false;
        }
        // The adp metadata is kept whole (merged record after record): counted.
        self.hold(cost, || {
            format!(
                "the metadata record {METADATA_NAME} at byte {at} (about {cost} bytes once \
                 parsed: its entries and 128 bytes for each)"
            )
        })
    }

    fn metadata(&mut self, m: records::Metadata) {
        if m.name != METADATA_NAME {
            if self.other_metadata.len() < MAX_NOTES {
                self.other_metadata.push(short(&m.name));
            }
            return;
        }
        let meta = LogMetadata::from_map(m.metadata);
        if let Some(v) = meta.format_version {
            if v != FORMAT_VERSION {
                self.note(format!(
                    "the adp metadata declares format version {v}; this reader knows version {FORMAT_VERSION}"
                ));
            }
        }
        match &mut self.metadata {
            Some(existing) => {
                // A key written again replaces its entry: what the entry held was counted
                // when it came, and is given back (a log that rewrites its task with every
                // window holds one entry, not millions).
                let (replaced, bytes) = existing.merge(meta);
                let freed = bytes + replaced * crate::walk::METADATA_ENTRY_BYTES;
                self.held = self.held.saturating_sub(freed);
            }
            None => self.metadata = Some(meta),
        }
    }

    fn statistics(&mut self, s: records::Statistics) {
        self.declared = s.channel_message_counts;
    }

    fn chunk_start(&mut self) {
        self.reorder.chunk_start();
    }

    fn chunk_end(&mut self) {
        self.reorder.chunk_end();
    }

    fn damaged(&mut self, damage: Damage) {
        if self.damaged.len() < MAX_DAMAGE_ENTRIES {
            self.damaged.push(damage);
        }
    }
}

/// Reads a log as [`Event`]s in log-time order, never holding more than a chunk (and the
/// reorder window) in memory.
///
/// Iterating yields every intact event; damage never stops the iterator with an error.
/// A message on the actions channel that cannot be decoded comes out as a chunk with no
/// actions at its log time (decoders never produce an empty chunk), so the windower keeps
/// its window and the gate fails safe on it; the [`ReadReport::undecodable`] entries say
/// why.
/// Afterwards (or at any point) [`report`](Self::report) says what was read, what was
/// skipped and, in [`ReadReport::ending`], where the data ended and why.
///
/// ```
/// use adp_log::{EpisodeWriter, Event, EventReader, ReadOptions};
/// let mut w = EpisodeWriter::new(std::io::Cursor::new(Vec::new()))?;
/// w.write_pose(0, [0.0, 0.0, 0.0], None)?;
/// w.write_chunk(1, &[[0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]; 8])?;
/// let bytes = w.finish()?.into_inner();
///
/// let mut reader = EventReader::new(bytes.as_slice(), &ReadOptions::default())?;
/// let events: Vec<Event> = reader.by_ref().collect();
/// assert_eq!(events.len(), 2);
/// assert!(matches!(&events[1], Event::Chunk(c) if c.omega() == 8));
/// assert!(reader.report().ending.unwrap().is_complete());
/// # Ok::<(), adp_log::Error>(())
/// ```
pub struct EventReader<R> {
    walker: Walker<R>,
    sink: EventSink,
    done: bool,
}

impl EventReader<File> {
    /// Opens a log file.
    pub fn open(path: impl AsRef<Path>, options: &ReadOptions) -> Result<Self> {
        let path = path.as_ref();
        let file = File::open(path).map_err(|source| Error::Open {
            path: path.to_path_buf(),
            source,
        })?;
        EventReader::new(file, options)
    }
}

impl<R: Read> EventReader<R> {
    /// Reads a log from any byte stream.
    pub fn new(input: R, options: &ReadOptions) -> Result<Self> {
        Ok(EventReader {
            walker: Walker::new(input, options.walk_options()?),
            sink: EventSink::new(
                options.overrides()?,
                options.reorder_window,
                options.max_memory,
            ),
            done: false,
        })
    }

    /// Messages of used channels that could not be decoded so far (cheap; the
    /// [`report`](Self::report) says which and why).
    pub fn undecodable(&self) -> u64 {
        self.sink.undecodable_total
    }

    /// The first cause of [`undecodable`](Self::undecodable) messages, if any.
    pub fn first_undecodable(&self) -> Option<&Undecodable> {
        self.sink.undecodable.first()
    }

    /// Which record went over [`ReadOptions::max_memory`], if one did: the reader
    /// stopped there (and dropped what it held), so the events read are not the log's.
    pub fn over_budget(&self) -> Option<&str> {
        self.sink.over_budget.as_deref()
    }

    /// The first action chunk or pose that came out of log-time order, if one did: `(its
    /// log time, the later time of one handed out before it)`. The gate's windows need
    /// inputs in order (decisions may come in any order: the audit pairs them by window).
    pub fn input_out_of_order(&self) -> Option<(u64, u64)> {
        self.sink.input_out_of_order
    }

    /// The episode's metadata as read so far.
    pub fn metadata(&self) -> Option<&LogMetadata> {
        self.sink.metadata.as_ref()
    }

    /// What has been read so far; complete once the iterator has ended.
    pub fn report(&self) -> ReadReport {
        let s = &self.sink;
        let mut notes = s.notes.clone();
        if self.walker.trailing() {
            notes.push(
                "bytes follow the log's closing magic and were not read (another log \
                 appended to this file?)"
                    .into(),
            );
        }
        let undeclared: u64 = s.early.values().map(|times| times.len() as u64).sum();
        if undeclared > 0 {
            notes.push(format!(
                "{undeclared} messages on channels the log never declared were skipped"
            ));
        }
        if self.done {
            for (role, topic) in [Role::Actions, Role::Poses, Role::Decisions]
                .iter()
                .zip(&s.overrides.topics)
            {
                if let Some(t) = topic {
                    if !s.channels.iter().any(|c| &c.report.topic == t) {
                        notes.push(format!("the {role} topic {t} is not in the log"));
                    }
                }
            }
        }
        let channels = s
            .channels
            .iter()
            .map(|c| {
                let mut r = c.report.clone();
                r.declared_messages = s.declared.get(&r.id).copied();
                r
            })
            .collect();
        ReadReport {
            bytes_read: self.walker.bytes_read(),
            ending: self.walker.ending().cloned(),
            damaged: s.damaged.clone(),
            undecodable: s.undecodable.clone(),
            channels,
            events: s.events,
            out_of_order: s.reorder.out_of_order,
            time_range: s.time_range,
            metadata: s.metadata.clone(),
            other_metadata: s.other_metadata.clone(),
            conventions: s.conventions.clone(),
            profile: s.profile.clone(),
            library: s.library.clone(),
            notes,
        }
    }
}

impl<R: Read> Iterator for EventReader<R> {
    type Item = Event;

    fn next(&mut self) -> Option<Event> {
        loop {
            if self.sink.over_budget.is_some() {
                self.done = true;
                self.sink.reorder.clear();
                return None;
            }
            if let Some(e) = self.sink.pop() {
                return Some(e);
            }
            if self.done {
                return None;
            }
            if !self.walker.step(&mut self.sink) {
                self.done = true;
                self.sink.reorder.finish();
            }
        }
    }
}

/// Reads a whole log file into memory as events, with its report.
pub fn read_events(
    path: impl AsRef<Path>,
    options: &ReadOptions,
) -> Result<(Vec<Event>, ReadReport)> {
    let mut reader = EventReader::open(path, options)?;
    let events: Vec<Event> = reader.by_ref().collect();
    Ok((events, reader.report()))
}

/// Reads a whole log and reports on it without keeping its events: every channel with
/// its schema, encoding, message count and whether replay can use it (and if not why),
/// the metadata, and how the file ended. What `adp-cli inspect` renders.
pub fn inspect(path: impl AsRef<Path>, options: &ReadOptions) -> Result<ReadReport> {
    let path = path.as_ref();
    let file = File::open(path).map_err(|source| Error::Open {
        path: path.to_path_buf(),
        source,
    })?;
    inspect_reader(file, options)
}

/// [`inspect`] over any byte stream.
pub fn inspect_reader<R: Read>(input: R, options: &ReadOptions) -> Result<ReadReport> {
    let mut reader = EventReader::new(input, options)?;
    for _ in reader.by_ref() {}
    if let Some(why) = reader.over_budget() {
        return Err(Error::OverBudget(why.to_string()));
    }
    Ok(reader.report())
}

#[cfg(test)]
mod tests {
    use super::without_position;

    #[test]
    fn causes_lose_only_a_trailing_position() {
        assert_eq!(
            without_position(
                "JSON: invalid type: string \"open\", expected f64 at line 1 column 141"
            ),
            "JSON: invalid type: string \"open\", expected f64"
        );
        assert_eq!(without_position("x at line 1 column"), "x at line 1 column");
        assert_eq!(
            without_position("x at line a column 2"),
            "x at line a column 2"
        );
        assert_eq!(without_position("no position"), "no position");
    }
}
