//! `adp-cli` against a hostile user: outputs that would destroy an input, unreadable
//! configs and folders given as logs, and generated argument lists and files.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::path::Path;

use common::*;

fn log_file(dir: &TempDir, name: &str) -> std::path::PathBuf {
    let e = episode(12, 10, 8);
    dir.file(name, &json_log(&e, &JsonLog::default()))
}

fn bytes(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap()
}

#[test]
fn plot_onto_the_input_is_refused_and_the_log_survives() {
    let dir = TempDir::new("plot-input");
    let log = log_file(&dir, "in.mcap");
    let before = bytes(&log);
    let r = run([
        "replay",
        log.to_str().unwrap(),
        "--plot",
        log.to_str().unwrap(),
    ]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("same file"), "{}", r.stderr);
    assert_eq!(bytes(&log), before, "the log is untouched");
}

#[test]
fn write_onto_a_hard_link_of_the_input_is_refused() {
    let dir = TempDir::new("write-link");
    let log = log_file(&dir, "in.mcap");
    let before = bytes(&log);
    let link = dir.path("h.mcap");
    std::fs::hard_link(&log, &link).unwrap();
    let r = run([
        "replay",
        log.to_str().unwrap(),
        "--write",
        link.to_str().unwrap(),
    ]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("same file"), "{}", r.stderr);
    assert_eq!(bytes(&log), before, "the shared inode is untouched");
    #[cfg(unix)]
    {
        let sym = dir.path("s.mcap");
        std::os::unix::fs::symlink(&log, &sym).unwrap();
        let r = run([
            "replay",
            log.to_str().unwrap(),
            "--plot",
            sym.to_str().unwrap(),
        ]);
        assert_eq!(r.code, 2, "{}", r.stderr);
        assert_eq!(bytes(&log), before);
    }
}

#[test]
fn the_same_output_twice_is_refused() {
    let dir = TempDir::new("twice");
    let log = log_file(&dir, "in.mcap");
    let out = dir.path("x");
    let r = run([
        "replay",
        log.to_str().unwrap(),
        "--write",
        out.to_str().unwrap(),
        "--plot",
        out.to_str().unwrap(),
    ]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("same file"), "{}", r.stderr);
    assert!(!out.exists(), "nothing was written");
}

#[test]
fn an_output_onto_the_config_is_refused() {
    let dir = TempDir::new("config-out");
    let log = log_file(&dir, "in.mcap");
    let config = dir.file("gate.toml", b"preset = \"official\"\n");
    let r = run([
        "replay",
        log.to_str().unwrap(),
        "--config",
        config.to_str().unwrap(),
        "--plot",
        config.to_str().unwrap(),
    ]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert_eq!(bytes(&config), b"preset = \"official\"\n");
}

#[test]
fn outputs_are_written_whole_through_a_temporary_file() {
    let dir = TempDir::new("outputs");
    let log = log_file(&dir, "in.mcap");
    let svg = dir.path("fig.svg");
    let copy = dir.path("copy.mcap");
    std::fs::write(&svg, b"old figure").unwrap();
    let r = run([
        "replay",
        log.to_str().unwrap(),
        "--plot",
        svg.to_str().unwrap(),
        "--write",
        copy.to_str().unwrap(),
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(bytes(&svg).starts_with(b"<svg"), "replaced whole");
    let again = run(["replay", copy.to_str().unwrap()]);
    assert_eq!(again.code, 0, "{}", again.stderr);
    let names: Vec<String> = std::fs::read_dir(&dir.0)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        names.iter().all(|n| !n.ends_with(".tmp")),
        "no temporary file left: {names:?}"
    );
    // A run that fails (an unreadable log) writes nothing.
    let bad = dir.file("bad.mcap", b"not a log");
    let out = dir.path("never.svg");
    let r = run([
        "replay",
        bad.to_str().unwrap(),
        "--plot",
        out.to_str().unwrap(),
    ]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(!out.exists());
}

#[test]
fn inspect_of_a_folder_is_bad_input() {
    let dir = TempDir::new("inspect-dir");
    let r = run(["inspect", dir.0.to_str().unwrap()]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("directory"), "{}", r.stderr);
    let r = run(["replay", dir.0.to_str().unwrap()]);
    assert_eq!(r.code, 2, "{}", r.stderr);
}

#[test]
fn a_config_from_dev_zero_is_refused() {
    // (How much the cap reads is bounded by adp-core's hostile tests, in bytes.)
    let dir = TempDir::new("dev-zero");
    let log = log_file(&dir, "in.mcap");
    let r = run(["replay", log.to_str().unwrap(), "--config", "/dev/zero"]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("larger than"), "{}", r.stderr);
}

/// Seeded generator of hostile command lines.
struct Gen(Rng);

impl Gen {
    fn pick<'a>(&mut self, items: &[&'a str]) -> &'a str {
        let i = (self.0.unit() * items.len() as f64) as usize;
        items[i.min(items.len() - 1)]
    }
    fn chance(&mut self, p: f64) -> bool {
        self.0.unit() < p
    }
}

/// The property over generated command lines: every run exits 0, 1, 2 or 3 (never a
/// panic or an abort: `run` checks; a hang is left to the harness's timeout), and no
/// input file changes.
#[test]
fn generated_command_lines_exit_with_a_documented_code_and_keep_inputs() {
    let dir = TempDir::new("generated");
    let log = log_file(&dir, "in.mcap");
    let mut damaged = bytes(&log);
    let cut = damaged.len() * 2 / 3;
    damaged.truncate(cut);
    let damaged = dir.file("cut.mcap", &damaged);
    let garbage = dir.file(
        "garbage.mcap",
        &[0x89, b'M', b'C', b'A', b'P', 0x30, 0, 1, 2],
    );
    let config = dir.file("gate.json", br#"{"preset": "paper", "cold_start": 1}"#);
    let dup = dir.file("dup.json", br#"{"cold_start": 1, "cold_start": 2}"#);
    let nan = dir.file("nan.toml", b"min_step = nan\n");
    let inputs = [&log, &damaged, &garbage, &config, &dup, &nan];
    let sums: Vec<Vec<u8>> = inputs.iter().map(|p| bytes(p)).collect();
    let files = [
        log.to_str().unwrap(),
        damaged.to_str().unwrap(),
        garbage.to_str().unwrap(),
        dir.0.to_str().unwrap(),
        "/dev/null",
        "/nonexistent/x.mcap",
    ];
    let configs = [
        config.to_str().unwrap(),
        dup.to_str().unwrap(),
        nan.to_str().unwrap(),
        log.to_str().unwrap(),
        "/dev/zero",
    ];
    let values = [
        "0",
        "-1",
        "nan",
        "inf",
        "1e999",
        "18446744073709551616",
        "",
        "x",
        "0.5",
        "8",
    ];
    let fields = [
        "pose=nope",
        "actions=data",
        "pose=",
        "=x",
        "pose=a[",
        "velocity=x",
    ];
    let fresh = dir.path("out.new");
    let outputs = [
        log.to_str().unwrap(),
        config.to_str().unwrap(),
        dir.0.to_str().unwrap(),
        fresh.to_str().unwrap(),
    ];
    let mut g = Gen(Rng::new(77));
    for case in 0..120 {
        let mut args: Vec<String> = vec![g.pick(&["replay", "replay", "inspect"]).into()];
        args.push(g.pick(&files).into());
        let inspect = args[0] == "inspect";
        if !inspect {
            if g.chance(0.3) {
                args.extend(["--config".into(), g.pick(&configs).into()]);
            } else if g.chance(0.3) {
                args.extend(["--preset".into(), g.pick(&["paper", "nope", ""]).into()]);
            }
            for flag in ["--omega", "--ratio", "--tolerance", "--jobs"] {
                if g.chance(0.2) {
                    args.extend([flag.into(), g.pick(&values).into()]);
                }
            }
            if g.chance(0.3) {
                args.push(g.pick(&["--json", "--csv", "--no-audit"]).into());
            }
            if g.chance(0.3) {
                args.extend([
                    "--mode".into(),
                    g.pick(&["observed", "commanded", "x"]).into(),
                ]);
            }
            if g.chance(0.2) {
                let out = g.pick(&outputs);
                args.extend([g.pick(&["--plot", "--write"]).into(), out.into()]);
            }
        }
        if g.chance(0.3) {
            args.extend(["--field".into(), g.pick(&fields).into()]);
        }
        let r = run(&args);
        assert!(
            [0, 1, 2, 3].contains(&r.code),
            "case {case}: {args:?} exited {}: {}",
            r.code,
            r.stderr
        );
        for (p, before) in inputs.iter().zip(&sums) {
            assert_eq!(
                &bytes(p),
                before,
                "case {case}: {args:?} changed {}",
                p.display()
            );
        }
    }
}

/// Item 7 of the hardening round: a lockstep log (what `EpisodeLogger` writes) whose
/// window n − 1 ends on a NaN pose. At run time the gate carries no start pose into the
/// final window and still closes it after its ω poses; replay must close it too, and
/// the audit agree.
#[test]
fn a_nan_last_pose_before_the_final_window_is_no_false_alarm() {
    let omega = 4;
    let windows = 6;
    let mut gate = adp_core::Gate::preset("official").unwrap();
    let mut w = adp_log::EpisodeWriter::new(std::io::Cursor::new(Vec::new())).unwrap();
    let mut t = 1_000u64;
    let mut x = 0.0;
    w.write_pose(t, [x, 0.0, 0.0], None).unwrap();
    gate.observe([x, 0.0, 0.0], None).unwrap();
    for i in 0..windows {
        t += 10;
        let speed = if i % 2 == 0 { 0.02 } else { 0.005 };
        w.write_chunk(t, &vec![[speed, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]; omega])
            .unwrap();
        for k in 0..omega {
            t += 10;
            x += speed;
            let p = if i == windows - 2 && k == omega - 1 {
                [f64::NAN, 0.0, 0.0]
            } else {
                [x, 0.0, 0.0]
            };
            w.write_pose(t, p, None).unwrap();
            gate.observe(p, None).unwrap();
        }
        let d = gate.close_window();
        t += 1;
        w.write_decision(t, &adp_log::LoggedDecision::from(&d))
            .unwrap();
    }
    let dir = TempDir::new("nan-last-pose");
    let log = dir.file("ep.mcap", &w.finish().unwrap().into_inner());
    let r = run(["replay", log.to_str().unwrap(), "--json"]);
    assert_eq!(r.code, 0, "{}\n{}", r.stdout, r.stderr);
    assert_eq!(json_lines(&r.stdout).len(), windows, "{}", r.stdout);
}

/// `--field pose=nope` names poses that never decode: an error saying so, not a silent
/// switch to commanded mode.
#[test]
fn a_named_pose_field_that_never_decodes_is_an_error() {
    let dir = TempDir::new("field-nope");
    let log = log_file(&dir, "in.mcap");
    let r = run(["replay", log.to_str().unwrap(), "--field", "pose=nope"]);
    assert_eq!(r.code, 2, "{}\n{}", r.stdout, r.stderr);
    assert!(r.stderr.contains("no pose decoded"), "{}", r.stderr);
    // Asking for commanded mode replays the chunks.
    let r = run([
        "replay",
        log.to_str().unwrap(),
        "--field",
        "pose=nope",
        "--mode",
        "commanded",
    ]);
    assert!([0, 1].contains(&r.code), "{}", r.stderr);
}

/// `adp-cli ARGS` under an address-space limit of `kib` KiB (`ulimit -v`): an allocation
/// past it fails, and the process aborts.
#[cfg(unix)]
fn run_limited(kib: u64, args: &[&str]) -> Run {
    let out = std::process::Command::new("sh")
        .arg("-c")
        .arg(format!("ulimit -v {kib} && exec \"$0\" \"$@\""))
        .arg(env!("CARGO_BIN_EXE_adp-cli"))
        .args(args)
        .output()
        .expect("spawn sh");
    Run {
        code: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// A logged decision's window number comes from the file: `2^33` or `2^40` must cost one
/// entry of the audit, not memory of its size (it once took 1 GB, or aborted). Measured
/// in memory: the replay runs under a 256 MiB address-space limit (it needs under 64 MiB;
/// a bitmap up to window 2^33 alone is 1 GiB).
#[cfg(unix)]
#[test]
fn a_huge_logged_window_number_is_audited_in_bounded_memory() {
    for window in [1u64 << 33, 1 << 40, u64::MAX] {
        let mut gate = adp_core::Gate::preset("official").unwrap();
        let mut w = adp_log::EpisodeWriter::new(std::io::Cursor::new(Vec::new())).unwrap();
        let mut t = 1_000u64;
        w.write_pose(t, [0.0, 0.0, 0.0], None).unwrap();
        gate.observe([0.0, 0.0, 0.0], None).unwrap();
        for i in 0..4u32 {
            t += 10;
            w.write_chunk(t, &[[0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]; 2])
                .unwrap();
            for k in 1..=2u32 {
                t += 10;
                let p = [0.01 * f64::from(2 * i + k), 0.0, 0.0];
                w.write_pose(t, p, None).unwrap();
                gate.observe(p, None).unwrap();
            }
            let mut d = adp_log::LoggedDecision::from(&gate.close_window());
            if i == 3 {
                d.window = window;
                d.closed_window = window - 1;
            }
            t += 1;
            w.write_decision(t, &d).unwrap();
        }
        let dir = TempDir::new("huge-window");
        let log = dir.file("ep.mcap", &w.finish().unwrap().into_inner());
        let r = run_limited(256 << 10, &["replay", log.to_str().unwrap(), "--json"]);
        // Window 5 was replayed but logged under another number: a mismatch, reported.
        assert_eq!(r.code, 1, "window {window}: {}\n{}", r.stdout, r.stderr);
        assert!(
            r.stderr.contains(&window.to_string()) || r.stdout.contains(&window.to_string()),
            "window {window} is named: {}\n{}",
            r.stdout,
            r.stderr
        );
    }
}

/// `adp-cli replay … --json | head -1`: the reader goes away after a line while most of
/// the output (a line a window, far more than a pipe holds) is still to be written; that
/// is not an error: exit 0, nothing on stderr. (It was exit 2, "Broken pipe", when the
/// write failed inside serde_json, which keeps the I/O error out of the error chain.)
#[test]
fn a_reader_that_goes_away_is_no_error() {
    use std::io::{BufRead, BufReader, Read};
    use std::process::{Command, Stdio};

    let dir = TempDir::new("closed-pipe");
    let log = dir.file(
        "long.mcap",
        &json_log(&episode(5, 20_000, 2), &JsonLog::default()),
    );
    let mut child = Command::new(env!("CARGO_BIN_EXE_adp-cli"))
        .args(["replay", log.to_str().unwrap(), "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    // The reader is dropped here: the pipe closes.
    let mut stderr = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    let status = child.wait().unwrap();
    assert!(first.starts_with('{'), "{first}");
    assert_eq!((status.code(), stderr.as_str()), (Some(0), ""));
}

#[test]
fn absurd_job_counts_are_refused_and_large_ones_capped() {
    let dir = TempDir::new("jobs");
    let a = log_file(&dir, "a.mcap");
    let b = log_file(&dir, "b.mcap");
    let (a, b) = (a.to_str().unwrap(), b.to_str().unwrap());
    for absurd in ["100000", "18446744073709551615", "0"] {
        let r = run(["replay", a, b, "-j", absurd]);
        assert_eq!(r.code, 2, "-j {absurd}: {}", r.stderr);
        assert!(r.stderr.contains("--jobs"), "{}", r.stderr);
    }
    // The largest accepted: two files take two threads, and the run ends.
    let r = run(["replay", a, b, "-j", "4096", "--json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(json_lines(&r.stdout).len(), 2 * 10);
}

#[test]
fn a_log_over_the_memory_budget_is_refused_naming_the_record() {
    use std::collections::BTreeMap;
    let dir = TempDir::new("budget");
    // 100 channels with 64 KiB topic names: 12.5 MiB held, over a 4 MiB budget.
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .create(std::io::Cursor::new(Vec::new()))
        .unwrap();
    for i in 0..100 {
        let topic = format!("/{i:03}{}", "t".repeat(64 << 10));
        w.add_channel(0, &topic, "json", &BTreeMap::new()).unwrap();
    }
    w.finish().unwrap();
    let f = dir.file("topics.mcap", &w.into_inner().into_inner());
    let f = f.to_str().unwrap();
    for args in [
        &["replay", f, "--max-memory", "4"][..],
        &["inspect", f, "--max-memory", "4"],
    ] {
        let r = run(args);
        assert_eq!(r.code, 2, "{args:?}: {}", r.stderr);
        assert!(r.stderr.contains("channel record id"), "{}", r.stderr);
        assert!(r.stderr.contains("memory budget of 4 MiB"), "{}", r.stderr);
        assert_eq!(r.stderr.lines().count(), 1, "{}", r.stderr);
    }
    // Within a budget that holds it, it is read (and has nothing to replay).
    let r = run(["inspect", f, "--max-memory", "64"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    for absurd in ["0", "99999999999"] {
        assert_eq!(run(["replay", f, "--max-memory", absurd]).code, 2);
    }
}

#[test]
fn a_named_topic_the_log_lacks_is_named_in_the_error() {
    let dir = TempDir::new("hostile-missing-topic");
    let e = episode(4, 6, 8);
    let log = dir.file("e.mcap", &json_log(&e, &JsonLog::default()));
    for mode in ["commanded", "observed"] {
        let r = run([
            "replay",
            log.to_str().unwrap(),
            "--actions-topic",
            "/nope",
            "--mode",
            mode,
        ]);
        assert!(
            r.stderr
                .contains("the actions topic /nope is not in the log"),
            "{mode}: exit {}: {}",
            r.code,
            r.stderr
        );
    }
    let r = run(["replay", log.to_str().unwrap(), "--pose-topic", "/nope"]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("/nope"), "{}", r.stderr);
}

#[test]
fn a_huge_record_length_never_reserves_more_than_the_file_holds() {
    // A record header declaring 400 GiB at the end of a small log: with the record limit
    // raised (--max-memory 2^20 MiB) the reader reserved the declared length up front and
    // aborted; the limit is cut to the file's size, so it is a damaged length.
    let dir = TempDir::new("hostile-record-length");
    let e = episode(8, 6, 8);
    let mut bytes = json_log(&e, &JsonLog::default());
    // Cut at the data section's end (the DataEnd record, opcode 0x0f): the header follows.
    let mut at = 8;
    while bytes[at] != 0x0f {
        at += 9 + u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
    }
    bytes.truncate(at);
    bytes.push(0x04);
    bytes.extend_from_slice(&(400u64 << 30).to_le_bytes());
    bytes.extend_from_slice(&[b'x'; 100]);
    let f = dir.file("long.mcap", &bytes);
    for command in ["replay", "inspect"] {
        let r = run([command, f.to_str().unwrap(), "--max-memory", "1048576"]);
        assert!(
            matches!(r.code, 0 | 3),
            "{command}: exit {}: {}",
            r.code,
            r.stderr
        );
        assert!(
            r.stderr.contains("declares 429496729600 bytes"),
            "{}",
            r.stderr
        );
    }
}
