//! The fault flags of `plant run`: `--faults FILE` plus direct flags for the common faults.
//!
//! A direct flag overrides the same field of the file; the merged spec is validated once, so a
//! flag and a file entry are refused with the same one-line message.

use std::path::PathBuf;

use anyhow::{anyhow, bail};

use crate::faults::{FaultSpec, Kick, Stuck};

/// Fault-injection flags. Absent flags inject nothing.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct FaultArgs {
    /// Fault specification (TOML, see `plant::faults::FaultSpec`); the flags below override it.
    #[arg(long = "faults", value_name = "FILE")]
    pub file: Option<PathBuf>,
    /// Seed of every random fault (noise, drop rates).
    #[arg(long, value_name = "N")]
    pub fault_seed: Option<u64>,
    /// Gaussian noise on both rod angles, standard deviation in rad.
    #[arg(long, value_name = "SD")]
    pub noise_rad: Option<f64>,
    /// Gaussian noise on the cart position, standard deviation in m.
    #[arg(long, value_name = "SD")]
    pub noise_x: Option<f64>,
    /// Every state sample reaches the bus this many periods late.
    #[arg(long, value_name = "N")]
    pub state_delay: Option<u32>,
    /// Drop each state sample with this probability.
    #[arg(long, value_name = "R")]
    pub state_drop_rate: Option<f64>,
    /// Drop every state sample of a burst: "T_S,PERIODS".
    #[arg(long, value_name = "T,N")]
    pub state_drop_burst: Option<String>,
    /// Every command is applied this many periods late.
    #[arg(long, value_name = "N")]
    pub command_delay: Option<u32>,
    /// Drop each command with this probability.
    #[arg(long, value_name = "R")]
    pub command_drop_rate: Option<f64>,
    /// Drop every command of a burst: "T_S,PERIODS".
    #[arg(long, value_name = "T,N")]
    pub command_drop_burst: Option<String>,
    /// An impulse on a rod's rate: "T_S,ROD,RATE" (rod 1 or 2, rad/s); repeatable.
    #[arg(long, value_name = "T,ROD,RATE", allow_hyphen_values = true)]
    pub kick: Vec<String>,
    /// A sensor channel frozen at its value: `CHANNEL,FROM_S[,UNTIL_S]`.
    #[arg(long, value_name = "CH,FROM[,UNTIL]")]
    pub stuck: Option<String>,
    /// Encoder counts: "ANGLE_RAD,CART_M", one count of the angle encoders and of the cart
    /// encoder (either 0 = exact); positions are read to the nearest count.
    #[arg(long, value_name = "ANGLE_RAD,CART_M", allow_hyphen_values = true)]
    pub quantize: Option<String>,
    /// Only positions are measured: the velocities on the bus are zero and VELOCITIES_VALID is
    /// off, so the controller estimates them.
    #[arg(long)]
    pub positions_only: bool,
}

fn numbers<const N: usize>(flag: &str, text: &str, shape: &str) -> anyhow::Result<[f64; N]> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != N {
        bail!("--{flag} {text:?}: expected {shape}");
    }
    let mut out = [0.0; N];
    for (slot, part) in out.iter_mut().zip(&parts) {
        *slot = part
            .parse()
            .map_err(|_| anyhow!("--{flag} {text:?}: cannot read {part:?} as a number"))?;
    }
    Ok(out)
}

fn burst(flag: &str, text: &str) -> anyhow::Result<(f64, u32)> {
    let [at, periods] = numbers::<2>(flag, text, "\"T_S,PERIODS\"")?;
    if !(periods >= 1.0 && periods.fract() == 0.0 && periods <= f64::from(u32::MAX)) {
        bail!("--{flag} {text:?}: PERIODS must be a whole number >= 1");
    }
    Ok((at, periods as u32))
}

impl FaultArgs {
    /// The merged, validated specification; `None` when it injects nothing.
    pub fn resolve(&self) -> anyhow::Result<Option<FaultSpec>> {
        let mut spec = match &self.file {
            Some(path) => FaultSpec::from_file(path)?,
            None => FaultSpec::default(),
        };
        if let Some(seed) = self.fault_seed {
            spec.seed = seed;
        }
        if let Some(sd) = self.noise_rad {
            spec.noise.theta1 = sd;
            spec.noise.theta2 = sd;
        }
        if let Some(sd) = self.noise_x {
            spec.noise.x = sd;
        }
        if let Some(n) = self.state_delay {
            spec.state_delay_periods = n;
        }
        if let Some(rate) = self.state_drop_rate {
            spec.state_drops.rate = rate;
        }
        if let Some(text) = &self.state_drop_burst {
            let (at, n) = burst("state-drop-burst", text)?;
            spec.state_drops.burst_at_s = Some(at);
            spec.state_drops.burst_periods = n;
        }
        if let Some(n) = self.command_delay {
            spec.command_delay_periods = n;
        }
        if let Some(rate) = self.command_drop_rate {
            spec.command_drops.rate = rate;
        }
        if let Some(text) = &self.command_drop_burst {
            let (at, n) = burst("command-drop-burst", text)?;
            spec.command_drops.burst_at_s = Some(at);
            spec.command_drops.burst_periods = n;
        }
        for text in &self.kick {
            let [t_s, rod, rate] = numbers::<3>("kick", text, "\"T_S,ROD,RATE\"")?;
            if !(rod == 1.0 || rod == 2.0) {
                bail!("--kick {text:?}: ROD must be 1 or 2");
            }
            spec.kicks.push(Kick {
                t_s,
                rod: rod as u8,
                rate,
            });
        }
        if let Some(text) = &self.stuck {
            let parts: Vec<&str> = text.split(',').map(str::trim).collect();
            let time = |part: &str| {
                part.parse::<f64>()
                    .map_err(|_| anyhow!("--stuck {text:?}: cannot read {part:?} as a time"))
            };
            let (from_s, until_s) = match parts.as_slice() {
                [_, from] => (time(from)?, f64::INFINITY),
                [_, from, until] => (time(from)?, time(until)?),
                _ => bail!("--stuck {text:?}: expected \"CHANNEL,FROM_S[,UNTIL_S]\""),
            };
            spec.stuck = Some(Stuck {
                channel: parts[0].to_owned(),
                from_s,
                until_s,
            });
        }
        if let Some(text) = &self.quantize {
            let [angle, cart] = numbers::<2>("quantize", text, "\"ANGLE_RAD,CART_M\"")?;
            spec.encoders.angle_step_rad = angle;
            spec.encoders.cart_step_m = cart;
        }
        if self.positions_only {
            spec.encoders.positions_only = true;
        }
        spec.validate()?;
        if spec.kill.is_some() {
            bail!(
                "fault kill: carried out by the harness that spawns the processes (bench faults), not by plant run"
            );
        }
        Ok((!spec.is_empty()).then_some(spec))
    }

    /// [`Self::resolve`] for a run of `duration_s` s: a fault timed at or after the run's end
    /// would never act, so it is refused, naming the flag (or the file's field) and the
    /// duration.
    pub fn resolve_within(&self, duration_s: f64) -> anyhow::Result<Option<FaultSpec>> {
        let Some(spec) = self.resolve()? else {
            return Ok(None);
        };
        let from_flags = spec.kicks.len() - self.kick.len();
        let mut times: Vec<(String, f64)> = Vec::new();
        for (i, kick) in spec.kicks.iter().enumerate() {
            times.push(match i.checked_sub(from_flags) {
                Some(j) => (format!("--kick {:?}", self.kick[j]), kick.t_s),
                None => (format!("fault kicks[{i}].t_s"), kick.t_s),
            });
        }
        let named = |flag: &str, given: &Option<String>, field: &str| match given {
            Some(text) => format!("--{flag} {text:?}"),
            None => format!("fault {field}"),
        };
        if let Some(stuck) = &spec.stuck {
            times.push((named("stuck", &self.stuck, "stuck.from_s"), stuck.from_s));
        }
        for (flag, given, field, drops) in [
            (
                "state-drop-burst",
                &self.state_drop_burst,
                "state_drops.burst_at_s",
                &spec.state_drops,
            ),
            (
                "command-drop-burst",
                &self.command_drop_burst,
                "command_drops.burst_at_s",
                &spec.command_drops,
            ),
        ] {
            if let Some(at) = drops.burst_at_s {
                times.push((named(flag, given, field), at));
            }
        }
        if let Some((what, t)) = times.into_iter().find(|(_, t)| *t >= duration_s) {
            bail!("{what}: at {t} s, not within the run (--duration {duration_s} s)");
        }
        Ok(Some(spec))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(f: impl FnOnce(&mut FaultArgs)) -> FaultArgs {
        let mut a = FaultArgs::default();
        f(&mut a);
        a
    }

    #[test]
    fn flags_fill_the_spec() {
        let spec = args(|a| {
            a.noise_rad = Some(0.001);
            a.state_delay = Some(3);
            a.command_drop_rate = Some(0.1);
            a.kick = vec!["2.5,2,-1.5".into()];
            a.state_drop_burst = Some("1,5".into());
            a.fault_seed = Some(9);
        })
        .resolve()
        .unwrap()
        .unwrap();
        assert_eq!((spec.noise.theta1, spec.noise.theta2), (0.001, 0.001));
        assert_eq!(spec.state_delay_periods, 3);
        assert_eq!(spec.command_drops.rate, 0.1);
        assert_eq!(spec.kicks[0].rod, 2);
        assert_eq!(spec.kicks[0].rate, -1.5);
        assert_eq!(
            (spec.state_drops.burst_at_s, spec.state_drops.burst_periods),
            (Some(1.0), 5)
        );
        assert_eq!(spec.seed, 9);
        assert!(FaultArgs::default().resolve().unwrap().is_none());
    }

    #[test]
    fn encoder_flags_override_the_file() {
        let dir = std::env::temp_dir().join(format!("fault-cli-enc-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("f.toml");
        std::fs::write(
            &file,
            "[encoders]\nangle_step_rad = 0.01\ncart_step_m = 0.001\n",
        )
        .unwrap();
        let from_file = args(|a| a.file = Some(file.clone()))
            .resolve()
            .unwrap()
            .unwrap();
        assert_eq!(
            (
                from_file.encoders.angle_step_rad,
                from_file.encoders.cart_step_m
            ),
            (0.01, 0.001)
        );
        assert!(!from_file.encoders.positions_only);
        let spec = args(|a| {
            a.file = Some(file.clone());
            a.quantize = Some("0.0015, 0".into());
            a.positions_only = true;
        })
        .resolve()
        .unwrap()
        .unwrap();
        assert_eq!(spec.encoders.angle_step_rad, 0.0015);
        assert_eq!(spec.encoders.cart_step_m, 0.0, "0 reads the cart exactly");
        assert!(spec.encoders.positions_only);
        // Positions only, exact counts: still a fault spec (the bus loses the velocities).
        assert!(
            args(|a| a.positions_only = true)
                .resolve()
                .unwrap()
                .is_some()
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn bad_flags_are_refused_in_one_line() {
        let error = |f: fn(&mut FaultArgs)| {
            let e = format!("{:#}", args(f).resolve().unwrap_err());
            assert!(!e.contains('\n'), "{e}");
            e
        };
        assert!(error(|a| a.kick = vec!["1,3,1".into()]).contains("ROD"));
        assert!(error(|a| a.kick = vec!["1,2".into()]).contains("--kick"));
        assert!(error(|a| a.command_drop_rate = Some(2.0)).contains("command_drops.rate"));
        assert!(error(|a| a.noise_rad = Some(-1.0)).contains("noise.theta1"));
        assert!(error(|a| a.state_drop_burst = Some("1,0".into())).contains("PERIODS"));
        assert!(error(|a| a.stuck = Some("phi,1".into())).contains("stuck.channel"));
        assert!(error(|a| a.state_delay = Some(100_000)).contains("state_delay_periods"));
        assert!(error(|a| a.quantize = Some("0.001".into())).contains("--quantize"));
        assert!(error(|a| a.quantize = Some("x,0".into())).contains("--quantize"));
        assert!(
            error(|a| a.quantize = Some("-0.001,0".into())).contains("encoders.angle_step_rad")
        );
        assert!(error(|a| a.quantize = Some("0,nan".into())).contains("encoders.cart_step_m"));
        assert!(error(|a| a.quantize = Some("0,1".into())).contains("encoders.cart_step_m"));
    }

    #[test]
    fn faults_after_the_run_are_refused_naming_the_flag_and_the_duration() {
        let within = |f: fn(&mut FaultArgs)| args(f).resolve_within(20.0);
        let error = |f: fn(&mut FaultArgs)| format!("{:#}", within(f).unwrap_err());
        let e = error(|a| a.kick = vec!["1,2,1".into(), "20,2,2".into()]);
        assert!(
            e.contains("--kick \"20,2,2\"") && e.contains("--duration 20 s"),
            "{e}"
        );
        assert!(error(|a| a.stuck = Some("theta1,25".into())).contains("--stuck"));
        assert!(
            error(|a| a.command_drop_burst = Some("30,5".into())).contains("--command-drop-burst")
        );
        assert!(
            error(|a| a.state_drop_burst = Some("20.5,5".into())).contains("--state-drop-burst")
        );
        // Inside the run: accepted as before.
        let spec = within(|a| {
            a.kick = vec!["19.9,2,2".into()];
            a.stuck = Some("theta1,5,30".into());
        })
        .unwrap()
        .unwrap();
        assert_eq!(spec.kicks[0].t_s, 19.9);
        assert!(within(|_| {}).unwrap().is_none());
    }
}
