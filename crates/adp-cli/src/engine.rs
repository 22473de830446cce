//! The gate loop: a log's chunks and poses, in log-time order, through a [`Gate`]
//! (SPEC §1 windows, §4 the gate).
//!
//! An [`Engine`] takes one input at a time and returns the decision it caused, if any:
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

use adp_core::{Decision, Gate};
use anyhow::{Context, Result};

/// Where the gate's motion comes from (SPEC §2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Commanded action chunks through forward kinematics (the paper).
    Commanded,
    /// Observed end-effector poses (the reference code).
    Observed,
}

impl Mode {
    /// `"commanded"` or `"observed"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Commanded => "commanded",
            Mode::Observed => "observed",
        }
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One input of the loop, borrowed from the reader's event.
#[derive(Debug, Clone, Copy)]
pub enum Input<'a> {
    /// An action chunk: `ω` actions `[Δx, Δy, Δz, Δφ, Δθ, Δψ, g]`.
    Chunk {
        /// Log time of the chunk's message, ns.
        log_time: u64,
        /// The actions.
        actions: &'a [[f64; 7]],
    },
    /// An observed end-effector pose.
    Pose {
        /// Log time of the pose's message, ns.
        log_time: u64,
        /// Position, metres.
        position: [f64; 3],
        /// Orientation quaternion `[x, y, z, w]`, when logged.
        orientation: Option<[f64; 4]>,
    },
}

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

/// The gate loop over one log (see the [module docs](self)).
#[derive(Debug, Clone)]
pub struct Engine {
    gate: Gate,
    mode: Mode,
    /// Observed mode without chunks: ω.
    poses_only: Option<usize>,
    tally: Tally,
    /// Observed mode: the latest pose before the first chunk.
    pending_start: Option<([f64; 3], Option<[f64; 4]>, u64)>,
    /// A window is open (observed mode).
    open: bool,
    /// Actions of the open window's chunk (observed mode).
    open_omega: usize,
    /// Points of the open window, its start included (observed mode).
    open_points: usize,
    /// The open window's state has been counted in the tally.
    open_counted: bool,
    /// Log time of the open window's latest message.
    open_time: u64,
}

impl Engine {
    /// A loop around `gate` in `mode`. `poses_only` is `Some(ω)` for an observed replay
    /// of a log that has no chunks.
    pub fn new(gate: Gate, mode: Mode, poses_only: Option<usize>) -> Self {
        Engine {
            gate,
            mode,
            poses_only: if mode == Mode::Observed {
                poses_only
            } else {
                None
            },
            tally: Tally::default(),
            pending_start: None,
            open: false,
            open_omega: 0,
            open_points: 0,
            open_counted: false,
            open_time: 0,
        }
    }

    /// The mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The gate.
    pub fn gate(&self) -> &Gate {
        &self.gate
    }

    /// Counts so far.
    pub fn counts(&self) -> &Tally {
        &self.tally
    }

    /// Feeds one input; returns the decision it caused, if any.
    ///
    /// Errors only when the gate refuses an input, which for a valid config happens when
    /// its `hypot` distance needs orientations the log lacks.
    #[inline]
    pub fn push(&mut self, input: Input<'_>) -> Result<Option<Record>> {
        match input {
            Input::Chunk { log_time, actions } => {
                self.tally.chunks += 1;
                match self.mode {
                    Mode::Commanded => Ok(Some(self.step(log_time, actions)?)),
                    Mode::Observed if self.poses_only.is_some() => Ok(None),
                    Mode::Observed => Ok(self.chunk_boundary(log_time, actions.len())?),
                }
            }
            Input::Pose {
                log_time,
                position,
                orientation,
            } => {
                self.tally.poses += 1;
                match (self.mode, self.poses_only) {
                    (Mode::Commanded, _) => Ok(None),
                    (Mode::Observed, Some(omega)) => {
                        self.pose_only(log_time, position, orientation, omega)
                    }
                    (Mode::Observed, None) => {
                        if self.open {
                            self.observe(log_time, position, orientation)?;
                        } else {
                            self.pending_start = Some((position, orientation, log_time));
                        }
                        Ok(None)
                    }
                }
            }
        }
    }

    /// Ends the log: closes the open window if it is complete.
    pub fn finish(&mut self) -> Option<Record> {
        if self.mode != Mode::Observed || !self.open {
            return None;
        }
        self.open = false;
        if self.open_points > self.open_omega {
            Some(self.close())
        } else {
            if self.poses_only.is_some() && self.open_points > 1 {
                // A trailing partial window ran some steps but decides nothing.
                self.count_open();
            }
            None
        }
    }

    fn count_open(&mut self) {
        if !self.open_counted {
            self.open_counted = true;
            self.tally.windows_run += 1;
            self.tally.pruned_run += u64::from(self.gate.state().is_pruned());
        }
    }

    fn tally_decision(&mut self, d: &Decision) {
        self.tally.decisions += 1;
        self.tally.invalid += u64::from(d.reason == adp_core::Reason::InvalidInput);
        self.tally.resets += u64::from(d.reason == adp_core::Reason::StreakReset);
    }

    fn step(&mut self, log_time: u64, actions: &[[f64; 7]]) -> Result<Record> {
        self.tally.windows_run += 1;
        self.tally.pruned_run += u64::from(self.gate.state().is_pruned());
        let decision = if actions.is_empty() {
            // An empty chunk is bad data, not a programming error: fail safe.
            self.gate.decide(None)
        } else {
            self.gate
                .step(actions.as_flattened())
                .context("the gate refused a chunk")?
        };
        self.tally_decision(&decision);
        Ok(Record { log_time, decision })
    }

    fn observe(
        &mut self,
        log_time: u64,
        position: [f64; 3],
        orientation: Option<[f64; 4]>,
    ) -> Result<()> {
        self.gate
            .observe(position, orientation)
            .context("the gate refused a pose")?;
        self.open_points += 1;
        self.open_time = log_time;
        Ok(())
    }

    fn close(&mut self) -> Record {
        let decision = self.gate.close_window();
        self.tally_decision(&decision);
        Record {
            log_time: self.open_time,
            decision,
        }
    }

    fn chunk_boundary(&mut self, log_time: u64, omega: usize) -> Result<Option<Record>> {
        let record = if self.open { Some(self.close()) } else { None };
        self.open = true;
        self.open_omega = omega;
        self.open_counted = false;
        self.count_open();
        self.open_time = log_time;
        // The carried start pose (the previous window's last valid pose), if any.
        self.open_points = self.gate.open_poses();
        if record.is_none() {
            if let Some((p, q, t)) = self.pending_start.take() {
                self.observe(t, p, q)?;
                self.open_time = t.max(log_time);
            }
        }
        Ok(record)
    }

    fn pose_only(
        &mut self,
        log_time: u64,
        position: [f64; 3],
        orientation: Option<[f64; 4]>,
        omega: usize,
    ) -> Result<Option<Record>> {
        if !self.open {
            self.open = true;
            self.open_omega = omega;
            self.open_counted = false;
            self.open_points = self.gate.open_poses();
        }
        self.observe(log_time, position, orientation)?;
        if self.open_points > 1 {
            self.count_open();
        }
        if self.open_points > omega {
            let record = self.close();
            self.open = false;
            Ok(Some(record))
        } else {
            Ok(None)
        }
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
        Input::Pose {
            log_time: t,
            position: [x, 0.0, 0.0],
            orientation: None,
        }
    }

    #[test]
    fn commanded_each_chunk_decides() {
        let mut e = Engine::new(gate("paper"), Mode::Commanded, None);
        let chunk = [[0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]; 8];
        for i in 0..5u64 {
            let r = e
                .push(Input::Chunk {
                    log_time: i * 10,
                    actions: &chunk,
                })
                .unwrap()
                .unwrap();
            assert_eq!(r.decision.window, i + 2);
            assert_eq!(r.log_time, i * 10);
        }
        assert!(e.push(pose(1, 0.0)).unwrap().is_none());
        assert_eq!(e.finish(), None);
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
        let mut e = Engine::new(gate("official"), Mode::Observed, None);
        let chunk = [[0.0; 7]; 2];
        let mut got = Vec::new();
        // An earlier pose before the start only: it must not count.
        assert!(e.push(pose(0, 5.0)).unwrap().is_none());
        e.push(pose(1, xs[0])).unwrap();
        let mut t = 2;
        for w in 0..4 {
            got.extend(
                e.push(Input::Chunk {
                    log_time: t,
                    actions: &chunk,
                })
                .unwrap(),
            );
            t += 1;
            for k in 1..=omega {
                assert!(e.push(pose(t, xs[w * omega + k])).unwrap().is_none());
                t += 1;
            }
        }
        got.extend(e.finish());
        let got: Vec<Decision> = got.into_iter().map(|r| r.decision).collect();
        assert_eq!(got, expected);
        assert_eq!(e.counts().windows_run, 4);
    }

    #[test]
    fn incomplete_last_window_decides_nothing() {
        let mut e = Engine::new(gate("official"), Mode::Observed, None);
        let chunk = [[0.0; 7]; 3];
        e.push(pose(0, 0.0)).unwrap();
        e.push(Input::Chunk {
            log_time: 1,
            actions: &chunk,
        })
        .unwrap();
        e.push(pose(2, 0.1)).unwrap();
        e.push(pose(3, 0.2)).unwrap();
        assert_eq!(e.finish(), None);
        assert_eq!(e.counts().windows_run, 1);
        assert_eq!(e.counts().decisions, 0);
    }

    #[test]
    fn poses_only_windows_of_omega() {
        let mut e = Engine::new(gate("official"), Mode::Observed, Some(4));
        let mut decisions = 0;
        for i in 0..=10u64 {
            if let Some(r) = e.push(pose(i, i as f64 * 0.01)).unwrap() {
                decisions += 1;
                assert_eq!(r.log_time, i);
                assert_eq!(r.decision.reason, Reason::InsufficientHistory);
            }
        }
        assert_eq!(decisions, 2);
        assert_eq!(e.finish(), None);
        // Two complete windows, one partial (steps 9 and 10) that ran.
        assert_eq!(e.counts().windows_run, 3);
    }

    #[test]
    fn empty_chunk_fails_safe() {
        let mut e = Engine::new(gate("paper"), Mode::Commanded, None);
        let r = e
            .push(Input::Chunk {
                log_time: 0,
                actions: &[],
            })
            .unwrap()
            .unwrap();
        assert_eq!(r.decision.reason, Reason::InvalidInput);
        assert_eq!(r.decision.state, State::Full);
    }
}
