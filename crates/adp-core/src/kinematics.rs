//! Forward kinematics of an action chunk (SPEC §2, commanded mode).
//!
//! An action step is `a = [Δx, Δy, Δz, Δφ, Δθ, Δψ, g]`. Each step becomes a rigid motion
//! `M_u = [R_u v_u; 0 1]` with `v_u = s_t·(Δx, Δy, Δz)` and `R_u` built from
//! `s_r·(Δφ, Δθ, Δψ)` (`s_t`, `s_r`: the controller's output scales, 1 by default), and
//! the end-effector pose is composed step by step from the chunk's start pose:
//!
//! - [`Frame::Body`]: `T_u = T_{u−1}·M_u` (the paper's default): `p ← p + R·v`, `R ← R·R_u`;
//! - [`Frame::World`]: `T_u = M_u·T_{u−1}`: `p ← R_u·p + v`, `R ← R_u·R`;
//! - [`Frame::Decoupled`]: `p ← p + v`, `R ← R_u·R` (world-frame rotation pivoting at the
//!   end effector: how robosuite's and LIBERO's `OSC_POSE` controller executes deltas,
//!   with `s_t = 0.05` m and `s_r = 0.5` rad by default there).
//!
//! ```
//! use adp_core::kinematics::{Frame, Kinematics, Pose, RotationParam};
//!
//! let fk = Kinematics { frame: Frame::Body, rotation: RotationParam::default(), ..Kinematics::default() };
//! // Two steps: 1 m along x, turning 90° about z, then 1 m along the (now rotated) x.
//! let chunk = [
//!     1.0, 0.0, 0.0, 0.0, 0.0, std::f64::consts::FRAC_PI_2, 0.0,
//!     1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
//! ];
//! let mut end = Pose::identity();
//! fk.compose_chunk(&mut end, &chunk, |_| {});
//! assert!((end.position - nalgebra::Vector3::new(1.0, 1.0, 0.0)).norm() < 1e-12);
//! ```

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

/// Number of values per action step: `[Δx, Δy, Δz, Δφ, Δθ, Δψ, g]`.
pub const ACTION_DIM: usize = 7;

/// The frame in which a step's delta is applied (SPEC §2).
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
pub enum Frame {
    /// Right-multiply: the delta is expressed in the end effector's own frame (paper).
    #[default]
    Body,
    /// Left-multiply: the delta is expressed in the world frame, rotating about its origin.
    World,
    /// World-frame translation, world-frame rotation pivoting at the end effector (OSC).
    Decoupled,
}

/// Order of elementary rotations for Euler angles. The angles are always `(Δφ, Δθ, Δψ)`
/// about `x`, `y`, `z`; the order names the product: `Xyz` is `R = Rx(Δφ)·Ry(Δθ)·Rz(Δψ)`,
/// `Zyx` is `R = Rz(Δψ)·Ry(Δθ)·Rx(Δφ)`.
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
#[serde(rename_all = "lowercase")]
#[strum(serialize_all = "lowercase")]
pub enum EulerOrder {
    /// `Rx·Ry·Rz` (the paper's default).
    #[default]
    Xyz,
    /// `Rx·Rz·Ry`.
    Xzy,
    /// `Ry·Rx·Rz`.
    Yxz,
    /// `Ry·Rz·Rx`.
    Yzx,
    /// `Rz·Rx·Ry`.
    Zxy,
    /// `Rz·Ry·Rx`.
    Zyx,
}

impl EulerOrder {
    /// All six Tait-Bryan orders.
    pub const ALL: [EulerOrder; 6] = [
        EulerOrder::Xyz,
        EulerOrder::Xzy,
        EulerOrder::Yxz,
        EulerOrder::Yzx,
        EulerOrder::Zxy,
        EulerOrder::Zyx,
    ];

    /// The axes (0 = x, 1 = y, 2 = z) in product order, left to right.
    pub fn axes(self) -> [usize; 3] {
        match self {
            EulerOrder::Xyz => [0, 1, 2],
            EulerOrder::Xzy => [0, 2, 1],
            EulerOrder::Yxz => [1, 0, 2],
            EulerOrder::Yzx => [1, 2, 0],
            EulerOrder::Zxy => [2, 0, 1],
            EulerOrder::Zyx => [2, 1, 0],
        }
    }

    /// The order's name, as the config spells it (`"xyz"`, ...).
    pub fn name(self) -> &'static str {
        self.into()
    }
}

/// How `(Δφ, Δθ, Δψ)` encode a rotation. Spelled `"xyz"`, …, `"zyx"` or `"axis-angle"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum RotationParam {
    /// Euler angles in the given order.
    Euler(EulerOrder),
    /// An axis-angle (rotation) vector: axis `r/‖r‖`, angle `‖r‖` (robosuite, LIBERO).
    AxisAngle,
}

impl Default for RotationParam {
    fn default() -> Self {
        RotationParam::Euler(EulerOrder::Xyz)
    }
}

impl std::fmt::Display for RotationParam {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RotationParam::Euler(order) => f.write_str(order.name()),
            RotationParam::AxisAngle => f.write_str("axis-angle"),
        }
    }
}

impl std::str::FromStr for RotationParam {
    type Err = crate::Error;
    fn from_str(s: &str) -> crate::Result<Self> {
        if s == "axis-angle" {
            return Ok(RotationParam::AxisAngle);
        }
        EulerOrder::ALL
            .into_iter()
            .find(|o| o.name() == s)
            .map(RotationParam::Euler)
            .ok_or_else(|| crate::Error::Value {
                name: "rotation",
                message: format!(
                    "expected one of \"xyz\", \"xzy\", \"yxz\", \"yzx\", \"zxy\", \"zyx\", \"axis-angle\"; got {s:?}"
                ),
            })
    }
}

impl TryFrom<String> for RotationParam {
    type Error = crate::Error;
    fn try_from(s: String) -> crate::Result<Self> {
        s.parse()
    }
}

impl From<RotationParam> for String {
    fn from(r: RotationParam) -> String {
        r.to_string()
    }
}

impl RotationParam {
    /// The rotation matrix of the angles `r = (Δφ, Δθ, Δψ)`.
    pub fn matrix(self, r: [f64; 3]) -> Matrix3<f64> {
        match self {
            RotationParam::AxisAngle => {
                *Rotation3::from_scaled_axis(Vector3::new(r[0], r[1], r[2])).matrix()
            }
            RotationParam::Euler(order) => {
                let [a, b, c] = order.axes();
                elementary(a, r[a]) * elementary(b, r[b]) * elementary(c, r[c])
            }
        }
    }
}

/// The elementary rotation about axis `axis` (0 = x, 1 = y, 2 = z) by `angle` radians.
pub fn elementary(axis: usize, angle: f64) -> Matrix3<f64> {
    let (s, c) = angle.sin_cos();
    match axis {
        0 => Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c),
        1 => Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c),
        _ => Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0),
    }
}

/// An end-effector pose `world_from_ee`: position in metres and rotation matrix.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position `p` in the world frame.
    pub position: Vector3<f64>,
    /// Orientation `R` (world from end effector).
    pub rotation: Matrix3<f64>,
}

impl Pose {
    /// The identity pose (the start pose when none is known).
    pub fn identity() -> Self {
        Pose {
            position: Vector3::zeros(),
            rotation: Matrix3::identity(),
        }
    }

    /// A pose from a position and a quaternion `[x, y, z, w]`, normalised here: any
    /// finite, non-zero quaternion gives a rotation matrix, `1e300` or `1e-300` components
    /// included (they are scaled by the largest before the norm is taken, which would
    /// overflow to ∞ or underflow to 0).
    pub fn from_quaternion(position: [f64; 3], quaternion_xyzw: [f64; 4]) -> Self {
        let largest = quaternion_xyzw.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        let [x, y, z, w] = quaternion_xyzw.map(|v| v / largest);
        let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        Pose {
            position: Vector3::from(position),
            rotation: *q.to_rotation_matrix().matrix(),
        }
    }

    /// Whether every entry is finite.
    pub fn is_finite(&self) -> bool {
        self.position.iter().all(|v| v.is_finite()) && self.rotation.iter().all(|v| v.is_finite())
    }

    /// Whether this is a rigid transform: finite, and `rotation` a rotation matrix
    /// (see [`is_rotation`]). An all-zero matrix, a scaling or a reflection is not.
    pub fn is_rigid(&self) -> bool {
        self.is_finite() && is_rotation(&self.rotation)
    }
}

/// How far from orthonormal (`RᵀR = I`, `det R = 1`) a composed rotation may drift: a
/// product of 10⁹ rotation matrices in f64 stays within about 10⁻⁷.
pub const ROTATION_TOLERANCE: f64 = 1e-6;

/// Whether `r` is a rotation matrix: finite, `max |RᵀR − I| ≤ ROTATION_TOLERANCE` and
/// `|det R − 1| ≤ ROTATION_TOLERANCE`.
///
/// ```
/// use adp_core::kinematics::{elementary, is_rotation};
/// use nalgebra::Matrix3;
/// assert!(is_rotation(&elementary(2, 0.3)));
/// assert!(!is_rotation(&Matrix3::zeros()));
/// assert!(!is_rotation(&Matrix3::from_diagonal_element(-1.0))); // a reflection
/// ```
pub fn is_rotation(r: &Matrix3<f64>) -> bool {
    r.iter().all(|v| v.is_finite())
        && (r.transpose() * r - Matrix3::identity()).amax() <= ROTATION_TOLERANCE
        && (r.determinant() - 1.0).abs() <= ROTATION_TOLERANCE
}

impl Default for Pose {
    fn default() -> Self {
        Pose::identity()
    }
}

/// Forward kinematics of action chunks: frame, rotation parameterisation, output scales.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Kinematics {
    /// Frame in which each delta is applied.
    pub frame: Frame,
    /// Parameterisation of the rotational part.
    pub rotation: RotationParam,
    /// Scale `s_t` applied to `(Δx, Δy, Δz)` (metres per unit action).
    pub translation_scale: f64,
    /// Scale `s_r` applied to `(Δφ, Δθ, Δψ)` (radians per unit action).
    pub rotation_scale: f64,
}

/// The kinematics in a few words: `body frame, xyz rotations`.
impl std::fmt::Display for Kinematics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} frame, {} rotations", self.frame, self.rotation)
    }
}

impl Default for Kinematics {
    fn default() -> Self {
        Kinematics {
            frame: Frame::Body,
            rotation: RotationParam::default(),
            translation_scale: 1.0,
            rotation_scale: 1.0,
        }
    }
}

impl Kinematics {
    /// The translation `v_u` of one action step.
    #[inline]
    pub fn translation(&self, action: &[f64; ACTION_DIM]) -> Vector3<f64> {
        Vector3::new(action[0], action[1], action[2]) * self.translation_scale
    }

    /// The rotation `R_u` of one action step.
    #[inline]
    pub fn step_rotation(&self, action: &[f64; ACTION_DIM]) -> Matrix3<f64> {
        let s = self.rotation_scale;
        self.rotation
            .matrix([action[3] * s, action[4] * s, action[5] * s])
    }

    /// Applies one action step to `pose` in this frame.
    pub fn apply(&self, pose: &mut Pose, action: &[f64; ACTION_DIM]) {
        let v = self.translation(action);
        let r = self.step_rotation(action);
        match self.frame {
            Frame::Body => {
                pose.position += pose.rotation * v;
                pose.rotation *= r;
            }
            Frame::World => {
                pose.position = r * pose.position + v;
                pose.rotation = r * pose.rotation;
            }
            Frame::Decoupled => {
                pose.position += v;
                pose.rotation = r * pose.rotation;
            }
        }
    }

    /// Composes a chunk (`ω × 7` values, row-major) onto `pose`, calling `visit` with the
    /// pose after each step. Trailing values short of a full step are ignored; callers
    /// validate the shape.
    pub fn compose_chunk(&self, pose: &mut Pose, chunk: &[f64], mut visit: impl FnMut(&Pose)) {
        for step in chunk.chunks_exact(ACTION_DIM) {
            let mut action = [0.0; ACTION_DIM];
            action.copy_from_slice(step);
            self.apply(pose, &action);
            visit(pose);
        }
    }

    /// Whether a rotation can change the length of a step in this frame: false for
    /// `body` and `decoupled` (`‖R·v‖ = ‖v‖`), true for `world` (positions rotate about
    /// the origin).
    pub fn rotations_move_steps(&self) -> bool {
        self.frame == Frame::World
    }
}
