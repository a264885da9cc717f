//! The alternative cart drive `plant::rapier_plant` did not take, measured: the cart as a heavy
//! body (mass M) pushed by the force `(M + rods) u`, one rapier step per period with N solver
//! sub-steps. Prints the worst difference from the RK4 model on three open-loop cases and the
//! cost of a period, for comparison with `rapier_agreement`.
//!
//! `cargo run --release -p plant --example rapier_heavy_cart`
use std::f64::consts::PI;
use std::hint::black_box;
use std::time::Instant;

use plant::model::{Model, Params, StateVector};
use plant::simulator::{DEFAULT_DT, DEFAULT_SUBSTEPS, Limits, Simulator};
use rapier2d_f64::prelude::*;

/// The mechanism of `plant::rapier_plant` with a heavy, force-driven cart and no motor.
struct Heavy {
    world: PhysicsWorld,
    cart: RigidBodyHandle,
    j: [MultibodyJointHandle; 3],
    m_total: f64,
}

impl Heavy {
    fn new(p: Params, m_cart: f64, n: usize, s: StateVector) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, -p.g);
        world.integration_parameters.num_solver_iterations = n;
        world.integration_parameters.dt = DEFAULT_DT;
        let rod = |m: f64, l: f64| {
            RigidBodyBuilder::dynamic()
                .additional_mass_properties(MassProperties::new(
                    Vector::ZERO,
                    m,
                    m * (2.0 * l).powi(2) / 12.0,
                ))
                .can_sleep(false)
        };
        let ground = world.insert_body(RigidBodyBuilder::fixed());
        let cart = world.insert_body(
            RigidBodyBuilder::dynamic()
                .additional_mass_properties(MassProperties::new(Vector::ZERO, m_cart, 1.0))
                .can_sleep(false),
        );
        let r1 = world.insert_body(rod(p.m1, p.l1));
        let jm = world.insert_body(
            RigidBodyBuilder::dynamic()
                .additional_mass_properties(MassProperties::new(Vector::ZERO, p.m3, 0.0))
                .can_sleep(false),
        );
        let r2 = world.insert_body(rod(p.m2, p.l2));
        let mb = &mut world.multibody_joints;
        let jc = mb
            .insert(ground, cart, PrismaticJointBuilder::new(Vector::X), true)
            .unwrap();
        let j1 = mb
            .insert(
                cart,
                r1,
                RevoluteJointBuilder::new().local_anchor2(Vector::new(0.0, -p.l1)),
                true,
            )
            .unwrap();
        mb.insert(
            r1,
            jm,
            FixedJointBuilder::new().local_anchor1(Vector::new(0.0, p.l1)),
            true,
        )
        .unwrap();
        let j2 = mb
            .insert(
                jm,
                r2,
                RevoluteJointBuilder::new().local_anchor2(Vector::new(0.0, -p.l2)),
                true,
            )
            .unwrap();
        let (m, _) = world.multibody_joints.get_mut(jc).unwrap();
        m.forward_kinematics(&world.bodies, false);
        m.damping_mut().fill(0.0);
        let mut disp = [0.0; 3];
        disp[0] = s[0];
        disp[1] = s[2];
        disp[2] = s[4] - s[2];
        m.apply_displacements(&disp);
        let mut v = m.generalized_velocity_mut();
        v[0] = s[1];
        v[1] = s[3];
        v[2] = s[5] - s[3];
        m.forward_kinematics(&world.bodies, false);
        m.update_rigid_bodies(&mut world.bodies, true);
        Self {
            world,
            cart,
            j: [jc, j1, j2],
            m_total: m_cart + p.m1 + p.m2 + p.m3,
        }
    }
    /// One period with `u` held: the force acts in every solver sub-step.
    fn step(&mut self, u: f64) {
        let rb = &mut self.world.bodies[self.cart];
        rb.reset_forces(true);
        rb.add_force(Vector::new(self.m_total * u, 0.0), true);
        self.world.step();
    }
    fn state(&self) -> StateVector {
        let r = |h: MultibodyJointHandle, a: usize| {
            let (mb, id) = self.world.multibody_joints.get(h).unwrap();
            let l = mb.link(id).unwrap();
            (l.joint.coords()[a], mb.joint_velocity(l)[0])
        };
        let (x, xd) = r(self.j[0], 0);
        let (q1, w1) = r(self.j[1], 2);
        let (q2, w2) = r(self.j[2], 2);
        StateVector::new(x, xd, q1, w1, q1 + q2, w1 + w2)
    }
}

/// Name, start, seconds, input.
type Case = (&'static str, StateVector, f64, fn(f64) -> f64);

fn main() {
    let p = Params::default();
    let cases: [Case; 3] = [
        (
            "hanging osc 10 s",
            StateVector::new(0.0, 0.0, PI + 0.05, 0.0, PI - 0.03, 0.0),
            10.0,
            |_| 0.0,
        ),
        (
            "u = 2 cos(pi t) 10 s",
            StateVector::new(-0.2, 0.0, PI, 0.0, PI, 0.0),
            10.0,
            |t| 2.0 * (PI * t).cos(),
        ),
        (
            "near upright push 0.5 s",
            StateVector::new(0.0, 0.0, 0.1, 0.0, 0.05, 0.0),
            0.5,
            |t| if t < 0.2 { 3.0 } else { 0.0 },
        ),
    ];
    for m_cart in [1e3, 1e6] {
        for n in [8usize, 16] {
            for (name, s0, secs, u) in cases {
                let mut sim =
                    Simulator::new(Model::new(p), Limits::default(), DEFAULT_SUBSTEPS, s0);
                let mut h = Heavy::new(p, m_cart, n, s0);
                let mut w = [0.0f64; 6];
                for k in 0..(secs / DEFAULT_DT) as usize {
                    let uk = u(k as f64 * DEFAULT_DT);
                    sim.step(uk, DEFAULT_DT);
                    h.step(uk);
                    for (a, d) in w.iter_mut().zip((sim.state() - h.state()).iter()) {
                        *a = a.max(d.abs());
                    }
                }
                println!(
                    "M {m_cart:e} n {n:2} {name:28} x {:.1e} xd {:.1e} th1 {:.1e} th2 {:.1e}",
                    w[0], w[1], w[2], w[4]
                );
            }
            let mut h = Heavy::new(
                p,
                m_cart,
                n,
                StateVector::new(0.0, 0.0, 2.0, 0.0, -1.0, 0.0),
            );
            let t0 = Instant::now();
            for k in 0..20000 {
                h.step(black_box(if (k / 500) % 2 == 0 { 1.0 } else { -1.0 }));
            }
            println!(
                "  cost {:.0} ns per period",
                t0.elapsed().as_nanos() as f64 / 20000.0
            );
        }
    }
}
