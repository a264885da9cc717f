//! The cart with a double inverted pendulum: parameters, equations of motion, energies and the
//! linearisation about upright.
//!
//! This module is the one source of truth for the physics. Conventions are those of
//! [`bus_types`]: state `[x, x_dot, th1, th1_dot, th2, th2_dot]`, angles from upright, a positive
//! cart acceleration tilts the rods towards positive angles, input `u = x_ddot` in m/s^2.
//!
//! Equations of motion, in the corrected form of the paper's eqs (7)-(8) (eq 8 has a sign typo
//! in its `th1'^2` term: as printed it breaks the conservation of energy with `u = 0`, which
//! the physics tests check):
//!
//! ```text
//! a th1'' + b cos(th1-th2) th2'' = p1 (u cos th1 + g sin th1) - b th2'^2 sin(th1-th2)
//! b cos(th1-th2) th1'' + d th2'' = p2 (u cos th2 + g sin th2) + b th1'^2 sin(th1-th2)
//! a = (4/3 m1 + 4 m2 + 4 m3) l1^2,  b = 2 m2 l1 l2,  d = 4/3 m2 l2^2
//! p1 = (m1 + 2 m2 + 2 m3) l1,       p2 = m2 l2
//! ```
//!
//! `l1`, `l2` are half-lengths (pivot to centre of mass); `m3` is a point mass at the joint.
//!
//! A real rig adds joint friction, in the same coordinates and with the inertia unchanged:
//! joint 1 (cart to rod 1) acts on `th1'`, joint 2 (rod 1 to rod 2) on the relative rate
//! `w = th2' - th1'` with the reaction on rod 1:
//!
//! ```text
//! t1 = b1 th1' + c1 s(th1'),  t2 = b2 w + c2 s(w),  s(v) = tanh(v / COULOMB_WIDTH)
//! f1 <- f1 - t1 + t2,         f2 <- f2 - t2
//! ```
//!
//! so the rods lose energy at the rate `t1 th1' + t2 w` ([`Model::friction_power`]). The
//! actuator's lag and gain (`actuator_tau`, `actuator_gain`) are not part of these equations:
//! they sit between the command and the delivered `u` (see `simulator`).

use std::path::Path;

use nalgebra::{Matrix2, Matrix6, Vector2, Vector6};
use serde::{Deserialize, Serialize};

/// Full state `[x, x_dot, th1, th1_dot, th2, th2_dot]`.
pub type StateVector = Vector6<f64>;

/// Both rods hanging at rest below a cart at rest at the centre: where every run starts.
pub const HANGING: [f64; 6] = [
    0.0,
    0.0,
    std::f64::consts::PI,
    0.0,
    std::f64::consts::PI,
    0.0,
];

/// Physical parameters of the cart and rods (SI units). Defaults are the paper's Table 1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Cart mass, kg. Does not enter the dynamics (the input is the cart acceleration).
    pub m0: f64,
    /// Rod 1 mass, kg.
    pub m1: f64,
    /// Rod 1 half-length (pivot to centre of mass), m.
    pub l1: f64,
    /// Rod 2 mass, kg.
    pub m2: f64,
    /// Rod 2 half-length, m.
    pub l2: f64,
    /// Point mass at the joint between the rods, kg.
    pub m3: f64,
    /// Gravitational acceleration, m/s^2.
    pub g: f64,
    /// Viscous friction of joint 1 (cart to rod 1) on `th1'`, N m s/rad.
    pub joint1_viscous: f64,
    /// Viscous friction of joint 2 (rod 1 to rod 2) on `th2' - th1'`, N m s/rad.
    pub joint2_viscous: f64,
    /// Coulomb friction of joint 1, N m (a smoothed sign of width [`COULOMB_WIDTH`]).
    pub joint1_coulomb: f64,
    /// Coulomb friction of joint 2, N m.
    pub joint2_coulomb: f64,
    /// Time constant of the actuator's first-order lag from the commanded to the delivered
    /// cart acceleration, s (0 = none).
    pub actuator_tau: f64,
    /// Delivered over commanded cart acceleration in steady state (1 = exact).
    pub actuator_gain: f64,
}

/// Width of the smoothed sign of Coulomb friction, rad/s: `s(v) = tanh(v / COULOMB_WIDTH)`, so
/// the friction torque reaches 76 % of its level at 0.01 rad/s (a pure sign would make the
/// equations stiff at rest).
pub const COULOMB_WIDTH: f64 = 0.01;

impl Default for Params {
    fn default() -> Self {
        Self::TABLE_1
    }
}

/// Why a parameter set was refused.
#[derive(Debug, thiserror::Error)]
pub enum ParamsError {
    // The io error is in the message, not a `source`: a chain printer would say it twice.
    #[error("cannot read parameter file {path}: {error}")]
    Io {
        path: String,
        error: crate::input_file::InputFileError,
    },
    #[error("parameter file {path}: {message}")]
    Parse { path: String, message: String },
    #[error(
        "parameter {name} = {} is not physical: it must be a finite number in \
         [{lower}, {upper}]{unit}",
        readable(*.value)
    )]
    NotPhysical {
        name: &'static str,
        value: f64,
        lower: f64,
        upper: f64,
        unit: &'static str,
    },
}

impl Params {
    /// The paper's Table 1 (g = 9.8 as in the paper).
    pub const TABLE_1: Self = Self {
        m0: 1.32,
        m1: 0.04,
        l1: 0.0775,
        m2: 0.132,
        l2: 0.25,
        m3: 0.208,
        g: 9.8,
        joint1_viscous: 0.0,
        joint2_viscous: 0.0,
        joint1_coulomb: 0.0,
        joint2_coulomb: 0.0,
        actuator_tau: 0.0,
        actuator_gain: 1.0,
    };

    /// The keys of a parameter file, in order.
    pub const KEYS: [&'static str; 13] = [
        "m0",
        "m1",
        "l1",
        "m2",
        "l2",
        "m3",
        "g",
        "joint1_viscous",
        "joint2_viscous",
        "joint1_coulomb",
        "joint2_coulomb",
        "actuator_tau",
        "actuator_gain",
    ];

    /// The rig has joint friction.
    pub fn has_friction(&self) -> bool {
        self.joint1_viscous != 0.0
            || self.joint2_viscous != 0.0
            || self.joint1_coulomb != 0.0
            || self.joint2_coulomb != 0.0
    }

    /// The actuator is not ideal (a lag or a gain error).
    pub fn has_actuator_dynamics(&self) -> bool {
        self.actuator_tau != 0.0 || self.actuator_gain != 1.0
    }

    /// Parses a TOML table with any of [`Params::KEYS`]; missing keys keep their Table 1 value
    /// (no friction, an ideal actuator), unknown keys are refused. `origin` names the source in
    /// errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ParamsError> {
        let params: Self = toml::from_str(text).map_err(|e| ParamsError::Parse {
            path: origin.to_owned(),
            message: e.message().to_owned()
                + &e.span()
                    .map(|s| format!(" (at line {})", line_of(text, s.start)))
                    .unwrap_or_default(),
        })?;
        params.validate()?;
        Ok(params)
    }

    /// Reads and validates a parameter file (see [`Params::from_toml_str`]): a regular file of
    /// at most [`CONFIG_LIMIT`](crate::input_file::CONFIG_LIMIT) bytes (1 MiB).
    pub fn from_file(path: &Path) -> Result<Self, ParamsError> {
        crate::input_file::parse_config(
            path,
            |path, error| ParamsError::Io { path, error },
            Self::from_toml_str,
        )
    }

    /// The physical range of each key, `(key, lower, upper, unit)`, in the order of
    /// [`Params::KEYS`]: a laboratory cart and rods, generously. Masses and lengths below the
    /// lower bounds are not rods (and at 1e-300 the mass matrix vanishes in double precision).
    pub const RANGES: [(&'static str, f64, f64, &'static str); 13] = [
        ("m0", 1e-6, 1e3, " kg"),
        ("m1", 1e-6, 1e3, " kg"),
        ("l1", 1e-6, 1e2, " m"),
        ("m2", 1e-6, 1e3, " kg"),
        ("l2", 1e-6, 1e2, " m"),
        // The joint mass may be absent.
        ("m3", 0.0, 1e3, " kg"),
        ("g", 0.1, 100.0, " m/s^2"),
        ("joint1_viscous", 0.0, 1.0, " N m s/rad"),
        ("joint2_viscous", 0.0, 1.0, " N m s/rad"),
        ("joint1_coulomb", 0.0, 1.0, " N m"),
        ("joint2_coulomb", 0.0, 1.0, " N m"),
        ("actuator_tau", 0.0, 1.0, " s"),
        ("actuator_gain", 0.05, 20.0, ""),
    ];

    /// The values, in the order of [`Params::KEYS`].
    pub fn values(&self) -> [f64; 13] {
        [
            self.m0,
            self.m1,
            self.l1,
            self.m2,
            self.l2,
            self.m3,
            self.g,
            self.joint1_viscous,
            self.joint2_viscous,
            self.joint1_coulomb,
            self.joint2_coulomb,
            self.actuator_tau,
            self.actuator_gain,
        ]
    }

    /// Refuses a value that is not finite or outside its [`Params::RANGES`].
    pub fn validate(&self) -> Result<(), ParamsError> {
        for ((name, lower, upper, unit), value) in Self::RANGES.into_iter().zip(self.values()) {
            if !(value.is_finite() && (lower..=upper).contains(&value)) {
                return Err(ParamsError::NotPhysical {
                    name,
                    value,
                    lower,
                    upper,
                    unit,
                });
            }
        }
        Ok(())
    }

    /// The lumped coefficients of the equations of motion.
    pub fn coefficients(&self) -> Coefficients {
        let Self {
            m1,
            l1,
            m2,
            l2,
            m3,
            g,
            ..
        } = *self;
        Coefficients {
            a: (4.0 / 3.0 * m1 + 4.0 * m2 + 4.0 * m3) * l1 * l1,
            b: 2.0 * m2 * l1 * l2,
            d: 4.0 / 3.0 * m2 * l2 * l2,
            p1: (m1 + 2.0 * m2 + 2.0 * m3) * l1,
            p2: m2 * l2,
            g,
        }
    }
}

/// `value` as `{}` prints it, or in exponent form when that is long (1e-300, not 302 digits).
pub fn readable(value: f64) -> String {
    let plain = value.to_string();
    if plain.len() > 24 {
        format!("{value:e}")
    } else {
        plain
    }
}

fn line_of(text: &str, byte: usize) -> usize {
    text[..byte.min(text.len())].matches('\n').count() + 1
}

/// Lumped coefficients of the equations of motion (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coefficients {
    /// Inertia of rod 1 and what sits on its tip, about the pivot, kg m^2.
    pub a: f64,
    /// Coupling inertia between the rods, kg m^2.
    pub b: f64,
    /// Inertia of rod 2 about the joint, kg m^2.
    pub d: f64,
    /// First moment of rod 1 and what sits on its tip about the pivot, kg m.
    pub p1: f64,
    /// First moment of rod 2 about the joint, kg m.
    pub p2: f64,
    /// Gravitational acceleration, m/s^2.
    pub g: f64,
}

/// The plant model: parameters with their coefficients computed once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Model {
    params: Params,
    c: Coefficients,
    friction: bool,
}

impl Model {
    /// A model for `params` (assumed validated).
    pub fn new(params: Params) -> Self {
        Self {
            params,
            c: params.coefficients(),
            friction: params.has_friction(),
        }
    }

    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The lumped coefficients.
    pub fn coefficients(&self) -> &Coefficients {
        &self.c
    }

    /// The mass matrix of the rod coordinates at angles `th1`, `th2`.
    pub fn mass_matrix(&self, th1: f64, th2: f64) -> Matrix2<f64> {
        let off = self.c.b * (th1 - th2).cos();
        Matrix2::new(self.c.a, off, off, self.c.d)
    }

    /// Angular accelerations `(th1'', th2'')` at state `s` under cart acceleration `u`.
    #[inline]
    pub fn angular_accelerations(&self, s: &StateVector, u: f64) -> (f64, f64) {
        let Coefficients { a, b, d, p1, p2, g } = self.c;
        let (th1, w1, th2, w2) = (s[2], s[3], s[4], s[5]);
        let (sin1, cos1) = th1.sin_cos();
        let (sin2, cos2) = th2.sin_cos();
        // Angle-difference identities: two sin_cos calls instead of three on the hot path.
        let sin12 = sin1 * cos2 - cos1 * sin2;
        let cos12 = cos1 * cos2 + sin1 * sin2;
        let mut f1 = p1 * (u * cos1 + g * sin1) - b * w2 * w2 * sin12;
        let mut f2 = p2 * (u * cos2 + g * sin2) + b * w1 * w1 * sin12;
        if self.friction {
            // Branch, not `+ 0.0`: a frictionless model stays bit for bit what it was.
            let (t1, t2) = self.friction_torques(w1, w2);
            f1 += t2 - t1;
            f2 -= t2;
        }
        // Cramer's rule on the 2x2 mass matrix; its determinant a d - b^2 cos^2 > 0 always.
        let off = b * cos12;
        let det = a * d - off * off;
        ((d * f1 - off * f2) / det, (a * f2 - off * f1) / det)
    }

    /// Friction torques `(t1, t2)` of joints 1 and 2 at rod rates `w1`, `w2`, N m: `t1` opposes
    /// `th1'`, `t2` opposes the relative rate `th2' - th1'`.
    #[inline]
    pub fn friction_torques(&self, w1: f64, w2: f64) -> (f64, f64) {
        let p = &self.params;
        let rel = w2 - w1;
        let t1 = p.joint1_viscous * w1 + p.joint1_coulomb * (w1 / COULOMB_WIDTH).tanh();
        let t2 = p.joint2_viscous * rel + p.joint2_coulomb * (rel / COULOMB_WIDTH).tanh();
        (t1, t2)
    }

    /// The power the joints' friction takes out of the rods at state `s`, W (>= 0).
    pub fn friction_power(&self, s: &StateVector) -> f64 {
        let (t1, t2) = self.friction_torques(s[3], s[5]);
        t1 * s[3] + t2 * (s[5] - s[3])
    }

    /// Time derivative of the state under cart acceleration `u`.
    #[inline]
    pub fn derivative(&self, s: &StateVector, u: f64) -> StateVector {
        let (acc1, acc2) = self.angular_accelerations(s, u);
        StateVector::new(s[1], u, s[3], acc1, s[5], acc2)
    }

    /// Change of the rod rates when the cart velocity jumps by `dv` (an end stop): the impulsive
    /// form of the equations of motion, `M dq' = [p1 cos th1, p2 cos th2] dv`.
    pub fn rate_jump(&self, s: &StateVector, dv: f64) -> (f64, f64) {
        let rhs = Vector2::new(self.c.p1 * s[2].cos(), self.c.p2 * s[4].cos()) * dv;
        let jump = self
            .mass_matrix(s[2], s[4])
            .lu()
            .solve(&rhs)
            .unwrap_or_else(Vector2::zeros);
        (jump[0], jump[1])
    }

    /// Kinetic energy of the rods relative to the cart, J.
    pub fn kinetic_energy(&self, s: &StateVector) -> f64 {
        let Coefficients { a, b, d, .. } = self.c;
        let (th1, w1, th2, w2) = (s[2], s[3], s[4], s[5]);
        0.5 * a * w1 * w1 + b * (th1 - th2).cos() * w1 * w2 + 0.5 * d * w2 * w2
    }

    /// Potential energy of the rods, J, zero with both rods level with the pivot.
    pub fn potential_energy(&self, s: &StateVector) -> f64 {
        self.c.g * (self.c.p1 * s[2].cos() + self.c.p2 * s[4].cos())
    }

    /// Energy of the rods in the cart's frame, J. Conserved whenever `u = 0`.
    pub fn energy(&self, s: &StateVector) -> f64 {
        self.kinetic_energy(s) + self.potential_energy(s)
    }

    /// The upright linearisation of the rod dynamics, `th'' = H th + G u`.
    pub fn upright_h_g(&self) -> (Matrix2<f64>, Vector2<f64>) {
        let Coefficients { a, b, d, p1, p2, g } = self.c;
        let inv = Matrix2::new(a, b, b, d)
            .try_inverse()
            .expect("upright mass matrix is positive definite");
        let h = inv * Matrix2::new(p1 * g, 0.0, 0.0, p2 * g);
        let gv = inv * Vector2::new(p1, p2);
        (h, gv)
    }

    /// The full upright linearisation `s' = A s + B u` of the six-state model.
    pub fn upright_linearisation(&self) -> (Matrix6<f64>, Vector6<f64>) {
        let (h, gv) = self.upright_h_g();
        let mut a = Matrix6::zeros();
        a[(0, 1)] = 1.0;
        a[(2, 3)] = 1.0;
        a[(4, 5)] = 1.0;
        for (row, i) in [(3, 0), (5, 1)] {
            a[(row, 2)] = h[(i, 0)];
            a[(row, 4)] = h[(i, 1)];
        }
        let b = Vector6::new(0.0, 1.0, 0.0, gv[0], 0.0, gv[1]);
        (a, b)
    }
}

impl Default for Model {
    fn default() -> Self {
        Self::new(Params::TABLE_1)
    }
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(theta: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let w = (theta + PI).rem_euclid(TAU) - PI;
    if w <= -PI { w + TAU } else { w }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coefficients_match_the_notes() {
        let (h, g) = Model::default().upright_h_g();
        let expected_h = Matrix2::new(89.494, -24.611, -41.615, 40.844);
        assert!((h - expected_h).abs().max() < 1e-3, "H = {h}");
        assert!(
            (g[0] - 6.6207).abs() < 1e-4 && (g[1] + 0.07864).abs() < 1e-5,
            "G = {g}"
        );
    }

    #[test]
    fn wrap_angle_maps_into_half_open_interval() {
        use std::f64::consts::PI;
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-15);
        assert!((wrap_angle(3.0 * PI + 0.1) - (-PI + 0.1)).abs() < 1e-12);
        assert!((wrap_angle(-0.2) + 0.2).abs() < 1e-15);
    }

    #[test]
    fn partial_parameter_file_keeps_table_1_for_missing_keys() {
        let p = Params::from_toml_str("m2 = 0.15\n", "test").unwrap();
        assert_eq!(p.m2, 0.15);
        assert_eq!(p.l1, Params::TABLE_1.l1);
    }

    #[test]
    fn every_key_has_a_range_that_holds_table_1() {
        let names: Vec<&str> = Params::RANGES.iter().map(|r| r.0).collect();
        assert_eq!(names, Params::KEYS);
        assert!(Params::TABLE_1.validate().is_ok());
    }

    #[test]
    fn a_value_outside_its_range_is_refused_naming_key_value_and_range() {
        let err = |text: &str| {
            Params::from_toml_str(text, "p.toml")
                .unwrap_err()
                .to_string()
        };
        assert_eq!(
            err("l1 = 1e-300"),
            "parameter l1 = 1e-300 is not physical: it must be a finite number in \
             [0.000001, 100] m"
        );
        assert!(err("g = 1e-300").contains("g = 1e-300 is not physical"));
        assert!(err("g = 1e-300").ends_with("in [0.1, 100] m/s^2"));
        assert!(err("g = 101").contains("g = 101 is not physical"));
        assert!(err("m1 = 1e308").contains("m1 = 1e308 is not physical"));
        assert!(err("actuator_gain = 0.04").ends_with("in [0.05, 20]"));
        // The bounds themselves are inside.
        assert!(Params::from_toml_str("m1 = 1e-6\nl2 = 100\ng = 0.1\n", "p.toml").is_ok());
    }
}
