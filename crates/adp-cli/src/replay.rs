//! Replaying one log: read its events, choose the source of motion, run the gate loop,
//! audit the logged decisions, and hand everything to an [`Observer`] as it happens.
//!
//! Reading streams: the file is read in bounded pieces, events come out in log-time order,
//! and nothing per window is kept here but what the audit has not matched yet. The source
//! of motion is chosen from the first events (SPEC §4: the preset's own source when the
//! log has it, the other otherwise, unless the caller names one): the loop waits until it
//! has seen the kinds of event it needs to decide, holding at most [`LOOKAHEAD`] events;
//! past that it reads on to learn what the log holds and starts over in the right mode.

use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use adp_core::config::Source as MotionSource;
use adp_core::{Gate, GateConfig, State};
use adp_log::{Ending, Event, EventReader, LoggedDecision, ReadOptions, ReadReport, Role};
use anyhow::{Context, Result, anyhow, bail};
use indicatif::ProgressBar;

use crate::audit::{self, Audit, Logged, Replayed, Tolerance};
use crate::engine::{Engine, Input, Record, Tally};

/// Events held while the source of motion is not decided yet.
pub const LOOKAHEAD: usize = 4096;

/// Opens a stream of a log's bytes from its start (called again when the replay reads the
/// log a second time).
pub type OpenFn = dyn Fn() -> std::io::Result<Box<dyn Read + Send>> + Send + Sync;

/// A named stream a replay opens itself (a caller's file object, a network stream, ...).
#[derive(Clone)]
pub struct Opener {
    /// How the stream is named in reports.
    pub label: String,
    /// Opens it from the log's start.
    pub open: Arc<OpenFn>,
}

impl std::fmt::Debug for Opener {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Opener")
            .field("label", &self.label)
            .finish()
    }
}

/// Where a log's bytes come from.
#[derive(Debug, Clone)]
pub enum Source {
    /// A file.
    Path(PathBuf),
    /// Bytes in memory.
    Bytes(Arc<[u8]>),
    /// A stream, opened on demand.
    Stream(Opener),
}

impl Source {
    /// How the source is named in reports.
    pub fn label(&self) -> String {
        match self {
            Source::Path(p) => p.display().to_string(),
            Source::Bytes(_) => "<memory>".into(),
            Source::Stream(o) => o.label.clone(),
        }
    }

    fn reader(
        &self,
        options: &ReadOptions,
        progress: Option<&ProgressBar>,
    ) -> Result<EventReader<Box<dyn Read + Send>>> {
        let input: Box<dyn Read + Send> = match self {
            Source::Path(p) => {
                let file = File::open(p).with_context(|| format!("cannot open {}", p.display()))?;
                crate::commands::refuse_directory(p, &file)?;
                match progress {
                    Some(bar) => Box::new(Counting {
                        inner: file,
                        bar: bar.clone(),
                    }),
                    None => Box::new(file),
                }
            }
            Source::Bytes(b) => Box::new(std::io::Cursor::new(Arc::clone(b))),
            Source::Stream(o) => (o.open)().with_context(|| format!("cannot read {}", o.label))?,
        };
        Ok(EventReader::new(input, options)?)
    }
}

/// A reader that adds the bytes it reads to a progress bar.
struct Counting<R> {
    inner: R,
    bar: ProgressBar,
}

impl<R: Read> Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.bar.inc(n as u64);
        Ok(n)
    }
}

/// How to replay: the gate, the source of motion, the topics, the audit.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The gate's configuration.
    pub gate: GateConfig,
    /// How the configuration is named in reports (`official preset`, `config gate.toml`).
    pub gate_label: String,
    /// The source of motion the caller insists on, if any.
    pub mode: Option<MotionSource>,
    /// ω for logs with poses but no chunks (else the log's `omega` metadata).
    pub omega: Option<usize>,
    /// Topics and fields.
    pub read: ReadOptions,
    /// Whether to audit logged decisions.
    pub audit: bool,
    /// δ tolerance of the audit.
    pub tolerance: Tolerance,
    /// Stop (an error) at the first message of a used channel that cannot be decoded.
    pub strict: bool,
}

impl Setup {
    /// A setup for a named preset, with the defaults of everything else.
    pub fn preset(name: &str) -> Result<Self> {
        Ok(Setup {
            gate: GateConfig::preset(name)?,
            gate_label: format!("{name} preset"),
            mode: None,
            omega: None,
            read: ReadOptions::default(),
            audit: true,
            tolerance: Tolerance::default(),
            strict: false,
        })
    }

    fn preferred(&self) -> MotionSource {
        self.gate.source
    }
}

/// The topics a replay reads, as far as the reader knew them when the replay started.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Topics {
    /// Action chunks.
    pub actions: Option<String>,
    /// Poses.
    pub poses: Option<String>,
    /// Logged decisions.
    pub decisions: Option<String>,
}

impl Topics {
    fn from_report(r: &ReadReport) -> Self {
        let topic = |role| r.channel_for(role).map(|c| c.topic.clone());
        Topics {
            actions: topic(Role::Actions),
            poses: topic(Role::Poses),
            decisions: topic(Role::Decisions),
        }
    }
}

/// What an [`Observer`] learns when the replay starts.
#[derive(Debug, Clone)]
pub struct Start<'a> {
    /// The log's name.
    pub label: &'a str,
    /// The source of motion.
    pub mode: MotionSource,
    /// `Some(ω)` when an observed replay cuts a chunk-less log into windows of ω steps.
    pub poses_only: Option<usize>,
    /// Why this mode (e.g. "the preset's source" or "the log has no poses").
    pub mode_why: &'a str,
    /// The gate's configuration.
    pub gate: &'a GateConfig,
    /// How the configuration is named.
    pub gate_label: &'a str,
    /// The topics read.
    pub topics: &'a Topics,
    /// Log time of the first event, ns.
    pub first_time: Option<u64>,
    /// The state window 1 runs with.
    pub initial: State,
}

/// Receives a replay as it happens. Every method has a default that does nothing.
pub trait Observer {
    /// The replay starts (the mode is chosen).
    fn start(&mut self, _start: &Start<'_>) -> Result<()> {
        Ok(())
    }
    /// An event of the log, in log-time order (before the decision it may cause).
    fn event(&mut self, _event: &Event) -> Result<()> {
        Ok(())
    }
    /// A replayed decision.
    fn record(&mut self, _record: &Record) -> Result<()> {
        Ok(())
    }
}

/// An observer that does nothing.
#[derive(Debug, Default, Clone, Copy)]
pub struct Ignore;

impl Observer for Ignore {}

/// Whether the file's data was read whole.
#[derive(Debug, Clone, PartialEq)]
pub enum Integrity {
    /// Read to its end.
    Intact,
    /// Every message was read, but the summary or footer is damaged or missing.
    DataIntact(String),
    /// Data is missing: the file is cut or unfinished, or chunks were skipped.
    Damaged(String),
}

impl Integrity {
    /// Whether data is missing.
    pub fn is_damaged(&self) -> bool {
        matches!(self, Integrity::Damaged(_))
    }

    /// From a reader's report.
    pub fn of_report(report: &ReadReport) -> Self {
        let skipped = report.damaged.len();
        let skipped_note = || {
            let first = report
                .damaged
                .first()
                .map(|d| format!(" (first at {d})"))
                .unwrap_or_default();
            format!("{skipped} damaged part(s) skipped{first}")
        };
        match &report.ending {
            Some(Ending::EndedEarly(e)) if !e.after_data_end => {
                let mut s = format!("data ended at byte {}: {}", e.offset, e.reason);
                if skipped > 0 {
                    s.push_str("; ");
                    s.push_str(&skipped_note());
                }
                Integrity::Damaged(s)
            }
            _ if skipped > 0 => Integrity::Damaged(skipped_note()),
            Some(Ending::EndedEarly(e)) => Integrity::DataIntact(e.to_string()),
            _ => Integrity::Intact,
        }
    }
}

/// The result of replaying one log.
#[derive(Debug, Clone)]
pub struct FileReport {
    /// The source of motion used.
    pub mode: MotionSource,
    /// `Some(ω)` for a chunk-less observed replay.
    pub poses_only: Option<usize>,
    /// The topics read.
    pub topics: Topics,
    /// Counts.
    pub tally: Tally,
    /// The state window 1 ran with.
    pub initial: State,
    /// The audit, when the log holds decisions and auditing is on.
    pub audit: Option<audit::Report>,
    /// Whether the data was read whole.
    pub integrity: Integrity,
    /// The reader's report.
    pub read: ReadReport,
    /// Log time of the first event, ns.
    pub first_time: Option<u64>,
    /// When the log's metadata names the gate it ran with and that gate differs from the
    /// replay's: what to try instead.
    pub config_hint: Option<String>,
}

impl FileReport {
    /// Undecodable messages the windows depend on: action chunks (each replayed as an
    /// `invalid_input` window) when windows are cut by chunks, poses (steps missing from
    /// their window) in observed mode. Undecodable decisions only leave the audit a window
    /// short, and are not counted here.
    pub fn undecodable_in_windows(&self) -> u64 {
        self.read
            .undecodable
            .iter()
            .filter(|u| match u.role {
                Role::Actions => self.poses_only.is_none(),
                Role::Poses => self.mode == MotionSource::Observed,
                Role::Decisions => false,
            })
            .map(|u| u.count)
            .sum()
    }
}

/// A hint when the log's metadata names a gate other than the replay's.
fn config_hint(read: &ReadReport, gate: &GateConfig) -> Option<String> {
    let meta = read.metadata.as_ref()?;
    if let Some(cfg) = meta.config() {
        if let Ok(c) = adp_core::Config::from_json_str(cfg) {
            if &c.gate != gate {
                return Some(
                    "the log's metadata holds the config it ran with, and it differs from this \
                     replay's gate: save the metadata's config to a file and pass it with --config"
                        .into(),
                );
            }
            return None;
        }
    }
    let name = meta.preset()?;
    match GateConfig::preset(name) {
        Ok(g) if &g != gate => Some(format!(
            "the log's metadata says it ran with the {name} preset, whose gate differs from this \
             replay's: try --preset {name}"
        )),
        _ => None,
    }
}

#[derive(Debug, Default, Clone, Copy)]
struct Seen {
    chunks: bool,
    poses: bool,
    decisions: bool,
}

impl Seen {
    fn add(&mut self, e: &Event) {
        match e {
            Event::Chunk(_) => self.chunks = true,
            Event::Pose(_) => self.poses = true,
            Event::Decision(_) => self.decisions = true,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Plan {
    mode: MotionSource,
    /// Observed without chunks: cut poses into windows (ω found later).
    poses_only: bool,
    why: &'static str,
}

/// The mode, once the events seen so far decide it (`at_end`: no more will come).
fn decide(setup: &Setup, seen: Seen, at_end: bool) -> Option<Plan> {
    let plan = |mode, poses_only, why| {
        Some(Plan {
            mode,
            poses_only,
            why,
        })
    };
    match setup.mode {
        Some(MotionSource::Commanded) => plan(MotionSource::Commanded, false, "asked for (--mode)"),
        Some(MotionSource::Observed) if seen.chunks && seen.poses => {
            plan(MotionSource::Observed, false, "asked for (--mode)")
        }
        Some(MotionSource::Observed) if at_end && seen.poses => plan(
            MotionSource::Observed,
            true,
            "asked for (--mode); the log has no action chunks",
        ),
        Some(MotionSource::Observed) => None,
        None => match setup.preferred() {
            MotionSource::Observed if seen.poses && seen.chunks => {
                plan(MotionSource::Observed, false, "the config's source")
            }
            MotionSource::Commanded if seen.chunks => {
                plan(MotionSource::Commanded, false, "the config's source")
            }
            _ if !at_end => None,
            MotionSource::Observed if seen.poses => plan(
                MotionSource::Observed,
                true,
                "the config's source; the log has no action chunks",
            ),
            // Poses the user pointed at (--field pose=…, --pose-topic) that never
            // decoded are an error, not a silent switch to commanded mode.
            MotionSource::Observed if seen.chunks && !named_poses(setup) => plan(
                MotionSource::Commanded,
                false,
                "the log has no poses for the config's source (observed)",
            ),
            MotionSource::Commanded if seen.poses && !named_actions(setup) => plan(
                MotionSource::Observed,
                true,
                "the log has no action chunks for the config's source (commanded)",
            ),
            _ => None,
        },
    }
}

/// Whether the user named where the poses are (`--field pose=…`, `--pose-topic`).
fn named_poses(setup: &Setup) -> bool {
    setup.read.pose_field.is_some() || setup.read.pose_topic.is_some()
}

/// Whether the user named where the action chunks are.
fn named_actions(setup: &Setup) -> bool {
    setup.read.actions_field.is_some() || setup.read.actions_topic.is_some()
}

/// The first decoding error on the channel read for poses (or actions), for messages.
fn first_decode_error(reader: &EventReader<Box<dyn Read + Send>>, poses: bool) -> String {
    let report = reader.report();
    let role = if poses { Role::Poses } else { Role::Actions };
    report
        .channels
        .iter()
        .filter(|c| c.errors > 0 && c.usage == adp_log::ChannelUse::Used(role))
        .find_map(|c| {
            c.first_error.as_ref().map(|e| {
                format!(
                    ": {} of {} messages on {} could not be decoded ({})",
                    c.errors,
                    c.messages,
                    c.topic,
                    adp_core::error::brief(e)
                )
            })
        })
        .unwrap_or_default()
}

/// With [`Setup::strict`]: an error at the first undecodable message read so far.
fn check_strict(reader: &EventReader<Box<dyn Read + Send>>, setup: &Setup) -> Result<()> {
    if !setup.strict || reader.undecodable() == 0 {
        return Ok(());
    }
    match reader.first_undecodable() {
        Some(u) => bail!(
            "--strict: a message on {} ({}) at log time {} ns could not be decoded: {}",
            u.topic,
            u.role,
            u.first_log_time,
            adp_core::error::brief(&u.cause)
        ),
        None => bail!("--strict: a message could not be decoded"),
    }
}

/// Why nothing could be replayed: no chunk and no pose, or no pose for `--mode observed`.
fn nothing_to_replay(
    reader: &EventReader<Box<dyn Read + Send>>,
    setup: &Setup,
    seen: Seen,
) -> anyhow::Error {
    if setup.mode.is_none() && seen.chunks && !seen.poses && named_poses(setup) {
        return anyhow!(
            "no pose decoded where --field/--pose-topic point{}; give the right path, or \
             --mode commanded to replay the action chunks",
            first_decode_error(reader, true)
        );
    }
    if setup.mode.is_none() && seen.poses && !seen.chunks && named_actions(setup) {
        return anyhow!(
            "no action chunk decoded where --field/--actions-topic point{}; give the right \
             path, or --mode observed to replay the poses",
            first_decode_error(reader, false)
        );
    }
    if setup.mode == Some(MotionSource::Observed) && seen.chunks && !seen.poses {
        return anyhow!(
            "nothing to replay in observed mode (--mode observed): the log has action chunks but no poses"
        );
    }
    let report = reader.report();
    if let Some(Ending::EndedEarly(e)) = &report.ending {
        if report.events.total() == 0 && report.channels.is_empty() {
            return anyhow!("{}", e.reason);
        }
    }
    if seen.decisions {
        return anyhow!("the log holds decisions but no action chunks or poses to replay");
    }
    match report.no_events_reason() {
        Some(why) => anyhow!("nothing to replay: {why}"),
        None => anyhow!("nothing to replay: the log holds no action chunks or poses"),
    }
}

/// Replays one log (see the [module docs](self)).
///
/// Errors (bad input, exit code 2) when the file cannot be opened, holds nothing to
/// replay, or no window closed; damage inside the file is reported in
/// [`FileReport::integrity`] instead.
pub fn replay(source: &Source, setup: &Setup, observer: &mut dyn Observer) -> Result<FileReport> {
    replay_with_progress(source, setup, observer, None)
}

/// [`replay`], adding the bytes read to a progress bar.
pub fn replay_with_progress(
    source: &Source,
    setup: &Setup,
    observer: &mut dyn Observer,
    progress: Option<&ProgressBar>,
) -> Result<FileReport> {
    let mut reader = source.reader(&setup.read, progress)?;
    let mut buffer: Vec<Event> = Vec::new();
    let mut seen = Seen::default();
    let mut plan = None;
    let mut exhausted = false;
    while plan.is_none() {
        plan = decide(setup, seen, exhausted);
        if plan.is_some() || exhausted {
            break;
        }
        if buffer.len() >= LOOKAHEAD {
            // Undecided after many events: learn what the log holds, then start over.
            while let Some(e) = reader.next() {
                check_strict(&reader, setup)?;
                seen.add(&e);
            }
            check_strict(&reader, setup)?;
            plan = decide(setup, seen, true);
            let Some(p) = plan else {
                return Err(nothing_to_replay(&reader, setup, seen));
            };
            if let (Some(bar), Source::Path(p)) = (progress, source) {
                // The file is read a second time.
                bar.inc_length(std::fs::metadata(p).map(|m| m.len()).unwrap_or(0));
            }
            reader = source.reader(&setup.read, progress)?;
            buffer.clear();
            return run(source, setup, observer, reader, buffer, p);
        }
        let next = reader.next();
        check_strict(&reader, setup)?;
        match next {
            Some(e) => {
                seen.add(&e);
                buffer.push(e);
            }
            None => exhausted = true,
        }
    }
    let Some(plan) = plan else {
        return Err(nothing_to_replay(&reader, setup, seen));
    };
    run(source, setup, observer, reader, buffer, plan)
}

fn logged(log_time: u64, d: &LoggedDecision) -> Logged {
    Logged {
        window: d.window,
        log_time,
        state: d.state,
        reason: Some(d.reason),
        delta: d.delta,
    }
}

fn run(
    source: &Source,
    setup: &Setup,
    observer: &mut dyn Observer,
    mut reader: EventReader<Box<dyn Read + Send>>,
    buffer: Vec<Event>,
    plan: Plan,
) -> Result<FileReport> {
    let omega = if plan.poses_only {
        let omega = setup
            .omega
            .or_else(|| reader.metadata().and_then(|m| m.omega()));
        Some(omega.ok_or_else(|| {
            anyhow!("the log has poses but no action chunks: give the window length with --omega N")
        })?)
    } else {
        None
    };
    let gate = Gate::new(setup.gate.clone()).context("invalid gate config")?;
    let initial = gate.state();
    let mut engine = Engine::new(gate, plan.mode, omega);
    let mut audit = setup
        .audit
        .then(|| Audit::new(setup.tolerance).with_initial(initial));
    let topics = Topics::from_report(&reader.report());
    let first_time = buffer.first().map(Event::log_time);
    let label = source.label();
    let mut started = false;
    let mut first_time = first_time;
    let mut audited = false;

    let mut handle = |e: &Event,
                      observer: &mut dyn Observer,
                      engine: &mut Engine,
                      audit: &mut Option<Audit>|
     -> Result<()> {
        if !started {
            started = true;
            first_time = first_time.or(Some(e.log_time()));
            observer.start(&Start {
                label: &label,
                mode: plan.mode,
                poses_only: omega,
                mode_why: plan.why,
                gate: &setup.gate,
                gate_label: &setup.gate_label,
                topics: &topics,
                first_time,
                initial,
            })?;
        }
        observer.event(e)?;
        let Some(input) = Input::of(e) else {
            if let (Event::Decision(d), Some(a)) = (e, audit.as_mut()) {
                audited = true;
                a.logged(logged(d.log_time, &d.decision));
            }
            return Ok(());
        };
        if let Some(r) = engine.push(input)? {
            if let Some(a) = audit.as_mut() {
                a.replayed(Replayed::from_decision(r.log_time, &r.decision));
            }
            observer.record(&r)?;
        }
        Ok(())
    };

    for e in &buffer {
        handle(e, observer, &mut engine, &mut audit)?;
    }
    drop(buffer);
    while let Some(e) = reader.next() {
        check_strict(&reader, setup)?;
        handle(&e, observer, &mut engine, &mut audit)?;
    }
    check_strict(&reader, setup)?;
    if let Some(r) = engine.finish()? {
        if let Some(a) = audit.as_mut() {
            a.replayed(Replayed::from_decision(r.log_time, &r.decision));
        }
        if started {
            observer.record(&r)?;
        }
    }
    let read = reader.report();
    let integrity = Integrity::of_report(&read);
    let tally = *engine.counts();
    if omega.is_none() && tally.chunks > 0 && read.events.chunks == 0 {
        // Every window would be invalid input: say what is wrong with the chunks.
        let why = read
            .undecodable
            .iter()
            .filter(|u| u.role == Role::Actions)
            .map(|u| format!("{} × {}", u.count, adp_core::error::brief(&u.cause)))
            .collect::<Vec<_>>()
            .join("; ");
        let topic = read
            .channel_for(Role::Actions)
            .map_or("the actions topic", |c| c.topic.as_str());
        bail!(
            "none of the {} action chunks on {topic} could be decoded ({why}); check the \
             log's chunk format, or point --field actions=PATH / --actions-topic at them",
            tally.chunks
        );
    }
    if tally.decisions == 0 {
        let mut why = match (plan.mode, omega) {
            (MotionSource::Commanded, _) => format!(
                "no window closed: the log has no action chunks to replay in commanded mode ({} poses)",
                tally.poses
            ),
            (MotionSource::Observed, Some(w)) => format!(
                "no window closed: {} poses are fewer than one window of ω = {w} steps after a start pose",
                tally.poses
            ),
            (MotionSource::Observed, None) => format!(
                "no window closed: {} chunks and {} poses make no complete window (a pose after each action)",
                tally.chunks, tally.poses
            ),
        };
        if let Integrity::Damaged(d) = &integrity {
            why.push_str("; ");
            why.push_str(d);
        }
        bail!(why);
    }
    let audit = match audit {
        Some(a) if audited => Some(a.finish(integrity.is_damaged())),
        _ => None,
    };
    Ok(FileReport {
        mode: plan.mode,
        poses_only: omega,
        topics: Topics {
            // Channels seen after the start are known now.
            ..Topics::from_report(&read)
        },
        tally,
        initial,
        audit,
        integrity,
        config_hint: config_hint(&read, &setup.gate),
        read,
        first_time,
    })
}

/// Replays a file with no observer (for tests and benchmarks).
pub fn replay_path(path: &Path, setup: &Setup) -> Result<FileReport> {
    replay(&Source::Path(path.to_path_buf()), setup, &mut Ignore)
}
