//! The serial line to the servos: a real device or the simulator's pseudo-terminal, opened
//! through the `serialport` crate (baud, 8N1, raw, no flow control, exclusive) and read and
//! written through its file descriptor with rustix; and [`RealIo`], the bus loop's line and
//! clock in a process.
//!
//! **One owner at a time.** [`SerialLine::open`] holds the device with TIOCEXCL (other opens
//! fail with EBUSY, except for root) and an exclusive `flock` (serialport takes both; the lock
//! also stops root), so the bus
//! and the servo set-up tools (`hexapod servo ...`, which open the line through this same
//! function) refuse a line the other holds: [`PortError::InUse`].

use std::fs::File;
use std::io;
use std::os::fd::AsFd;
use std::path::Path;
use std::time::Duration;

use hexapod_node::clock::{Clock, MonotonicClock};
use rustix::event::{PollFd, PollFlags};
use rustix::time::Timespec;
use serialport::SerialPort as _;

use crate::bus_loop::BusIo;

/// A serial device: configured by the `serialport` crate (baud, 8N1, raw, no flow control,
/// exclusive), read and written through its file descriptor with rustix.
#[derive(Debug)]
pub struct SerialLine {
    // Keeps the device configured and exclusively owned while the line is open.
    config: serialport::TTYPort,
    file: File,
}

/// Failure to open the serial port.
#[derive(Debug)]
#[non_exhaustive]
pub enum PortError {
    /// `serialport` could not open or configure the device.
    Configure(serialport::Error),
    /// The device could not be opened for I/O.
    Open(io::Error),
    /// Another process holds the line (a running bus, or a servo tool).
    InUse,
    /// The kernel's RS485 mode could not be switched on (`echo = "rs485"` on a device whose
    /// driver has no RS485 support, such as a pseudo-terminal or most USB adapters).
    Rs485(io::Error),
}

impl std::fmt::Display for PortError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PortError::Configure(e) => write!(f, "cannot configure the serial port: {e}"),
            PortError::Open(e) => write!(f, "cannot open the serial port: {e}"),
            PortError::InUse => f.write_str(
                "the serial port is in use by another process (a running bus? stop it with \
                 `hexapod stop`, or use the bus's own tools)",
            ),
            PortError::Rs485(e) => write!(
                f,
                "cannot switch the serial port to RS485 mode (bus.echo = \"rs485\"): {e}; \
                 use \"echo\" for a 1-wire adapter that echoes, \"none\" for a two-wire one"
            ),
        }
    }
}

impl std::error::Error for PortError {}

impl SerialLine {
    /// Opens `path` at `baud`, 8 data bits, no parity, 1 stop bit, no flow control.
    ///
    /// # Errors
    /// [`PortError`].
    pub fn open(path: &Path, baud: u32) -> Result<Self, PortError> {
        let path_str = path.to_string_lossy();
        let mut config = serialport::new(path_str.as_ref(), baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .timeout(Duration::from_millis(1))
            .open_native()
            .map_err(|e| match e.kind() {
                // serialport's kind for EBUSY (TIOCEXCL) and for a held flock.
                serialport::ErrorKind::NoDevice => PortError::InUse,
                _ => PortError::Configure(e),
            })?;
        // Discard whatever was waiting from before we opened the line.
        let _ = config.clear(serialport::ClearBuffer::All);
        // serialport holds the device exclusively (TIOCEXCL): lift it for our own second
        // descriptor, then take it again so no other process can open the line.
        config.set_exclusive(false).map_err(PortError::Configure)?;
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(path)
            .map_err(PortError::Open)?;
        config.set_exclusive(true).map_err(PortError::Configure)?;
        Ok(SerialLine { config, file })
    }

    /// Changes the line speed (after a baud-rate write to the servos), and discards what
    /// was received at the old speed.
    ///
    /// # Errors
    /// [`PortError::Configure`].
    pub fn set_baud(&mut self, baud: u32) -> Result<(), PortError> {
        self.config
            .set_baud_rate(baud)
            .map_err(PortError::Configure)?;
        let _ = self.config.clear(serialport::ClearBuffer::Input);
        Ok(())
    }
}

/// `struct serial_rs485` of `<linux/serial.h>` (32 bytes).
#[repr(C)]
#[derive(Debug, Default)]
struct SerialRs485 {
    flags: u32,
    delay_rts_before_send: u32,
    delay_rts_after_send: u32,
    padding: [u32; 5],
}

/// `SER_RS485_ENABLED`.
const SER_RS485_ENABLED: u32 = 1 << 0;
/// `SER_RS485_RTS_ON_SEND`: RTS (the driver-enable line) high while sending.
const SER_RS485_RTS_ON_SEND: u32 = 1 << 1;

impl SerialLine {
    /// Switches the kernel's RS485 mode on (`TIOCSRS485`): the UART driver raises RTS, the
    /// transceiver's driver enable, while it sends and drops it after the last stop bit, so
    /// nothing is echoed back and the host needs no timing of its own for the direction.
    ///
    /// # Errors
    /// [`PortError::Rs485`] when the driver has no RS485 support.
    pub fn enable_rs485(&self) -> Result<(), PortError> {
        use std::os::fd::AsRawFd;
        let cfg = SerialRs485 {
            flags: SER_RS485_ENABLED | SER_RS485_RTS_ON_SEND,
            ..SerialRs485::default()
        };
        // SAFETY: TIOCSRS485 reads one `struct serial_rs485` through the pointer, which
        // points at a live, properly laid out (repr(C), 32-byte) value for the whole call;
        // the descriptor is open for the lifetime of `self`. rustix has no wrapper for this
        // request, and a typed `Ioctl` impl would be just as unsafe.
        #[allow(unsafe_code)]
        let rc = unsafe {
            libc::ioctl(
                self.file.as_raw_fd(),
                libc::TIOCSRS485,
                &cfg as *const SerialRs485,
            )
        };
        if rc == 0 {
            Ok(())
        } else {
            Err(PortError::Rs485(io::Error::last_os_error()))
        }
    }
}

impl SerialLine {
    /// Reopens the line at `path` (the same path or the device now behind it) and replaces
    /// this one; on failure this line stays as it was.
    ///
    /// # Errors
    /// [`PortError`] from [`SerialLine::open`].
    pub fn reopen(&mut self, path: &Path, baud: u32) -> Result<(), PortError> {
        // Our own exclusive hold would refuse the new descriptor when the path still names
        // this device; a hung-up line may refuse the ioctl, which then does not matter.
        // (serialport's flock on our old descriptor still refuses the same device: then this
        // fails with `InUse` and the line stays; a new device behind the path opens.)
        let _ = self.config.set_exclusive(false);
        match SerialLine::open(path, baud) {
            Ok(line) => {
                *self = line;
                Ok(())
            }
            Err(e) => {
                let _ = self.config.set_exclusive(true);
                Err(e)
            }
        }
    }

    /// Whether `path` now names another device than the one this line has open: the
    /// simulator restarted and linked its new pseudo-terminal there, or a USB adapter
    /// re-enumerated. A path that cannot be read (gone for now) counts as replaced.
    pub fn is_replaced(&self, path: &Path) -> bool {
        let (Ok(open), Ok(now)) = (rustix::fs::fstat(&self.file), rustix::fs::stat(path)) else {
            return true;
        };
        (open.st_dev, open.st_ino, open.st_rdev) != (now.st_dev, now.st_ino, now.st_rdev)
    }

    /// Writes a whole frame.
    ///
    /// # Errors
    /// The OS error.
    pub fn write_frame(&mut self, bytes: &[u8]) -> Result<(), rustix::io::Errno> {
        let mut rest = bytes;
        while !rest.is_empty() {
            match rustix::io::write(&self.file, rest) {
                Ok(n) => rest = &rest[n..],
                Err(rustix::io::Errno::INTR) => {}
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }

    /// Waits until bytes can be read or `timeout_us` passes, then reads what is there (0 on
    /// timeout).
    ///
    /// # Errors
    /// The OS error (a hang-up is `EIO`).
    pub fn read_timeout(
        &mut self,
        buf: &mut [u8],
        timeout_us: u64,
    ) -> Result<usize, rustix::io::Errno> {
        let ts = Timespec {
            tv_sec: (timeout_us / 1_000_000) as _,
            tv_nsec: ((timeout_us % 1_000_000) * 1000) as _,
        };
        let mut fds = [PollFd::new(&self.file, PollFlags::IN)];
        match rustix::event::poll(&mut fds, Some(&ts)) {
            Ok(0) => Ok(0),
            Ok(_) => {
                let rev = fds[0].revents();
                if rev.intersects(PollFlags::HUP | PollFlags::ERR | PollFlags::NVAL)
                    && !rev.contains(PollFlags::IN)
                {
                    return Err(rustix::io::Errno::IO);
                }
                rustix::io::read(self.file.as_fd(), buf)
            }
            Err(rustix::io::Errno::INTR) => Ok(0),
            Err(e) => Err(e),
        }
    }
}

/// The bus loop's I/O in a process: the serial line and CLOCK_MONOTONIC.
#[derive(Debug)]
pub struct RealIo {
    /// The line.
    pub line: SerialLine,
    /// The clock (sleeps to absolute deadlines, then spins).
    pub clock: MonotonicClock,
}

impl BusIo for RealIo {
    fn now_us(&mut self) -> u64 {
        self.clock.now_us()
    }

    fn sleep_until(&mut self, t_us: u64) {
        self.clock.sleep_until(t_us);
    }

    fn write_frame(&mut self, bytes: &[u8]) -> Result<(), rustix::io::Errno> {
        self.line.write_frame(bytes)
    }

    fn read_until(&mut self, buf: &mut [u8], deadline_us: u64) -> Result<usize, rustix::io::Errno> {
        let timeout = deadline_us.saturating_sub(self.clock.now_us());
        self.line.read_timeout(buf, timeout)
    }
}

/// Handing the line to another process (a hot swap of the bus, [`crate::swap`]).
///
/// The descriptors travel over a Unix socket (`SCM_RIGHTS`), so the new process holds the
/// same open file descriptions: the exclusive `flock` belongs to the description and stays
/// held, TIOCEXCL is a flag of the tty and stays set, and the line settings are the tty's.
/// The old process must then not close its [`SerialLine`] normally: serialport's close clears
/// TIOCEXCL (`TIOCNXCL`) for everyone; [`SerialLine::keep_until_exit`] leaves the
/// descriptors to the kernel, which closes them at exit without touching the flag.
impl SerialLine {
    /// The two descriptors to hand over: the configured, locked one and the I/O one.
    pub fn descriptors(&self) -> [std::os::fd::BorrowedFd<'_>; 2] {
        use std::os::fd::{AsRawFd, BorrowedFd};
        // SAFETY: `config` owns its descriptor for the lifetime of `self`, which bounds the
        // borrow; serialport's TTYPort has no `AsFd` impl, only `AsRawFd`.
        #[allow(unsafe_code)]
        let config = unsafe { BorrowedFd::borrow_raw(self.config.as_raw_fd()) };
        [config, self.file.as_fd()]
    }

    /// The line from descriptors another process handed over ([`SerialLine::descriptors`],
    /// same order). The exclusive lock and TIOCEXCL are taken again (they are held already:
    /// same open file description, same tty).
    ///
    /// # Errors
    /// [`PortError::Configure`] when `config` is not a tty (or the lock is held by another
    /// open of the device: then it is not the line this process was handed).
    pub fn from_descriptors(
        config: std::os::fd::OwnedFd,
        file: std::os::fd::OwnedFd,
    ) -> Result<Self, PortError> {
        use std::os::fd::{FromRawFd, IntoRawFd};
        if !rustix::termios::isatty(&config) || !rustix::termios::isatty(&file) {
            return Err(PortError::Configure(serialport::Error::new(
                serialport::ErrorKind::InvalidInput,
                "the handed-over descriptor is not a serial device",
            )));
        }
        // SAFETY: the descriptor is owned (received through SCM_RIGHTS as an OwnedFd) and its
        // ownership moves into the TTYPort, which closes it once; serialport offers no safe
        // constructor from an OwnedFd.
        #[allow(unsafe_code)]
        let mut config = unsafe { serialport::TTYPort::from_raw_fd(config.into_raw_fd()) };
        config.set_exclusive(true).map_err(PortError::Configure)?;
        Ok(SerialLine {
            config,
            file: File::from(file),
        })
    }

    /// Leaves the descriptors open until the process exits (after handing them over): the
    /// kernel then closes them without clearing TIOCEXCL, which the new owner relies on.
    pub fn keep_until_exit(self) {
        std::mem::forget(self);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::ffi::OsStrExt;

    #[test]
    fn a_handed_over_line_stays_exclusive_after_the_old_owner_lets_go() {
        use rustix::pty::{grantpt, openpt, ptsname, unlockpt, OpenptFlags};
        let master = openpt(OpenptFlags::RDWR | OpenptFlags::NOCTTY).unwrap();
        grantpt(&master).unwrap();
        unlockpt(&master).unwrap();
        let name = ptsname(&master, Vec::new()).unwrap();
        let path = Path::new(std::ffi::OsStr::from_bytes(name.as_bytes()));
        let old = SerialLine::open(path, 1_000_000).unwrap();
        // A duplicate in this process stands for SCM_RIGHTS: the same open file descriptions.
        let [a, b] = old.descriptors();
        let (a, b) = (
            a.try_clone_to_owned().unwrap(),
            b.try_clone_to_owned().unwrap(),
        );
        let mut new = SerialLine::from_descriptors(a, b).unwrap();
        old.keep_until_exit();
        assert!(matches!(
            SerialLine::open(path, 1_000_000),
            Err(PortError::InUse)
        ));
        new.write_frame(b"hello").unwrap();
        let mut buf = [0u8; 5];
        let mut got = 0;
        while got < 5 {
            got += rustix::io::read(&master, &mut buf[got..]).unwrap();
        }
        assert_eq!(&buf, b"hello");
        // Not a tty: refused.
        let f = tempfile::tempfile().unwrap();
        let g = tempfile::tempfile().unwrap();
        assert!(SerialLine::from_descriptors(f.into(), g.into()).is_err());
    }
}
