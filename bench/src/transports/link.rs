//! What every transport of `bench transports` offers the loop: the plant side sends a frame
//! (the [`State`] in front of an extra payload written in place) and takes the newest
//! [`Command`]; the controller side takes the newest frame, read where it lies, and answers.
//! Also the payload's fill pattern and the two ways the controller reads it, so every
//! transport is checked to have delivered the very bytes the plant wrote.

use std::time::Duration;

use bus_types::{Command, State};
use serde::{Deserialize, Serialize};

/// The transports compared.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, clap::ValueEnum, Serialize, Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Transport {
    /// iceoryx2 zero-copy publish-subscribe (the State as the sample's user header, the
    /// payload as a `[u8]` slice in the loaned sample).
    Iox,
    /// A Unix domain socket (SOCK_SEQPACKET), the frame copied through the kernel.
    Uds,
    /// UDP on loopback, the frame copied through the kernel's network stack.
    Udp,
    /// The physical floor: a spin flag in a shared mapping, no library, no kernel.
    Shm,
}

impl Transport {
    /// The flag value and the report's name.
    pub const fn as_str(self) -> &'static str {
        match self {
            Transport::Iox => "iox",
            Transport::Uds => "uds",
            Transport::Udp => "udp",
            Transport::Shm => "shm",
        }
    }

    /// Whether the transport can block its reader until data arrives (the floor only spins).
    pub const fn can_block(self) -> bool {
        !matches!(self, Transport::Shm)
    }
}

/// How the controller reads the payload before it runs the law.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, clap::ValueEnum, Serialize, Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum ReadMode {
    /// A checksum over every byte: no transport can skip moving the whole frame.
    Full,
    /// A checksum over [`ROI_BYTES`] in the middle of the payload, as a controller that
    /// needs only a region of interest does.
    Roi,
}

impl ReadMode {
    /// The flag value and the report's name.
    pub const fn as_str(self) -> &'static str {
        match self {
            ReadMode::Full => "full",
            ReadMode::Roi => "roi",
        }
    }
}

/// Bytes the region-of-interest read touches (or the whole payload when smaller).
pub const ROI_BYTES: usize = 256;

/// The plant side of a loop's transport.
pub trait PlantLink {
    /// Fills the payload in place with `fill` (every byte), stamps `state.t_published_ns`,
    /// puts the state in front of the payload and sends the frame.
    fn send_frame(&mut self, state: &mut State, fill: u8) -> anyhow::Result<()>;
    /// The newest command that arrived since the last call, if any.
    fn try_recv_command(&mut self) -> anyhow::Result<Option<Command>>;
    /// Blocking wake-up: waits at most `timeout` for something to read. Spin: returns at once.
    fn wait(&mut self, timeout: Duration) -> anyhow::Result<()>;
    /// Whether a frame may be sent now without overwriting one the controller may still be
    /// reading (real time only: lockstep never sends before the answer). Only the floor, whose
    /// frame lies in one shared place, can say no.
    fn ready_for_frame(&mut self) -> bool {
        true
    }
}

/// The controller side of a loop's transport.
pub trait ControllerLink {
    /// Hands the newest frame that arrived since the last call to `read`, where it lies (the
    /// received copy for a socket, the shared memory itself for iceoryx2 and the floor).
    /// False when none arrived.
    fn try_recv_state(&mut self, read: &mut dyn FnMut(&State, &[u8])) -> anyhow::Result<bool>;
    /// Sends the answer.
    fn send_command(&mut self, command: &Command) -> anyhow::Result<()>;
    /// Blocking wake-up: waits at most `timeout` for something to read. Spin: returns at once.
    fn wait(&mut self, timeout: Duration) -> anyhow::Result<()>;
}

/// The byte the plant writes over the whole payload of tick `seq`: changes every tick, never 0,
/// so a stale or torn frame shows up in the checksum.
pub const fn fill_byte(seq: u64) -> u8 {
    (seq % 251) as u8 + 1
}

/// The bytes `mode` reads of a payload.
pub fn region(payload: &[u8], mode: ReadMode) -> &[u8] {
    match mode {
        ReadMode::Full => payload,
        ReadMode::Roi => {
            let n = ROI_BYTES.min(payload.len());
            let start = (payload.len() - n) / 2;
            &payload[start..start + n]
        }
    }
}

/// The wrapping sum of `bytes` read as native-endian u64 words (the tail bytes one by one):
/// every byte is loaded, in wide loads the compiler vectorises.
#[inline]
pub fn checksum(bytes: &[u8]) -> u64 {
    let words = bytes.chunks_exact(8);
    let tail = words.remainder();
    let sum = words.fold(0u64, |a, w| {
        a.wrapping_add(u64::from_ne_bytes(w.try_into().unwrap_or([0; 8])))
    });
    tail.iter().fold(sum, |a, b| a.wrapping_add(u64::from(*b)))
}

/// What [`checksum`] gives for `len` bytes that are all `fill`.
pub fn expected_checksum(len: usize, fill: u8) -> u64 {
    let word = u64::from_ne_bytes([fill; 8]);
    let words = (len / 8) as u64;
    let tail = (len % 8) as u64;
    word.wrapping_mul(words)
        .wrapping_add(u64::from(fill).wrapping_mul(tail))
}

/// Waits for `fd` to be readable at most `timeout` (the bus's own `ppoll` wait: a socket's
/// receive timeout counts in jiffies). A signal ends the wait early.
pub fn poll_readable(fd: i32, timeout: Duration) -> anyhow::Result<()> {
    plant::runtime::bus::poll_readable(fd, timeout)
        .map(drop)
        .map_err(|err| anyhow::anyhow!("cannot wait for the peer: {err}"))
}

/// The bytes of a plain `repr(C)` sample (State, Command) as they go on a socket.
pub fn as_bytes<T: Copy>(value: &T) -> &[u8] {
    // SAFETY: `T` is a `repr(C)` sample of integers and floats; reading its bytes is fine
    // (the padding-free layouts of State and Command are fixed by the contract).
    unsafe { std::slice::from_raw_parts((value as *const T).cast::<u8>(), size_of::<T>()) }
}

/// A sample read back from its bytes (`bytes` at least `size_of::<T>()` long, any alignment).
pub fn from_bytes<T: Copy>(bytes: &[u8]) -> Option<T> {
    (bytes.len() >= size_of::<T>())
        // SAFETY: the length is checked; every bit pattern is a valid State or Command (plain
        // integers and floats); the read is unaligned.
        .then(|| unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_expected_checksum_is_the_checksum_of_a_filled_payload() {
        for len in [0usize, 1, 7, 8, 9, 1024, 4099] {
            for fill in [1u8, 17, 251] {
                let v = vec![fill; len];
                assert_eq!(checksum(&v), expected_checksum(len, fill), "{len} {fill}");
            }
        }
        let mut v = vec![3u8; 100];
        v[50] = 4;
        assert_ne!(checksum(&v), expected_checksum(100, 3));
    }

    #[test]
    fn the_region_of_interest_is_the_middle_of_the_payload() {
        let v: Vec<u8> = (0..1024u32).map(|i| i as u8).collect();
        let r = region(&v, ReadMode::Roi);
        assert_eq!(r.len(), ROI_BYTES);
        assert_eq!(r[0], 128);
        assert_eq!(region(&v[..10], ReadMode::Roi).len(), 10);
        assert_eq!(region(&v, ReadMode::Full).len(), 1024);
    }

    #[test]
    fn samples_survive_their_bytes() {
        let mut s = State::zeroed();
        s.seq = 42;
        s.x[3] = -1.5;
        assert_eq!(from_bytes::<State>(as_bytes(&s)), Some(s));
        assert_eq!(from_bytes::<State>(&[0u8; 3]), None);
        assert_ne!(fill_byte(0), 0);
        assert_ne!(fill_byte(250), 0);
    }
}
