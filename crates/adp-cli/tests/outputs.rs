//! Outputs (`--write`, `--plot`, `--report`) respect what they replace: devices and named
//! pipes are written in place, links are followed, a replaced file keeps its mode and
//! owner, a signal leaves no temporary file, and a file that cannot be replayed still
//! gets its report row.
#![cfg(unix)]
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::io::Read;
use std::os::unix::fs::{FileTypeExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use common::*;

fn log_file(dir: &TempDir) -> PathBuf {
    let e = episode(21, 12, 8);
    dir.file("in.mcap", &json_log(&e, &JsonLog::default()))
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The hidden temporary files left in `dir`.
fn temporaries(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect()
}

/// A character device of our own in `dir` (the machine's /dev/null, elsewhere), where
/// `mknod` is permitted.
fn own_null(dir: &TempDir) -> Option<PathBuf> {
    let null = dir.path("null");
    let made = Command::new("mknod")
        .args([s(&null), "c", "1", "3"])
        .status()
        .is_ok_and(|s| s.success());
    made.then_some(null)
}

fn mkfifo(path: &Path) {
    let ok = Command::new("mkfifo").arg(path).status().unwrap().success();
    assert!(ok, "mkfifo {}", path.display());
}

/// Reads a named pipe to its end in a thread (opening it blocks until a writer comes).
fn drain(path: &Path) -> std::thread::JoinHandle<Vec<u8>> {
    let path = path.to_path_buf();
    std::thread::spawn(move || {
        let mut bytes = Vec::new();
        std::fs::File::open(path)
            .unwrap()
            .read_to_end(&mut bytes)
            .unwrap();
        bytes
    })
}

#[test]
fn devices_and_named_pipes_are_written_in_place() {
    let dir = TempDir::new("out-devices");
    let log = log_file(&dir);
    if let Some(null) = own_null(&dir) {
        let r = run(["replay", s(&log), "--report", s(&null), "--plot", s(&null)]);
        assert_eq!(r.code, 0, "{}", r.stderr);
        let m = std::fs::metadata(&null).unwrap();
        assert!(m.file_type().is_char_device(), "still the device");
        assert_eq!((m.rdev() >> 8, m.rdev() & 0xff), (1, 3));
    } else {
        eprintln!("skipped: mknod is not permitted here");
    }
    // A named pipe: the figure comes through it, the pipe stays.
    let fifo = dir.path("plot.svg");
    mkfifo(&fifo);
    let reader = drain(&fifo);
    let r = run(["replay", s(&log), "--plot", s(&fifo)]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let svg = reader.join().unwrap();
    assert!(
        svg.starts_with(b"<svg") || svg.starts_with(b"<?xml"),
        "the figure"
    );
    assert!(std::fs::metadata(&fifo).unwrap().file_type().is_fifo());
    assert!(temporaries(dir.0.as_path()).is_empty());
}

#[test]
fn the_annotated_copy_goes_through_pipes_and_devices() {
    // The MCAP writer seeks back to finish each chunk: a pipe refuses that ("Illegal
    // seek" after 34 bytes) and /dev/null answers position 0 (a length that underflowed).
    // The copy is written to a temporary file first and streamed into them in order.
    let dir = TempDir::new("out-copy-pipes");
    let log = log_file(&dir);
    let expected = run(["replay", s(&log), "--json"]).stdout;
    let fifo = dir.path("copy.mcap");
    mkfifo(&fifo);
    let reader = drain(&fifo);
    let r = run(["replay", s(&log), "--write", s(&fifo)]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let copied = dir.file("copied.mcap", &reader.join().unwrap());
    let again = run(["replay", s(&copied), "--json"]);
    assert_eq!(again.code, 0, "{}", again.stderr);
    assert_eq!(
        again.stdout, expected,
        "the copy through the pipe replays the same"
    );
    assert!(std::fs::metadata(&fifo).unwrap().file_type().is_fifo());
    let r = run(["replay", s(&log), "--write", "/dev/null"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    if let Some(null) = own_null(&dir) {
        let r = run(["replay", s(&log), "--write", s(&null)]);
        assert_eq!(r.code, 0, "{}", r.stderr);
        assert!(
            std::fs::metadata(&null)
                .unwrap()
                .file_type()
                .is_char_device()
        );
    }
    // Onto stdout or stderr, which carry the decisions and diagnostics too, the copy
    // would be no MCAP file; /dev/null, where both may go, keeps nothing to mix with.
    let file = |name: &str| Stdio::from(std::fs::File::create(dir.path(name)).unwrap());
    let null = || Stdio::from(std::fs::File::create("/dev/null").unwrap());
    let stderr_file = dir.path("stderr.mcap");
    for (target, stdout, stderr, code) in [
        ("/dev/stdout", file("stdout.txt"), Stdio::null(), 2),
        ("/dev/stderr", Stdio::null(), file("stderr.txt"), 2),
        (s(&stderr_file), Stdio::null(), file("stderr.mcap"), 2),
        ("/dev/null", null(), null(), 0),
    ] {
        let status = Command::new(env!("CARGO_BIN_EXE_adp-cli"))
            .args(["replay", s(&log), "--write", target])
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(stderr)
            .status()
            .unwrap();
        assert_eq!(status.code(), Some(code), "--write {target}");
    }
    assert!(temporaries(dir.0.as_path()).is_empty());
    // The spooled copy (in the system's temporary folder) is gone too.
    let spooled = temporaries(&std::env::temp_dir());
    assert!(
        !spooled.iter().any(|t| t.starts_with(".copy.mcap.")),
        "{spooled:?}"
    );
}

#[test]
fn links_are_followed_and_stdout_is_written_in_place() {
    let dir = TempDir::new("out-links");
    let log = log_file(&dir);
    std::fs::create_dir(dir.path("real")).unwrap();
    // A link to an existing file: the file is replaced, the link stays a link.
    let real = dir.path("real/report.jsonl");
    std::fs::write(&real, b"old\n").unwrap();
    let link = dir.path("report.jsonl");
    std::os::unix::fs::symlink("real/report.jsonl", &link).unwrap();
    // A dangling link: written through, as a shell's `>` would.
    let dangling = dir.path("plot.svg");
    std::os::unix::fs::symlink("real/plot.svg", &dangling).unwrap();
    let r = run([
        "replay",
        s(&log),
        "--report",
        s(&link),
        "--plot",
        s(&dangling),
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(std::fs::symlink_metadata(&link).unwrap().is_symlink());
    assert!(std::fs::symlink_metadata(&dangling).unwrap().is_symlink());
    let rows = json_lines(&std::fs::read_to_string(&real).unwrap());
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0]["outcome"], "success");
    assert!(std::fs::metadata(dir.path("real/plot.svg")).unwrap().len() > 0);
    assert!(temporaries(&dir.path("real")).is_empty());

    // The process's stdout by its /proc name (a pipe here): the row comes out on it.
    let r = run(["replay", s(&log), "--json", "--report", "/proc/self/fd/1"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let lines = json_lines(&r.stdout);
    assert_eq!(lines.last().unwrap()["outcome"], "success", "{}", r.stdout);
    assert_eq!(lines.len(), 13, "12 decisions, then the row");

    // Stdout redirected to a file, and that file named as the report: the table and
    // the row share it, nothing is renamed over the file the shell opened.
    let out = dir.path("stdout.txt");
    let mut child = Command::new(env!("CARGO_BIN_EXE_adp-cli"))
        .args(["replay", s(&log), "--report", s(&out)])
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out).unwrap())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    assert!(wait(&mut child, "adp-cli").success());
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.contains("windows"), "the table is kept: {text}");
    assert!(text.trim_end().ends_with('}'), "the row follows it: {text}");
}

/// Replays `log` with `--report report.jsonl --plot plot.svg --write out.mcap` in `dir`.
fn replay_into_every_output(dir: &TempDir, log: &Path) {
    let r = run([
        "replay",
        s(log),
        "--report",
        s(&dir.path("report.jsonl")),
        "--plot",
        s(&dir.path("plot.svg")),
        "--write",
        s(&dir.path("out.mcap")),
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
}

#[test]
fn a_replaced_file_keeps_its_mode_and_owner() {
    let dir = TempDir::new("out-mode");
    let log = log_file(&dir);
    let cases = [
        ("report.jsonl", 0o600),
        ("plot.svg", 0o640),
        ("out.mcap", 0o604),
    ];
    for (name, mode) in cases {
        let p = dir.file(name, b"old");
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
        // As root the owner can be given away, and must come back as it was.
        let _ = std::os::unix::fs::chown(&p, Some(1234), Some(5678));
    }
    let owner = std::fs::metadata(dir.path("report.jsonl")).unwrap();
    replay_into_every_output(&dir, &log);
    for (name, mode) in cases {
        let m = std::fs::metadata(dir.path(name)).unwrap();
        assert_ne!(m.len(), 3, "{name} was replaced");
        assert_eq!(m.mode() & 0o7777, mode, "{name}");
        assert_eq!((m.uid(), m.gid()), (owner.uid(), owner.gid()), "{name}");
    }
    // A new file gets the usual mode, not one of the above.
    let r = run(["replay", s(&log), "--report", s(&dir.path("new.jsonl"))]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let m = std::fs::metadata(dir.path("new.jsonl")).unwrap();
    assert_eq!(m.uid(), own_uid(), "owned by whoever ran it");
}

#[test]
fn a_hard_linked_output_is_written_into_so_every_name_sees_it() {
    let dir = TempDir::new("out-hardlink");
    let log = log_file(&dir);
    let names = ["report.jsonl", "plot.svg", "out.mcap"];
    for name in names {
        let p = dir.file(name, b"old");
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o640)).unwrap();
        std::fs::hard_link(&p, dir.path(&format!("{name}.other"))).unwrap();
    }
    let inodes: Vec<u64> = names
        .iter()
        .map(|n| std::fs::metadata(dir.path(n)).unwrap().ino())
        .collect();
    replay_into_every_output(&dir, &log);
    for (name, ino) in names.iter().zip(inodes) {
        let m = std::fs::metadata(dir.path(name)).unwrap();
        assert_eq!(
            m.ino(),
            ino,
            "{name}: the same file, not a new one renamed over it"
        );
        assert_eq!(m.nlink(), 2, "{name}");
        assert_eq!(m.mode() & 0o7777, 0o640, "{name}");
        let here = std::fs::read(dir.path(name)).unwrap();
        assert!(here.len() > 3, "{name} was written");
        let other = std::fs::read(dir.path(&format!("{name}.other"))).unwrap();
        assert_eq!(here, other, "{name}: its other name sees the new contents");
    }
    // What was written is the same as into a file of one name.
    let r = run(["replay", s(&log), "--report", s(&dir.path("single.jsonl"))]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(
        std::fs::read(dir.path("single.jsonl")).unwrap(),
        std::fs::read(dir.path("report.jsonl")).unwrap()
    );
    let leftovers: Vec<_> = std::fs::read_dir(dir.path("."))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

#[test]
fn an_output_whose_name_is_near_the_limit_is_written() {
    let dir = TempDir::new("out-long-name");
    let log = log_file(&dir);
    let name = format!("{}.jsonl", "r".repeat(249)); // 255 bytes, the usual NAME_MAX
    let r = run(["replay", s(&log), "--report", s(&dir.path(&name))]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let report = std::fs::read_to_string(dir.path(&name)).unwrap();
    assert!(report.contains("\"outcome\":\"success\""), "{report}");
    let names: Vec<String> = std::fs::read_dir(&dir.0)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.ends_with(".tmp")), "{names:?}");
}

#[test]
fn a_full_disk_is_said_once_per_cause() {
    let dir = TempDir::new("out-full");
    let log = log_file(&dir);
    for flag in ["--write", "--report", "--plot"] {
        let r = run(["replay", s(&log), flag, "/dev/full"]);
        assert_eq!(r.code, 2, "{flag}: {}", r.stderr);
        let line = r
            .stderr
            .lines()
            .find(|l| l.contains("/dev/full"))
            .unwrap_or_else(|| panic!("{flag}: {}", r.stderr));
        assert!(line.contains("No space left on device"), "{flag}: {line}");
        let causes: Vec<&str> = line.split(": ").collect();
        for (i, c) in causes.iter().enumerate() {
            assert!(
                !causes[..i].contains(c),
                "{flag}: {c:?} said twice in {line}"
            );
        }
    }
}

#[test]
fn a_reader_that_leaves_early_loses_no_file_output() {
    // `adp-cli replay … --write out.mcap --json | head -1`: stdout's reader goes after one
    // line; the files asked for are still written whole, and the exit code is the run's.
    let dir = TempDir::new("out-head");
    let e = episode(5, 3000, 8);
    let log = dir.file("long.mcap", &json_log(&e, &JsonLog::default()));
    let (out, report, plot) = (dir.path("o.mcap"), dir.path("r.jsonl"), dir.path("p.svg"));
    let whole = json_lines(&run(["replay", s(&log), "--json"]).stdout).len();
    assert!(whole > 2000);
    for format in ["--json", "--csv", "--format=table"] {
        let mut child = leaving_early(&[
            "replay",
            s(&log),
            format,
            "--write",
            s(&out),
            "--report",
            s(&report),
            "--plot",
            s(&plot),
        ]);
        let mut stdout = child.stdout.take().unwrap();
        let mut first = [0u8; 64];
        stdout.read_exact(&mut first).unwrap();
        drop(stdout); // the reader leaves: the rest of stdout meets a broken pipe
        let status = wait(&mut child, "adp-cli");
        assert_eq!(status.code(), Some(0), "{format}");
        let r = run(["replay", s(&out), "--json"]);
        assert_eq!(r.code, 0, "{format}: the copy replays: {}", r.stderr);
        assert_eq!(
            json_lines(&r.stdout).len(),
            whole,
            "{format}: every window copied"
        );
        let row = std::fs::read_to_string(&report).unwrap();
        assert!(row.contains("\"outcome\":\"success\""), "{format}: {row}");
        assert!(
            std::fs::read_to_string(&plot)
                .unwrap()
                .ends_with("</svg>\n")
        );
        for p in [&out, &report, &plot] {
            std::fs::remove_file(p).unwrap();
        }
    }
    // Without file outputs, the run stops at the broken pipe, with exit 0, as before.
    let mut child = leaving_early(&["replay", s(&log), "--json"]);
    drop(child.stdout.take());
    assert_eq!(wait(&mut child, "adp-cli").code(), Some(0));
}

#[test]
fn a_run_refused_before_its_replay_replaces_an_earlier_report() {
    // An earlier run's success must not stay in --report when this run replays nothing,
    // whatever stopped it: options, an input that cannot be opened, a folder, refused
    // combinations of inputs and outputs.
    let dir = TempDir::new("out-options");
    let log = log_file(&dir);
    let report = dir.path("report.jsonl");
    let missing = dir.path("missing.toml");
    let folder = dir.path("folder");
    std::fs::create_dir(&folder).unwrap();
    let (plot, copy) = (dir.path("p.svg"), dir.path("w.mcap"));
    let (l, m, d) = (s(&log), s(&missing), s(&folder));
    let bad: [(&[&str], &[&str]); 11] = [
        (&[l], &["--preset", "nope"]),
        (&[l], &["--model", "nope"]),
        (&[l], &["--config", m]),
        (&[l], &["--ratio", "2"]),
        (&[l], &["--field", "nope=x"]),
        (&[m], &[]),
        (&[d], &[]),
        (&[l, l], &["--plot", s(&plot)]),
        (&["/dev/null"], &["--write", s(&copy)]),
        (&[l], &["--plot", d]),
        (&[m, l], &["--preset", "nope"]),
    ];
    for (files, flags) in bad {
        let r = run(["replay", l, "--report", s(&report)]);
        assert_eq!(r.code, 0, "{}", r.stderr);
        let mut args = vec!["replay"];
        args.extend_from_slice(files);
        args.extend_from_slice(&["--report", s(&report)]);
        args.extend_from_slice(flags);
        let r = run(&args);
        assert_eq!(r.code, 2, "{args:?}: {}", r.stderr);
        let rows = json_lines(&std::fs::read_to_string(&report).unwrap());
        assert_eq!(rows.len(), files.len(), "{args:?}");
        for (row, file) in rows.iter().zip(files) {
            assert_ne!(row["outcome"], "success", "{args:?}");
            assert_eq!(row["path"], *file, "{args:?}");
        }
    }
    // A report that is an input is never written, whatever else goes wrong.
    let before = std::fs::read(&log).unwrap();
    let r = run(["replay", l, "--report", l, "--preset", "nope"]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert_eq!(std::fs::read(&log).unwrap(), before);
}

/// Starts adp-cli with stdout piped to the caller, who may leave early.
fn leaving_early(args: &[&str]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_adp-cli"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

#[test]
fn an_output_whose_reader_leaves_early_is_a_failure_not_success() {
    // Only stdout's reader may leave early (`| head`); a figure or copy into a named pipe
    // whose reader stops after 100 bytes was not written, and says so (exit 2).
    let dir = TempDir::new("out-fifo-reader-leaves");
    let e = episode(5, 3000, 8);
    let log = dir.file("long.mcap", &json_log(&e, &JsonLog::default()));
    for flag in ["--plot", "--write"] {
        let fifo = dir.path(&format!("out{flag}"));
        mkfifo(&fifo);
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || {
                let mut first = [0u8; 100];
                std::fs::File::open(fifo)
                    .unwrap()
                    .read_exact(&mut first)
                    .unwrap();
            })
        };
        let r = run(["replay", s(&log), flag, s(&fifo), "--json"]);
        reader.join().unwrap();
        assert_eq!(r.code, 2, "{flag}: {}", r.stderr);
        assert!(r.stderr.contains("cannot write"), "{flag}: {}", r.stderr);
    }
    // A report of 150 rows into a pipe read for 100 bytes: a failure, said once; the
    // report is not opened again for failed rows (with no reader left, that open would
    // wait for ever: the harness's timeout ends a regression).
    let small = log_file(&dir);
    let inputs: Vec<PathBuf> = (0..150)
        .map(|i| {
            let p = dir.path(&format!("e{i}.mcap"));
            std::fs::hard_link(&small, &p).unwrap();
            p
        })
        .collect();
    let fifo = dir.path("report.jsonl");
    mkfifo(&fifo);
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || {
            let mut first = [0u8; 100];
            std::fs::File::open(fifo)
                .unwrap()
                .read_exact(&mut first)
                .unwrap();
        })
    };
    let mut args = vec![
        "replay".to_string(),
        "--report".into(),
        s(&fifo).into(),
        "--json".into(),
    ];
    args.extend(inputs.iter().map(|p| s(p).to_string()));
    let r = run(&args);
    reader.join().unwrap();
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("cannot write"), "{}", r.stderr);
}

#[test]
fn a_hard_linked_output_on_a_full_disk_keeps_its_old_contents() {
    // The copy into a hard-linked file overwrote it in place until the disk was full: a
    // cut MCAP under both names and the old contents gone. The space is reserved first.
    let dir = TempDir::new("out-hardlink-full");
    let e = episode(5, 3000, 8);
    let log = dir.file("long.mcap", &json_log(&e, &JsonLog::default()));
    let small = dir.path("small");
    std::fs::create_dir(&small).unwrap();
    // Room for the temporary copy, not for a second one.
    let probe = dir.path("probe.mcap");
    assert_eq!(run(["replay", s(&log), "--write", s(&probe)]).code, 0);
    let copy = std::fs::metadata(&probe).unwrap().len();
    let size = format!("size={}k", copy * 3 / 2 / 1024);
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", &size, "tmpfs", s(&small)])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !mounted {
        eprintln!("skipped: mounting a small tmpfs is not permitted here");
        return;
    }
    let target = small.join("copy.mcap");
    std::fs::write(&target, b"old contents").unwrap();
    std::fs::hard_link(&target, small.join("other.mcap")).unwrap();
    let r = run(["replay", s(&log), "--write", s(&target)]);
    let kept = (
        std::fs::read(&target).unwrap(),
        std::fs::read(small.join("other.mcap")).unwrap(),
    );
    let _ = Command::new("umount").arg(&small).status();
    assert_eq!(r.code, 2, "{}", r.stderr);
    for (name, bytes) in [("copy.mcap", &kept.0), ("other.mcap", &kept.1)] {
        assert!(
            bytes.as_slice() == b"old contents",
            "{name}: {} bytes, not the old contents: {}",
            bytes.len(),
            r.stderr
        );
    }
}

#[test]
fn a_full_stdout_still_writes_the_files_and_says_it() {
    // `>/dev/full`: the report was lost (or an earlier one kept) with a bare
    // "No space left on device"; the files are written and stdout is named.
    let dir = TempDir::new("out-full-stdout");
    let log = log_file(&dir);
    let report = dir.path("r.jsonl");
    let out = Command::new(env!("CARGO_BIN_EXE_adp-cli"))
        .args(["replay", s(&log), "--report", s(&report)])
        .stdin(Stdio::null())
        .stdout(
            std::fs::OpenOptions::new()
                .write(true)
                .open("/dev/full")
                .unwrap(),
        )
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("cannot write to stdout"), "{stderr}");
    let rows = json_lines(&std::fs::read_to_string(&report).unwrap());
    assert_eq!(rows.len(), 1);
}

/// Runs adp-cli with stderr onto `stderr` (stdout discarded); its exit code.
fn code_with_stderr(args: &[&str], stderr: Stdio) -> i32 {
    let status = Command::new(env!("CARGO_BIN_EXE_adp-cli"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(stderr)
        .status()
        .unwrap();
    status.code().unwrap_or(-1)
}

#[test]
fn a_full_or_closed_stderr_keeps_the_runs_own_exit_code() {
    let dir = TempDir::new("out-stderr");
    let log = log_file(&dir);
    let bytes = std::fs::read(&log).unwrap();
    let cut = dir.file("cut.mcap", &bytes[..bytes.len() * 2 / 3]);
    let missing = dir.path("missing.mcap");
    let out = dir.path("out.mcap");
    let cases: [(&[&str], i32); 5] = [
        (&["replay", s(&missing)], 2),
        (&["replay", s(&log), "--write", s(&out)], 0),
        (&["replay", s(&cut), "--json"], 3),
        (&["inspect", s(&cut)], 3),
        (&["replay", "--no-such-flag"], 2),
    ];
    for (args, code) in cases {
        let full = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .unwrap();
        assert_eq!(
            code_with_stderr(args, full.into()),
            code,
            "2>/dev/full: {args:?}"
        );
        // A pipe whose reader has gone: every write to stderr fails with EPIPE.
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader);
        assert_eq!(
            code_with_stderr(args, writer.into()),
            code,
            "closed stderr: {args:?}"
        );
    }
    assert!(
        std::fs::metadata(&out).unwrap().len() > 0,
        "--write wrote its file"
    );
}

/// The uid this test runs as (the owner of a file it creates).
fn own_uid() -> u32 {
    let d = TempDir::new("out-uid");
    let p = d.file("x", b"");
    std::fs::metadata(p).unwrap().uid()
}

#[test]
fn a_signal_during_write_leaves_no_temporary_file() {
    for signal in ["INT", "TERM"] {
        let dir = TempDir::new(&format!("out-signal-{signal}"));
        let log = log_file(&dir);
        let out = dir.path("out.mcap");
        let kept = dir.file("report.jsonl", b"earlier\n");
        // The figure goes to a named pipe nobody reads: the run blocks there, with the
        // temporary files of --write and --report already made.
        let fifo = dir.path("plot.svg");
        mkfifo(&fifo);
        let mut child = Command::new(env!("CARGO_BIN_EXE_adp-cli"))
            .args(["replay", s(&log), "--write", s(&out)])
            .args(["--report", s(&kept), "--plot", s(&fifo)])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        // Polled, not timed: a run that ends first fails here; one that never makes the
        // files is left to the harness's timeout.
        while temporaries(&dir.0).len() < 2 {
            if let Some(status) = child.try_wait().unwrap() {
                panic!("{signal}: the run ended ({status}) before its temporary files appeared");
            }
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        let sent = Command::new("kill")
            .args([&format!("-{signal}"), &child.id().to_string()])
            .status()
            .unwrap();
        assert!(sent.success());
        let status = wait(&mut child, "adp-cli");
        assert!(!status.success(), "{signal}: {status:?}");
        assert_eq!(temporaries(&dir.0), Vec::<String>::new(), "{signal}");
        assert!(!out.exists(), "{signal}: no half copy");
        assert_eq!(std::fs::read(&kept).unwrap(), b"earlier\n", "{signal}");
    }
}

#[test]
fn a_single_input_that_cannot_be_replayed_still_writes_its_row() {
    let dir = TempDir::new("out-failed-row");
    let e = episode(5, 6, 8);
    let inputs = [
        ("not-mcap.mcap", b"not an MCAP file at all".to_vec()),
        (
            "no-omega.mcap",
            json_log(
                &e,
                &JsonLog {
                    no_chunks: true,
                    ..JsonLog::default()
                },
            ),
        ),
    ];
    for (name, bytes) in inputs {
        let log = dir.file(name, &bytes);
        let report = dir.file("report.jsonl", b"{\"outcome\":\"success\"}\n");
        let r = run(["replay", s(&log), "--report", s(&report)]);
        assert_eq!(r.code, 2, "{name}: {}", r.stderr);
        let rows = json_lines(&std::fs::read_to_string(&report).unwrap());
        assert_eq!(rows.len(), 1, "{name}");
        assert_eq!(rows[0]["outcome"], "failed", "{name}");
        assert_eq!(rows[0]["path"], s(&log), "{name}");
        let error = rows[0]["error"].as_str().unwrap();
        assert!(
            !error.is_empty() && r.stderr.contains(error),
            "{name}: {error}"
        );
    }
}

/// The `mcap  profile …, library …` line `inspect` prints.
fn header_line(path: &Path) -> String {
    let r = run(["inspect", s(path)]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    r.stdout
        .lines()
        .find(|l| l.starts_with("mcap "))
        .unwrap()
        .to_string()
}

#[test]
fn the_annotated_copy_keeps_the_inputs_profile_and_library() {
    let dir = TempDir::new("out-header");
    let e = episode(23, 10, 8);
    // A ROS 2 log (profile ros2), and the project's JSON log rewritten under another
    // writer's name (no profile).
    let json = json_log(&e, &JsonLog::default());
    let mut w = mcap::WriteOptions::new()
        .profile("")
        .library("rosbag2 jazzy")
        .create(std::io::Cursor::new(Vec::new()))
        .unwrap();
    for m in mcap::MessageStream::new(&json).unwrap() {
        w.write(&m.unwrap()).unwrap();
    }
    w.finish().unwrap();
    let relabelled = w.into_inner().into_inner();
    for (name, bytes, header) in [
        ("ros2.mcap", cdr_log(&e), "profile ros2"),
        (
            "relabelled.mcap",
            relabelled,
            "profile (none), library rosbag2 jazzy",
        ),
    ] {
        let input = dir.file(name, &bytes);
        let out = dir.path(&format!("out-{name}"));
        let r = run(["replay", s(&input), "--write", s(&out)]);
        assert_eq!(r.code, 0, "{name}: {}", r.stderr);
        let want = header_line(&input);
        assert!(want.contains(header), "{name}: {want}");
        assert_eq!(header_line(&out), want, "{name}");
    }
}
