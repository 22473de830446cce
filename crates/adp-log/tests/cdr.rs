//! ROS 2 logs without ROS: `ros2msg` parsing of real definitions, CDR decoding (alignment,
//! endianness, arrays, strings, nested types), field paths, and random round trips.
#![allow(clippy::unwrap_used)]

mod common;

use adp_log::cdr::{CdrPlan, CdrValues};
use adp_log::path::FieldPath;
use adp_log::ros2msg::{ArrayKind, BaseType, MessageDefinition, Primitive};
use adp_log::{ChannelUse, Event, ReadOptions, Role};
use common::{Cdr, Rng, build_mcap, channel, message, read};
use proptest::prelude::*;

fn paths(p: &[&str]) -> Vec<FieldPath> {
    p.iter().map(|s| FieldPath::parse(s).unwrap()).collect()
}

#[test]
fn parses_float32_multiarray_as_ros2_stores_it() {
    let def = MessageDefinition::parse(
        "std_msgs/msg/Float32MultiArray",
        &common::multiarray_definition("float32"),
    )
    .unwrap();
    assert_eq!(def.root().name, "std_msgs/Float32MultiArray");
    let names: Vec<&str> = def.root().fields.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["layout", "data"]);
    assert_eq!(def.root().fields[1].array, ArrayKind::Unbounded);
    assert_eq!(
        def.root().fields[1].base,
        BaseType::Primitive(Primitive::Float32)
    );
    let BaseType::Message(layout) = def.root().fields[0].base else {
        panic!()
    };
    let layout = &def.types[layout];
    assert_eq!(layout.name, "std_msgs/MultiArrayLayout");
    let BaseType::Message(dim) = layout.fields[0].base else {
        panic!()
    };
    assert_eq!(layout.fields[0].array, ArrayKind::Unbounded);
    let dim = &def.types[dim];
    assert_eq!(dim.name, "std_msgs/MultiArrayDimension");
    let names: Vec<&str> = dim.fields.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["label", "size", "stride"]);
}

#[test]
fn parses_pose_stamped_with_header_and_time() {
    let def = MessageDefinition::parse(
        "geometry_msgs/msg/PoseStamped",
        &common::pose_stamped_definition(),
    )
    .unwrap();
    let mut names: Vec<&str> = def.types.iter().map(|t| t.name.as_str()).collect();
    names.sort();
    assert_eq!(
        names,
        [
            "builtin_interfaces/Time",
            "geometry_msgs/Point",
            "geometry_msgs/Pose",
            "geometry_msgs/PoseStamped",
            "geometry_msgs/Quaternion",
            "std_msgs/Header",
        ]
    );
    let q = def
        .types
        .iter()
        .find(|t| t.name == "geometry_msgs/Quaternion")
        .unwrap();
    // default values ("float64 w 1") are ignored
    assert_eq!(q.fields.len(), 4);
    assert_eq!(q.fields[3].name, "w");
}

#[test]
fn msg_headers_with_msg_infix_and_constants() {
    let text = "\
uint8 MODE_A=1
uint8 MODE_B = 2
string GREETING=\"hello # not a comment\"
uint8 mode
my_pkg/msg/Inner inner   # the inner one
Inner[2] pair
================================================================================
MSG: my_pkg/msg/Inner
int16 a
builtin_interfaces/Time t
time legacy
";
    let def = MessageDefinition::parse("my_pkg/msg/Outer", text).unwrap();
    assert_eq!(def.root().fields.len(), 3);
    let BaseType::Message(i) = def.root().fields[1].base else {
        panic!()
    };
    assert_eq!(def.types[i].name, "my_pkg/Inner");
    assert_eq!(def.root().fields[2].array, ArrayKind::Fixed(2));
    // builtin Time is known without being in the text
    assert_eq!(def.types[i].fields.len(), 3);

    let bad = MessageDefinition::parse("my_pkg/msg/Outer", "uint8 a\n====\nIDL: x\n");
    assert!(bad.unwrap_err().to_string().contains("IDL"));
}

fn actions(n: usize) -> Vec<f64> {
    (0..n).map(|i| i as f64 * 0.25 - 3.0).collect()
}

#[test]
fn multiarray_layouts() {
    let data = actions(56);
    let opts = ReadOptions::default();
    for be in [false, true] {
        for (dims, offset, payload, want_rows) in [
            (
                vec![("chunk", 8, 56), ("action", 7, 7)],
                0u32,
                data.clone(),
                8usize,
            ),
            (vec![], 0, data.clone(), 8),
            (vec![("", 56, 56)], 0, data.clone(), 8),
            (
                vec![("x", 1, 56), ("chunk", 8, 56), ("action", 7, 7)],
                0,
                data.clone(),
                8,
            ),
            // data_offset: two padding values first
            (
                vec![("chunk", 8, 56), ("action", 7, 7)],
                2,
                [vec![99.0, 98.0], data.clone()].concat(),
                8,
            ),
            // a row stride of 9: two padding values after each row
            (
                vec![("chunk", 2, 18), ("action", 7, 9)],
                0,
                [&data[0..7], &[0.0, 0.0], &data[7..14], &[0.0, 0.0]].concat(),
                2,
            ),
            // stride left at 0 means dense
            (vec![("chunk", 8, 0), ("action", 7, 0)], 0, data.clone(), 8),
        ] {
            let bytes = build_mcap(None, None, |w| {
                let c64 = channel(
                    w,
                    "/a64",
                    "std_msgs/msg/Float64MultiArray",
                    "ros2msg",
                    &common::multiarray_definition("float64"),
                    "cdr",
                );
                message(
                    w,
                    c64,
                    1,
                    &common::float64_multiarray(be, &dims, offset, &payload),
                );
            });
            let (events, report) = read(&bytes, &opts);
            assert_eq!(events.len(), 1, "{dims:?} {report:#?}");
            let Event::Chunk(c) = &events[0] else {
                panic!()
            };
            assert_eq!(c.omega(), want_rows);
            for (i, row) in c.actions.iter().enumerate() {
                assert_eq!(row[..], data[i * 7..i * 7 + 7], "{dims:?} row {i}");
            }
        }
    }
}

#[test]
fn float32_multiarray_widens_exactly() {
    let data: Vec<f32> = (0..14).map(|i| i as f32 * 0.1).collect();
    let bytes = build_mcap(None, None, |w| {
        let c = channel(
            w,
            "/a32",
            "std_msgs/msg/Float32MultiArray",
            "ros2msg",
            &common::multiarray_definition("float32"),
            "cdr",
        );
        message(
            w,
            c,
            1,
            &common::float32_multiarray(false, &[("ab", 2, 14), ("c", 7, 7)], 0, &data),
        );
        message(w, c, 2, &common::float32_multiarray(true, &[], 0, &data));
    });
    let (events, report) = read(&bytes, &ReadOptions::default());
    assert_eq!(events.len(), 2, "{report:#?}");
    for e in &events {
        let Event::Chunk(c) = e else { panic!() };
        assert_eq!(c.actions[1][3], f64::from(data[10]));
    }
}

#[test]
fn bad_layouts_are_counted() {
    let bytes = build_mcap(None, None, |w| {
        let c = channel(
            w,
            "/a",
            "std_msgs/Float64MultiArray",
            "ros2msg",
            &common::multiarray_definition("float64"),
            "cdr",
        );
        let d = actions(56);
        message(
            w,
            c,
            1,
            &common::float64_multiarray(false, &[("a", 8, 56), ("b", 6, 6)], 0, &d),
        );
        message(
            w,
            c,
            2,
            &common::float64_multiarray(false, &[("a", 9, 63), ("b", 7, 7)], 0, &d),
        );
        message(
            w,
            c,
            3,
            &common::float64_multiarray(false, &[], 0, &d[..50]),
        );
        message(w, c, 4, &common::float64_multiarray(false, &[], 60, &d));
        message(w, c, 5, &common::float64_multiarray(false, &[], 0, &[]));
        let mut short = common::float64_multiarray(false, &[], 0, &d);
        short.truncate(100);
        message(w, c, 6, &short);
        message(w, c, 7, &[0, 1]);
        message(w, c, 8, &[0, 3, 0, 0, 1, 2, 3, 4]);
        message(w, c, 9, &common::float64_multiarray(false, &[], 0, &d));
    });
    let (events, report) = read(&bytes, &ReadOptions::default());
    // Each undecodable chunk still comes out, with no actions, so its window is kept.
    assert_eq!(events.len(), 9);
    let empty = |e: &Event| matches!(e, Event::Chunk(c) if c.actions.is_empty());
    assert_eq!(events.iter().filter(|e| empty(e)).count(), 8);
    assert!(!empty(&events[8]));
    assert_eq!(report.events.chunks, 1);
    assert_eq!(report.channels[0].errors, 8);
    assert_eq!(report.channels[0].decoded, 1);
    let counted: u64 = report.undecodable.iter().map(|u| u.count).sum();
    assert_eq!(counted, 8);
    assert!(report.undecodable.len() > 1, "{:?}", report.undecodable);
}

#[test]
fn pose_stamped_alignment_after_frame_id_both_endians() {
    for be in [false, true] {
        for frame in ["", "a", "ab", "abc", "abcd", "base_link", "world_frame_01"] {
            let p = [1.5, -2.25, 0.125];
            let q = [0.0, 0.6, 0.0, 0.8];
            let bytes = build_mcap(Some(mcap::Compression::Lz4), None, |w| {
                let c = channel(
                    w,
                    "/ee",
                    "geometry_msgs/msg/PoseStamped",
                    "ros2msg",
                    &common::pose_stamped_definition(),
                    "cdr",
                );
                message(w, c, 1, &common::pose_stamped(be, 12, 345, frame, p, q));
                let c2 = channel(
                    w,
                    "/other_pose",
                    "geometry_msgs/msg/Pose",
                    "ros2msg",
                    &common::pose_definition(),
                    "cdr",
                );
                message(w, c2, 2, &common::pose(be, p, q));
            });
            let (events, report) = read(&bytes, &ReadOptions::default());
            assert_eq!(events.len(), 1, "{report:#?}");
            let Event::Pose(got) = &events[0] else {
                panic!()
            };
            assert_eq!(got.position, p, "{frame:?} be={be}");
            assert_eq!(got.orientation, Some(q));
            // The second pose channel is not used: poses already come from /ee.
            let ChannelUse::NotUsed(why) = &report.channels[1].usage else {
                panic!()
            };
            assert!(why.contains("already read from /ee"), "{why}");
        }
    }
}

#[test]
fn pose_topic_override_and_field() {
    let p = [1.0, 2.0, 3.0];
    let q = [0.0, 0.0, 0.0, 1.0];
    let bytes = build_mcap(None, None, |w| {
        let a = channel(
            w,
            "/a",
            "geometry_msgs/msg/PoseStamped",
            "ros2msg",
            &common::pose_stamped_definition(),
            "cdr",
        );
        let b = channel(
            w,
            "/b",
            "geometry_msgs/msg/Pose",
            "ros2msg",
            &common::pose_definition(),
            "cdr",
        );
        message(
            w,
            a,
            1,
            &common::pose_stamped(false, 0, 0, "x", [9.0; 3], q),
        );
        message(w, b, 2, &common::pose(false, p, q));
    });
    let opts = ReadOptions {
        pose_topic: Some("/b".into()),
        pose_field: Some("position".into()),
        ..ReadOptions::default()
    };
    let (events, report) = read(&bytes, &opts);
    assert_eq!(events.len(), 1, "{report:#?}");
    let Event::Pose(got) = &events[0] else {
        panic!()
    };
    assert_eq!(got.position, p);
    assert_eq!(got.orientation, None);
    assert!(matches!(&report.channels[0].usage, ChannelUse::NotUsed(w) if w.contains("as asked")));
    assert_eq!(report.channels[1].usage, ChannelUse::Used(Role::Poses));
}

const ROBOT: &str = "\
std_msgs/Header header
string name
uint8 mode
float64[] joints
my_msgs/Tool[] tools
geometry_msgs/Pose ee
float32[7] command
wstring note
================================================================================
MSG: my_msgs/Tool
string name
float64[3] offset
bool active
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: geometry_msgs/Pose
Point position
Quaternion orientation
================================================================================
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z
================================================================================
MSG: geometry_msgs/Quaternion
float64 x
float64 y
float64 z
float64 w
";

fn robot(be: bool, joints: &[f64], tools: &[(&str, [f64; 3], bool)], command: [f32; 7]) -> Vec<u8> {
    let mut c = Cdr::new(be);
    c.i32(5).u32(6).string("base").string("arm").u8(3);
    c.f64_seq(joints);
    c.u32(tools.len() as u32);
    for (name, offset, active) in tools {
        c.string(name);
        for v in offset {
            c.f64(*v);
        }
        c.u8(u8::from(*active));
    }
    for v in [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0] {
        c.f64(v);
    }
    for v in command {
        c.f32(v);
    }
    c.bytes()
}

#[test]
fn custom_message_through_field_paths() {
    let def = MessageDefinition::parse("my_msgs/msg/Robot", ROBOT).unwrap();
    let plan = CdrPlan::compile(
        &def,
        &paths(&[
            "mode",
            "joints",
            "tools[1].offset",
            "tools[*].active",
            "ee.position",
            "command[6]",
            "header.stamp",
        ]),
    )
    .unwrap();
    let mut v = CdrValues::new();
    for be in [false, true] {
        for joints in [vec![], vec![0.5], vec![0.1, 0.2, 0.3]] {
            let msg = robot(
                be,
                &joints,
                &[("a", [1.0, 2.0, 3.0], true), ("bb", [4.0, 5.0, 6.0], false)],
                [0.5, 1.5, 2.5, 3.5, 4.5, 5.5, 6.5],
            );
            plan.decode(&msg, &mut v).unwrap();
            assert_eq!(v.get(0), [3.0]);
            assert_eq!(v.get(1), joints.as_slice());
            assert_eq!(v.get(2), [4.0, 5.0, 6.0]);
            assert_eq!(v.get(3), [1.0, 0.0]);
            assert_eq!(v.get(4), [1.0, 2.0, 3.0]);
            assert_eq!(v.get(5), [6.5]);
            assert_eq!(v.get(6), [5.0, 6.0]);
        }
    }
    // Only one tool: tools[1] is out of range for this message.
    let msg = robot(false, &[], &[("a", [1.0; 3], true)], [0.0; 7]);
    assert!(plan.decode(&msg, &mut v).is_err());
    // A truncated message never panics.
    let full = robot(
        false,
        &[1.0],
        &[("a", [1.0; 3], true), ("b", [2.0; 3], true)],
        [0.0; 7],
    );
    for n in 0..full.len() {
        let _ = plan.decode(&full[..n], &mut v);
    }

    // The trailing wstring is never reached, so the plan works; asking past it does not.
    assert!(CdrPlan::compile(&def, &paths(&["note"])).is_err());
    let bad = ["nope", "name", "mode.x", "ee[0]", "command[9]"];
    for b in bad {
        let e = CdrPlan::compile(&def, &paths(&[b])).unwrap_err();
        assert!(
            e.to_string().contains(b.split(['[', '.']).next().unwrap()),
            "{b}: {e}"
        );
    }
}

#[test]
fn custom_message_on_a_channel() {
    let bytes = build_mcap(None, None, |w| {
        let c = channel(w, "/robot", "my_msgs/msg/Robot", "ros2msg", ROBOT, "cdr");
        let cmd: [f32; 7] = [0.5, 1.5, 2.5, 3.5, 4.5, 5.5, 6.5];
        message(w, c, 1, &robot(false, &[0.1], &[], cmd));
    });
    let opts = ReadOptions {
        actions_topic: Some("/robot".into()),
        actions_field: Some("command".into()),
        ..ReadOptions::default()
    };
    let (events, report) = read(&bytes, &opts);
    assert_eq!(events.len(), 1, "{report:#?}");
    let Event::Chunk(c) = &events[0] else {
        panic!()
    };
    assert_eq!(c.actions, vec![[0.5, 1.5, 2.5, 3.5, 4.5, 5.5, 6.5]]);

    // The same channel as poses: `ee` is found without a field.
    let opts = ReadOptions {
        pose_topic: Some("/robot".into()),
        ..ReadOptions::default()
    };
    let (events, report) = read(&bytes, &opts);
    assert_eq!(events.len(), 1, "{report:#?}");
    let Event::Pose(p) = &events[0] else { panic!() };
    assert_eq!(p.position, [1.0, 2.0, 3.0]);
    assert_eq!(p.orientation, Some([0.0, 0.0, 0.0, 1.0]));
}

#[test]
fn alignment_edge_cases() {
    let text = "\
float64[] empty
uint8 a
float64 b
uint8 c
uint16 d
uint64 e
bool f
int32[] g
int16 h
string s
float32 i
byte[3] j
int64 k
";
    let def = MessageDefinition::parse("t/msg/Align", text).unwrap();
    let names = [
        "empty", "a", "b", "c", "d", "e", "f", "g", "h", "s", "i", "j", "k",
    ];
    let reqs: Vec<&str> = names.iter().copied().filter(|n| *n != "s").collect();
    let plan = CdrPlan::compile(&def, &paths(&reqs)).unwrap();
    let mut v = CdrValues::new();
    for be in [false, true] {
        for s in ["", "x", "xyz", "xyzw"] {
            let mut c = Cdr::new(be);
            c.u32(0); // empty float64[]: no alignment to 8 afterwards
            c.u8(7);
            c.f64(-1.5);
            c.u8(9);
            c.u16(65535);
            c.u64(1 << 40);
            c.u8(1);
            c.u32(2).i32(-5).i32(6);
            c.i16(-300);
            c.string(s);
            c.f32(0.25);
            c.u8(1).u8(2).u8(3);
            c.i64(-(1 << 50));
            let msg = c.bytes();
            // the empty sequence leaves `a` right after the length
            assert_eq!(msg[8], 7);
            plan.decode(&msg, &mut v).unwrap();
            let got: Vec<Vec<f64>> = (0..reqs.len()).map(|i| v.get(i).to_vec()).collect();
            assert_eq!(
                got,
                vec![
                    vec![],
                    vec![7.0],
                    vec![-1.5],
                    vec![9.0],
                    vec![65535.0],
                    vec![(1u64 << 40) as f64],
                    vec![1.0],
                    vec![-5.0, 6.0],
                    vec![-300.0],
                    vec![0.25],
                    vec![1.0, 2.0, 3.0],
                    vec![-(1i64 << 50) as f64],
                ],
                "be={be} s={s:?}"
            );
        }
    }
}

#[test]
fn unsupported_encapsulations_are_named() {
    let def = MessageDefinition::parse("t/msg/X", "float64 a\n").unwrap();
    let plan = CdrPlan::compile(&def, &paths(&["a"])).unwrap();
    let mut v = CdrValues::new();
    let e = plan
        .decode(&[0, 3, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0], &mut v)
        .unwrap_err();
    assert!(e.message().contains("PL_CDR_LE"), "{e}");
    assert!(plan.decode(&[0, 1], &mut v).is_err());
}

#[test]
fn empty_nested_message_is_one_byte() {
    let text = "\
std_msgs/Empty nothing
float64 x
================================================================================
MSG: std_msgs/Empty
";
    let def = MessageDefinition::parse("t/msg/E", text).unwrap();
    let plan = CdrPlan::compile(&def, &paths(&["x"])).unwrap();
    let mut c = Cdr::new(false);
    c.u8(0).f64(2.5);
    let mut v = CdrValues::new();
    plan.decode(&c.bytes(), &mut v).unwrap();
    assert_eq!(v.get(0), [2.5]);
}

#[test]
fn recursive_definitions_are_refused() {
    let text = "\
t/Node[] children
================================================================================
MSG: t/Node
t/Node[] children
float64 v
";
    let def = MessageDefinition::parse("t/msg/Node", text).unwrap();
    assert!(CdrPlan::compile(&def, &paths(&["children"])).is_err());
}

#[derive(Debug, Clone)]
enum Gen {
    One(Primitive, f64),
    Fixed(Primitive, Vec<f64>),
    Seq(Primitive, Vec<f64>),
    Str(String),
    StrSeq(Vec<String>),
    Nested(Vec<(Primitive, f64)>),
    NestedSeq(Vec<Vec<(Primitive, f64)>>),
}

const PRIMS: [Primitive; 13] = [
    Primitive::Bool,
    Primitive::Byte,
    Primitive::Char,
    Primitive::Int8,
    Primitive::Uint8,
    Primitive::Int16,
    Primitive::Uint16,
    Primitive::Int32,
    Primitive::Uint32,
    Primitive::Int64,
    Primitive::Uint64,
    Primitive::Float32,
    Primitive::Float64,
];

fn value(rng: &mut Rng, p: Primitive) -> f64 {
    let r = rng.next_u64();
    match p {
        Primitive::Bool => (r & 1) as f64,
        Primitive::Byte | Primitive::Char | Primitive::Uint8 => (r as u8) as f64,
        Primitive::Int8 => (r as i8) as f64,
        Primitive::Int16 => (r as i16) as f64,
        Primitive::Uint16 => (r as u16) as f64,
        Primitive::Int32 => (r as i32) as f64,
        Primitive::Uint32 => (r as u32) as f64,
        Primitive::Int64 => ((r >> 11) as i64 - (1 << 52)) as f64,
        Primitive::Uint64 => (r >> 11) as f64,
        Primitive::Float32 => f64::from((rng.unit() * 2000.0 - 1000.0) as f32),
        Primitive::Float64 => {
            let v = f64::from_bits(r);
            if v.is_finite() { v } else { rng.unit() }
        }
    }
}

fn put(c: &mut Cdr, p: Primitive, v: f64) {
    match p {
        Primitive::Bool | Primitive::Byte | Primitive::Char | Primitive::Uint8 => {
            c.u8(v as u8);
        }
        Primitive::Int8 => {
            c.i8(v as i8);
        }
        Primitive::Int16 => {
            c.i16(v as i16);
        }
        Primitive::Uint16 => {
            c.u16(v as u16);
        }
        Primitive::Int32 => {
            c.i32(v as i32);
        }
        Primitive::Uint32 => {
            c.u32(v as u32);
        }
        Primitive::Int64 => {
            c.i64(v as i64);
        }
        Primitive::Uint64 => {
            c.u64(v as u64);
        }
        Primitive::Float32 => {
            c.f32(v as f32);
        }
        Primitive::Float64 => {
            c.f64(v);
        }
    }
}

fn generate(seed: u64, n: usize) -> Vec<Gen> {
    let mut rng = Rng::new(seed);
    let prim = |rng: &mut Rng| PRIMS[rng.below(PRIMS.len())];
    (0..n)
        .map(|_| match rng.below(7) {
            0 => {
                let p = prim(&mut rng);
                Gen::One(p, value(&mut rng, p))
            }
            1 => {
                let p = prim(&mut rng);
                let k = 1 + rng.below(5);
                Gen::Fixed(p, (0..k).map(|_| value(&mut rng, p)).collect())
            }
            2 => {
                let p = prim(&mut rng);
                let k = rng.below(4);
                Gen::Seq(p, (0..k).map(|_| value(&mut rng, p)).collect())
            }
            3 => Gen::Str("s".repeat(rng.below(6))),
            4 => Gen::StrSeq((0..rng.below(3)).map(|i| "t".repeat(i)).collect()),
            5 => {
                let k = 1 + rng.below(3);
                Gen::Nested(
                    (0..k)
                        .map(|_| {
                            let p = prim(&mut rng);
                            (p, value(&mut rng, p))
                        })
                        .collect(),
                )
            }
            _ => {
                let ps: Vec<Primitive> = (0..1 + rng.below(3)).map(|_| prim(&mut rng)).collect();
                let k = rng.below(3);
                Gen::NestedSeq(
                    (0..k)
                        .map(|_| ps.iter().map(|&p| (p, value(&mut rng, p))).collect())
                        .collect(),
                )
            }
        })
        .collect()
}

fn definition(fields: &[Gen]) -> String {
    let mut root = String::new();
    let mut deps = String::new();
    for (i, f) in fields.iter().enumerate() {
        match f {
            Gen::One(p, _) => root += &format!("{} f{i}\n", p.name()),
            Gen::Fixed(p, v) => root += &format!("{}[{}] f{i}\n", p.name(), v.len()),
            Gen::Seq(p, _) => root += &format!("{}[] f{i}\n", p.name()),
            Gen::Str(_) => root += &format!("string f{i}\n"),
            Gen::StrSeq(_) => root += &format!("string[<=5] f{i}\n"),
            Gen::Nested(items) => {
                root += &format!("Inner{i} f{i}\n");
                deps += &format!("{}\nMSG: gen/Inner{i}\n", "=".repeat(80));
                for (j, (p, _)) in items.iter().enumerate() {
                    deps += &format!("{} g{j}\n", p.name());
                }
            }
            Gen::NestedSeq(elems) => {
                root += &format!("gen/msg/Elem{i}[] f{i}\n");
                deps += &format!("{}\nMSG: gen/msg/Elem{i}\nstring label\n", "=".repeat(80));
                // the element type is known even when the sequence is empty
                let ps: Vec<Primitive> = elems
                    .first()
                    .map(|e| e.iter().map(|(p, _)| *p).collect())
                    .unwrap_or_else(|| vec![Primitive::Uint8]);
                for (j, p) in ps.iter().enumerate() {
                    deps += &format!("{} g{j}\n", p.name());
                }
            }
        }
    }
    root + &deps
}

fn encode(fields: &[Gen], be: bool) -> (Vec<u8>, Vec<Vec<f64>>) {
    let mut c = Cdr::new(be);
    let mut want = Vec::new();
    for f in fields {
        match f {
            Gen::One(p, v) => {
                put(&mut c, *p, *v);
                want.push(vec![*v]);
            }
            Gen::Fixed(p, v) => {
                for x in v {
                    put(&mut c, *p, *x);
                }
                want.push(v.clone());
            }
            Gen::Seq(p, v) => {
                c.u32(v.len() as u32);
                for x in v {
                    put(&mut c, *p, *x);
                }
                want.push(v.clone());
            }
            Gen::Str(s) => {
                c.string(s);
                want.push(vec![]);
            }
            Gen::StrSeq(v) => {
                c.u32(v.len() as u32);
                for s in v {
                    c.string(s);
                }
                want.push(vec![]);
            }
            Gen::Nested(items) => {
                for (p, v) in items {
                    put(&mut c, *p, *v);
                }
                want.push(items.iter().map(|(_, v)| *v).collect());
            }
            Gen::NestedSeq(elems) => {
                c.u32(elems.len() as u32);
                for e in elems {
                    c.string("el");
                    for (p, v) in e {
                        put(&mut c, *p, *v);
                    }
                }
                want.push(elems.iter().flatten().map(|(_, v)| *v).collect());
            }
        }
    }
    (c.bytes(), want)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]
    /// Random message types: every numeric field decodes to what was encoded, through
    /// one plan asking for all fields and through plans asking for one field each.
    #[test]
    fn random_types_round_trip(seed in any::<u64>(), n in 1usize..12, be in any::<bool>()) {
        let fields = generate(seed, n);
        let text = definition(&fields);
        let def = MessageDefinition::parse("gen/msg/Root", &text).unwrap();
        let (msg, want) = encode(&fields, be);
        let numeric: Vec<usize> = (0..fields.len())
            .filter(|&i| !matches!(fields[i], Gen::Str(_) | Gen::StrSeq(_)))
            .collect();
        let reqs: Vec<FieldPath> = numeric.iter().map(|i| FieldPath::parse(&format!("f{i}")).unwrap()).collect();
        let plan = CdrPlan::compile(&def, &reqs).unwrap();
        let mut v = CdrValues::new();
        plan.decode(&msg, &mut v).unwrap();
        for (k, &i) in numeric.iter().enumerate() {
            let got: Vec<u64> = v.get(k).iter().map(|x| x.to_bits()).collect();
            let exp: Vec<u64> = want[i].iter().map(|x| x.to_bits()).collect();
            prop_assert_eq!(got, exp, "field f{} of {}", i, text);
        }
        for (k, &i) in numeric.iter().enumerate() {
            let one = CdrPlan::compile(&def, &reqs[k..k + 1]).unwrap();
            one.decode(&msg, &mut v).unwrap();
            prop_assert_eq!(v.get(0).len(), want[i].len());
        }
        // Any prefix of the message fails cleanly or decodes; it never panics.
        for cut in 0..msg.len() {
            let _ = plan.decode(&msg[..cut], &mut v);
        }
    }

    /// Float64MultiArray chunks of any shape round-trip through a log.
    #[test]
    fn multiarray_round_trip(omega in 1usize..20, be in any::<bool>(), label in "[a-z]{0,9}", seed in any::<u64>()) {
        let mut rng = Rng::new(seed);
        let data: Vec<f64> = (0..omega * 7).map(|_| rng.unit() - 0.5).collect();
        let dims = [(label.as_str(), omega as u32, (omega * 7) as u32), ("action", 7, 7)];
        let bytes = build_mcap(None, None, |w| {
            let c = channel(w, "/a", "std_msgs/msg/Float64MultiArray", "ros2msg", &common::multiarray_definition("float64"), "cdr");
            message(w, c, 1, &common::float64_multiarray(be, &dims, 0, &data));
        });
        let (events, _) = read(&bytes, &ReadOptions::default());
        let Event::Chunk(c) = &events[0] else { panic!() };
        let flat: Vec<f64> = c.actions.iter().flatten().copied().collect();
        prop_assert_eq!(flat, data);
    }
}

/// A definition whose level `i` holds level `i + 1` twice: `2^levels` fields once
/// flattened.
fn doubling_definition(levels: usize) -> MessageDefinition {
    let mut text = String::from("t/L0 a\nt/L0 b\n");
    for i in 0..levels {
        text += &format!(
            "================================================================================\nMSG: t/L{i}\nt/L{} a\nt/L{} b\n",
            i + 1,
            i + 1
        );
    }
    text += &format!(
        "================================================================================\nMSG: t/L{levels}\nfloat64 x\n"
    );
    MessageDefinition::parse("t/msg/Root", &text).unwrap()
}

/// Exponential definitions are refused by a bound on work, not found slow: 20 levels
/// (2^20 fields, nested 21 deep) by the field budget, 40 levels (2^40) by the depth
/// limit, which a depth-first walk reaches after 40 fields. Without the budget the first
/// compiles (a million fields) and is not refused.
#[test]
fn exponential_definitions_are_refused_by_field_count_and_depth() {
    for (levels, why) in [(20, "fields"), (40, "deeper")] {
        // (A plan's Debug form is the whole flattened type: not shown.)
        let Err(e) = CdrPlan::compile(&doubling_definition(levels), &paths(&["a"])) else {
            panic!("{levels} doubling levels compiled");
        };
        assert!(e.to_string().contains(why), "{levels} levels: {e}");
    }
}
