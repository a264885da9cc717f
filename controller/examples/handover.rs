//! Diagnosis: the true state at each random rig's first stage-1 -> stage-2 hand-over (cart,
//! rods, quasi-car `xi` and its rate, rod 2's energy) beside the outcome, one line a rig.
//! `handover N SEED [PRESET] [told]`.
use controller::Config;
use controller::campaign::{self, RigRanges};
use controller::closed_loop;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map_or(Ok(100), |s| s.parse())?;
    let seed: u64 = args.get(2).map_or(Ok(12), |s| s.parse())?;
    let preset = args.get(3).map_or("default", String::as_str);
    let config = Config::load(preset)?;
    let told = args.get(4).is_some_and(|s| s == "told");
    let cases = campaign::rig_random_cases(n, seed, &RigRanges::RIG, told);
    println!("i ok guard1s x v th1 w1 th2 w2 xi xid e2");
    for (i, c) in cases.iter().enumerate() {
        let mut rc = c.run_config(&config);
        rc.record = true;
        let r = closed_loop::run(&rc)?;
        let ok = c.judge(&r.summary);
        let tr = &r.summary.transitions;
        let Some(k) = tr.iter().position(|t| t.to == "swing_rod2") else {
            println!("{i} {ok} nohandover");
            continue;
        };
        let t0 = tr[k].t;
        let guard1 = tr
            .get(k + 1)
            .is_some_and(|n| n.to == "rail_guard" && n.t - t0 < 1.0);
        let Some(row) = r.trajectory.iter().find(|row| row.t >= t0) else {
            println!("{i} {ok} notrajectory");
            continue;
        };
        let s = row.x;
        let p = c.plant();
        let cf = p.coefficients();
        let th1 = plant::model::wrap_angle(s[2]);
        let th2 = plant::model::wrap_angle(s[4]);
        let xi = s[0] - cf.a / cf.p1 * th1 - cf.b / cf.p1 * th2.sin();
        let xid = s[1] - cf.a / cf.p1 * s[3] - cf.b / cf.p1 * th2.cos() * s[5];
        let e2 = 0.5 * cf.d * s[5] * s[5] / (cf.p2 * cf.g) + th2.cos() - 1.0;
        println!(
            "{i} {} {} {:.3} {:.3} {:.3} {:.3} {:.3} {:.3} {:.3} {:.3} {:.3}",
            ok as u8, guard1 as u8, s[0], s[1], th1, s[3], th2, s[5], xi, xid, e2
        );
    }
    Ok(())
}
