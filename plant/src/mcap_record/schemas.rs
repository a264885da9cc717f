//! The schemas of the recording's channels (all JSON Schema, messages JSON): the loop's own
//! `dip.State`, `dip.Command` and `dip.Stage`, and Foxglove's `foxglove.FrameTransforms`,
//! `foxglove.SceneUpdate` and `foxglove.Log` exactly as Foxglove publishes them (copied from
//! its SDK's `schemas/jsonschema/`), so its 3D and log panels take them out of the box.

use serde_json::json;

/// Foxglove's `foxglove.FrameTransforms`.
pub const FRAME_TRANSFORMS: &str = include_str!("foxglove_schemas/FrameTransforms.json");
/// Foxglove's `foxglove.SceneUpdate`.
pub const SCENE_UPDATE: &str = include_str!("foxglove_schemas/SceneUpdate.json");
/// Foxglove's `foxglove.Log`.
pub const LOG: &str = include_str!("foxglove_schemas/Log.json");

fn integer(description: &str) -> serde_json::Value {
    json!({"type": "integer", "description": description})
}

fn number(description: &str) -> serde_json::Value {
    json!({"type": ["number", "null"], "description": description})
}

/// `dip.State`: every field of the wire contract's state.
pub fn state() -> String {
    let mut x = serde_json::Map::new();
    let units = ["m", "m/s", "rad", "rad/s", "rad", "rad/s"];
    for (name, unit) in super::messages::STATE_NAMES.iter().zip(units) {
        x.insert((*name).into(), number(unit));
    }
    json!({
        "title": "dip.State",
        "description": "One plant sample (bus-types State, contract version 2); angles from upright, absolute; null for a non-finite value",
        "type": "object",
        "properties": {
            "contract_version": integer("2"),
            "flags": integer("StateFlags bits: 1 velocities valid, 2 rail end stop, 4 safe state, 8 actuator saturated, 16 simulated, 32 lockstep, 64 command missed, 128 end of run"),
            "seq": integer("period number from 0"),
            "plant_time_s": number("plant time, s"),
            "t_sampled_ns": integer("CLOCK_MONOTONIC ns, sensors read"),
            "t_published_ns": integer("CLOCK_MONOTONIC ns, handed to the bus"),
            "x": {"type": "object", "properties": x},
            "u_applied": number("cart acceleration applied over the period that ended here, m/s^2"),
            "command_seq_applied": integer("seq of the command applied; -1 if none"),
            "t_command_received_ns": integer("when that command was taken off the bus; 0 if none")
        }
    })
    .to_string()
}

/// `dip.Command`: every field of the wire contract's command, and the stage's name.
pub fn command() -> String {
    json!({
        "title": "dip.Command",
        "description": "One controller answer (bus-types Command, contract version 2)",
        "type": "object",
        "properties": {
            "contract_version": integer("2"),
            "flags": integer("CommandFlags bits: 1 velocities estimated, 2 hold, 4 shutdown"),
            "seq": integer("seq of the state it answers"),
            "u": number("cart acceleration to apply, m/s^2"),
            "stage": integer("0 idle, 1 swing rod 1, 2 swing rod 2, 3 balance, 4 rail guard"),
            "stage_name": {"type": "string"},
            "hold_reason": integer("0 none, 1 contract version, 2 non-finite, 3 out of range, 4 stale, 5 controller fault"),
            "t_state_sampled_ns": integer("echo of the state's t_sampled_ns"),
            "t_state_published_ns": integer("echo of the state's t_published_ns"),
            "t_state_received_ns": integer("when the controller took the state off the bus"),
            "t_computed_ns": integer("when the law finished"),
            "t_published_ns": integer("just before the command was handed to the bus")
        }
    })
    .to_string()
}

/// `dip.Stage`: the controller's stage, one message per change.
pub fn stage() -> String {
    json!({
        "title": "dip.Stage",
        "type": "object",
        "properties": {
            "seq": integer("seq of the first command in this stage"),
            "stage": integer("0 idle, 1 swing rod 1, 2 swing rod 2, 3 balance, 4 rail guard"),
            "stage_name": {"type": "string"}
        }
    })
    .to_string()
}

/// Geometry of the drawing, m.
#[derive(Debug, Clone, Copy)]
pub struct Geometry {
    /// Half-lengths of rod 1 and rod 2 (pivot to centre of mass).
    pub half_lengths: [f64; 2],
    /// Half-length of the rail.
    pub rail_half_length: f64,
}

impl Geometry {
    /// The drawing of the rig `p` on the simulator's rail.
    pub fn of(p: &crate::model::Params) -> Self {
        Self {
            half_lengths: [p.l1, p.l2],
            rail_half_length: crate::simulator::Limits::default().rail_half_length,
        }
    }
}

fn pose(z: f64) -> serde_json::Value {
    json!({"position": {"x": 0.0, "y": 0.0, "z": z}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}})
}

fn entity(
    frame: &str,
    id: &str,
    cubes: serde_json::Value,
    cylinders: serde_json::Value,
) -> serde_json::Value {
    json!({
        "timestamp": {"sec": 0, "nsec": 0},
        "frame_id": frame,
        "id": id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": true,
        "metadata": [],
        "arrows": [], "cubes": cubes, "spheres": [], "cylinders": cylinders,
        "lines": [], "triangles": [], "texts": [], "models": []
    })
}

/// The `foxglove.SceneUpdate` that draws the rig once, each part locked to its frame (see
/// [`super::messages::frames`]): the rail in `world`, the cart's box in `cart`, each rod a
/// cylinder along its frame's z axis.
pub fn scene(g: &Geometry) -> String {
    let color = |r: f64, gr: f64, b: f64| json!({"r": r, "g": gr, "b": b, "a": 1.0});
    let rod = |length: f64, c: serde_json::Value| {
        json!([{"pose": pose(0.5 * length), "size": {"x": 0.015, "y": 0.015, "z": length},
                "bottom_scale": 1.0, "top_scale": 1.0, "color": c}])
    };
    let [l1, l2] = g.half_lengths;
    let rail = json!([{"pose": pose(-0.03), "size": {"x": 2.0 * g.rail_half_length, "y": 0.02, "z": 0.01}, "color": color(0.5, 0.5, 0.5)}]);
    let cart = json!([{"pose": pose(-0.015), "size": {"x": 0.08, "y": 0.05, "z": 0.03}, "color": color(0.2, 0.4, 0.9)}]);
    json!({
        "deletions": [],
        "entities": [
            entity("world", "rail", rail, json!([])),
            entity("cart", "cart", cart, json!([])),
            entity("rod1", "rod1", json!([]), rod(2.0 * l1, color(0.9, 0.4, 0.1))),
            entity("rod2", "rod2", json!([]), rod(2.0 * l2, color(0.1, 0.7, 0.3)))
        ]
    })
    .to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn foxglove_schemas_are_the_published_ones() {
        for (text, title) in [
            (FRAME_TRANSFORMS, "foxglove.FrameTransforms"),
            (SCENE_UPDATE, "foxglove.SceneUpdate"),
            (LOG, "foxglove.Log"),
        ] {
            let v: serde_json::Value = serde_json::from_str(text).unwrap();
            assert_eq!(v["title"], title);
        }
    }

    #[test]
    fn the_scene_has_every_field_foxglove_requires() {
        let g = Geometry {
            half_lengths: [0.1, 0.2],
            rail_half_length: 0.5,
        };
        let scene: serde_json::Value = serde_json::from_str(&scene(&g)).unwrap();
        let schema: serde_json::Value = serde_json::from_str(SCENE_UPDATE).unwrap();
        let required = schema["properties"]["entities"]["items"]["required"]
            .as_array()
            .unwrap();
        for e in scene["entities"].as_array().unwrap() {
            for key in required {
                assert!(e.get(key.as_str().unwrap()).is_some(), "{key} missing");
            }
        }
        assert_eq!(scene["entities"][3]["cylinders"][0]["size"]["z"], 0.4);
    }
}
