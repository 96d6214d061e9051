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
//!
//! The calibration (extension registers 15..=21, issue 12) is a second record,
//! [`CalibrationRecord`]: seven f32 ADC values at the reference angles and a CRC, 30 bytes.
//! A medium without one (an EEPROM written by older firmware) reads as empty, and the servo
//! keeps the calibration it was built with.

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

/// The stored calibration: ADC counts at the seven reference angles
/// (`calibration::REFERENCE_DEG`), little-endian f32 each, then CRC-16/UMTS over them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationRecord {
    /// ADC counts at 45°, 90°, …, 315°.
    pub adc: [f32; 7],
}

impl CalibrationRecord {
    /// Length of the encoded record, bytes.
    pub const ENCODED_LEN: usize = 30;

    /// The 30-byte record.
    pub fn encode(&self) -> [u8; Self::ENCODED_LEN] {
        let mut out = [0u8; Self::ENCODED_LEN];
        for (k, v) in self.adc.iter().enumerate() {
            out[4 * k..4 * k + 4].copy_from_slice(&v.to_le_bytes());
        }
        let [lo, hi] = crc16(&out[..28]).to_le_bytes();
        out[28] = lo;
        out[29] = hi;
        out
    }

    /// Decodes a record written by [`CalibrationRecord::encode`].
    ///
    /// # Errors
    /// [`StorageError::Corrupt`] for a short record, a wrong CRC or a non-finite value.
    pub fn decode(record: &[u8]) -> Result<Self, StorageError> {
        let r = record
            .get(..Self::ENCODED_LEN)
            .ok_or(StorageError::Corrupt)?;
        if crc16(&r[..28]) != u16::from_le_bytes([r[28], r[29]]) {
            return Err(StorageError::Corrupt);
        }
        let mut adc = [0f32; 7];
        for (k, v) in adc.iter_mut().enumerate() {
            *v = f32::from_le_bytes([r[4 * k], r[4 * k + 1], r[4 * k + 2], r[4 * k + 3]]);
            if !v.is_finite() {
                return Err(StorageError::Corrupt);
            }
        }
        Ok(Self { adc })
    }
}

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

    /// Reads the stored calibration (registers 15..=21 as last committed). A medium that has
    /// none (the default) reads as empty.
    ///
    /// # Errors
    /// [`StorageError::Empty`], [`StorageError::Corrupt`].
    fn load_calibration(&self) -> Result<CalibrationRecord, StorageError> {
        Err(StorageError::Empty)
    }

    /// Stores the calibration (a commit, register 22). The default medium cannot.
    ///
    /// # Errors
    /// [`StorageError::WriteFailed`].
    fn store_calibration(&mut self, _record: &CalibrationRecord) -> Result<(), StorageError> {
        Err(StorageError::WriteFailed)
    }
}

/// In-memory storage (no_std), for tests and the simulator. It keeps the encoded record, so
/// it behaves like a byte medium, and can be told to fail writes.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct MemStorage {
    record: Option<[u8; Persistent::ENCODED_LEN]>,
    calibration: Option<[u8; CalibrationRecord::ENCODED_LEN]>,
    fail_writes: bool,
    writes: u32,
}

impl MemStorage {
    /// Empty storage (a fresh EEPROM: the servo starts with factory settings).
    pub const fn new() -> Self {
        Self {
            record: None,
            calibration: None,
            fail_writes: false,
            writes: 0,
        }
    }

    /// Storage holding `settings`.
    pub fn with(settings: Persistent) -> Self {
        Self {
            record: Some(settings.encode()),
            calibration: None,
            fail_writes: false,
            writes: 0,
        }
    }

    /// Storage holding raw bytes (to test corrupt records).
    pub const fn with_raw(record: [u8; Persistent::ENCODED_LEN]) -> Self {
        Self {
            record: Some(record),
            calibration: None,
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

    fn load_calibration(&self) -> Result<CalibrationRecord, StorageError> {
        match &self.calibration {
            None => Err(StorageError::Empty),
            Some(r) => CalibrationRecord::decode(r),
        }
    }

    fn store_calibration(&mut self, record: &CalibrationRecord) -> Result<(), StorageError> {
        if self.fail_writes {
            return Err(StorageError::WriteFailed);
        }
        self.calibration = Some(record.encode());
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

    fn load_calibration(&self) -> Result<CalibrationRecord, StorageError> {
        (**self).load_calibration()
    }

    fn store_calibration(&mut self, record: &CalibrationRecord) -> Result<(), StorageError> {
        (**self).store_calibration(record)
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
