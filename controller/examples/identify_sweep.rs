//! Calibration Monte Carlo: `identify_sweep [N] [SEED] [PRESET]`.
//!
//! For N random rigs (`RigRanges::RIG`: parameters +-25 %, lag 0-20 ms, gain 0.8-1.2, joint
//! friction), a 20 s excitation run (`controller::excite`; its largest `|x|` and rod swing are
//! printed) measured by the rig's encoders
//! (4096 counts, 0.1 mm) with 1 mrad of angle noise, then `controller::identify`, then the
//! swing-up with the identified model as the controller's. Prints, per value, how many rigs are
//! within the targets (ratios and gain 3 %, lag 2 ms, friction 20 % where the rig has at least
//! a fifth of the range's friction, and on every rig within 4 % of the range: 20 % of that
//! floor, as a relative error means nothing for a value near 0), and the swing-up rate beside
//! the told one, with the median upright time of the rigs swung up with the identified model.

#[path = "common/excitation.rs"]
mod excitation;

use controller::campaign::{self, RigRanges};
use controller::identify::{self, Recording};
use controller::{Config, closed_loop};
use plant::Params;

/// The median of `v` (the upper one of an even count), `None` when empty.
fn median(v: &mut [f64]) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied()
}

fn ratios(p: &Params) -> [f64; 4] {
    let c = p.coefficients();
    [c.a / c.p1, c.b / c.p1, c.b / c.p2, c.d / c.p2]
}

/// The friction values in the order they are compared.
const FRICTION_NAMES: [&str; 4] = [
    "joint 1 viscous",
    "joint 1 Coulomb",
    "joint 2 viscous",
    "joint 2 Coulomb",
];

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map_or(Ok(100), |s| s.parse())?;
    let seed: u64 = args.get(2).map_or(Ok(1), |s| s.parse())?;
    let config = Config::load(args.get(3).map_or("default", String::as_str))?;
    let cases = campaign::rig_random_cases(n, seed, &RigRanges::RIG, false);
    let names = ["a/p1", "b/p1", "b/p2", "d/p2"];
    let (mut ok_ratio, mut ok_drive, mut ok_all) = ([0usize; 4], [0usize; 2], 0usize);
    let (mut fric_ok, mut fric_n, mut fric_abs) = ([0usize; 4], [0usize; 4], [0usize; 4]);
    let (mut up_id, mut up_told, mut failed) = (0usize, 0usize, 0usize);
    // Upright times of the rigs swung up with the identified model, s.
    let mut upright_times = vec![];
    let mut worst = [0.0f64; 2];
    for (i, case) in cases.iter().enumerate() {
        let rig = case.plant();
        let ([x, th1, th2, u], [max_x, max_swing]) =
            excitation::record(rig, seed * 1000 + i as u64, 1e-3, true);
        worst = [worst[0].max(max_x), worst[1].max(max_swing)];
        let rec = Recording {
            dt: 0.001,
            x: &x,
            th1: &th1,
            th2: &th2,
            u: &u,
        };
        let mut told = case.clone();
        told.told = true;
        let s = closed_loop::run(&told.run_config(&config))?.summary;
        up_told += told.judge(&s) as usize;
        let id = match identify::identify(&rec) {
            Ok(id) => id,
            Err(e) => {
                println!("  rig {i}: {e}");
                failed += 1;
                continue;
            }
        };
        let (want, got) = (ratios(&rig), ratios(&id.params));
        let mut all = true;
        for j in 0..4 {
            let good = ((got[j] - want[j]) / want[j]).abs() <= 0.03;
            ok_ratio[j] += good as usize;
            all &= good;
        }
        let lag_ok = (id.params.actuator_tau - rig.actuator_tau).abs() <= 2e-3;
        let gain_ok =
            ((id.params.actuator_gain - rig.actuator_gain) / rig.actuator_gain).abs() <= 0.03;
        ok_drive[0] += lag_ok as usize;
        ok_drive[1] += gain_ok as usize;
        all &= lag_ok && gain_ok;
        ok_all += all as usize;
        // Friction compared in the identified scale: over p1 (joint 1) and p2 (joint 2).
        let (ct, ci) = (rig.coefficients(), id.params.coefficients());
        let truth = [
            rig.joint1_viscous / ct.p1,
            rig.joint1_coulomb / ct.p1,
            rig.joint2_viscous / ct.p2,
            rig.joint2_coulomb / ct.p2,
        ];
        let found = [
            id.params.joint1_viscous / ci.p1,
            id.params.joint1_coulomb / ci.p1,
            id.params.joint2_viscous / ci.p2,
            id.params.joint2_coulomb / ci.p2,
        ];
        let floors = [RigRanges::RIG.viscous, RigRanges::RIG.coulomb].map(|v| v / 5.0);
        let raw = [
            rig.joint1_viscous,
            rig.joint1_coulomb,
            rig.joint2_viscous,
            rig.joint2_coulomb,
        ];
        let range = [RigRanges::RIG.viscous, RigRanges::RIG.coulomb];
        let p = [ct.p1, ct.p1, ct.p2, ct.p2];
        for j in 0..4 {
            let tolerance = 0.04 * range[j % 2] / p[j];
            fric_abs[j] += ((found[j] - truth[j]).abs() <= tolerance) as usize;
            if raw[j] >= floors[j % 2] {
                fric_n[j] += 1;
                fric_ok[j] += (((found[j] - truth[j]) / truth[j]).abs() <= 0.2) as usize;
            }
        }
        let mut identified = config.clone();
        identified.model = id.params;
        identified.model_given = true;
        let s = closed_loop::run(&case.run_config(&identified))?.summary;
        if case.judge(&s) {
            up_id += 1;
            upright_times.extend(s.upright_time_s);
        }
    }
    println!("identify_sweep {n} rigs, seed {seed}: {failed} refused");
    println!(
        "  excitation: max |x| {:.3} m, max rod swing from hanging {:.2} rad",
        worst[0], worst[1]
    );
    for j in 0..4 {
        println!("  {:<5} within 3 %: {}/{n}", names[j], ok_ratio[j]);
    }
    println!(
        "  lag within 2 ms: {}/{n}, gain within 3 %: {}/{n}",
        ok_drive[0], ok_drive[1]
    );
    println!("  every ratio, lag and gain within target: {ok_all}/{n}");
    for j in 0..4 {
        println!(
            "  {:<16} within 20 %: {}/{} (rigs with >= 1/5 of the range); within 4 % of the range: {}/{n}",
            FRICTION_NAMES[j], fric_ok[j], fric_n[j], fric_abs[j]
        );
    }
    println!(
        "  swing-up with the identified model: {up_id}/{n}, median upright time {}; told the true values: {up_told}/{n} (a refused rig counts as failed)",
        median(&mut upright_times).map_or("none".into(), |t| format!("{t:.2} s"))
    );
    Ok(())
}
