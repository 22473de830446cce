//! `adp-cli replay FILE...`: the gate over each log, its decisions as a table, JSON Lines
//! or CSV, the audit against run-time decisions, and optionally a figure and an annotated
//! copy of the log.

use std::fs::File;
use std::io::{BufWriter, IsTerminal, Write};
use std::path::Path;

use adp_core::Config;
use adp_log::{CopyOptions, DecisionEvent, Event, LoggedDecision};
use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;

use crate::audit::Tolerance;
use crate::cli::{Format, ReplayArgs};
use crate::commands::read_options;
use crate::cost::{self, Estimate};
use crate::engine::Record;
use crate::episode::{self, Report, outcome};
use crate::outcome::Outcome;
use crate::output::{self, Named, Pending};
use crate::render::csv::{self, Csv};
use crate::render::jsonl::JsonLines;
use crate::render::summary::{self, FileRow};
use crate::render::svg::{self, PlotData};
use crate::render::table::Table;
use crate::replay::{self, FileReport, Integrity, Observer, Setup, Source, Start};

/// Several observers in one.
struct Tee<'a> {
    parts: Vec<&'a mut dyn Observer>,
}

impl Observer for Tee<'_> {
    fn start(&mut self, start: &Start<'_>) -> Result<()> {
        self.parts.iter_mut().try_for_each(|p| p.start(start))
    }
    fn event(&mut self, event: &Event) -> Result<()> {
        self.parts.iter_mut().try_for_each(|p| p.event(event))
    }
    fn record(&mut self, record: &Record) -> Result<()> {
        self.parts.iter_mut().try_for_each(|p| p.record(record))
    }
}

/// The decisions' renderer of a one-file run.
enum Renderer<W: Write> {
    Table(Table<W>),
    Json(JsonLines<W>),
    Csv(Csv<W>),
}

impl<W: Write> Observer for Renderer<W> {
    fn start(&mut self, start: &Start<'_>) -> Result<()> {
        match self {
            Renderer::Table(t) => t.start(start),
            Renderer::Json(j) => j.start(start),
            Renderer::Csv(c) => c.start(start),
        }
    }
    fn record(&mut self, record: &Record) -> Result<()> {
        match self {
            Renderer::Table(t) => t.record(record),
            Renderer::Json(j) => j.record(record),
            Renderer::Csv(c) => c.record(record),
        }
    }
}

/// Collects replayed decisions as the log format stores them (for `--write`).
#[derive(Default)]
struct Collect {
    decisions: Vec<DecisionEvent>,
}

impl Observer for Collect {
    fn record(&mut self, record: &Record) -> Result<()> {
        self.decisions.push(DecisionEvent {
            log_time: record.log_time,
            decision: LoggedDecision::from(&record.decision),
        });
        Ok(())
    }
}

/// Everything that holds for every file of a run.
pub struct Plan {
    /// How each file is replayed.
    pub setup: Setup,
    format: Format,
    /// The model of the FLOPs estimate.
    pub model: String,
    /// Its keep ratio ρ.
    pub ratio: f64,
}

impl Plan {
    /// The FLOPs estimate at pruned share `gamma`.
    pub fn estimate(&self, gamma: f64) -> Option<Estimate> {
        cost::estimate(&self.model, self.ratio, gamma).ok()
    }

    /// The [`Report`] of a replayed file.
    pub fn report(&self, label: &str, report: &FileReport) -> Report {
        let estimate = report.tally.pruned_share().and_then(|g| self.estimate(g));
        Report::of(label, report, estimate.as_ref())
    }
}

/// The plan of a run: the gate (preset or config file, whose notes go to stderr), the
/// source of motion, topics, audit and FLOPs settings, all checked before any file is read.
pub fn plan(args: &ReplayArgs) -> Result<Plan> {
    plan_with(args, None)
}

/// [`plan`] with a config already read (and how to name it), in place of `--config` and
/// `--preset`.
pub fn plan_with(args: &ReplayArgs, config: Option<(Config, String)>) -> Result<Plan> {
    let (config, label) = match (config, &args.config) {
        (Some(given), _) => given,
        (None, Some(path)) => (
            Config::from_path(path)?,
            format!("config {}", path.display()),
        ),
        (None, None) => (
            Config {
                gate: adp_core::GateConfig::preset(&args.preset)?,
                ..Config::default()
            },
            format!("{} preset", args.preset),
        ),
    };
    for note in &config.notes {
        eprintln!("warning: config: {note}");
    }
    let ratio = args.ratio.unwrap_or(config.selector.ratio);
    cost::check(&args.model, ratio)?;
    if !(args.tolerance.is_finite() && args.tolerance >= 0.0) {
        bail!(
            "--tolerance must be a non-negative number, got {}",
            args.tolerance
        );
    }
    let omega = match args.omega {
        Some(w) => Some(usize::try_from(w).context("--omega is too large")?),
        None => None,
    };
    let setup = Setup {
        gate: config.gate,
        gate_label: label,
        mode: args.mode,
        omega,
        read: read_options(&args.topics)?,
        audit: !args.no_audit,
        strict: args.strict,
        tolerance: Tolerance {
            rel: args.tolerance,
            ..Tolerance::default()
        },
    };
    Ok(Plan {
        setup,
        format: args.output_format(),
        model: args.model.clone(),
        ratio,
    })
}

/// Diagnostics of one file for stderr: where damaged data ended, the reader's notes.
fn diagnostics(label: &str, report: &FileReport) -> String {
    let mut s = String::new();
    match &report.integrity {
        Integrity::Intact => {}
        Integrity::DataIntact(why) => s.push_str(&format!(
            "warning: {label}: every message was read, but {why}\n"
        )),
        Integrity::Damaged(why) => s.push_str(&format!(
            "warning: {label}: damaged, replayed what was intact: {why}\n"
        )),
    }
    for u in &report.read.undecodable {
        let what = match u.role {
            adp_log::Role::Actions if report.poses_only.is_none() => {
                ", each replayed as an invalid_input window"
            }
            _ => "",
        };
        s.push_str(&format!(
            "warning: {label}: {} message(s) on {} ({}) could not be decoded{what}, the first \
             at log time {} ns: {}\n",
            u.count,
            u.topic,
            u.role,
            u.first_log_time,
            adp_core::error::brief(&u.cause)
        ));
    }
    for n in &report.read.notes {
        s.push_str(&format!("note: {label}: {n}\n"));
    }
    if report.read.out_of_order > 0 {
        s.push_str(&format!(
            "note: {label}: {} events came out of log-time order\n",
            report.read.out_of_order
        ));
    }
    s
}

fn progress_bar(total: u64) -> Option<ProgressBar> {
    if !std::io::stderr().is_terminal() {
        return None;
    }
    let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
    if let Ok(style) = ProgressStyle::with_template(
        "{spinner} {bar:40} {bytes}/{total_bytes} {bytes_per_sec} eta {eta} {msg}",
    ) {
        bar.set_style(style);
    }
    Some(bar)
}

/// Bytes above which one file gets a progress bar on a terminal.
const BAR_BYTES: u64 = 64 << 20;

/// Runs the command.
pub fn run(args: &ReplayArgs) -> Result<Outcome> {
    let plan = plan(args)?;
    let mut inputs: Vec<Named<'_>> = args
        .files
        .iter()
        .map(|path| Named {
            flag: "input",
            path,
        })
        .collect();
    if let Some(config) = &args.config {
        inputs.push(Named {
            flag: "--config",
            path: config,
        });
    }
    let outputs: Vec<Named<'_>> = [
        ("--write", &args.write),
        ("--plot", &args.plot),
        ("--report", &args.report),
    ]
    .into_iter()
    .filter_map(|(flag, p)| p.as_deref().map(|path| Named { flag, path }))
    .collect();
    output::check(&inputs, &outputs)?;
    if args.files.len() > 1 {
        if args.plot.is_some() || args.write.is_some() {
            bail!(
                "--plot and --write take one input file ({} given)",
                args.files.len()
            );
        }
        return many(args, &plan);
    }
    one(args, &plan, &args.files[0])
}

fn one(args: &ReplayArgs, plan: &Plan, path: &Path) -> Result<Outcome> {
    let label = path.display().to_string();
    let stdout = std::io::stdout().lock();
    let mut out = BufWriter::with_capacity(1 << 16, stdout);
    let mut plot = args.plot.as_ref().map(|_| PlotData::new());
    let mut collect = args.write.as_ref().map(|_| Collect::default());
    let size = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    let bar = if size >= BAR_BYTES {
        progress_bar(size)
    } else {
        None
    };
    let source = Source::Path(path.to_path_buf());
    let report = {
        let mut renderer = match plan.format {
            Format::Table => Renderer::Table(Table::new(&mut out)),
            Format::Json => Renderer::Json(JsonLines::new(&mut out, None)),
            Format::Csv => Renderer::Csv(Csv::new(&mut out, None, true)),
        };
        let mut parts: Vec<&mut dyn Observer> = vec![&mut renderer];
        if let Some(p) = plot.as_mut() {
            parts.push(p);
        }
        if let Some(c) = collect.as_mut() {
            parts.push(c);
        }
        let mut tee = Tee { parts };
        replay::replay_with_progress(&source, &plan.setup, &mut tee, bar.as_ref())
            .with_context(|| label.clone())?
    };
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let estimate = report.tally.pruned_share().and_then(|g| plan.estimate(g));
    match plan.format {
        Format::Table => {
            out.write_all(summary::file_summary(&report, estimate.as_ref()).as_bytes())?;
        }
        Format::Json | Format::Csv => {
            if let Some(a) = &report.audit {
                eprint!("{}", summary::audit_text(a));
                if let (false, Some(hint)) = (a.agrees(), &report.config_hint) {
                    eprintln!("  note: {hint}");
                }
            }
        }
    }
    out.flush()?;
    eprint!("{}", diagnostics(&label, &report));
    if let (Some(path_svg), Some(p)) = (&args.plot, &plot) {
        output::write(path_svg, svg::render(p).as_bytes())?;
        eprintln!("wrote {}", path_svg.display());
    }
    if let (Some(out_path), Some(c)) = (&args.write, collect) {
        write_copy(path, out_path, c.decisions)?;
    }
    if let Some(report_path) = &args.report {
        write_reports(report_path, &[plan.report(&label, &report)])?;
    }
    Ok(outcome(&report))
}

/// Writes `--report FILE`: one JSON object per input file, in the order given.
fn write_reports(path: &Path, reports: &[Report]) -> Result<()> {
    let mut pending = Pending::create(path)?;
    for r in reports {
        serde_json::to_writer(pending.writer(), r)?;
        pending.writer().write_all(b"\n")?;
    }
    pending.commit()
}

fn write_copy(input: &Path, output: &Path, decisions: Vec<DecisionEvent>) -> Result<()> {
    let reader = File::open(input).with_context(|| format!("cannot open {}", input.display()))?;
    let mut pending = Pending::create(output)?;
    let Some(file) = pending.take() else {
        bail!("cannot write {}", output.display());
    };
    let (file, report) =
        adp_log::copy_with_decisions(reader, file, decisions, &CopyOptions::default())
            .with_context(|| format!("cannot write {}", output.display()))?;
    pending.commit_with(Some(file))?;
    eprintln!(
        "wrote {}: {} messages copied, {} replayed decisions on {}",
        output.display(),
        report.messages,
        report.decisions,
        CopyOptions::default().decision_topic
    );
    Ok(())
}

/// One file of a multi-file run.
struct Done {
    label: String,
    result: Result<FileReport, String>,
    rendered: Vec<u8>,
    stderr: String,
}

fn many(args: &ReplayArgs, plan: &Plan) -> Result<Outcome> {
    let total: u64 = args
        .files
        .iter()
        .map(|p| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0))
        .sum();
    let bar = progress_bar(total);
    let pool = {
        let mut b = rayon::ThreadPoolBuilder::new();
        if let Some(j) = args.jobs {
            b = b.num_threads(j.max(1));
        }
        b.build().context("cannot start worker threads")?
    };
    let several = Some(());
    let done: Vec<Done> = pool.install(|| {
        args.files
            .par_iter()
            .map(|path| {
                let label = path.display().to_string();
                let file = several.map(|_| label.clone());
                let mut rendered = Vec::new();
                let source = Source::Path(path.clone());
                let result = match plan.format {
                    Format::Table => replay::replay_with_progress(
                        &source,
                        &plan.setup,
                        &mut replay::Ignore,
                        bar.as_ref(),
                    ),
                    Format::Json => {
                        let mut o = JsonLines::new(&mut rendered, file);
                        replay::replay_with_progress(&source, &plan.setup, &mut o, bar.as_ref())
                    }
                    Format::Csv => {
                        let mut o = Csv::new(&mut rendered, file, false);
                        replay::replay_with_progress(&source, &plan.setup, &mut o, bar.as_ref())
                    }
                };
                let stderr = match &result {
                    Ok(r) => {
                        let mut s = diagnostics(&label, r);
                        if plan.format != Format::Table {
                            if let Some(a) = r.audit.as_ref().filter(|a| !a.agrees()) {
                                s.push_str(&format!("{label}:\n{}", summary::audit_text(a)));
                            }
                        }
                        s
                    }
                    Err(_) => String::new(),
                };
                Done {
                    label,
                    result: result.map_err(|e| format!("{e:#}")),
                    rendered,
                    stderr,
                }
            })
            .collect()
    });
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let reports: Vec<Report> = done
        .iter()
        .map(|d| match &d.result {
            Ok(r) => plan.report(&d.label, r),
            Err(e) => Report::failed(&d.label, e),
        })
        .collect();
    if let Some(report_path) = &args.report {
        write_reports(report_path, &reports)?;
    }
    let stdout = std::io::stdout().lock();
    let mut out = BufWriter::new(stdout);
    if plan.format == Format::Csv {
        writeln!(out, "{}", csv::header(true))?;
    }
    let mut outcome_all = Outcome::Success;
    for d in &done {
        eprint!("{}", d.stderr);
        match &d.result {
            Ok(r) => outcome_all = outcome_all.worst(outcome(r)),
            Err(e) => {
                outcome_all = outcome_all.worst(Outcome::Failed);
                if plan.format != Format::Table {
                    eprintln!("error: {}: {e}", d.label);
                }
            }
        }
        out.write_all(&d.rendered)?;
    }
    if plan.format == Format::Table {
        let rows: Vec<FileRow<'_>> = done
            .iter()
            .map(|d| FileRow {
                label: &d.label,
                result: d.result.as_ref().map_err(Clone::clone),
            })
            .collect();
        out.write_all(summary::files_table(&rows, &|g| plan.estimate(g)).as_bytes())?;
        if let Some(e) = plan.estimate(0.0) {
            writeln!(
                out,
                "saved: FLOPs share saved on {} at ρ = {} (k = {} of {}); assumes {}",
                e.model,
                e.ratio,
                e.kept,
                e.vision,
                cost::ASSUMES
            )?;
        }
        let episodes: Vec<_> = reports.into_iter().map(|r| r.episode).collect();
        write!(out, "\n{}", episode::totals_table(&episodes))?;
        for d in &done {
            if let Ok(r) = &d.result {
                if let Some(a) = r.audit.as_ref().filter(|a| !a.agrees()) {
                    write!(out, "\n{}:\n{}", d.label, summary::audit_text(a))?;
                }
            }
        }
    }
    out.flush()?;
    Ok(outcome_all)
}
