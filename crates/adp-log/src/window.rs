//! Cutting a log's events into windows (SPEC §1): the one windower that replay, the fuzz
//! targets, the tests and the examples run.
//!
//! Window `i` belongs to chunk `i`. Its poses run from the last pose logged at or before
//! chunk `i`'s message (the *start pose*) to the last pose logged before chunk `i+1`'s
//! message. Every window but the log's last is closed by the next chunk; the last closes
//! only if it holds a pose after each of its chunk's actions, that is at least ω poses
//! logged after its chunk's message. A log with poses but no chunks is cut into windows of
//! ω executed steps (each window's start pose is the previous window's last pose), ω given
//! by the caller; a trailing window of fewer steps does not close.
//!
//! "At or before" and "before" are read in the log's order (log time, ties in file order,
//! as [`EventReader`](crate::EventReader) yields events): a pose logged before chunk
//! `i+1`'s message ends window `i` and starts window `i+1`, even when both carry the same
//! log time, as happens when a logger stamps messages with simulation time (which does not
//! advance while the policy decodes). This is how a run-time gate fed
//! `observe()`/`close_window()` sees the episode.
//!
//! A [`Windower`] takes one borrowed [`Input`] at a time and tells a [`WindowSink`] what it
//! means, as soon as it is known: a window [opens](WindowSink::open) (with its start
//! pose), a pose is a [step](WindowSink::pose) of the open window, a window
//! [ends](WindowSink::end) (closed, or cut short by the end of the log). It holds no pose
//! but the latest and allocates nothing, so a gate loop over a long log stays flat in
//! memory. Each pose is handed out once: a window's start pose is the previous window's
//! last step, except for window 1, whose start pose comes with its opening
//! ([`Opening::fresh_start`]).
//!
//! [`WindowCollector`] and [`windows`] gather the same cuts into owned [`Window`]s (one
//! allocation per window), for tests, examples and tools.

use std::collections::VecDeque;
use std::convert::Infallible;

use crate::event::{Action, ChunkEvent, Event, PoseEvent};

/// How to cut windows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Windowing {
    /// One window per chunk message; poses before the first chunk only supply its start
    /// pose.
    ByChunks,
    /// Windows of `omega` executed steps over the poses; chunk messages are ignored.
    BySteps {
        /// ω, the steps per window.
        omega: usize,
    },
    /// [`ByChunks`](Windowing::ByChunks) if the log has a chunk message, else
    /// [`BySteps`](Windowing::BySteps). Until the first chunk arrives the poses are held
    /// (this mode allocates), so a long log without chunks is held whole: prefer `BySteps`
    /// when the log is known to have none (e.g. from the reader's report of channels).
    Auto {
        /// ω for a log without chunks.
        omega: usize,
    },
}

/// One input of the windower, borrowed from the reader's event.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Input<'a> {
    /// An action chunk.
    Chunk {
        /// Log time of the chunk's message, ns.
        log_time: u64,
        /// The chunk number the log gives, if any.
        index: Option<u64>,
        /// The ω actions `[Δx, Δy, Δz, Δφ, Δθ, Δψ, g]`.
        actions: &'a [Action],
    },
    /// An observed end-effector pose.
    Pose(PoseEvent),
}

impl<'a> Input<'a> {
    /// The input an event carries: `None` for a decision.
    pub fn of(event: &'a Event) -> Option<Self> {
        match event {
            Event::Chunk(c) => Some(c.into()),
            Event::Pose(p) => Some(Input::Pose(*p)),
            Event::Decision(_) => None,
        }
    }

    /// Log time of the input's message, ns.
    pub fn log_time(&self) -> u64 {
        match self {
            Input::Chunk { log_time, .. } => *log_time,
            Input::Pose(p) => p.log_time,
        }
    }
}

impl<'a> From<&'a ChunkEvent> for Input<'a> {
    fn from(c: &'a ChunkEvent) -> Self {
        Input::Chunk {
            log_time: c.log_time,
            index: c.index,
            actions: &c.actions,
        }
    }
}

impl From<PoseEvent> for Input<'_> {
    fn from(p: PoseEvent) -> Self {
        Input::Pose(p)
    }
}

/// A window opens: at its chunk's message, or (cut by steps) at its first step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Opening<'a> {
    /// The 1-based window number.
    pub window: u64,
    /// Log time of the window's chunk message, or of its start pose without chunks.
    pub log_time: u64,
    /// The chunk number the log gives, if any.
    pub chunk_index: Option<u64>,
    /// The chunk's actions; `None` for windows cut by steps.
    pub actions: Option<&'a [Action]>,
    /// ω: the chunk's action count, or the steps per window.
    pub omega: usize,
    /// The start pose, when one was logged before the window.
    pub start: Option<PoseEvent>,
    /// Whether [`start`](Self::start) was not handed out before (window 1): a gate fed
    /// `observe()` carries the previous window's last pose itself, so only a fresh start
    /// pose is observed.
    pub fresh_start: bool,
}

/// A window ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WindowEnd {
    /// The window number.
    pub window: u64,
    /// Log time of the window's latest message: its last step, else its chunk (or its
    /// fresh start pose, when later).
    pub log_time: u64,
    /// Steps: poses handed out after the opening.
    pub steps: usize,
    /// Whether the window closed (and decides the next window's state): always when the
    /// next chunk came, else only with at least ω steps. A window that did not close
    /// decides nothing.
    pub closed: bool,
}

/// Receives a [`Windower`]'s cuts, in log order. Every method has a default that does
/// nothing.
pub trait WindowSink {
    /// What a method may fail with (it stops the windower's caller, not the windower).
    type Error;
    /// A window opens; the previous one, if any, has ended.
    fn open(&mut self, _window: &Opening<'_>) -> Result<(), Self::Error> {
        Ok(())
    }
    /// A step of the open window: a pose after its opening.
    fn pose(&mut self, _pose: &PoseEvent) -> Result<(), Self::Error> {
        Ok(())
    }
    /// The open window ends.
    fn end(&mut self, _end: &WindowEnd) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// How the windower cuts, once decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Cut {
    Chunks,
    Steps(usize),
}

/// The open window.
#[derive(Debug, Clone, Copy)]
struct Open {
    window: u64,
    omega: usize,
    steps: usize,
    log_time: u64,
}

impl Open {
    fn end(&self, closed: bool) -> WindowEnd {
        WindowEnd {
            window: self.window,
            log_time: self.log_time,
            steps: self.steps,
            closed,
        }
    }
}

/// Cuts a stream of inputs into windows, streaming (see the [module docs](self)).
///
/// ```
/// use adp_log::{Input, Opening, PoseEvent, WindowEnd, WindowSink, Windower, Windowing};
///
/// #[derive(Default)]
/// struct Count { opened: u64, steps: usize, closed: Vec<u64> }
/// impl WindowSink for Count {
///     type Error = std::convert::Infallible;
///     fn open(&mut self, _: &Opening<'_>) -> Result<(), Self::Error> { self.opened += 1; Ok(()) }
///     fn pose(&mut self, _: &PoseEvent) -> Result<(), Self::Error> { self.steps += 1; Ok(()) }
///     fn end(&mut self, e: &WindowEnd) -> Result<(), Self::Error> {
///         if e.closed { self.closed.push(e.window) }
///         Ok(())
///     }
/// }
///
/// let pose = |t: u64, x: f64| Input::Pose(PoseEvent { log_time: t, step: None, position: [x, 0.0, 0.0], orientation: None });
/// let actions = [[0.0; 7]; 2];
/// let chunk = |t: u64| Input::Chunk { log_time: t, index: None, actions: &actions };
/// let mut windower = Windower::new(Windowing::ByChunks);
/// let mut count = Count::default();
/// for input in [pose(0, 0.0), chunk(1), pose(2, 0.1), pose(3, 0.2), chunk(4), pose(5, 0.3)] {
///     windower.push(input, &mut count)?;
/// }
/// windower.finish(&mut count)?;
/// assert_eq!((count.opened, count.steps), (2, 3));
/// assert_eq!(count.closed, [1]); // window 2 has 1 step of 2: it decides nothing
/// # Ok::<(), std::convert::Infallible>(())
/// ```
#[derive(Debug, Clone)]
pub struct Windower {
    mode: Windowing,
    /// `None` while [`Windowing::Auto`] waits for a chunk.
    cut: Option<Cut>,
    open: Option<Open>,
    /// The latest pose.
    last_pose: Option<PoseEvent>,
    /// Auto mode before the first chunk: every pose, for step windowing at the end.
    held: Vec<PoseEvent>,
    /// Windows opened.
    count: u64,
}

impl Windower {
    /// A windower cutting as `mode` says.
    pub fn new(mode: Windowing) -> Self {
        Windower {
            mode,
            cut: match mode {
                Windowing::ByChunks => Some(Cut::Chunks),
                Windowing::BySteps { omega } => Some(Cut::Steps(omega.max(1))),
                Windowing::Auto { .. } => None,
            },
            open: None,
            last_pose: None,
            held: Vec::new(),
            count: 0,
        }
    }

    /// How it cuts.
    pub fn mode(&self) -> Windowing {
        self.mode
    }

    /// Windows opened so far.
    pub fn windows_opened(&self) -> u64 {
        self.count
    }

    /// Whether a window is open.
    pub fn is_open(&self) -> bool {
        self.open.is_some()
    }

    /// Feeds the next input; tells `sink` what it ends, opens or extends.
    #[inline]
    pub fn push<S: WindowSink + ?Sized>(
        &mut self,
        input: Input<'_>,
        sink: &mut S,
    ) -> Result<(), S::Error> {
        match (self.cut, input) {
            (
                Some(Cut::Chunks),
                Input::Chunk {
                    log_time,
                    index,
                    actions,
                },
            ) => self.chunk(log_time, index, actions, sink),
            (Some(Cut::Chunks), Input::Pose(p)) => {
                self.last_pose = Some(p);
                match &mut self.open {
                    Some(open) => {
                        open.steps += 1;
                        open.log_time = p.log_time;
                        sink.pose(&p)
                    }
                    None => Ok(()),
                }
            }
            (Some(Cut::Steps(_)), Input::Chunk { .. }) => Ok(()),
            (Some(Cut::Steps(omega)), Input::Pose(p)) => self.step(p, omega, sink),
            (
                None,
                Input::Chunk {
                    log_time,
                    index,
                    actions,
                },
            ) => {
                self.cut = Some(Cut::Chunks);
                self.held = Vec::new();
                self.chunk(log_time, index, actions, sink)
            }
            (None, Input::Pose(p)) => {
                self.held.push(p);
                self.last_pose = Some(p);
                Ok(())
            }
        }
    }

    /// Feeds an event (a decision is ignored).
    #[inline]
    pub fn push_event<S: WindowSink + ?Sized>(
        &mut self,
        event: &Event,
        sink: &mut S,
    ) -> Result<(), S::Error> {
        match Input::of(event) {
            Some(input) => self.push(input, sink),
            None => Ok(()),
        }
    }

    /// Ends the stream: the open window ends, closed only if it holds ω steps. The
    /// windower is then ready for another stream.
    pub fn finish<S: WindowSink + ?Sized>(&mut self, sink: &mut S) -> Result<(), S::Error> {
        if self.cut.is_none() {
            // Auto without a chunk: cut the held poses by steps.
            let omega = match self.mode {
                Windowing::Auto { omega } | Windowing::BySteps { omega } => omega.max(1),
                Windowing::ByChunks => 1,
            };
            self.cut = Some(Cut::Steps(omega));
            self.last_pose = None;
            for p in std::mem::take(&mut self.held) {
                self.step(p, omega, sink)?;
            }
        }
        let open = self.open.take();
        *self = Windower::new(self.mode);
        match open {
            Some(open) => sink.end(&open.end(open.steps >= open.omega)),
            None => Ok(()),
        }
    }

    fn chunk<S: WindowSink + ?Sized>(
        &mut self,
        log_time: u64,
        index: Option<u64>,
        actions: &[Action],
        sink: &mut S,
    ) -> Result<(), S::Error> {
        if let Some(open) = self.open.take() {
            sink.end(&open.end(true))?;
        }
        self.count += 1;
        let start = self.last_pose;
        // Before window 1 no pose was handed out; after it, every pose was.
        let fresh_start = self.count == 1 && start.is_some();
        let latest = match start {
            Some(p) if fresh_start => p.log_time.max(log_time),
            _ => log_time,
        };
        let omega = actions.len();
        self.open = Some(Open {
            window: self.count,
            omega,
            steps: 0,
            log_time: latest,
        });
        sink.open(&Opening {
            window: self.count,
            log_time,
            chunk_index: index,
            actions: Some(actions),
            omega,
            start,
            fresh_start,
        })
    }

    fn step<S: WindowSink + ?Sized>(
        &mut self,
        p: PoseEvent,
        omega: usize,
        sink: &mut S,
    ) -> Result<(), S::Error> {
        // The first pose only starts window 1.
        let Some(start) = self.last_pose.replace(p) else {
            return Ok(());
        };
        let mut open = match self.open {
            Some(open) => open,
            None => {
                self.count += 1;
                let open = Open {
                    window: self.count,
                    omega,
                    steps: 0,
                    log_time: start.log_time,
                };
                sink.open(&Opening {
                    window: self.count,
                    log_time: start.log_time,
                    chunk_index: None,
                    actions: None,
                    omega,
                    start: Some(start),
                    fresh_start: self.count == 1,
                })?;
                open
            }
        };
        open.steps += 1;
        open.log_time = p.log_time;
        let closes = open.steps >= omega;
        self.open = (!closes).then_some(open);
        sink.pose(&p)?;
        if closes {
            sink.end(&open.end(true))?;
        }
        Ok(())
    }
}

/// The inputs of one window, owned.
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
    /// only if it holds at least ω poses after its chunk's message. A window that did not
    /// close decides nothing.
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

/// A [`WindowSink`] that builds owned [`Window`]s.
#[derive(Debug, Default, Clone)]
struct Collect {
    current: Option<Window>,
    ended: VecDeque<Window>,
}

impl WindowSink for Collect {
    type Error = Infallible;

    fn open(&mut self, w: &Opening<'_>) -> Result<(), Infallible> {
        let mut poses = Vec::with_capacity(w.omega + 2);
        poses.extend(w.start);
        self.current = Some(Window {
            window: w.window,
            log_time: w.log_time,
            chunk_index: w.chunk_index,
            actions: w.actions.map(<[Action]>::to_vec),
            omega: w.omega,
            has_start_pose: w.start.is_some(),
            poses,
            closed: false,
        });
        Ok(())
    }

    fn pose(&mut self, pose: &PoseEvent) -> Result<(), Infallible> {
        if let Some(w) = &mut self.current {
            w.poses.push(*pose);
        }
        Ok(())
    }

    fn end(&mut self, end: &WindowEnd) -> Result<(), Infallible> {
        if let Some(mut w) = self.current.take() {
            w.closed = end.closed;
            self.ended.push_back(w);
        }
        Ok(())
    }
}

/// The [`Windower`]'s windows as owned [`Window`]s, handed out as they end.
///
/// ```
/// use adp_log::{ChunkEvent, Event, PoseEvent, WindowCollector, Windowing};
/// let pose = |t: u64, x: f64| Event::Pose(PoseEvent { log_time: t, step: None, position: [x, 0.0, 0.0], orientation: None });
/// let chunk = |t: u64| Event::Chunk(ChunkEvent { log_time: t, index: None, actions: vec![[0.0; 7]; 2] });
/// let mut w = WindowCollector::new(Windowing::ByChunks);
/// let mut out = Vec::new();
/// for e in [pose(0, 0.0), chunk(1), pose(2, 0.1), pose(3, 0.2), chunk(4), pose(5, 0.3)] {
///     out.extend(w.push(&e));
/// }
/// out.extend(w.finish());
/// assert_eq!(out.len(), 2);
/// assert!(out[0].closed && out[0].poses.len() == 3);  // start pose + 2 steps
/// assert!(!out[1].closed);                            // 1 step of 2
/// # assert_eq!(out[1].poses.len(), 2);
/// ```
#[derive(Debug, Clone)]
pub struct WindowCollector {
    windower: Windower,
    sink: Collect,
}

impl WindowCollector {
    /// A collector cutting as `mode` says.
    pub fn new(mode: Windowing) -> Self {
        WindowCollector {
            windower: Windower::new(mode),
            sink: Collect::default(),
        }
    }

    /// Feeds the next event; returns the window it ended, if any (a chunk or a pose ends
    /// at most one).
    pub fn push(&mut self, event: &Event) -> Option<Window> {
        let Ok(()) = self.windower.push_event(event, &mut self.sink);
        self.sink.ended.pop_front()
    }

    /// Ends the stream: the windows still open (the last chunk's window, closed or not;
    /// or the last partial step window, not closed; with [`Windowing::Auto`] and no chunk,
    /// every step window).
    pub fn finish(mut self) -> Vec<Window> {
        let Ok(()) = self.windower.finish(&mut self.sink);
        self.sink.ended.into()
    }
}

/// Windows of an event stream, as an iterator (a [`WindowCollector`] driven to the end).
pub fn windows<I: IntoIterator<Item = Event>>(events: I, mode: Windowing) -> Windows<I::IntoIter> {
    Windows {
        events: events.into_iter(),
        collector: Some(WindowCollector::new(mode)),
        tail: VecDeque::new(),
    }
}

/// The iterator of [`windows`].
pub struct Windows<I> {
    events: I,
    collector: Option<WindowCollector>,
    tail: VecDeque<Window>,
}

impl<I: Iterator<Item = Event>> Iterator for Windows<I> {
    type Item = Window;

    fn next(&mut self) -> Option<Window> {
        loop {
            let Some(c) = self.collector.as_mut() else {
                return self.tail.pop_front();
            };
            match self.events.next() {
                Some(e) => {
                    if let Some(out) = c.push(&e) {
                        return Some(out);
                    }
                }
                None => {
                    if let Some(c) = self.collector.take() {
                        self.tail = c.finish().into();
                    }
                }
            }
        }
    }
}
