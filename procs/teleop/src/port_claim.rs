//! Which instance owns a teleop port.
//!
//! The listening socket sets `SO_REUSEPORT` for the hot swap, so the kernel would let any
//! process of the same user bind the port too, and split the connections between them: two
//! process sets configured with one port (the default 7878) would each drive a robot with
//! half of the clients. A [`PortClaim`] makes the port belong to one instance, with two
//! abstract Unix socket names (no file to leave behind; the kernel frees them when the
//! process dies, even by SIGKILL):
//!
//! ```text
//!   hexapod-teleop-port/7878             the port's owner, whichever instance it is
//!   hexapod-teleop-port/7878/<instance>  "the owner is <instance>"
//! ```
//!
//! A teleop process binds both. If the first is taken and the second is free, another
//! instance owns the port: it refuses to start. If both are taken, the owner is its own
//! instance, the predecessor in a hot swap: it shares the port (`SO_REUSEPORT`) and takes the
//! names over once the predecessor has gone ([`PortClaim::retry`]).

use std::io;
use std::os::fd::OwnedFd;

use rustix::net::{AddressFamily, SocketAddrUnix, SocketFlags, SocketType};

/// A claim on a teleop port. See the module documentation.
#[derive(Debug)]
pub struct PortClaim {
    port: u16,
    instance: String,
    owner: Option<OwnedFd>,
    mine: Option<OwnedFd>,
}

/// The port belongs to another instance, or the claim failed.
#[derive(Debug)]
#[non_exhaustive]
pub enum ClaimError {
    /// Another instance's teleop listens on the port.
    OtherInstance(u16),
    /// The socket calls failed.
    Io(io::Error),
}

impl std::fmt::Display for ClaimError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ClaimError::OtherInstance(p) => write!(
                f,
                "teleop port {p} belongs to another hexapod instance; give each instance its \
                 own teleop.port (or --port)"
            ),
            ClaimError::Io(e) => write!(f, "cannot claim the teleop port: {e}"),
        }
    }
}

impl std::error::Error for ClaimError {}

/// Binds the abstract name; `Ok(None)` when it is taken.
fn bind_name(name: &str) -> Result<Option<OwnedFd>, io::Error> {
    let fd = rustix::net::socket_with(
        AddressFamily::UNIX,
        SocketType::DGRAM,
        SocketFlags::CLOEXEC,
        None,
    )?;
    let addr = SocketAddrUnix::new_abstract_name(name.as_bytes())?;
    match rustix::net::bind(&fd, &addr) {
        Ok(()) => Ok(Some(fd)),
        Err(rustix::io::Errno::ADDRINUSE) => Ok(None),
        Err(e) => Err(e.into()),
    }
}

impl PortClaim {
    /// Claims `port` for `instance`.
    ///
    /// # Errors
    /// [`ClaimError::OtherInstance`] when another instance owns the port, [`ClaimError::Io`].
    pub fn claim(port: u16, instance: &str) -> Result<Self, ClaimError> {
        let mut c = PortClaim {
            port,
            instance: instance.to_owned(),
            owner: None,
            mine: None,
        };
        c.owner = bind_name(&c.owner_name()).map_err(ClaimError::Io)?;
        c.mine = bind_name(&c.instance_name()).map_err(ClaimError::Io)?;
        if c.owner.is_none() && c.mine.is_some() {
            return Err(ClaimError::OtherInstance(port));
        }
        Ok(c)
    }

    fn owner_name(&self) -> String {
        format!("hexapod-teleop-port/{}", self.port)
    }

    fn instance_name(&self) -> String {
        format!("hexapod-teleop-port/{}/{}", self.port, self.instance)
    }

    /// Whether this process holds the port's names (false while its predecessor of a hot
    /// swap still runs).
    pub fn is_held(&self) -> bool {
        self.owner.is_some() && self.mine.is_some()
    }

    /// Takes over the names the predecessor released; returns whether they are held now.
    /// Call it now and then while [`PortClaim::is_held`] is false (cheap: two failed binds).
    ///
    /// # Errors
    /// [`ClaimError::OtherInstance`] when another instance took the port meanwhile (it started
    /// in the moment between the predecessor's exit and this call).
    pub fn retry(&mut self) -> Result<bool, ClaimError> {
        if self.owner.is_none() {
            self.owner = bind_name(&self.owner_name()).map_err(ClaimError::Io)?;
        }
        if self.mine.is_none() {
            self.mine = bind_name(&self.instance_name()).map_err(ClaimError::Io)?;
        }
        if self.owner.is_none() && self.mine.is_some() {
            return Err(ClaimError::OtherInstance(self.port));
        }
        Ok(self.is_held())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A port number for this test alone (the names are per network namespace, not per
    /// port in use, so any number works; differ per test to run in parallel).
    const PORT: u16 = 61_013;

    #[test]
    fn a_port_belongs_to_one_instance_and_passes_to_its_successor() {
        let a = PortClaim::claim(PORT, "claim-a").unwrap();
        assert!(a.is_held());
        // Another instance is refused.
        assert!(matches!(
            PortClaim::claim(PORT, "claim-b"),
            Err(ClaimError::OtherInstance(PORT))
        ));
        // The same instance's successor shares it and takes it over once a has gone.
        let mut succ = PortClaim::claim(PORT, "claim-a").unwrap();
        assert!(!succ.is_held());
        assert!(!succ.retry().unwrap());
        drop(a);
        assert!(succ.retry().unwrap());
        assert!(matches!(
            PortClaim::claim(PORT, "claim-b"),
            Err(ClaimError::OtherInstance(PORT))
        ));
        drop(succ);
        // Free again: anyone may claim it.
        assert!(PortClaim::claim(PORT, "claim-b").unwrap().is_held());
    }
}
