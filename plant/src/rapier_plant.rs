//! A second plant on an independent physics engine: the cart and two rods built as a rapier
//! multibody (`rapier2d-f64`), not from our equations of motion.
//!
//! # The mechanism
//!
//! A reduced-coordinate multibody: a fixed ground root, a prismatic joint (the cart, along x), a
//! revolute joint at the cart (rod 1), a fixed joint at rod 1's tip carrying the joint mass `m3`
//! as its own body, and a revolute joint there (rod 2). Each rod is a body of mass `m_i` with the
//! inertia of a uniform rod of length `2 l_i` about its centre; the bodies have no colliders, so
//! nothing collides. Gravity is `(0, -g)`; the default joint damping rapier puts on revolute
//! joints (0.1) is removed. Only [`Params`] feeds the engine: masses, lengths, `g`. Nothing of
//! `model::Model` is used to step it.
//!
//! # Driving the cart by acceleration
//!
//! The cart is servoed by a prismatic velocity motor with unbounded force and no compliance
//! (infinite damping factor, zero stiffness): each engine step the motor's target is the
//! commanded cart velocity integrated from `u`, and the engine's constraint solver applies
//! whatever impulse the cart needs to reach it, through the multibody's joint-space inverse mass,
//! so the rods receive the matching reaction. The cart mass `m0` is in the multibody but, as in
//! the model, does not matter. Why this over the alternatives:
//! * a very heavy cart pushed with `F = (M + rods) u` is off by the rods' reaction over `M`, and
//!   an end stop would need a hand-made impulse. Measured (`examples/rapier_heavy_cart.rs`, one
//!   rapier step per period with 8 solver sub-steps): with M = 1e3 kg the hanging oscillation is
//!   5e-4 rad off RK4 after 10 s (15 times the motor's error), with M = 1e6 kg it matches the
//!   motor (3.3e-5 rad) with the cart velocity off by up to 6e-7 m/s; it costs about half as
//!   much (one pipeline step per period instead of 8), the one thing it has for it;
//! * a kinematic cart joint is left out of rapier's joint-space solve: the engine only sees its
//!   velocity change, not an acceleration to react to, so the rods would be carried along with
//!   unchanged joint rates instead of swinging (the `p cos th u` term would be lost).
//!
//! The error it causes: the cart velocity is piecewise constant over an engine step (it steps by
//! `u h` at the start of each step of length `h`, as in any semi-implicit Euler scheme), so `x`
//! leads the exact ramp by `h/2 (v - v0)` and the rods see the acceleration as an impulse train at
//! `1/h`. The cart velocity matches the commanded integral of `u` to rounding (see the tests).
//!
//! # End stops
//!
//! As in [`crate::Simulator`]: at a rail end the cart stops dead and stays while the command
//! pushes outwards. Here the motor target is chosen to land the cart exactly on the rail in the
//! engine step that would cross it, and is zero from then on, so the stop takes two engine steps
//! (`h` each) instead of an instant; the rods get the impulse from the engine.
//!
//! # What differs from the RK4 model, and why
//!
//! * Integration: rapier integrates the multibody by semi-implicit (symplectic) Euler with a
//!   semi-implicit Coriolis term, first order in `h`, against our fourth-order RK4. The
//!   difference is mostly a phase error that grows with time and with the energy of the motion,
//!   and halves with each doubling of the sub-steps. Measured with the default 8 sub-steps
//!   (`h` = 125 us) against `Simulator` (RK4 x 4 per 1 ms), worst over the run
//!   (`cargo run --release -p plant --example rapier_agreement`):
//!
//!   | open-loop case                                   | horizon | angles   | x       |
//!   |--------------------------------------------------|---------|----------|---------|
//!   | small oscillation from hanging, u = 0            | 10 s    | 3.2e-5   | 0       |
//!   | hanging, u = 2 cos(pi t)                          | 10 s    | 2.7e-4   | 4.0e-5  |
//!   | hanging, u = 8 cos(5 pi t)                        | 10 s    | 1.1e-3   | 3.2e-5  |
//!   | near upright (0.1, 0.05), u = 3 for 0.2 s         | 0.5 s   | 3.1e-3   | 3.8e-5  |
//!   | large angles (2, -1), u = 0                       | 2 s     | 2.6e-2   | 0       |
//!   | large angles (2, -1), u = 0                       | 5 s     | 0.46     | 0       |
//!   | end stop, u = 15 from hanging                     | 1 s     | 7.4e-3   | 2.4e-4  |
//!
//!   Chaotic motion (large angles, or resonant forcing near the slow mode) amplifies any
//!   difference, so agreement there is only meaningful over a short horizon. The energy drift
//!   with u = 0 from (2, -1) rad is 1.7e-3 J over 5 s (1e-3 of the swing-up energy), against
//!   about 1e-11 relative for RK4.
//! * Constraints: in reduced coordinates the revolute and fixed joints hold exactly (no drift, no
//!   stabilisation); only the cart motor is a solver constraint, and it is solved exactly (one
//!   row, no compliance): the cart velocity equals the integrated command to 1e-19 m/s.
//! * The cart: its acceleration is applied as a velocity step per engine step (see above), so
//!   `x` differs by `h/2 (v - v0)` (the 4e-5 m above) and the rods see an impulse train.
//! * Arithmetic: both are f64. Angles are rapier's joint coordinates, accumulated (not wrapped).
//!
//! # Cost
//!
//! One engine step per sub-step: about 46-52 us per 1 ms period with 8 sub-steps, 20-27 us
//! with 4 (release build, on the 2-vCPU VM with other builds running, so an upper figure).
//! rapier allocates inside every step, about 12 times (500 bytes) per engine step, 98 times per
//! period with 8 sub-steps (the solver's per-step vectors, a fresh LU factorisation of the
//! joint-space mass matrix, clones in its energy guard when the rods move); this wrapper itself
//! allocates nothing per step.

use rapier2d_f64::prelude::{
    FixedJointBuilder, JointAxis, MassProperties, MultibodyJointHandle, PhysicsWorld,
    PrismaticJointBuilder, RevoluteJointBuilder, RigidBodyBuilder, RigidBodyHandle, Vector,
};

use crate::backend::{Backend, BackendInfo, Health, Reading};
use crate::model::{Params, StateVector};
use crate::simulator::{Limits, StepReport};

/// Engine steps per 1 ms control period by default, chosen by measurement
/// (`examples/rapier_agreement.rs`): the error is first order in the step, and 8 (125 us) keeps
/// a hanging oscillation within 3e-5 rad of RK4 over 10 s and a push near upright within 3e-3 rad,
/// for about 46 us of CPU per period; the tests' tolerances assume it.
pub const DEFAULT_ENGINE_SUBSTEPS: u32 = 8;

/// Refuses parameters the multibody does not model: joint friction (its revolute joints are
/// frictionless) and the actuator's lag and gain (the cart follows the command itself). The
/// error is one line naming the first such key and its value. Every entry point that builds a
/// rapier plant from user parameters calls this first.
pub fn check_params(params: &Params) -> Result<(), String> {
    let ideal = Params::TABLE_1;
    for (name, value, ideal) in [
        (
            "joint1_viscous",
            params.joint1_viscous,
            ideal.joint1_viscous,
        ),
        (
            "joint2_viscous",
            params.joint2_viscous,
            ideal.joint2_viscous,
        ),
        (
            "joint1_coulomb",
            params.joint1_coulomb,
            ideal.joint1_coulomb,
        ),
        (
            "joint2_coulomb",
            params.joint2_coulomb,
            ideal.joint2_coulomb,
        ),
        ("actuator_tau", params.actuator_tau, ideal.actuator_tau),
        ("actuator_gain", params.actuator_gain, ideal.actuator_gain),
    ] {
        if value != ideal {
            return Err(format!(
                "the rapier backend does not model {name} (= {value}); use --backend sim"
            ));
        }
    }
    Ok(())
}

/// Rotational inertia given to the cart body, kg m^2. The prismatic joint locks its rotation, so
/// it never enters the dynamics; rapier only needs a finite value.
const CART_INERTIA: f64 = 1e-2;

/// The cart and two rods as a rapier multibody, with the surface of [`crate::Simulator`].
pub struct RapierPlant {
    world: PhysicsWorld,
    params: Params,
    limits: Limits,
    substeps: u32,
    joints: Joints,
    bodies: Bodies,
    /// The cart velocity the motor holds: the commanded acceleration integrated.
    v_cmd: f64,
    state: StateVector,
    time: f64,
    end_stop_hits: u64,
}

impl std::fmt::Debug for RapierPlant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RapierPlant")
            .field("params", &self.params)
            .field("limits", &self.limits)
            .field("substeps", &self.substeps)
            .field("state", &self.state)
            .field("time", &self.time)
            .finish_non_exhaustive()
    }
}

#[derive(Debug, Clone, Copy)]
struct Joints {
    cart: MultibodyJointHandle,
    rod1: MultibodyJointHandle,
    rod2: MultibodyJointHandle,
}

/// The bodies whose poses a test may want to inspect.
#[derive(Debug, Clone, Copy)]
struct Bodies {
    cart: RigidBodyHandle,
    rod1: RigidBodyHandle,
    joint_mass: RigidBodyHandle,
    rod2: RigidBodyHandle,
}

/// The world position and rotation angle of one body, for checks against the model's geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyPose {
    /// Centre of mass, m.
    pub com: [f64; 2],
    /// Rotation, rad, counter-clockwise, in (-pi, pi].
    pub angle: f64,
    /// Linear velocity of the centre of mass, m/s.
    pub linvel: [f64; 2],
    /// Angular velocity, rad/s.
    pub angvel: f64,
}

impl RapierPlant {
    /// A plant at `initial` (`[x, x_dot, th1, th1_dot, th2, th2_dot]`), time 0, with
    /// [`DEFAULT_ENGINE_SUBSTEPS`].
    pub fn new(params: Params, limits: Limits, initial: StateVector) -> Self {
        Self::with_substeps(params, limits, DEFAULT_ENGINE_SUBSTEPS, initial)
    }

    /// As [`RapierPlant::new`] with `substeps` engine steps per [`RapierPlant::step`].
    ///
    /// Only masses, lengths and `g` are used; friction and the actuator's lag and gain are not
    /// modelled (see [`check_params`]).
    pub fn with_substeps(
        params: Params,
        limits: Limits,
        substeps: u32,
        initial: StateVector,
    ) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, -params.g);
        // One solver iteration per engine step: the multibody is integrated once per step, and
        // the motor target (the cart velocity) can change every step.
        world.integration_parameters.num_solver_iterations = 1;
        world.integration_parameters.num_internal_pgs_iterations = 1;
        // No speed cap: rapier's default (400 m/s) is far away, but the plant should not be
        // clamped silently.
        world.integration_parameters.normalized_max_linear_velocity = f64::MAX;

        // Body frames: the origin at the centre of mass, a rod along its local +y axis. rapier's
        // angles are counter-clockwise, so a rod rotated by `th` points along (-sin th, cos th):
        // our convention, with the rotation angle equal to our absolute rod angle.
        let rod = |mass: f64, half: f64| {
            RigidBodyBuilder::dynamic()
                .additional_mass_properties(MassProperties::new(
                    Vector::ZERO,
                    mass,
                    mass * (2.0 * half).powi(2) / 12.0,
                ))
                .can_sleep(false)
        };
        let ground = world.insert_body(RigidBodyBuilder::fixed());
        let cart = world.insert_body(
            RigidBodyBuilder::dynamic()
                .additional_mass_properties(MassProperties::new(
                    Vector::ZERO,
                    params.m0,
                    params.m0 * CART_INERTIA,
                ))
                .can_sleep(false),
        );
        let rod1 = world.insert_body(rod(params.m1, params.l1));
        let joint_mass = world.insert_body(
            RigidBodyBuilder::dynamic()
                .additional_mass_properties(MassProperties::new(Vector::ZERO, params.m3, 0.0))
                .can_sleep(false),
        );
        let rod2 = world.insert_body(rod(params.m2, params.l2));

        let mb = &mut world.multibody_joints;
        let cart_joint = mb
            .insert(
                ground,
                cart,
                PrismaticJointBuilder::new(Vector::X)
                    // Unbounded force, no compliance: the cart follows the target exactly.
                    .motor_velocity(0.0, f64::INFINITY),
                true,
            )
            .expect("ground-cart joint");
        let rod1_joint = mb
            .insert(
                cart,
                rod1,
                RevoluteJointBuilder::new().local_anchor2(Vector::new(0.0, -params.l1)),
                true,
            )
            .expect("cart-rod 1 joint");
        mb.insert(
            rod1,
            joint_mass,
            FixedJointBuilder::new().local_anchor1(Vector::new(0.0, params.l1)),
            true,
        )
        .expect("rod 1-joint mass joint");
        let rod2_joint = mb
            .insert(
                joint_mass,
                rod2,
                RevoluteJointBuilder::new().local_anchor2(Vector::new(0.0, -params.l2)),
                true,
            )
            .expect("joint mass-rod 2 joint");

        let mut plant = Self {
            world,
            params,
            limits,
            substeps: substeps.max(1),
            joints: Joints {
                cart: cart_joint,
                rod1: rod1_joint,
                rod2: rod2_joint,
            },
            bodies: Bodies {
                cart,
                rod1,
                joint_mass,
                rod2,
            },
            v_cmd: 0.0,
            state: initial,
            time: 0.0,
            end_stop_hits: 0,
        };
        plant.reset(initial);
        plant
    }

    /// Puts the mechanism at `state` (restarting a run): joint coordinates and velocities.
    pub fn reset(&mut self, state: StateVector) {
        let joints = self.joints;
        let links = link_ids(&self.world.multibody_joints, &joints);
        let (mb, _) = self
            .world
            .multibody_joints
            .get_mut(joints.cart)
            .expect("cart joint");
        // Resolves the fixed root first (a new multibody starts with a free root, 3 more dofs),
        // so that the dof indices below are final.
        mb.forward_kinematics(&self.world.bodies, false);
        // rapier gives revolute joints a default damping; the plant has none.
        mb.damping_mut().fill(0.0);
        let link = |id: usize| mb.link(id).expect("link");
        let index = links.map(|id| link(id).assembly_id());
        // Coordinates: the cart position, rod 1's angle, rod 2's angle relative to rod 1.
        let now = [
            link(links[0]).joint.coords()[0],
            link(links[1]).joint.coords()[2],
            link(links[2]).joint.coords()[2],
        ];
        let target = [state[0], state[2], state[4] - state[2]];
        let rates = [state[1], state[3], state[5] - state[3]];
        let mut disp = [0.0; 3];
        for k in 0..3 {
            disp[index[k]] = target[k] - now[k];
        }
        mb.apply_displacements(&disp);
        let mut v = mb.generalized_velocity_mut();
        for k in 0..3 {
            v[index[k]] = rates[k];
        }
        mb.forward_kinematics(&self.world.bodies, false);
        mb.update_rigid_bodies(&mut self.world.bodies, true);
        self.v_cmd = state[1];
        self.set_motor_target(state[1]);
        self.time = 0.0;
        self.end_stop_hits = 0;
        self.read_state();
    }

    /// The current state `[x, x_dot, th1, th1_dot, th2, th2_dot]`, in our conventions.
    pub fn state(&self) -> &StateVector {
        &self.state
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The limits.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The parameters the mechanism was built from.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// Engine steps per [`RapierPlant::step`].
    pub fn substeps(&self) -> u32 {
        self.substeps
    }

    /// How many times the cart has hit an end stop.
    pub fn end_stop_hits(&self) -> u64 {
        self.end_stop_hits
    }

    /// The cart velocity the motor was last told to hold, m/s (the integral of the command).
    pub fn commanded_cart_velocity(&self) -> f64 {
        self.v_cmd
    }

    /// Pose and velocity of the cart, rod 1, the joint mass and rod 2 as rapier holds them.
    pub fn body_poses(&self) -> [BodyPose; 4] {
        let b = self.bodies;
        [b.cart, b.rod1, b.joint_mass, b.rod2].map(|h| {
            let rb = &self.world.bodies[h];
            let com = rb.center_of_mass();
            let v = rb.linvel();
            BodyPose {
                com: [com.x, com.y],
                angle: rb.rotation().angle(),
                linvel: [v.x, v.y],
                angvel: rb.angvel(),
            }
        })
    }

    /// Energy of the rods and the joint mass in the cart's frame, J, from rapier's body heights
    /// and the generalized velocities: kinetic (translation of each centre of mass relative to
    /// the cart, and rotation) plus potential, zero at the pivot's height. Conserved while the
    /// cart moves at constant velocity.
    pub fn body_energy(&self) -> f64 {
        let p = &self.params;
        let s = &self.state;
        let poses = self.body_poses();
        let (w1, w2) = (s[3], s[5]);
        // Centre-of-mass velocities relative to the cart, from the joint rates and the bodies'
        // geometry (rapier's own body velocities are those of the start of the last step).
        let (c1, s1) = (s[2].cos(), s[2].sin());
        let (c2, s2) = (s[4].cos(), s[4].sin());
        let v_rod1 = [-p.l1 * c1 * w1, -p.l1 * s1 * w1];
        let v_joint = [-2.0 * p.l1 * c1 * w1, -2.0 * p.l1 * s1 * w1];
        let v_rod2 = [v_joint[0] - p.l2 * c2 * w2, v_joint[1] - p.l2 * s2 * w2];
        let sq = |v: [f64; 2]| v[0] * v[0] + v[1] * v[1];
        let i1 = p.m1 * (2.0 * p.l1).powi(2) / 12.0;
        let i2 = p.m2 * (2.0 * p.l2).powi(2) / 12.0;
        let kinetic = 0.5 * (p.m1 * sq(v_rod1) + p.m3 * sq(v_joint) + p.m2 * sq(v_rod2))
            + 0.5 * (i1 * w1 * w1 + i2 * w2 * w2);
        let potential =
            p.g * (p.m1 * poses[1].com[1] + p.m3 * poses[2].com[1] + p.m2 * poses[3].com[1]);
        kinetic + potential
    }

    /// Adds `delta` to rod 1's or rod 2's absolute angular rate, the other rod's rate unchanged
    /// (an impulse, for fault injection; as [`crate::Simulator::kick`]).
    pub fn kick(&mut self, rod: usize, delta: f64) {
        let links = link_ids(&self.world.multibody_joints, &self.joints);
        let (mb, _) = self
            .world
            .multibody_joints
            .get_mut(self.joints.cart)
            .expect("cart joint");
        let i1 = mb.link(links[1]).expect("rod 1 link").assembly_id();
        let i2 = mb.link(links[2]).expect("rod 2 link").assembly_id();
        let mut v = mb.generalized_velocity_mut();
        // Rod 2's joint rate is relative to rod 1.
        if rod == 1 {
            v[i1] += delta;
            v[i2] -= delta;
        } else {
            v[i2] += delta;
        }
        self.read_state();
    }

    /// Advances by `dt` with the command `u` (cart acceleration) held, clamped to the actuator
    /// limit; `substeps` engine steps of `dt / substeps`.
    pub fn step(&mut self, u: f64, dt: f64) -> StepReport {
        let (clamped, mut report) = StepReport::clamp(u, self.limits.u_max);
        let rail = self.limits.rail_half_length;
        let h = dt / f64::from(self.substeps);
        self.world.integration_parameters.dt = h;
        for _ in 0..self.substeps {
            let x = self.state[0];
            let at_stop = x.abs() >= rail;
            // At a stop the cart cannot be accelerated further outwards.
            let u_eff = if at_stop && clamped * x > 0.0 {
                0.0
            } else {
                clamped
            };
            let mut v_target = self.v_cmd + u_eff * h;
            let mut stop = None;
            if (x + v_target * h).abs() > rail {
                // Land on the stop this engine step, then hold it.
                let at = rail.copysign(x + v_target * h);
                v_target = (at - x) / h;
                stop = Some(at);
            }
            self.set_motor_target(v_target);
            self.world.step();
            self.v_cmd = if stop.is_some() { 0.0 } else { v_target };
            self.read_state();
            if let Some(at) = stop {
                // The engine lands within rounding; put the cart exactly on the stop.
                self.displace_cart(at - self.state[0]);
            }
            if stop.is_some() && !at_stop {
                report.hit_end_stop = true;
                self.end_stop_hits += 1;
            }
        }
        self.time += dt;
        report
    }

    fn displace_cart(&mut self, dx: f64) {
        if dx == 0.0 {
            return;
        }
        let (mb, link) = self
            .world
            .multibody_joints
            .get_mut(self.joints.cart)
            .expect("cart joint");
        let mut disp = [0.0; 3];
        disp[mb.link(link).expect("cart link").assembly_id()] = dx;
        mb.apply_displacements(&disp);
        mb.forward_kinematics(&self.world.bodies, false);
        mb.update_rigid_bodies(&mut self.world.bodies, true);
        self.read_state();
    }

    fn set_motor_target(&mut self, v: f64) {
        let (mb, link) = self
            .world
            .multibody_joints
            .get_mut(self.joints.cart)
            .expect("cart joint");
        mb.link_mut(link)
            .expect("cart link")
            .joint
            .data
            .set_motor_velocity(JointAxis::LinX, v, f64::INFINITY);
    }

    /// Reads the state from the joint coordinates and generalized velocities.
    fn read_state(&mut self) {
        let mbs = &self.world.multibody_joints;
        let read = |handle: MultibodyJointHandle, axis: usize| {
            let (mb, id) = mbs.get(handle).expect("joint");
            let link = mb.link(id).expect("link");
            (link.joint.coords()[axis], mb.joint_velocity(link)[0])
        };
        let (x, x_dot) = read(self.joints.cart, 0);
        let (q1, w1) = read(self.joints.rod1, 2);
        let (q2, w2) = read(self.joints.rod2, 2);
        // Rod 2's joint coordinate is relative to rod 1; our angles are absolute.
        self.state = StateVector::new(x, x_dot, q1, w1, q1 + q2, w1 + w2);
    }
}

/// The multibody link ids of the cart, rod 1 and rod 2.
fn link_ids(mbs: &rapier2d_f64::prelude::MultibodyJointSet, joints: &Joints) -> [usize; 3] {
    [joints.cart, joints.rod1, joints.rod2].map(|h| mbs.get(h).expect("joint").1)
}

/// The rapier plant behind the driver seam, for `plant run` (the counterpart of
/// [`crate::backend::SimBackend`]).
///
/// [`Backend::advance`] runs the engine, which allocates inside each step (see the module docs):
/// the seam's no-allocation rule holds for this wrapper, not for rapier.
#[derive(Debug)]
pub struct RapierBackend {
    plant: RapierPlant,
    u: f64,
    saturated: bool,
}

impl RapierBackend {
    /// Wraps `plant`.
    pub fn new(plant: RapierPlant) -> Self {
        Self {
            plant,
            u: 0.0,
            saturated: false,
        }
    }

    /// The plant.
    pub fn plant(&self) -> &RapierPlant {
        &self.plant
    }
}

impl Backend for RapierBackend {
    fn info(&self) -> BackendInfo {
        BackendInfo::simulated("rapier", *self.plant.limits())
    }

    fn read(&mut self) -> Reading {
        let s = self.plant.state();
        Reading::simulated(
            [s[0], s[1], s[2], s[3], s[4], s[5]],
            self.plant.end_stop_hits(),
            self.saturated,
        )
    }

    fn write(&mut self, u: f64) {
        self.u = u;
    }

    fn advance(&mut self, dt: f64) {
        self.saturated = self.plant.step(self.u, dt).saturated;
    }

    fn inject_impulse(&mut self, rod: usize, rate: f64) -> bool {
        self.plant.kick(rod, rate);
        true
    }

    fn health(&self) -> Health {
        let finite = self.plant.state().iter().all(|v| v.is_finite());
        Health {
            ok: finite,
            end_stop_hits: self.plant.end_stop_hits(),
            fault: (!finite).then_some("rapier state is not finite"),
        }
    }
}
