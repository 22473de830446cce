//! `adp-cli inspect FILE`: the log's channels and schemas, and for each whether `replay`
//! can use it, and if not, why (from the reader's report).

use std::fmt::Write as _;
use std::io::Write;

use adp_log::{ChannelUse, EndReason, Ending, ReadReport};
use anyhow::{Context, Result, bail};

use adp_replay::source::{open_file, regular_len};
use adp_replay::{Integrity, Outcome};

use crate::cli::InspectArgs;
use crate::render::text::{escape, escape_lines};

/// Runs the command.
pub fn run(args: &InspectArgs) -> Result<Outcome> {
    let options = args.topics.read_options()?;
    // Opened once (a named pipe cannot be opened twice).
    let file = open_file(&args.file)?;
    let size = regular_len(file.metadata());
    let report = adp_log::inspect_reader(file, &options.for_input(size))
        .with_context(|| format!("cannot inspect {}", args.file.display()))?;
    if let Some(Ending::EndedEarly(e)) = &report.ending {
        if matches!(e.reason, EndReason::Empty | EndReason::NotMcap { .. }) {
            bail!("{}: {}", args.file.display(), e.reason);
        }
    }
    let mut out = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer_pretty(&mut out, &report)?;
        writeln!(out)?;
    } else {
        let text = render(&args.file.display().to_string(), &report);
        out.write_all(escape_lines(&text).as_bytes())?;
    }
    out.flush()?;
    Ok(match Integrity::of_report(&report) {
        Integrity::Damaged(why) => {
            let line = format!("warning: {}: {why}", args.file.display());
            diag!("{}", escape_lines(&line));
            Outcome::Damaged
        }
        _ => Outcome::Success,
    })
}

/// The report as text, every name and value from the log escaped
/// ([`escape`]: control characters, newlines included, never reach the terminal).
pub fn render(label: &str, r: &ReadReport) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "file      {}", escape(label));
    let profile = if r.profile.is_empty() {
        "(none)"
    } else {
        &r.profile
    };
    let library = if r.library.is_empty() {
        "(none)"
    } else {
        &r.library
    };
    let _ = writeln!(
        s,
        "mcap      profile {}, library {}",
        escape(profile),
        escape(library)
    );
    let _ = writeln!(
        s,
        "read      {} bytes, {}",
        r.bytes_read,
        r.ending
            .as_ref()
            .map(|e| e.to_string())
            .unwrap_or_else(|| "not finished".into())
    );
    if let Some((a, b)) = r.time_range {
        let _ = writeln!(
            s,
            "time      {a} .. {b} ns ({:.3} s)",
            b.saturating_sub(a) as f64 * 1e-9
        );
    }
    let _ = writeln!(
        s,
        "events    {} chunks, {} poses, {} decisions",
        r.events.chunks, r.events.poses, r.events.decisions
    );
    if let Some(m) = &r.metadata {
        let version = m
            .format_version
            .map(|v| v.to_string())
            .unwrap_or_else(|| "none".into());
        let entries: Vec<String> = m
            .entries
            .iter()
            .map(|(k, v)| {
                let v = if v.chars().count() > 64 {
                    format!("{}…", v.chars().take(64).collect::<String>())
                } else {
                    v.clone()
                };
                format!("{}={}", escape(k), escape(&v))
            })
            .collect();
        let _ = writeln!(
            s,
            "metadata  adp format {version}{}{}",
            if entries.is_empty() { "" } else { ": " },
            entries.join(", ")
        );
    }
    if !r.other_metadata.is_empty() {
        let _ = writeln!(
            s,
            "other     metadata {}",
            escape(&r.other_metadata.join(", "))
        );
    }
    if r.conventions.frame.is_some() || r.conventions.rotation.is_some() {
        let _ = writeln!(
            s,
            "chunks    frame {}, rotation {}",
            escape(r.conventions.frame.as_deref().unwrap_or("?")),
            escape(r.conventions.rotation.as_deref().unwrap_or("?"))
        );
    }
    let _ = writeln!(s, "\nchannels  {}", r.channels.len());
    let topic_w = r
        .channels
        .iter()
        .map(|c| escape(&c.topic).chars().count())
        .max()
        .unwrap_or(5)
        .clamp(5, 40);
    let schema_w = r
        .channels
        .iter()
        .map(|c| schema(c).chars().count())
        .max()
        .unwrap_or(6)
        .clamp(6, 48);
    let _ = writeln!(
        s,
        "{:>4}  {:<topic_w$}  {:<schema_w$}  {:>8}  replay",
        "id", "topic", "schema", "messages"
    );
    for c in &r.channels {
        let usage = match &c.usage {
            ChannelUse::Used(role) => {
                let mut u = format!("used: {role}");
                if c.errors > 0 {
                    let _ = write!(
                        u,
                        " ({} of {} could not be decoded: {})",
                        c.errors,
                        c.messages,
                        escape(c.first_error.as_deref().unwrap_or("?"))
                    );
                }
                u
            }
            ChannelUse::NotUsed(why) => format!("not used: {}", escape(why)),
        };
        let count = match c.declared_messages {
            Some(d) if d != c.messages => format!("{} of {d}", c.messages),
            _ => c.messages.to_string(),
        };
        let _ = writeln!(
            s,
            "{:>4}  {:<topic_w$}  {:<schema_w$}  {:>8}  {usage}",
            c.id,
            escape(&c.topic),
            schema(c),
            count
        );
    }
    if !r.damaged.is_empty() {
        let _ = writeln!(s, "\ndamaged   {} part(s) skipped", r.damaged.len());
        for d in r.damaged.iter().take(20) {
            let _ = writeln!(s, "  {}", escape(&d.to_string()));
        }
    }
    if r.out_of_order > 0 {
        let _ = writeln!(
            s,
            "\nnote      {} events came out of log-time order",
            r.out_of_order
        );
    }
    for n in &r.notes {
        let _ = writeln!(s, "note      {}", escape(n));
    }
    let _ = writeln!(
        s,
        "\nreplay    {}",
        match r.no_events_reason() {
            Some(why) => format!("nothing to replay: {}", escape(&why)),
            None if r.events.chunks + r.events.poses == 0 =>
                "nothing to replay: the log holds decisions but no chunks or poses".into(),
            None => {
                let mut modes = Vec::new();
                if r.events.poses > 0 {
                    modes.push("observed");
                }
                if r.events.chunks > 0 {
                    modes.push("commanded");
                }
                format!("can replay in {} mode", modes.join(" or "))
            }
        }
    );
    s
}

fn schema(c: &adp_log::ChannelReport) -> String {
    let text = match (&c.schema_name, &c.schema_encoding) {
        (Some(n), Some(e)) if !e.is_empty() => format!("{n} ({e}, {})", c.message_encoding),
        (Some(n), _) => format!("{n} ({})", c.message_encoding),
        (None, _) => format!("(none) ({})", c.message_encoding),
    };
    escape(&text).into_owned()
}
