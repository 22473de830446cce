//! The audit: decisions logged at run time against the replayed ones, window by window.
//!
//! Both sides arrive in window order, roughly together, so the audit matches them as they
//! come and keeps only the unmatched ones (a few bytes each). For each window it compares
//! the state, and the reason and δ where the log has them. At the end:
//!
//! - a logged decision the replay never made is a mismatch (*missing in the replay*),
//!   unless the file is damaged and the window lies beyond its intact data;
//! - a replayed decision the log lacks is a mismatch (*missing in the log*) when a later
//!   window was logged; replayed decisions after the log's last one are reported but not
//!   counted (a run that stops at success never closes its last window, SPEC §4).
//!
//! The first divergence, the mismatch of the lowest window, gets a likely cause
//! ([`Mismatch::cause`]): later mismatches are often its consequences.

use std::collections::VecDeque;

use adp_core::{Decision, Reason, State, Thresholds};
use adp_log::LoggedDecision;

/// What the log says about one window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Logged {
    /// The window the decision is for.
    pub window: u64,
    /// Log time of the decision's message, ns.
    pub log_time: u64,
    /// The logged state.
    pub state: State,
    /// The logged reason, when present.
    pub reason: Option<Reason>,
    /// The logged δ (`None`: none or invalid).
    pub delta: Option<f64>,
}

impl Logged {
    /// A decision the log holds, logged at `log_time`.
    pub fn of(log_time: u64, d: &LoggedDecision) -> Self {
        Logged {
            window: d.window,
            log_time,
            state: d.state,
            reason: Some(d.reason),
            delta: d.delta,
        }
    }
}

/// What the replay says about one window (the parts the audit compares).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Replayed {
    /// The window the decision is for.
    pub window: u64,
    /// Log time of the decision, ns.
    pub log_time: u64,
    /// The replayed state.
    pub state: State,
    /// The replayed reason (`None` for window 1, which no motion decides).
    pub reason: Option<Reason>,
    /// The replayed δ.
    pub delta: Option<f64>,
    /// Thresholds δ was compared with.
    pub thresholds: Thresholds,
}

impl Replayed {
    /// From a gate decision.
    pub fn from_decision(log_time: u64, d: &Decision) -> Self {
        Replayed {
            window: d.window,
            log_time,
            state: d.state,
            reason: Some(d.reason),
            delta: d.delta,
            thresholds: d.thresholds,
        }
    }
}

/// What kind of difference a mismatch is (`differs`, `missing_in_replay`,
/// `missing_in_log`, `logged_twice`: `Display` and serde).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, strum::Display, strum::IntoStaticStr,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum Kind {
    /// Both decided the window, differently.
    Differs,
    /// The log has a decision the replay never made.
    MissingInReplay,
    /// The replay made a decision the log lacks (with later windows logged).
    MissingInLog,
    /// The log holds two decisions for the window with different states (`logged` is
    /// the later copy): whichever ran, the log cannot agree with one replay.
    LoggedTwice,
}

/// One window where the log and the replay disagree.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mismatch {
    /// The window.
    pub window: u64,
    /// What kind.
    pub kind: Kind,
    /// The states differ.
    pub state: bool,
    /// The reasons differ (both present).
    pub reason: bool,
    /// The δ differ beyond the tolerance, or one is invalid and the other is not.
    pub delta: bool,
    /// The logged side.
    pub logged: Option<Logged>,
    /// The replayed side.
    pub replayed: Option<Replayed>,
}

impl Mismatch {
    /// Which fields differ, in words (`"state, δ"`), or the kind for missing windows.
    pub fn what(&self) -> String {
        match self.kind {
            Kind::MissingInReplay => "missing in the replay".into(),
            Kind::MissingInLog => "missing in the log".into(),
            Kind::LoggedTwice => "logged twice with different states".into(),
            Kind::Differs => {
                let mut parts = Vec::new();
                if self.state {
                    parts.push("state");
                }
                if self.reason {
                    parts.push("reason");
                }
                if self.delta {
                    parts.push("δ");
                }
                parts.join(", ")
            }
        }
    }

    /// The likely cause of this mismatch, were it the first divergence.
    pub fn cause(&self) -> String {
        let (Some(l), Some(r)) = (self.logged, self.replayed) else {
            return match self.kind {
                Kind::LoggedTwice => "the log holds two decisions with different states for \
                    this window: two runs written into one log, or a decision message \
                    rewritten"
                    .into(),
                Kind::MissingInReplay => "the replay closed fewer windows than the run: poses \
                    or chunks missing from the log, another ω (--omega), or other topics \
                    (--actions-topic, --pose-topic)"
                    .into(),
                _ => "the run logged no decision for a window the replay closed: a decision \
                      message was lost, or the run windowed its poses differently"
                    .into(),
            };
        };
        if self.delta {
            return match (l.delta, r.delta) {
                (None, Some(_)) => "the run found this window's input invalid (NaN or ±Inf) or \
                    logged no δ; the replay found it valid: the run saw other data than the log \
                    holds, or measured another source of motion"
                    .into(),
                (Some(_), None) => "the replay found this window's input invalid (NaN or ±Inf); \
                    the run did not: the log holds other values than the run saw"
                    .into(),
                _ => "different δ: the motion was measured differently: another source of \
                      motion (--mode commanded|observed), distance (net, arc, hypot), frame, or \
                      ω, or the run saw other poses than the log holds; check --config"
                    .into(),
            };
        }
        if self.state {
            let reasons = [l.reason, r.reason];
            let either = |x: Reason| reasons.contains(&Some(x));
            if either(Reason::StreakReset) {
                return "same δ, but the consecutive-prune reset acted on one side only: another \
                        reset limit (reset_limit, limit_max_consecutive_pruned) or reset switch, \
                        or a pruned streak counted differently"
                    .into();
            }
            if either(Reason::ColdStart) {
                return "same δ, but cold start differs: another cold_start".into();
            }
            if either(Reason::InsufficientHistory) {
                return "same δ, but the history requirement differs: the rule's history \
                        setting or τ (the reference needs max(3, τ) deltas, the paper two)"
                    .into();
            }
            if let Some(d) = r.delta {
                if r.thresholds.values().any(|t| t == d) {
                    return "same δ, and δ equals the threshold it was compared with: a tie \
                            settled differently (ties = reference or paper)"
                        .into();
                }
            }
            if either(Reason::MiddleHold) || either(Reason::MiddlePrune) {
                return "same δ, but the middle case differs: middle = hold or prune \
                        (adjacent_last_state)"
                    .into();
            }
            return "same δ, different state: another rule (mean, ema, extrema), τ or α, or \
                    an earlier difference in the δ history"
                .into();
        }
        "same state and δ, different reason: the run names its reasons differently, or its \
         rule differs in a way that did not change the state yet"
            .into()
    }
}

/// How close two δ must be to agree: `|a − b| ≤ abs + rel·max(|a|, |b|)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerance {
    /// Absolute part, metres.
    pub abs: f64,
    /// Relative part.
    pub rel: f64,
}

impl Default for Tolerance {
    fn default() -> Self {
        Tolerance {
            abs: 1e-12,
            rel: 1e-9,
        }
    }
}

impl Tolerance {
    fn agree(&self, a: Option<f64>, b: Option<f64>) -> bool {
        match (a, b) {
            (Some(a), Some(b)) => {
                a == b || (a - b).abs() <= self.abs + self.rel * a.abs().max(b.abs())
            }
            (None, None) => true,
            _ => false,
        }
    }
}

/// The audit's result.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AuditReport {
    /// Logged decisions read.
    pub logged: u64,
    /// Windows compared (both sides present).
    pub compared: u64,
    /// Windows that agree.
    pub agreed: u64,
    /// Mismatches, by window (at most [`Audit::KEEP`] kept; see `mismatch_count`).
    pub mismatches: Vec<Mismatch>,
    /// All mismatches, kept or not.
    pub mismatch_count: u64,
    /// Replayed decisions after the log's last one (not counted as mismatches).
    pub unlogged_tail: u64,
    /// Logged decisions beyond the intact data of a damaged file (not counted).
    pub beyond_damage: u64,
    /// Logged decisions for a window logged more than once (the later ones are ignored).
    pub duplicates: u64,
}

impl AuditReport {
    /// Whether every compared window agrees and none is missing.
    pub fn agrees(&self) -> bool {
        self.mismatch_count == 0
    }

    /// The first divergence: the mismatch of the lowest window.
    pub fn first(&self) -> Option<&Mismatch> {
        self.mismatches.first()
    }
}

/// Decisions waiting for their counterpart, sorted by window. Both sides arrive in window
/// order, so the queue stays short and reuses its storage (nothing allocated per window).
#[derive(Debug, Clone)]
struct Pending<T>(VecDeque<(u64, T)>);

impl<T> Default for Pending<T> {
    fn default() -> Self {
        Pending(VecDeque::new())
    }
}

impl<T> Pending<T> {
    fn len(&self) -> usize {
        self.0.len()
    }

    fn pop_oldest(&mut self) -> Option<T> {
        self.0.pop_front().map(|(_, t)| t)
    }

    fn take(&mut self, window: u64) -> Option<T> {
        let i = self.0.binary_search_by_key(&window, |(w, _)| *w).ok()?;
        self.0.remove(i).map(|(_, t)| t)
    }

    fn put(&mut self, window: u64, item: T) {
        match self.0.back() {
            Some((w, _)) if *w >= window => {
                let i = self.0.partition_point(|(w, _)| *w < window);
                self.0.insert(i, (window, item));
            }
            _ => self.0.push_back((window, item)),
        }
    }
}

/// The set of windows logged so far: one bit each up to [`Seen::DENSE`] windows, and a
/// sorted set beyond. A window number comes from the log, so its size must not decide
/// the memory: the bitmap grows only as far as real episodes reach (2 MiB at most), and
/// each larger number costs one entry, as any other message does.
#[derive(Debug, Clone, Default)]
struct Seen {
    bits: Vec<u64>,
    /// Whether the window's first logged decision was pruned, beside `bits`.
    pruned: Vec<u64>,
    sparse: std::collections::BTreeMap<u64, bool>,
}

impl Seen {
    /// Windows kept as bits: 2²⁴ (16.7 M windows, about 13 days of 8-step chunks at 15 Hz).
    const DENSE: u64 = 1 << 24;

    /// Adds a window whose decision is `pruned` or not; when it was there already, the
    /// first decision's (`Some(pruned)`), which stays.
    fn insert(&mut self, window: u64, pruned: bool) -> Option<bool> {
        if window >= Self::DENSE {
            return match self.sparse.entry(window) {
                std::collections::btree_map::Entry::Occupied(e) => Some(*e.get()),
                std::collections::btree_map::Entry::Vacant(e) => {
                    e.insert(pruned);
                    None
                }
            };
        }
        // Below DENSE, so the index fits any usize of 32 bits or more.
        let i = (window / 64) as usize;
        if i >= self.bits.len() {
            self.bits.resize(i + 1, 0);
            self.pruned.resize(i + 1, 0);
        }
        let bit = 1u64 << (window % 64);
        if self.bits[i] & bit != 0 {
            return Some(self.pruned[i] & bit != 0);
        }
        self.bits[i] |= bit;
        if pruned {
            self.pruned[i] |= bit;
        }
        None
    }
}

/// A streaming audit (see the [module docs](self)).
#[derive(Debug, Clone, Default)]
pub struct Audit {
    tolerance: Tolerance,
    /// Unmatched logged decisions, by window.
    logged: Pending<Logged>,
    /// Unmatched replayed decisions, by window.
    replayed: Pending<Replayed>,
    /// Windows logged so far (see [`Seen`]).
    seen_logged: Seen,
    max_logged: u64,
    max_replayed: u64,
    initial: Option<adp_core::State>,
    report: AuditReport,
}

impl Audit {
    /// Mismatches kept in the report (the count goes on).
    pub const KEEP: usize = 10_000;

    /// Unmatched replayed decisions held while waiting for their logged counterparts; past
    /// this many, the oldest is settled as if the log had ended (memory stays bounded:
    /// about 128 MiB). 2²⁰ windows (about 6 days of 8-step chunks at 15 Hz), so that a log
    /// whose decisions are all stored after its chunks and poses (one chunk at the end of
    /// the file) still pairs every window with its logged decision.
    pub const PENDING: usize = 1 << 20;

    /// An audit with a δ tolerance.
    pub fn new(tolerance: Tolerance) -> Self {
        Audit {
            tolerance,
            ..Audit::default()
        }
    }

    /// Sets the state window 1 runs with, against which a logged decision for window 1
    /// (made before any motion) is compared (state only).
    pub fn with_initial(mut self, state: State) -> Self {
        self.initial = Some(state);
        self
    }

    /// A logged decision.
    pub fn logged(&mut self, l: Logged) {
        if let Some(first) = self.seen_logged.insert(l.window, l.state.is_pruned()) {
            self.report.duplicates += 1;
            if first != l.state.is_pruned() {
                self.push(Mismatch {
                    window: l.window,
                    kind: Kind::LoggedTwice,
                    state: true,
                    reason: false,
                    delta: false,
                    logged: Some(l),
                    replayed: None,
                });
            }
            return;
        }
        self.report.logged += 1;
        self.max_logged = self.max_logged.max(l.window);
        if l.window <= 1 {
            if let Some(state) = self.initial {
                let r = Replayed {
                    window: l.window,
                    log_time: l.log_time,
                    state,
                    reason: None,
                    delta: None,
                    thresholds: Thresholds::default(),
                };
                let l = Logged { delta: None, ..l };
                self.compare(l, r);
                return;
            }
        }
        match self.replayed.take(l.window) {
            Some(r) => self.compare(l, r),
            None => self.logged.put(l.window, l),
        }
    }

    /// A replayed decision.
    pub fn replayed(&mut self, r: Replayed) {
        self.max_replayed = self.max_replayed.max(r.window);
        match self.logged.take(r.window) {
            Some(l) => self.compare(l, r),
            None => self.replayed.put(r.window, r),
        }
        // Bounded memory on long logs that log no decisions (or log them very late): the
        // oldest unmatched replayed decision is settled now, as `finish` would settle it.
        if self.replayed.len() > Self::PENDING {
            if let Some(r) = self.replayed.pop_oldest() {
                self.settle_replayed(r);
            }
        }
    }

    fn settle_replayed(&mut self, r: Replayed) {
        if r.window > self.max_logged {
            self.report.unlogged_tail += 1;
            return;
        }
        self.push(Mismatch {
            window: r.window,
            kind: Kind::MissingInLog,
            state: false,
            reason: false,
            delta: false,
            logged: None,
            replayed: Some(r),
        });
    }

    fn compare(&mut self, l: Logged, r: Replayed) {
        self.report.compared += 1;
        let state = l.state != r.state;
        let reason = matches!((l.reason, r.reason), (Some(a), Some(b)) if a != b);
        // δ is compared when the log has one, or says the input was invalid.
        let delta = match (l.delta, l.reason) {
            (None, Some(Reason::InvalidInput)) => r.delta.is_some(),
            (None, _) => false,
            (Some(_), _) => !self.tolerance.agree(l.delta, r.delta),
        };
        if state || reason || delta {
            self.push(Mismatch {
                window: l.window,
                kind: Kind::Differs,
                state,
                reason,
                delta,
                logged: Some(l),
                replayed: Some(r),
            });
        } else {
            self.report.agreed += 1;
        }
    }

    fn push(&mut self, m: Mismatch) {
        self.report.mismatch_count += 1;
        if self.report.mismatches.len() < Self::KEEP {
            self.report.mismatches.push(m);
        }
    }

    /// Ends the audit. For a `damaged` file, logged decisions the replay never reached lie
    /// beyond its intact data (after the replay's last window) and are not counted as
    /// missing.
    pub fn finish(mut self, damaged: bool) -> AuditReport {
        for (_, l) in std::mem::take(&mut self.logged).0 {
            if damaged && l.window > self.max_replayed {
                self.report.beyond_damage += 1;
                continue;
            }
            self.push(Mismatch {
                window: l.window,
                kind: Kind::MissingInReplay,
                state: false,
                reason: false,
                delta: false,
                logged: Some(l),
                replayed: None,
            });
        }
        for (_, r) in std::mem::take(&mut self.replayed).0 {
            self.settle_replayed(r);
        }
        self.report.mismatches.sort_by_key(|m| m.window);
        self.report
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn logged(window: u64, state: State, reason: Reason, delta: Option<f64>) -> Logged {
        Logged {
            window,
            log_time: window,
            state,
            reason: Some(reason),
            delta,
        }
    }

    fn replayed(window: u64, state: State, reason: Reason, delta: Option<f64>) -> Replayed {
        Replayed {
            window,
            log_time: window,
            state,
            reason: Some(reason),
            delta,
            thresholds: Thresholds::default(),
        }
    }

    #[test]
    fn a_log_without_decisions_holds_bounded_memory() {
        let mut a = Audit::new(Tolerance::default());
        let n = Audit::PENDING as u64 + 100;
        for w in 2..2 + n {
            a.replayed(replayed(w, State::Full, Reason::Below, Some(0.1)));
            assert!(a.replayed.len() <= Audit::PENDING);
        }
        let r = a.finish(false);
        assert!(r.agrees(), "{r:?}");
        assert_eq!((r.compared, r.unlogged_tail), (0, n));
    }

    #[test]
    fn huge_window_numbers_cost_an_entry_not_their_size() {
        let mut a = Audit::new(Tolerance::default());
        for w in [2, 3, 1 << 33, 1 << 40, u64::MAX] {
            a.logged(logged(w, State::Full, Reason::Below, Some(0.1)));
        }
        // The bitmap reaches window 3 only; the three huge numbers are entries.
        assert_eq!(a.seen_logged.bits.len(), 1);
        assert_eq!(a.seen_logged.sparse.len(), 3);
        // Repeats are still caught on both sides of the dense bound, with the first
        // decision's state.
        let seen = &mut a.seen_logged;
        assert_eq!(seen.insert(3, true), Some(false));
        assert_eq!(seen.insert(1 << 40, true), Some(false));
        assert_eq!(seen.insert(Seen::DENSE - 1, true), None);
        assert_eq!(seen.insert(Seen::DENSE, true), None);
        assert_eq!(seen.insert(Seen::DENSE, false), Some(true));
        assert_eq!(seen.insert(Seen::DENSE - 1, false), Some(true));
    }

    #[test]
    fn agreement_in_any_arrival_order() {
        let mut a = Audit::new(Tolerance::default());
        a.replayed(replayed(2, State::Full, Reason::Below, Some(0.1)));
        a.logged(logged(2, State::Full, Reason::Below, Some(0.1)));
        a.logged(logged(3, State::Pruned, Reason::Above, Some(0.3)));
        a.replayed(replayed(3, State::Pruned, Reason::Above, Some(0.3 + 1e-15)));
        a.replayed(replayed(4, State::Pruned, Reason::Above, Some(0.4)));
        let r = a.finish(false);
        assert!(r.agrees(), "{r:?}");
        assert_eq!((r.compared, r.agreed, r.unlogged_tail), (2, 2, 1));
    }

    #[test]
    fn first_divergence_and_cause() {
        let mut a = Audit::new(Tolerance::default());
        a.logged(logged(2, State::Full, Reason::Below, Some(0.1)));
        a.logged(logged(3, State::Full, Reason::Below, Some(0.2)));
        a.logged(logged(4, State::Full, Reason::StreakReset, Some(0.3)));
        a.replayed(replayed(4, State::Pruned, Reason::Above, Some(0.3)));
        a.replayed(replayed(3, State::Pruned, Reason::Above, Some(0.25)));
        a.replayed(replayed(2, State::Full, Reason::Below, Some(0.1)));
        let r = a.finish(false);
        assert_eq!(r.mismatch_count, 2);
        let first = r.first().unwrap();
        assert_eq!(first.window, 3);
        assert!(first.delta && first.state);
        assert!(first.cause().starts_with("different δ"));
        assert!(r.mismatches[1].cause().contains("reset"));
    }

    #[test]
    fn missing_windows() {
        let mut a = Audit::new(Tolerance::default());
        a.logged(logged(2, State::Full, Reason::Below, None));
        a.logged(logged(4, State::Full, Reason::Below, None));
        a.replayed(replayed(2, State::Full, Reason::Below, Some(0.0)));
        a.replayed(replayed(3, State::Full, Reason::Below, Some(0.0)));
        let r = a.clone().finish(false);
        assert_eq!(r.mismatch_count, 2);
        assert_eq!(r.mismatches[0].kind, Kind::MissingInLog);
        assert_eq!(r.mismatches[1].kind, Kind::MissingInReplay);
        // In a damaged file the logged window 4 lies beyond the intact data.
        let r = a.finish(true);
        assert_eq!((r.mismatch_count, r.beyond_damage), (1, 1));
    }

    #[test]
    fn invalid_input_compares_delta() {
        let mut a = Audit::new(Tolerance::default());
        a.logged(logged(2, State::Full, Reason::InvalidInput, None));
        a.replayed(replayed(2, State::Full, Reason::InvalidInput, None));
        a.logged(logged(3, State::Full, Reason::InvalidInput, None));
        a.replayed(replayed(3, State::Full, Reason::Below, Some(0.1)));
        let r = a.finish(false);
        assert_eq!(r.mismatch_count, 1);
        assert!(r.mismatches[0].delta && r.mismatches[0].reason);
    }

    #[test]
    fn window_one_against_the_initial_state() {
        let mut a = Audit::new(Tolerance::default()).with_initial(State::Full);
        a.logged(logged(1, State::Full, Reason::InsufficientHistory, None));
        assert!(a.clone().finish(false).agrees());
        let mut a = Audit::new(Tolerance::default()).with_initial(State::Pruned);
        a.logged(logged(1, State::Full, Reason::InsufficientHistory, None));
        let r = a.finish(false);
        assert!(r.mismatches[0].state && !r.mismatches[0].reason);
    }

    #[test]
    fn duplicates_are_counted_and_a_contradicting_one_is_a_mismatch() {
        // The same decision twice: counted, the later copy ignored.
        let mut a = Audit::new(Tolerance::default());
        a.logged(logged(2, State::Full, Reason::Below, None));
        a.logged(logged(2, State::Full, Reason::Below, None));
        a.replayed(replayed(2, State::Full, Reason::Below, Some(0.0)));
        let r = a.finish(false);
        assert!(r.agrees());
        assert_eq!(r.duplicates, 1);
        // Another state for the same window: whichever ran, the log cannot agree, in
        // any arrival order and whichever copy the replay agrees with.
        for (first, second) in [(State::Full, State::Pruned), (State::Pruned, State::Full)] {
            let mut a = Audit::new(Tolerance::default());
            a.replayed(replayed(2, State::Full, Reason::Below, Some(0.0)));
            a.logged(logged(2, first, Reason::Below, None));
            a.logged(logged(2, second, Reason::Above, None));
            let r = a.finish(false);
            assert!(!r.agrees());
            assert_eq!(r.duplicates, 1);
            let m = r
                .mismatches
                .iter()
                .find(|m| m.kind == Kind::LoggedTwice)
                .unwrap();
            assert_eq!((m.window, m.logged.map(|l| l.state)), (2, Some(second)));
        }
    }

    #[test]
    fn a_tie_at_any_threshold_of_the_table_is_named() {
        for &t in adp_core::Threshold::ALL {
            let mut a = Audit::new(Tolerance::default());
            a.logged(logged(5, State::Full, Reason::Below, Some(0.25)));
            a.replayed(Replayed {
                thresholds: Thresholds::default().with(t, 0.25),
                ..replayed(5, State::Pruned, Reason::Above, Some(0.25))
            });
            let r = a.finish(false);
            let cause = r.first().unwrap().cause();
            assert!(cause.contains("a tie settled differently"), "{t}: {cause}");
            // δ beside the threshold is no tie.
            let mut a = Audit::new(Tolerance::default());
            a.logged(logged(5, State::Full, Reason::Below, Some(0.25)));
            a.replayed(Replayed {
                thresholds: Thresholds::default().with(t, 0.2),
                ..replayed(5, State::Pruned, Reason::Above, Some(0.25))
            });
            let cause = a.finish(false).first().unwrap().cause();
            assert!(!cause.contains("tie"), "{t}: {cause}");
        }
    }
}
