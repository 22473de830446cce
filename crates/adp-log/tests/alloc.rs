//! CDR decoding allocates nothing per message once its buffers are warm, and reading a
//! pose log allocates a bounded amount whatever its length (a counting allocator, which
//! counts the test's own thread: tests running beside it and the harness are not
//! counted).
#![allow(clippy::unwrap_used)]

mod common;

use adp_log::cdr::{CdrPlan, CdrValues};
use adp_log::path::FieldPath;
use adp_log::ros2msg::MessageDefinition;
use adp_log::{Event, EventReader, ReadOptions};
use common::{build_mcap, channel, message};

#[global_allocator]
static GLOBAL: adp_testkit::alloc::Counting = adp_testkit::alloc::Counting;

fn allocations() -> usize {
    adp_testkit::alloc::allocations()
}

#[test]
fn a_compiled_plan_decodes_without_allocating() {
    let def = MessageDefinition::parse(
        "std_msgs/msg/Float64MultiArray",
        &common::multiarray_definition("float64"),
    )
    .unwrap();
    let reqs: Vec<FieldPath> = [
        "layout.dim[*].size",
        "layout.dim[*].stride",
        "layout.data_offset",
        "data",
    ]
    .iter()
    .map(|p| FieldPath::parse(p).unwrap())
    .collect();
    let plan = CdrPlan::compile(&def, &reqs).unwrap();
    let data: Vec<f64> = (0..56).map(f64::from).collect();
    let msgs: Vec<Vec<u8>> = (0..100)
        .map(|i| {
            common::float64_multiarray(i % 2 == 0, &[("chunk", 8, 56), ("action", 7, 7)], 0, &data)
        })
        .collect();
    let mut v = CdrValues::new();
    plan.decode(&msgs[0], &mut v).unwrap();
    let before = allocations();
    for m in &msgs {
        plan.decode(m, &mut v).unwrap();
    }
    assert_eq!(allocations() - before, 0);
    assert_eq!(v.get(3).len(), 56);

    let def = MessageDefinition::parse(
        "geometry_msgs/msg/PoseStamped",
        &common::pose_stamped_definition(),
    )
    .unwrap();
    let plan = CdrPlan::compile(&def, &[FieldPath::parse("pose").unwrap()]).unwrap();
    let msg = common::pose_stamped(
        false,
        1,
        2,
        "base_link",
        [1.0, 2.0, 3.0],
        [0.0, 0.0, 0.0, 1.0],
    );
    plan.decode(&msg, &mut v).unwrap();
    let before = allocations();
    for _ in 0..100 {
        plan.decode(&msg, &mut v).unwrap();
    }
    assert_eq!(allocations() - before, 0);
    assert_eq!(v.get(0), [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0]);
}

fn pose_log(n: u64) -> Vec<u8> {
    build_mcap(None, Some(64 * 1024), |w| {
        let c = channel(
            w,
            "/ee",
            "geometry_msgs/msg/PoseStamped",
            "ros2msg",
            &common::pose_stamped_definition(),
            "cdr",
        );
        for t in 0..n {
            let m = common::pose_stamped(
                false,
                0,
                0,
                "base",
                [t as f64, 0.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
            );
            message(w, c, t, &m);
        }
    })
}

fn count_reading(bytes: &[u8]) -> (usize, usize) {
    let before = allocations();
    let reader = EventReader::new(bytes, &ReadOptions::default()).unwrap();
    let mut n = 0;
    for e in reader {
        if let Event::Pose(p) = e {
            n += usize::from(p.position[0] >= 0.0);
        }
    }
    (n, allocations() - before)
}

#[test]
fn reading_poses_allocates_a_bounded_amount() {
    let small = pose_log(20_000);
    let large = pose_log(80_000);
    let (n_small, a_small) = count_reading(&small);
    let (n_large, a_large) = count_reading(&large);
    assert_eq!((n_small, n_large), (20_000, 80_000));
    // Four times the messages, about the same allocations: none per message.
    assert!(
        a_large < a_small + 1_000,
        "{a_small} allocations for 20k poses, {a_large} for 80k"
    );
}
