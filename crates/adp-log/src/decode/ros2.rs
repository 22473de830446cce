//! ROS 2 channels: a CDR plan (see [`cdr`](super::cdr)) compiled from the channel's `ros2msg`
//! definition for the fields a role needs, and the mapping of the decoded numbers onto a
//! chunk (`MultiArray` layout or a flat array) or a pose (`Pose`-like message, or 3 or 7
//! numbers).

use super::cdr::{self, CdrPlan, CdrValues, Target};
use super::layout::{pose_from_numbers, rows_from_layout};
use crate::error::{DecodeError, Error, Result};
use crate::event::{ChunkEvent, Event, PoseEvent};
use crate::path::FieldPath;
use crate::ros2msg::{ArrayKind, BaseType, MessageDefinition, MessageType};

/// What a CDR channel provides.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Wanted {
    /// Action chunks.
    Actions,
    /// Poses.
    Poses,
}

/// The decoder of a CDR channel, from its `ros2msg` definition (`name`, `definition`) and
/// the caller's field path. The error is the reason the channel is unreadable.
pub(super) fn decoder(
    wanted: Wanted,
    name: &str,
    definition: &[u8],
    field: Option<&FieldPath>,
) -> Result<CdrDecoder, String> {
    let text = std::str::from_utf8(definition)
        .map_err(|_| "the message definition is not UTF-8 text".to_string())?;
    let def = MessageDefinition::parse(name, text).map_err(|e| e.to_string())?;
    let root = FieldPath::root();
    let path = field.unwrap_or(&root);
    match wanted {
        Wanted::Actions => cdr_actions(&def, path),
        Wanted::Poses => cdr_poses(&def, path),
    }
    .map_err(|e| e.to_string())
}

/// A compiled plan, its reused output buffers, and how to read them.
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
    let bad = |m: String| Error::FieldPath {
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
            matches!(f.base, BaseType::Primitive(_)) && f.array == ArrayKind::Single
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
        (BaseType::Message(i), ArrayKind::Single) => def.types.get(*i),
        _ => None,
    }
}

fn cdr_poses(def: &MessageDefinition, path: &FieldPath) -> Result<CdrDecoder> {
    let text = path.to_string();
    let bad = |m: String| Error::FieldPath {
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

impl CdrDecoder {
    /// Decodes one message.
    pub(super) fn decode(&mut self, log_time: u64, data: &[u8]) -> Result<Event, DecodeError> {
        self.plan.decode(data, &mut self.vals)?;
        let v = &self.vals;
        match &self.map {
            CdrMap::MultiArray => {
                let offset = v.get(2).first().copied().unwrap_or(0.0);
                let actions = rows_from_layout(v.get(0), v.get(1), offset, v.get(3))?;
                Ok(Event::Chunk(ChunkEvent {
                    log_time,
                    index: None,
                    actions,
                }))
            }
            CdrMap::Flat => {
                let actions = rows_from_layout(&[], &[], 0.0, v.get(0))?;
                Ok(Event::Chunk(ChunkEvent {
                    log_time,
                    index: None,
                    actions,
                }))
            }
            CdrMap::Pose { orientation } => {
                let one = |i: usize| v.get(i).first().copied().unwrap_or(f64::NAN);
                let position = [one(0), one(1), one(2)];
                let orientation = orientation.then(|| [one(3), one(4), one(5), one(6)]);
                Ok(Event::Pose(PoseEvent {
                    log_time,
                    step: None,
                    position,
                    orientation,
                }))
            }
            CdrMap::Numbers => {
                let (position, orientation) = pose_from_numbers(v.get(0))?;
                Ok(Event::Pose(PoseEvent {
                    log_time,
                    step: None,
                    position,
                    orientation,
                }))
            }
        }
    }
}
