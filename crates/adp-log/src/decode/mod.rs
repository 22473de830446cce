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
//!
//! ROS 2 messages are decoded from the `ros2msg` definitions the log carries by [`cdr`]
//! (only `ros2` uses it): no ROS install is needed.

use serde::{Deserialize, Serialize};

use crate::error::DecodeError;
use crate::event::{ChunkConventions, Event};
use crate::format::{
    self, ACTION_CHUNK_SCHEMA, END_EFFECTOR_POSE_SCHEMA, FOXGLOVE_POSE, FOXGLOVE_POSE_IN_FRAME,
    GATE_DECISION_SCHEMA,
};
use crate::path::FieldPath;

pub mod cdr;
mod fastjson;
mod json;
mod layout;
mod ros2;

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
            let wanted = match role {
                Role::Actions => ros2::Wanted::Actions,
                _ => ros2::Wanted::Poses,
            };
            let d = ros2::decoder(wanted, s.name, s.data, field)?;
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
    Cdr(Box<ros2::CdrDecoder>),
}

impl Decoder {
    /// Decodes one message of the channel.
    pub(crate) fn decode(
        &mut self,
        log_time: u64,
        data: &[u8],
        conventions: &mut ChunkConventions,
        conventions_done: &mut bool,
    ) -> Result<Event, DecodeError> {
        match self {
            Decoder::JsonChunk => json::chunk(log_time, data, conventions, conventions_done),
            Decoder::JsonPose => json::pose(log_time, data),
            Decoder::JsonDecision => json::decision(log_time, data),
            Decoder::JsonFieldChunk(path) => json::field_chunk(log_time, data, path),
            Decoder::JsonFieldPose(path) => json::field_pose(log_time, data, path),
            Decoder::Cdr(d) => d.decode(log_time, data),
        }
    }
}
