//! Recordings of every sample on a loop's bus, for replay and for offline analysis.
//!
//! Format (`.diprec`, JSON lines, serde): the first line is a [`RecordingHeader`]; every further
//! line is one [`Entry`]: `{"state": {...}}` for a state the plant published or
//! `{"command": {...}}` for a command the plant received, in the order they happened. Numbers are
//! written by `serde_json` in their shortest round-trip form, so a replay reads back the exact
//! bits that crossed the bus.

use std::fmt::Write as _;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;

use bus_types::{Command, State};
use serde::{Deserialize, Serialize};

/// Format name written in every header.
pub const FORMAT: &str = "dip-recording";
/// Version of the recording format.
pub const FORMAT_VERSION: u32 = 1;

/// First line of a recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingHeader {
    /// Always [`FORMAT`].
    pub format: String,
    /// [`FORMAT_VERSION`] of the writer.
    pub format_version: u32,
    /// The bus contract version of the samples.
    pub contract_version: u32,
    /// Loop name of the recorded run.
    pub loop_name: String,
    /// Control period, s.
    pub period_s: f64,
    /// Free text: who recorded, which clock and backend.
    pub source: String,
}

impl RecordingHeader {
    /// A header for a run of `loop_name` at `period_s`.
    pub fn new(loop_name: &str, period_s: f64, source: &str) -> Self {
        Self {
            format: FORMAT.to_owned(),
            format_version: FORMAT_VERSION,
            contract_version: bus_types::CONTRACT_VERSION,
            loop_name: loop_name.to_owned(),
            period_s,
            source: source.to_owned(),
        }
    }
}

/// One recorded sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Entry {
    State(State),
    Command(Command),
}

/// A whole recording in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    pub header: RecordingHeader,
    pub entries: Vec<Entry>,
}

/// Why a recording could not be read.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {message}")]
    Format {
        path: String,
        line: usize,
        message: String,
    },
}

impl Recording {
    /// An empty recording with room for `capacity` entries (so recording never reallocates).
    pub fn with_capacity(header: RecordingHeader, capacity: usize) -> Self {
        Self {
            header,
            entries: Vec::with_capacity(capacity),
        }
    }

    /// The recorded states, in order.
    pub fn states(&self) -> impl Iterator<Item = &State> {
        self.entries.iter().filter_map(|e| match e {
            Entry::State(s) => Some(s),
            Entry::Command(_) => None,
        })
    }

    /// The recorded commands, in order.
    pub fn commands(&self) -> impl Iterator<Item = &Command> {
        self.entries.iter().filter_map(|e| match e {
            Entry::Command(c) => Some(c),
            Entry::State(_) => None,
        })
    }

    /// Writes the recording as JSON lines to `path`, whole or not at all (see
    /// [`crate::runtime::output`]).
    pub fn write(&self, path: &Path) -> Result<(), crate::runtime::output::OutputError> {
        crate::runtime::output::write_file(path, |out| self.write_to(out))
    }

    /// Writes the recording as JSON lines to `out`.
    pub fn write_to<W: Write>(&self, mut out: W) -> std::io::Result<()> {
        serde_json::to_writer(&mut out, &self.header)?;
        out.write_all(b"\n")?;
        for entry in &self.entries {
            serde_json::to_writer(&mut out, entry)?;
            out.write_all(b"\n")?;
        }
        out.flush()
    }

    /// Reads a recording, refusing another format, format version or contract version.
    pub fn read(path: &Path) -> Result<Self, RecordingError> {
        let name = path.display().to_string();
        let file = std::fs::File::open(path).map_err(|source| RecordingError::Io {
            path: name.clone(),
            source,
        })?;
        let format_error = |line: usize, message: String| RecordingError::Format {
            path: name.clone(),
            line,
            message,
        };
        let mut lines = BufReader::new(file).lines();
        let first = lines
            .next()
            .ok_or_else(|| format_error(1, "empty file, expected a recording header".to_owned()))?
            .map_err(|source| RecordingError::Io {
                path: name.clone(),
                source,
            })?;
        let header: RecordingHeader = serde_json::from_str(&first)
            .map_err(|e| format_error(1, format!("not a recording header: {e}")))?;
        if header.format != FORMAT || header.format_version != FORMAT_VERSION {
            return Err(format_error(
                1,
                format!(
                    "format {:?} version {} is not {FORMAT:?} version {FORMAT_VERSION}",
                    header.format, header.format_version
                ),
            ));
        }
        if header.contract_version != bus_types::CONTRACT_VERSION {
            return Err(format_error(
                1,
                format!(
                    "recorded with contract version {}, this build speaks {}",
                    header.contract_version,
                    bus_types::CONTRACT_VERSION
                ),
            ));
        }
        let mut entries = Vec::new();
        for (i, line) in lines.enumerate() {
            let line = line.map_err(|source| RecordingError::Io {
                path: name.clone(),
                source,
            })?;
            if line.trim().is_empty() {
                continue;
            }
            let entry =
                serde_json::from_str(&line).map_err(|e| format_error(i + 2, e.to_string()))?;
            entries.push(entry);
        }
        Ok(Self { header, entries })
    }

    /// The states as CSV (`seq,t,x,...,u_applied,flags`) and the commands as CSV
    /// (`seq,u,stage,flags` and the timestamps), for plotting tools.
    pub fn to_csv(&self) -> (String, String) {
        let mut states = String::from(
            "seq,plant_time_s,x,x_dot,theta1,theta1_dot,theta2,theta2_dot,u_applied,flags,t_sampled_ns,t_published_ns,t_command_received_ns\n",
        );
        for s in self.states() {
            let _ = write!(states, "{},{}", s.seq, s.plant_time_s);
            for v in s.x {
                let _ = write!(states, ",{v}");
            }
            let _ = writeln!(
                states,
                ",{},{},{},{},{}",
                s.u_applied, s.flags, s.t_sampled_ns, s.t_published_ns, s.t_command_received_ns
            );
        }
        let mut commands = String::from(
            "seq,u,stage,flags,t_state_sampled_ns,t_state_published_ns,t_state_received_ns,t_computed_ns,t_published_ns\n",
        );
        for c in self.commands() {
            let _ = writeln!(
                commands,
                "{},{},{},{},{},{},{},{},{}",
                c.seq,
                c.u,
                c.stage,
                c.flags,
                c.t_state_sampled_ns,
                c.t_state_published_ns,
                c.t_state_received_ns,
                c.t_computed_ns,
                c.t_published_ns
            );
        }
        (states, commands)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_recording() -> Recording {
        let mut rec = Recording::with_capacity(RecordingHeader::new("t", 0.001, "test"), 4);
        let mut s = State::zeroed();
        s.x = [
            0.1,
            1.0 / 3.0,
            std::f64::consts::PI,
            -1e-300,
            2.5e10,
            f64::MIN_POSITIVE,
        ];
        rec.entries.push(Entry::State(s));
        let mut c = Command::zeroed();
        c.u = 0.1 + 0.2;
        c.t_published_ns = u64::MAX - 1;
        rec.entries.push(Entry::Command(c));
        rec
    }

    #[test]
    fn recordings_round_trip_bit_for_bit() {
        let dir = std::env::temp_dir().join(format!("dip-rec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.diprec");
        let rec = sample_recording();
        rec.write(&path).unwrap();
        let back = Recording::read(&path).unwrap();
        assert_eq!(back, rec);
        let (s, c) = back.to_csv();
        assert_eq!((s.lines().count(), c.lines().count()), (2, 2));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn foreign_files_are_refused_with_file_and_line() {
        let dir = std::env::temp_dir().join(format!("dip-rec-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("b.diprec");
        std::fs::write(&path, "{\"hello\": 1}\n").unwrap();
        let e = Recording::read(&path).unwrap_err().to_string();
        assert!(e.contains("b.diprec:1: not a recording header"), "{e}");
        let mut header = RecordingHeader::new("t", 0.001, "test");
        header.contract_version = 99;
        std::fs::write(&path, serde_json::to_string(&header).unwrap() + "\n").unwrap();
        assert!(
            Recording::read(&path)
                .unwrap_err()
                .to_string()
                .contains("contract version 99")
        );
        let good = serde_json::to_string(&RecordingHeader::new("t", 0.001, "test")).unwrap();
        std::fs::write(&path, good + "\n{\"state\": 3}\n").unwrap();
        assert!(
            Recording::read(&path)
                .unwrap_err()
                .to_string()
                .contains("b.diprec:2:")
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
