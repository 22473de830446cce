//! Output files (`--plot`, `--write`, `--report`): never an input, never the same file
//! twice, and written whole or not at all.
//!
//! - [`check`] compares every output with every input (the logs, the config file) and
//!   with the other outputs: by device and inode when the file exists (so a hard link
//!   or a symbolic link to an input is caught, which comparing paths misses), else by
//!   its canonical folder and name.
//! - [`Pending`] writes to a temporary file in the target's folder and renames it into
//!   place on [`Pending::commit`]: a run that fails half-way leaves the target as it
//!   was and no temporary file behind.
//! - [`write`], [`write_reports`] and [`write_copy`] write the figure, the reports and
//!   the annotated copy of a log through it.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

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

/// Where a file that may not exist yet would be: its folder, canonical, and its name.
fn destination(path: &Path) -> Option<PathBuf> {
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
/// folders.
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
        if out.path.is_dir() {
            bail!("{} {}: is a folder", out.flag, out.path.display());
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

/// A file being written: a temporary file next to its target, renamed into place by
/// [`Pending::commit`] and removed if dropped before.
#[derive(Debug)]
pub struct Pending {
    temp: PathBuf,
    target: PathBuf,
    file: Option<BufWriter<File>>,
}

/// Distinguishes the temporary files of one process.
static COUNTER: AtomicU64 = AtomicU64::new(0);

impl Pending {
    /// Starts writing `target` (through a new temporary file in its folder).
    ///
    /// # Errors
    /// When the folder cannot hold a new file.
    pub fn create(target: &Path) -> Result<Self> {
        let name = target
            .file_name()
            .with_context(|| format!("{}: not a file name", target.display()))?;
        let folder = match target.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let temp = folder.join(format!(
            ".{}.{}-{n}.tmp",
            name.to_string_lossy(),
            std::process::id()
        ));
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&temp)
            .with_context(|| format!("cannot create {}", temp.display()))?;
        Ok(Pending {
            temp,
            target: target.to_path_buf(),
            file: Some(BufWriter::new(file)),
        })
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

    /// Flushes the contents to disk and renames the file into place.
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
        if let Some(f) = file {
            let f = f
                .into_inner()
                .map_err(|e| e.into_error())
                .with_context(|| format!("cannot write {}", self.temp.display()))?;
            f.sync_all()
                .with_context(|| format!("cannot write {}", self.temp.display()))?;
        }
        std::fs::rename(&self.temp, &self.target)
            .with_context(|| format!("cannot write {}", self.target.display()))?;
        self.temp = PathBuf::new();
        Ok(())
    }
}

impl Drop for Pending {
    fn drop(&mut self) {
        drop(self.file.take());
        if !self.temp.as_os_str().is_empty() {
            let _ = std::fs::remove_file(&self.temp);
        }
    }
}

/// Writes `bytes` to `target` whole, or leaves it as it was.
///
/// # Errors
/// As [`Pending::create`] and [`Pending::commit`].
pub fn write(target: &Path, bytes: &[u8]) -> Result<()> {
    let mut pending = Pending::create(target)?;
    pending
        .writer()
        .write_all(bytes)
        .with_context(|| format!("cannot write {}", target.display()))?;
    pending.commit()
}

/// Writes `--report FILE`: one JSON object per input file, in the order given.
///
/// # Errors
/// As [`Pending::create`] and [`Pending::commit`].
pub fn write_reports(path: &Path, reports: &[EpisodeReport]) -> Result<()> {
    let mut pending = Pending::create(path)?;
    for r in reports {
        serde_json::to_writer(pending.writer(), r)?;
        pending.writer().write_all(b"\n")?;
    }
    pending.commit()
}

/// Writes `--write OUT.mcap`: the input log plus the replayed `decisions`, and says so on
/// stderr.
///
/// # Errors
/// When the input cannot be read or the output written (the target is left as it was).
pub fn write_copy(input: &Path, output: &Path, decisions: Vec<DecisionEvent>) -> Result<()> {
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

    #[test]
    fn a_dropped_pending_file_leaves_the_target_alone() {
        let d = dir("pending");
        let target = d.join("out.svg");
        std::fs::write(&target, b"old").unwrap();
        {
            let mut p = Pending::create(&target).unwrap();
            p.writer().write_all(b"half").unwrap();
        }
        assert_eq!(std::fs::read(&target).unwrap(), b"old");
        write(&target, b"new").unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"new");
        let left: Vec<_> = std::fs::read_dir(&d).unwrap().collect();
        assert_eq!(left.len(), 1, "no temporary file is left");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
