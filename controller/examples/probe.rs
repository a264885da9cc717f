//! Probe one run from a chosen initial state: `probe PRESET x,xd,th1,w1,th2,w2 [duration] [csv]`.
//! `PROBE_PLANT=FILE` gives the plant's parameters; `PROBE_RIG=1` reads it through the rig's
//! encoders (4096 counts, 0.1 mm, positions only). `PROBE_CASE=SEED:INDEX[:told]` runs random rig
//! INDEX of the rig Monte Carlo with SEED instead (the initial state argument is then ignored);
//! `PROBE_SET=key=value,...` then changes the plant's parameters.
use controller::Config;
use controller::closed_loop::{RunConfig, run};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let config = Config::load(&args[1])?;
    let v: Vec<f64> = args[2]
        .split(',')
        .map(|s| s.parse())
        .collect::<Result<_, _>>()?;
    let mut rc = RunConfig::new(config);
    rc.initial.copy_from_slice(&v);
    if let Ok(path) = std::env::var("PROBE_PLANT") {
        rc.plant = plant::Params::from_file(std::path::Path::new(&path))?;
    }
    if std::env::var("PROBE_RIG").is_ok() {
        rc.encoders = controller::campaign::RIG_ENCODERS;
    }
    if let Ok(spec) = std::env::var("PROBE_CASE") {
        let f: Vec<&str> = spec.split(':').collect();
        let (seed, index): (u64, usize) = (f[0].parse()?, f[1].parse()?);
        let told = f.get(2) == Some(&"told");
        let cases = controller::campaign::rig_random_cases(
            index + 1,
            seed,
            &controller::campaign::RigRanges::RIG,
            told,
        );
        rc = cases[index].run_config(&rc.controller);
        println!("{}", cases[index].name);
    }
    if let Ok(set) = std::env::var("PROBE_SET") {
        // `key=value,...` over the plant's parameters (a diagnosis: one non-ideality at a time).
        let mut table = toml::Table::try_from(rc.plant)?;
        for kv in set.split(',') {
            let (k, v) = kv
                .split_once('=')
                .ok_or_else(|| anyhow::anyhow!("PROBE_SET: {kv}"))?;
            table.insert(k.into(), toml::Value::Float(v.parse()?));
        }
        rc.plant = table.try_into()?;
    }
    rc.duration_s = args.get(3).map_or(Ok(10.0), |s| s.parse())?;
    rc.record = args.len() > 4;
    let r = run(&rc)?;
    println!("{}", serde_json::to_string(&r.summary)?);
    if let Some(p) = args.get(4) {
        let mut f = String::from("t,x,x_dot,theta1,theta1_dot,theta2,theta2_dot,u,stage\n");
        for r in &r.trajectory {
            f += &format!(
                "{},{},{},{},{},{},{},{},{}\n",
                r.t, r.x[0], r.x[1], r.x[2], r.x[3], r.x[4], r.x[5], r.u, r.stage as u32
            );
        }
        std::fs::write(p, f)?;
    }
    Ok(())
}
