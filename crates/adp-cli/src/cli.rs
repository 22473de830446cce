//! The command line, as clap definitions.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use adp_core::config::Source;
use adp_log::ReadOptions;
use adp_replay::ReplayError;
use clap::builder::{PossibleValuesParser, TypedValueParser};
use strum::VariantArray;

/// The largest `--jobs` accepted; the threads started are capped lower still
/// ([`ReplayArgs::threads`]).
pub const MAX_JOBS: u64 = 4096;

/// Worker threads per core at most.
pub const JOBS_PER_CORE: usize = 4;

/// The exit codes, shown in `--help` and in the project's CLI docs.
pub const EXIT_CODES: &str = "\
Exit codes:
  0  replayed; the audit (when the log holds run-time decisions) agrees
  1  the audit found a mismatch between logged and replayed decisions
  2  bad usage or bad input: unreadable file, not an MCAP log, nothing replayable
     (no action chunks or poses, or no window closed), bad config
  3  the file is damaged (cut, unfinished, or with damaged chunks), or messages the
     windows depend on could not be decoded (an action chunk, replayed as an
     invalid_input window; a pose in observed mode): what was intact was replayed and
     printed (if anything was), and stderr says where the data ended and what was
     skipped, by cause
     (with --strict, the first undecodable message stops the replay: exit 2)
With several files the most serious outcome wins: 2, then 1, then 3, then 0.";

/// Replay and audit ADP gate decisions from MCAP robot logs.
#[derive(Debug, Parser)]
#[command(name = "adp-cli", version, about, after_help = EXIT_CODES)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Replay a log's chunks or poses through a gate, print its decisions, and audit them
    /// against the decisions logged at run time.
    #[command(after_help = EXIT_CODES)]
    Replay(ReplayArgs),
    /// List a log's channels and schemas, and whether replay can use each.
    #[command(after_help = "Exit codes: 0 read to its end, 2 bad input, 3 damaged file.")]
    Inspect(InspectArgs),
}

/// Where the log's data is: topics and field paths (defaults: discovered by schema).
#[derive(Debug, Clone, Default, Args)]
pub struct TopicArgs {
    /// Read action chunks from this topic (default: the channel whose schema is an
    /// action chunk).
    #[arg(long, value_name = "TOPIC")]
    pub actions_topic: Option<String>,
    /// Read end-effector poses from this topic (default: the channel whose schema is a
    /// pose).
    #[arg(long, value_name = "TOPIC")]
    pub pose_topic: Option<String>,
    /// Read run-time decisions from this topic (default: the adp.GateDecision channel).
    #[arg(long, value_name = "TOPIC")]
    pub decision_topic: Option<String>,
    /// Where the data is inside each message, as ROLE=PATH with ROLE `actions` or `pose`
    /// (e.g. `actions=data`, `pose=pose.position`); may be repeated.
    #[arg(long, value_name = "ROLE=PATH")]
    pub field: Vec<String>,
    /// The most memory, in MiB, the reader holds besides the record it reads: events
    /// waiting to be put in log-time order, schemas, channels, metadata (default 256); a log
    /// that needs more is refused, naming the record that went over. Above 256 it also
    /// raises the largest record read (a chunk, an attachment; 256 MiB by default): a
    /// longer one is taken for a damaged length.
    #[arg(long, value_name = "MIB", default_value_t = (adp_log::DEFAULT_MAX_MEMORY >> 20) as u64,
          value_parser = clap::value_parser!(u64).range(1..=1 << 20))]
    pub max_memory: u64,
}

impl TopicArgs {
    /// The reader's options from the topic flags.
    ///
    /// # Errors
    /// A `--field` that is not `ROLE=PATH` with a known role and a valid path.
    pub fn read_options(&self) -> Result<ReadOptions, ReplayError> {
        let mut options = ReadOptions {
            actions_topic: self.actions_topic.clone(),
            pose_topic: self.pose_topic.clone(),
            decision_topic: self.decision_topic.clone(),
            max_memory: usize::try_from(self.max_memory << 20).unwrap_or(usize::MAX),
            max_record_bytes: usize::try_from(self.max_memory << 20)
                .unwrap_or(usize::MAX)
                .max(ReadOptions::default().max_record_bytes),
            ..ReadOptions::default()
        };
        for f in &self.field {
            adp_replay::options::add_field(&mut options, f)?;
        }
        Ok(options)
    }
}

/// `adp-cli replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// MCAP log files.
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,
    /// Gate preset: official, official-avg or paper.
    #[arg(long, default_value = "official", conflicts_with = "config")]
    pub preset: String,
    /// Gate config file: the project's TOML or JSON, or the reference implementation's
    /// JSON as it is.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Source of motion (default: the preset's own when the log has it, else the other).
    #[arg(long, value_parser = source_parser())]
    pub mode: Option<Source>,
    /// Actions per window (ω) for logs with poses but no action chunks (default: the
    /// log's `omega` metadata).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub omega: Option<u64>,
    /// Topics and fields.
    #[command(flatten)]
    pub topics: TopicArgs,
    /// How to print the decisions.
    #[arg(long, value_enum, default_value_t = Format::Table)]
    pub format: Format,
    /// The same as `--format json`.
    #[arg(long, conflicts_with_all = ["csv", "format"])]
    pub json: bool,
    /// The same as `--format csv`.
    #[arg(long, conflicts_with = "format")]
    pub csv: bool,
    /// Draw the episode's timeline as an SVG figure (one input file only).
    #[arg(long, value_name = "FILE.svg")]
    pub plot: Option<PathBuf>,
    /// Write the input plus the replayed decisions (topic /adp/replay/decision) as a new
    /// MCAP file, for Foxglove (one input file only).
    #[arg(long, value_name = "OUT.mcap")]
    pub write: Option<PathBuf>,
    /// Model of the FLOPs estimate (openvla-oft-7b).
    #[arg(long, default_value = "openvla-oft-7b")]
    pub model: String,
    /// Keep ratio ρ of pruned windows for the FLOPs estimate (default: the config's
    /// selector ratio, 0.75 for the presets).
    #[arg(long, value_name = "RHO")]
    pub ratio: Option<f64>,
    /// Relative tolerance when the audit compares δ (plus 1e-12 m absolute).
    #[arg(long, default_value_t = 1e-9, value_name = "REL")]
    pub tolerance: f64,
    /// Do not audit the decisions the log holds.
    #[arg(long)]
    pub no_audit: bool,
    /// Stop at the first message of a used channel that cannot be decoded (exit 2),
    /// instead of replaying it as an invalid window (a chunk) or skipping it (a pose or a
    /// decision) and exiting 3.
    #[arg(long)]
    pub strict: bool,
    /// Write one JSON object per input file to FILE (JSON Lines): windows, γ, the FLOPs
    /// estimate, the audit's verdict and first divergence, how the file ended and what was
    /// skipped; a file that could not be replayed gets a row with its error.
    #[arg(long, value_name = "FILE")]
    pub report: Option<PathBuf>,
    /// Files replayed at once (default: one per core; at most the number of files, and
    /// at most 4 per core: more is capped, with a note).
    #[arg(long, short = 'j', value_name = "N",
          value_parser = clap::value_parser!(u64).range(1..=MAX_JOBS))]
    pub jobs: Option<u64>,
}

impl ReplayArgs {
    /// The worker threads of a several-file run, and a note when `--jobs` was capped:
    /// `--jobs` (default one per core), at most one per file and [`JOBS_PER_CORE`] per
    /// core.
    pub fn threads(&self, cores: usize) -> (usize, Option<String>) {
        let cores = cores.max(1);
        let files = self.files.len().max(1);
        let limit = cores.saturating_mul(JOBS_PER_CORE);
        let asked = self
            .jobs
            .map_or(cores, |j| usize::try_from(j).unwrap_or(usize::MAX));
        let note = (asked > limit).then(|| {
            format!(
                "note: --jobs {asked} capped at {limit} ({JOBS_PER_CORE} per core, {cores} cores)"
            )
        });
        (asked.min(limit).min(files).max(1), note)
    }

    /// The output format, with `--json` and `--csv` read as `--format json` and
    /// `--format csv`.
    pub fn output_format(&self) -> Format {
        match (self.json, self.csv) {
            (true, _) => Format::Json,
            (_, true) => Format::Csv,
            _ => self.format,
        }
    }
}

/// `--mode`: the config's [`Source`] by its name (`Source`'s own `FromStr`), the names
/// listed in `--help` in alphabetical order.
fn source_parser() -> impl TypedValueParser<Value = Source> {
    let mut names: Vec<&'static str> = Source::VARIANTS.iter().map(|&s| s.into()).collect();
    names.sort_unstable();
    PossibleValuesParser::new(names).try_map(|name| name.parse::<Source>())
}

/// How `replay` prints its decisions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Format {
    /// A table for people, then a summary.
    #[default]
    Table,
    /// One JSON object per decision (JSON Lines); the audit goes to stderr.
    Json,
    /// A header, then one CSV row per decision; the audit goes to stderr.
    Csv,
}

/// `adp-cli inspect`.
#[derive(Debug, Args)]
pub struct InspectArgs {
    /// An MCAP log file.
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
    /// Topics and fields, as for replay.
    #[command(flatten)]
    pub topics: TopicArgs,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn definitions_are_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn json_and_csv_are_aliases_of_format() {
        let format = |args: &[&str]| {
            let cli = Cli::try_parse_from(["adp-cli", "replay", "a.mcap"].iter().chain(args));
            cli.map(|c| match c.command {
                Command::Replay(r) => r.output_format(),
                Command::Inspect(_) => unreachable!(),
            })
        };
        assert_eq!(format(&[]).unwrap(), Format::Table);
        assert_eq!(format(&["--format", "table"]).unwrap(), Format::Table);
        assert_eq!(format(&["--format", "json"]).unwrap(), Format::Json);
        assert_eq!(format(&["--json"]).unwrap(), Format::Json);
        assert_eq!(format(&["--format", "csv"]).unwrap(), Format::Csv);
        assert_eq!(format(&["--csv"]).unwrap(), Format::Csv);
        for bad in [
            &["--json", "--csv"][..],
            &["--json", "--format", "csv"],
            &["--csv", "--format", "table"],
            &["--format", "yaml"],
        ] {
            assert!(format(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn topics_and_fields() {
        let topics = TopicArgs {
            pose_topic: Some("/tcp".into()),
            field: vec!["actions=data".into(), "pose=pose.position".into()],
            ..TopicArgs::default()
        };
        let o = topics.read_options().unwrap();
        assert_eq!(o.pose_topic.as_deref(), Some("/tcp"));
        assert_eq!(o.actions_field.as_deref(), Some("data"));
        assert_eq!(o.pose_field.as_deref(), Some("pose.position"));
        for bad in ["data", "velocity=x", "pose=a[b"] {
            let topics = TopicArgs {
                field: vec![bad.into()],
                ..TopicArgs::default()
            };
            assert!(topics.read_options().is_err(), "{bad}");
        }
    }

    #[test]
    fn max_memory_is_the_budget_and_raises_the_record_limit_above_256_mib() {
        let read = |mib: &str| {
            let argv = ["adp-cli", "replay", "x.mcap", "--max-memory", mib];
            match Cli::try_parse_from(argv).unwrap().command {
                Command::Replay(r) => r.topics.read_options().unwrap(),
                Command::Inspect(_) => unreachable!(),
            }
        };
        for (mib, budget, record) in [
            (1, 1, 256),
            (256, 256, 256),
            (300, 300, 300),
            (4096, 4096, 4096),
        ] {
            let o = read(&mib.to_string());
            assert_eq!(
                (o.max_memory >> 20, o.max_record_bytes >> 20),
                (budget, record),
                "{mib}"
            );
        }
    }

    #[test]
    fn jobs_are_capped_by_files_and_cores_and_absurd_values_refused() {
        let parse = |files: usize, jobs: &str| {
            let names: Vec<String> = (0..files).map(|i| format!("f{i}.mcap")).collect();
            let mut argv = vec!["adp-cli".to_string(), "replay".into()];
            argv.extend(names);
            if !jobs.is_empty() {
                argv.extend(["-j".into(), jobs.into()]);
            }
            Cli::try_parse_from(argv).map(|c| match c.command {
                Command::Replay(r) => r,
                Command::Inspect(_) => unreachable!(),
            })
        };
        for absurd in ["0", "100000", "18446744073709551615", "-1"] {
            assert!(parse(2, absurd).is_err(), "-j {absurd}");
        }
        // (files, -j, cores) -> threads, capped with a note
        for (files, jobs, cores, threads, noted) in [
            (2, "", 8, 2, false),
            (20, "", 8, 8, false),
            (20, "4096", 2, 8, true),
            (2, "4096", 2, 2, true),
            (20, "3", 2, 3, false),
            (1, "1", 0, 1, false),
        ] {
            let (t, note) = parse(files, jobs).unwrap().threads(cores);
            assert_eq!(
                (t, note.is_some()),
                (threads, noted),
                "{files} {jobs} {cores}"
            );
        }
    }

    #[test]
    fn help_lists_exit_codes() {
        let help = Cli::command().render_long_help().to_string();
        assert!(help.contains("Exit codes"), "{help}");
    }
}
