//! The live view (`--live`): the recorder's channels served over the Foxglove WebSocket
//! protocol on 127.0.0.1 by the Foxglove SDK's server, so the app shows a run as it happens
//! (Open connection, Foxglove WebSocket, `ws://127.0.0.1:8765`).
//!
//! Messages go to the clients subscribed to their channel, through the SDK's bounded queue per
//! client (it drops for a client that cannot keep up), so a slow viewer never holds the
//! recorder. The drawing of the rig is sent again every second for viewers that join late.

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context as _, anyhow};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use plant::mcap_record::{McapFile, Sink};

/// The port of the live view when `--port` is not given (the Foxglove app's default).
pub const DEFAULT_PORT: u16 = 8765;

/// How often the drawing of the rig is sent again.
const SCENE_EVERY: Duration = Duration::from_secs(1);

/// `--live` and `--port`.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct LiveArgs {
    /// Also serve the recording's channels live over the Foxglove WebSocket protocol on
    /// 127.0.0.1 (`--port`), for the Foxglove app.
    #[arg(long)]
    pub live: bool,
    /// Port of the live view (0: any free port, printed) [0, 65535].
    #[arg(long, default_value_t = DEFAULT_PORT, requires = "live")]
    pub port: u16,
}

impl LiveArgs {
    /// The port to serve on, when `--live` is given.
    pub fn port(&self) -> Option<u16> {
        self.live.then_some(self.port)
    }
}

/// The WebSocket server of the live view and its channels.
pub struct LiveServer {
    server: Option<foxglove::WebSocketServerHandle>,
    context: Arc<Context>,
    channels: Vec<Arc<RawChannel>>,
    scene: Option<(usize, Vec<u8>)>,
    scene_sent: Instant,
}

impl std::fmt::Debug for LiveServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveServer")
            .field("port", &self.port())
            .finish_non_exhaustive()
    }
}

impl LiveServer {
    /// Serves on 127.0.0.1:`port` (0: a free port); an error naming the port when it cannot.
    pub fn start(port: u16) -> anyhow::Result<Self> {
        // A context of its own: the channels reach this server only, whatever else the
        // process runs.
        let context = Context::new();
        let server = WebSocketServer::new()
            .name("dip bench monitor")
            .bind("127.0.0.1", port)
            .context(&context)
            .start_blocking()
            .map_err(|e| anyhow!("--port {port}: cannot serve the live view on 127.0.0.1: {e}"))?;
        Ok(Self {
            server: Some(server),
            context,
            channels: Vec::new(),
            scene: None,
            scene_sent: Instant::now(),
        })
    }

    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.server.as_ref().map_or(0, |s| s.port())
    }
}

impl Sink for LiveServer {
    fn channel(&mut self, topic: &str, schema_name: &str, schema: &str) -> anyhow::Result<u16> {
        let channel = ChannelBuilder::new(topic)
            .message_encoding("json")
            .schema(Schema::new(
                schema_name,
                "jsonschema",
                schema.as_bytes().to_vec(),
            ))
            .context(&self.context)
            .build_raw()
            .with_context(|| format!("live channel {topic}"))?;
        self.channels.push(channel);
        Ok(u16::try_from(self.channels.len() - 1)?)
    }

    fn write(
        &mut self,
        id: u16,
        _sequence: u32,
        log_time: u64,
        _publish_time: u64,
        data: &[u8],
    ) -> anyhow::Result<()> {
        let id = usize::from(id);
        let meta = PartialMetadata {
            log_time: Some(log_time),
        };
        if self.scene.is_none() && self.channels[id].topic() == "/scene" {
            self.scene = Some((id, data.to_vec()));
            self.scene_sent = Instant::now();
        } else if let Some((scene, drawing)) = &self.scene
            && self.scene_sent.elapsed() >= SCENE_EVERY
        {
            self.scene_sent = Instant::now();
            self.channels[*scene].log_with_meta(drawing, meta);
        }
        self.channels[id].log_with_meta(data, meta);
        Ok(())
    }

    fn finish(mut self) -> anyhow::Result<()> {
        if let Some(server) = self.server.take() {
            // Waits for the clients to be told the server is going, so none is left hanging.
            server.stop().wait_blocking();
        }
        Ok(())
    }
}

/// What the monitor writes to: the MCAP file, the live view, or both.
#[derive(Debug)]
pub struct MonitorSink {
    file: Option<McapFile>,
    live: Option<LiveServer>,
    /// Each channel's id in the file and in the live view.
    ids: Vec<(u16, u16)>,
}

impl MonitorSink {
    /// Writes to `file` and serves `live`, either or both.
    pub fn new(file: Option<McapFile>, live: Option<LiveServer>) -> Self {
        Self {
            file,
            live,
            ids: Vec::new(),
        }
    }
}

impl Sink for MonitorSink {
    fn channel(&mut self, topic: &str, schema_name: &str, schema: &str) -> anyhow::Result<u16> {
        let in_file = match &mut self.file {
            Some(f) => f.channel(topic, schema_name, schema)?,
            None => 0,
        };
        let live = match &mut self.live {
            Some(l) => l.channel(topic, schema_name, schema)?,
            None => 0,
        };
        self.ids.push((in_file, live));
        Ok(u16::try_from(self.ids.len() - 1)?)
    }

    fn write(
        &mut self,
        id: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> anyhow::Result<()> {
        let (in_file, live) = self.ids[usize::from(id)];
        if let Some(f) = &mut self.file {
            f.write(in_file, sequence, log_time, publish_time, data)?;
        }
        if let Some(l) = &mut self.live {
            l.write(live, sequence, log_time, publish_time, data)?;
        }
        Ok(())
    }

    fn finish(self) -> anyhow::Result<()> {
        let file = self.file.map(Sink::finish).transpose();
        if let Some(l) = self.live {
            l.finish()?;
        }
        file.map(drop)
    }
}
