//! The JSON text of each recorded message, written into a buffer the recorder reuses, so a
//! sample costs no allocation once the buffer has grown to the longest message.
//!
//! Field names are those of the wire contract (`bus-types`), the state vector's entries named
//! as in its docs (`x`, `x_dot`, `theta1`, ...). A non-finite number is written `null` (JSON
//! has no NaN); the contract's fields are otherwise copied exactly (`{}` of an `f64` prints
//! the shortest text that reads back to the same bits).

use std::fmt::Write as _;

use bus_types::{Command, State};

/// The names of the state vector's entries, in wire order.
pub const STATE_NAMES: [&str; 6] = ["x", "x_dot", "theta1", "theta1_dot", "theta2", "theta2_dot"];

/// Writes `v` as a JSON number, or `null` when it is not finite.
fn num(out: &mut String, v: f64) {
    if v.is_finite() {
        let _ = write!(out, "{v}");
    } else {
        out.push_str("null");
    }
}

/// A Foxglove `time` object (`{"sec":..,"nsec":..}`) for `ns` nanoseconds.
fn time(out: &mut String, ns: u64) {
    let _ = write!(
        out,
        "{{\"sec\":{},\"nsec\":{}}}",
        ns / 1_000_000_000,
        ns % 1_000_000_000
    );
}

/// Starts a sample's message afresh with the fields every sample carries.
fn header(out: &mut String, contract_version: u32, flags: u32, seq: u64) {
    out.clear();
    let _ = write!(
        out,
        "{{\"contract_version\":{contract_version},\"flags\":{flags},\"seq\":{seq}"
    );
}

/// The `dip.State` message of `s`.
pub fn state(out: &mut String, s: &State) {
    header(out, s.contract_version, s.flags, s.seq);
    out.push_str(",\"plant_time_s\":");
    num(out, s.plant_time_s);
    let _ = write!(
        out,
        ",\"t_sampled_ns\":{},\"t_published_ns\":{},\"x\":{{",
        s.t_sampled_ns, s.t_published_ns
    );
    for (i, (name, v)) in STATE_NAMES.iter().zip(s.x).enumerate() {
        if i > 0 {
            out.push(',');
        }
        let _ = write!(out, "\"{name}\":");
        num(out, v);
    }
    out.push_str("},\"u_applied\":");
    num(out, s.u_applied);
    // u64::MAX (no command applied yet) is beyond a double's exact integers; -1 says "none".
    if s.command_seq_applied == u64::MAX {
        out.push_str(",\"command_seq_applied\":-1");
    } else {
        let _ = write!(out, ",\"command_seq_applied\":{}", s.command_seq_applied);
    }
    let _ = write!(
        out,
        ",\"t_command_received_ns\":{}}}",
        s.t_command_received_ns
    );
}

/// The `dip.Command` message of `c`, with the name of its stage.
pub fn command(out: &mut String, c: &Command) {
    header(out, c.contract_version, c.flags, c.seq);
    out.push_str(",\"u\":");
    num(out, c.u);
    let _ = write!(
        out,
        ",\"stage\":{},\"stage_name\":\"{}\",\"hold_reason\":{},\"t_state_sampled_ns\":{},\"t_state_published_ns\":{},\"t_state_received_ns\":{},\"t_computed_ns\":{},\"t_published_ns\":{}}}",
        c.stage,
        stage_name(c.stage),
        c.hold_reason,
        c.t_state_sampled_ns,
        c.t_state_published_ns,
        c.t_state_received_ns,
        c.t_computed_ns,
        c.t_published_ns
    );
}

/// The stage's name as the controller's summaries spell it, `unknown` for a value the
/// contract does not define.
pub fn stage_name(stage: u32) -> &'static str {
    bus_types::Stage::from_wire(stage).map_or("unknown", bus_types::Stage::name)
}

/// A `foxglove.Log` message at `log_time_ns` of `level` (2 info, 3 warning, 4 error) from
/// `name` (`plant` or `controller`).
pub fn log(out: &mut String, log_time_ns: u64, level: u8, name: &str, message: &str) {
    out.clear();
    out.push_str("{\"timestamp\":");
    time(out, log_time_ns);
    let _ = write!(
        out,
        ",\"level\":{level},\"message\":\"{message}\",\"name\":\"{name}\",\"file\":\"\",\"line\":0}}"
    );
}

/// A `foxglove.FrameTransforms` message placing the cart and both rods at `log_time_ns`:
/// `world -> cart` along the rail (the world's x axis, z up), `cart -> rod1` at the pivot and
/// `rod1 -> rod2` at the joint, `2 * half_length1` up rod 1. Each rod's frame has its z axis
/// along the rod. An angle is measured from upright, positive towards -x (a positive cart
/// acceleration tilts the rods towards positive angles), so a rod's frame is turned by
/// `-theta` about y.
pub fn frames(out: &mut String, log_time_ns: u64, x: &[f64; 6], half_length1: f64) {
    out.clear();
    out.push_str("{\"transforms\":[");
    let finite = |v: f64| if v.is_finite() { v } else { 0.0 };
    let (cart, th1, th2) = (finite(x[0]), finite(x[2]), finite(x[4]));
    let frames = [
        ("world", "cart", [cart, 0.0, 0.0], 0.0),
        ("cart", "rod1", [0.0, 0.0, 0.0], -th1),
        ("rod1", "rod2", [0.0, 0.0, 2.0 * half_length1], -(th2 - th1)),
    ];
    for (i, (parent, child, t, angle)) in frames.into_iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        out.push_str("{\"timestamp\":");
        time(out, log_time_ns);
        let (half_sin, half_cos) = (0.5 * angle).sin_cos();
        let _ = write!(
            out,
            ",\"parent_frame_id\":\"{parent}\",\"child_frame_id\":\"{child}\",\"translation\":{{\"x\":{},\"y\":{},\"z\":{}}},\"rotation\":{{\"x\":0,\"y\":{half_sin},\"z\":0,\"w\":{half_cos}}}}}",
            t[0], t[1], t[2]
        );
    }
    out.push_str("]}");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_reads_back_with_every_field() {
        let mut s = State::zeroed();
        s.seq = 7;
        s.plant_time_s = 0.007;
        s.x = [0.1, -0.2, std::f64::consts::PI, 1e-9, 3.0, f64::NAN];
        s.command_seq_applied = u64::MAX;
        let mut out = String::new();
        state(&mut out, &s);
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        assert_eq!(v["seq"], 7);
        assert_eq!(v["plant_time_s"], 0.007);
        assert_eq!(v["x"]["theta1"].as_f64(), Some(std::f64::consts::PI));
        assert_eq!(v["x"]["theta1_dot"].as_f64(), Some(1e-9));
        assert!(v["x"]["theta2_dot"].is_null());
        assert_eq!(v["command_seq_applied"], -1);
        assert_eq!(v.as_object().unwrap().len(), 10);
    }

    #[test]
    fn a_command_names_its_stage() {
        let mut c = Command::zeroed();
        c.stage = 3;
        c.u = -2.5;
        let mut out = String::new();
        command(&mut out, &c);
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        assert_eq!(v["stage_name"], "balance");
        assert_eq!(v["u"], -2.5);
        assert_eq!(v.as_object().unwrap().len(), 12);
    }

    #[test]
    fn the_rods_frames_turn_against_their_angles() {
        let mut out = String::new();
        let x = [0.25, 0.0, std::f64::consts::FRAC_PI_2, 0.0, 0.0, 0.0];
        frames(&mut out, 1_500_000_000, &x, 0.1);
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        let t = &v["transforms"];
        assert_eq!(t[0]["translation"]["x"], 0.25);
        assert_eq!(t[0]["timestamp"]["sec"], 1);
        assert_eq!(t[0]["timestamp"]["nsec"], 500_000_000);
        // rod 1 at +pi/2 lies along -x: its z axis turned by -pi/2 about y.
        let y = t[1]["rotation"]["y"].as_f64().unwrap();
        assert!((y + (std::f64::consts::FRAC_PI_4).sin()).abs() < 1e-12);
        // rod 2 upright in the world: turned back by +pi/2 relative to rod 1.
        let y2 = t[2]["rotation"]["y"].as_f64().unwrap();
        assert!((y2 - (std::f64::consts::FRAC_PI_4).sin()).abs() < 1e-12);
        assert_eq!(t[2]["translation"]["z"], 0.2);
    }

    #[test]
    fn a_log_line_is_json() {
        let mut out = String::new();
        log(&mut out, 42, 3, "plant", "safe state entered");
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        assert_eq!(v["level"], 3);
        assert_eq!(v["timestamp"]["nsec"], 42);
        assert_eq!(v["message"], "safe state entered");
    }
}
