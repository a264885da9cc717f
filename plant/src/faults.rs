//! Fault injection at the bus boundary: what a fault does to the sensor and actuator paths.
//!
//! A [`FaultSpec`] is plain data (TOML or CLI flags, validated); a [`FaultInjector`] built from it
//! is the pure, pre-allocated state machine that the plant runner (and the in-process closed loop)
//! drives once per tick. Same spec, same seed: same faults, on the bus or in-process.

use std::path::Path;

use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::model::StateVector;

/// Longest sample or command delay accepted, in periods (the delay lines are pre-allocated).
pub const MAX_DELAY_PERIODS: u32 = 1000;

/// Largest kick accepted, rad/s: ten times the rods' rates during a swing-up.
pub const MAX_KICK_RAD_S: f64 = 100.0;

/// One value per state channel, `[x, x_dot, theta1, theta1_dot, theta2, theta2_dot]`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Channels {
    pub x: f64,
    pub x_dot: f64,
    pub theta1: f64,
    pub theta1_dot: f64,
    pub theta2: f64,
    pub theta2_dot: f64,
}

impl Channels {
    fn as_array(&self) -> [f64; 6] {
        [
            self.x,
            self.x_dot,
            self.theta1,
            self.theta1_dot,
            self.theta2,
            self.theta2_dot,
        ]
    }
}

/// Names of the channels, in state order.
pub const CHANNEL_NAMES: [&str; 6] = ["x", "x_dot", "theta1", "theta1_dot", "theta2", "theta2_dot"];

/// A sensor that freezes at its value from `from_s` until `until_s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stuck {
    /// One of [`CHANNEL_NAMES`].
    pub channel: String,
    pub from_s: f64,
    #[serde(default = "infinity")]
    pub until_s: f64,
}

fn infinity() -> f64 {
    f64::INFINITY
}

/// Dropped samples: each one independently with probability `rate`, and every sample of the
/// burst `[burst_at_s, burst_at_s + burst_periods * period)`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Drops {
    pub rate: f64,
    pub burst_at_s: Option<f64>,
    pub burst_periods: u32,
}

/// An impulse on a rod's rate at a given time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Kick {
    pub t_s: f64,
    /// 1 or 2.
    pub rod: u8,
    /// Added to the rod's angular rate, rad/s.
    pub rate: f64,
}

/// The rig's encoders: positions read in whole counts, and whether velocities are measured.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Encoders {
    /// One count of the angle encoders, rad (0 = exact; 4096 counts per turn is 1.534e-3).
    pub angle_step_rad: f64,
    /// One count of the cart encoder, m (0 = exact; 1e-4 for a 0.1 mm encoder).
    pub cart_step_m: f64,
    /// Only positions are measured: the velocities on the bus are zero and VELOCITIES_VALID is
    /// off, so the controller estimates them.
    pub positions_only: bool,
}

impl Encoders {
    /// Reads the positions of `y` through the encoders (and drops its velocities when only
    /// positions are measured).
    #[inline]
    pub fn read(&self, y: &mut StateVector) {
        y[0] = quantize(y[0], self.cart_step_m);
        y[2] = quantize(y[2], self.angle_step_rad);
        y[4] = quantize(y[4], self.angle_step_rad);
        if self.positions_only {
            y[1] = 0.0;
            y[3] = 0.0;
            y[5] = 0.0;
        }
    }

    /// Refuses a count that is negative, not finite, or coarser than any rig's (half a radian,
    /// 10 cm), naming the field.
    pub fn validate(&self) -> Result<(), FaultSpecError> {
        for (name, step, upper) in [
            ("encoders.angle_step_rad", self.angle_step_rad, 0.5),
            ("encoders.cart_step_m", self.cart_step_m, 0.1),
        ] {
            if !(step.is_finite() && (0.0..=upper).contains(&step)) {
                return Err(FaultSpecError::Invalid {
                    field: name.to_owned(),
                    why: format!("{step} must be a number in [0, {upper}] (0 = exact)"),
                });
            }
        }
        Ok(())
    }

    /// The encoders change nothing.
    pub fn is_ideal(&self) -> bool {
        *self == Self::default()
    }
}

/// `value` read by an encoder with one count of `step` (the nearest whole count; `step = 0`
/// reads it exactly).
#[inline]
pub fn quantize(value: f64, step: f64) -> f64 {
    if step > 0.0 {
        (value / step).round() * step
    } else {
        value
    }
}

/// Which process a kill fault ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum KillTarget {
    Controller,
    Plant,
}

/// SIGKILL a process at `at_s` of plant time, optionally restarting it `restart_after_s` later.
/// Carried out by the harness that spawned the processes, not by the injector.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Kill {
    pub target: KillTarget,
    pub at_s: f64,
    pub restart_after_s: Option<f64>,
}

/// Every fault a run can carry. Absent sections mean no fault.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultSpec {
    /// Seed of every random fault.
    pub seed: u64,
    /// Gaussian sensor noise, standard deviation per channel (SI units).
    pub noise: Channels,
    /// Constant sensor bias per channel (SI units).
    pub bias: Channels,
    pub stuck: Option<Stuck>,
    pub state_drops: Drops,
    /// Every state sample reaches the bus this many periods late.
    pub state_delay_periods: u32,
    pub command_drops: Drops,
    /// Every command is applied this many periods late.
    pub command_delay_periods: u32,
    pub kicks: Vec<Kick>,
    pub kill: Option<Kill>,
    /// Quantized positions, positions only.
    pub encoders: Encoders,
}

/// Why a fault specification was refused.
#[derive(Debug, thiserror::Error)]
pub enum FaultSpecError {
    // The reason is in the message, not a `source`: a chain printer would say it twice.
    #[error("cannot read fault file {path}: {error}")]
    Io {
        path: String,
        error: crate::input_file::InputFileError,
    },
    #[error("fault file {path}: {message}")]
    Parse { path: String, message: String },
    #[error("fault {field}: {why}")]
    Invalid { field: String, why: String },
}

impl FaultSpec {
    /// Parses and validates a TOML fault file; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, FaultSpecError> {
        let spec: Self = toml::from_str(text).map_err(|e| FaultSpecError::Parse {
            path: origin.to_owned(),
            message: e.message().to_owned(),
        })?;
        spec.validate()?;
        Ok(spec)
    }

    /// Reads a fault file (see [`FaultSpec::from_toml_str`]): a regular file of at most
    /// [`CONFIG_LIMIT`](crate::input_file::CONFIG_LIMIT) bytes (1 MiB).
    pub fn from_file(path: &Path) -> Result<Self, FaultSpecError> {
        crate::input_file::parse_config(
            path,
            |path, error| FaultSpecError::Io { path, error },
            Self::from_toml_str,
        )
    }

    /// Refuses values that cannot mean anything.
    pub fn validate(&self) -> Result<(), FaultSpecError> {
        let invalid = |field: &str, why: String| FaultSpecError::Invalid {
            field: field.to_owned(),
            why,
        };
        for (section, channels) in [("noise", &self.noise), ("bias", &self.bias)] {
            for (name, value) in CHANNEL_NAMES.iter().zip(channels.as_array()) {
                // One unit of the channel (1 m, 1 rad, per s for rates) is already far beyond
                // any sensor's error; more only fills the run with nonsense.
                let lo = if section == "noise" { 0.0 } else { -1.0 };
                if !(value.is_finite() && (lo..=1.0).contains(&value)) {
                    return Err(invalid(
                        &format!("{section}.{name}"),
                        format!("{value} must be a number in [{lo}, 1]"),
                    ));
                }
            }
        }
        if let Some(stuck) = &self.stuck {
            if !CHANNEL_NAMES.contains(&stuck.channel.as_str()) {
                return Err(invalid(
                    "stuck.channel",
                    format!(
                        "{:?} is not one of {}",
                        stuck.channel,
                        CHANNEL_NAMES.join(", ")
                    ),
                ));
            }
            if !(stuck.from_s.is_finite() && stuck.from_s >= 0.0 && stuck.until_s > stuck.from_s) {
                return Err(invalid("stuck", "needs 0 <= from_s < until_s".to_owned()));
            }
        }
        for (name, drops) in [
            ("state_drops", &self.state_drops),
            ("command_drops", &self.command_drops),
        ] {
            if !(0.0..=1.0).contains(&drops.rate) {
                return Err(invalid(
                    &format!("{name}.rate"),
                    format!("{} must be in [0, 1]", drops.rate),
                ));
            }
            if let Some(at) = drops.burst_at_s
                && !(at.is_finite() && at >= 0.0)
            {
                return Err(invalid(
                    &format!("{name}.burst_at_s"),
                    format!("{at} must be a time >= 0"),
                ));
            }
        }
        for (name, periods) in [
            ("state_delay_periods", self.state_delay_periods),
            ("command_delay_periods", self.command_delay_periods),
        ] {
            if periods > MAX_DELAY_PERIODS {
                return Err(invalid(
                    name,
                    format!("{periods} exceeds the maximum of {MAX_DELAY_PERIODS}"),
                ));
            }
        }
        for kick in &self.kicks {
            if !(kick.rod == 1 || kick.rod == 2) {
                return Err(invalid("kicks.rod", format!("{} must be 1 or 2", kick.rod)));
            }
            if !(kick.t_s.is_finite() && kick.t_s >= 0.0 && kick.rate.abs() <= MAX_KICK_RAD_S) {
                return Err(invalid(
                    "kicks",
                    format!("t_s must be >= 0 and |rate| <= {MAX_KICK_RAD_S} rad/s"),
                ));
            }
        }
        self.encoders.validate()?;
        if let Some(kill) = &self.kill
            && !(kill.at_s.is_finite()
                && kill.at_s >= 0.0
                && kill
                    .restart_after_s
                    .is_none_or(|r| r.is_finite() && r >= 0.0))
        {
            return Err(invalid(
                "kill",
                "at_s and restart_after_s must be times >= 0".to_owned(),
            ));
        }
        Ok(())
    }

    /// True when the spec changes nothing.
    pub fn is_empty(&self) -> bool {
        *self
            == Self {
                seed: self.seed,
                ..Self::default()
            }
    }
}

/// What the sensor path produced for one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sensed {
    /// Publish this (possibly delayed) sample, taken at the given tick.
    Publish { tick: u64, x: StateVector },
    /// Publish nothing this tick (a dropped sample, or a delay line still filling).
    Drop,
}

/// Fixed-capacity FIFO of `(tick, value)` pairs: the delay lines, allocated once.
#[derive(Debug, Clone)]
struct DelayLine<T: Copy> {
    slots: Vec<(u64, T)>,
    head: usize,
    len: usize,
}

impl<T: Copy> DelayLine<T> {
    fn new(capacity: usize, fill: T) -> Self {
        Self {
            slots: vec![(0, fill); capacity.max(1)],
            head: 0,
            len: 0,
        }
    }

    /// Pushes `value`; returns the value pushed `delay` pushes ago once the line is full.
    fn push(&mut self, tick: u64, value: T, delay: usize) -> Option<(u64, T)> {
        if delay == 0 {
            return Some((tick, value));
        }
        let cap = self.slots.len();
        let tail = (self.head + self.len) % cap;
        self.slots[tail] = (tick, value);
        self.len += 1;
        if self.len > delay {
            let out = self.slots[self.head];
            self.head = (self.head + 1) % cap;
            self.len -= 1;
            Some(out)
        } else {
            None
        }
    }
}

/// The per-run state of a [`FaultSpec`]: noise generator, stuck values, delay lines.
#[derive(Debug, Clone)]
pub struct FaultInjector {
    spec_noise: [f64; 6],
    spec_bias: [f64; 6],
    stuck: Option<(usize, f64, f64)>,
    stuck_value: Option<f64>,
    state_drops: Drops,
    command_drops: Drops,
    state_delay: usize,
    command_delay: usize,
    kicks: [Option<Kick>; 8],
    kicks_done: u8,
    period_s: f64,
    rng: StdRng,
    state_line: DelayLine<StateVector>,
    command_line: DelayLine<f64>,
    noisy: bool,
    encoders: Encoders,
}

impl FaultInjector {
    /// Builds the injector for a validated spec at control period `period_s`.
    ///
    /// At most 8 kicks are honoured (more are refused by [`FaultInjector::new`]'s caller check).
    pub fn new(spec: &FaultSpec, period_s: f64) -> Result<Self, FaultSpecError> {
        spec.validate()?;
        if spec.kicks.len() > 8 {
            return Err(FaultSpecError::Invalid {
                field: "kicks".to_owned(),
                why: format!("{} kicks given, at most 8 supported", spec.kicks.len()),
            });
        }
        let mut kicks = [None; 8];
        let mut sorted = spec.kicks.clone();
        sorted.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
        for (slot, kick) in kicks.iter_mut().zip(sorted) {
            *slot = Some(kick);
        }
        let noise = spec.noise.as_array();
        Ok(Self {
            spec_noise: noise,
            spec_bias: spec.bias.as_array(),
            stuck: spec.stuck.as_ref().map(|s| {
                let channel = CHANNEL_NAMES
                    .iter()
                    .position(|n| *n == s.channel)
                    .unwrap_or(0);
                (channel, s.from_s, s.until_s)
            }),
            stuck_value: None,
            state_drops: spec.state_drops,
            command_drops: spec.command_drops,
            state_delay: spec.state_delay_periods as usize,
            command_delay: spec.command_delay_periods as usize,
            kicks,
            kicks_done: 0,
            period_s,
            rng: StdRng::seed_from_u64(spec.seed),
            state_line: DelayLine::new(spec.state_delay_periods as usize + 1, StateVector::zeros()),
            command_line: DelayLine::new(spec.command_delay_periods as usize + 1, 0.0),
            noisy: noise.iter().any(|&sd| sd > 0.0),
            encoders: spec.encoders,
        })
    }

    /// The kicks due at tick `k` (time `k * period`), as `(rod, rate)`; each fires once.
    pub fn due_kick(&mut self, tick: u64) -> Option<(u8, f64)> {
        let t = tick as f64 * self.period_s;
        let next = self
            .kicks
            .get(self.kicks_done as usize)
            .copied()
            .flatten()?;
        if t + 0.5 * self.period_s >= next.t_s {
            self.kicks_done += 1;
            Some((next.rod, next.rate))
        } else {
            None
        }
    }

    fn dropped(&mut self, drops: Drops, tick: u64) -> bool {
        let t = tick as f64 * self.period_s;
        if let Some(at) = drops.burst_at_s {
            let end = at + f64::from(drops.burst_periods) * self.period_s;
            if t + 0.5 * self.period_s >= at && t + 0.5 * self.period_s < end {
                return true;
            }
        }
        drops.rate > 0.0 && rand::Rng::random_bool(&mut self.rng, drops.rate)
    }

    /// The encoders of the sensor path.
    pub fn encoders(&self) -> &Encoders {
        &self.encoders
    }

    /// The sensor path for the true state `x` at tick `tick`: bias, noise, encoders (counts,
    /// positions only), stuck channel, delay, drops, in that order.
    pub fn sense(&mut self, tick: u64, x: &StateVector) -> Sensed {
        let t = tick as f64 * self.period_s;
        let mut y = *x;
        for i in 0..6 {
            y[i] += self.spec_bias[i];
        }
        if self.noisy {
            for i in 0..6 {
                if self.spec_noise[i] > 0.0 {
                    let z: f64 = StandardNormal.sample(&mut self.rng);
                    y[i] += self.spec_noise[i] * z;
                }
            }
        }
        self.encoders.read(&mut y);
        if let Some((channel, from, until)) = self.stuck {
            if t + 0.5 * self.period_s >= from && t < until {
                let held = *self.stuck_value.get_or_insert(y[channel]);
                y[channel] = held;
            } else {
                self.stuck_value = None;
            }
        }
        let Some((taken, delayed)) = self.state_line.push(tick, y, self.state_delay) else {
            return Sensed::Drop;
        };
        if self.dropped(self.state_drops, tick) {
            return Sensed::Drop;
        }
        Sensed::Publish {
            tick: taken,
            x: delayed,
        }
    }

    /// The actuator path for the command `u` received at tick `tick`: `None` when the command is
    /// dropped (or still in the delay line), else the command to apply now.
    pub fn actuate(&mut self, tick: u64, u: f64) -> Option<f64> {
        let (_, delayed) = self.command_line.push(tick, u, self.command_delay)?;
        if self.dropped(self.command_drops, tick) {
            return None;
        }
        Some(delayed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(text: &str) -> FaultSpec {
        FaultSpec::from_toml_str(text, "f.toml").unwrap()
    }

    fn error(text: &str) -> String {
        FaultSpec::from_toml_str(text, "f.toml")
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn bad_fault_files_are_refused_with_the_field() {
        assert!(error("nosie = { theta1 = 0.1 }").contains("unknown field `nosie`"));
        assert!(error("noise = { theta3 = 0.1 }").contains("theta3"));
        assert!(error("noise = { theta1 = -0.1 }").contains("noise.theta1"));
        assert!(error("stuck = { channel = \"phi\", from_s = 1 }").contains("stuck.channel"));
        assert!(error("state_drops = { rate = 1.5 }").contains("state_drops.rate"));
        assert!(error("command_delay_periods = 5000").contains("command_delay_periods"));
        assert!(error("[[kicks]]\nt_s = 1\nrod = 3\nrate = 1").contains("kicks.rod"));
        assert!(error("kill = { target = \"plant\", at_s = -1 }").contains("kill"));
        assert!(error("kill = { target = \"bus\", at_s = 1 }").contains("f.toml"));
        assert!(spec("").is_empty());
        assert!(!spec("state_delay_periods = 2").is_empty());
    }

    #[test]
    fn noise_is_seeded_and_per_channel() {
        let s = spec("seed = 7\nnoise = { theta1 = 0.001 }");
        let mut a = FaultInjector::new(&s, 0.001).unwrap();
        let mut b = FaultInjector::new(&s, 0.001).unwrap();
        let x = StateVector::new(0.1, 0.0, 3.0, 0.0, 3.0, 0.0);
        let mut sum_sq = 0.0;
        for k in 0..2000 {
            let (Sensed::Publish { x: ya, .. }, Sensed::Publish { x: yb, .. }) =
                (a.sense(k, &x), b.sense(k, &x))
            else {
                panic!("nothing is dropped");
            };
            assert_eq!(ya, yb);
            assert_eq!((ya[0], ya[4]), (0.1, 3.0), "only theta1 is noisy");
            sum_sq += (ya[2] - 3.0).powi(2);
        }
        let sd = (sum_sq / 2000.0).sqrt();
        assert!((sd - 0.001).abs() < 1e-4, "measured sd {sd}");
    }

    #[test]
    fn bias_stuck_delay_and_burst_do_what_they_say() {
        let s = spec(
            "bias = { x = 0.01 }\nstuck = { channel = \"theta2\", from_s = 0.002, until_s = 0.004 }\nstate_delay_periods = 1\nstate_drops = { burst_at_s = 0.005, burst_periods = 2 }",
        );
        let mut f = FaultInjector::new(&s, 0.001).unwrap();
        let x_at = |k: u64| StateVector::new(0.0, 0.0, 0.0, 0.0, k as f64, 0.0);
        let out: Vec<Sensed> = (0..8).map(|k| f.sense(k, &x_at(k))).collect();
        assert_eq!(out[0], Sensed::Drop, "delay line filling");
        let published = |i: usize| match out[i] {
            Sensed::Publish { tick, x } => (tick, x[0], x[4]),
            Sensed::Drop => panic!("tick {i} dropped"),
        };
        assert_eq!(published(1), (0, 0.01, 0.0));
        assert_eq!(published(3), (2, 0.01, 2.0));
        assert_eq!(
            published(4),
            (3, 0.01, 2.0),
            "theta2 stuck at its tick-2 value"
        );
        assert_eq!((out[5], out[6]), (Sensed::Drop, Sensed::Drop), "burst of 2");
        assert_eq!(published(7), (6, 0.01, 6.0));
    }

    #[test]
    fn command_delay_and_kicks_fire_once_at_their_time() {
        let s = spec("command_delay_periods = 2\n[[kicks]]\nt_s = 0.003\nrod = 2\nrate = 1.5");
        let mut f = FaultInjector::new(&s, 0.001).unwrap();
        let applied: Vec<Option<f64>> = (0..4).map(|k| f.actuate(k, k as f64)).collect();
        assert_eq!(applied, vec![None, None, Some(0.0), Some(1.0)]);
        let kicks: Vec<Option<(u8, f64)>> = (0..6).map(|k| f.due_kick(k)).collect();
        assert_eq!(kicks, vec![None, None, None, Some((2, 1.5)), None, None]);
    }

    #[test]
    fn drop_rate_is_honoured() {
        let s = spec("seed = 3\ncommand_drops = { rate = 0.25 }");
        let mut f = FaultInjector::new(&s, 0.001).unwrap();
        let dropped = (0..4000).filter(|&k| f.actuate(k, 0.0).is_none()).count();
        assert!((850..1150).contains(&dropped), "{dropped} of 4000 dropped");
    }
}
