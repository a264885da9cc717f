//! Service names, derived from a loop name so many loops can share one machine.

use core::fmt;

/// Longest accepted loop name, in bytes.
const MAX_LOOP_NAME_LEN: usize = 64;

/// The name of one control loop: `[A-Za-z0-9_-]{1,64}`.
///
/// Every service of the loop is named `dip/<loop>/<what>`, so two loops with different names
/// never see each other's samples.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct LoopName(String);

/// Why a loop name was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LoopNameError {
    /// The name is empty.
    Empty,
    /// The name is longer than 64 bytes.
    TooLong(usize),
    /// The name holds a character outside `[A-Za-z0-9_-]`.
    BadCharacter(char),
}

impl fmt::Display for LoopNameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Empty => write!(f, "loop name is empty"),
            Self::TooLong(len) => {
                write!(
                    f,
                    "loop name is {len} bytes long, at most {MAX_LOOP_NAME_LEN} allowed"
                )
            }
            Self::BadCharacter(c) => write!(
                f,
                "loop name holds {c:?}; only letters, digits, '_' and '-' are allowed"
            ),
        }
    }
}

impl std::error::Error for LoopNameError {}

impl LoopName {
    /// Validates `name` as a loop name.
    pub fn new(name: &str) -> Result<Self, LoopNameError> {
        if name.is_empty() {
            return Err(LoopNameError::Empty);
        }
        if name.len() > MAX_LOOP_NAME_LEN {
            return Err(LoopNameError::TooLong(name.len()));
        }
        if let Some(c) = name
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '-'))
        {
            return Err(LoopNameError::BadCharacter(c));
        }
        Ok(Self(name.to_owned()))
    }

    /// The name as given.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The service names of this loop.
    pub fn services(&self) -> ServiceNames {
        let base = format!("dip/{}", self.0);
        ServiceNames {
            state: format!("{base}/state"),
            command: format!("{base}/command"),
            state_event: format!("{base}/state-ready"),
            command_event: format!("{base}/command-ready"),
        }
    }
}

impl Default for LoopName {
    fn default() -> Self {
        Self("default".to_owned())
    }
}

impl fmt::Display for LoopName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl core::str::FromStr for LoopName {
    type Err = LoopNameError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::new(s)
    }
}

/// The iceoryx2 services of one loop.
///
/// * `state`: publish-subscribe of [`crate::State`], plant -> controller.
/// * `command`: publish-subscribe of [`crate::Command`], controller -> plant.
/// * `state_event`, `command_event`: event services the publisher notifies after each sample,
///   for a peer that blocks instead of polling (`--wait event`).
///
/// QoS of the pub-sub services: subscriber buffer 1, history 0, safe overflow (latest value
/// wins; a dropped sample is a sequence gap, never back-pressure).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    pub state: String,
    pub command: String,
    pub state_event: String,
    pub command_event: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn services_are_derived_from_the_loop_name() {
        let names = LoopName::new("rig-2").unwrap().services();
        assert_eq!(names.state, "dip/rig-2/state");
        assert_eq!(names.command, "dip/rig-2/command");
        assert_ne!(
            names.state,
            LoopName::new("rig-3").unwrap().services().state
        );
    }

    #[test]
    fn bad_loop_names_are_refused_with_the_reason() {
        assert_eq!(LoopName::new(""), Err(LoopNameError::Empty));
        assert_eq!(LoopName::new("a/b"), Err(LoopNameError::BadCharacter('/')));
        assert_eq!(
            LoopName::new(&"x".repeat(65)),
            Err(LoopNameError::TooLong(65))
        );
        assert!(
            LoopName::new("a b")
                .unwrap_err()
                .to_string()
                .contains("' '")
        );
    }
}
