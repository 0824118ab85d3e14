//! The bytes on zenoh: exactly the `#[repr(C)]` samples of shared memory (the
//! layout of `vibroplant schema --json`, `schemas/LAYOUT.md`), one sample per
//! zenoh payload, little-endian as on every supported target.
//!
//! A payload of the wrong size or `schema_version` is refused with a
//! [`WireError`] and counted by the bridge, never forwarded.

use core::fmt;

use vibroplant_schemas::{
    ControlRequest, ControlResponse, ForceCommand, PlantState, SCHEMA_VERSION, ServerStatus,
    VoltageCommand,
};

/// A sample type that travels on zenoh as its raw bytes.
///
/// # Safety
///
/// `Self` is `#[repr(C)]`, has no implicit padding (every byte is a field's,
/// so all of them are initialized) and every bit pattern is a valid value
/// (only integers, floats and byte arrays), and its first field is the
/// `u32` `schema_version`.
pub unsafe trait WireSample: Copy + 'static {
    /// The name on the wire, e.g. `vibroplant::PlantState` (the iceoryx2 type name).
    const TYPE_NAME: &'static str;
}

/// Implements [`WireSample`] for schema types, named `vibroplant::<Type>`.
macro_rules! wire_samples {
    ($($ty:ident),+) => {$(
        // SAFETY: the schema crate's types are `#[repr(C)]` of integers, floats and
        // byte arrays with explicit `_pad` fields, `schema_version: u32` first
        // (checked by its layout tests).
        unsafe impl WireSample for $ty {
            const TYPE_NAME: &'static str = concat!("vibroplant::", stringify!($ty));
        }
    )+};
}

wire_samples!(
    ForceCommand,
    VoltageCommand,
    PlantState,
    ServerStatus,
    ControlRequest,
    ControlResponse
);

/// A controller's command, force or coil voltages: what the bridges forward
/// towards the server, each for one tick (lockstep) or for now.
pub trait Command: WireSample + fmt::Debug + Send + iceoryx2::prelude::ZeroCopySend {
    /// The tick it is for; `None`: apply it now (real time).
    fn lockstep_tick(&self) -> Option<u64>;
}

impl Command for ForceCommand {
    fn lockstep_tick(&self) -> Option<u64> {
        self.is_lockstep().then_some(self.target_tick)
    }
}

impl Command for VoltageCommand {
    fn lockstep_tick(&self) -> Option<u64> {
        self.is_lockstep().then_some(self.target_tick)
    }
}

/// Why a payload was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WireError {
    /// The payload is `got` bytes, the type is `want`.
    Size {
        /// Bytes received.
        got: usize,
        /// `size_of` the type.
        want: usize,
    },
    /// The payload's `schema_version` is not ours.
    Version {
        /// The version in the payload.
        got: u32,
    },
}

impl fmt::Display for WireError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Size { got, want } => write!(f, "payload of {got} bytes, expected {want}"),
            Self::Version { got } => {
                write!(f, "schema_version {got}, expected {SCHEMA_VERSION}")
            }
        }
    }
}

impl core::error::Error for WireError {}

/// The sample's bytes, as they are in shared memory.
pub fn to_bytes<T: WireSample>(sample: &T) -> &[u8] {
    // SAFETY: `WireSample` guarantees every byte of `T` is initialized.
    unsafe { core::slice::from_raw_parts((sample as *const T).cast::<u8>(), size_of::<T>()) }
}

/// The sample in `bytes`, checked for size and `schema_version`.
pub fn from_bytes<T: WireSample>(bytes: &[u8]) -> Result<T, WireError> {
    if bytes.len() != size_of::<T>() {
        return Err(WireError::Size {
            got: bytes.len(),
            want: size_of::<T>(),
        });
    }
    // SAFETY: the length matches and every bit pattern is a valid `T`
    // (`WireSample`); `read_unaligned` because zenoh buffers have no alignment.
    let sample = unsafe { core::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) };
    let version = u32::from_ne_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]);
    if version != SCHEMA_VERSION {
        return Err(WireError::Version { got: version });
    }
    Ok(sample)
}

/// The zenoh encoding the bridge marks each payload with:
/// `application/octet-stream;vibroplant::PlantState;v=1`. Receivers check
/// size and `schema_version`, not the encoding (a peer may leave it unset).
pub fn encoding<T: WireSample>() -> zenoh::bytes::Encoding {
    zenoh::bytes::Encoding::APPLICATION_OCTET_STREAM
        .with_schema(format!("{};v={SCHEMA_VERSION}", T::TYPE_NAME))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sample_round_trips_bit_for_bit() {
        let command = ForceCommand::new(7, 123, -1.5).for_tick(42);
        let bytes = to_bytes(&command).to_vec();
        assert_eq!(bytes.len(), size_of::<ForceCommand>());
        let back: ForceCommand = from_bytes(&bytes).unwrap();
        assert_eq!(to_bytes(&back), &bytes[..]);
        assert_eq!((back.seq, back.target_tick), (7, 42));
    }

    #[test]
    fn a_wrong_size_or_version_is_refused() {
        let state = PlantState::default();
        let bytes = to_bytes(&state).to_vec();
        assert_eq!(
            from_bytes::<PlantState>(&bytes[1..]),
            Err(WireError::Size {
                got: bytes.len() - 1,
                want: bytes.len()
            })
        );
        let mut wrong = bytes.clone();
        wrong[0] = wrong[0].wrapping_add(1);
        assert!(matches!(
            from_bytes::<PlantState>(&wrong),
            Err(WireError::Version { .. })
        ));
        assert!(from_bytes::<ForceCommand>(&bytes).is_err());
    }

    #[test]
    fn a_voltage_command_round_trips_and_is_checked() {
        let command = VoltageCommand::new(3, 99, [12.5, -0.25]).for_tick(17);
        let bytes = to_bytes(&command).to_vec();
        assert_eq!(bytes.len(), 48);
        let back: VoltageCommand = from_bytes(&bytes).unwrap();
        assert_eq!(to_bytes(&back), &bytes[..]);
        assert_eq!((back.seq, back.target_tick), (3, 17));
        // A ForceCommand is not a VoltageCommand (sizes differ).
        let force = ForceCommand::new(1, 0, 1.0);
        assert!(matches!(
            from_bytes::<VoltageCommand>(to_bytes(&force)),
            Err(WireError::Size { .. })
        ));
        let mut wrong = bytes;
        wrong[0] = wrong[0].wrapping_add(1);
        assert!(matches!(
            from_bytes::<VoltageCommand>(&wrong),
            Err(WireError::Version { .. })
        ));
    }
}
