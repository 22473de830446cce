//! `adp-cli replay FILE...`: the gate over each log, its decisions as a table, JSON Lines
//! or CSV, the audit against run-time decisions, and optionally a figure and an annotated
//! copy of the log.
//!
//! Orchestration only: the replay itself is `adp_replay`'s, the output is
//! [`render`](crate::render)'s, the files are [`output`](crate::output)'s.

use std::cell::Cell;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::sync::Arc;

use adp_replay::{
    Configured, EpisodeReport, FileReport, GateChoice, LogDecisions, LogSource, Outcome,
    ReplayOptions, Tee, replay_with_progress, source,
};
use anyhow::{Context, Result, bail};
use rayon::prelude::*;

use crate::cli::{Format, ReplayArgs};
use crate::output::{self, Named, Pending};
use crate::progress::Bar;
use crate::render::diagnostics::diagnostics;
use crate::render::summary::{self, FileRow};
use crate::render::svg::{self, PlotData};
use crate::render::text::{escape, escape_lines};
use crate::render::{Renderer, csv};

/// The options of a run: the gate (preset or config file, whose notes go to stderr), the
/// source of motion, topics, audit and FLOPs settings, all checked before any file is read.
pub fn options(args: &ReplayArgs) -> Result<ReplayOptions> {
    let choice = match &args.config {
        Some(path) => GateChoice::File(path.clone()),
        None => GateChoice::Preset(args.preset.clone()),
    };
    let Configured { mut options, notes } = ReplayOptions::configure(choice)?;
    for note in &notes {
        diag!("{}", escape_lines(&format!("warning: config: {note}")));
    }
    options.cost.model = args.model.clone();
    if let Some(ratio) = args.ratio {
        options.cost.ratio = ratio;
    }
    options.tolerance.rel = args.tolerance;
    options.check()?;
    options.omega = match args.omega {
        Some(w) => Some(usize::try_from(w).context("--omega is too large")?),
        None => None,
    };
    options.read = args.topics.read_options()?;
    options.mode = args.mode;
    options.audit = !args.no_audit;
    options.strict = args.strict;
    Ok(options)
}

/// Runs the command.
///
/// Whatever stops a run before its `--report` is written (an input that cannot be
/// opened, options refused, a pipe named twice, `--write` of a pipe), each input's row
/// says why, so that an earlier run's report never stays in place as if this one had
/// succeeded; the report is left alone only when it would overwrite an input.
pub fn run(args: &ReplayArgs) -> Result<Outcome> {
    let reported = Cell::new(false);
    let result = replay_files(args, &reported);
    if let (Err(e), Some(report), false) = (&result, &args.report, reported.get()) {
        let safe = output::check(
            &inputs(args),
            &[Named {
                flag: "--report",
                path: report,
            }],
        );
        if safe.is_ok() {
            let why = format!("{e:#}");
            let rows: Vec<EpisodeReport> = args
                .files
                .iter()
                .map(|p| EpisodeReport::of_error(&p.display().to_string(), &why, None))
                .collect();
            // The run's own error is the one said; a report that cannot be written
            // either (a full disk) says nothing more.
            let _ = Pending::create(report).and_then(|p| output::write_reports(p, &rows));
        }
    }
    result
}

/// The inputs named on the command line: the logs and `--config`.
fn inputs(args: &ReplayArgs) -> Vec<Named<'_>> {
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
    inputs
}

/// The run; `reported` is set once `--report` is being written (a failure writing it
/// is the run's error, and the report is not tried again: a pipe whose reader left
/// would be waited on for ever).
fn replay_files(args: &ReplayArgs, reported: &Cell<bool>) -> Result<Outcome> {
    let outputs: Vec<Named<'_>> = [
        ("--write", &args.write),
        ("--plot", &args.plot),
        ("--report", &args.report),
    ]
    .into_iter()
    .filter_map(|(flag, p)| p.as_deref().map(|path| Named { flag, path }))
    .collect();
    output::check(&inputs(args), &outputs)?;
    read_once(&args.files)?;
    let options = options(args)?;
    if args.files.len() > 1 {
        if args.plot.is_some() || args.write.is_some() {
            bail!(
                "--plot and --write take one input file ({} given)",
                args.files.len()
            );
        }
        return many(args, &options, reported);
    }
    one(args, &options, &args.files[0], reported)
}

/// The context of a failure to write stdout (a full disk: `>/dev/full`).
const STDOUT: &str = "cannot write to stdout";

/// Refuses an input that is not a regular file (a pipe, `/dev/stdin`, a device) named
/// more than once: its bytes can be read once, and two readers would split them.
fn read_once(files: &[std::path::PathBuf]) -> Result<()> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        let mut seen: Vec<((u64, u64), &Path)> = Vec::new();
        for path in files {
            let Ok(m) = std::fs::metadata(path) else {
                continue; // the replay says why it cannot be read
            };
            if m.is_file() || m.is_dir() {
                continue;
            }
            let id = (m.dev(), m.ino());
            if let Some((_, first)) = seen.iter().find(|(i, _)| *i == id) {
                bail!(
                    "input {} and input {} are the same pipe or device, which can be read \
                     once; name it once (or save it to a file)",
                    first.display(),
                    path.display()
                );
            }
            seen.push((id, path));
        }
    }
    #[cfg(not(unix))]
    let _ = files;
    Ok(())
}

/// The outputs of a one-file run, opened before the replay: a folder that cannot hold
/// them fails at once, and a temporary file exists only while its output is written.
struct Outputs {
    write: Option<Pending>,
    plot: Option<Pending>,
    report: Option<Pending>,
}

impl Outputs {
    fn open(args: &ReplayArgs) -> Result<Self> {
        let open = |p: &Option<std::path::PathBuf>| p.as_deref().map(Pending::create).transpose();
        // Files first: a pipe's opening waits for its reader.
        let write = open(&args.write)?;
        let report = open(&args.report)?;
        let plot = open(&args.plot)?;
        Ok(Outputs {
            write,
            plot,
            report,
        })
    }
}

fn one(
    args: &ReplayArgs,
    options: &ReplayOptions,
    path: &Path,
    reported: &Cell<bool>,
) -> Result<Outcome> {
    let label = path.display().to_string();
    let format = args.output_format();
    // Opened once: the replay, a second pass and the copy read this one handle.
    let input = Arc::new(source::open_file(path).with_context(|| label.clone())?);
    if args.write.is_some() && !source::rewindable(&input) {
        bail!(
            "--write copies the input after replaying it, so it needs a regular file: {label} \
             is a pipe, a terminal or a device, which can be read once; save it to a file first"
        );
    }
    if let Some(w) = args
        .write
        .as_deref()
        .filter(|w| output::is_standard_stream(w))
    {
        bail!(
            "--write {}: this is where adp-cli's stdout or stderr goes, which carry the \
             decisions and the diagnostics too, and a log copy mixed with them is no MCAP \
             file; write the copy to a file or a named pipe",
            w.display()
        );
    }
    let mut outputs = Outputs::open(args)?;
    let files = outputs.write.is_some() || outputs.report.is_some() || outputs.plot.is_some();
    let stdout = output::Stdout::new(std::io::stdout().lock(), files);
    let mut out = BufWriter::with_capacity(1 << 16, stdout);
    let mut plot = outputs.plot.as_ref().map(|_| PlotData::new());
    let mut copy = outputs.write.as_ref().map(|_| LogDecisions::default());
    let bar = Bar::over_file(path);
    let replayed = {
        let mut renderer = Renderer::new(format, &mut out, None);
        let mut tee = Tee::new()
            .with(&mut renderer)
            .with_some(plot.as_mut())
            .with_some(copy.as_mut());
        let source = LogSource::File {
            label: label.clone(),
            file: Arc::clone(&input),
        };
        replay_with_progress(&source, options, &mut tee, bar.progress().as_deref())
    };
    bar.finish();
    let report = match replayed {
        Ok(r) => r,
        Err(e) => {
            let damage = e.damage().map(str::to_string);
            let e = anyhow::Error::from(e);
            // The row of a file that could not be replayed, as with several inputs.
            if let Some(pending) = outputs.report.take() {
                let row = EpisodeReport::of_error(&label, &format!("{e:#}"), damage.as_deref());
                reported.set(true); // written, or its own failure said: never retried
                output::write_reports(pending, &[row])?;
            }
            if damage.is_some() {
                // Damaged, not bad input: exit 3, as for a log whose intact part replayed.
                diag!("{}", escape_lines(&format!("error: {label}: {e:#}")));
                return Ok(Outcome::Damaged);
            }
            return Err(e.context(label));
        }
    };
    match format {
        Format::Table => {
            let estimate = report
                .tally
                .pruned_share()
                .and_then(|g| options.estimate(g));
            let text = summary::file_summary(&report, estimate.as_ref());
            out.write_all(escape_lines(&text).as_bytes())?;
        }
        Format::Json | Format::Csv => diag_text!("{}", escape_lines(&summary::audit(&report))),
    }
    out.flush()?;
    let stdout_failure = out
        .into_inner()
        .map_err(|e| e.into_error())
        .map(|mut stdout| stdout.failure())?;
    diag_text!("{}", escape_lines(&diagnostics(&label, &report)));
    if let (Some(pending), Some(p)) = (outputs.plot.take(), &plot) {
        let shown = pending.path().display().to_string();
        output::write(pending, svg::render(p).as_bytes())?;
        diag!("wrote {}", escape(&shown));
    }
    if let (Some(pending), Some(c)) = (outputs.write.take(), copy) {
        output::write_copy(&input, pending, c.0, options.read.max_memory)?;
    }
    if let Some(pending) = outputs.report.take() {
        reported.set(true);
        output::write_reports(pending, &[options.report(&label, &report)])?;
    }
    if let Some(e) = stdout_failure {
        return Err(anyhow::Error::from(e).context(STDOUT));
    }
    Ok(report.outcome())
}

/// One file of a multi-file run.
struct Done {
    label: String,
    result: Result<FileReport, String>,
    /// Where the data ended, when damage left nothing to replay.
    damage: Option<String>,
    rendered: Vec<u8>,
    stderr: String,
}

/// One file's audit when it disagrees, under the file's name.
fn disagreement(label: &str, report: &FileReport) -> Option<String> {
    let a = report.audit.as_ref()?;
    (!a.agrees()).then(|| format!("{label}:\n{}", summary::audit(report)))
}

fn many(args: &ReplayArgs, options: &ReplayOptions, reported: &Cell<bool>) -> Result<Outcome> {
    let format = args.output_format();
    let report_out = args.report.as_deref().map(Pending::create).transpose()?;
    let total: u64 = args
        .files
        .iter()
        .map(|p| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0))
        .sum();
    let bar = Bar::over(total);
    let progress = bar.progress();
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get);
    let (threads, note) = args.threads(cores);
    if let Some(note) = note {
        diag!("{note}");
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("cannot start worker threads")?;
    let done: Vec<Done> = pool.install(|| {
        args.files
            .par_iter()
            .map(|path| {
                let label = path.display().to_string();
                let mut rendered = Vec::new();
                let mut renderer = Renderer::new(format, &mut rendered, Some(label.clone()));
                let source = LogSource::Path(path.clone());
                let result =
                    replay_with_progress(&source, options, &mut renderer, progress.as_deref());
                drop(renderer);
                let stderr = match &result {
                    Ok(r) => {
                        let mut s = diagnostics(&label, r);
                        if format != Format::Table {
                            s.push_str(&disagreement(&label, r).unwrap_or_default());
                        }
                        s
                    }
                    Err(_) => String::new(),
                };
                let damage = result
                    .as_ref()
                    .err()
                    .and_then(|e| e.damage().map(str::to_string));
                Done {
                    label,
                    damage,
                    result: result.map_err(|e| format!("{:#}", anyhow::Error::from(e))),
                    rendered,
                    stderr,
                }
            })
            .collect()
    });
    bar.finish();
    let reports: Vec<EpisodeReport> = done
        .iter()
        .map(|d| match &d.result {
            Ok(r) => options.report(&d.label, r),
            Err(e) => EpisodeReport::of_error(&d.label, e, d.damage.as_deref()),
        })
        .collect();
    if let Some(pending) = report_out {
        reported.set(true);
        output::write_reports(pending, &reports)?;
    }
    let mut out = BufWriter::new(std::io::stdout().lock());
    if format == Format::Csv {
        writeln!(out, "{}", csv::header(true)).context(STDOUT)?;
    }
    let mut outcome = Outcome::Success;
    for d in &done {
        diag_text!("{}", escape_lines(&d.stderr));
        match &d.result {
            Ok(r) => outcome = outcome.worst(r.outcome()),
            Err(e) => {
                outcome = outcome.worst(match d.damage {
                    Some(_) => Outcome::Damaged,
                    None => Outcome::Failed,
                });
                if format != Format::Table {
                    diag!("{}", escape_lines(&format!("error: {}: {e}", d.label)));
                }
            }
        }
        out.write_all(&d.rendered).context(STDOUT)?;
    }
    if format == Format::Table {
        let rows: Vec<FileRow<'_>> = done
            .iter()
            .map(|d| FileRow {
                label: &d.label,
                result: d.result.as_ref().map_err(Clone::clone),
                damaged: d.damage.is_some(),
            })
            .collect();
        let episodes: Vec<_> = reports.into_iter().map(|r| r.episode).collect();
        let text = summary::files_summary(&rows, &episodes, options);
        out.write_all(escape_lines(&text).as_bytes())
            .context(STDOUT)?;
        for d in &done {
            if let Some(text) = d
                .result
                .as_ref()
                .ok()
                .and_then(|r| disagreement(&d.label, r))
            {
                write!(out, "\n{text}").context(STDOUT)?;
            }
        }
    }
    out.flush().context(STDOUT)?;
    Ok(outcome)
}
