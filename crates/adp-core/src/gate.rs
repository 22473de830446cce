//! The gate: motion → rule → cold start, consecutive-prune reset, fail-safe (SPEC §4).
//!
//! After window `i` closes the gate computes its motion `δ_i` and decides `s_{i+1}`:
//!
//! 1. **fail-safe**: NaN or ±Inf in the window's actions or positions → full,
//!    [`Reason::InvalidInput`]; δ stays out of the history and the pruned streak ends;
//! 2. the **rule** answers from the δ history ([`crate::rule`]);
//! 3. **cold start**: windows `1 … cold_start` are full ([`Reason::ColdStart`]);
//! 4. **consecutive-prune reset** with limit `m`: when the rule says pruned and the
//!    streak of pruned decisions already is `m`, the decision becomes full
//!    ([`Reason::StreakReset`]) and the streak returns to 0; any full decision resets it.
//!    The streak starts at 1 when window 1 runs pruned.
//!
//! Two sources of motion: **commanded** ([`Gate::step`]: a chunk of `ω × 7` actions through
//! forward kinematics) and **observed** ([`Gate::observe`] once at the window's start and
//! after each executed action, then [`Gate::close_window`]). Either works with any preset.
//!
//! ```
//! use adp_core::{Gate, GateConfig, State};
//!
//! let mut gate = Gate::new(GateConfig::preset("paper")?)?;
//! assert_eq!(gate.state(), State::Full); // window 1
//! let chunk = [[0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]; 8].concat();
//! let decision = gate.step(&chunk)?;
//! assert_eq!(decision.window, 2);
//! assert_eq!(decision.state, State::Full); // cold start
//! # Ok::<(), adp_core::Error>(())
//! ```
//!
//! A gate allocates nothing per window once warm, is `Clone + Send`, and its whole state
//! serialises (serde), so an episode can be checkpointed and resumed.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::config::GateConfig;
use crate::decision::{Decision, Reason, State};
use crate::kinematics::{ACTION_DIM, Kinematics, Pose};
use crate::motion::{Distance, Motion, WindowMotion, norm3};
use crate::rule::RuleState;
use crate::threshold::Thresholds;
use crate::{Error, Result};

mod restore;

/// The largest window number a gate holds (`i64::MAX`, so that window numbers fit the
/// signed 64-bit columns of tables and arrays): a restored state beyond it is refused.
/// No episode reaches it (2⁶³ windows at 1 kHz last 292 million years).
pub const MAX_WINDOW: u64 = i64::MAX as u64;

/// The most poses an open observed window holds (see [`Gate::observe`]): beyond it the
/// window is invalid and memory stays bounded when `close_window` is never called.
pub const MAX_WINDOW_POSES: usize = 1 << 16;

/// Whether a pose is usable: finite, and a quaternion (when given) finite and non-zero.
fn valid_pose(position: &[f64; 3], orientation: Option<&[f64; 4]>) -> bool {
    position.iter().all(|v| v.is_finite())
        && orientation
            .is_none_or(|q| q.iter().all(|v| v.is_finite()) && q.iter().any(|&v| v != 0.0))
}

/// The ADP gate for one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Gate {
    config: GateConfig,
    kinematics: Kinematics,
    motion: Motion,
    rule: RuleState,
    /// The window whose state is `state` (the one running now), from 1.
    window: u64,
    state: State,
    streak: u32,
    /// Commanded mode: the pose at the start of the next chunk.
    pose: Pose,
    /// Commanded mode: scratch window (rebuilt by every step).
    #[serde(skip)]
    scratch: WindowMotion,
    /// Observed mode: the open window.
    open: WindowMotion,
    /// Observed mode: the open window saw a non-finite value.
    open_invalid: bool,
    /// Observed mode: the last observation was finite (so it may start the next window).
    last_valid: bool,
    /// Observed mode: `observe` was called since the open window began (a window nothing
    /// was reported for has no motion to measure: `invalid_input`).
    #[serde(default)]
    observed: bool,
    history: VecDeque<Decision>,
    history_limit: usize,
}

impl Gate {
    /// A gate for a new episode. Fails when the config is inconsistent.
    pub fn new(config: GateConfig) -> Result<Self> {
        config.validate()?;
        let rule = RuleState::new(config.rule(), config.initial_state)?;
        let state = if config.cold_start >= 1 {
            State::Full
        } else {
            config.initial_state
        };
        Ok(Gate {
            kinematics: config.kinematics(),
            motion: config.motion(),
            rule,
            window: 1,
            state,
            streak: u32::from(state.is_pruned()),
            pose: Pose::identity(),
            scratch: WindowMotion::with_capacity(16),
            open: WindowMotion::with_capacity(16),
            open_invalid: false,
            last_valid: true,
            observed: false,
            history: VecDeque::new(),
            history_limit: 0,
            config,
        })
    }

    /// A gate from a named preset (`official`, `official-avg`, `paper`).
    pub fn preset(name: &str) -> Result<Self> {
        Gate::new(GateConfig::preset(name)?)
    }

    /// Keeps the newest `limit` decisions in [`Gate::history`] (0, the default, keeps none).
    pub fn with_history(mut self, limit: usize) -> Self {
        self.set_history_limit(limit);
        self
    }

    /// Changes how many decisions [`Gate::history`] keeps.
    pub fn set_history_limit(&mut self, limit: usize) {
        self.history_limit = limit;
        while self.history.len() > limit {
            self.history.pop_front();
        }
    }

    /// The configuration.
    pub fn config(&self) -> &GateConfig {
        &self.config
    }

    /// The state of the window running now (before any window closes: window 1's).
    pub fn state(&self) -> State {
        self.state
    }

    /// The number of the window running now, from 1.
    pub fn window(&self) -> u64 {
        self.window
    }

    /// The current streak of consecutive pruned windows.
    pub fn streak(&self) -> u32 {
        self.streak
    }

    /// The pose at which the next commanded chunk starts. Tracked only when the distance
    /// depends on rotations or positions (`net`, `hypot`, or the `world` frame); with
    /// `arc` in the `body` or `decoupled` frame `δ = Σ‖v_u‖` needs no pose.
    pub fn pose(&self) -> &Pose {
        &self.pose
    }

    /// The kept decisions, oldest first (see [`Gate::with_history`]).
    pub fn history(&self) -> impl ExactSizeIterator<Item = &Decision> {
        self.history.iter()
    }

    /// Number of valid deltas in the rule's history.
    pub fn deltas_seen(&self) -> u64 {
        self.rule.count()
    }

    /// Starts the episode over with the same configuration (history limit kept).
    pub fn reset(&mut self) {
        let limit = self.history_limit;
        // The config was validated when this gate was made; it still is.
        if let Ok(fresh) = Gate::new(self.config.clone()) {
            *self = fresh.with_history(limit);
        }
    }

    /// Commanded mode: closes the window of `chunk` (`ω × 7` values, row-major,
    /// `[Δx, Δy, Δz, Δφ, Δθ, Δψ, g]` per step) executed from the pose where the previous
    /// chunk ended (identity at first), and decides the next window's state.
    ///
    /// Errors only on a bad shape; NaN or ±Inf gives a full, `invalid_input` decision.
    pub fn step<T: Copy + Into<f64>>(&mut self, chunk: &[T]) -> Result<Decision> {
        self.check_chunk(chunk)?;
        if !chunk.iter().all(|&v| v.into().is_finite()) {
            return Ok(self.finish(None));
        }
        let delta = self.commanded_delta(chunk);
        Ok(self.finish(delta))
    }

    /// Commanded mode from a known start pose (for example the measured one).
    ///
    /// A start pose that is not a rigid transform (NaN or ±Inf, or a rotation part that is
    /// not a rotation matrix, such as all zeros) makes the window invalid (full,
    /// `invalid_input`, SPEC §4) and leaves the tracked pose as it was; bad shapes are
    /// errors as for [`Gate::step`].
    pub fn step_from<T: Copy + Into<f64>>(
        &mut self,
        chunk: &[T],
        start: &Pose,
    ) -> Result<Decision> {
        if start.is_rigid() {
            let before = self.pose;
            self.pose = *start;
            let decision = self.step(chunk);
            if decision.is_err() {
                self.pose = before;
            }
            return decision;
        }
        self.check_chunk(chunk)?;
        Ok(self.finish(None))
    }

    /// Commanded mode from a start pose given as a position and a quaternion
    /// `[x, y, z, w]`: as [`Gate::step_from`], and a zero (or non-finite) quaternion makes
    /// the window invalid too.
    pub fn step_from_quaternion<T: Copy + Into<f64>>(
        &mut self,
        chunk: &[T],
        position: [f64; 3],
        orientation: [f64; 4],
    ) -> Result<Decision> {
        if !valid_pose(&position, Some(&orientation)) {
            self.check_chunk(chunk)?;
            return Ok(self.finish(None));
        }
        self.step_from(chunk, &Pose::from_quaternion(position, orientation))
    }

    /// The checks [`Gate::step`] makes before it changes anything.
    fn check_chunk<T>(&self, chunk: &[T]) -> Result<()> {
        if chunk.is_empty() || chunk.len() % ACTION_DIM != 0 {
            return Err(Error::Shape {
                name: "chunk",
                expected: format!("ω × {ACTION_DIM} action values with ω ≥ 1"),
                got: format!("{} values", chunk.len()),
            });
        }
        if self.open.points() > 1 || self.open_invalid {
            return Err(Error::Value {
                name: "chunk",
                message: "an observed window is open: close it with close_window() before step()"
                    .to_string(),
            });
        }
        Ok(())
    }

    fn commanded_delta<T: Copy + Into<f64>>(&mut self, chunk: &[T]) -> Option<f64> {
        let w = &mut self.scratch;
        w.restart(false);
        let steps = chunk.chunks_exact(ACTION_DIM).map(|s| {
            let mut a = [0.0; ACTION_DIM];
            for (a, &v) in a.iter_mut().zip(s) {
                *a = v.into();
            }
            a
        });
        if self.motion.distance == Distance::Arc && !self.kinematics.rotations_move_steps() {
            // body/decoupled: each step moves the end effector by ‖R·v_u‖ = ‖v_u‖.
            let scale = self.kinematics.translation_scale;
            for a in steps {
                w.push_step_length(norm3(a[0] * scale, a[1] * scale, a[2] * scale));
            }
        } else {
            let with_rotation = self.motion.needs_orientation();
            let mut pose = self.pose;
            w.push(
                &pose.position.into(),
                with_rotation.then_some(&pose.rotation),
            );
            for a in steps {
                self.kinematics.apply(&mut pose, &a);
                w.push(
                    &pose.position.into(),
                    with_rotation.then_some(&pose.rotation),
                );
            }
            if !pose.is_finite() {
                return None;
            }
            self.pose = pose;
        }
        let delta = w.delta(&self.motion);
        delta.is_finite().then_some(delta)
    }

    /// Observed mode: reports the measured end-effector position (metres) and optionally
    /// its orientation as a quaternion `[x, y, z, w]`: once at the window's start (the
    /// previous window's last pose serves, when there is one) and after each executed
    /// action.
    ///
    /// Errors when the distance (`hypot`) needs an orientation and none is given.
    pub fn observe(&mut self, position: [f64; 3], orientation: Option<[f64; 4]>) -> Result<()> {
        if self.motion.needs_orientation() && orientation.is_none() {
            return Err(Error::Value {
                name: "orientation",
                message: "the hypot distance needs an orientation quaternion [x, y, z, w]"
                    .to_string(),
            });
        }
        let finite = valid_pose(&position, orientation.as_ref());
        self.last_valid = finite;
        self.observed = true;
        if !finite {
            self.open_invalid = true;
            return Ok(());
        }
        if self.open.points() >= MAX_WINDOW_POSES {
            // Memory stays bounded when close_window() is never called: the window is
            // invalid (no sensible δ over this many poses), its newest pose is kept to
            // start the next one.
            self.open_invalid = true;
            self.open.restart(true);
        }
        match orientation {
            Some(q) if self.motion.needs_orientation() => {
                let pose = Pose::from_quaternion(position, q);
                self.open.push(&position, Some(&pose.rotation));
            }
            _ => self.open.push(&position, None),
        }
        Ok(())
    }

    /// Observed mode: closes the open window, computes its δ from the observed poses, and
    /// decides the next window's state. The window's last pose starts the next window.
    ///
    /// A window for which nothing was observed (no [`Gate::observe`] since the previous
    /// close) has no motion to measure: full, `invalid_input` (SPEC §4's fail-safe).
    pub fn close_window(&mut self) -> Decision {
        let delta = if self.open_invalid || !self.observed {
            None
        } else {
            let d = self.open.delta(&self.motion);
            d.is_finite().then_some(d)
        };
        self.open.restart(self.last_valid);
        self.open_invalid = false;
        self.observed = false;
        self.finish(delta)
    }

    /// Observed mode, a whole window in one call: `positions` holds its `n ≥ 1` poses
    /// `p_0 … p_{n−1}` (start first, metres) as `n × 3` values, `orientations` (when
    /// given) their quaternions `[x, y, z, w]` as `n × 4` values. The same as
    /// [`Gate::observe`] for each pose into an empty window, then [`Gate::close_window`]:
    /// `p_0` replaces the start pose the previous window left, a non-finite value makes
    /// the window full with `invalid_input` (SPEC §4), the last pose starts the next
    /// window.
    ///
    /// ```
    /// use adp_core::{Gate, Reason};
    /// let mut gate = Gate::preset("official")?;
    /// let window = [0.0, 0.0, 0.0, 0.25, 0.0, 0.0, 0.5, 0.0, 0.0]; // 3 poses, start first
    /// assert_eq!(gate.close_window_from::<f64, f64>(&window, None)?.delta, Some(0.5));
    /// let bad = [0.0, 0.0, 0.0, f64::NAN, 0.0, 0.0];
    /// assert_eq!(gate.close_window_from::<f64, f64>(&bad, None)?.reason, Reason::InvalidInput);
    /// # Ok::<(), adp_core::Error>(())
    /// ```
    ///
    /// # Errors
    /// [`Error::Shape`] when `positions` is empty or not a multiple of 3 long, or
    /// `orientations` is not `4·n` long; [`Error::Value`] when the distance needs
    /// orientations and none are given, or when poses were reported with `observe` since
    /// the last close. Nothing changes on error.
    pub fn close_window_from<P, Q>(
        &mut self,
        positions: &[P],
        orientations: Option<&[Q]>,
    ) -> Result<Decision>
    where
        P: Copy + Into<f64>,
        Q: Copy + Into<f64>,
    {
        if positions.is_empty() || positions.len() % 3 != 0 {
            return Err(Error::Shape {
                name: "positions",
                expected: "n × 3 position values with n ≥ 1".to_string(),
                got: format!("{} values", positions.len()),
            });
        }
        let n = positions.len() / 3;
        if let Some(q) = orientations.filter(|q| q.len() != 4 * n) {
            return Err(Error::Shape {
                name: "orientations",
                expected: format!("{n} × 4 quaternion values, one per position"),
                got: format!("{} values", q.len()),
            });
        }
        if self.motion.needs_orientation() && orientations.is_none() {
            return Err(Error::Value {
                name: "orientations",
                message: "the hypot distance needs an orientation quaternion [x, y, z, w] \
                          per position"
                    .to_string(),
            });
        }
        if self.observed {
            return Err(Error::Value {
                name: "positions",
                message: "poses were reported with observe() since the last close: close \
                          that window with close_window() first"
                    .to_string(),
            });
        }
        self.open.restart(false);
        self.open_invalid = false;
        for (i, p) in positions.chunks_exact(3).enumerate() {
            let q = orientations.map(|q| {
                let q = &q[4 * i..4 * i + 4];
                [q[0].into(), q[1].into(), q[2].into(), q[3].into()]
            });
            self.observe([p[0].into(), p[1].into(), p[2].into()], q)?;
        }
        Ok(self.close_window())
    }

    /// Closes the open observed window as invalid input (SPEC §4: full vision,
    /// `invalid_input`, no δ in the history), whatever its poses: for a window whose
    /// chunk could not be read. Its last valid pose still starts the next window.
    pub fn close_window_invalid(&mut self) -> Decision {
        self.open_invalid = true;
        self.close_window()
    }

    /// Number of poses in the open observed window, the shared start pose included.
    pub fn open_poses(&self) -> usize {
        self.open.points()
    }

    /// Decides the next window from a δ computed elsewhere (`None`: invalid input). The
    /// δ must be what this gate's motion measure would give: a distance, so NaN, ±Inf
    /// and negative numbers count as invalid input (SPEC §4's fail-safe).
    pub fn decide(&mut self, delta: Option<f64>) -> Decision {
        self.finish(delta.filter(|d| d.is_finite() && *d >= 0.0))
    }

    fn finish(&mut self, delta: Option<f64>) -> Decision {
        // Never wraps: `validate` keeps restored windows at or below MAX_WINDOW.
        let next = self.window.saturating_add(1);
        let (mut state, mut reason, thresholds, raw) = match delta {
            None => (
                State::Full,
                Reason::InvalidInput,
                Thresholds::default(),
                None,
            ),
            Some(d) => {
                let a = self.rule.answer(d, self.state);
                (a.raw, a.reason, a.thresholds, Some(a.raw))
            }
        };
        if delta.is_some() {
            if next <= u64::from(self.config.cold_start) {
                state = State::Full;
                reason = Reason::ColdStart;
            } else if state.is_pruned()
                && self.config.reset
                && self.streak >= self.config.reset_limit
            {
                state = State::Full;
                reason = Reason::StreakReset;
            }
        }
        self.streak = if state.is_pruned() {
            self.streak.saturating_add(1)
        } else {
            0
        };
        self.window = next;
        self.state = state;
        let decision = Decision {
            window: next,
            state,
            reason,
            delta,
            thresholds,
            raw,
            streak: self.streak,
        };
        if self.history_limit > 0 {
            if self.history.len() >= self.history_limit {
                self.history.pop_front();
            }
            self.history.push_back(decision);
        }
        decision
    }
}
