//! What "upright" and "success" mean, once: every run is judged here, whether it ran in process
//! (`controller simulate`, the campaigns), over the bus (`bench swingup`, `bench faults`) or in
//! the tests.
//!
//! A run is fed sample by sample (the plant's true state at each control instant); the judge
//! keeps no trajectory, so it costs the same for a 20 s run and for a soak.

use plant::model::wrap_angle;

/// Both angles within this of upright count as "upright", rad.
pub const UPRIGHT_BAND: f64 = 0.05;
/// How long the rods must stay upright for `upright_time_s`, s.
pub const UPRIGHT_HOLD: f64 = 5.0;
/// How long the rods must have been upright at the end of the run for success, s.
pub const END_HOLD: f64 = 2.0;

/// Whether both rods of state `x = [x, x', th1, th1', th2, th2']` are within [`UPRIGHT_BAND`]
/// of upright (angles taken modulo a turn).
#[inline]
pub fn upright(x: &[f64; 6]) -> bool {
    wrap_angle(x[2]).abs() <= UPRIGHT_BAND && wrap_angle(x[4]).abs() <= UPRIGHT_BAND
}

/// The judge of one run, fed its samples in time order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Judge {
    rail_half_length: f64,
    max_abs_x: f64,
    rail_touched: bool,
    upright_time: Option<f64>,
    in_band_since: Option<f64>,
}

/// The judge's verdict on a whole run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    /// Upright (`upright_time_s` is set), still upright for the last [`END_HOLD`], rail never
    /// touched.
    pub success: bool,
    /// First time after which both angles stay within the band for at least [`UPRIGHT_HOLD`].
    pub upright_time_s: Option<f64>,
    /// The rods stayed within the band from `upright_time_s` to the end of the run.
    pub held_from_upright: bool,
    /// Upright for at least [`END_HOLD`] at the end of the run.
    pub held_at_end: bool,
    /// The cart reached the rail end (or the plant counted an end-stop hit).
    pub rail_touched: bool,
    pub max_abs_x_m: f64,
}

impl Verdict {
    /// Success by a deadline: upright no later than `deadline_s` and, when `hold_to_end`, in the
    /// band from then to the end of the run.
    pub fn by(&self, deadline_s: f64, hold_to_end: bool) -> bool {
        self.success
            && self.upright_time_s.is_some_and(|t| t <= deadline_s)
            && (!hold_to_end || self.held_from_upright)
    }
}

impl Judge {
    /// A judge for a rail of half length `rail_half_length`, m.
    pub fn new(rail_half_length: f64) -> Self {
        Self {
            rail_half_length,
            max_abs_x: 0.0,
            rail_touched: false,
            upright_time: None,
            in_band_since: None,
        }
    }

    /// The true state `x` at time `t`, s.
    #[inline]
    pub fn sample(&mut self, t: f64, x: &[f64; 6]) {
        self.max_abs_x = self.max_abs_x.max(x[0].abs());
        self.rail_touched |= x[0].abs() >= self.rail_half_length;
        if upright(x) {
            let since = *self.in_band_since.get_or_insert(t);
            if self.upright_time.is_none() && t - since >= UPRIGHT_HOLD {
                self.upright_time = Some(since);
            }
        } else {
            self.in_band_since = None;
        }
    }

    /// The verdict for a run that ended at `end_t` with `end_stop_hits` counted by the plant.
    pub fn verdict(&self, end_t: f64, end_stop_hits: u64) -> Verdict {
        let rail_touched = self.rail_touched || end_stop_hits > 0;
        let held_at_end = self
            .in_band_since
            .is_some_and(|since| end_t - since >= END_HOLD);
        Verdict {
            success: self.upright_time.is_some() && held_at_end && !rail_touched,
            upright_time_s: self.upright_time,
            held_from_upright: self.upright_time.is_some()
                && self.in_band_since == self.upright_time,
            held_at_end,
            rail_touched,
            max_abs_x_m: self.max_abs_x,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(th1: f64, th2: f64, x: f64) -> [f64; 6] {
        [x, 0.0, th1, 0.0, th2, 0.0]
    }

    /// Feeds `f(t)` at 10 ms steps for `seconds`.
    fn feed(j: &mut Judge, from: f64, seconds: f64, f: impl Fn(f64) -> [f64; 6]) -> f64 {
        let n = (seconds / 0.01).round() as usize;
        for k in 0..n {
            let t = from + k as f64 * 0.01;
            j.sample(t, &f(t));
        }
        from + n as f64 * 0.01
    }

    #[test]
    fn upright_is_taken_modulo_a_turn_and_needs_both_rods() {
        let turn = 2.0 * std::f64::consts::PI;
        assert!(upright(&state(0.04, -0.04, 0.0)));
        assert!(upright(&state(turn + 0.04, -3.0 * turn, 0.0)));
        assert!(!upright(&state(0.06, 0.0, 0.0)));
        assert!(!upright(&state(0.0, -0.06, 0.0)));
    }

    #[test]
    fn upright_time_is_the_start_of_the_first_long_enough_stay() {
        let mut j = Judge::new(0.5);
        // Hanging 2 s, upright 3 s (too short), out, then upright from 6 s to 14 s.
        let t = feed(&mut j, 0.0, 2.0, |_| state(3.1, 3.1, 0.0));
        let t = feed(&mut j, t, 3.0, |_| state(0.0, 0.0, 0.1));
        let t = feed(&mut j, t, 1.0, |_| state(0.3, 0.0, 0.2));
        let end = feed(&mut j, t, 8.0, |_| state(0.01, -0.01, -0.3));
        let v = j.verdict(end, 0);
        assert!((v.upright_time_s.unwrap() - 6.0).abs() < 1e-9, "{v:?}");
        assert!(v.success && v.held_from_upright && v.held_at_end && !v.rail_touched);
        assert!((v.max_abs_x_m - 0.3).abs() < 1e-12);
        assert!(v.by(6.0, true) && !v.by(5.9, true));
    }

    #[test]
    fn a_fall_after_the_upright_time_or_a_rail_touch_is_no_success() {
        let mut j = Judge::new(0.5);
        let t = feed(&mut j, 0.0, 6.0, |_| state(0.0, 0.0, 0.0));
        let t = feed(&mut j, t, 0.5, |_| state(0.0, 1.0, 0.0));
        let end = feed(&mut j, t, 3.0, |_| state(0.0, 0.0, 0.0));
        let v = j.verdict(end, 0);
        // Upright at 0 s; fell at 6 s, back for the last 3 s: held at the end, not throughout.
        assert_eq!(v.upright_time_s, Some(0.0));
        assert!(v.success && v.held_at_end && !v.held_from_upright);
        assert!(v.by(12.0, false) && !v.by(12.0, true));
        // The same run with one end-stop hit counted by the plant, or a sample at the rail.
        assert!(!j.verdict(end, 1).success);
        j.sample(end, &state(0.0, 0.0, -0.5));
        assert!(!j.verdict(end, 0).success);
    }

    #[test]
    fn the_end_hold_is_needed() {
        let mut j = Judge::new(0.5);
        let t = feed(&mut j, 0.0, 6.0, |_| state(0.0, 0.0, 0.0));
        let t = feed(&mut j, t, 0.1, |_| state(1.0, 0.0, 0.0));
        let end = feed(&mut j, t, 1.5, |_| state(0.0, 0.0, 0.0));
        let v = j.verdict(end, 0);
        assert!(v.upright_time_s.is_some() && !v.held_at_end && !v.success);
    }
}
