//! Where a simulated servo keeps its EEPROM (ID and baud rate, servo-fw's [`Persistent`]).
//!
//! In memory by default (every run starts from the configuration, which replays need), or
//! in one small file per servo, so that an ID or baud change written by the host survives a
//! restart of the simulator as it survives a power cycle of the real servo. The file holds
//! servo-fw's 4-byte record (ID, baud code, CRC-16) unchanged, followed, once a calibration
//! has been committed (register 22), by its 30-byte [`CalibrationRecord`].

use std::path::{Path, PathBuf};

use servo_fw::{CalibrationRecord, MemStorage, Persistent, Storage, StorageError};

/// A servo's EEPROM in the simulator.
#[derive(Debug, Clone)]
pub enum SimStorage {
    /// In memory.
    Mem(MemStorage),
    /// A file holding the 4-byte record.
    File(PathBuf),
}

impl SimStorage {
    /// A file-backed EEPROM at `path`. If the file does not exist yet it is created holding
    /// `initial` (a factory-fresh servo programmed with its bus ID and baud).
    ///
    /// # Errors
    /// The I/O error of creating the file.
    pub fn file(path: &Path, initial: Persistent) -> std::io::Result<Self> {
        if !path.exists() {
            if let Some(dir) = path.parent() {
                std::fs::create_dir_all(dir)?;
            }
            std::fs::write(path, initial.encode())?;
        }
        Ok(Self::File(path.to_owned()))
    }
}

impl Storage for SimStorage {
    fn load(&self) -> Result<Persistent, StorageError> {
        match self {
            Self::Mem(m) => m.load(),
            Self::File(p) => match std::fs::read(p) {
                Ok(bytes) => Persistent::decode(&bytes),
                Err(_) => Err(StorageError::Corrupt),
            },
        }
    }

    fn store(&mut self, settings: &Persistent) -> Result<(), StorageError> {
        match self {
            Self::Mem(m) => m.store(settings),
            Self::File(p) => {
                let mut bytes = settings.encode().to_vec();
                if let Ok(old) = std::fs::read(&*p) {
                    bytes.extend(old.get(Persistent::ENCODED_LEN..).unwrap_or(&[]));
                }
                write_file(p, &bytes)
            }
        }
    }

    fn load_calibration(&self) -> Result<CalibrationRecord, StorageError> {
        match self {
            Self::Mem(m) => m.load_calibration(),
            Self::File(p) => match std::fs::read(p) {
                Ok(bytes) => match bytes.get(Persistent::ENCODED_LEN..) {
                    None | Some([]) => Err(StorageError::Empty),
                    Some(rest) => CalibrationRecord::decode(rest),
                },
                Err(_) => Err(StorageError::Corrupt),
            },
        }
    }

    fn store_calibration(&mut self, record: &CalibrationRecord) -> Result<(), StorageError> {
        match self {
            Self::Mem(m) => m.store_calibration(record),
            Self::File(p) => {
                let old = std::fs::read(&*p).map_err(|_| StorageError::WriteFailed)?;
                let mut bytes = old
                    .get(..Persistent::ENCODED_LEN)
                    .ok_or(StorageError::WriteFailed)?
                    .to_vec();
                bytes.extend(record.encode());
                write_file(p, &bytes)
            }
        }
    }
}

/// Write-then-rename, so a crash never leaves a torn record.
fn write_file(path: &Path, bytes: &[u8]) -> Result<(), StorageError> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|_| StorageError::WriteFailed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use servo_fw::Baud;

    #[test]
    fn a_file_eeprom_is_created_and_keeps_what_is_stored() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("eeprom/servo-3.eeprom");
        let initial = Persistent {
            id: 4,
            baud: Baud::B1M,
        };
        let mut s = SimStorage::file(&path, initial).unwrap();
        assert_eq!(s.load().unwrap(), initial);
        let changed = Persistent {
            id: 9,
            baud: Baud::B115200,
        };
        s.store(&changed).unwrap();
        // A new simulator run finds the stored settings, not the initial ones.
        let again = SimStorage::file(&path, initial).unwrap();
        assert_eq!(again.load().unwrap(), changed);
        assert_eq!(s.load_calibration(), Err(StorageError::Empty));
        let cal = CalibrationRecord {
            adc: [100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.5],
        };
        s.store_calibration(&cal).unwrap();
        s.store(&initial).unwrap();
        let again = SimStorage::file(&path, initial).unwrap();
        assert_eq!(again.load().unwrap(), initial);
        assert_eq!(again.load_calibration().unwrap(), cal);
        std::fs::write(&path, b"\xff\xff").unwrap();
        assert_eq!(again.load(), Err(StorageError::Corrupt));
    }
}
