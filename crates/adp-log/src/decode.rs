//! From a channel's schema and encoding to a decoder of its messages into [`Event`]s, and
//! the topic discovery rules.
//!
//! A channel is *bound* to a [`Role`] (actions, poses or decisions) when its schema is one
//! of the known types below, or when the caller names its topic. Known types:
//!
//! | role      | `json` (jsonschema)                                        | `cdr` (ros2msg)                                    |
//! |-----------|------------------------------------------------------------|----------------------------------------------------|
//! | actions   | `adp.ActionChunk`                                          | `std_msgs/msg/Float32MultiArray`, `Float64MultiArray` |
//! | poses     | `adp.EndEffectorPose`, `foxglove.PoseInFrame`, `foxglove.Pose` | `geometry_msgs/msg/PoseStamped`, `geometry_msgs/msg/Pose` |
//! | decisions | `adp.GateDecision`                                         | —                                                  |
//!
//! A field path (see [`crate::path`]) points the decoder at part of a message: for actions
//! an array of numbers (`ω × 7`, row-major) or a `MultiArray`-like message (with `layout`
//! and `data`); for poses a `Pose`-like message (`position` and optionally `orientation`),
//! a `Transform`-like one (`translation`, `rotation`), a `Point`-like one (`x`, `y`, `z`),
//! a message holding one of those (found under `pose` or `transform` first, then in the
//! other fields in order), or an array of 3 (position) or 7 (position then quaternion
//! `x, y, z, w`) numbers. Without a field path the message itself is searched that way, so
//! a channel named as the pose topic usually needs none.

use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::{Deserialize, Serialize};

use crate::cdr::{self, CdrPlan, CdrValues, Target};
use crate::error::Result;
use crate::event::{
    Action, ChunkEvent, DecisionEvent, Event, LoggedDecision, LoggedReason, LoggedState,
    LoggedThresholds, PoseEvent,
};
use crate::format::{
    self, ACTION_CHUNK_SCHEMA, END_EFFECTOR_POSE_SCHEMA, FOXGLOVE_POSE, FOXGLOVE_POSE_IN_FRAME,
    GATE_DECISION_SCHEMA,
};
use crate::path::FieldPath;
use crate::ros2msg::{MessageDefinition, MessageType};

/// Why one message could not be decoded. The reader counts these per channel and keeps the
/// first message of each channel's errors; the message itself is skipped.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct DecodeError(String);

impl DecodeError {
    pub(crate) fn new(message: impl Into<String>) -> Self {
        DecodeError(message.into())
    }

    /// The explanation.
    pub fn message(&self) -> &str {
        &self.0
    }
}

/// What a channel provides to replay.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Action chunks.
    Actions,
    /// Observed end-effector poses.
    Poses,
    /// Gate decisions made at run time.
    Decisions,
}

impl Role {
    /// `"actions"`, `"poses"` or `"decisions"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Actions => "actions",
            Role::Poses => "poses",
            Role::Decisions => "decisions",
        }
    }

    pub(crate) fn index(self) -> usize {
        match self {
            Role::Actions => 0,
            Role::Poses => 1,
            Role::Decisions => 2,
        }
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Frame and rotation names found in the log's action chunks (the first ones given).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChunkConventions {
    /// How the deltas compose (`body`, `world`, `decoupled`, ...), as logged.
    pub frame: Option<String>,
    /// The rotation parameterisation (`euler_xyz`, `axis_angle`, ...), as logged.
    pub rotation: Option<String>,
}

/// The per-role choices of the caller, parsed.
#[derive(Debug, Clone, Default)]
pub(crate) struct Overrides {
    pub topics: [Option<String>; 3],
    pub fields: [Option<FieldPath>; 3],
}

/// A channel's schema, as far as the decoders care.
pub(crate) struct SchemaRef<'a> {
    pub name: &'a str,
    pub encoding: &'a str,
    pub data: &'a [u8],
}

pub(crate) enum Binding {
    /// The channel provides `role` through `decoder`.
    Bound(Role, Decoder),
    /// The channel is a candidate for a role but cannot be read, for this reason.
    Unreadable(String),
    /// The channel is not a known type.
    Unknown(String),
}

fn known_role(schema: Option<&SchemaRef<'_>>, message_encoding: &str) -> Option<Role> {
    let schema = schema?;
    let name = schema.name;
    match message_encoding {
        "json" => match name {
            ACTION_CHUNK_SCHEMA => Some(Role::Actions),
            END_EFFECTOR_POSE_SCHEMA | FOXGLOVE_POSE_IN_FRAME | FOXGLOVE_POSE => Some(Role::Poses),
            GATE_DECISION_SCHEMA => Some(Role::Decisions),
            _ => None,
        },
        "cdr" => match ros_name(name).as_deref() {
            Some("std_msgs/Float32MultiArray" | "std_msgs/Float64MultiArray") => {
                Some(Role::Actions)
            }
            Some("geometry_msgs/PoseStamped" | "geometry_msgs/Pose") => Some(Role::Poses),
            _ => None,
        },
        _ => None,
    }
}

/// `pkg/msg/Type` → `pkg/Type`.
fn ros_name(name: &str) -> Option<String> {
    let parts: Vec<&str> = name.split('/').collect();
    match parts.as_slice() {
        [p, t] | [p, _, t] => Some(format!("{p}/{t}")),
        _ => None,
    }
}

/// Decides what a channel provides, given the caller's overrides.
pub(crate) fn bind(
    topic: &str,
    message_encoding: &str,
    schema: Option<&SchemaRef<'_>>,
    overrides: &Overrides,
) -> Binding {
    let forced = [Role::Actions, Role::Poses, Role::Decisions]
        .into_iter()
        .find(|r| overrides.topics[r.index()].as_deref() == Some(topic));
    let role = match forced.or_else(|| known_role(schema, message_encoding)) {
        Some(r) => r,
        None => return Binding::Unknown(unknown_reason(message_encoding, schema)),
    };
    if forced.is_none() {
        if let Some(t) = &overrides.topics[role.index()] {
            return Binding::Unreadable(format!("{role} are read from {t} (as asked)"));
        }
    }
    let field = overrides.fields[role.index()].as_ref();
    match make_decoder(role, message_encoding, schema, field) {
        Ok(d) => Binding::Bound(role, d),
        Err(e) => Binding::Unreadable(e),
    }
}

fn unknown_reason(message_encoding: &str, schema: Option<&SchemaRef<'_>>) -> String {
    let what = match schema {
        Some(s) if !s.name.is_empty() => format!("schema {:?}", s.name),
        _ => "no schema".to_string(),
    };
    let hint = match message_encoding {
        "json" | "cdr" => "",
        _ => " (replay reads json and cdr messages)",
    };
    format!(
        "{what} in {message_encoding:?} encoding is not a type replay knows{hint}; \
         name its topic as the actions or pose topic to use it"
    )
}

fn make_decoder(
    role: Role,
    message_encoding: &str,
    schema: Option<&SchemaRef<'_>>,
    field: Option<&FieldPath>,
) -> Result<Decoder, String> {
    match message_encoding {
        "json" => {
            if let Some(s) = schema {
                if s.name.starts_with("adp.") {
                    format::check_version(s.name, s.data)?;
                }
                if !s.name.is_empty() && !matches!(s.encoding, "jsonschema" | "") {
                    return Err(format!(
                        "JSON messages with a {:?} schema; expected jsonschema",
                        s.encoding
                    ));
                }
            }
            Ok(match (role, field) {
                (Role::Actions, Some(p)) => Decoder::JsonFieldChunk(p.clone()),
                (Role::Poses, Some(p)) => Decoder::JsonFieldPose(p.clone()),
                (Role::Actions, None) => Decoder::JsonChunk,
                (Role::Poses, None) => Decoder::JsonPose,
                (Role::Decisions, _) => Decoder::JsonDecision,
            })
        }
        "cdr" => {
            let Some(s) = schema else {
                return Err("CDR messages without a schema cannot be decoded".into());
            };
            if s.encoding != "ros2msg" {
                return Err(format!(
                    "CDR messages with a {:?} schema; replay reads ros2msg definitions",
                    s.encoding
                ));
            }
            if role == Role::Decisions {
                return Err("decisions are read from adp.GateDecision JSON messages only".into());
            }
            let text = std::str::from_utf8(s.data)
                .map_err(|_| "the message definition is not UTF-8 text".to_string())?;
            let def = MessageDefinition::parse(s.name, text).map_err(|e| e.to_string())?;
            let root = FieldPath::root();
            let path = field.unwrap_or(&root);
            let d = match role {
                Role::Actions => cdr_actions(&def, path),
                _ => cdr_poses(&def, path),
            }
            .map_err(|e| e.to_string())?;
            Ok(Decoder::Cdr(Box::new(d)))
        }
        other => Err(format!(
            "message encoding {other:?} is not supported (replay reads json and cdr)"
        )),
    }
}

/// A channel's message decoder.
pub(crate) enum Decoder {
    JsonChunk,
    JsonPose,
    JsonDecision,
    JsonFieldChunk(FieldPath),
    JsonFieldPose(FieldPath),
    Cdr(Box<CdrDecoder>),
}

pub(crate) struct CdrDecoder {
    plan: CdrPlan,
    vals: CdrValues,
    map: CdrMap,
}

enum CdrMap {
    /// sizes, strides, data_offset, data.
    MultiArray,
    /// data.
    Flat,
    /// x, y, z (, qx, qy, qz, qw).
    Pose { orientation: bool },
    /// one array: 3 or 7 numbers.
    Numbers,
}

fn cdr_actions(def: &MessageDefinition, path: &FieldPath) -> Result<CdrDecoder> {
    let text = path.to_string();
    let bad = |m: String| crate::Error::FieldPath {
        path: text.clone(),
        message: m,
    };
    let (requests, map) = match cdr::resolve(def, path)? {
        Target::Message(ty) => {
            let has_data = ty.field("data").is_some();
            let has_layout = ty.field("layout").is_some();
            match (has_data, has_layout) {
                (true, true) => (
                    vec![
                        path.join("layout.dim[*].size")?,
                        path.join("layout.dim[*].stride")?,
                        path.join("layout.data_offset")?,
                        path.join("data")?,
                    ],
                    CdrMap::MultiArray,
                ),
                (true, false) => (vec![path.join("data")?], CdrMap::Flat),
                _ => {
                    return Err(bad(format!(
                        "{} holds no `data` array; point the field at an array of numbers",
                        ty.name
                    )));
                }
            }
        }
        Target::Numbers(_) => (vec![path.clone()], CdrMap::Flat),
        Target::Messages(ty) => {
            return Err(bad(format!(
                "this is an array of {}; point the field at an array of numbers",
                ty.name
            )));
        }
        Target::Number | Target::Text => {
            return Err(bad("actions need an array of numbers".into()));
        }
    };
    Ok(CdrDecoder {
        plan: CdrPlan::compile(def, &requests)?,
        vals: CdrValues::new(),
        map,
    })
}

fn has_xyz(ty: &MessageType, names: &[&str]) -> bool {
    names.iter().all(|n| {
        ty.field(n).is_some_and(|f| {
            matches!(f.base, crate::ros2msg::BaseType::Primitive(_))
                && f.array == crate::ros2msg::ArrayKind::Single
        })
    })
}

fn message_field<'d>(
    def: &'d MessageDefinition,
    ty: &MessageType,
    name: &str,
) -> Option<&'d MessageType> {
    let f = ty.field(name)?;
    match (&f.base, f.array) {
        (crate::ros2msg::BaseType::Message(i), crate::ros2msg::ArrayKind::Single) => {
            def.types.get(*i)
        }
        _ => None,
    }
}

fn cdr_poses(def: &MessageDefinition, path: &FieldPath) -> Result<CdrDecoder> {
    let text = path.to_string();
    let bad = |m: String| crate::Error::FieldPath {
        path: text.clone(),
        message: m,
    };
    let (requests, map) = match cdr::resolve(def, path)? {
        Target::Message(ty) => pose_requests(def, ty, path, 0, &mut 0)?.ok_or_else(|| {
            bad(format!(
                "{} has no position (position/orientation, translation/rotation, or x/y/z)",
                ty.name
            ))
        })?,
        Target::Numbers(n) => {
            if n.is_some_and(|n| n != 3 && n < 7) {
                return Err(bad("a pose array holds 3 or 7 numbers".into()));
            }
            (vec![path.clone()], CdrMap::Numbers)
        }
        Target::Messages(ty) => {
            return Err(bad(format!(
                "this is an array of {}; pick one element, e.g. [0]",
                ty.name
            )));
        }
        Target::Number | Target::Text => {
            return Err(bad("a pose needs a message or an array of numbers".into()));
        }
    };
    Ok(CdrDecoder {
        plan: CdrPlan::compile(def, &requests)?,
        vals: CdrValues::new(),
        map,
    })
}

fn pose_requests(
    def: &MessageDefinition,
    ty: &MessageType,
    path: &FieldPath,
    depth: usize,
    visits: &mut usize,
) -> Result<Option<(Vec<FieldPath>, CdrMap)>> {
    // A bounded search: four levels down, a few thousand types looked at.
    *visits += 1;
    if depth > 4 || *visits > 4096 {
        return Ok(None);
    }
    for (pos_name, rot_name) in [("position", "orientation"), ("translation", "rotation")] {
        if let Some(p) = message_field(def, ty, pos_name) {
            if !has_xyz(p, &["x", "y", "z"]) {
                continue;
            }
            let mut req = vec![
                path.join(&format!("{pos_name}.x"))?,
                path.join(&format!("{pos_name}.y"))?,
                path.join(&format!("{pos_name}.z"))?,
            ];
            let orientation =
                message_field(def, ty, rot_name).is_some_and(|q| has_xyz(q, &["x", "y", "z", "w"]));
            if orientation {
                for c in ["x", "y", "z", "w"] {
                    req.push(path.join(&format!("{rot_name}.{c}"))?);
                }
            }
            return Ok(Some((req, CdrMap::Pose { orientation })));
        }
    }
    if has_xyz(ty, &["x", "y", "z"]) && ty.field("w").is_none() {
        let req = vec![path.join("x")?, path.join("y")?, path.join("z")?];
        return Ok(Some((req, CdrMap::Pose { orientation: false })));
    }
    // Look inside: `pose` and `transform` first, then every other single message field.
    let preferred = ["pose", "transform"];
    let names = preferred.iter().copied().chain(
        ty.fields
            .iter()
            .map(|f| f.name.as_str())
            .filter(|n| !preferred.contains(n)),
    );
    for inner in names {
        if let Some(t) = message_field(def, ty, inner) {
            if let Some(found) = pose_requests(def, t, &path.join(inner)?, depth + 1, visits)? {
                return Ok(Some(found));
            }
        }
    }
    Ok(None)
}

/// Rows of 7 from a `MultiArray` layout (SPEC: ω × 7 from `layout.dim` when present, else
/// length / 7; `layout.data_offset` honoured; the row step is the last dimension's stride
/// when it is at least 7).
pub(crate) fn rows_from_layout(
    sizes: &[f64],
    strides: &[f64],
    data_offset: f64,
    data: &[f64],
) -> Result<Vec<Action>, DecodeError> {
    let as_index = |v: f64, what: &str| -> Result<usize, DecodeError> {
        if v >= 0.0 && v.fract() == 0.0 && v <= data.len() as f64 * 8.0 + 8.0 {
            Ok(v as usize)
        } else {
            Err(DecodeError::new(format!(
                "layout {what} {v} is not a valid count"
            )))
        }
    };
    let offset = as_index(data_offset, "data_offset")?;
    let avail = data.len().checked_sub(offset).ok_or_else(|| {
        DecodeError::new(format!(
            "layout data_offset {offset} is past the {} values of data",
            data.len()
        ))
    })?;
    let first = sizes.iter().position(|&s| s != 1.0).unwrap_or(sizes.len());
    let (rows, step) = match &sizes[first..] {
        [] if sizes.is_empty() => whole_rows(avail)?,
        [] => {
            return Err(DecodeError::new(
                "layout holds a single value; actions are omega x 7",
            ));
        }
        [n] => {
            let n = as_index(*n, "size")?;
            if n % 7 != 0 {
                return Err(DecodeError::new(format!(
                    "layout has one dimension of {n}, not a multiple of 7"
                )));
            }
            (n / 7, 7)
        }
        [r, c] => {
            let (r, c) = (as_index(*r, "size")?, as_index(*c, "size")?);
            if c != 7 {
                return Err(DecodeError::new(format!(
                    "layout is {r} x {c}; actions are omega x 7"
                )));
            }
            let stride = match strides.last() {
                Some(&s) => as_index(s, "stride")?,
                None => 7,
            };
            (r, stride.max(7))
        }
        _ => {
            return Err(DecodeError::new(format!(
                "layout has {} dimensions; actions are omega x 7",
                sizes.len()
            )));
        }
    };
    if rows == 0 {
        return Err(DecodeError::new("the chunk holds no actions"));
    }
    let need = (rows - 1)
        .checked_mul(step)
        .and_then(|v| v.checked_add(7))
        .unwrap_or(usize::MAX);
    if need > avail {
        return Err(DecodeError::new(format!(
            "layout needs {need} values after data_offset {offset}; data has {avail}"
        )));
    }
    let rest = &data[offset..];
    Ok((0..rows)
        .map(|i| {
            let mut a = [0.0; 7];
            if let Some(row) = rest.get(i * step..i * step + 7) {
                a.copy_from_slice(row);
            }
            a
        })
        .collect())
}

fn whole_rows(n: usize) -> Result<(usize, usize), DecodeError> {
    if n % 7 != 0 {
        return Err(DecodeError::new(format!(
            "{n} values is not a whole number of 7-value actions"
        )));
    }
    Ok((n / 7, 7))
}

fn pose_from_numbers(v: &[f64]) -> Result<([f64; 3], Option<[f64; 4]>), DecodeError> {
    match v {
        [x, y, z] => Ok(([*x, *y, *z], None)),
        [x, y, z, qx, qy, qz, qw, ..] => Ok(([*x, *y, *z], Some([*qx, *qy, *qz, *qw]))),
        _ => Err(DecodeError::new(format!(
            "a pose array holds 3 or 7 numbers, not {}",
            v.len()
        ))),
    }
}

impl CdrDecoder {
    fn decode(&mut self, log_time: u64, data: &[u8], role: Role) -> Result<Event, DecodeError> {
        self.plan.decode(data, &mut self.vals)?;
        let v = &self.vals;
        match (&self.map, role) {
            (CdrMap::MultiArray, _) => {
                let offset = v.get(2).first().copied().unwrap_or(0.0);
                let actions = rows_from_layout(v.get(0), v.get(1), offset, v.get(3))?;
                Ok(chunk(log_time, actions))
            }
            (CdrMap::Flat, _) => {
                let actions = rows_from_layout(&[], &[], 0.0, v.get(0))?;
                Ok(chunk(log_time, actions))
            }
            (CdrMap::Pose { orientation }, _) => {
                let one = |i: usize| v.get(i).first().copied().unwrap_or(f64::NAN);
                let position = [one(0), one(1), one(2)];
                let orientation = orientation.then(|| [one(3), one(4), one(5), one(6)]);
                Ok(pose(log_time, None, position, orientation))
            }
            (CdrMap::Numbers, _) => {
                let (position, orientation) = pose_from_numbers(v.get(0))?;
                Ok(pose(log_time, None, position, orientation))
            }
        }
    }
}

fn chunk(log_time: u64, actions: Vec<Action>) -> Event {
    Event::Chunk(ChunkEvent {
        log_time,
        index: None,
        actions,
    })
}

fn pose(
    log_time: u64,
    step: Option<u64>,
    position: [f64; 3],
    orientation: Option<[f64; 4]>,
) -> Event {
    Event::Pose(PoseEvent {
        log_time,
        step,
        position,
        orientation,
    })
}

impl Decoder {
    /// Decodes one message of a channel bound to `role`.
    pub(crate) fn decode(
        &mut self,
        role: Role,
        log_time: u64,
        data: &[u8],
        conventions: &mut ChunkConventions,
        conventions_done: &mut bool,
    ) -> Result<Event, DecodeError> {
        match self {
            Decoder::JsonChunk => {
                let (index, omega, actions) =
                    match crate::fastjson::chunk(data, conventions, *conventions_done) {
                        Some(parts) => parts,
                        None => serde_chunk(data, conventions, *conventions_done)?,
                    };
                if !*conventions_done {
                    *conventions_done =
                        conventions.frame.is_some() && conventions.rotation.is_some();
                }
                if actions.is_empty() {
                    return Err(DecodeError::new("the chunk holds no actions"));
                }
                if let Some(w) = omega {
                    if w != actions.len() as u64 {
                        return Err(DecodeError::new(format!(
                            "omega is {w} but the chunk holds {} actions",
                            actions.len()
                        )));
                    }
                }
                Ok(Event::Chunk(ChunkEvent {
                    log_time,
                    index,
                    actions,
                }))
            }
            Decoder::JsonPose => {
                let (step, position, orientation) = match crate::fastjson::pose(data) {
                    Some(parts) => parts,
                    None => serde_pose(data)?,
                };
                Ok(pose(log_time, step, position, orientation))
            }
            Decoder::JsonDecision => {
                let m: JsonDecision = json(data)?;
                let closed_window = m.closed_window.unwrap_or(m.window.saturating_sub(1));
                Ok(Event::Decision(DecisionEvent {
                    log_time,
                    decision: LoggedDecision {
                        window: m.window,
                        closed_window,
                        state: m.state,
                        reason: m.reason,
                        delta: m.delta,
                        thresholds: m.thresholds.unwrap_or_default(),
                        raw: m.raw,
                        streak: m.streak,
                    },
                }))
            }
            Decoder::JsonFieldChunk(path) => {
                let value = json_value(data)?;
                let target = navigate(&value, path)?;
                Ok(chunk(log_time, json_actions(target)?))
            }
            Decoder::JsonFieldPose(path) => {
                let value = json_value(data)?;
                let target = navigate(&value, path)?;
                let (position, orientation) = json_pose(target, 0)?;
                Ok(pose(log_time, None, position, orientation))
            }
            Decoder::Cdr(d) => d.decode(log_time, data, role),
        }
    }
}

type ChunkParts = (Option<u64>, Option<u64>, Vec<Action>);
type PoseParts3 = (Option<u64>, [f64; 3], Option<[f64; 4]>);

/// The `serde` path of an action chunk (see [`crate::fastjson`] for the fast one).
fn serde_chunk(
    data: &[u8],
    conventions: &mut ChunkConventions,
    conventions_done: bool,
) -> Result<ChunkParts, DecodeError> {
    if conventions_done {
        let m: JsonChunk = json(data)?;
        return Ok((m.index, m.omega, m.actions.0));
    }
    let m: JsonChunkNamed = json(data)?;
    if conventions.frame.is_none() {
        conventions.frame = m.frame;
    }
    if conventions.rotation.is_none() {
        conventions.rotation = m.rotation;
    }
    Ok((m.index, m.omega, m.actions.0))
}

/// The `serde` path of a pose.
fn serde_pose(data: &[u8]) -> Result<PoseParts3, DecodeError> {
    let m: JsonPose = json(data)?;
    let (position, orientation) = match (m.pose, m.position) {
        (Some(p), _) => (p.position, p.orientation.or(m.orientation)),
        (None, Some(position)) => (position, m.orientation),
        (None, None) => return Err(DecodeError::new("no pose.position or position")),
    };
    Ok((m.step, position.xyz(), orientation.map(|q| q.xyzw())))
}

fn json<'a, T: Deserialize<'a>>(data: &'a [u8]) -> Result<T, DecodeError> {
    serde_json::from_slice(data).map_err(|e| DecodeError::new(format!("JSON: {e}")))
}

/// `Option<f64>` where null (a non-finite value as JSON writes it) reads as NaN.
fn nan_if_none(v: Option<f64>) -> f64 {
    v.unwrap_or(f64::NAN)
}

/// The actions of a chunk: an array of 7-number arrays, `null` read as NaN.
struct Actions(Vec<Action>);

struct Row(Action);

impl<'de> Deserialize<'de> for Row {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Row;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("an array of 7 numbers")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Row, A::Error> {
                let mut a = [0.0; 7];
                for (i, slot) in a.iter_mut().enumerate() {
                    match seq.next_element::<Option<f64>>()? {
                        Some(v) => *slot = nan_if_none(v),
                        None => return Err(de::Error::invalid_length(i, &self)),
                    }
                }
                if seq.next_element::<de::IgnoredAny>()?.is_some() {
                    return Err(de::Error::invalid_length(8, &self));
                }
                Ok(Row(a))
            }
        }
        d.deserialize_seq(V)
    }
}

impl<'de> Deserialize<'de> for Actions {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Actions;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("an array of actions")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Actions, A::Error> {
                let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(8).min(4096));
                while let Some(Row(r)) = seq.next_element()? {
                    out.push(r);
                }
                Ok(Actions(out))
            }
        }
        d.deserialize_seq(V)
    }
}

#[derive(Deserialize)]
struct JsonChunk {
    #[serde(default)]
    index: Option<u64>,
    #[serde(default)]
    omega: Option<u64>,
    actions: Actions,
}

#[derive(Deserialize)]
struct JsonChunkNamed {
    #[serde(default)]
    index: Option<u64>,
    #[serde(default)]
    omega: Option<u64>,
    actions: Actions,
    #[serde(default)]
    frame: Option<String>,
    #[serde(default)]
    rotation: Option<String>,
}

#[derive(Deserialize)]
struct Vec3 {
    x: Option<f64>,
    y: Option<f64>,
    z: Option<f64>,
}

impl Vec3 {
    fn xyz(&self) -> [f64; 3] {
        [
            nan_if_none(self.x),
            nan_if_none(self.y),
            nan_if_none(self.z),
        ]
    }
}

#[derive(Deserialize)]
struct Quat {
    x: Option<f64>,
    y: Option<f64>,
    z: Option<f64>,
    w: Option<f64>,
}

impl Quat {
    fn xyzw(&self) -> [f64; 4] {
        [
            nan_if_none(self.x),
            nan_if_none(self.y),
            nan_if_none(self.z),
            nan_if_none(self.w),
        ]
    }
}

#[derive(Deserialize)]
struct JsonPoseBody {
    position: Vec3,
    #[serde(default)]
    orientation: Option<Quat>,
}

#[derive(Deserialize)]
struct JsonPose {
    #[serde(default)]
    step: Option<u64>,
    #[serde(default)]
    pose: Option<JsonPoseBody>,
    #[serde(default)]
    position: Option<Vec3>,
    #[serde(default)]
    orientation: Option<Quat>,
}

#[derive(Deserialize)]
struct JsonDecision {
    window: u64,
    #[serde(default)]
    closed_window: Option<u64>,
    state: LoggedState,
    reason: LoggedReason,
    #[serde(default)]
    delta: Option<f64>,
    #[serde(default)]
    thresholds: Option<LoggedThresholds>,
    #[serde(default)]
    raw: Option<LoggedState>,
    #[serde(default)]
    streak: Option<u32>,
}

fn json_value(data: &[u8]) -> Result<serde_json::Value, DecodeError> {
    json(data)
}

fn navigate<'v>(
    value: &'v serde_json::Value,
    path: &FieldPath,
) -> Result<&'v serde_json::Value, DecodeError> {
    let mut v = value;
    for seg in &path.segments {
        v = v.get(&seg.name).ok_or_else(|| {
            DecodeError::new(format!("field {path}: no {:?} in the message", seg.name))
        })?;
        if let Some(crate::path::Index::At(k)) = seg.index {
            v = v.get(k).ok_or_else(|| {
                DecodeError::new(format!("field {path}: no element {k} of {:?}", seg.name))
            })?;
        }
    }
    Ok(v)
}

fn json_number(v: &serde_json::Value) -> Result<f64, DecodeError> {
    match v {
        serde_json::Value::Null => Ok(f64::NAN),
        serde_json::Value::Number(n) => n
            .as_f64()
            .ok_or_else(|| DecodeError::new("a number out of range")),
        other => Err(DecodeError::new(format!(
            "expected a number, found {other}"
        ))),
    }
}

fn flatten_numbers(
    v: &serde_json::Value,
    out: &mut Vec<f64>,
    depth: usize,
) -> Result<(), DecodeError> {
    match v {
        serde_json::Value::Array(items) if depth < 4 => {
            for item in items {
                flatten_numbers(item, out, depth + 1)?;
            }
            Ok(())
        }
        other => {
            out.push(json_number(other)?);
            Ok(())
        }
    }
}

fn json_actions(v: &serde_json::Value) -> Result<Vec<Action>, DecodeError> {
    let mut data = Vec::new();
    if let Some(obj) = v.as_object() {
        let Some(d) = obj.get("data") else {
            return Err(DecodeError::new(
                "actions need an array of numbers or a message with `data`",
            ));
        };
        flatten_numbers(d, &mut data, 0)?;
        let mut sizes = Vec::new();
        let mut strides = Vec::new();
        let mut offset = 0.0;
        if let Some(layout) = obj.get("layout") {
            if let Some(dims) = layout.get("dim").and_then(|d| d.as_array()) {
                for d in dims {
                    sizes.push(d.get("size").map(json_number).transpose()?.unwrap_or(0.0));
                    strides.push(d.get("stride").map(json_number).transpose()?.unwrap_or(0.0));
                }
            }
            if let Some(o) = layout.get("data_offset") {
                offset = json_number(o)?;
            }
        }
        return rows_from_layout(&sizes, &strides, offset, &data);
    }
    flatten_numbers(v, &mut data, 0)?;
    rows_from_layout(&[], &[], 0.0, &data)
}

fn json_xyz(v: &serde_json::Value, keys: &[&str]) -> Option<Result<Vec<f64>, DecodeError>> {
    let obj = v.as_object()?;
    if !keys.iter().all(|k| obj.contains_key(*k)) {
        return None;
    }
    Some(keys.iter().map(|k| json_number(&obj[*k])).collect())
}

type PoseParts = ([f64; 3], Option<[f64; 4]>);

fn json_pose(v: &serde_json::Value, depth: usize) -> Result<PoseParts, DecodeError> {
    if let Some(items) = v.as_array() {
        let mut nums = Vec::with_capacity(items.len());
        flatten_numbers(v, &mut nums, 0)?;
        return pose_from_numbers(&nums);
    }
    let obj = v
        .as_object()
        .ok_or_else(|| DecodeError::new("a pose needs an object or an array of numbers"))?;
    for (pos, rot) in [("position", "orientation"), ("translation", "rotation")] {
        if let Some(p) = obj.get(pos) {
            let p = json_xyz(p, &["x", "y", "z"])
                .ok_or_else(|| DecodeError::new(format!("{pos} needs x, y and z")))??;
            let q = match obj.get(rot) {
                Some(q) if !q.is_null() => Some(
                    json_xyz(q, &["x", "y", "z", "w"])
                        .ok_or_else(|| DecodeError::new(format!("{rot} needs x, y, z and w")))??,
                ),
                _ => None,
            };
            return Ok(([p[0], p[1], p[2]], q.map(|q| [q[0], q[1], q[2], q[3]])));
        }
    }
    if !obj.contains_key("w") {
        if let Some(p) = json_xyz(v, &["x", "y", "z"]) {
            let p = p?;
            return Ok(([p[0], p[1], p[2]], None));
        }
    }
    if depth < 4 {
        for inner in ["pose", "transform"] {
            if let Some(i) = obj.get(inner) {
                return json_pose(i, depth + 1);
            }
        }
    }
    Err(DecodeError::new(
        "no position (position/orientation, translation/rotation, or x/y/z)",
    ))
}

/// The serde path of a pose, for timing tests.
#[cfg(test)]
pub(crate) fn tests_serde_pose(data: &[u8]) -> PoseParts3 {
    serde_pose(data).unwrap_or((None, [0.0; 3], None))
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            self.0
        }
        fn below(&mut self, n: u64) -> u64 {
            self.next() % n
        }
        fn pick<'a>(&mut self, xs: &[&'a str]) -> &'a str {
            xs[self.below(xs.len() as u64) as usize]
        }
    }

    fn number(r: &mut Rng) -> String {
        match r.below(12) {
            0 => "null".into(),
            1 => r
                .pick(&[
                    "0", "-0", "1e400", "1.", "+1", "01", "\"1\"", "true", "1e-400",
                ])
                .into(),
            2 => format!("{}", r.next() as i64),
            3 => format!("{}e{}", r.below(1000), r.below(40) as i64 - 20),
            4 => format!("0.{:019}{}", r.next(), r.below(10)),
            _ => format!("{:?}", f64::from_bits(r.next() >> 2) * 1e-300),
        }
    }

    fn ws(r: &mut Rng) -> &'static str {
        ["", "", " ", "\n\t ", "\r\n"][r.below(5) as usize]
    }

    fn object(fields: Vec<(String, String)>, r: &mut Rng) -> String {
        let mut fields = fields;
        // shuffle, drop, duplicate, add unknown keys
        for i in (1..fields.len()).rev() {
            let j = r.below(i as u64 + 1) as usize;
            fields.swap(i, j);
        }
        if r.below(6) == 0 && !fields.is_empty() {
            fields.remove(0);
        }
        if r.below(10) == 0 && !fields.is_empty() {
            let d = fields[0].clone();
            fields.push(d);
        }
        if r.below(4) == 0 {
            let k = r.pick(&["\"extra\"", "\"ex\\u0074ra\"", "\"é\"", "\"timestamp\""]);
            let v = r.pick(&[
                "{\"sec\":1,\"nsec\":[1,{\"a\":null}]}",
                "\"a\\\"b\"",
                "[]",
                "-1.5e3",
                "false",
                "\"é\"",
            ]);
            fields.push((k.into(), v.into()));
        }
        let body: Vec<String> = fields
            .into_iter()
            .map(|(k, v)| format!("{}{k}{}:{}{v}{}", ws(r), ws(r), ws(r), ws(r)))
            .collect();
        format!("{{{}}}", body.join(","))
    }

    fn vec3(r: &mut Rng, w: bool) -> String {
        let mut f = vec![
            ("\"x\"".into(), number(r)),
            ("\"y\"".into(), number(r)),
            ("\"z\"".into(), number(r)),
        ];
        if w {
            f.push(("\"w\"".into(), number(r)));
        }
        if r.below(12) == 0 {
            return "null".into();
        }
        object(f, r)
    }

    fn pose_text(r: &mut Rng) -> String {
        let body = object(
            vec![
                ("\"position\"".into(), vec3(r, false)),
                ("\"orientation\"".into(), vec3(r, true)),
            ],
            r,
        );
        let step = match r.below(5) {
            0 => "null".to_string(),
            1 => r.pick(&["1.5", "-1", "18446744073709551616", "7"]).into(),
            _ => r.below(1000).to_string(),
        };
        let body = if r.below(10) == 0 {
            "null".into()
        } else {
            body
        };
        object(
            vec![
                (
                    "\"frame_id\"".into(),
                    r.pick(&["\"world\"", "\"w\\\"x\"", "1"]).into(),
                ),
                ("\"step\"".into(), step),
                ("\"pose\"".into(), body),
                ("\"position\"".into(), vec3(r, false)),
                ("\"orientation\"".into(), vec3(r, true)),
            ],
            r,
        )
    }

    fn chunk_text(r: &mut Rng) -> String {
        let rows: Vec<String> = (0..r.below(4))
            .map(|_| {
                let n = if r.below(10) == 0 { 6 } else { 7 };
                let v: Vec<String> = (0..n).map(|_| number(r)).collect();
                format!("[{}]", v.join(","))
            })
            .collect();
        object(
            vec![
                (
                    "\"index\"".into(),
                    r.pick(&["1", "null", "2.0", "-3", "5"]).into(),
                ),
                ("\"omega\"".into(), r.pick(&["1", "2", "null"]).into()),
                ("\"actions\"".into(), format!("[{}]", rows.join(","))),
                (
                    "\"frame\"".into(),
                    r.pick(&["\"body\"", "null", "3", "\"b\\u00e9\""]).into(),
                ),
                (
                    "\"rotation\"".into(),
                    r.pick(&["\"euler_xyz\"", "null"]).into(),
                ),
            ],
            r,
        )
    }

    fn mutate(r: &mut Rng, s: String) -> Vec<u8> {
        let mut b = s.into_bytes();
        if r.below(5) == 0 && !b.is_empty() {
            let i = r.below(b.len() as u64) as usize;
            b[i] = r
                .pick(&["\"", "{", "}", ",", ":", "\\", "0", "e", "\u{0}", "x"])
                .as_bytes()[0];
        }
        b
    }

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// Wherever the fast path decodes a message, the serde path decodes it the same.
    #[test]
    fn fast_json_agrees_with_serde() {
        let mut r = Rng(0x5eed);
        let (mut fast_poses, mut fast_chunks) = (0, 0);
        for _ in 0..20_000 {
            let t = pose_text(&mut r);
            let text = mutate(&mut r, t);
            if let Some((step, p, q)) = crate::fastjson::pose(&text) {
                fast_poses += 1;
                let (s2, p2, q2) = serde_pose(&text).unwrap_or_else(|e| {
                    panic!("serde refused {}: {e}", String::from_utf8_lossy(&text))
                });
                assert_eq!(step, s2);
                assert_eq!(bits(&p), bits(&p2), "{}", String::from_utf8_lossy(&text));
                assert_eq!(q.map(|q| bits(&q)), q2.map(|q| bits(&q)));
            }
            for done in [false, true] {
                let t = chunk_text(&mut r);
                let text = mutate(&mut r, t);
                let mut c1 = ChunkConventions::default();
                if let Some((i, w, a)) = crate::fastjson::chunk(&text, &mut c1, done) {
                    fast_chunks += 1;
                    let mut c2 = ChunkConventions::default();
                    let (i2, w2, a2) = serde_chunk(&text, &mut c2, done).unwrap_or_else(|e| {
                        panic!("serde refused {}: {e}", String::from_utf8_lossy(&text))
                    });
                    assert_eq!((i, w), (i2, w2));
                    let flat = |a: &[Action]| bits(&a.concat());
                    assert_eq!(flat(&a), flat(&a2), "{}", String::from_utf8_lossy(&text));
                    assert_eq!(c1, c2, "{}", String::from_utf8_lossy(&text));
                }
            }
        }
        // The fast path takes most well-formed messages.
        assert!(fast_poses > 1_500, "{fast_poses}");
        assert!(fast_chunks > 1_500, "{fast_chunks}");
    }
}
