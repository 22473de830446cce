//! Replaying one log: read its events, choose the source of motion, run the gate loop,
//! audit the logged decisions, and hand everything to an [`Observer`] as it happens.
//!
//! Reading streams: the file is read in bounded pieces, events come out in log-time order,
//! and nothing per window is kept here but what the audit has not matched yet. The source
//! of motion is chosen from the first events (SPEC §4: the preset's own source when the
//! log has it, the other otherwise, unless the caller names one): the loop waits until it
//! has seen the kinds of event it needs to decide, holding at most [`LOOKAHEAD`] events;
//! past that it reads on to learn what the log holds and starts over in the right mode.

use adp_core::Gate;
use adp_core::config::Source as MotionSource;
use adp_log::{EndReason, Ending, Event, Input, LogMetadata, Role};

use crate::audit::{Audit, Logged, Replayed};
use crate::engine::Engine;
use crate::error::{ReplayError, Result};
use crate::observer::{Ignore, Observer, Start};
use crate::options::ReplayOptions;
use crate::report::{self, FileReport, Integrity, Topics};
use crate::source::{Events, LogSource, Pass, Progress};

/// Events held while the source of motion is not decided yet.
pub const LOOKAHEAD: usize = 4096;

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

/// The source of motion a replay runs on, and why.
#[derive(Debug, Clone, Copy)]
struct Motion {
    mode: MotionSource,
    /// Observed without chunks: cut poses into windows (ω found later).
    poses_only: bool,
    why: &'static str,
}

/// The mode, once the events seen so far decide it (`at_end`: no more will come).
fn decide(options: &ReplayOptions, seen: Seen, at_end: bool) -> Option<Motion> {
    let motion = |mode, poses_only, why| {
        Some(Motion {
            mode,
            poses_only,
            why,
        })
    };
    match options.mode {
        Some(MotionSource::Commanded) => {
            motion(MotionSource::Commanded, false, "asked for (--mode)")
        }
        Some(MotionSource::Observed) if seen.chunks && seen.poses => {
            motion(MotionSource::Observed, false, "asked for (--mode)")
        }
        Some(MotionSource::Observed) if at_end && seen.poses => motion(
            MotionSource::Observed,
            true,
            "asked for (--mode); the log has no action chunks",
        ),
        Some(MotionSource::Observed) => None,
        None => match options.gate.source {
            MotionSource::Observed if seen.poses && seen.chunks => {
                motion(MotionSource::Observed, false, "the config's source")
            }
            MotionSource::Commanded if seen.chunks => {
                motion(MotionSource::Commanded, false, "the config's source")
            }
            _ if !at_end => None,
            MotionSource::Observed if seen.poses => motion(
                MotionSource::Observed,
                true,
                "the config's source; the log has no action chunks",
            ),
            // Poses the user pointed at (--field pose=…, --pose-topic) that never
            // decoded are an error, not a silent switch to commanded mode.
            MotionSource::Observed if seen.chunks && !named_poses(options) => motion(
                MotionSource::Commanded,
                false,
                "the log has no poses for the config's source (observed)",
            ),
            MotionSource::Commanded if seen.poses && !named_actions(options) => motion(
                MotionSource::Observed,
                true,
                "the log has no action chunks for the config's source (commanded)",
            ),
            _ => None,
        },
    }
}

/// Whether the user named where the poses are (`--field pose=…`, `--pose-topic`).
fn named_poses(options: &ReplayOptions) -> bool {
    options.read.pose_field.is_some() || options.read.pose_topic.is_some()
}

/// Whether the user named where the action chunks are.
fn named_actions(options: &ReplayOptions) -> bool {
    options.read.actions_field.is_some() || options.read.actions_topic.is_some()
}

/// The first decoding error on the channel read for poses (or actions), for messages.
fn first_decode_error(reader: &Events<'_>, poses: bool) -> String {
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

/// An error when the reader went over its byte budget or handed out an input out of
/// log-time order; with [`ReplayOptions::strict`],
/// at the first undecodable message read so far.
fn check_strict(reader: &Events<'_>, options: &ReplayOptions) -> Result<()> {
    if let Some(why) = reader.over_budget() {
        return Err(ReplayError::Log(adp_log::Error::OverBudget(
            why.to_string(),
        )));
    }
    if let Some((t, later)) = reader.input_out_of_order() {
        return Err(ReplayError::OutOfOrder(format!(
            "the log cannot be replayed in log-time order: an input at log time {t} ns came \
             after one at {later} ns had been replayed: its log times go back (a clock \
             reset while logging, or chunks that overlap in time more than the reader puts \
             back in order: it holds {} events or {} MiB, --max-memory); rewrite the log \
             in time order",
            options.read.reorder_window,
            options.read.max_memory >> 20
        )));
    }
    if !options.strict || reader.undecodable() == 0 {
        return Ok(());
    }
    match reader.first_undecodable() {
        Some(u) => Err(ReplayError::Strict(format!(
            "--strict: a message on {} ({}) at log time {} ns could not be decoded: {}",
            u.topic,
            u.role,
            u.first_log_time,
            adp_core::error::brief(&u.cause)
        ))),
        None => Err(ReplayError::Strict(
            "--strict: a message could not be decoded".into(),
        )),
    }
}

/// Nothing could be replayed, for `why`: a damaged file when data was lost (where the
/// data ended is said), bad input otherwise.
fn nothing(read: &adp_log::ReadReport, why: String) -> ReplayError {
    // A topic named on the command line that the log lacks is the likeliest reason.
    let missing: Vec<&str> = read
        .notes
        .iter()
        .filter(|n| n.contains(" topic ") && n.ends_with("is not in the log"))
        .map(String::as_str)
        .collect();
    let why = if missing.is_empty() {
        why
    } else {
        format!("{why}; {}", missing.join("; "))
    };
    // Data was lost: parts skipped, or the file cut inside a record after an intact
    // one. A file that is empty, not MCAP, noise after the magic, or unfinished at a
    // record's end lost nothing it can be known to have held: bad input.
    let lost = !read.damaged.is_empty()
        || matches!(
            &read.ending,
            Some(Ending::EndedEarly(e)) if e.offset > MAGIC_LEN && matches!(
                e.reason,
                EndReason::Truncated { .. } | EndReason::UnfinishedChunk | EndReason::Damaged(_)
            )
        );
    match Integrity::of_report(read) {
        Integrity::Damaged(damage) if lost => {
            // The damage says why itself ("data ended at byte N: <why>").
            let why = match &read.ending {
                Some(Ending::EndedEarly(e)) if e.reason.to_string() == why => {
                    "nothing intact to replay".into()
                }
                _ => why,
            };
            ReplayError::NothingIntact { why, damage }
        }
        _ => ReplayError::NothingToReplay(why),
    }
}

/// Why nothing could be replayed: no chunk and no pose, or no pose for `--mode observed`;
/// a damaged file when damage is why.
fn nothing_to_replay(reader: &Events<'_>, options: &ReplayOptions, seen: Seen) -> ReplayError {
    match why_nothing(reader, options, seen) {
        ReplayError::NothingToReplay(why) => nothing(&reader.report(), why),
        e => e,
    }
}

fn why_nothing(reader: &Events<'_>, options: &ReplayOptions, seen: Seen) -> ReplayError {
    let nothing = |why: String| ReplayError::NothingToReplay(why);
    if options.mode.is_none() && seen.chunks && !seen.poses && named_poses(options) {
        return nothing(format!(
            "no pose decoded where --field/--pose-topic point{}; give the right path, or \
             --mode commanded to replay the action chunks",
            first_decode_error(reader, true)
        ));
    }
    if options.mode.is_none() && seen.poses && !seen.chunks && named_actions(options) {
        return nothing(format!(
            "no action chunk decoded where --field/--actions-topic point{}; give the right \
             path, or --mode observed to replay the poses",
            first_decode_error(reader, false)
        ));
    }
    if options.mode == Some(MotionSource::Observed) && seen.chunks && !seen.poses {
        return nothing(
            "nothing to replay in observed mode (--mode observed): the log has action chunks but no poses"
                .into(),
        );
    }
    let report = reader.report();
    if let Some(Ending::EndedEarly(e)) = &report.ending {
        if report.events.total() == 0 && report.channels.is_empty() {
            return nothing(e.reason.to_string());
        }
    }
    if seen.decisions {
        return nothing("the log holds decisions but no action chunks or poses to replay".into());
    }
    match report.no_events_reason() {
        Some(why) => nothing(format!("nothing to replay: {why}")),
        None => nothing("nothing to replay: the log holds no action chunks or poses".into()),
    }
}

/// The length of MCAP's magic bytes, where a file's first record starts.
const MAGIC_LEN: u64 = 8;

/// Replays one log (see the [module docs](self)).
///
/// # Errors
/// Bad input (the CLI's exit code 2): the file cannot be opened, holds nothing to replay,
/// or no window closed; damage inside the file is reported in [`FileReport::integrity`]
/// instead. An observer's error stops the replay ([`ReplayError::Observer`]).
pub fn replay(
    source: &LogSource,
    options: &ReplayOptions,
    observer: &mut dyn Observer,
) -> Result<FileReport> {
    replay_with_progress(source, options, observer, None)
}

/// [`replay`], telling `progress` the bytes read.
///
/// # Errors
/// As [`replay`].
pub fn replay_with_progress(
    source: &LogSource,
    options: &ReplayOptions,
    observer: &mut dyn Observer,
    progress: Option<&dyn Progress>,
) -> Result<FileReport> {
    let source = &source.opened()?;
    let mut reader = source.events(&options.read, progress, Pass::First)?;
    let mut buffer: Vec<Event> = Vec::new();
    let mut seen = Seen::default();
    let mut motion = None;
    let mut exhausted = false;
    while motion.is_none() {
        motion = decide(options, seen, exhausted);
        if motion.is_some() || exhausted {
            break;
        }
        if buffer.len() >= LOOKAHEAD {
            // Undecided after many events: learn what the log holds, then start over.
            while let Some(e) = reader.next() {
                check_strict(&reader, options)?;
                seen.add(&e);
            }
            check_strict(&reader, options)?;
            motion = decide(options, seen, true);
            let Some(p) = motion else {
                return Err(nothing_to_replay(&reader, options, seen));
            };
            // What the second reading needs before it reads it: ω from the metadata.
            let omega = reader.metadata().and_then(LogMetadata::omega);
            reader = source.events(&options.read, progress, Pass::Again)?;
            if let Some(progress) = progress {
                // The file is read a second time.
                progress.again(source.size());
            }
            buffer.clear();
            return run(source, options, observer, reader, buffer, p, omega);
        }
        let next = reader.next();
        check_strict(&reader, options)?;
        match next {
            Some(e) => {
                seen.add(&e);
                buffer.push(e);
            }
            None => exhausted = true,
        }
    }
    let Some(motion) = motion else {
        return Err(nothing_to_replay(&reader, options, seen));
    };
    run(source, options, observer, reader, buffer, motion, None)
}

fn run(
    source: &LogSource,
    options: &ReplayOptions,
    observer: &mut dyn Observer,
    mut reader: Events<'_>,
    buffer: Vec<Event>,
    motion: Motion,
    first_pass_omega: Option<usize>,
) -> Result<FileReport> {
    let omega = if motion.poses_only {
        let omega = options
            .omega
            .or(first_pass_omega)
            .or_else(|| reader.metadata().and_then(|m| m.omega()));
        Some(omega.ok_or_else(|| {
            nothing(
                &reader.report(),
                "the log has poses but no action chunks: give the window length with --omega N"
                    .into(),
            )
        })?)
    } else {
        None
    };
    let gate = Gate::new(options.gate.clone()).map_err(ReplayError::InvalidGate)?;
    let initial = gate.state();
    let mut engine = Engine::new(gate, motion.mode, omega);
    let mut audit = options
        .audit
        .then(|| Audit::new(options.tolerance).with_initial(initial));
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
                mode: motion.mode,
                poses_only: omega,
                mode_why: motion.why,
                gate: &options.gate,
                gate_label: &options.gate_label,
                topics: &topics,
                first_time,
                initial,
            })?;
        }
        observer.event(e)?;
        let Some(input) = Input::of(e) else {
            if let (Event::Decision(d), Some(a)) = (e, audit.as_mut()) {
                audited = true;
                a.logged(Logged::of(d.log_time, &d.decision));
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
        check_strict(&reader, options)?;
        handle(&e, observer, &mut engine, &mut audit)?;
    }
    check_strict(&reader, options)?;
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
        return Err(ReplayError::NothingToReplay(format!(
            "none of the {} action chunks on {topic} could be decoded ({why}); check the \
             log's chunk format, or point --field actions=PATH / --actions-topic at them",
            tally.chunks
        )));
    }
    if tally.decisions == 0 {
        let why = match (motion.mode, omega) {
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
        return Err(nothing(&read, why));
    }
    let audit = match audit {
        Some(a) if audited => Some(a.finish(integrity.is_damaged())),
        _ => None,
    };
    Ok(FileReport {
        mode: motion.mode,
        poses_only: omega,
        topics: Topics {
            // Channels seen after the start are known now.
            ..Topics::from_report(&read)
        },
        tally,
        initial,
        audit,
        integrity,
        config_hint: report::config_hint(&read, &options.gate),
        read,
        first_time,
    })
}

/// Replays a file with no observer (for tests and benchmarks).
///
/// # Errors
/// As [`replay`].
pub fn replay_path(path: &std::path::Path, options: &ReplayOptions) -> Result<FileReport> {
    replay(&LogSource::Path(path.to_path_buf()), options, &mut Ignore)
}
