//! The gate loop: a log's chunks and poses, in log-time order, through a [`Gate`]
//! (SPEC §1 windows, §4 the gate).
//!
//! An [`Engine`] takes one input at a time and returns the decision it caused, if any. The
//! windows are cut by `adp-log`'s [`Windower`] (SPEC §1); the engine only feeds its cuts
//! into the gate:
//!
//! - **commanded mode**: each chunk is one window; [`Gate::step`] gives the next window's
//!   state at once. Poses are ignored.
//! - **observed mode, with chunks**: window `i` spans from the last pose logged before
//!   chunk `i`'s message to the last pose logged before chunk `i + 1`'s message, so the
//!   message of chunk `i + 1` closes window `i` ([`Gate::close_window`]). Poses before the
//!   first chunk: only the last one counts (the start of window 1). When the log ends,
//!   the open window closes only if it holds a pose after each of its chunk's actions.
//! - **observed mode, poses only**: the log is cut into windows of `ω` executed steps;
//!   the first pose is the start of window 1, and every `ω` poses after it close a
//!   window. A trailing, incomplete window decides nothing.
//!
//! "Before" means earlier in the log's order (log time, ties in file order), so a window's
//! last pose is also the next window's start, as [`Gate::observe`] carries it.
//!
//! The loop allocates nothing per window: chunks are borrowed, the gate reuses its
//! buffers, and a [`Record`] is a small `Copy` value.

use adp_core::config::Source;
use adp_core::{Decision, Gate};
pub use adp_log::Input;
use adp_log::{Opening, PoseEvent, WindowEnd, WindowSink, Windower, Windowing};

use crate::error::{ReplayError, Result};

/// A decision with the log time at which it was made: the time of the last message it
/// depends on (the closed window's chunk in commanded mode, its last pose in observed mode).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Record {
    /// Log time, ns.
    pub log_time: u64,
    /// The gate's decision (the state of window `decision.window`).
    pub decision: Decision,
}

/// Counts over a replay, for the summary.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Tally {
    /// Windows that ran (were opened by a chunk, or held at least one executed step).
    pub windows_run: u64,
    /// Of those, windows that ran pruned.
    pub pruned_run: u64,
    /// Decisions made (windows closed).
    pub decisions: u64,
    /// Decisions with reason `invalid_input`.
    pub invalid: u64,
    /// Decisions with reason `streak_reset`.
    pub resets: u64,
    /// Chunks read.
    pub chunks: u64,
    /// Poses read.
    pub poses: u64,
}

impl Tally {
    /// The pruned share `γ`: windows that ran pruned over windows that ran.
    pub fn pruned_share(&self) -> Option<f64> {
        (self.windows_run > 0).then(|| self.pruned_run as f64 / self.windows_run as f64)
    }

    /// Adds another tally (for totals over files).
    pub fn add(&mut self, other: &Tally) {
        self.windows_run += other.windows_run;
        self.pruned_run += other.pruned_run;
        self.decisions += other.decisions;
        self.invalid += other.invalid;
        self.resets += other.resets;
        self.chunks += other.chunks;
        self.poses += other.poses;
    }
}

/// The gate loop over one log (see the [module docs](self)): a [`Windower`] cuts the
/// inputs, and [`Feed`] turns its cuts into gate calls.
#[derive(Debug, Clone)]
pub struct Engine {
    windower: Windower,
    feed: Feed,
}

/// The gate side of the loop: what each cut of the windower asks of the gate.
#[derive(Debug, Clone)]
struct Feed {
    gate: Gate,
    mode: Source,
    tally: Tally,
    /// The decision the latest input caused (at most one per input).
    record: Option<Record>,
    /// Whether the open window's chunk could not be read (no actions): it closes as
    /// invalid input.
    invalid: bool,
}

impl Engine {
    /// A loop around `gate` fed from `mode`. `poses_only` is `Some(ω)` for an observed replay
    /// of a log that has no chunks.
    pub fn new(gate: Gate, mode: Source, poses_only: Option<usize>) -> Self {
        let windowing = match (mode, poses_only) {
            (Source::Observed, Some(omega)) => Windowing::BySteps { omega },
            _ => Windowing::ByChunks,
        };
        Engine {
            windower: Windower::new(windowing),
            feed: Feed {
                gate,
                mode,
                tally: Tally::default(),
                record: None,
                invalid: false,
            },
        }
    }

    /// The mode.
    pub fn mode(&self) -> Source {
        self.feed.mode
    }

    /// The gate.
    pub fn gate(&self) -> &Gate {
        &self.feed.gate
    }

    /// Counts so far.
    pub fn counts(&self) -> &Tally {
        &self.feed.tally
    }

    /// Feeds one input; returns the decision it caused, if any.
    ///
    /// Errors only when the gate refuses an input, which for a valid config happens when
    /// its `hypot` distance needs orientations the log lacks.
    #[inline]
    pub fn push(&mut self, input: Input<'_>) -> Result<Option<Record>> {
        match input {
            Input::Chunk { .. } => self.feed.tally.chunks += 1,
            Input::Pose(_) => self.feed.tally.poses += 1,
        }
        self.windower.push(input, &mut self.feed)?;
        Ok(self.feed.record.take())
    }

    /// Ends the log: the open window decides only if it closes (holds a pose after each
    /// of its chunk's actions, or ω steps).
    pub fn finish(&mut self) -> Result<Option<Record>> {
        self.windower.finish(&mut self.feed)?;
        Ok(self.feed.record.take())
    }
}

impl Feed {
    fn observed(&self) -> bool {
        self.mode == Source::Observed
    }

    fn tally_decision(&mut self, d: &Decision) {
        self.tally.decisions += 1;
        self.tally.invalid += u64::from(d.reason == adp_core::Reason::InvalidInput);
        self.tally.resets += u64::from(d.reason == adp_core::Reason::StreakReset);
    }

    fn observe(&mut self, pose: &PoseEvent) -> Result<()> {
        self.gate
            .observe(pose.position, pose.orientation)
            .map_err(|source| ReplayError::Refused {
                what: "pose",
                source,
            })
    }
}

impl WindowSink for Feed {
    type Error = ReplayError;

    fn open(&mut self, w: &Opening<'_>) -> Result<()> {
        // The window runs in the state the gate holds now.
        self.tally.windows_run += 1;
        self.tally.pruned_run += u64::from(self.gate.state().is_pruned());
        self.invalid = w.actions.is_some_and(<[_]>::is_empty);
        if self.observed() {
            // A later window's start pose is the previous one's last: the gate carries it.
            if let (true, Some(start)) = (w.fresh_start, &w.start) {
                self.observe(start)?;
            }
            return Ok(());
        }
        let actions = w.actions.unwrap_or_default();
        let decision = if actions.is_empty() {
            // An empty chunk (one the reader could not decode) is bad data, not a
            // programming error: fail safe.
            self.gate.decide(None)
        } else {
            self.gate
                .step(actions.as_flattened())
                .map_err(|source| ReplayError::Refused {
                    what: "chunk",
                    source,
                })?
        };
        self.tally_decision(&decision);
        self.record = Some(Record {
            log_time: w.log_time,
            decision,
        });
        Ok(())
    }

    fn pose(&mut self, pose: &PoseEvent) -> Result<()> {
        if self.observed() {
            self.observe(pose)?;
        }
        Ok(())
    }

    fn end(&mut self, end: &WindowEnd) -> Result<()> {
        if self.observed() && end.closed {
            let decision = if self.invalid {
                self.gate.close_window_invalid()
            } else {
                self.gate.close_window()
            };
            self.tally_decision(&decision);
            self.record = Some(Record {
                log_time: end.log_time,
                decision,
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use adp_core::{GateConfig, Reason, State};

    fn gate(preset: &str) -> Gate {
        Gate::new(GateConfig::preset(preset).unwrap()).unwrap()
    }

    fn pose(t: u64, x: f64) -> Input<'static> {
        Input::Pose(PoseEvent {
            log_time: t,
            step: None,
            position: [x, 0.0, 0.0],
            orientation: None,
        })
    }

    fn chunk_at(log_time: u64, actions: &[[f64; 7]]) -> Input<'_> {
        Input::Chunk {
            log_time,
            index: None,
            actions,
        }
    }

    #[test]
    fn commanded_each_chunk_decides() {
        let mut e = Engine::new(gate("paper"), Source::Commanded, None);
        let chunk = [[0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]; 8];
        for i in 0..5u64 {
            let r = e.push(chunk_at(i * 10, &chunk)).unwrap().unwrap();
            assert_eq!(r.decision.window, i + 2);
            assert_eq!(r.log_time, i * 10);
        }
        assert!(e.push(pose(1, 0.0)).unwrap().is_none());
        assert_eq!(e.finish().unwrap(), None);
        assert_eq!(e.counts().windows_run, 5);
        assert_eq!(e.counts().decisions, 5);
    }

    #[test]
    fn observed_windows_match_a_direct_gate() {
        // 4 chunks of ω = 2, poses: start + 2 per window, the last window complete.
        let omega = 2;
        let xs: Vec<f64> = (0..=8).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut direct = gate("official");
        direct.observe([xs[0], 0.0, 0.0], None).unwrap();
        let mut expected = Vec::new();
        for w in 0..4 {
            for k in 1..=omega {
                direct.observe([xs[w * omega + k], 0.0, 0.0], None).unwrap();
            }
            expected.push(direct.close_window());
        }
        let mut e = Engine::new(gate("official"), Source::Observed, None);
        let chunk = [[0.0; 7]; 2];
        let mut got = Vec::new();
        // An earlier pose before the start only: it must not count.
        assert!(e.push(pose(0, 5.0)).unwrap().is_none());
        e.push(pose(1, xs[0])).unwrap();
        let mut t = 2;
        for w in 0..4 {
            got.extend(e.push(chunk_at(t, &chunk)).unwrap());
            t += 1;
            for k in 1..=omega {
                assert!(e.push(pose(t, xs[w * omega + k])).unwrap().is_none());
                t += 1;
            }
        }
        got.extend(e.finish().unwrap());
        let got: Vec<Decision> = got.into_iter().map(|r| r.decision).collect();
        assert_eq!(got, expected);
        assert_eq!(e.counts().windows_run, 4);
    }

    #[test]
    fn incomplete_last_window_decides_nothing() {
        let mut e = Engine::new(gate("official"), Source::Observed, None);
        let chunk = [[0.0; 7]; 3];
        e.push(pose(0, 0.0)).unwrap();
        e.push(chunk_at(1, &chunk)).unwrap();
        e.push(pose(2, 0.1)).unwrap();
        e.push(pose(3, 0.2)).unwrap();
        assert_eq!(e.finish().unwrap(), None);
        assert_eq!(e.counts().windows_run, 1);
        assert_eq!(e.counts().decisions, 0);
    }

    #[test]
    fn poses_only_windows_of_omega() {
        let mut e = Engine::new(gate("official"), Source::Observed, Some(4));
        let mut decisions = 0;
        for i in 0..=10u64 {
            if let Some(r) = e.push(pose(i, i as f64 * 0.01)).unwrap() {
                decisions += 1;
                assert_eq!(r.log_time, i);
                assert_eq!(r.decision.reason, Reason::InsufficientHistory);
            }
        }
        assert_eq!(decisions, 2);
        assert_eq!(e.finish().unwrap(), None);
        // Two complete windows, one partial (steps 9 and 10) that ran.
        assert_eq!(e.counts().windows_run, 3);
    }

    #[test]
    fn empty_chunk_fails_safe() {
        let mut e = Engine::new(gate("paper"), Source::Commanded, None);
        let r = e.push(chunk_at(0, &[])).unwrap().unwrap();
        assert_eq!(r.decision.reason, Reason::InvalidInput);
        assert_eq!(r.decision.state, State::Full);
    }
}
