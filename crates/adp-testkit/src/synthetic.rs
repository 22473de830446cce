//! Synthetic episodes: the project's bundled pick-and-place example ([`pick_and_place`]) and
//! random episodes with logging times for property tests ([`random`]).
//!
//! ## The pick-and-place example
//!
//! Five phases, as ADP expects them: a **fast reach** to the object, a **slow grasp**
//! (fine approach, gripper closes), a **lift**, a **fast transport**, and a **slow place**
//! (fine descent, gripper opens). The policy's commanded chunks are `ω × 7` deltas in
//! metres and radians (`[Δx, Δy, Δz, Δφ, Δθ, Δψ, g]`, body frame, Euler `xyz`); the observed
//! end-effector poses follow the commands through a first-order lag with a little
//! seeded noise, one pose at the start and one after each executed action, the way a
//! simulator's controller tracks its targets.
//!
//! ```
//! let episode = adp_testkit::synthetic::pick_and_place(7);
//! assert_eq!(episode.poses.len(), 1 + episode.chunks.len() * episode.omega);
//! assert_eq!(episode.phases.first(), Some(&"reach"));
//! ```

use crate::rng::Rng;

/// One observed end-effector pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObservedPose {
    /// Position in metres.
    pub position: [f64; 3],
    /// Orientation quaternion `[x, y, z, w]`.
    pub orientation: [f64; 4],
}

/// A synthetic episode: commanded chunks and the poses observed while executing them.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// Actions per chunk (ω).
    pub omega: usize,
    /// Commanded chunks, each `ω × 7` values, row-major.
    pub chunks: Vec<Vec<f64>>,
    /// The phase of each chunk: `reach`, `grasp`, `lift`, `transport`, `place`.
    pub phases: Vec<&'static str>,
    /// Observed poses: the start, then one after each executed action.
    pub poses: Vec<ObservedPose>,
}

/// `(phase, chunks, peak speed in metres per step, direction, gripper)` of each phase.
const PHASES: [(&str, usize, f64, [f64; 3], f64); 5] = [
    ("reach", 8, 0.020, [0.8, 0.5, -0.33], -1.0),
    ("grasp", 6, 0.004, [0.2, 0.1, -0.97], 1.0),
    ("lift", 4, 0.012, [0.0, 0.0, 1.0], 1.0),
    ("transport", 8, 0.022, [-0.6, 0.8, 0.0], 1.0),
    ("place", 6, 0.004, [0.1, -0.1, -0.99], -1.0),
];

/// Speed profile within a phase, as a share of its peak speed: coarse phases accelerate
/// and cruise; fine phases (grasp, place) decelerate chunk after chunk as the gripper
/// closes in.
fn profile(phase: &str, chunk: usize) -> f64 {
    match phase {
        "grasp" | "place" => 0.7f64.powi(chunk as i32),
        _ => (0.55 + 0.15 * chunk as f64).min(1.0),
    }
}

/// The bundled episode: 32 chunks of ω = 8, deterministic for a given `seed`.
pub fn pick_and_place(seed: u64) -> Episode {
    let omega = 8;
    let mut rng = Rng::from_state(seed ^ 0x5DEE_CE66_D1CE_F00D);
    let mut noise = move |scale: f64| rng.signed() * scale;
    let mut chunks = Vec::new();
    let mut phases = Vec::new();
    let mut target = [0.45, -0.10, 0.30];
    let mut position = target;
    let mut yaw: f64 = 0.0;
    let mut poses = vec![pose(position, yaw)];
    for (phase, count, speed, dir, gripper) in PHASES {
        let norm = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
        for j in 0..count {
            let mut chunk = Vec::with_capacity(omega * 7);
            let peak = speed * profile(phase, j);
            for _ in 0..omega {
                let s = peak * (1.0 + noise(0.1));
                let v = [
                    dir[0] / norm * s + noise(0.05 * peak),
                    dir[1] / norm * s + noise(0.05 * peak),
                    dir[2] / norm * s + noise(0.05 * peak),
                ];
                let dyaw = if phase == "grasp" || phase == "place" {
                    noise(0.02)
                } else {
                    noise(0.002)
                };
                chunk.extend_from_slice(&[
                    v[0],
                    v[1],
                    v[2],
                    noise(0.001),
                    noise(0.001),
                    dyaw,
                    gripper,
                ]);
                // The yaw-only rotation keeps body-frame translations close to world ones.
                let (s_yaw, c_yaw) = yaw.sin_cos();
                let world = [
                    c_yaw * v[0] - s_yaw * v[1],
                    s_yaw * v[0] + c_yaw * v[1],
                    v[2],
                ];
                for i in 0..3 {
                    target[i] += world[i];
                    // First-order tracking of the commanded target, plus sensor noise.
                    position[i] += 0.85 * (target[i] - position[i]) + noise(0.0002);
                }
                yaw += dyaw;
                poses.push(pose(position, yaw));
            }
            chunks.push(chunk);
            phases.push(phase);
        }
    }
    Episode {
        omega,
        chunks,
        phases,
        poses,
    }
}

fn pose(position: [f64; 3], yaw: f64) -> ObservedPose {
    let (s, c) = (yaw / 2.0).sin_cos();
    ObservedPose {
        position,
        orientation: [0.0, 0.0, s, c],
    }
}

/// A random episode with the log time of every message: what the end-to-end tests write
/// into logs and replay.
#[derive(Debug, Clone)]
pub struct TimedEpisode {
    /// Actions per chunk (ω).
    pub omega: usize,
    /// Commanded chunks of ω actions `[Δx, Δy, Δz, Δφ, Δθ, Δψ, g]`.
    pub chunks: Vec<Vec<[f64; 7]>>,
    /// Observed `(position, orientation [x, y, z, w])`: the start, then one after each action.
    pub poses: Vec<([f64; 3], [f64; 4])>,
    /// Log time of each chunk, ns.
    pub chunk_times: Vec<u64>,
    /// Log time of each pose, ns.
    pub pose_times: Vec<u64>,
}

impl TimedEpisode {
    /// The poses of window `w` (0-based) after its start pose.
    pub fn window_poses(&self, w: usize) -> &[([f64; 3], [f64; 4])] {
        &self.poses[w * self.omega + 1..=(w + 1) * self.omega]
    }
}

/// `windows` chunks of ω with speeds that rise and fall in phases (so that both states and
/// streak resets occur) in random directions; the observed poses follow the commands with
/// a lag. Chunks come every 20 ms after the previous window's last pose, poses every 50 ms.
///
/// ```
/// let e = adp_testkit::synthetic::random(3, 5, 8);
/// assert_eq!((e.chunks.len(), e.poses.len()), (5, 1 + 5 * 8));
/// assert!(e.chunk_times[0] < e.pose_times[1]);
/// ```
pub fn random(seed: u64, windows: usize, omega: usize) -> TimedEpisode {
    let mut rng = Rng::new(seed);
    let mut chunks = Vec::new();
    let mut pos = [0.4, 0.0, 0.3];
    let mut target = pos;
    let mut poses = vec![(pos, [0.0, 0.0, 0.0, 1.0])];
    let mut t = 1_000_000_000u64;
    let mut pose_times = vec![t];
    let mut chunk_times = Vec::new();
    for w in 0..windows {
        let phase = (w as f64 / 6.0).sin().abs();
        let speed = 0.002 + 0.02 * phase * (1.0 + 0.2 * rng.signed());
        let dir = [rng.signed(), rng.signed(), 0.3 * rng.signed()];
        let n = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2])
            .sqrt()
            .max(1e-9);
        t += 20_000_000;
        chunk_times.push(t);
        let mut chunk = Vec::new();
        for _ in 0..omega {
            let v = [
                dir[0] / n * speed + 0.0005 * rng.signed(),
                dir[1] / n * speed + 0.0005 * rng.signed(),
                dir[2] / n * speed + 0.0005 * rng.signed(),
            ];
            chunk.push([v[0], v[1], v[2], 0.001 * rng.signed(), 0.0, 0.0, 1.0]);
            for i in 0..3 {
                target[i] += v[i];
                pos[i] += 0.8 * (target[i] - pos[i]) + 0.0001 * rng.signed();
            }
            t += 50_000_000;
            pose_times.push(t);
            poses.push((pos, [0.0, 0.0, 0.0, 1.0]));
        }
        chunks.push(chunk);
    }
    TimedEpisode {
        omega,
        chunks,
        poses,
        chunk_times,
        pose_times,
    }
}
