//! How plant time advances: the plant's `--clock`, recorded in its summary.

use serde::{Deserialize, Serialize};

/// How plant time advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClockMode {
    /// Absolute-deadline periodic ticks at `--rate`.
    Realtime,
    /// Step only once the command answering the current state has arrived.
    Lockstep,
}

impl ClockMode {
    /// The flag value (and the summary's).
    pub const fn as_str(self) -> &'static str {
        match self {
            ClockMode::Realtime => "realtime",
            ClockMode::Lockstep => "lockstep",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_json_name_is_the_flag_value() {
        for mode in [ClockMode::Realtime, ClockMode::Lockstep] {
            let json = serde_json::to_value(mode).unwrap();
            assert_eq!(json, serde_json::Value::from(mode.as_str()));
            assert_eq!(serde_json::from_value::<ClockMode>(json).unwrap(), mode);
        }
    }
}
