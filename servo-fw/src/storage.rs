//! Persistent settings: servo ID and baud rate, the two registers the thesis keeps in EEPROM
//! (everything else resets at power-up).
//!
//! [`Storage`] is the seam to the medium: the EEPROM emulation of the SAMD09 on the servo, a
//! file in the simulator, [`MemStorage`] in tests. [`Persistent::encode`] gives a 4-byte
//! record with a CRC that a byte-oriented medium can store as it is:
//!
//! ```text
//! +----+-----------+--------+--------+
//! | ID | baud code | CRC lo | CRC hi |     CRC-16/UMTS over the first two bytes
//! +----+-----------+--------+--------+
//! ```

use core::fmt;

use crate::protocol::crc16;
use crate::registers::{Baud, ID_MAX};

/// Factory servo ID (a fresh or unreadable EEPROM).
pub const FACTORY_ID: u8 = 1;

/// The persistent settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Persistent {
    /// Servo ID, 0..=253.
    pub id: u8,
    /// UART baud rate.
    pub baud: Baud,
}

impl Persistent {
    /// Factory settings: ID 1, 9600 baud.
    pub const FACTORY: Self = Self {
        id: FACTORY_ID,
        baud: Baud::B9600,
    };
    /// Length of [`Persistent::encode`]'s record, bytes.
    pub const ENCODED_LEN: usize = 4;

    /// Whether the ID is a valid unicast ID.
    pub const fn is_valid(&self) -> bool {
        self.id <= ID_MAX
    }

    /// The 4-byte record: ID, baud code, CRC-16 low, high.
    pub fn encode(&self) -> [u8; Self::ENCODED_LEN] {
        let body = [self.id, self.baud.code()];
        let [lo, hi] = crc16(&body).to_le_bytes();
        [body[0], body[1], lo, hi]
    }

    /// Decodes a record written by [`Persistent::encode`].
    ///
    /// # Errors
    /// [`StorageError::Corrupt`] for a short record, a wrong CRC, an unknown baud code or an
    /// invalid ID (an erased EEPROM reads `FF`, which is all of these).
    pub fn decode(record: &[u8]) -> Result<Self, StorageError> {
        let [id, code, lo, hi] = match record {
            [a, b, c, d, ..] => [*a, *b, *c, *d],
            _ => return Err(StorageError::Corrupt),
        };
        if crc16(&[id, code]) != u16::from_le_bytes([lo, hi]) {
            return Err(StorageError::Corrupt);
        }
        let baud = Baud::from_code(code).ok_or(StorageError::Corrupt)?;
        let p = Self { id, baud };
        if p.is_valid() {
            Ok(p)
        } else {
            Err(StorageError::Corrupt)
        }
    }
}

impl Default for Persistent {
    fn default() -> Self {
        Self::FACTORY
    }
}

/// Error of the persistent storage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum StorageError {
    /// Nothing has been stored yet.
    Empty,
    /// The stored record is unreadable or invalid.
    Corrupt,
    /// The medium refused the write.
    WriteFailed,
}

impl fmt::Display for StorageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Empty => f.write_str("no settings stored"),
            Self::Corrupt => f.write_str("stored settings corrupt"),
            Self::WriteFailed => f.write_str("storage write failed"),
        }
    }
}

impl core::error::Error for StorageError {}

/// Where the persistent settings live.
pub trait Storage {
    /// Reads the settings. The firmware falls back to [`Persistent::FACTORY`] on an error.
    ///
    /// # Errors
    /// [`StorageError::Empty`], [`StorageError::Corrupt`].
    fn load(&self) -> Result<Persistent, StorageError>;

    /// Writes the settings (called when register 0 or 1 is written).
    ///
    /// # Errors
    /// [`StorageError::WriteFailed`].
    fn store(&mut self, settings: &Persistent) -> Result<(), StorageError>;
}

/// In-memory storage (no_std), for tests and the simulator. It keeps the encoded record, so
/// it behaves like a byte medium, and can be told to fail writes.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct MemStorage {
    record: Option<[u8; Persistent::ENCODED_LEN]>,
    fail_writes: bool,
    writes: u32,
}

impl MemStorage {
    /// Empty storage (a fresh EEPROM: the servo starts with factory settings).
    pub const fn new() -> Self {
        Self {
            record: None,
            fail_writes: false,
            writes: 0,
        }
    }

    /// Storage holding `settings`.
    pub fn with(settings: Persistent) -> Self {
        Self {
            record: Some(settings.encode()),
            fail_writes: false,
            writes: 0,
        }
    }

    /// Storage holding raw bytes (to test corrupt records).
    pub const fn with_raw(record: [u8; Persistent::ENCODED_LEN]) -> Self {
        Self {
            record: Some(record),
            fail_writes: false,
            writes: 0,
        }
    }

    /// Makes later writes fail (`true`) or succeed.
    pub fn set_fail_writes(&mut self, fail: bool) {
        self.fail_writes = fail;
    }

    /// Number of successful writes.
    pub const fn writes(&self) -> u32 {
        self.writes
    }

    /// The stored record, if any.
    pub const fn record(&self) -> Option<[u8; Persistent::ENCODED_LEN]> {
        self.record
    }
}

impl Storage for MemStorage {
    fn load(&self) -> Result<Persistent, StorageError> {
        match &self.record {
            None => Err(StorageError::Empty),
            Some(r) => Persistent::decode(r),
        }
    }

    fn store(&mut self, settings: &Persistent) -> Result<(), StorageError> {
        if self.fail_writes {
            return Err(StorageError::WriteFailed);
        }
        self.record = Some(settings.encode());
        self.writes += 1;
        Ok(())
    }
}

impl<S: Storage + ?Sized> Storage for &mut S {
    fn load(&self) -> Result<Persistent, StorageError> {
        (**self).load()
    }

    fn store(&mut self, settings: &Persistent) -> Result<(), StorageError> {
        (**self).store(settings)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn record_roundtrip_and_corruption() {
        let p = Persistent {
            id: 17,
            baud: Baud::B1M,
        };
        let r = p.encode();
        assert_eq!(Persistent::decode(&r), Ok(p));
        for i in 0..4 {
            let mut bad = r;
            bad[i] ^= 0x10;
            assert_eq!(Persistent::decode(&bad), Err(StorageError::Corrupt));
        }
        assert_eq!(Persistent::decode(&[0xFF; 4]), Err(StorageError::Corrupt));
        assert_eq!(Persistent::decode(&r[..3]), Err(StorageError::Corrupt));
        // A valid CRC over an invalid ID is still rejected.
        let body = [0xFE, 0];
        let [lo, hi] = crc16(&body).to_le_bytes();
        assert_eq!(
            Persistent::decode(&[0xFE, 0, lo, hi]),
            Err(StorageError::Corrupt)
        );
    }

    #[test]
    fn mem_storage() {
        let mut s = MemStorage::new();
        assert_eq!(s.load(), Err(StorageError::Empty));
        let p = Persistent {
            id: 3,
            baud: Baud::B57600,
        };
        s.store(&p).unwrap();
        assert_eq!((s.load(), s.writes()), (Ok(p), 1));
        s.set_fail_writes(true);
        assert_eq!(
            s.store(&Persistent::FACTORY),
            Err(StorageError::WriteFailed)
        );
        assert_eq!(s.load(), Ok(p));
        assert_eq!(
            MemStorage::with_raw([1, 2, 3, 4]).load(),
            Err(StorageError::Corrupt)
        );
    }
}
