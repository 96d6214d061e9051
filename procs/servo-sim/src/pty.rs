//! The pseudo-terminal the simulated bus sits behind.
//!
//! ```text
//!  host (bus scheduler)                         servo-sim
//!  serialport::new(LINK) ──> LINK ──symlink──> /dev/pts/N (slave) ═══ master fd ──> BusSim
//! ```
//!
//! The simulator opens the master side (`/dev/ptmx`), unlocks the slave, puts the line
//! discipline in raw mode (no echo, no line editing, no CR/LF translation: the pty must be a
//! transparent byte pipe, the 1-wire echo is produced by the simulation itself), and makes the
//! link path a symbolic link to the slave. It also keeps one slave descriptor open for its own
//! lifetime: without it, the master reads `EIO` whenever no host has the slave open, and the
//! host could not close and reopen the port.
//!
//! The host's baud rate is read back from the slave's termios (`serialport` sets it with
//! `TCSETS2`), so a host that changes its baud is simulated at the new speed.

use std::ffi::OsString;
use std::fs;
use std::io;
use std::os::fd::{AsFd, BorrowedFd, OwnedFd};
use std::os::unix::ffi::OsStringExt;
use std::os::unix::fs::FileTypeExt;
use std::path::{Path, PathBuf};

use rustix::fs::{Mode, OFlags};
use rustix::pty::OpenptFlags;
use rustix::termios::{self, OptionalActions};

/// Errors of setting up the pseudo-terminal and its link.
#[derive(Debug)]
#[non_exhaustive]
pub enum PtyError {
    /// A system call failed; `what` names the step.
    Sys {
        /// The step that failed, e.g. `"openpt"`.
        what: &'static str,
        /// The error number.
        errno: rustix::io::Errno,
    },
    /// The link path exists and is not a symbolic link: it is never replaced.
    LinkOccupied(PathBuf),
    /// Creating or replacing the symbolic link failed.
    Link {
        /// The link path.
        path: PathBuf,
        /// The error.
        source: io::Error,
    },
}

impl core::fmt::Display for PtyError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Sys { what, errno } => {
                write!(f, "pseudo-terminal set-up failed in {what}: {errno}")
            }
            Self::LinkOccupied(p) => write!(
                f,
                "link path {} exists and is not a symbolic link; refusing to replace it",
                p.display()
            ),
            Self::Link { path, source } => {
                write!(
                    f,
                    "cannot create symbolic link {}: {source}",
                    path.display()
                )
            }
        }
    }
}

impl std::error::Error for PtyError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Link { source, .. } => Some(source),
            Self::Sys { errno, .. } => Some(errno),
            Self::LinkOccupied(_) => None,
        }
    }
}

fn sys(what: &'static str) -> impl FnOnce(rustix::io::Errno) -> PtyError {
    move |errno| PtyError::Sys { what, errno }
}

/// An open pseudo-terminal pair in raw mode, with its link; the link is removed on drop.
#[derive(Debug)]
pub struct Pty {
    master: OwnedFd,
    /// Held open so the master never sees a hang-up while no host has the port open.
    slave: OwnedFd,
    slave_path: PathBuf,
    link: Option<PathBuf>,
}

impl Pty {
    /// Opens a pseudo-terminal, sets it raw at `baud`, and (when `link` is given) makes `link` a
    /// symbolic link to its slave. A stale symbolic link at `link` is replaced; any other file
    /// there is an error ([`PtyError::LinkOccupied`]).
    ///
    /// The master is non-blocking: the simulator waits with `poll`.
    ///
    /// # Errors
    /// [`PtyError`] naming the failed step.
    pub fn open(link: Option<&Path>, baud: u32) -> Result<Self, PtyError> {
        let master =
            rustix::pty::openpt(OpenptFlags::RDWR | OpenptFlags::NOCTTY | OpenptFlags::CLOEXEC)
                .map_err(sys("openpt"))?;
        rustix::pty::grantpt(&master).map_err(sys("grantpt"))?;
        rustix::pty::unlockpt(&master).map_err(sys("unlockpt"))?;
        let name = rustix::pty::ptsname(&master, Vec::new()).map_err(sys("ptsname"))?;
        let slave_path = PathBuf::from(OsString::from_vec(name.into_bytes()));
        let slave = rustix::fs::open(
            &slave_path,
            OFlags::RDWR | OFlags::NOCTTY | OFlags::CLOEXEC | OFlags::NONBLOCK,
            Mode::empty(),
        )
        .map_err(sys("open slave"))?;
        let mut tio = termios::tcgetattr(&slave).map_err(sys("tcgetattr"))?;
        tio.make_raw();
        tio.set_speed(baud).map_err(sys("cfsetspeed"))?;
        termios::tcsetattr(&slave, OptionalActions::Now, &tio).map_err(sys("tcsetattr"))?;
        let flags = rustix::fs::fcntl_getfl(&master).map_err(sys("fcntl_getfl"))?;
        rustix::fs::fcntl_setfl(&master, flags | OFlags::NONBLOCK).map_err(sys("fcntl_setfl"))?;

        let mut pty = Self {
            master,
            slave,
            slave_path,
            link: None,
        };
        if let Some(link) = link {
            pty.make_link(link)?;
        }
        Ok(pty)
    }

    fn make_link(&mut self, link: &Path) -> Result<(), PtyError> {
        match fs::symlink_metadata(link) {
            Ok(meta) if meta.file_type().is_symlink() => {
                fs::remove_file(link).map_err(|source| PtyError::Link {
                    path: link.to_owned(),
                    source,
                })?;
            }
            Ok(_) => return Err(PtyError::LinkOccupied(link.to_owned())),
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(source) => {
                return Err(PtyError::Link {
                    path: link.to_owned(),
                    source,
                })
            }
        }
        std::os::unix::fs::symlink(&self.slave_path, link).map_err(|source| PtyError::Link {
            path: link.to_owned(),
            source,
        })?;
        self.link = Some(link.to_owned());
        Ok(())
    }

    /// The master side: what the simulator reads host bytes from and writes bus bytes to.
    pub fn master(&self) -> BorrowedFd<'_> {
        self.master.as_fd()
    }

    /// The slave device, e.g. `/dev/pts/7`.
    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    /// The symbolic link made to the slave, if any.
    pub fn link(&self) -> Option<&Path> {
        self.link.as_deref()
    }

    /// The baud rate the host set on the slave (output speed of its termios).
    ///
    /// # Errors
    /// The `tcgetattr` error.
    pub fn host_baud(&self) -> rustix::io::Result<u32> {
        Ok(termios::tcgetattr(&self.slave)?.output_speed())
    }
}

impl Drop for Pty {
    fn drop(&mut self) {
        if let Some(link) = self.link.take() {
            // Remove the link only if it still points at our slave: another simulator may have
            // replaced it since.
            if fs::read_link(&link).is_ok_and(|target| target == self.slave_path) {
                let _ = fs::remove_file(&link);
            }
        }
    }
}

/// Whether `path` names a character device (what a pty slave is); used by tests and checks.
pub fn is_char_device(path: &Path) -> bool {
    fs::metadata(path).is_ok_and(|m| m.file_type().is_char_device())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Read, Write};
    use std::time::{Duration, Instant};

    /// Reads from the non-blocking master until `n` bytes arrived or a generous bound passed.
    fn read_master(pty: &Pty, n: usize) -> Vec<u8> {
        let mut out = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut buf = [0u8; 256];
        while out.len() < n && Instant::now() < deadline {
            let mut fds = [rustix::event::PollFd::new(
                &pty.master,
                rustix::event::PollFlags::IN,
            )];
            let timeout = rustix::time::Timespec {
                tv_sec: 0,
                tv_nsec: 100_000_000,
            };
            let _ = rustix::event::poll(&mut fds, Some(&timeout));
            match rustix::io::read(&pty.master, &mut buf) {
                Ok(k) => out.extend_from_slice(&buf[..k]),
                Err(rustix::io::Errno::AGAIN) => {}
                Err(e) => panic!("master read: {e}"),
            }
        }
        out
    }

    #[test]
    fn serialport_host_talks_through_the_link_and_the_link_is_cleaned_up() {
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("bus");
        // A stale link from an earlier run is replaced.
        std::os::unix::fs::symlink("/nonexistent/pts", &link).unwrap();
        let pty = Pty::open(Some(&link), 1_000_000).unwrap();
        assert!(is_char_device(&link));
        assert_eq!(fs::read_link(&link).unwrap(), pty.slave_path());

        let mut host = serialport::new(link.to_string_lossy(), 1_000_000)
            .timeout(Duration::from_secs(10))
            .open_native()
            .unwrap();
        assert_eq!(pty.host_baud().unwrap(), 1_000_000);
        // Bytes that a cooked tty would translate (CR, LF, ^C, ^D, XOFF) pass unchanged.
        let frame = [0xF8, 0xF0, 0x08, 0x00, 0x0D, 0x0A, 0x03, 0x04, 0x13, 0xFF];
        host.write_all(&frame).unwrap();
        assert_eq!(read_master(&pty, frame.len()), frame);
        rustix::io::write(&pty.master, &frame).unwrap();
        let mut back = [0u8; 10];
        host.read_exact(&mut back).unwrap();
        assert_eq!(back, frame);
        drop(host);
        drop(pty);
        assert!(fs::symlink_metadata(&link).is_err(), "link removed on drop");
    }

    #[test]
    fn a_regular_file_at_the_link_path_is_never_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("bus");
        fs::write(&link, b"keep").unwrap();
        assert!(matches!(
            Pty::open(Some(&link), 9600),
            Err(PtyError::LinkOccupied(_))
        ));
        assert_eq!(fs::read(&link).unwrap(), b"keep");
    }
}
