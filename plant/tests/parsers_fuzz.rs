//! Property tests of the text parsers a user feeds: whatever the input, they return a value or
//! an error that names the problem; they never panic.

use std::path::Path;

use plant::faults::FaultSpec;
use plant::model::Params;
use plant::offline::{parse_init, parse_input};
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn parameter_files_never_panic(text in "\\PC{0,200}") {
        if let Ok(p) = Params::from_toml_str(&text, "p.toml") {
            prop_assert!(p.validate().is_ok());
        }
    }

    #[test]
    fn parameter_values_are_accepted_exactly_when_physical(
        key in prop::sample::select(Params::KEYS.to_vec()),
        value in prop_oneof![prop::num::f64::ANY, -1.0..200.0f64, 0.0..1e-5f64],
    ) {
        let text = format!("{key} = {value:?}\n").replace("NaN", "nan");
        let (_, lower, upper, _) = Params::RANGES.into_iter().find(|r| r.0 == key).unwrap();
        let physical = value.is_finite() && (lower..=upper).contains(&value);
        match Params::from_toml_str(&text, "p.toml") {
            Ok(_) => prop_assert!(physical, "accepted {text}"),
            Err(e) => {
                prop_assert!(!physical, "refused physical {text}: {e}");
                prop_assert!(e.to_string().contains(key), "{e}");
            }
        }
    }

    #[test]
    fn fault_files_never_panic(text in "\\PC{0,200}") {
        if let Ok(spec) = FaultSpec::from_toml_str(&text, "f.toml") {
            prop_assert!(spec.validate().is_ok());
        }
    }

    #[test]
    fn structured_fault_files_never_panic(
        rate in prop::num::f64::ANY,
        periods in any::<u32>(),
        rod in any::<u8>(),
        sd in prop::num::f64::ANY,
    ) {
        let text = format!(
            "state_drops = {{ rate = {rate:?} }}\ncommand_delay_periods = {periods}\nnoise = {{ theta1 = {sd:?} }}\n[[kicks]]\nt_s = 1.0\nrod = {rod}\nrate = 2.0\n"
        ).replace("NaN", "nan");
        let accepted = FaultSpec::from_toml_str(&text, "f.toml").is_ok();
        let valid = (0.0..=1.0).contains(&rate) && periods <= 1000 && (rod == 1 || rod == 2) && sd.is_finite() && sd >= 0.0;
        prop_assert_eq!(accepted, valid, "{}", text);
    }

    #[test]
    fn input_files_never_panic(text in "(t,u\n)?([-0-9.eEnaifNI, ]{0,12}\n){0,8}") {
        if let Ok(samples) = parse_input(&text, Path::new("u.csv")) {
            prop_assert!(!samples.is_empty());
            prop_assert!(samples.windows(2).all(|w| w[0].t < w[1].t));
            prop_assert!(samples.iter().all(|s| s.t.is_finite() && s.u.is_finite()));
        }
    }

    #[test]
    fn init_strings_never_panic(text in "[-0-9.,eEinfa ]{0,40}") {
        if let Ok(x) = parse_init(&text) {
            prop_assert!(x.iter().all(|v| v.is_finite()));
        }
    }
}
