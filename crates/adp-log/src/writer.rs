//! Writing logs in the project's own format: [`EpisodeWriter`] (see [`crate::copy`] for
//! copying any log and adding decision messages).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};

use crate::position::Positioned;
use std::path::Path;

use mcap::records::{self, MessageHeader};
use serde::Serialize;

use crate::error::{Error, Result};
use crate::event::{Action, LogMetadata, LoggedDecision};
use crate::format::{
    ACTION_CHUNK_JSONSCHEMA, ACTION_CHUNK_SCHEMA, ACTIONS_TOPIC, DECISION_TOPIC,
    END_EFFECTOR_POSE_JSONSCHEMA, END_EFFECTOR_POSE_SCHEMA, GATE_DECISION_JSONSCHEMA,
    GATE_DECISION_SCHEMA, METADATA_NAME, POSE_TOPIC,
};

/// How MCAP chunks are compressed: `lz4`, `zstd` or `none` (`Display`, `FromStr`).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    strum::Display,
    strum::EnumString,
    strum::IntoStaticStr,
    strum::VariantArray,
)]
#[strum(serialize_all = "lowercase")]
pub enum ChunkCompression {
    /// LZ4 frames.
    Lz4,
    /// Zstandard (the default): the smallest files, and as fast to read back as LZ4 in this
    /// crate's measurements, because there are fewer bytes to move.
    #[default]
    Zstd,
    /// No compression.
    None,
}

impl ChunkCompression {
    fn to_mcap(self) -> Option<mcap::Compression> {
        match self {
            ChunkCompression::None => None,
            ChunkCompression::Lz4 => Some(mcap::Compression::Lz4),
            ChunkCompression::Zstd => Some(mcap::Compression::Zstd),
        }
    }
}

/// Options of [`EpisodeWriter`].
#[derive(Debug, Clone)]
pub struct WriterOptions {
    /// Chunk compression (default [`ChunkCompression::Zstd`]).
    pub compression: ChunkCompression,
    /// Target uncompressed size of an MCAP chunk in bytes (default 1 MiB). A chunk also ends
    /// at every [`EpisodeWriter::flush`].
    pub chunk_size: u64,
    /// Topic of action chunks (default `/adp/actions`).
    pub actions_topic: String,
    /// Topic of poses (default `/adp/ee_pose`).
    pub pose_topic: String,
    /// Topic of decisions (default `/adp/decision`).
    pub decision_topic: String,
    /// `frame_id` written with each pose (default `world`).
    pub frame_id: String,
    /// Frame name written with each chunk (how its deltas compose), if any.
    pub chunk_frame: Option<String>,
    /// Rotation parameterisation written with each chunk, if any.
    pub chunk_rotation: Option<String>,
}

impl Default for WriterOptions {
    fn default() -> Self {
        WriterOptions {
            compression: ChunkCompression::default(),
            chunk_size: 1 << 20,
            actions_topic: ACTIONS_TOPIC.into(),
            pose_topic: POSE_TOPIC.into(),
            decision_topic: DECISION_TOPIC.into(),
            frame_id: "world".into(),
            chunk_frame: None,
            chunk_rotation: None,
        }
    }
}

impl WriterOptions {
    pub(crate) fn mcap(&self) -> Result<mcap::WriteOptions> {
        if self.chunk_size == 0 {
            return Err(Error::invalid("chunk_size", "must be positive"));
        }
        Ok(mcap::WriteOptions::new()
            .compression(self.compression.to_mcap())
            .chunk_size(Some(self.chunk_size))
            .compression_threads(0)
            .library(concat!("adp-log/", env!("CARGO_PKG_VERSION"))))
    }
}

#[derive(Serialize)]
struct ChunkOut<'a> {
    index: u64,
    omega: usize,
    actions: &'a [Action],
    #[serde(skip_serializing_if = "Option::is_none")]
    frame: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    rotation: Option<&'a str>,
}

#[derive(Serialize)]
struct Stamp {
    sec: u64,
    nsec: u64,
}

#[derive(Serialize)]
struct Xyz {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(Serialize)]
struct Xyzw {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(Serialize)]
struct PoseBody {
    position: Xyz,
    #[serde(skip_serializing_if = "Option::is_none")]
    orientation: Option<Xyzw>,
}

#[derive(Serialize)]
struct PoseOut<'a> {
    timestamp: Stamp,
    frame_id: &'a str,
    step: u64,
    pose: PoseBody,
}

/// Writes an episode in the project's format: a `json` channel each for action chunks,
/// poses and decisions, with their `jsonschema` schemas, and an `adp` metadata record.
///
/// Log times are nanoseconds and are the caller's: use one clock for every message.
/// The three channels are declared when the writer is created, so a reader knows them
/// before the first message. Call [`finish`](Self::finish) to write the summary and
/// footer; a writer dropped without it finishes the file on a best-effort basis.
///
/// ```
/// use adp_core::{Reason, State};
/// use adp_log::{EpisodeWriter, LogMetadata, LoggedDecision};
/// let mut w = EpisodeWriter::new(std::io::Cursor::new(Vec::new()))?;
/// w.write_metadata(&LogMetadata::new().with("preset", "official").with("omega", "8"))?;
/// w.write_pose(0, [0.4, 0.0, 0.2], Some([0.0, 0.0, 0.0, 1.0]))?;
/// let index = w.write_chunk(1_000, &[[0.01, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]; 8])?;
/// assert_eq!(index, 1);
/// w.write_decision(2_000, &LoggedDecision::new(1, State::Full, Reason::ColdStart))?;
/// w.flush()?; // everything so far survives a crash
/// let bytes = w.finish()?.into_inner();
/// assert!(bytes.starts_with(b"\x89MCAP0\r\n"));
/// # Ok::<(), adp_log::Error>(())
/// ```
pub struct EpisodeWriter<W: Write + Seek> {
    inner: Option<mcap::Writer<Positioned<W>>>,
    channels: [u16; 3],
    sequence: [u32; 3],
    next_chunk: u64,
    next_step: u64,
    buf: Vec<u8>,
    options: WriterOptions,
}

impl EpisodeWriter<BufWriter<File>> {
    /// Creates (or truncates) a log file with default options.
    pub fn create(path: impl AsRef<Path>) -> Result<Self> {
        Self::create_with(path, WriterOptions::default())
    }

    /// Creates (or truncates) a log file.
    pub fn create_with(path: impl AsRef<Path>, options: WriterOptions) -> Result<Self> {
        let path = path.as_ref();
        let file = File::create(path).map_err(|source| Error::Open {
            path: path.to_path_buf(),
            source,
        })?;
        Self::with_options(BufWriter::new(file), options)
    }
}

impl<W: Write + Seek> EpisodeWriter<W> {
    /// Writes to any seekable stream with default options.
    pub fn new(out: W) -> Result<Self> {
        Self::with_options(out, WriterOptions::default())
    }

    /// Writes to any seekable stream.
    pub fn with_options(out: W, options: WriterOptions) -> Result<Self> {
        let mut w = options.mcap()?.create(Positioned::new(out)?)?;
        let no_meta = BTreeMap::new();
        let mut channel = |schema: &str, text: &str, topic: &str| -> Result<u16> {
            let id = w.add_schema(schema, "jsonschema", text.as_bytes())?;
            Ok(w.add_channel(id, topic, "json", &no_meta)?)
        };
        let channels = [
            channel(
                ACTION_CHUNK_SCHEMA,
                ACTION_CHUNK_JSONSCHEMA,
                &options.actions_topic,
            )?,
            channel(
                END_EFFECTOR_POSE_SCHEMA,
                END_EFFECTOR_POSE_JSONSCHEMA,
                &options.pose_topic,
            )?,
            channel(
                GATE_DECISION_SCHEMA,
                &GATE_DECISION_JSONSCHEMA,
                &options.decision_topic,
            )?,
        ];
        Ok(EpisodeWriter {
            inner: Some(w),
            channels,
            sequence: [0; 3],
            next_chunk: 1,
            next_step: 0,
            buf: Vec::with_capacity(1024),
            options,
        })
    }

    fn writer(&mut self) -> Result<&mut mcap::Writer<Positioned<W>>> {
        self.inner.as_mut().ok_or(Error::Closed("already finished"))
    }

    fn emit(&mut self, which: usize, log_time_ns: u64) -> Result<()> {
        let header = MessageHeader {
            channel_id: self.channels[which],
            sequence: self.sequence[which],
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.sequence[which] = self.sequence[which].wrapping_add(1);
        let w = self
            .inner
            .as_mut()
            .ok_or(Error::Closed("already finished"))?;
        w.write_to_known_channel(&header, &self.buf)?;
        Ok(())
    }

    /// Writes an action chunk and returns the chunk number it was given (1, 2, ...).
    /// `actions` holds ω ≥ 1 actions `[Δx, Δy, Δz, Δφ, Δθ, Δψ, g]`; non-finite values are
    /// written as JSON `null` and read back as NaN.
    pub fn write_chunk(&mut self, log_time_ns: u64, actions: &[Action]) -> Result<u64> {
        let index = self.next_chunk;
        self.write_chunk_numbered(log_time_ns, index, actions)?;
        Ok(index)
    }

    /// [`write_chunk`](Self::write_chunk) from a flat row-major `ω × 7` slice.
    pub fn write_chunk_flat(&mut self, log_time_ns: u64, actions: &[f64]) -> Result<u64> {
        if actions.len() % 7 != 0 {
            return Err(Error::invalid(
                "actions",
                format!(
                    "{} values is not a whole number of 7-value actions",
                    actions.len()
                ),
            ));
        }
        let rows: Vec<Action> = actions
            .chunks_exact(7)
            .map(|r| {
                let mut a = [0.0; 7];
                a.copy_from_slice(r);
                a
            })
            .collect();
        self.write_chunk(log_time_ns, &rows)
    }

    /// Writes an action chunk with an explicit chunk number; later automatic numbers
    /// continue from it.
    pub fn write_chunk_numbered(
        &mut self,
        log_time_ns: u64,
        index: u64,
        actions: &[Action],
    ) -> Result<()> {
        if actions.is_empty() {
            return Err(Error::invalid(
                "actions",
                "a chunk holds at least one action",
            ));
        }
        if index == 0 {
            return Err(Error::invalid("index", "chunk numbers start at 1"));
        }
        self.buf.clear();
        serde_json::to_writer(
            &mut self.buf,
            &ChunkOut {
                index,
                omega: actions.len(),
                actions,
                frame: self.options.chunk_frame.as_deref(),
                rotation: self.options.chunk_rotation.as_deref(),
            },
        )?;
        self.emit(0, log_time_ns)?;
        self.next_chunk = index.saturating_add(1);
        Ok(())
    }

    /// Writes an observed end-effector pose (position in metres, orientation quaternion
    /// `[x, y, z, w]` if observed) and returns its step counter: 0 for the first pose (the
    /// episode's start), then 1, 2, ... after each executed action.
    pub fn write_pose(
        &mut self,
        log_time_ns: u64,
        position: [f64; 3],
        orientation: Option<[f64; 4]>,
    ) -> Result<u64> {
        let step = self.next_step;
        self.write_pose_step(log_time_ns, step, position, orientation)?;
        Ok(step)
    }

    /// Writes a pose with an explicit step counter; later automatic counters continue
    /// from it.
    pub fn write_pose_step(
        &mut self,
        log_time_ns: u64,
        step: u64,
        position: [f64; 3],
        orientation: Option<[f64; 4]>,
    ) -> Result<()> {
        self.buf.clear();
        let [x, y, z] = position;
        serde_json::to_writer(
            &mut self.buf,
            &PoseOut {
                timestamp: Stamp {
                    sec: log_time_ns / 1_000_000_000,
                    nsec: log_time_ns % 1_000_000_000,
                },
                frame_id: &self.options.frame_id,
                step,
                pose: PoseBody {
                    position: Xyz { x, y, z },
                    orientation: orientation.map(|[x, y, z, w]| Xyzw { x, y, z, w }),
                },
            },
        )?;
        self.emit(1, log_time_ns)?;
        self.next_step = step.saturating_add(1);
        Ok(())
    }

    /// Writes a gate decision.
    pub fn write_decision(&mut self, log_time_ns: u64, decision: &LoggedDecision) -> Result<()> {
        if decision.window == 0 {
            return Err(Error::invalid("decision", "windows are numbered from 1"));
        }
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, decision)?;
        self.emit(2, log_time_ns)
    }

    /// Writes an `adp` metadata record. The format version is filled in when `metadata`
    /// has none; several records merge, later keys winning.
    pub fn write_metadata(&mut self, metadata: &LogMetadata) -> Result<()> {
        let mut map = metadata.to_map();
        map.entry(LogMetadata::FORMAT_VERSION_KEY.into())
            .or_insert_with(|| crate::format::FORMAT_VERSION.to_string());
        self.writer()?.write_metadata(&records::Metadata {
            name: METADATA_NAME.into(),
            metadata: map,
        })?;
        Ok(())
    }

    /// Ends the current MCAP chunk and flushes the stream: a crash after this loses
    /// nothing written before it (the reader reports the rest as an early end).
    pub fn flush(&mut self) -> Result<()> {
        self.writer()?.flush()?;
        Ok(())
    }

    /// Writes the summary and footer, and returns the stream.
    pub fn finish(mut self) -> Result<W> {
        let mut w = self.inner.take().ok_or(Error::Closed("already finished"))?;
        w.finish()?;
        let mut out = w.into_inner().into_inner();
        out.flush()?;
        Ok(out)
    }
}
