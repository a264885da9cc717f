//! The kernel's sockets for `bench transports`: a Unix domain socket and UDP on loopback,
//! carrying the same frames as the other transports, copied through the kernel.
//!
//! The Unix socket is SOCK_SEQPACKET: connected and reliable like a stream, but it keeps
//! message boundaries, so the reader can drain the queue to the newest frame (latest-value
//! semantics, as the loop's iceoryx2 QoS gives) without parsing a byte stream, and never sees
//! half a message. SOCK_DGRAM would keep boundaries too but is connectionless; a stream would
//! need framing to find the newest frame and cannot skip the older ones without reading them.
//!
//! A frame larger than one message (the socket's send buffer; 64 KB for UDP) goes as chunks,
//! each with a small header (`seq`, `offset`, `total`); the reader reassembles them in place
//! and delivers a frame once its last chunk arrived. After each frame the reader looks once
//! more, without blocking, for a newer one queued behind it, and takes that instead (the
//! newest-value drain: one extra non-blocking receive per frame, part of what latest-value
//! costs over a socket). Receives never block (MSG_DONTWAIT); blocking wake-up is a `ppoll`
//! on the descriptor.

use std::ffi::CString;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::ffi::OsStrExt;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use bus_types::{Command, State};

use super::link::{ControllerLink, PlantLink, as_bytes, from_bytes, poll_readable};
use plant::runtime::bus::WaitMode;
use plant::runtime::timing::monotonic_ns;

/// The header in front of every chunk.
#[derive(Debug, Clone, Copy, Default)]
#[repr(C)]
struct ChunkHeader {
    seq: u64,
    offset: u32,
    total: u32,
}

const HDR: usize = size_of::<ChunkHeader>();
/// The largest UDP chunk: an IPv4 datagram's payload (65507) less the header, rounded down.
const UDP_CHUNK: usize = 65_000;
/// The socket buffer asked for (the kernel caps it at `net.core.wmem_max` / `rmem_max`).
const SOCKET_BUFFER: usize = 8 << 20;
/// How long a side waits for its peer to connect.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);

fn last_os_error(what: &str) -> anyhow::Error {
    anyhow::anyhow!("{what}: {}", std::io::Error::last_os_error())
}

fn set_buffer(fd: i32, option: i32, bytes: usize) -> usize {
    let want = bytes.min(i32::MAX as usize) as libc::c_int;
    let mut got: libc::c_int = 0;
    let mut len = size_of::<libc::c_int>() as libc::socklen_t;
    // SAFETY: valid option values and buffers of the sizes given, for the calls.
    unsafe {
        libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            option,
            (&want as *const libc::c_int).cast(),
            size_of::<libc::c_int>() as libc::socklen_t,
        );
        libc::getsockopt(
            fd,
            libc::SOL_SOCKET,
            option,
            (&mut got as *mut libc::c_int).cast(),
            &mut len,
        );
    }
    // Linux doubles the value asked for (capped by `net.core.wmem_max` / `rmem_max`) to leave
    // room for its bookkeeping, and reports the doubled limit it accounts messages against.
    usize::try_from(got).unwrap_or(0)
}

/// Sends `frame` as chunks of at most `chunk` bytes (blocking: a full queue of a reliable
/// socket waits for the reader).
fn send_chunks(fd: i32, seq: u64, frame: &[u8], chunk: usize) -> anyhow::Result<()> {
    let mut offset = 0;
    loop {
        let n = chunk.min(frame.len() - offset);
        let header = ChunkHeader {
            seq,
            offset: offset as u32,
            total: frame.len() as u32,
        };
        let mut iov = [
            libc::iovec {
                iov_base: (&header as *const ChunkHeader).cast_mut().cast(),
                iov_len: HDR,
            },
            libc::iovec {
                iov_base: frame[offset..].as_ptr().cast_mut().cast(),
                iov_len: n,
            },
        ];
        // SAFETY: a zeroed msghdr is valid; the iovecs point at live buffers of their lengths,
        // only read by sendmsg.
        let sent = unsafe {
            let mut msg: libc::msghdr = std::mem::zeroed();
            msg.msg_iov = iov.as_mut_ptr();
            msg.msg_iovlen = 2;
            libc::sendmsg(fd, &msg, libc::MSG_NOSIGNAL)
        };
        if sent < 0 {
            let err = std::io::Error::last_os_error();
            if err.raw_os_error() == Some(libc::EINTR) {
                continue;
            }
            bail!("cannot send a {}-byte chunk: {err}", HDR + n);
        }
        offset += n;
        if offset >= frame.len() {
            return Ok(());
        }
    }
}

/// What one receive took.
enum Chunk {
    /// Nothing was queued.
    Empty,
    /// A chunk that did not complete a frame.
    Partial,
    /// The chunk that completed a frame (now at the front of the buffer).
    Complete,
    /// The peer closed its end and nothing is queued.
    Closed,
}

/// Frames of one length, reassembled in place from their chunks.
struct Reassembler {
    /// Room for a frame and a whole misplaced one behind a partial frame.
    buf: Vec<u8>,
    frame_len: usize,
    filled: usize,
}

impl Reassembler {
    fn new(frame_len: usize) -> Self {
        Self {
            buf: vec![0; 2 * frame_len.max(1)],
            frame_len,
            filled: 0,
        }
    }

    /// Takes one queued chunk, if any.
    fn take_chunk(&mut self, fd: i32) -> anyhow::Result<Chunk> {
        let mut header = ChunkHeader::default();
        let room = self.buf.len() - self.filled;
        let mut iov = [
            libc::iovec {
                iov_base: (&mut header as *mut ChunkHeader).cast(),
                iov_len: HDR,
            },
            libc::iovec {
                iov_base: self.buf[self.filled..].as_mut_ptr().cast(),
                iov_len: room,
            },
        ];
        // SAFETY: as in `send_chunks`; recvmsg writes at most the iovecs' lengths.
        let (n, flags) = unsafe {
            let mut msg: libc::msghdr = std::mem::zeroed();
            msg.msg_iov = iov.as_mut_ptr();
            msg.msg_iovlen = 2;
            let n = libc::recvmsg(fd, &mut msg, libc::MSG_DONTWAIT);
            (n, msg.msg_flags)
        };
        if n < 0 {
            let err = std::io::Error::last_os_error();
            return match err.raw_os_error() {
                Some(libc::EAGAIN | libc::EINTR) => Ok(Chunk::Empty),
                _ => bail!("cannot receive: {err}"),
            };
        }
        let n = n as usize;
        if n == 0 {
            return Ok(Chunk::Closed);
        }
        if n < HDR || flags & libc::MSG_TRUNC != 0 || header.total as usize != self.frame_len {
            bail!(
                "a {n}-byte message that is no chunk of a {}-byte frame",
                self.frame_len
            );
        }
        let data = n - HDR;
        if header.offset as usize != self.filled {
            if header.offset != 0 {
                // A part of this frame is missing (UDP lost it): drop the frame, wait for the
                // next one to begin.
                self.filled = 0;
                return Ok(Chunk::Partial);
            }
            // A new frame began behind a partial one: its first chunk to the front.
            self.buf.copy_within(self.filled..self.filled + data, 0);
            self.filled = 0;
        }
        self.filled += data;
        if self.filled >= self.frame_len {
            self.filled = 0;
            return Ok(Chunk::Complete);
        }
        Ok(Chunk::Partial)
    }

    /// The newest complete frame queued (draining older ones), or `None` when none is. A
    /// peer that closed after its last frame still has that frame taken.
    fn newest(&mut self, fd: i32) -> anyhow::Result<Option<&[u8]>> {
        let mut complete = false;
        loop {
            match self.take_chunk(fd)? {
                Chunk::Empty => break,
                Chunk::Closed if complete => break,
                Chunk::Closed => bail!("the peer closed the connection"),
                Chunk::Complete => complete = true,
                // A newer frame started over the complete one: it is the one to wait for.
                Chunk::Partial => complete = false,
            }
        }
        Ok(complete.then(|| &self.buf[..self.frame_len]))
    }
}

/// One side of a socket loop (the same code for the plant and the controller; the plant
/// sends frames and takes commands, the controller the other way round).
pub struct SocketLink {
    fd: OwnedFd,
    wait: WaitMode,
    chunk: usize,
    /// The plant's outgoing frame (state, then payload).
    out: Vec<u8>,
    rx: Reassembler,
}

impl SocketLink {
    fn new(fd: OwnedFd, wait: WaitMode, chunk: usize, out_len: usize, in_len: usize) -> Self {
        Self {
            fd,
            wait,
            chunk,
            out: vec![0; out_len],
            rx: Reassembler::new(in_len),
        }
    }

    fn raw(&self) -> i32 {
        self.fd.as_raw_fd()
    }

    fn wait_readable(&self, timeout: Duration) -> anyhow::Result<()> {
        match self.wait {
            WaitMode::Spin => core::hint::spin_loop(),
            WaitMode::Event => poll_readable(self.raw(), timeout)?,
        }
        Ok(())
    }
}

impl PlantLink for SocketLink {
    fn send_frame(&mut self, state: &mut State, fill: u8) -> anyhow::Result<()> {
        let head = size_of::<State>();
        self.out[head..].fill(fill);
        state.t_published_ns = monotonic_ns();
        self.out[..head].copy_from_slice(as_bytes(state));
        send_chunks(self.raw(), state.seq, &self.out, self.chunk)
    }

    fn try_recv_command(&mut self) -> anyhow::Result<Option<Command>> {
        let fd = self.raw();
        Ok(self.rx.newest(fd)?.and_then(from_bytes::<Command>))
    }

    fn wait(&mut self, timeout: Duration) -> anyhow::Result<()> {
        self.wait_readable(timeout)
    }
}

impl ControllerLink for SocketLink {
    fn try_recv_state(&mut self, read: &mut dyn FnMut(&State, &[u8])) -> anyhow::Result<bool> {
        let fd = self.raw();
        let Some(frame) = self.rx.newest(fd)? else {
            return Ok(false);
        };
        let head = size_of::<State>();
        let state = from_bytes::<State>(frame).context("a frame shorter than a State")?;
        read(&state, &frame[head..]);
        Ok(true)
    }

    fn send_command(&mut self, command: &Command) -> anyhow::Result<()> {
        send_chunks(self.raw(), command.seq, as_bytes(command), self.chunk)
    }

    fn wait(&mut self, timeout: Duration) -> anyhow::Result<()> {
        self.wait_readable(timeout)
    }
}

fn frame_len(payload: usize) -> usize {
    size_of::<State>() + payload
}

fn seqpacket() -> anyhow::Result<OwnedFd> {
    // SAFETY: plain socket call; the descriptor is owned at once.
    let fd = unsafe { libc::socket(libc::AF_UNIX, libc::SOCK_SEQPACKET | libc::SOCK_CLOEXEC, 0) };
    if fd < 0 {
        return Err(last_os_error("cannot create a SOCK_SEQPACKET socket"));
    }
    // SAFETY: `fd` is a fresh descriptor nobody else owns.
    Ok(unsafe { OwnedFd::from_raw_fd(fd) })
}

fn unix_addr(path: &Path) -> anyhow::Result<(libc::sockaddr_un, libc::socklen_t)> {
    let bytes = path.as_os_str().as_bytes();
    // SAFETY: a zeroed sockaddr_un is valid.
    let mut addr: libc::sockaddr_un = unsafe { std::mem::zeroed() };
    if bytes.len() >= addr.sun_path.len() {
        bail!("the socket path {} is too long", path.display());
    }
    CString::new(bytes).context("a socket path with a NUL byte")?;
    addr.sun_family = libc::AF_UNIX as libc::sa_family_t;
    for (d, s) in addr.sun_path.iter_mut().zip(bytes) {
        *d = *s as libc::c_char;
    }
    Ok((addr, size_of::<libc::sockaddr_un>() as libc::socklen_t))
}

/// The chunk a Unix socket sends: half what its send buffer takes in one message (the whole
/// frame when it fits), at least 16 KiB.
fn uds_chunk(fd: i32, frame: usize) -> usize {
    let limit = set_buffer(fd, libc::SO_SNDBUF, SOCKET_BUFFER);
    frame.min((limit / 2).saturating_sub(4096).max(16 << 10))
}

/// A Unix socket listening at `path` (the controller binds; the plant connects).
pub struct UdsListener {
    fd: OwnedFd,
}

impl UdsListener {
    pub fn bind(path: &Path) -> anyhow::Result<Self> {
        let fd = seqpacket()?;
        let (addr, len) = unix_addr(path)?;
        // SAFETY: a valid address of the given length.
        let rc = unsafe {
            libc::bind(
                fd.as_raw_fd(),
                (&addr as *const libc::sockaddr_un).cast(),
                len,
            )
        };
        if rc != 0 {
            return Err(last_os_error(&format!("cannot bind {}", path.display())));
        }
        // SAFETY: plain syscall on our socket.
        if unsafe { libc::listen(fd.as_raw_fd(), 1) } != 0 {
            return Err(last_os_error("cannot listen"));
        }
        Ok(Self { fd })
    }

    /// Waits for the plant to connect; the controller's side of the loop.
    pub fn accept(self, wait: WaitMode, payload: usize) -> anyhow::Result<SocketLink> {
        poll_readable(self.fd.as_raw_fd(), CONNECT_TIMEOUT)?;
        // SAFETY: plain accept on our listening socket (non-blocking: the poll said ready).
        let fd = unsafe {
            libc::accept4(
                self.fd.as_raw_fd(),
                std::ptr::null_mut(),
                std::ptr::null_mut(),
                libc::SOCK_CLOEXEC | libc::SOCK_NONBLOCK,
            )
        };
        if fd < 0 {
            return Err(last_os_error("no plant connected to the Unix socket"));
        }
        // SAFETY: a fresh descriptor nobody else owns.
        let fd = unsafe { OwnedFd::from_raw_fd(fd) };
        blocking(fd.as_raw_fd());
        set_buffer(fd.as_raw_fd(), libc::SO_RCVBUF, SOCKET_BUFFER);
        let chunk = uds_chunk(fd.as_raw_fd(), size_of::<Command>());
        Ok(SocketLink::new(fd, wait, chunk, 0, frame_len(payload)))
    }
}

fn blocking(fd: i32) {
    // SAFETY: plain fcntl calls on our descriptor.
    unsafe {
        let flags = libc::fcntl(fd, libc::F_GETFL);
        libc::fcntl(fd, libc::F_SETFL, flags & !libc::O_NONBLOCK);
    }
}

/// The plant's side of a Unix socket loop: connects to the controller at `path`.
pub fn uds_plant(path: &Path, wait: WaitMode, payload: usize) -> anyhow::Result<SocketLink> {
    let fd = seqpacket()?;
    let (addr, len) = unix_addr(path)?;
    let started = Instant::now();
    loop {
        // SAFETY: a valid address of the given length.
        let rc = unsafe {
            libc::connect(
                fd.as_raw_fd(),
                (&addr as *const libc::sockaddr_un).cast(),
                len,
            )
        };
        if rc == 0 {
            break;
        }
        if started.elapsed() > CONNECT_TIMEOUT {
            return Err(last_os_error(&format!(
                "cannot connect to {}",
                path.display()
            )));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    set_buffer(fd.as_raw_fd(), libc::SO_RCVBUF, SOCKET_BUFFER);
    let chunk = uds_chunk(fd.as_raw_fd(), frame_len(payload));
    Ok(SocketLink::new(
        fd,
        wait,
        chunk,
        frame_len(payload),
        size_of::<Command>(),
    ))
}

/// The controller's UDP socket, bound on loopback before the plant starts.
pub struct UdpBound {
    socket: UdpSocket,
}

impl UdpBound {
    /// Binds an ephemeral loopback port; refuses a receive buffer that cannot hold a frame
    /// (the frame would lose chunks).
    pub fn bind(payload: usize) -> anyhow::Result<Self> {
        let socket = UdpSocket::bind("127.0.0.1:0").context("cannot bind a UDP socket")?;
        let frame = frame_len(payload);
        let limit = set_buffer(socket.as_raw_fd(), libc::SO_RCVBUF, 2 * frame + (1 << 20));
        // Each queued datagram is charged its buffer's overhead too: leave half again.
        if limit < frame + frame / 2 {
            bail!(
                "UDP: the receive buffer granted ({limit} bytes; net.core.rmem_max caps it) cannot queue a {frame}-byte frame as datagrams"
            );
        }
        Ok(Self { socket })
    }

    /// The address the plant sends to.
    pub fn addr(&self) -> anyhow::Result<SocketAddr> {
        Ok(self.socket.local_addr()?)
    }

    /// Waits for the plant's first datagram (its hello) and answers to where it came from.
    pub fn accept(self, wait: WaitMode, payload: usize) -> anyhow::Result<SocketLink> {
        poll_readable(self.socket.as_raw_fd(), CONNECT_TIMEOUT)?;
        let mut hello = [0u8; 1];
        self.socket.set_nonblocking(true)?;
        let (_, from) = self
            .socket
            .recv_from(&mut hello)
            .context("no plant said hello on UDP")?;
        self.socket.set_nonblocking(false)?;
        self.socket.connect(from)?;
        let fd = OwnedFd::from(self.socket);
        Ok(SocketLink::new(fd, wait, UDP_CHUNK, 0, frame_len(payload)))
    }
}

/// The plant's side of a UDP loop: binds its own loopback port and says hello to `peer`.
pub fn udp_plant(peer: SocketAddr, wait: WaitMode, payload: usize) -> anyhow::Result<SocketLink> {
    let socket = UdpSocket::bind("127.0.0.1:0").context("cannot bind a UDP socket")?;
    socket.connect(peer)?;
    set_buffer(socket.as_raw_fd(), libc::SO_RCVBUF, 1 << 20);
    set_buffer(socket.as_raw_fd(), libc::SO_SNDBUF, SOCKET_BUFFER);
    socket
        .send(&[0])
        .context("cannot say hello to the controller")?;
    let fd = OwnedFd::from(socket);
    Ok(SocketLink::new(
        fd,
        wait,
        UDP_CHUNK,
        frame_len(payload),
        size_of::<Command>(),
    ))
}
