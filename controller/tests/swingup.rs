//! Closed-loop measurements of the swing-up (in-process runner). Thresholds are measured figures
//! with margin (controller/TUNING.md); seeds are fixed so the runs are deterministic.

use bus_types::Stage;
use controller::Config;
use controller::campaign::{self, robust_success};
use controller::closed_loop::{self, Kick, RunConfig};

fn default_run() -> RunConfig {
    RunConfig::new(Config::preset("default").unwrap())
}

#[test]
fn nominal_swing_up_is_upright_before_10_s_and_keeps_the_rail() {
    let mut rc = default_run();
    rc.record = true;
    let r = closed_loop::run(&rc).unwrap();
    let s = &r.summary;
    let t = s.upright_time_s.expect("never upright");
    assert!(t < 10.0, "upright only at {t} s");
    assert!(s.success && !s.rail_touched && s.held_at_end, "{s:?}");
    assert!(s.max_abs_x_m < 0.5 && s.max_abs_u <= 15.0);
    // Held: from the upright time on, both rods stay in the upright band to the end.
    for row in r.trajectory.iter().filter(|row| row.t >= t) {
        assert!(controller::judge::upright(&row.x), "{row:?}");
    }
    // The three stages ran in the paper's order.
    let order: Vec<_> = s.transitions.iter().map(|tr| tr.to).collect();
    assert_eq!(
        order,
        ["swing_rod1", "swing_rod2", "balance"],
        "{:?}",
        s.transitions
    );
    assert!(r.trajectory.last().unwrap().stage == Stage::Balance);
}

#[test]
fn paper_preset_fails_because_rod_1_cannot_be_held() {
    // The paper's Section 5 numbers: u21 = beta1 sign(e1) with beta1 = 1/6 m/s^2 is far below
    // the g tan(0.19) = 1.9 m/s^2 needed to hold rod 1 at eps1, so every entry into stage 2 falls
    // straight back to stage 1 and the rods are never upright.
    let mut rc = RunConfig::new(Config::preset("paper").unwrap());
    rc.duration_s = 20.0;
    let s = closed_loop::run(&rc).unwrap().summary;
    assert!(!s.success && s.upright_time_s.is_none(), "{s:?}");
    let entries = s
        .transitions
        .iter()
        .filter(|t| t.to == "swing_rod2")
        .count();
    let falls = s
        .transitions
        .iter()
        .filter(|t| t.from == "swing_rod2" && t.why == "rod 1 lost")
        .count();
    assert!(entries >= 1 && falls >= entries - 1, "{:?}", s.transitions);
    assert!(
        !s.transitions.iter().any(|t| t.to == "balance" && t.t > 0.0)
            || s.stage_times_s.get("balance").copied().unwrap_or(0.0) < 1.0,
        "{:?}",
        s.transitions
    );
}

#[test]
fn noisy_angles_with_estimated_velocities_swing_up() {
    let mut rc = default_run();
    rc.noise_rad = 1e-3;
    rc.estimate_velocities = true;
    rc.seed = 1;
    let s = closed_loop::run(&rc).unwrap().summary;
    assert!(robust_success(&s), "{s:?}");
}

#[test]
fn recovers_from_kicks_on_either_rod_once_upright() {
    for (rod, rate) in [(1, 2.0), (2, -2.0)] {
        let mut rc = default_run();
        rc.kick = Some(Kick {
            t: campaign::KICK_T,
            rod,
            rate,
        });
        rc.duration_s = campaign::KICK_T + 10.0;
        let s = closed_loop::run(&rc).unwrap().summary;
        assert!(s.success && !s.rail_touched, "rod {rod} kick {rate}: {s:?}");
    }
}

#[test]
fn monte_carlo_campaign_meets_its_measured_floor() {
    // 100 random combinations of +-20 % on m2, m3, l1, l2, 0-2 ms delay, 1 mrad noise with
    // estimated velocities, 2 rad/s kicks (seed 2024, not a tuning seed).
    let config = Config::preset("default").unwrap();
    let cases = campaign::random_cases(100, 2024);
    let out = campaign::run_cases(&config, &cases).unwrap();
    let ok = out.iter().filter(|o| o.success).count();
    let failed: Vec<_> = cases
        .iter()
        .zip(&out)
        .filter(|(_, o)| !o.success)
        .map(|(c, _)| c.name.as_str())
        .collect();
    assert!(
        ok >= FLOOR,
        "{ok}/100 succeeded (floor {FLOOR}); failed: {failed:#?}"
    );
}

/// Measured 98/100 on seed 2024 (`examples/sweep 100 2024`); the floor lets three cases move
/// with a retuning before it fails.
const FLOOR: usize = 95;

fn balance_from(config: Config, initial: [f64; 6]) -> closed_loop::Summary {
    let mut rc = RunConfig::new(config);
    rc.initial = initial;
    rc.duration_s = 6.0;
    closed_loop::run(&rc).unwrap().summary
}

#[test]
fn sliding_mode_stage_3_with_a_boundary_layer_balances() {
    let mut config = Config::preset("default").unwrap();
    config.stage3.mode = controller::preset::Stage3Mode::Sliding;
    let s = balance_from(config, [0.0, 0.0, 0.05, 0.0, 0.05, 0.0]);
    assert!(
        s.upright_time_s.is_some_and(|t| t < 0.5) && !s.rail_touched,
        "{s:?}"
    );
    assert_eq!(s.transitions.len(), 1, "{:?}", s.transitions);
    let chatter = s.chattering["balance"];
    assert!(chatter.mean_abs_du < 0.1, "{chatter:?}");
}

#[test]
fn paper_stage_3_relay_cannot_balance_even_from_near_upright() {
    // Eq (26) with equal signs on th1 and th2: no damping, wrong relative sign on th2.
    let mut config = Config::preset("default").unwrap();
    config.stage3.mode = controller::preset::Stage3Mode::PaperRelay;
    let s = balance_from(config, [0.0, 0.0, 0.02, 0.0, 0.02, 0.0]);
    assert!(s.upright_time_s.is_none(), "{s:?}");
    assert!(
        s.transitions.iter().any(|t| t.from == "balance"),
        "{:?}",
        s.transitions
    );
}

#[test]
fn rig_corners_each_alone_swing_up_with_positions_only_encoders() {
    // Each non-ideality alone at its range end, read through 4096-count encoders, positions
    // only, the controller told nothing: upright before 12 s and held to the end of 20 s.
    let config = Config::preset("default").unwrap();
    let wanted = [
        "rig sensing",
        "lag 20 ms",
        "gain 0.8",
        "gain 1.2",
        "friction max",
    ];
    let cases: Vec<_> = campaign::rig_named_cases()
        .into_iter()
        .filter(|c| wanted.contains(&c.name.as_str()))
        .collect();
    assert_eq!(cases.len(), wanted.len());
    let out = campaign::run_cases(&config, &cases).unwrap();
    for (case, o) in cases.iter().zip(&out) {
        assert!(
            o.success,
            "{}: upright {:?}, max |x| {:.3}, transitions {}",
            case.name, o.upright_time_s, o.max_abs_x_m, o.transitions_total
        );
    }
}

/// The largest |th1| over the last 5 s of a 10 s balance from near upright on a rig with
/// Coulomb friction at twice its range in both joints, read through the rig's encoders.
fn rod1_wander_with_coulomb_friction(config: Config) -> f64 {
    let mut rc = RunConfig::new(config);
    rc.plant = plant::Params {
        joint1_coulomb: 3e-3,
        joint2_coulomb: 3e-3,
        ..plant::Params::TABLE_1
    };
    rc.encoders = campaign::RIG_ENCODERS;
    rc.estimate_velocities = true;
    rc.initial = [0.0, 0.0, 0.03, 0.0, 0.03, 0.0];
    rc.duration_s = 10.0;
    rc.record = true;
    let run = closed_loop::run(&rc).unwrap();
    assert!(run.trajectory.iter().all(|r| r.stage == Stage::Balance));
    run.trajectory
        .iter()
        .filter(|r| r.t > 5.0)
        .map(|r| plant::model::wrap_angle(r.x[2]).abs())
        .fold(0.0, f64::max)
}

#[test]
fn the_stiffer_holding_gains_keep_coulomb_friction_from_a_limit_cycle() {
    // With the catching gains throughout, joint friction holds rod 1 in a cycle wider than the
    // upright band; the holding gains that take over half a second in keep it well inside.
    let config = Config::preset("default").unwrap();
    assert!(config.stage3.hold_r > 0.0 && config.stage3.hold_r < config.stage3.r);
    let held = rod1_wander_with_coulomb_friction(config.clone());
    let catching_only = rod1_wander_with_coulomb_friction(Config {
        stage3: controller::preset::Stage3Config {
            hold_r: 0.0,
            ..config.stage3
        },
        ..config
    });
    let band = controller::judge::UPRIGHT_BAND;
    assert!(held < 0.8 * band, "held: max |th1| {held}");
    assert!(
        catching_only > band,
        "catching gains only: max |th1| {catching_only}"
    );
}

/// The foresight of rod 2's catch runs between states (`foresee`) or, when nobody calls it, at
/// the start of the next step: the commands are the same bit for bit either way, and the
/// catch it clears does happen.
#[test]
fn the_foresight_gives_the_same_commands_between_states_or_inside_the_step() {
    use controller::{Controller, Measurement};
    use plant::{Limits, Model, Simulator, StateVector};
    let mut ahead = Controller::new(Config::preset("default").unwrap()).unwrap();
    let mut inline = ahead.clone();
    let hanging = StateVector::from(plant::model::HANGING);
    let mut sim = Simulator::new(Model::default(), Limits::default(), 4, hanging);
    let mut balanced = false;
    for k in 0..10_000u64 {
        let s = *sim.state();
        let m = Measurement {
            t: k as f64 * 0.001,
            x: [s[0], s[1], s[2], s[3], s[4], s[5]],
            velocities_valid: true,
        };
        let out = ahead.step(&m);
        ahead.foresee();
        let other = inline.step(&m);
        assert_eq!(out.u.to_bits(), other.u.to_bits(), "step {k}");
        assert_eq!(out.stage, other.stage, "step {k}");
        balanced |= out.stage == Stage::Balance;
        sim.step(out.u, 0.001);
    }
    assert!(balanced, "rod 2 never caught");
}
