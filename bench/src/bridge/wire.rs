//! The contract's samples as the bytes the bridge carries: each `repr(C)` payload exactly as it
//! lies in iceoryx2's shared memory (native byte order, little-endian on x86-64 and ARM), so
//! every field, sequence numbers and timestamps included, arrives unchanged.

use bus_types::{Command, State};

/// A bus payload the bridge may carry as raw bytes.
///
/// # Safety
///
/// The type must be `repr(C)` with no padding, and every bit pattern of its size must be a
/// valid value (only integer and float fields).
pub unsafe trait Pod: Copy + Send + 'static {
    /// Bytes of one sample.
    const SIZE: usize = std::mem::size_of::<Self>();
    /// The sample's sequence number (a command's is the seq of the state it answers).
    fn seq(&self) -> u64;
}

// SAFETY: `State` is `repr(C)` of u32, u32, then 8-byte fields only (no padding: the size
// assertion below fails otherwise); any bit pattern is a valid u32, u64 or f64.
unsafe impl Pod for State {
    fn seq(&self) -> u64 {
        self.seq
    }
}
// SAFETY: `Command` is `repr(C)` of u32, u32, u64, f64, u32, u32, then u64 fields (no padding:
// see the size assertion); any bit pattern is a valid u32, u64 or f64.
unsafe impl Pod for Command {
    fn seq(&self) -> u64 {
        self.seq
    }
}

// The sum of the fields' sizes: a padding byte (an undefined byte on the wire) fails the build.
const _: () = assert!(std::mem::size_of::<State>() == 4 + 4 + 8 * 3 + 8 + 8 * 6 + 8 * 3);
const _: () = assert!(std::mem::size_of::<Command>() == 4 + 4 + 8 + 8 + 4 + 4 + 8 * 5);

/// The sample's bytes.
pub fn encode<T: Pod>(value: &T) -> Vec<u8> {
    // SAFETY: `T: Pod` has no padding, so all `SIZE` bytes behind the reference are initialised.
    let bytes = unsafe { std::slice::from_raw_parts((value as *const T).cast::<u8>(), T::SIZE) };
    bytes.to_vec()
}

/// The sample in `bytes`, or `None` when the length is not one sample's.
pub fn decode<T: Pod>(bytes: &[u8]) -> Option<T> {
    if bytes.len() != T::SIZE {
        return None;
    }
    // SAFETY: `bytes` holds exactly `SIZE` bytes, read unaligned; every bit pattern is a valid
    // `T` (`T: Pod`).
    Some(unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) })
}
