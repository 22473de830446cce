//! JSON channels: the project's `adp.*` messages and Foxglove poses (the fast scanner of
//! [`fastjson`](super::fastjson) first, `serde_json` when it gives up), and any JSON
//! message through a field path.

use adp_core::{Reason, State, Thresholds};
use serde::Deserialize;
use serde::de::{self, Deserializer, SeqAccess, Visitor};

use super::fastjson;
use super::layout::{pose_from_numbers, rows_from_layout};
use crate::error::DecodeError;
use crate::event::{
    Action, ChunkConventions, ChunkEvent, DecisionEvent, Event, LoggedDecision, PoseEvent,
};
use crate::path::FieldPath;

/// An `adp.ActionChunk` message. Captures the frame and rotation names into `conventions`
/// until both are known (`conventions_done`).
pub(super) fn chunk(
    log_time: u64,
    data: &[u8],
    conventions: &mut ChunkConventions,
    conventions_done: &mut bool,
) -> Result<Event, DecodeError> {
    let (index, omega, actions) = match fastjson::chunk(data, conventions, *conventions_done) {
        Some(parts) => parts,
        None => serde_chunk(data, conventions, *conventions_done)?,
    };
    if !*conventions_done {
        *conventions_done = conventions.frame.is_some() && conventions.rotation.is_some();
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

/// An `adp.EndEffectorPose`, `foxglove.PoseInFrame` or `foxglove.Pose` message.
pub(super) fn pose(log_time: u64, data: &[u8]) -> Result<Event, DecodeError> {
    let (step, position, orientation) = match fastjson::pose(data) {
        Some(parts) => parts,
        None => serde_pose(data)?,
    };
    Ok(pose_event(log_time, step, position, orientation))
}

/// An `adp.GateDecision` message.
pub(super) fn decision(log_time: u64, data: &[u8]) -> Result<Event, DecodeError> {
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

/// Actions at `path` in any JSON message.
pub(super) fn field_chunk(
    log_time: u64,
    data: &[u8],
    path: &FieldPath,
) -> Result<Event, DecodeError> {
    let value = json_value(data)?;
    let target = navigate(&value, path)?;
    Ok(Event::Chunk(ChunkEvent {
        log_time,
        index: None,
        actions: json_actions(target)?,
    }))
}

/// A pose at `path` in any JSON message.
pub(super) fn field_pose(
    log_time: u64,
    data: &[u8],
    path: &FieldPath,
) -> Result<Event, DecodeError> {
    let value = json_value(data)?;
    let target = navigate(&value, path)?;
    let (position, orientation) = json_pose(target, 0)?;
    Ok(pose_event(log_time, None, position, orientation))
}

fn pose_event(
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

type ChunkParts = (Option<u64>, Option<u64>, Vec<Action>);
type PoseParts3 = (Option<u64>, [f64; 3], Option<[f64; 4]>);

/// The `serde` path of an action chunk (see [`fastjson`] for the fast one).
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
    state: State,
    reason: Reason,
    #[serde(default)]
    delta: Option<f64>,
    #[serde(default)]
    thresholds: Option<Thresholds>,
    #[serde(default)]
    raw: Option<State>,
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
            if let Some((step, p, q)) = fastjson::pose(&text) {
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
                if let Some((i, w, a)) = fastjson::chunk(&text, &mut c1, done) {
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
