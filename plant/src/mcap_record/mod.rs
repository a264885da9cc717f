//! A loop's samples as an MCAP file that Foxglove (or any MCAP reader) opens.
//!
//! Written by [`Recorder`] into a [`Sink`]: an MCAP file ([`McapFile`]), or a live view. The file
//! is written with the `mcap` crate (Foxglove's own, the reference writer of the format), in
//! zstd-compressed chunks with message indexes and a summary, so a reader seeks by time.
//! Every message is JSON, every channel's schema JSON Schema ([`schemas`]). Channels:
//!
//! | topic | schema | one message per |
//! |---|---|---|
//! | `/state` | `dip.State` | state |
//! | `/command` | `dip.Command` | command |
//! | `/stage` | `dip.Stage` | change of the controller's stage |
//! | `/events` | `foxglove.Log` | event seen in the samples (below) |
//! | `/tf` | `foxglove.FrameTransforms` | state: `world -> cart -> rod1 -> rod2` |
//! | `/scene` | `foxglove.SceneUpdate` | recording (once: rail, cart, rods, locked to the frames) |
//!
//! Log time is plant time (a command's: its state's), publish time the sample's own
//! `t_published_ns` (`CLOCK_MONOTONIC`). The events are what the samples show: the safe state
//! entered and left, the first end-stop hit, the first miss of a run of misses and the next
//! answered period, HOLDs and their reasons, the end of the run, and the recorder's own gaps.
//! The supervisor's inner events and the faults a plant applies are not on the bus, so they
//! are not here.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use anyhow::Context;
use bus_types::{Command, CommandFlags, State, StateFlags};
use mcap::records::MessageHeader;

pub mod messages;
pub mod schemas;

pub use schemas::Geometry;

/// The recording's name in a command's output directory.
pub const FILE_NAME: &str = "run.mcap";

/// Recent states' plant times by `seq`, so a command is stamped with its state's plant time.
const PLANT_TIMES: usize = 8192;

/// Messages written per channel and gaps seen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Counts {
    pub states: u64,
    pub commands: u64,
    pub transforms: u64,
    pub events: u64,
    pub stages: u64,
    /// States missing between two recorded ones (`seq` gaps: the loop's or the recorder's).
    pub state_gaps: u64,
}

#[derive(Debug, Clone, Copy)]
struct Channels {
    state: u16,
    command: u16,
    stage: u16,
    events: u16,
    tf: u16,
}

/// Where the recorder's messages go: an MCAP file ([`McapFile`]), or a live view.
pub trait Sink {
    /// Opens a channel of JSON messages on `topic` with the JSON Schema `schema` named
    /// `schema_name`; returns its id for [`Sink::write`].
    fn channel(&mut self, topic: &str, schema_name: &str, schema: &str) -> anyhow::Result<u16>;
    /// Writes one message (`log_time`, `publish_time` in ns) on channel `id`.
    fn write(
        &mut self,
        id: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> anyhow::Result<()>;
    /// Ends the output (a file's summary and indexes); nothing by default.
    fn finish(self) -> anyhow::Result<()>
    where
        Self: Sized,
    {
        Ok(())
    }
}

/// An MCAP file being written: zstd chunks, message indexes, a summary when finished.
pub struct McapFile {
    writer: mcap::Writer<BufWriter<File>>,
}

impl std::fmt::Debug for McapFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapFile").finish_non_exhaustive()
    }
}

impl McapFile {
    /// Creates `path` (replacing a file there); `loop_name` goes into the file's metadata.
    pub fn create(path: &Path, loop_name: &str) -> anyhow::Result<Self> {
        let file =
            File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .library(concat!("dip/", env!("CARGO_PKG_VERSION"), " mcap-rs"))
            .create(BufWriter::new(file))
            .with_context(|| format!("cannot start the MCAP file {}", path.display()))?;
        let metadata = mcap::records::Metadata {
            name: "dip".into(),
            metadata: BTreeMap::from([("loop".to_owned(), loop_name.to_owned())]),
        };
        writer.write_metadata(&metadata)?;
        Ok(Self { writer })
    }
}

impl Sink for McapFile {
    fn channel(&mut self, topic: &str, schema_name: &str, schema: &str) -> anyhow::Result<u16> {
        let id = self
            .writer
            .add_schema(schema_name, "jsonschema", schema.as_bytes())?;
        Ok(self
            .writer
            .add_channel(id, topic, "json", &BTreeMap::new())?)
    }

    fn write(
        &mut self,
        id: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> anyhow::Result<()> {
        let header = MessageHeader {
            channel_id: id,
            sequence,
            log_time,
            publish_time,
        };
        Ok(self.writer.write_to_known_channel(&header, data)?)
    }

    /// Writes the summary and the indexes and closes the file (a file never finished has no
    /// summary; readers then scan it, and `mcap recover` repairs it).
    fn finish(mut self) -> anyhow::Result<()> {
        self.writer
            .finish()
            .context("cannot finish the MCAP file")?;
        let mut inner = self.writer.into_inner();
        std::io::Write::flush(&mut inner).context("cannot flush the MCAP file")?;
        Ok(())
    }
}

/// A loop's samples being recorded into a [`Sink`] (by default an MCAP file).
pub struct Recorder<S: Sink = McapFile> {
    sink: S,
    channels: Channels,
    half_length1: f64,
    text: String,
    plant_times: Box<[(u64, u64)]>,
    last_state: Option<State>,
    last_command: Option<Command>,
    newest_plant_ns: u64,
    counts: Counts,
    sequence: u32,
}

impl<S: Sink> std::fmt::Debug for Recorder<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("counts", &self.counts)
            .finish_non_exhaustive()
    }
}

impl Recorder<McapFile> {
    /// Creates the MCAP file `path` (replacing a file there) with the channels and the drawing
    /// of the rig; `loop_name` goes into the file's metadata.
    pub fn create(path: &Path, loop_name: &str, geometry: &Geometry) -> anyhow::Result<Self> {
        Self::new(McapFile::create(path, loop_name)?, geometry)
    }
}

impl<S: Sink> Recorder<S> {
    /// Opens the channels on `sink` and writes the drawing of the rig.
    pub fn new(mut sink: S, geometry: &Geometry) -> anyhow::Result<Self> {
        let channels = Channels {
            state: sink.channel("/state", "dip.State", &schemas::state())?,
            command: sink.channel("/command", "dip.Command", &schemas::command())?,
            stage: sink.channel("/stage", "dip.Stage", &schemas::stage())?,
            events: sink.channel("/events", "foxglove.Log", schemas::LOG)?,
            tf: sink.channel("/tf", "foxglove.FrameTransforms", schemas::FRAME_TRANSFORMS)?,
        };
        let scene = sink.channel("/scene", "foxglove.SceneUpdate", schemas::SCENE_UPDATE)?;
        sink.write(scene, 0, 0, 0, schemas::scene(geometry).as_bytes())?;
        Ok(Self {
            sink,
            channels,
            half_length1: geometry.half_lengths[0],
            text: String::with_capacity(1024),
            plant_times: vec![(u64::MAX, 0); PLANT_TIMES].into_boxed_slice(),
            last_state: None,
            last_command: None,
            newest_plant_ns: 0,
            counts: Counts::default(),
            sequence: 1,
        })
    }

    /// Finishes the sink (an MCAP file's summary and indexes); what was written.
    pub fn finish(self) -> anyhow::Result<Counts> {
        let counts = self.counts;
        self.sink.finish()?;
        Ok(counts)
    }

    /// What was written so far.
    pub fn counts(&self) -> Counts {
        self.counts
    }

    /// The newest state recorded.
    pub fn last_state(&self) -> Option<State> {
        self.last_state
    }

    fn put(&mut self, channel_id: u16, log_time: u64, publish_time: u64) -> anyhow::Result<()> {
        let sequence = self.sequence;
        self.sequence = self.sequence.wrapping_add(1);
        self.sink.write(
            channel_id,
            sequence,
            log_time,
            publish_time,
            self.text.as_bytes(),
        )
    }

    fn event(
        &mut self,
        at: u64,
        published: u64,
        level: u8,
        name: &str,
        message: &str,
    ) -> anyhow::Result<()> {
        messages::log(&mut self.text, at, level, name, message);
        self.counts.events += 1;
        self.put(self.channels.events, at, published)
    }

    /// Records one state: its message, the frames of the drawing, and the events it shows.
    pub fn state(&mut self, s: &State) -> anyhow::Result<()> {
        let at = plant_ns(s.plant_time_s);
        self.plant_times[(s.seq % PLANT_TIMES as u64) as usize] = (s.seq, at);
        self.newest_plant_ns = at;
        messages::state(&mut self.text, s);
        self.put(self.channels.state, at, s.t_published_ns)?;
        messages::frames(&mut self.text, at, &s.x, self.half_length1);
        self.put(self.channels.tf, at, s.t_published_ns)?;
        self.counts.states += 1;
        self.counts.transforms += 1;
        let before = self.last_state.map_or(0, |p| p.flags);
        if let Some(p) = self.last_state
            && s.seq > p.seq + 1
        {
            self.counts.state_gaps += s.seq - p.seq - 1;
            self.event(
                at,
                s.t_published_ns,
                3,
                "monitor",
                "states missing before this one (a seq gap)",
            )?;
        }
        let rose = |bit: u32| s.flags & bit != 0 && before & bit == 0;
        let fell = |bit: u32| s.flags & bit == 0 && before & bit != 0;
        let t = s.t_published_ns;
        if rose(StateFlags::SAFE_STATE) {
            self.event(
                at,
                t,
                3,
                "plant",
                "safe state entered (braking, commands ignored)",
            )?;
        }
        if fell(StateFlags::SAFE_STATE) {
            self.event(at, t, 2, "plant", "safe state left")?;
        }
        if rose(StateFlags::RAIL_END_STOP) {
            self.event(at, t, 3, "plant", "the cart hit an end stop")?;
        }
        if rose(StateFlags::COMMAND_MISSED) {
            self.event(at, t, 3, "plant", "no answer in time: command held")?;
        }
        if fell(StateFlags::COMMAND_MISSED) {
            self.event(at, t, 2, "plant", "answered in time again")?;
        }
        if s.flags & StateFlags::END_OF_RUN != 0 {
            self.event(at, t, 2, "plant", "end of run")?;
        }
        self.last_state = Some(*s);
        Ok(())
    }

    /// Records one command, stamped with its state's plant time, its stage when it changed
    /// and the start of a HOLD.
    pub fn command(&mut self, c: &Command) -> anyhow::Result<()> {
        let (seq, ns) = self.plant_times[(c.seq % PLANT_TIMES as u64) as usize];
        let at = if seq == c.seq {
            ns
        } else {
            self.newest_plant_ns
        };
        messages::command(&mut self.text, c);
        self.put(self.channels.command, at, c.t_published_ns)?;
        self.counts.commands += 1;
        let previous = self.last_command;
        if previous.is_none_or(|p| p.stage != c.stage) {
            self.text.clear();
            use std::fmt::Write as _;
            let _ = write!(
                self.text,
                "{{\"seq\":{},\"stage\":{},\"stage_name\":\"{}\"}}",
                c.seq,
                c.stage,
                messages::stage_name(c.stage)
            );
            self.put(self.channels.stage, at, c.t_published_ns)?;
            self.counts.stages += 1;
        }
        let held = |x: Option<Command>| x.is_some_and(|x| x.flags & CommandFlags::HOLD != 0);
        if held(Some(*c))
            && (!held(previous) || previous.is_some_and(|p| p.hold_reason != c.hold_reason))
        {
            let message = match c.hold_reason {
                1 => "HOLD: the state carried another contract version",
                2 => "HOLD: a non-finite value in the state",
                3 => "HOLD: a value out of range in the state",
                4 => "HOLD: the state was stale",
                5 => "HOLD: the law produced no usable command",
                _ => "HOLD",
            };
            self.event(at, c.t_published_ns, 3, "controller", message)?;
        }
        self.last_command = Some(*c);
        Ok(())
    }
}

/// Writes `recording`'s samples, in bus order, to the MCAP file `path` with the channels of a
/// live recording; what was written.
pub fn write_recording(
    recording: &crate::recording::Recording,
    path: &Path,
    geometry: &Geometry,
) -> anyhow::Result<Counts> {
    let mut recorder = Recorder::create(path, &recording.header.loop_name, geometry)?;
    for entry in &recording.entries {
        match entry {
            crate::recording::Entry::State(s) => recorder.state(s)?,
            crate::recording::Entry::Command(c) => recorder.command(c)?,
        }
    }
    recorder.finish()
}

/// Plant time in ns: the log time of everything recorded about a sample.
fn plant_ns(t: f64) -> u64 {
    if t.is_finite() && t > 0.0 {
        (t * 1e9).round() as u64
    } else {
        0
    }
}
