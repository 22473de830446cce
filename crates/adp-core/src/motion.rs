//! The motion δ of one window (SPEC §2).
//!
//! Over a window's points `p_0 … p_n` (the start, then one after each action):
//!
//! - [`Distance::Arc`]: `δ = Σ_t ‖p_{t+1} − p_t‖`, counting every step (the paper's sum
//!   stops one short; this project counts every action). Steps shorter than `min_step`
//!   count as 0 (the reference's `min_delta_pos`).
//! - [`Distance::Net`]: `δ = ‖p_n − p_0‖` (the reference's default). `min_step` does not
//!   apply.
//! - [`Distance::Hypot`]: `δ = sqrt(d² + (L·θ)²)`, `d` from `net` or `arc`, `θ` the angle
//!   between the first and last orientation (or the sum of per-step angles), `L` a lever
//!   arm in metres. Needs orientations.
//! - fewer than two points: `δ = 0`.
//!
//! Arithmetic is bit for bit the reference's numpy code: a step length is
//! `sqrt((x·x + y·y) + z·z)` with no fused multiply-add, and steps are summed in numpy's
//! pairwise order ([`pairwise_sum`]). Exact ties decide windows (a still arm gives δ = 0
//! window after window), so this matters.
//!
//! ```
//! use adp_core::motion::{Distance, Motion};
//!
//! let points = [[0.0, 0.0, 0.0], [3.0, 4.0, 0.0], [3.0, 4.0, 12.0]];
//! let arc = Motion { distance: Distance::Arc, ..Motion::default() };
//! let net = Motion { distance: Distance::Net, ..Motion::default() };
//! assert_eq!(arc.of_positions(&points), 17.0);
//! assert_eq!(net.of_positions(&points), 13.0);
//! ```

use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// How a window's points become one distance.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    Serialize,
    Deserialize,
    strum::Display,
    strum::IntoStaticStr,
    strum::VariantArray,
)]
#[serde(rename_all = "kebab-case")]
#[strum(serialize_all = "kebab-case")]
pub enum Distance {
    /// Path length: the sum of step lengths.
    #[default]
    Arc,
    /// Net displacement: first to last point.
    Net,
    /// Translation and rotation combined through a lever arm.
    Hypot,
}

/// How `hypot` measures its translational and rotational parts.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    Serialize,
    Deserialize,
    strum::Display,
    strum::IntoStaticStr,
    strum::VariantArray,
)]
#[serde(rename_all = "kebab-case")]
#[strum(serialize_all = "kebab-case")]
pub enum Accumulation {
    /// First to last.
    #[default]
    Net,
    /// Summed per step.
    Sum,
}

/// The motion measure: distance, minimum step, and `hypot`'s lever arm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Motion {
    /// Which distance.
    pub distance: Distance,
    /// Steps shorter than this (metres) count as 0 in `arc` sums.
    pub min_step: f64,
    /// Lever arm `L` in metres for `hypot`.
    pub lever_arm: f64,
    /// `hypot`'s translational part.
    pub hypot_position: Accumulation,
    /// `hypot`'s rotational part.
    pub hypot_angle: Accumulation,
}

impl Default for Motion {
    fn default() -> Self {
        Motion {
            distance: Distance::Arc,
            min_step: 0.0,
            lever_arm: 0.15,
            hypot_position: Accumulation::Net,
            hypot_angle: Accumulation::Net,
        }
    }
}

/// The length of `b − a`: `sqrt((x·x + y·y) + z·z)`, evaluated in that order.
#[inline]
pub fn step_length(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    norm3(b[0] - a[0], b[1] - a[1], b[2] - a[2])
}

/// `sqrt((x·x + y·y) + z·z)`, evaluated in that order (no fused multiply-add).
#[inline]
pub fn norm3(x: f64, y: f64, z: f64) -> f64 {
    ((x * x + y * y) + z * z).sqrt()
}

/// Sum in numpy's pairwise order (`np.sum` of a contiguous float64 array): fewer than 8
/// terms left to right; up to 128 terms eight interleaved partial sums
/// `r[j] = v[j] + v[j+8] + …`, combined as `((r0+r1)+(r2+r3))+((r4+r5)+(r6+r7))`, then the
/// leftover tail left to right; longer arrays split in two (the first half a multiple of 8)
/// and recurse.
///
/// ```
/// let v: Vec<f64> = (0..20).map(|i| 0.1 * i as f64).collect();
/// assert!((adp_core::motion::pairwise_sum(&v) - 19.0).abs() < 1e-12);
/// ```
pub fn pairwise_sum(v: &[f64]) -> f64 {
    pairwise_sum_by(v, |x| x)
}

/// [`pairwise_sum`] of `f(v[i])`, without materialising the mapped values.
pub fn pairwise_sum_by(v: &[f64], f: impl Fn(f64) -> f64 + Copy) -> f64 {
    let n = v.len();
    if n < 8 {
        let mut res = 0.0;
        for &x in v {
            res += f(x);
        }
        res
    } else if n <= 128 {
        let mut r = [0.0; 8];
        for (r, &x) in r.iter_mut().zip(v) {
            *r = f(x);
        }
        let blocks = n - n % 8;
        let mut i = 8;
        while i < blocks {
            for j in 0..8 {
                r[j] += f(v[i + j]);
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for &x in &v[blocks..] {
            res += f(x);
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        pairwise_sum_by(&v[..n2], f) + pairwise_sum_by(&v[n2..], f)
    }
}

/// The rotation angle of `R` in radians: `acos((tr R − 1) / 2)`, clamped.
pub fn rotation_angle(r: &Matrix3<f64>) -> f64 {
    ((r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
}

impl Motion {
    /// Whether this measure needs orientations (`hypot`).
    pub fn needs_orientation(&self) -> bool {
        self.distance == Distance::Hypot
    }

    /// δ of a list of positions (no orientations; `hypot` is measured as if θ = 0).
    pub fn of_positions(&self, points: &[[f64; 3]]) -> f64 {
        let mut window = WindowMotion::default();
        for p in points {
            window.push(p, None);
        }
        window.delta(self)
    }
}

/// Running state of one window's motion: the first and last point and the step lengths,
/// with buffers reused from window to window (no allocation once warm).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct WindowMotion {
    first: Option<([f64; 3], Option<Matrix3<f64>>)>,
    last: Option<([f64; 3], Option<Matrix3<f64>>)>,
    #[serde(with = "crate::serde_float::vec")]
    steps: Vec<f64>,
    #[serde(with = "crate::serde_float::vec")]
    angle_steps: Vec<f64>,
    points: usize,
    missing_orientation: bool,
}

impl WindowMotion {
    /// An empty window whose buffers hold `steps` steps without reallocating.
    pub fn with_capacity(steps: usize) -> Self {
        WindowMotion {
            steps: Vec::with_capacity(steps),
            ..WindowMotion::default()
        }
    }

    /// Number of points pushed so far.
    pub fn points(&self) -> usize {
        self.points
    }

    /// Whether a restored (deserialised) window is consistent: one step length per pair
    /// of points, a first and a last point exactly when there are points, finite
    /// positions; with `orientation` (the distance needs one) every point holds a
    /// rotation matrix and every step its angle in `[0, π]`, without it none does.
    pub fn is_consistent(&self, orientation: bool) -> bool {
        let point_ok = |p: &Option<([f64; 3], Option<Matrix3<f64>>)>| {
            p.as_ref().is_none_or(|(p, r)| {
                p.iter().all(|v| v.is_finite())
                    && match r {
                        Some(r) => orientation && crate::kinematics::is_rotation(r),
                        None => !orientation,
                    }
            })
        };
        let ends = match self.points {
            0 => self.first.is_none() && self.last.is_none(),
            _ => self.first.is_some() && self.last.is_some(),
        };
        let steps = self.points.saturating_sub(1);
        let angles_ok = if orientation {
            self.angle_steps.len() == steps
                && self
                    .angle_steps
                    .iter()
                    .all(|a| (0.0..=std::f64::consts::PI).contains(a))
        } else {
            self.angle_steps.is_empty()
        };
        ends && point_ok(&self.first)
            && point_ok(&self.last)
            && self.steps.len() == steps
            && angles_ok
            && self.missing_orientation == (!orientation && self.points > 0)
            && self.steps.iter().all(|s| *s >= 0.0) // NaN fails; an overflowed +Inf step is reachable
    }

    /// Adds the next point (position, optional orientation). The caller checks finiteness.
    #[inline]
    pub fn push(&mut self, position: &[f64; 3], rotation: Option<&Matrix3<f64>>) {
        if rotation.is_none() {
            self.missing_orientation = true;
        }
        let rotation = rotation.copied();
        if let Some((last_p, last_r)) = &self.last {
            self.steps.push(step_length(last_p, position));
            if let (Some(a), Some(b)) = (last_r, &rotation) {
                self.angle_steps.push(rotation_angle(&(a.transpose() * b)));
            }
        } else {
            self.first = Some((*position, rotation));
        }
        self.last = Some((*position, rotation));
        self.points += 1;
    }

    /// Adds a step whose length is known (commanded mode, where `‖R·v‖ = ‖v‖`): counts as a
    /// point after the previous one. Net distances are not available after this.
    #[inline]
    pub fn push_step_length(&mut self, length: f64) {
        if self.points == 0 {
            self.points = 1;
        }
        self.steps.push(length);
        self.points += 1;
    }

    /// Whether a point lacked an orientation.
    pub fn missing_orientation(&self) -> bool {
        self.missing_orientation
    }

    /// The window's δ under `motion`.
    pub fn delta(&self, motion: &Motion) -> f64 {
        if self.points < 2 {
            return 0.0;
        }
        match motion.distance {
            Distance::Arc => self.arc(motion.min_step),
            Distance::Net => self.net(),
            Distance::Hypot => {
                let d = match motion.hypot_position {
                    Accumulation::Net => self.net(),
                    Accumulation::Sum => self.arc(motion.min_step),
                };
                let theta = match motion.hypot_angle {
                    Accumulation::Net => match (&self.first, &self.last) {
                        (Some((_, Some(a))), Some((_, Some(b)))) => {
                            rotation_angle(&(a.transpose() * b))
                        }
                        _ => 0.0,
                    },
                    Accumulation::Sum => pairwise_sum(&self.angle_steps),
                };
                let l = motion.lever_arm * theta;
                (d * d + l * l).sqrt()
            }
        }
    }

    fn arc(&self, min_step: f64) -> f64 {
        if min_step > 0.0 {
            pairwise_sum_by(&self.steps, |s| if s < min_step { 0.0 } else { s })
        } else {
            pairwise_sum(&self.steps)
        }
    }

    fn net(&self) -> f64 {
        match (&self.first, &self.last) {
            (Some((a, _)), Some((b, _))) => step_length(a, b),
            _ => 0.0,
        }
    }

    /// Starts the next window: it begins at this window's last point (windows share their
    /// boundary point), or empty when `carry` is false.
    pub fn restart(&mut self, carry: bool) {
        let last = if carry { self.last.take() } else { None };
        self.steps.clear();
        self.angle_steps.clear();
        self.first = None;
        self.last = None;
        self.points = 0;
        self.missing_orientation = false;
        if let Some((p, r)) = last {
            self.push(&p, r.as_ref());
        }
    }
}
