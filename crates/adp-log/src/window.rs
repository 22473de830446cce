//! Cutting a log's events into windows (SPEC §1, observed mode in a log).
//!
//! Window `i` belongs to chunk `i`. Its poses run from the last pose logged at or before
//! chunk `i`'s message (the *start pose*) to the last pose logged before chunk `i+1`'s
//! message. Every window but the log's last is closed by the next chunk; the last closes
//! only if it holds a pose after each of its chunk's actions, that is at least ω poses
//! after its start pose. A log with poses but no chunks is cut into windows of ω executed
//! steps (each window's start pose is the previous window's last pose), ω given by the
//! caller.
//!
//! A [`Windower`] consumes events in log-time order (as [`EventReader`](crate::EventReader)
//! yields them) and hands out each [`Window`] as soon as it is known, holding only the
//! current window's poses. Decision events are ignored. "At or before" and "before" are
//! read in the log's order (log time, ties in file order, as
//! [`EventReader`](crate::EventReader) yields events): a pose logged before chunk `i+1`'s
//! message ends window `i` and starts window `i+1`, even when both carry the same log
//! time, as happens when a logger stamps messages with simulation time (which does not
//! advance while the policy decodes). This is how a run-time gate fed
//! `observe()`/`close_window()` sees the episode, and how `adp-cli replay` cuts it.

use crate::event::{Action, ChunkEvent, Event, PoseEvent};

/// How to cut windows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Windowing {
    /// One window per chunk message; poses before the first chunk only supply its start
    /// pose. Windows are handed out as they close.
    ByChunks,
    /// Windows of `omega` executed steps over the poses; chunk messages are ignored.
    BySteps {
        /// ω, the steps per window.
        omega: usize,
    },
    /// [`ByChunks`](Windowing::ByChunks) if the log has a chunk message, else
    /// [`BySteps`](Windowing::BySteps). Until the first chunk arrives the poses are held,
    /// so a long log without chunks is held whole: prefer `BySteps` when the log is known
    /// to have none (e.g. from the reader's report of channels).
    Auto {
        /// ω for a log without chunks.
        omega: usize,
    },
}

/// The inputs of one window.
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    /// The 1-based window number: chunks counted in log order (or windows of ω steps).
    pub window: u64,
    /// Log time of the window's chunk message, or of its first pose without chunks.
    pub log_time: u64,
    /// The chunk number the log gives, if any.
    pub chunk_index: Option<u64>,
    /// The chunk's actions (commanded mode); `None` for windows cut by steps.
    pub actions: Option<Vec<Action>>,
    /// ω: the chunk's action count, or the steps per window.
    pub omega: usize,
    /// Whether `poses[0]` is the window's start pose (false when no pose was logged at or
    /// before the chunk).
    pub has_start_pose: bool,
    /// The start pose (when known) followed by the pose after each executed step
    /// (observed mode).
    pub poses: Vec<PoseEvent>,
    /// Whether the window closed: always for all but the last window of a log; the last
    /// only if it holds at least ω poses after its start pose. A window that did not close
    /// decides nothing.
    pub closed: bool,
}

impl Window {
    /// The start pose, when known.
    pub fn start_pose(&self) -> Option<&PoseEvent> {
        self.has_start_pose.then(|| self.poses.first()).flatten()
    }

    /// The poses after the start pose: one per executed step.
    pub fn step_poses(&self) -> &[PoseEvent] {
        let skip = usize::from(self.has_start_pose).min(self.poses.len());
        &self.poses[skip..]
    }

    /// The positions of [`poses`](Self::poses), in order.
    pub fn positions(&self) -> impl Iterator<Item = [f64; 3]> + '_ {
        self.poses.iter().map(|p| p.position)
    }
}

struct Open {
    chunk: ChunkEvent,
    has_start: bool,
    poses: Vec<PoseEvent>,
}

/// Turns events into windows, one at a time (see the [module docs](self)).
///
/// ```
/// use adp_log::{ChunkEvent, Event, PoseEvent, Windower, Windowing};
/// let pose = |t: u64, x: f64| Event::Pose(PoseEvent { log_time: t, step: None, position: [x, 0.0, 0.0], orientation: None });
/// let chunk = |t: u64| Event::Chunk(ChunkEvent { log_time: t, index: None, actions: vec![[0.0; 7]; 2] });
/// let mut w = Windower::new(Windowing::ByChunks);
/// let mut out = Vec::new();
/// for e in [pose(0, 0.0), chunk(1), pose(2, 0.1), pose(3, 0.2), chunk(4), pose(5, 0.3)] {
///     out.extend(w.push(e));
/// }
/// out.extend(w.finish());
/// assert_eq!(out.len(), 2);
/// assert!(out[0].closed && out[0].poses.len() == 3);  // start pose + 2 steps
/// assert!(!out[1].closed);                            // 1 step of 2
/// # assert_eq!(out[1].poses.len(), 2);
/// ```
pub struct Windower {
    mode: Windowing,
    /// Chunk mode: the window being filled.
    open: Option<Open>,
    /// The last pose seen.
    last_pose: Option<PoseEvent>,
    /// Step mode (and Auto before any chunk): poses of the current window.
    steps: Vec<PoseEvent>,
    /// Auto mode before the first chunk: every pose, for step windowing at the end.
    held: Vec<PoseEvent>,
    decided: Option<bool>,
    count: u64,
}

impl Windower {
    /// A windower cutting as `mode` says.
    pub fn new(mode: Windowing) -> Self {
        Windower {
            mode,
            open: None,
            last_pose: None,
            steps: Vec::new(),
            held: Vec::new(),
            decided: match mode {
                Windowing::ByChunks => Some(true),
                Windowing::BySteps { .. } => Some(false),
                Windowing::Auto { .. } => None,
            },
            count: 0,
        }
    }

    fn omega(&self) -> usize {
        match self.mode {
            Windowing::BySteps { omega } | Windowing::Auto { omega } => omega.max(1),
            Windowing::ByChunks => 1,
        }
    }

    /// Feeds the next event; returns the window it closed, if any.
    pub fn push(&mut self, event: Event) -> Option<Window> {
        match (self.decided, event) {
            (_, Event::Decision(_)) => None,
            (Some(true), Event::Chunk(c)) => self.chunk(c),
            (Some(true), Event::Pose(p)) => {
                self.chunk_pose(p);
                None
            }
            (Some(false), Event::Chunk(_)) => None,
            (Some(false), Event::Pose(p)) => self.step_pose(p),
            (None, Event::Chunk(c)) => {
                self.decided = Some(true);
                self.held.clear();
                self.chunk(c)
            }
            (None, Event::Pose(p)) => {
                self.held.push(p);
                self.last_pose = Some(p);
                None
            }
        }
    }

    /// Ends the stream: returns the windows still open (the last chunk's window, closed
    /// or not; or the last partial step window, not closed).
    pub fn finish(mut self) -> Vec<Window> {
        match self.decided {
            Some(true) => self.close_open(true).into_iter().collect(),
            Some(false) => self.final_step_window().into_iter().collect(),
            None => {
                let held = std::mem::take(&mut self.held);
                self.decided = Some(false);
                let mut out: Vec<Window> =
                    held.into_iter().filter_map(|p| self.step_pose(p)).collect();
                out.extend(self.final_step_window());
                out
            }
        }
    }

    fn chunk(&mut self, c: ChunkEvent) -> Option<Window> {
        let closed = self.open.take().map(|w| self.window(w, true));
        let mut poses = Vec::with_capacity(c.actions.len() + 2);
        let has_start = match self.last_pose {
            Some(p) => {
                poses.push(p);
                true
            }
            None => false,
        };
        self.open = Some(Open {
            chunk: c,
            has_start,
            poses,
        });
        closed
    }

    fn chunk_pose(&mut self, p: PoseEvent) {
        self.last_pose = Some(p);
        if let Some(w) = &mut self.open {
            w.poses.push(p);
        }
    }

    fn close_open(&mut self, last: bool) -> Option<Window> {
        let w = self.open.take()?;
        Some(self.window(w, !last))
    }

    fn window(&mut self, w: Open, closed_by_next: bool) -> Window {
        self.count += 1;
        let omega = w.chunk.actions.len();
        let steps = w.poses.len() - usize::from(w.has_start);
        Window {
            window: self.count,
            log_time: w.chunk.log_time,
            chunk_index: w.chunk.index,
            actions: Some(w.chunk.actions),
            omega,
            has_start_pose: w.has_start,
            poses: w.poses,
            closed: closed_by_next || steps >= omega,
        }
    }

    fn step_pose(&mut self, p: PoseEvent) -> Option<Window> {
        let omega = self.omega();
        self.steps.push(p);
        if self.steps.len() < omega + 1 {
            return None;
        }
        let mut next = Vec::with_capacity(omega + 1);
        next.push(p);
        let poses = std::mem::replace(&mut self.steps, next);
        self.count += 1;
        Some(Window {
            window: self.count,
            log_time: poses[0].log_time,
            chunk_index: None,
            actions: None,
            omega,
            has_start_pose: true,
            poses,
            closed: true,
        })
    }

    fn final_step_window(&mut self) -> Option<Window> {
        if self.steps.len() < 2 {
            return None; // only the previous window's last pose, or nothing
        }
        let poses = std::mem::take(&mut self.steps);
        self.count += 1;
        Some(Window {
            window: self.count,
            log_time: poses[0].log_time,
            chunk_index: None,
            actions: None,
            omega: self.omega(),
            has_start_pose: true,
            poses,
            closed: false,
        })
    }
}

/// Windows of an event stream, as an iterator (a [`Windower`] driven to the end).
pub fn windows<I: IntoIterator<Item = Event>>(events: I, mode: Windowing) -> Windows<I::IntoIter> {
    Windows {
        events: events.into_iter(),
        windower: Some(Windower::new(mode)),
        tail: Vec::new().into_iter(),
    }
}

/// The iterator of [`windows`].
pub struct Windows<I> {
    events: I,
    windower: Option<Windower>,
    tail: std::vec::IntoIter<Window>,
}

impl<I: Iterator<Item = Event>> Iterator for Windows<I> {
    type Item = Window;

    fn next(&mut self) -> Option<Window> {
        loop {
            let Some(w) = self.windower.as_mut() else {
                return self.tail.next();
            };
            match self.events.next() {
                Some(e) => {
                    if let Some(out) = w.push(e) {
                        return Some(out);
                    }
                }
                None => {
                    if let Some(w) = self.windower.take() {
                        self.tail = w.finish().into_iter();
                    }
                }
            }
        }
    }
}
