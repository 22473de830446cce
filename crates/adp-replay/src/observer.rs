//! Watching a replay as it happens: the [`Observer`] trait, what it learns at the start
//! ([`Start`]), and the observers every front end needs: [`Ignore`], [`Tee`] (several in
//! one), [`Records`] (the decisions, in memory) and [`LogDecisions`] (the decisions as the
//! log format stores them, to write an annotated copy of the log).

use adp_core::State;
use adp_core::config::{GateConfig, Source as MotionSource};
use adp_log::{DecisionEvent, Event, LoggedDecision};

use crate::engine::Record;
use crate::error::ObserverError;
use crate::report::Topics;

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

/// Receives a replay as it happens. Every method has a default that does nothing; an
/// error stops the replay and comes back as [`ReplayError::Observer`](crate::ReplayError).
pub trait Observer {
    /// The replay starts (the mode is chosen).
    fn start(&mut self, _start: &Start<'_>) -> Result<(), ObserverError> {
        Ok(())
    }
    /// An event of the log, in log-time order (before the decision it may cause).
    fn event(&mut self, _event: &Event) -> Result<(), ObserverError> {
        Ok(())
    }
    /// A replayed decision.
    fn record(&mut self, _record: &Record) -> Result<(), ObserverError> {
        Ok(())
    }
}

/// An observer that does nothing.
#[derive(Debug, Default, Clone, Copy)]
pub struct Ignore;

impl Observer for Ignore {}

/// Several observers in one, told in order.
#[derive(Default)]
pub struct Tee<'a> {
    parts: Vec<&'a mut dyn Observer>,
}

impl<'a> Tee<'a> {
    /// No observer yet.
    pub fn new() -> Self {
        Tee { parts: Vec::new() }
    }

    /// Adds an observer.
    pub fn with(mut self, observer: &'a mut dyn Observer) -> Self {
        self.parts.push(observer);
        self
    }

    /// Adds an observer, when there is one.
    pub fn with_some<O: Observer>(self, observer: Option<&'a mut O>) -> Self {
        match observer {
            Some(o) => self.with(o),
            None => self,
        }
    }
}

impl Observer for Tee<'_> {
    fn start(&mut self, start: &Start<'_>) -> Result<(), ObserverError> {
        self.parts.iter_mut().try_for_each(|p| p.start(start))
    }
    fn event(&mut self, event: &Event) -> Result<(), ObserverError> {
        self.parts.iter_mut().try_for_each(|p| p.event(event))
    }
    fn record(&mut self, record: &Record) -> Result<(), ObserverError> {
        self.parts.iter_mut().try_for_each(|p| p.record(record))
    }
}

/// The replayed decisions, in window order, kept in memory.
#[derive(Debug, Default, Clone)]
pub struct Records(pub Vec<Record>);

impl Observer for Records {
    fn record(&mut self, record: &Record) -> Result<(), ObserverError> {
        self.0.push(*record);
        Ok(())
    }
}

/// The replayed decisions as the log format stores them (`adp.GateDecision` messages
/// with their log times), for [`adp_log::copy_with_decisions`].
#[derive(Debug, Default, Clone)]
pub struct LogDecisions(pub Vec<DecisionEvent>);

impl Observer for LogDecisions {
    fn record(&mut self, record: &Record) -> Result<(), ObserverError> {
        self.0.push(DecisionEvent {
            log_time: record.log_time,
            decision: LoggedDecision::from(&record.decision),
        });
        Ok(())
    }
}
