//! The two sample types: [`State`] (plant -> controller) and [`Command`] (controller -> plant).

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::STATE_DIM;

/// Index of each entry in [`State::x`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(usize)]
pub enum StateIndex {
    /// Cart position, m.
    X = 0,
    /// Cart velocity, m/s.
    XDot = 1,
    /// Rod 1 angle from upright, rad.
    Theta1 = 2,
    /// Rod 1 angular rate, rad/s.
    Theta1Dot = 3,
    /// Rod 2 angle from upright (absolute, not relative to rod 1), rad.
    Theta2 = 4,
    /// Rod 2 angular rate, rad/s.
    Theta2Dot = 5,
}

/// Bit flags carried in [`State::flags`].
///
/// Plain `u32` constants rather than a bitflags type so the layout stays trivially `repr(C)`.
#[derive(Debug, Clone, Copy)]
pub struct StateFlags;

impl StateFlags {
    /// The velocity entries are measured (or exact, in a simulator). When clear, the plant
    /// measures positions only, the velocity entries are meaningless, and the controller must
    /// estimate velocities.
    pub const VELOCITIES_VALID: u32 = 1 << 0;
    /// The cart has hit an end stop of the rail at some point of this run (sticky).
    pub const RAIL_END_STOP: u32 = 1 << 1;
    /// The plant is in its safe state (braking the cart to rest) and ignores commands.
    pub const SAFE_STATE: u32 = 1 << 2;
    /// The plant applied the previous command's `u` clamped to its actuator limit.
    pub const ACTUATOR_SATURATED: u32 = 1 << 3;
    /// The plant is a simulation (time is simulated; in lockstep it advances only on commands).
    pub const SIMULATED: u32 = 1 << 4;
    /// The plant runs in lockstep: it waits for the command answering this state before it steps.
    pub const LOCKSTEP: u32 = 1 << 5;
    /// The last tick had no fresh command; the plant held the previous one.
    pub const COMMAND_MISSED: u32 = 1 << 6;
    /// The plant ends the run after this sample; the controller answers it and exits.
    pub const END_OF_RUN: u32 = 1 << 7;
    /// Not a sample: a bare ping of the simulator's in-loop floor (`plant run
    /// --probe-floor`), sent in the middle of a period on the loop's own services. The
    /// controller answers it at once with its echo ([`CommandFlags::PROBE`]) and takes nothing
    /// else from it. A hardware driver never sets it.
    pub const PROBE: u32 = 1 << 8;
}

/// Bit flags carried in [`Command::flags`].
#[derive(Debug, Clone, Copy)]
pub struct CommandFlags;

impl CommandFlags {
    /// The controller computed this command from estimated velocities.
    pub const VELOCITIES_ESTIMATED: u32 = 1 << 0;
    /// The controller refuses to drive (bad or stale state, see [`Command::hold_reason`]): `u`
    /// is 0 and the plant treats this like a missing command for its watchdog.
    pub const HOLD: u32 = 1 << 1;
    /// The controller asks the plant to end the run (lockstep and benchmark runs).
    pub const SHUTDOWN: u32 = 1 << 2;
    /// Not a command: the echo of a [`StateFlags::PROBE`] ping (its `seq` and stamps; `u` 0).
    pub const PROBE: u32 = 1 << 3;
}

/// A `u32` enum of the wire: its variants with their wire values, and `from_wire`, the
/// variant for a wire value (`None` for a value this contract does not define).
macro_rules! wire_enum {
    (
        $(#[$meta:meta])*
        pub enum $name:ident {
            $($(#[$variant_meta:meta])* $variant:ident = $value:literal,)+
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
        #[repr(u32)]
        pub enum $name {
            $($(#[$variant_meta])* $variant = $value,)+
        }

        impl $name {
            /// The variant for a wire value, or `None` for a value this contract does not
            /// define.
            pub const fn from_wire(value: u32) -> Option<Self> {
                match value {
                    $($value => Some(Self::$variant),)+
                    _ => None,
                }
            }
        }
    };
}

wire_enum! {
    /// Why a command carries [`CommandFlags::HOLD`] ([`Command::hold_reason`]).
    pub enum HoldReason {
        /// Not a HOLD.
        None = 0,
        /// The state carried another contract version (its flags were not acted on either).
        ContractVersion = 1,
        /// A NaN or an infinity in a value the controller reads.
        NonFinite = 2,
        /// A finite value beyond the controller's bounds of a believable state.
        OutOfRange = 3,
        /// Real time: the state was sampled too long before it arrived.
        Stale = 4,
        /// The controller's own law produced no usable command.
        ControllerFault = 5,
    }
}

wire_enum! {
    /// Which stage of the swing-up produced a command.
    pub enum Stage {
        /// No law is active (start-up, hold, or a refused state).
        Idle = 0,
        /// Stage 1: energy swing of rod 1.
        SwingRod1 = 1,
        /// Stage 2: hold rod 1 upright while the quasi-car swings rod 2.
        SwingRod2 = 2,
        /// Stage 3: hold both rods upright.
        Balance = 3,
        /// The rail guard overrides the law to keep the cart inside the rail.
        RailGuard = 4,
    }
}

impl Stage {
    /// The stage's name as the controller's summaries and the recordings spell it.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Idle => "idle",
            Self::SwingRod1 => "swing_rod1",
            Self::SwingRod2 => "swing_rod2",
            Self::Balance => "balance",
            Self::RailGuard => "rail_guard",
        }
    }
}

/// One sample of the plant, published once per tick.
///
/// Timestamps are `CLOCK_MONOTONIC` nanoseconds. `seq` counts ticks from 0 and increases by
/// exactly one per tick; a jump is a gap the controller counts.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("dip::State")]
#[repr(C)]
pub struct State {
    /// Must equal [`crate::CONTRACT_VERSION`].
    pub contract_version: u32,
    /// [`StateFlags`] bits.
    pub flags: u32,
    /// Tick number, from 0.
    pub seq: u64,
    /// Plant time of the sample, s (`seq * period` for a simulator; the driver's clock otherwise).
    pub plant_time_s: f64,
    /// When the sensors were read.
    pub t_sampled_ns: u64,
    /// When this sample was handed to the bus.
    pub t_published_ns: u64,
    /// `[x, x_dot, theta1, theta1_dot, theta2, theta2_dot]`, see [`StateIndex`].
    pub x: [f64; STATE_DIM],
    /// The cart acceleration the plant applied over the period that ended at this sample, m/s^2.
    pub u_applied: f64,
    /// `seq` of the command applied over that period (`u64::MAX` if none yet).
    pub command_seq_applied: u64,
    /// When that command was received by the plant (0 if none yet).
    pub t_command_received_ns: u64,
}

/// One command, published by the controller in answer to exactly one [`State`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("dip::Command")]
#[repr(C)]
pub struct Command {
    /// Must equal [`crate::CONTRACT_VERSION`].
    pub contract_version: u32,
    /// [`CommandFlags`] bits.
    pub flags: u32,
    /// `seq` of the state this command answers.
    pub seq: u64,
    /// Cart acceleration to apply until the next command, m/s^2.
    pub u: f64,
    /// [`Stage`] as its `u32` wire value.
    pub stage: u32,
    /// [`HoldReason`] as its `u32` wire value (0 unless `HOLD` is set).
    pub hold_reason: u32,
    /// Echo of [`State::t_sampled_ns`] of the answered state.
    pub t_state_sampled_ns: u64,
    /// Echo of [`State::t_published_ns`] of the answered state.
    pub t_state_published_ns: u64,
    /// When the controller took the state off the bus.
    pub t_state_received_ns: u64,
    /// When the control law finished (just before publishing).
    pub t_computed_ns: u64,
    /// When this command was handed to the bus.
    pub t_published_ns: u64,
}

impl State {
    /// A state with every field zeroed except the contract version.
    pub const fn zeroed() -> Self {
        Self {
            contract_version: crate::CONTRACT_VERSION,
            flags: 0,
            seq: 0,
            plant_time_s: 0.0,
            t_sampled_ns: 0,
            t_published_ns: 0,
            x: [0.0; STATE_DIM],
            u_applied: 0.0,
            command_seq_applied: u64::MAX,
            t_command_received_ns: 0,
        }
    }
}

impl Default for State {
    fn default() -> Self {
        Self::zeroed()
    }
}

impl Command {
    /// A command with every field zeroed except the contract version.
    pub const fn zeroed() -> Self {
        Self {
            contract_version: crate::CONTRACT_VERSION,
            flags: 0,
            seq: 0,
            u: 0.0,
            stage: Stage::Idle as u32,
            hold_reason: HoldReason::None as u32,
            t_state_sampled_ns: 0,
            t_state_published_ns: 0,
            t_state_received_ns: 0,
            t_computed_ns: 0,
            t_published_ns: 0,
        }
    }
}

impl Default for Command {
    fn default() -> Self {
        Self::zeroed()
    }
}

// The layout is part of the contract: a driver in another language reproduces it byte for byte.
const _: () = {
    assert!(core::mem::size_of::<State>() == 112);
    assert!(core::mem::align_of::<State>() == 8);
    assert!(core::mem::offset_of!(State, seq) == 8);
    assert!(core::mem::offset_of!(State, x) == 40);
    assert!(core::mem::offset_of!(State, u_applied) == 88);
    assert!(core::mem::size_of::<Command>() == 72);
    assert!(core::mem::align_of::<Command>() == 8);
    assert!(core::mem::offset_of!(Command, u) == 16);
    assert!(core::mem::offset_of!(Command, stage) == 24);
    assert!(core::mem::offset_of!(Command, t_published_ns) == 64);
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_round_trip_through_serde() {
        let mut state = State::zeroed();
        state.seq = 42;
        state.x = [0.1, -0.2, 3.0, 0.5, -3.1, 1e-9];
        let text = serde_json::to_string(&state).unwrap();
        assert_eq!(serde_json::from_str::<State>(&text).unwrap(), state);

        let mut command = Command::zeroed();
        command.u = -14.5;
        command.stage = Stage::Balance as u32;
        let text = serde_json::to_string(&command).unwrap();
        assert_eq!(serde_json::from_str::<Command>(&text).unwrap(), command);
    }

    #[test]
    fn stage_wire_values_round_trip_and_unknown_is_refused() {
        for stage in [
            Stage::Idle,
            Stage::SwingRod1,
            Stage::SwingRod2,
            Stage::Balance,
            Stage::RailGuard,
        ] {
            assert_eq!(Stage::from_wire(stage as u32), Some(stage));
        }
        assert_eq!(Stage::from_wire(5), None);
    }

    #[test]
    fn hold_reason_wire_values_round_trip_and_unknown_is_refused() {
        for reason in [
            HoldReason::None,
            HoldReason::ContractVersion,
            HoldReason::NonFinite,
            HoldReason::OutOfRange,
            HoldReason::Stale,
            HoldReason::ControllerFault,
        ] {
            assert_eq!(HoldReason::from_wire(reason as u32), Some(reason));
        }
        assert_eq!(HoldReason::from_wire(6), None);
    }

    #[test]
    fn state_index_matches_vector_layout() {
        assert_eq!(StateIndex::Theta2Dot as usize, STATE_DIM - 1);
    }
}
