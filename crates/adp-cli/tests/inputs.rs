//! Every input is opened once: named pipes and `/dev/stdin` replay and inspect through
//! one handle, a second pass rewinds a regular file and is refused, with a clear
//! message, on anything that cannot be read again; a second pass knows what the first
//! one read (ω from the metadata).
#![cfg(unix)]
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

use adp_core::GateConfig;
use common::*;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn mkfifo(path: &Path) {
    let ok = Command::new("mkfifo").arg(path).status().unwrap().success();
    assert!(ok, "mkfifo {}", path.display());
}

/// Feeds `bytes` into the named pipe from a thread, once a reader opens it. Never
/// joined: when the command under test fails before opening the pipe, the thread stays
/// blocked, and the test still asserts on the command.
fn feed(path: &Path, bytes: Vec<u8>) {
    let path = path.to_path_buf();
    std::thread::spawn(move || {
        if let Ok(mut f) = std::fs::OpenOptions::new().write(true).open(path) {
            let _ = f.write_all(&bytes);
        }
    });
}

/// Runs the binary with `bytes` on its stdin.
fn run_with_stdin(args: &[&str], bytes: Vec<u8>) -> Run {
    let mut child = Command::new(env!("CARGO_BIN_EXE_adp-cli"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    std::thread::spawn(move || {
        let _ = stdin.write_all(&bytes);
    });
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let t_out = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut out, &mut s).unwrap();
        s
    });
    let t_err = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut err, &mut s).unwrap();
        s
    });
    let status = wait(&mut child, &format!("adp-cli {args:?}"));
    Run {
        code: status.code().unwrap_or(-1),
        stdout: t_out.join().unwrap(),
        stderr: t_err.join().unwrap(),
    }
}

fn windows_of(r: &Run) -> usize {
    json_lines(&r.stdout).len()
}

#[test]
fn named_pipes_and_stdin_replay_and_inspect_through_one_handle() {
    let dir = TempDir::new("in-pipes");
    let e = episode(31, 40, 8);
    let bytes = json_log(&e, &JsonLog::default());
    let expected = observed_decisions(&e, GateConfig::preset("official").unwrap());
    let fifo = dir.path("log.mcap");
    mkfifo(&fifo);

    feed(&fifo, bytes.clone());
    let r = run(["replay", s(&fifo), "--json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let lines = json_lines(&r.stdout);
    assert_eq!(lines.len(), expected.len());
    for (l, d) in lines.iter().zip(&expected) {
        assert_line(l, d);
    }

    feed(&fifo, bytes.clone());
    let r = run(["inspect", s(&fifo)]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stdout.contains("40 chunks"), "{}", r.stdout);

    let r = run_with_stdin(&["replay", "/dev/stdin", "--json"], bytes.clone());
    assert_eq!(
        (r.code, windows_of(&r)),
        (0, expected.len()),
        "{}",
        r.stderr
    );
    let r = run_with_stdin(&["inspect", "/dev/stdin", "--json"], bytes.clone());
    assert_eq!(r.code, 0, "{}", r.stderr);

    // --write reads its input twice: a pipe is refused before anything is read.
    feed(&fifo, bytes);
    let out = dir.path("out.mcap");
    let r = run(["replay", s(&fifo), "--write", s(&out)]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("regular file"), "{}", r.stderr);
    assert!(!out.exists());
}

/// A log of poses only, longer than the events the source of motion is decided from:
/// it needs a second pass.
fn long_poses_log(omega_in_metadata: bool) -> (Vec<u8>, usize) {
    let e = episode(32, 700, 8); // 5 601 poses
    let opts = JsonLog {
        no_chunks: true,
        metadata: if omega_in_metadata {
            vec![("omega".into(), "8".into())]
        } else {
            Vec::new()
        },
        ..JsonLog::default()
    };
    (json_log(&e, &opts), 700)
}

#[test]
fn a_second_pass_rewinds_a_file_and_is_refused_on_a_pipe() {
    let dir = TempDir::new("in-second-pass");
    for with_omega in [true, false] {
        let (bytes, windows) = long_poses_log(with_omega);
        let file = dir.file("poses.mcap", &bytes);
        let omega: &[&str] = if with_omega { &[] } else { &["--omega", "8"] };
        // From a file: ω comes from the metadata the first pass read (or --omega).
        let mut args = vec!["replay", s(&file), "--json"];
        args.extend(omega);
        let r = run(&args);
        assert_eq!(r.code, 0, "with ω in metadata {with_omega}: {}", r.stderr);
        assert_eq!(windows_of(&r), windows);

        // From a pipe or stdin: refused, saying why, never "empty" and never a hang.
        let fifo = dir.path("poses.fifo");
        mkfifo(&fifo);
        feed(&fifo, bytes.clone());
        let mut args = vec!["replay", s(&fifo)];
        args.extend(omega);
        let r = run(&args);
        assert_eq!(r.code, 2, "{}", r.stderr);
        assert!(
            r.stderr.contains("cannot be read a second time"),
            "{}",
            r.stderr
        );
        assert!(!r.stderr.contains("empty"), "{}", r.stderr);
        std::fs::remove_file(&fifo).unwrap();
        let mut args = vec!["replay", "/dev/stdin"];
        args.extend(omega);
        let r = run_with_stdin(&args, bytes);
        assert_eq!(r.code, 2, "{}", r.stderr);
        assert!(r.stderr.contains("save it to a file"), "{}", r.stderr);
    }
}

#[test]
fn a_pipe_named_twice_is_refused_not_split_between_readers() {
    let e = episode(9, 12, 8);
    let bytes = json_log(&e, &JsonLog::default());
    for args in [
        &["replay", "/dev/stdin", "/dev/stdin", "-j", "2"][..],
        &["replay", "/dev/stdin", "/proc/self/fd/0", "--json"][..],
    ] {
        let r = run_with_stdin(args, bytes.clone());
        assert_eq!(r.code, 2, "{args:?}: {}", r.stderr);
        assert!(
            r.stderr.contains("are the same pipe or device"),
            "{}",
            r.stderr
        );
        assert!(!r.stderr.contains("damaged"), "{}", r.stderr);
    }
    // A regular file named twice is read twice, each through its own handle.
    let dir = TempDir::new("inputs-twice");
    let f = dir.file("e.mcap", &bytes);
    let r = run(["replay", f.to_str().unwrap(), f.to_str().unwrap(), "--json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
}
