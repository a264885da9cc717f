use super::*;

#[test]
fn shipped_presets_parse() {
    for (name, _) in PRESETS {
        Config::preset(name).unwrap_or_else(|e| panic!("{e}"));
    }
}

#[test]
fn default_toml_is_the_built_in_default() {
    let mut from_file = Config::preset("default").unwrap();
    from_file.description = Config::default().description;
    assert_eq!(from_file, Config::default());
}

#[test]
fn default_toml_spells_out_every_key() {
    // The file is the documentation of the working tuning: keep it complete, so that no
    // value silently comes from the built-in fallbacks.
    fn keys(t: &toml::Table, prefix: &str, out: &mut Vec<String>) {
        for (k, v) in t {
            match v {
                toml::Value::Table(inner) => keys(inner, &format!("{prefix}{k}."), out),
                _ => out.push(format!("{prefix}{k}")),
            }
        }
    }
    let file: toml::Table = toml::from_str(PRESETS[0].1).unwrap();
    let full: toml::Table =
        toml::from_str(&toml::to_string(&Config::preset("default").unwrap()).unwrap()).unwrap();
    let (mut a, mut b) = (Vec::new(), Vec::new());
    keys(&file, "", &mut a);
    keys(&full, "", &mut b);
    a.sort();
    b.sort();
    assert_eq!(a, b);
}

#[test]
fn a_model_file_replaces_the_presets_model_only() {
    let dir = std::env::temp_dir().join(format!("preset-model-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("rig.toml");
    std::fs::write(&path, "m2 = 0.15\nactuator_tau = 0.012\n").unwrap();
    let told = Config::load_with_model("default", Some(&path)).unwrap();
    let preset = Config::preset("default").unwrap();
    assert_eq!(told.model.m2, 0.15);
    assert_eq!(told.model.actuator_tau, 0.012);
    // Keys the file leaves out are Table 1's, not the preset's beliefs.
    assert_eq!(told.model.l1, Params::TABLE_1.l1);
    assert_eq!(told.model.actuator_gain, 1.0);
    assert_eq!(told.stage2, preset.stage2);
    // A model given as the rig's turns the planner on; the preset's own belief does not.
    assert!(told.model_given && !preset.model_given);
    assert_eq!(Config::load_with_model("default", None).unwrap(), preset);
    std::fs::write(&path, "actuator_gain = 0\n").unwrap();
    let err = Config::load_with_model("default", Some(&path)).unwrap_err();
    assert!(err.to_string().contains("actuator_gain"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_partial_model_section_keeps_the_default_presets_beliefs() {
    let c = Config::from_toml_str("[model]\nm2 = 0.15\n", "t").unwrap();
    let default = Config::preset("default").unwrap();
    assert_eq!(c.model.m2, 0.15);
    assert_eq!(c.model.actuator_tau, default.model.actuator_tau);
    assert!(default.model.actuator_tau > 0.0);
    assert_eq!(
        Params {
            m2: default.model.m2,
            ..c.model
        },
        default.model
    );
}

#[test]
fn unknown_keys_are_refused_with_their_name() {
    let err = Config::from_toml_str("[stage2]\nbeta = 1.0\n", "t").unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("beta") && msg.contains("line 2"), "{msg}");
    let err = Config::from_toml_str("[model]\nmass = 1.0\n", "t").unwrap_err();
    assert!(err.to_string().contains("mass"), "{err}");
    let err = Config::from_toml_str("colour = 1\n", "t").unwrap_err();
    assert!(err.to_string().contains("colour"), "{err}");
}

#[test]
fn bad_values_are_refused() {
    let err = Config::from_toml_str("period_s = -1.0\n", "t").unwrap_err();
    assert!(err.to_string().contains("period_s"), "{err}");
    let err = Config::from_toml_str("[model]\nl1 = 0.0\n", "t").unwrap_err();
    assert!(err.to_string().contains("l1"), "{err}");
    assert!(matches!(
        Config::preset("nope"),
        Err(PresetError::Unknown(_))
    ));
}

#[test]
fn absurd_numbers_are_refused_naming_the_key_and_its_range() {
    let err = |text: &str| Config::from_toml_str(text, "t").unwrap_err().to_string();
    assert_eq!(
        err("[stage2]\nkp = 1e308\n"),
        "preset t: stage2.kp = 1e308 is out of range: it must be a finite number in \
         [0, 1000000]"
    );
    for (text, key) in [
        (
            "[stage3]\nq = [1e308, 5.0, 100.0, 1.0, 200.0, 1.0]\n",
            "stage3.q[0]",
        ),
        ("[stage3]\nr = 1e-300\n", "stage3.r"),
        ("[stage1]\nlambda = 1e308\n", "stage1.lambda"),
        ("[stage2]\napex_gain0 = 0.0\n", "stage2.apex_gain0"),
        (
            "[supervisor]\ncatch2_basin = 1e308\n",
            "supervisor.catch2_basin",
        ),
        (
            "[estimator]\nprocess_sd = [1.0, 1e308, 30.0]\n",
            "estimator.process_sd[1]",
        ),
        ("u_max = 0.0\n", "u_max"),
        ("u_max = -15.0\n", "u_max"),
        ("u_max = inf\n", "u_max"),
        ("u_max = nan\n", "u_max"),
        ("period_s = 2.0\n", "period_s"),
    ] {
        let e = err(text);
        assert!(e.contains(&format!(" {key} = ")), "{text}: {e}");
        assert!(
            e.contains("is out of range") && !e.contains('\n'),
            "{text}: {e}"
        );
    }
}

#[test]
fn every_numeric_key_but_the_model_has_a_range_that_holds_the_shipped_presets() {
    fn numeric(t: &toml::Table, prefix: &str, out: &mut Vec<String>) {
        for (k, v) in t {
            match v {
                toml::Value::Table(inner) => numeric(inner, &format!("{prefix}{k}."), out),
                toml::Value::Array(items) => {
                    out.extend((0..items.len()).map(|i| format!("{prefix}{k}[{i}]")))
                }
                toml::Value::Float(_) | toml::Value::Integer(_) => out.push(format!("{prefix}{k}")),
                _ => {}
            }
        }
    }
    let config = Config::preset("default").unwrap();
    let full: toml::Table = toml::from_str(&toml::to_string(&config).unwrap()).unwrap();
    let mut keys = Vec::new();
    numeric(&full, "", &mut keys);
    keys.retain(|k| !k.starts_with("model."));
    keys.sort();
    let mut ranged: Vec<String> = config.ranges().iter().map(|r| r.0.to_owned()).collect();
    ranged.sort();
    assert_eq!(keys, ranged);
    for (name, _) in PRESETS {
        let preset = Config::preset(name).unwrap();
        for (key, value, lower, upper) in preset.ranges() {
            assert!((lower..=upper).contains(&value), "{name}: {key} = {value}");
        }
    }
}

#[test]
fn a_preset_whose_stage3_gain_does_not_stabilise_its_model_is_refused() {
    // Valid numbers, but no weight on the cart: its drift is left undamped.
    let text = "[stage3]\nq = [0.0, 0.0, 100.0, 1.0, 200.0, 1.0]\n";
    let config = Config::from_toml_str(text, "t").unwrap();
    let err = crate::Controller::new(config).unwrap_err().to_string();
    assert!(err.contains("does not stabilise"), "{err}");
    assert!(crate::Controller::new(Config::preset("default").unwrap()).is_ok());
}

#[test]
fn no_preset_file_can_claim_its_model_is_a_rigs() {
    let err = Config::from_toml_str("model_given = true\n", "t").unwrap_err();
    assert!(err.to_string().contains("model_given"), "{err}");
    assert_eq!(
        Config::preset("paper").unwrap().planner.when,
        crate::preset::PlanWhen::Never
    );
    let err = Config::from_toml_str("[planner]\nbudget = 0\n", "t").unwrap_err();
    assert!(err.to_string().contains("planner.budget"), "{err}");
}
