//! The physical floor: the frame and the command in one shared mapping between the two
//! pinned processes, each handed over by a spin flag (a counter the writer bumps with
//! release order after writing, the reader polls with acquire order). No library, no kernel
//! on the path: what is left is the machine's own cost of moving those bytes between cores.
//!
//! The harness creates the mapping's file in /dev/shm (owner-only, a unique name) and removes
//! it after the run ([`ShmFile`]). The plant writes the next frame only after the answer to
//! the last one came (lockstep waits for it; real time withholds a frame until then, see
//! [`PlantLink::ready_for_frame`]), so nobody writes what the other reads.

use std::fs::OpenOptions;
use std::os::unix::fs::OpenOptionsExt;
use std::os::unix::io::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use anyhow::{Context, bail};
use bus_types::{Command, State};

use super::link::{ControllerLink, PlantLink};

/// Frames published (the plant bumps it after writing the state and the payload).
const STATE_FLAG: usize = 0;
/// Commands published (the controller bumps it after writing the command); its own cache line.
const COMMAND_FLAG: usize = 64;
const COMMAND_AT: usize = 128;
const STATE_AT: usize = 256;
/// The payload starts on its own page, as a frame buffer would.
const PAYLOAD_AT: usize = 4096;

/// The mapping's size for a payload of `payload` bytes.
pub const fn mapping_len(payload: usize) -> usize {
    PAYLOAD_AT + payload
}

/// The floor's file in /dev/shm, removed when dropped.
#[derive(Debug)]
pub struct ShmFile {
    pub path: PathBuf,
}

impl ShmFile {
    /// Creates `/dev/shm/<name>` owner-only, sized for `payload` bytes (refused if it exists).
    pub fn create(name: &str, payload: usize) -> anyhow::Result<Self> {
        let path = Path::new("/dev/shm").join(name);
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(&path)
            .with_context(|| format!("cannot create the floor's mapping {}", path.display()))?;
        let made = Self { path };
        file.set_len(mapping_len(payload) as u64)
            .with_context(|| format!("cannot size {}", made.path.display()))?;
        Ok(made)
    }
}

impl Drop for ShmFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// One process's view of the floor's mapping.
struct Mapping {
    base: *mut u8,
    len: usize,
    payload: usize,
}

impl Mapping {
    fn open(path: &Path, payload: usize) -> anyhow::Result<Self> {
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .open(path)
            .with_context(|| format!("cannot open the floor's mapping {}", path.display()))?;
        let len = mapping_len(payload);
        let size = file.metadata()?.len();
        if size != len as u64 {
            bail!(
                "the floor's mapping {} holds {size} bytes, not {len}",
                path.display()
            );
        }
        // SAFETY: a shared read-write mapping of a file of exactly `len` bytes; the descriptor
        // may close after the call (the mapping stays).
        let base = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED | libc::MAP_POPULATE,
                file.as_raw_fd(),
                0,
            )
        };
        if base == libc::MAP_FAILED {
            bail!(
                "cannot map {}: {}",
                path.display(),
                std::io::Error::last_os_error()
            );
        }
        Ok(Self {
            base: base.cast(),
            len,
            payload,
        })
    }

    fn flag(&self, at: usize) -> &AtomicU64 {
        // SAFETY: `at` is 8-aligned inside the page-aligned mapping, which lives as long as
        // `self`; both processes touch the flag only through atomics.
        unsafe { &*self.base.add(at).cast::<AtomicU64>() }
    }

    fn at<T>(&self, at: usize) -> *mut T {
        // SAFETY: every offset used is inside the mapping and aligned for `T`.
        unsafe { self.base.add(at).cast::<T>() }
    }
}

impl Drop for Mapping {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `open`, unmapped once.
        unsafe {
            libc::munmap(self.base.cast(), self.len);
        }
    }
}

/// The plant's side of the floor.
pub struct ShmPlant {
    map: Mapping,
    commands_seen: u64,
    frames_sent: u64,
}

/// The controller's side of the floor.
pub struct ShmController {
    map: Mapping,
    frames_seen: u64,
    commands_sent: u64,
}

impl ShmPlant {
    pub fn open(path: &Path, payload: usize) -> anyhow::Result<Self> {
        let map = Mapping::open(path, payload)?;
        let commands_seen = map.flag(COMMAND_FLAG).load(Ordering::Acquire);
        let frames_sent = map.flag(STATE_FLAG).load(Ordering::Acquire);
        Ok(Self {
            map,
            commands_seen,
            frames_sent,
        })
    }
}

impl ShmController {
    pub fn open(path: &Path, payload: usize) -> anyhow::Result<Self> {
        let map = Mapping::open(path, payload)?;
        let frames_seen = map.flag(STATE_FLAG).load(Ordering::Acquire);
        let commands_sent = map.flag(COMMAND_FLAG).load(Ordering::Acquire);
        Ok(Self {
            map,
            frames_seen,
            commands_sent,
        })
    }
}

impl PlantLink for ShmPlant {
    fn send_frame(&mut self, state: &mut State, fill: u8) -> anyhow::Result<()> {
        // SAFETY: the payload region is inside the mapping; in lockstep the controller is not
        // reading it now (it answered the last frame and waits for the flag).
        unsafe {
            std::ptr::write_bytes(self.map.at::<u8>(PAYLOAD_AT), fill, self.map.payload);
        }
        state.t_published_ns = plant::runtime::timing::monotonic_ns();
        // SAFETY: STATE_AT is 8-aligned, with room for a State before PAYLOAD_AT.
        unsafe { self.map.at::<State>(STATE_AT).write_volatile(*state) };
        self.frames_sent += 1;
        self.map
            .flag(STATE_FLAG)
            .store(self.frames_sent, Ordering::Release);
        Ok(())
    }

    fn try_recv_command(&mut self) -> anyhow::Result<Option<Command>> {
        let seen = self.map.flag(COMMAND_FLAG).load(Ordering::Acquire);
        if seen == self.commands_seen {
            return Ok(None);
        }
        self.commands_seen = seen;
        // SAFETY: COMMAND_AT is 8-aligned, with room for a Command; the acquire load above
        // orders this read after the controller's write.
        Ok(Some(unsafe {
            self.map.at::<Command>(COMMAND_AT).read_volatile()
        }))
    }

    fn wait(&mut self, _timeout: Duration) -> anyhow::Result<()> {
        core::hint::spin_loop();
        Ok(())
    }

    /// Every frame sent was answered: the controller publishes its answer (release) after its
    /// last read of the frame, so the place is free. After a missed deadline the frame stays
    /// unanswered a while; the plant then withholds the next frame (a miss too) rather than
    /// write under the reader.
    fn ready_for_frame(&mut self) -> bool {
        self.map.flag(COMMAND_FLAG).load(Ordering::Acquire) == self.frames_sent
    }
}

impl ControllerLink for ShmController {
    fn try_recv_state(&mut self, read: &mut dyn FnMut(&State, &[u8])) -> anyhow::Result<bool> {
        let seen = self.map.flag(STATE_FLAG).load(Ordering::Acquire);
        if seen == self.frames_seen {
            return Ok(false);
        }
        self.frames_seen = seen;
        // SAFETY: as in `try_recv_command`; the payload is not written while the plant waits
        // for this frame's answer (lockstep), so the shared slice stays still while read.
        let (state, payload) = unsafe {
            (
                self.map.at::<State>(STATE_AT).read_volatile(),
                std::slice::from_raw_parts(self.map.at::<u8>(PAYLOAD_AT), self.map.payload),
            )
        };
        read(&state, payload);
        Ok(true)
    }

    fn send_command(&mut self, command: &Command) -> anyhow::Result<()> {
        // SAFETY: COMMAND_AT is 8-aligned, with room for a Command.
        unsafe { self.map.at::<Command>(COMMAND_AT).write_volatile(*command) };
        self.commands_sent += 1;
        self.map
            .flag(COMMAND_FLAG)
            .store(self.commands_sent, Ordering::Release);
        Ok(())
    }

    fn wait(&mut self, _timeout: Duration) -> anyhow::Result<()> {
        core::hint::spin_loop();
        Ok(())
    }
}
