//! The project's own log format, version [`FORMAT_VERSION`]: schema names, default topics,
//! the `jsonschema` texts written into MCAP schema records, and version checks.
//!
//! Every message is JSON (`message_encoding = "json"`) with a `jsonschema` schema, so
//! Foxglove can show and plot it without a plugin. The format is described for people in
//! `docs/log-format.md`; this module is its source of truth for code.

use std::sync::LazyLock;

use adp_core::{Reason, State, Threshold};

/// The version of the log format this crate writes, and the only one it reads.
///
/// It is stored in each schema (a top-level `"version"` keyword and the end of `"$id"`) and
/// in the `adp` metadata record (`format_version`).
pub const FORMAT_VERSION: u32 = 1;

/// Schema name of action chunks.
pub const ACTION_CHUNK_SCHEMA: &str = "adp.ActionChunk";
/// Schema name of observed end-effector poses.
pub const END_EFFECTOR_POSE_SCHEMA: &str = "adp.EndEffectorPose";
/// Schema name of gate decisions.
pub const GATE_DECISION_SCHEMA: &str = "adp.GateDecision";
/// Name of the MCAP metadata record that describes an episode.
pub const METADATA_NAME: &str = "adp";

/// Default topic of action chunks.
pub const ACTIONS_TOPIC: &str = "/adp/actions";
/// Default topic of observed end-effector poses.
pub const POSE_TOPIC: &str = "/adp/ee_pose";
/// Default topic of gate decisions.
pub const DECISION_TOPIC: &str = "/adp/decision";
/// Default topic of decisions added by [`copy_with_decisions`](crate::copy_with_decisions).
pub const REPLAY_DECISION_TOPIC: &str = "/adp/replay/decision";

/// Schema name of Foxglove's `PoseInFrame` (read, not written).
pub const FOXGLOVE_POSE_IN_FRAME: &str = "foxglove.PoseInFrame";
/// Schema name of Foxglove's `Pose` (read, not written).
pub const FOXGLOVE_POSE: &str = "foxglove.Pose";

/// The `jsonschema` of [`ACTION_CHUNK_SCHEMA`], version 1.
pub const ACTION_CHUNK_JSONSCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "$id": "urn:adp:schema:adp.ActionChunk:1",
  "title": "adp.ActionChunk",
  "description": "An action chunk decoded by the policy: the omega actions that window `index` executes open-loop (adp log format 1).",
  "version": 1,
  "type": "object",
  "properties": {
    "index": {
      "type": "integer",
      "minimum": 1,
      "description": "1-based chunk number; chunk i opens window i"
    },
    "omega": {
      "type": "integer",
      "minimum": 1,
      "description": "number of actions in the chunk"
    },
    "actions": {
      "type": "array",
      "description": "omega actions [dx, dy, dz, droll, dpitch, dyaw, gripper]; a non-finite value is written as null",
      "items": {
        "type": "array",
        "minItems": 7,
        "maxItems": 7,
        "items": { "type": ["number", "null"] }
      }
    },
    "frame": {
      "type": "string",
      "description": "how the deltas compose (body, world, decoupled, or the logger's own name)"
    },
    "rotation": {
      "type": "string",
      "description": "parameterisation of the rotation deltas (euler_xyz, axis_angle, ...)"
    }
  },
  "required": ["index", "omega", "actions"]
}
"#;

/// The `jsonschema` of [`END_EFFECTOR_POSE_SCHEMA`], version 1.
pub const END_EFFECTOR_POSE_JSONSCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "$id": "urn:adp:schema:adp.EndEffectorPose:1",
  "title": "adp.EndEffectorPose",
  "description": "An observed end-effector pose, shaped like foxglove.PoseInFrame plus a step counter: one at the start of the episode (step 0) and one after each executed action (adp log format 1).",
  "version": 1,
  "type": "object",
  "properties": {
    "timestamp": {
      "type": "object",
      "properties": {
        "sec": { "type": "integer", "minimum": 0 },
        "nsec": { "type": "integer", "minimum": 0, "maximum": 999999999 }
      },
      "required": ["sec", "nsec"]
    },
    "frame_id": { "type": "string" },
    "step": {
      "type": "integer",
      "minimum": 0,
      "description": "executed actions before this pose; 0 at the start of the episode"
    },
    "pose": {
      "type": "object",
      "properties": {
        "position": {
          "type": "object",
          "description": "metres; a non-finite value is written as null",
          "properties": {
            "x": { "type": ["number", "null"] },
            "y": { "type": ["number", "null"] },
            "z": { "type": ["number", "null"] }
          },
          "required": ["x", "y", "z"]
        },
        "orientation": {
          "type": ["object", "null"],
          "description": "unit quaternion; absent or null when not observed",
          "properties": {
            "x": { "type": ["number", "null"] },
            "y": { "type": ["number", "null"] },
            "z": { "type": ["number", "null"] },
            "w": { "type": ["number", "null"] }
          },
          "required": ["x", "y", "z", "w"]
        }
      },
      "required": ["position"]
    }
  },
  "required": ["timestamp", "frame_id", "step", "pose"]
}
"#;

/// The `jsonschema` of [`GATE_DECISION_SCHEMA`], version 1. Its states, reasons and
/// thresholds are `adp-core`'s ([`State`], [`Reason::ALL`], the [`Threshold`] table, each
/// with its meaning), so the schema cannot disagree with the gate that writes the records.
pub static GATE_DECISION_JSONSCHEMA: LazyLock<String> = LazyLock::new(|| {
    let states = [State::Full.as_str(), State::Pruned.as_str()];
    let reasons: Vec<&str> = Reason::ALL.iter().map(|r| r.as_str()).collect();
    let thresholds: serde_json::Map<String, serde_json::Value> = Threshold::ALL
        .iter()
        .map(|t| {
            let property = serde_json::json!({ "type": ["number", "null"] });
            (t.name().to_string(), property)
        })
        .collect();
    let schema = serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": format!("urn:adp:schema:adp.GateDecision:{FORMAT_VERSION}"),
        "title": GATE_DECISION_SCHEMA,
        "description": format!("A gate decision: the vision state of window `window`, made from the motion of window `closed_window` (adp log format {FORMAT_VERSION})."),
        "version": FORMAT_VERSION,
        "type": "object",
        "properties": {
            "window": { "type": "integer", "minimum": 1 },
            "closed_window": {
                "type": "integer",
                "minimum": 0,
                "description": "window - 1; 0 for the first window, which no motion decides"
            },
            "state": { "enum": states },
            "reason": { "enum": reasons },
            "delta": {
                "type": ["number", "null"],
                "description": "motion of the closed window; null when none or invalid"
            },
            "thresholds": {
                "type": "object",
                "description": "the thresholds delta was compared with, by name; null where the rule has none",
                "properties": thresholds
            },
            "raw": {
                "enum": [states[0], states[1], null],
                "description": "the rule's own answer before cold start and streak reset"
            },
            "streak": {
                "type": ["integer", "null"],
                "description": "consecutive pruned decisions up to and including this one"
            }
        },
        "required": ["window", "closed_window", "state", "reason", "delta", "thresholds"]
    });
    let mut text = serde_json::to_string_pretty(&schema).unwrap_or_default();
    text.push('\n');
    text
});

/// The version a schema record declares: its top-level `"version"`, else the number after
/// the last `:` of its `"$id"`. `Ok(None)` when it declares none (read as version 1);
/// `Err` when the schema is not a JSON object.
pub(crate) fn declared_version(schema_data: &[u8]) -> Result<Option<u64>, String> {
    if schema_data.iter().all(u8::is_ascii_whitespace) {
        return Ok(None);
    }
    let value: serde_json::Value = serde_json::from_slice(schema_data)
        .map_err(|e| format!("schema is not valid JSON: {e}"))?;
    let Some(object) = value.as_object() else {
        return Err("schema is not a JSON object".into());
    };
    if let Some(v) = object.get("version") {
        return v
            .as_u64()
            .map(Some)
            .ok_or_else(|| format!("schema \"version\" is {v}, not a whole number"));
    }
    if let Some(id) = object.get("$id").and_then(|v| v.as_str()) {
        if let Some((_, tail)) = id.rsplit_once(':') {
            if let Ok(v) = tail.parse::<u64>() {
                return Ok(Some(v));
            }
        }
    }
    Ok(None)
}

/// Checks that a project schema declares a version this reader knows; the message is the
/// reason shown when it does not.
pub(crate) fn check_version(schema_name: &str, schema_data: &[u8]) -> Result<(), String> {
    match declared_version(schema_data)? {
        None => Ok(()),
        Some(v) if v == u64::from(FORMAT_VERSION) => Ok(()),
        Some(v) => Err(format!(
            "{schema_name} schema version {v} is not supported (this reader knows version {FORMAT_VERSION})"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemas_are_json_and_versioned() {
        for (name, text) in [
            (ACTION_CHUNK_SCHEMA, ACTION_CHUNK_JSONSCHEMA),
            (END_EFFECTOR_POSE_SCHEMA, END_EFFECTOR_POSE_JSONSCHEMA),
            (GATE_DECISION_SCHEMA, GATE_DECISION_JSONSCHEMA.as_str()),
        ] {
            let v: serde_json::Value = serde_json::from_str(text).unwrap();
            assert_eq!(v["title"], name);
            assert_eq!(declared_version(text.as_bytes()), Ok(Some(1)));
            assert!(check_version(name, text.as_bytes()).is_ok());
        }
    }

    #[test]
    fn decision_schema_names_the_gates_vocabulary() {
        let v: serde_json::Value = serde_json::from_str(&GATE_DECISION_JSONSCHEMA).unwrap();
        let p = &v["properties"];
        let reasons: Vec<String> = Reason::ALL.iter().map(|r| r.to_string()).collect();
        assert_eq!(p["reason"]["enum"], serde_json::json!(reasons));
        assert_eq!(p["state"]["enum"], serde_json::json!(["full", "pruned"]));
        let names: Vec<&String> = p["thresholds"]["properties"]
            .as_object()
            .unwrap()
            .keys()
            .collect();
        let mut want: Vec<&str> = Threshold::ALL.iter().map(|t| t.name()).collect();
        want.sort_unstable();
        assert_eq!(names, want);
    }

    #[test]
    fn versions_from_id_and_missing() {
        assert_eq!(declared_version(b""), Ok(None));
        assert_eq!(
            declared_version(br#"{"$id":"urn:adp:schema:x:7"}"#),
            Ok(Some(7))
        );
        assert_eq!(declared_version(br#"{"type":"object"}"#), Ok(None));
        assert!(declared_version(b"[1]").is_err());
        let e = check_version("adp.ActionChunk", br#"{"version":2}"#).unwrap_err();
        assert!(e.contains("version 2 is not supported"), "{e}");
    }
}
