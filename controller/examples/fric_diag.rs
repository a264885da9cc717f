//! What limits the friction fit: `fric_diag [N] [SEED] [NOISE] [QUANT] [v]`.
//!
//! The excitation run and identification of `identify_sweep` on N random rigs, with the 1 mrad
//! angle noise (NOISE 1 or 0) and the encoders' quantisation (QUANT 1 or 0) each switched on
//! or off, so a friction error can be put on the noise, the counts or the method. Prints, per
//! friction value, the rigs within 20 % (of those with at least a fifth of the range) and
//! within 4 % of the range; `v` prints each rig's errors too.
#[path = "common/excitation.rs"]
mod excitation;

use controller::campaign::{self, RigRanges};
use controller::identify::{self, Recording};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map_or(Ok(20), |s| s.parse())?;
    let seed: u64 = args.get(2).map_or(Ok(1), |s| s.parse())?;
    let noise_on = args.get(3).is_none_or(|s| s == "1");
    let quant_on = args.get(4).is_none_or(|s| s == "1");
    let verbose = args.get(5).is_some();
    let cases = campaign::rig_random_cases(n, seed, &RigRanges::RIG, false);
    let (mut ok, mut cnt, mut okabs) = ([0usize; 4], [0usize; 4], [0usize; 4]);
    let mut other = [0usize; 3];
    let (mut wx, mut wd) = (0.0f64, 0.0f64);
    let t0 = std::time::Instant::now();
    for (i, case) in cases.iter().enumerate() {
        let rig = case.plant();
        let ([x, th1, th2, u], [mx, md]) = excitation::record(
            rig,
            seed * 1000 + i as u64,
            if noise_on { 1e-3 } else { 0.0 },
            quant_on,
        );
        wx = wx.max(mx);
        wd = wd.max(md);
        let rec = Recording {
            dt: 0.001,
            x: &x,
            th1: &th1,
            th2: &th2,
            u: &u,
        };
        let Ok(id) = identify::identify(&rec) else {
            println!("rig {i} refused");
            continue;
        };
        let ct = rig.coefficients();
        let truth = [
            rig.joint1_viscous / ct.p1,
            rig.joint1_coulomb / ct.p1,
            rig.joint2_viscous / ct.p2,
            rig.joint2_coulomb / ct.p2,
        ];
        let found = id.friction_ratios.map(|e| e.value);
        let ranges = [
            RigRanges::RIG.viscous / ct.p1,
            RigRanges::RIG.coulomb / ct.p1,
            RigRanges::RIG.viscous / ct.p2,
            RigRanges::RIG.coulomb / ct.p2,
        ];
        let raw = [
            rig.joint1_viscous,
            rig.joint1_coulomb,
            rig.joint2_viscous,
            rig.joint2_coulomb,
        ];
        let floors = [
            RigRanges::RIG.viscous,
            RigRanges::RIG.coulomb,
            RigRanges::RIG.viscous,
            RigRanges::RIG.coulomb,
        ]
        .map(|v| v / 5.0);
        let mut line = format!("rig {i:3}");
        for j in 0..4 {
            let r = (found[j] - truth[j]) / truth[j];
            let a = (found[j] - truth[j]) / ranges[j];
            okabs[j] += (a.abs() <= 0.04) as usize;
            if raw[j] >= floors[j] {
                cnt[j] += 1;
                ok[j] += (r.abs() <= 0.2) as usize;
            }
            line += &format!("  {:+7.1}% ({:+6.3})", r * 100.0, a);
        }
        let c = rig.coefficients();
        let want = [c.a / c.p1, c.b / c.p1, c.b / c.p2, c.d / c.p2];
        let rat_ok = (0..4).all(|j| ((id.ratios[j].value - want[j]) / want[j]).abs() <= 0.03);
        other[0] += rat_ok as usize;
        other[1] += ((id.params.actuator_tau - rig.actuator_tau).abs() <= 2e-3) as usize;
        other[2] += (((id.params.actuator_gain - rig.actuator_gain) / rig.actuator_gain).abs()
            <= 0.03) as usize;
        if verbose {
            println!("{line} swing {md:.2} x {mx:.3}");
        }
    }
    println!(
        "n {n} seed {seed} noise {noise_on} quant {quant_on}: {:.1} s; max |x| {wx:.3} max swing {wd:.3}",
        t0.elapsed().as_secs_f64()
    );
    println!(
        "  ratios all {}/{n} lag {}/{n} gain {}/{n}",
        other[0], other[1], other[2]
    );
    let names = ["j1 visc", "j1 coul", "j2 visc", "j2 coul"];
    for j in 0..4 {
        println!(
            "  {}: rel20 {}/{}  abs(4% of range) {}/{n}",
            names[j], ok[j], cnt[j], okabs[j]
        );
    }
    Ok(())
}
