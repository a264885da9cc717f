//! Property tests of what the controller reads: preset files and bus states. Whatever comes in,
//! it gets an answer (a named error, a HOLD), never a panic and never an unsafe command.

use bus_types::{CONTRACT_VERSION, State, StateFlags};
use controller::state_check::{Refusal, StateCheckConfig};
use controller::{Config, Controller, Measurement};
use proptest::prelude::*;

/// Any f64, with the special values well represented.
fn any_value() -> impl Strategy<Value = f64> {
    prop_oneof![
        prop::num::f64::ANY,
        -20.0..20.0f64,
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
    ]
}

proptest! {
    #[test]
    fn preset_files_never_panic(text in "\\PC{0,300}") {
        let _ = Config::from_toml_str(&text, "fuzz.toml");
    }

    #[test]
    fn a_refused_preset_value_is_named(
        key in prop::sample::select(vec!["period_s", "u_max", "stage3.r", "state_check.max_age_s"]),
        value in any_value(),
    ) {
        let (section, name) = key.split_once('.').map_or(("", key), |(s, n)| (s, n));
        let literal = if value.is_nan() { "nan".to_owned() } else if value.is_infinite() {
            if value > 0.0 { "inf".to_owned() } else { "-inf".to_owned() }
        } else { format!("{value:?}") };
        let text = if section.is_empty() {
            format!("{name} = {literal}\n")
        } else {
            format!("[{section}]\n{name} = {literal}\n")
        };
        // A value that is not a positive number is always refused; a positive one may be
        // refused by a further rule (a period too long for the law). Either way the error
        // names the key.
        match Config::from_toml_str(&text, "fuzz.toml") {
            Ok(config) => prop_assert!(value.is_finite() && value > 0.0, "{text} accepted as {config:?}"),
            Err(e) => prop_assert!(e.to_string().contains(name), "{text} refused without its name: {e}"),
        }
    }

    /// The intake check against its definition, for any sample.
    #[test]
    fn state_check_refuses_exactly_the_bad_states(
        x in prop::array::uniform6(any_value()),
        time in any_value(),
        version_ok in any::<bool>(),
        velocities in any::<bool>(),
        lockstep in any::<bool>(),
        age_ns in 0u64..100_000_000,
    ) {
        let check = StateCheckConfig::default();
        let mut s = State::zeroed();
        s.contract_version = if version_ok { CONTRACT_VERSION } else { CONTRACT_VERSION + 7 };
        s.flags = if velocities { StateFlags::VELOCITIES_VALID } else { 0 }
            | if lockstep { StateFlags::LOCKSTEP } else { 0 };
        s.x = x;
        s.plant_time_s = time;
        s.t_sampled_ns = 1_000_000_000;
        let got = check.check(&s, s.t_sampled_ns + age_ns);
        let used: Vec<usize> = (0..6).filter(|i| velocities || i % 2 == 0).collect();
        let bounds = [check.max_abs_x, check.max_abs_x_dot, check.max_abs_angle,
            check.max_abs_rate, check.max_abs_angle, check.max_abs_rate];
        let expected = if !version_ok {
            Err(Refusal::BadVersion)
        } else if !time.is_finite() || used.iter().any(|&i| !x[i].is_finite()) {
            Err(Refusal::NonFinite)
        } else if time < 0.0 || used.iter().any(|&i| x[i].abs() > bounds[i]) {
            Err(Refusal::OutOfRange)
        } else if !lockstep && age_ns as f64 * 1e-9 > check.max_age_s {
            Err(Refusal::Stale)
        } else {
            Ok(())
        };
        prop_assert_eq!(got, expected);
    }

    /// Every state the check lets through gets a finite command within the actuator limit,
    /// whatever the controller went through before.
    #[test]
    fn accepted_states_get_safe_commands(
        states in prop::collection::vec(
            (-1.0..1.0f64, -10.0..10.0f64, -50.0..50.0f64, -100.0..100.0f64, -50.0..50.0f64, -100.0..100.0f64),
            1..40,
        ),
        velocities in any::<bool>(),
    ) {
        let mut controller = Controller::default();
        let u_max = controller.config().u_max;
        for (k, (x, xd, t1, t1d, t2, t2d)) in states.into_iter().enumerate() {
            let m = Measurement {
                t: k as f64 * 1e-3,
                x: [x, xd, t1, t1d, t2, t2d],
                velocities_valid: velocities,
            };
            let out = controller.step(&m);
            prop_assert!(out.u.is_finite() && out.u.abs() <= u_max, "{m:?} -> {out:?}");
        }
    }
}
