//! Output files (`--plot`, `--write`, `--report`): never an input, never the same file
//! twice, written whole or not at all, and respectful of what they replace.
//!
//! - [`check`] compares every output with every input (the logs, the config file) and
//!   with the other outputs: by device and inode when the file exists (so a hard link
//!   or a symbolic link to an input is caught, which comparing paths misses), else by
//!   its canonical folder and name. Outputs that are not regular files (`/dev/null`, a
//!   terminal, a named pipe) are written in place, so they are not compared.
//! - [`Pending`] writes an output. A regular file (or none yet) is written to a
//!   temporary file in the folder of the file it replaces and renamed into place on
//!   [`Pending::commit`]: a run that fails half-way leaves the target as it was. A
//!   symbolic link is followed (the file it points to is replaced, the link stays);
//!   the replaced file's mode and owner are kept. A file with more than one hard link
//!   is not renamed over (that would cut it from its other names): the finished
//!   temporary file is copied into it on commit, so every name sees the new contents.
//!   Anything that is not a regular file
//!   (a character device, a named pipe, the process's own stdout or stderr, even when
//!   they are redirected to a file) is opened and written in place, never renamed
//!   over.
//! - Every temporary file is registered while it exists: dropping a [`Pending`]
//!   removes it, and [`remove_temporary_files`] (called on SIGINT, SIGTERM and SIGHUP,
//!   see [`signals`](crate::signals)) removes those of the whole process.
//! - [`write`], [`write_reports`] and [`write_copy`] write the figure, the reports and
//!   the annotated copy of a log through it.

use std::fs::{File, Metadata, OpenOptions};
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard};

use adp_log::{CopyOptions, DecisionEvent};
use adp_replay::EpisodeReport;
use anyhow::{Context, Result, bail};
/// What identifies a file: device and inode on Unix, the canonical path elsewhere.
#[derive(Debug, Clone, PartialEq, Eq)]
enum FileId {
    #[cfg(unix)]
    Inode { dev: u64, ino: u64 },
    #[cfg(not(unix))]
    Canonical(PathBuf),
}

/// The identity of an existing file (following symbolic links), `None` when there is
/// none.
fn file_id(path: &Path) -> Option<FileId> {
    let meta = std::fs::metadata(path).ok()?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        Some(FileId::Inode {
            dev: meta.dev(),
            ino: meta.ino(),
        })
    }
    #[cfg(not(unix))]
    {
        let _ = meta;
        std::fs::canonicalize(path).ok().map(FileId::Canonical)
    }
}

/// Where a file that may not exist yet would be written: its symbolic links followed
/// (a dangling link is written through, see [`Pending::create`]), then its folder,
/// canonical, and its name.
fn destination(path: &Path) -> Option<PathBuf> {
    let path = follow_links(path).ok()?;
    let path = path.as_path();
    let name = path.file_name()?;
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    Some(std::fs::canonicalize(parent).ok()?.join(name))
}

/// An input or output named on the command line: its flag (for messages) and path.
#[derive(Debug, Clone, Copy)]
pub struct Named<'a> {
    /// How the user named it: `input`, `--config`, `--plot`, `--write`.
    pub flag: &'a str,
    /// The path given.
    pub path: &'a Path,
}

/// Refuses outputs that are inputs (same device and inode, whatever the path: hard
/// links, symbolic links, `./x` and `x`), outputs named twice, and outputs that are
/// folders. An output that exists and is not a regular file (`/dev/null`, a terminal, a
/// named pipe) is written in place and not compared.
///
/// # Errors
/// A message naming both flags and paths.
pub fn check(inputs: &[Named<'_>], outputs: &[Named<'_>]) -> Result<()> {
    let ids: Vec<(Named<'_>, FileId)> = inputs
        .iter()
        .filter_map(|i| file_id(i.path).map(|id| (*i, id)))
        .collect();
    let mut seen: Vec<(Named<'_>, Option<FileId>, Option<PathBuf>)> = Vec::new();
    for out in outputs {
        match std::fs::metadata(out.path) {
            Ok(m) if m.is_dir() => bail!("{} {}: is a folder", out.flag, out.path.display()),
            // Written in place: a device or a pipe holds nothing to overwrite.
            Ok(m) if !m.is_file() => continue,
            _ => {}
        }
        let id = file_id(out.path);
        if let Some(id) = &id {
            if let Some((input, _)) = ids.iter().find(|(_, i)| i == id) {
                bail!(
                    "{} {} is the {} {} (the same file): writing it would overwrite the \
                     input; choose another path",
                    out.flag,
                    out.path.display(),
                    input.flag,
                    input.path.display()
                );
            }
        }
        let dest = destination(out.path);
        for (other, other_id, other_dest) in &seen {
            let same = match (&id, other_id) {
                (Some(a), Some(b)) => a == b,
                _ => dest.is_some() && dest == *other_dest,
            };
            if same {
                bail!(
                    "{} {} and {} {} are the same file: one would overwrite the other",
                    other.flag,
                    other.path.display(),
                    out.flag,
                    out.path.display()
                );
            }
        }
        seen.push((*out, id, dest));
    }
    Ok(())
}

/// The temporary files of this process that exist now.
static TEMPORARY: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn temporary() -> MutexGuard<'static, Vec<PathBuf>> {
    TEMPORARY
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Removes every temporary file of this process and returns the registry, locked: no
/// new one is created while the guard lives (the signal handler holds it until the
/// process ends).
pub fn remove_temporary_files() -> MutexGuard<'static, Vec<PathBuf>> {
    let mut temps = temporary();
    for t in temps.drain(..) {
        let _ = std::fs::remove_file(&t);
    }
    temps
}

/// Where an output's bytes go.
#[derive(Debug)]
enum Sink {
    /// A temporary file, renamed onto `target` (the file a link points to) on commit,
    /// or copied into it when `target` has other hard links (`linked`).
    Replace {
        temp: PathBuf,
        target: PathBuf,
        linked: bool,
    },
    /// The file itself, written in place (not a regular file, or the process's stdout
    /// or stderr).
    InPlace,
    /// A temporary file, copied into `dest` (written in place) on commit: an MCAP copy
    /// for a pipe or a device, which the MCAP writer cannot seek in (see
    /// [`Pending::seekable`]).
    Spool { temp: PathBuf, dest: File },
}

/// A file being written (see the [module docs](self)): through a temporary file renamed
/// into place by [`Pending::commit`] and removed if dropped before, or in place.
#[derive(Debug)]
pub struct Pending {
    sink: Sink,
    /// The path as given, for messages.
    shown: PathBuf,
    file: Option<BufWriter<File>>,
}

/// Distinguishes the temporary files of one process.
static COUNTER: AtomicU64 = AtomicU64::new(0);

/// The path `path` names once its symbolic links are followed, for a path whose final
/// file does not exist (a dangling link is written through, as a shell's `>` does).
fn follow_links(path: &Path) -> Result<PathBuf> {
    let mut p = path.to_path_buf();
    for _ in 0..40 {
        match std::fs::symlink_metadata(&p) {
            Ok(m) if m.file_type().is_symlink() => {
                let to = std::fs::read_link(&p)
                    .with_context(|| format!("cannot read the link {}", p.display()))?;
                p = match p.parent() {
                    Some(parent) if to.is_relative() => parent.join(to),
                    _ => to,
                };
            }
            _ => return Ok(p),
        }
    }
    bail!("{}: too many levels of symbolic links", path.display())
}

/// The part of an output's name its temporary file's name starts with: the whole name
/// up to 64 bytes (cut at a character), so that a target whose name is near the file
/// system's limit (255 bytes) still gets a temporary file beside it.
fn temporary_stem(name: &str) -> &str {
    let mut end = name.len().min(64);
    while !name.is_char_boundary(end) {
        end -= 1;
    }
    &name[..end]
}

/// This process's stdout or stderr, duplicated, when `meta` is the file it writes to
/// (`--report /dev/stdout`, or a path of the file stdout is redirected to): written in
/// place, at the stream's own offset.
#[cfg(unix)]
fn standard_stream(meta: &Metadata) -> Option<File> {
    use std::os::fd::AsFd;
    use std::os::unix::fs::MetadataExt;
    let streams = [
        std::io::stdout().as_fd().try_clone_to_owned(),
        std::io::stderr().as_fd().try_clone_to_owned(),
    ];
    streams.into_iter().flatten().map(File::from).find(|f| {
        f.metadata()
            .is_ok_and(|m| m.dev() == meta.dev() && m.ino() == meta.ino())
    })
}

#[cfg(not(unix))]
fn standard_stream(_meta: &Metadata) -> Option<File> {
    None
}

/// Whether `path` names the file this process's stdout or stderr writes to
/// (`/dev/stdout`, `/dev/stderr`, or the file either is redirected to).
pub fn is_standard_stream(path: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::{FileTypeExt, MetadataExt};
        let Ok(target) = std::fs::metadata(path) else {
            return false;
        };
        // `/dev/null` (the device, by any name) keeps nothing: a copy there mixes with
        // nothing, whatever else is redirected to it.
        let null = std::fs::metadata("/dev/null")
            .is_ok_and(|n| target.file_type().is_char_device() && n.rdev() == target.rdev());
        !null && standard_stream(&target).is_some()
    }
    #[cfg(not(unix))]
    {
        let _ = path;
        false
    }
}

/// Creates a new temporary file for the output named `name` in `folder`, registered
/// (see [`remove_temporary_files`]) before anything is written to it.
fn new_temporary(folder: &Path, name: &str) -> Result<(PathBuf, File)> {
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let temp = folder.join(format!(
        ".{}.{}-{n}.tmp",
        temporary_stem(name),
        std::process::id()
    ));
    let mut temps = temporary();
    let file = OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&temp)
        .with_context(|| format!("cannot create {}", temp.display()))?;
    temps.push(temp.clone());
    Ok((temp, file))
}

/// Whether `meta`'s file has more than one name (hard links).
fn hard_linked(meta: &Metadata) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        meta.nlink() > 1
    }
    #[cfg(not(unix))]
    {
        let _ = meta;
        false
    }
}

/// Copies the finished temporary file `temp` into `target` in place (same inode, so
/// its other hard links see the new contents) and flushes it to disk.
///
/// The space the new contents need is reserved first (`fallocate`, keeping the size), so
/// a disk too full for them fails before a byte of the old contents is overwritten; a
/// file system that cannot reserve space is copied into as it is.
fn copy_into(temp: &Path, target: &Path) -> std::io::Result<()> {
    let mut from = File::open(temp)?;
    let mut to = OpenOptions::new().write(true).open(target)?;
    #[cfg(target_os = "linux")]
    {
        let len = from.metadata()?.len();
        if len > 0 {
            use rustix::fs::{FallocateFlags, fallocate};
            match fallocate(&to, FallocateFlags::KEEP_SIZE, 0, len) {
                Ok(()) => {}
                Err(e) if e == rustix::io::Errno::NOTSUP || e == rustix::io::Errno::OPNOTSUPP => {}
                Err(e) => return Err(e.into()),
            }
        }
    }
    let n = std::io::copy(&mut from, &mut to)?;
    to.set_len(n)?;
    to.sync_all()
}

/// Gives the temporary file the mode and, where the process may, the owner of the file
/// it replaces.
fn keep_attributes(file: &File, old: &Metadata) -> std::io::Result<()> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        // Only a privileged process may give a file away; others keep their own.
        let _ = std::os::unix::fs::fchown(file, Some(old.uid()), Some(old.gid()));
    }
    file.set_permissions(old.permissions())
}

impl Pending {
    /// Starts writing `target`: through a new temporary file in the folder of the file
    /// it names (links followed), or in place when that is not a regular file.
    ///
    /// # Errors
    /// When the target is a folder, cannot be opened in place, or its folder cannot hold
    /// a new file.
    pub fn create(target: &Path) -> Result<Self> {
        let shown = target.to_path_buf();
        let existing = match std::fs::metadata(target) {
            Ok(m) => Some(m),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(e) => return Err(e).with_context(|| format!("cannot write {}", target.display())),
        };
        if let Some(m) = &existing {
            if m.is_dir() {
                bail!("{}: is a folder", target.display());
            }
            let in_place = match standard_stream(m) {
                Some(stream) => Some(stream),
                None if !m.is_file() => Some(
                    OpenOptions::new()
                        .write(true)
                        .open(target)
                        .with_context(|| format!("cannot write {}", target.display()))?,
                ),
                None => None,
            };
            if let Some(file) = in_place {
                return Ok(Pending {
                    sink: Sink::InPlace,
                    shown,
                    file: Some(BufWriter::new(file)),
                });
            }
        }
        let resolved = match &existing {
            Some(_) => std::fs::canonicalize(target)
                .with_context(|| format!("cannot resolve {}", target.display()))?,
            None => follow_links(target)?,
        };
        let name = resolved
            .file_name()
            .with_context(|| format!("{}: not a file name", target.display()))?;
        let folder = match resolved.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        let (temp, file) = new_temporary(folder, &name.to_string_lossy())?;
        let pending = Pending {
            sink: Sink::Replace {
                temp,
                target: resolved,
                linked: existing.as_ref().is_some_and(hard_linked),
            },
            shown,
            file: Some(BufWriter::new(file)),
        };
        if let (Some(old), Some(f)) = (&existing, &pending.file) {
            keep_attributes(f.get_ref(), old)
                .with_context(|| format!("cannot keep the mode of {}", target.display()))?;
        }
        Ok(pending)
    }

    /// The same output, written to a file the writer can seek in: an output written in
    /// place (a named pipe, a device, stdout) is written to a temporary file first and
    /// copied into it on commit, in order. The MCAP writer seeks back to finish each
    /// chunk, which a pipe refuses and `/dev/null` answers with position 0.
    ///
    /// # Errors
    /// When the temporary file cannot be created.
    pub fn seekable(mut self) -> Result<Self> {
        if !matches!(self.sink, Sink::InPlace) {
            return Ok(self);
        }
        let Some(dest) = self.file.take() else {
            bail!("cannot write {}", self.shown.display());
        };
        let dest = dest
            .into_inner()
            .map_err(|e| e.into_error())
            .with_context(|| format!("cannot write {}", self.shown.display()))?;
        let name = self
            .shown
            .file_name()
            .map_or_else(|| "output".into(), |n| n.to_string_lossy().into_owned());
        let (temp, file) = new_temporary(&std::env::temp_dir(), &name)?;
        self.file = Some(BufWriter::new(file));
        self.sink = Sink::Spool { temp, dest };
        Ok(self)
    }

    /// The path as given.
    pub fn path(&self) -> &Path {
        &self.shown
    }

    /// The stream to write the contents to.
    pub fn writer(&mut self) -> &mut BufWriter<File> {
        match &mut self.file {
            Some(f) => f,
            None => unreachable!("the file is open until commit"),
        }
    }

    /// Takes the stream (for writers that need to own it); hand it back to
    /// [`Pending::commit_with`].
    pub fn take(&mut self) -> Option<BufWriter<File>> {
        self.file.take()
    }

    /// Flushes the contents to disk and renames the file into place (or, written in
    /// place, flushes them).
    ///
    /// # Errors
    /// When writing or renaming fails (the temporary file is removed then).
    pub fn commit(mut self) -> Result<()> {
        let file = self.file.take();
        self.commit_with(file)
    }

    /// As [`Pending::commit`], with the stream taken by [`Pending::take`].
    ///
    /// # Errors
    /// As [`Pending::commit`].
    pub fn commit_with(mut self, file: Option<BufWriter<File>>) -> Result<()> {
        let shown = self.shown.display().to_string();
        if let Some(f) = file {
            let f = f
                .into_inner()
                .map_err(|e| e.into_error())
                .with_context(|| Unwritten(shown.clone()))?;
            if matches!(self.sink, Sink::Replace { .. }) {
                f.sync_all().with_context(|| Unwritten(shown.clone()))?;
            }
        }
        if let Sink::Replace {
            temp,
            target,
            linked,
        } = &self.sink
        {
            let mut temps = temporary();
            if *linked {
                copy_into(temp, target).with_context(|| Unwritten(shown.clone()))?;
                let _ = std::fs::remove_file(temp);
            } else {
                std::fs::rename(temp, target).with_context(|| Unwritten(shown.clone()))?;
            }
            temps.retain(|t| t != temp);
            drop(temps);
            self.sink = Sink::InPlace;
        }
        if let Sink::Spool { temp, dest } = &mut self.sink {
            let copied = File::open(&*temp).and_then(|mut from| {
                std::io::copy(&mut from, dest)?;
                dest.flush()
            });
            let mut temps = temporary();
            let _ = std::fs::remove_file(&*temp);
            temps.retain(|t| t != temp);
            drop(temps);
            copied.with_context(|| Unwritten(shown.clone()))?;
            self.sink = Sink::InPlace;
        }
        Ok(())
    }
}

impl Drop for Pending {
    fn drop(&mut self) {
        drop(self.file.take());
        if let Sink::Replace { temp, .. } | Sink::Spool { temp, .. } = &self.sink {
            let mut temps = temporary();
            let _ = std::fs::remove_file(temp);
            temps.retain(|t| t != temp);
        }
    }
}

/// "cannot write OUTPUT": the context of every failure to write an output file. A
/// broken pipe under it is an output's reader that went away before the file was whole
/// (`--plot FIFO` read by `head -c`), a failure; only stdout's reader may leave early
/// (see [`crate::entry`]).
#[derive(Debug)]
pub struct Unwritten(pub String);

impl std::fmt::Display for Unwritten {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "cannot write {}", self.0)
    }
}

/// Stdout for a run that also writes files (`--write`, `--report`, `--plot`): when its
/// reader goes away (`adp-cli replay … --write out.mcap | head`), or it cannot be
/// written (`>/dev/full`), the rest of stdout is dropped and the run goes on, so the
/// files asked for are still written; a failure is then said ([`Stdout::failure`]). A
/// run with no file outputs stops at the broken pipe instead (see [`crate::entry`]).
#[derive(Debug)]
pub struct Stdout<W> {
    inner: W,
    outlive_reader: bool,
    gone: bool,
    /// A failure other than the reader leaving (a full disk), said once the files are
    /// written ([`Stdout::failure`]).
    failed: Option<std::io::Error>,
}

impl<W: Write> Stdout<W> {
    /// `inner`, whose broken pipe is dropped when `outlive_reader`.
    pub fn new(inner: W, outlive_reader: bool) -> Self {
        Stdout {
            inner,
            outlive_reader,
            gone: false,
            failed: None,
        }
    }

    /// What stdout failed with, other than its reader leaving (`>/dev/full`): the run
    /// wrote its files, and then says this.
    pub fn failure(&mut self) -> Option<std::io::Error> {
        self.failed.take()
    }

    fn gone(&mut self, r: std::io::Result<()>) -> std::io::Result<()> {
        match r {
            Err(e) if self.outlive_reader => {
                self.gone = true;
                if e.kind() != std::io::ErrorKind::BrokenPipe {
                    self.failed.get_or_insert(e);
                }
                Ok(())
            }
            r => r,
        }
    }
}

impl<W: Write> Write for Stdout<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if self.gone {
            return Ok(buf.len());
        }
        match self.inner.write(buf) {
            Ok(n) => Ok(n),
            Err(e) => self.gone(Err(e)).map(|()| buf.len()),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        if self.gone {
            return Ok(());
        }
        let r = self.inner.flush();
        self.gone(r)
    }
}

/// Writes `bytes` to `pending` whole, or leaves its target as it was.
///
/// # Errors
/// As [`Pending::commit`].
pub fn write(mut pending: Pending, bytes: &[u8]) -> Result<()> {
    let shown = pending.path().display().to_string();
    pending
        .writer()
        .write_all(bytes)
        .with_context(|| Unwritten(shown.clone()))?;
    pending.commit()
}

/// Writes `--report FILE`: one JSON object per input file, in the order given.
///
/// # Errors
/// As [`Pending::commit`].
pub fn write_reports(mut pending: Pending, reports: &[EpisodeReport]) -> Result<()> {
    let shown = pending.path().display().to_string();
    for r in reports {
        serde_json::to_writer(pending.writer(), r).with_context(|| Unwritten(shown.clone()))?;
        pending
            .writer()
            .write_all(b"\n")
            .with_context(|| Unwritten(shown.clone()))?;
    }
    pending.commit()
}

/// Writes `--write OUT.mcap`: the input log (read again from its start, through the
/// handle the replay read) plus the replayed `decisions`, and says so on stderr.
/// `max_memory` bounds the messages the copy holds while it puts them in log-time order
/// (`--max-memory`, as for reading).
///
/// # Errors
/// When the input cannot be read or the output written (the target is left as it was).
pub fn write_copy(
    input: &File,
    pending: Pending,
    decisions: Vec<DecisionEvent>,
    max_memory: usize,
) -> Result<()> {
    let shown = pending.path().display().to_string();
    let mut pending = pending.seekable()?;
    let mut reader = input;
    reader
        .seek(SeekFrom::Start(0))
        .context("cannot read the input a second time")?;
    let Some(file) = pending.take() else {
        bail!("cannot write {shown}");
    };
    let mut options = CopyOptions::default();
    options.read.max_memory = max_memory;
    let (file, report) = adp_log::copy_with_decisions(reader, file, decisions, &options)
        .with_context(|| Unwritten(shown.clone()))?;
    pending.commit_with(Some(file))?;
    diag!(
        "wrote {}: {} messages copied, {} replayed decisions on {}",
        crate::render::text::escape(&shown),
        report.messages,
        report.decisions,
        options.decision_topic
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("adp-output-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn named<'a>(flag: &'a str, path: &'a Path) -> Named<'a> {
        Named { flag, path }
    }

    #[test]
    fn outputs_that_are_inputs_are_refused_by_inode() {
        let d = dir("inode");
        let input = d.join("in.mcap");
        std::fs::write(&input, b"log").unwrap();
        let link = d.join("h.mcap");
        std::fs::hard_link(&input, &link).unwrap();
        let inputs = [named("input", &input)];
        for out in [&input, &link, &d.join(".").join("in.mcap")] {
            let err = check(&inputs, &[named("--write", out)]).unwrap_err();
            assert!(err.to_string().contains("same file"), "{err}");
        }
        #[cfg(unix)]
        {
            let sym = d.join("s.mcap");
            std::os::unix::fs::symlink(&input, &sym).unwrap();
            assert!(check(&inputs, &[named("--plot", &sym)]).is_err());
        }
        check(&inputs, &[named("--write", &d.join("new.mcap"))]).unwrap();
        assert_eq!(std::fs::read(&input).unwrap(), b"log");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn the_same_output_twice_is_refused() {
        let d = dir("twice");
        let x = d.join("x");
        let inputs: [Named<'_>; 0] = [];
        let also = d.join(".").join("x");
        let err = check(&inputs, &[named("--write", &x), named("--plot", &also)]).unwrap_err();
        assert!(err.to_string().contains("same file"), "{err}");
        std::fs::write(&x, b"").unwrap();
        assert!(check(&inputs, &[named("--write", &x), named("--plot", &x)]).is_err());
        assert!(check(&inputs, &[named("--plot", &d)]).is_err(), "a folder");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn dangling_links_are_compared_where_they_write() {
        let d = dir("dangling");
        std::fs::create_dir(d.join("sub")).unwrap();
        let target = d.join("target.svg");
        let link = d.join("dl.svg");
        std::os::unix::fs::symlink("target.svg", &link).unwrap();
        let other = d.join("sub").join("dl2.svg");
        std::os::unix::fs::symlink("../target.svg", &other).unwrap();
        let inputs: [Named<'_>; 0] = [];
        for (a, b) in [(&link, &target), (&target, &link), (&link, &other)] {
            let err = check(&inputs, &[named("--plot", a), named("--report", b)]).unwrap_err();
            assert!(err.to_string().contains("same file"), "{err}");
        }
        let elsewhere = d.join("elsewhere.svg");
        assert!(
            check(
                &inputs,
                &[named("--plot", &link), named("--report", &elsewhere)]
            )
            .is_ok()
        );
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn temporary_names_stay_short_and_whole_characters() {
        let long = "r".repeat(250);
        assert_eq!(temporary_stem(&long).len(), 64);
        assert_eq!(temporary_stem("plot.svg"), "plot.svg");
        let wide = "é".repeat(40); // 80 bytes, 2 each: cut between two characters
        assert_eq!(temporary_stem(&wide), "é".repeat(32));
        let odd = format!("a{}", "é".repeat(40)); // a boundary at 63, not 64
        assert_eq!(temporary_stem(&odd).len(), 63);
    }

    #[test]
    fn a_dropped_pending_file_leaves_the_target_alone() {
        let d = dir("pending");
        let target = d.join("out.svg");
        std::fs::write(&target, b"old").unwrap();
        let held;
        {
            let mut p = Pending::create(&target).unwrap();
            p.writer().write_all(b"half").unwrap();
            let Sink::Replace { temp, .. } = &p.sink else {
                panic!("a regular file is replaced")
            };
            held = temp.clone();
            assert!(temporary().contains(&held), "registered");
        }
        assert!(!temporary().contains(&held), "unregistered");
        assert!(!held.exists());
        assert_eq!(std::fs::read(&target).unwrap(), b"old");
        write(Pending::create(&target).unwrap(), b"new").unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"new");
        let left: Vec<_> = std::fs::read_dir(&d).unwrap().collect();
        assert_eq!(left.len(), 1, "no temporary file is left");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
