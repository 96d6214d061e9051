//! Per-user, per-instance file locations: the runtime directory and the control socket.
//!
//! ```text
//! $XDG_RUNTIME_DIR/hexapod/          (when XDG_RUNTIME_DIR is set; else /tmp/hexapod-<uid>/)
//!   <instance>.sock                  control socket of the supervisor, mode 0600
//!   <instance>.toml                  effective configuration written by `hexapod run`, 0600
//!   <instance>.servo-link            pty link of the simulated servos (default link path)
//! ```
//!
//! The directory is created with mode 0700. An existing one must be a real directory (not a
//! symlink) owned by the current user; group or world permission bits on it are removed. This
//! is what limits the control channel to the user: a socket inside a 0700 directory cannot be
//! reached by anyone else, whatever the socket's own mode.

use std::fmt;
use std::fs;
use std::io;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

use crate::spec::valid_name;

/// A runtime directory or instance name that cannot be used.
#[derive(Debug)]
#[non_exhaustive]
pub enum PathError {
    /// The instance name is not 1..=64 ASCII letters, digits, `-` or `_`.
    BadInstance(String),
    /// The directory exists but is not ours, or is not a directory.
    Unsafe {
        /// The directory.
        path: PathBuf,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// Creating or inspecting the directory failed.
    Io {
        /// The directory.
        path: PathBuf,
        /// The OS error.
        source: io::Error,
    },
}

impl fmt::Display for PathError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PathError::BadInstance(n) => write!(
                f,
                "instance name `{n}` must be 1..=64 ASCII letters, digits, `-` or `_`"
            ),
            PathError::Unsafe { path, reason } => {
                write!(f, "runtime directory {}: {reason}", path.display())
            }
            PathError::Io { path, source } => {
                write!(f, "runtime directory {}: {source}", path.display())
            }
        }
    }
}

impl std::error::Error for PathError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            PathError::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// Checks an instance name.
///
/// # Errors
/// [`PathError::BadInstance`] if it is not usable in paths and service names.
pub fn check_instance(instance: &str) -> Result<(), PathError> {
    if valid_name(instance) {
        Ok(())
    } else {
        Err(PathError::BadInstance(instance.to_owned()))
    }
}

/// The runtime directory (not created): `$XDG_RUNTIME_DIR/hexapod` if `XDG_RUNTIME_DIR` is
/// set to an absolute path, else `/tmp/hexapod-<uid>`.
pub fn runtime_dir() -> PathBuf {
    match std::env::var_os("XDG_RUNTIME_DIR").map(PathBuf::from) {
        Some(p) if p.is_absolute() => p.join("hexapod"),
        _ => PathBuf::from(format!(
            "/tmp/hexapod-{}",
            rustix::process::getuid().as_raw()
        )),
    }
}

/// The control socket of `instance` (not checked for existence).
///
/// # Errors
/// [`PathError::BadInstance`] for an unusable instance name.
pub fn control_socket_path(instance: &str) -> Result<PathBuf, PathError> {
    check_instance(instance)?;
    Ok(runtime_dir().join(format!("{instance}.sock")))
}

/// Creates the runtime directory `dir` with mode 0700 if needed and checks that it is safe
/// to use: a directory, not a symlink, owned by the current user. Group and world bits of an
/// existing directory are removed.
///
/// # Errors
/// [`PathError::Unsafe`] or [`PathError::Io`].
pub fn ensure_private_dir(dir: &Path) -> Result<(), PathError> {
    let io_err = |source| PathError::Io {
        path: dir.to_owned(),
        source,
    };
    match fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {}
        Err(e) if e.kind() == io::ErrorKind::NotFound => {
            // Parent missing ($XDG_RUNTIME_DIR/hexapod with an odd XDG_RUNTIME_DIR).
            fs::DirBuilder::new()
                .mode(0o700)
                .recursive(true)
                .create(dir)
                .map_err(io_err)?;
        }
        Err(e) => return Err(io_err(e)),
    }
    let meta = fs::symlink_metadata(dir).map_err(io_err)?;
    if meta.file_type().is_symlink() {
        return Err(PathError::Unsafe {
            path: dir.to_owned(),
            reason: "is a symbolic link",
        });
    }
    if !meta.is_dir() {
        return Err(PathError::Unsafe {
            path: dir.to_owned(),
            reason: "is not a directory",
        });
    }
    if meta.uid() != rustix::process::getuid().as_raw() {
        return Err(PathError::Unsafe {
            path: dir.to_owned(),
            reason: "is owned by another user",
        });
    }
    if meta.mode() & 0o077 != 0 {
        fs::set_permissions(dir, fs::Permissions::from_mode(0o700)).map_err(io_err)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn socket_path_is_per_instance() {
        let a = control_socket_path("main").unwrap();
        let b = control_socket_path("test-1").unwrap();
        assert_ne!(a, b);
        assert_eq!(a.file_name().unwrap(), "main.sock");
        assert_eq!(a.parent(), Some(runtime_dir().as_path()));
        assert!(matches!(
            control_socket_path("../etc"),
            Err(PathError::BadInstance(_))
        ));
    }

    #[test]
    fn private_dir_is_created_0700_and_tightened() {
        let base = std::env::temp_dir().join(format!("hexapod-sup-paths-{}", std::process::id()));
        let dir = base.join("rt");
        ensure_private_dir(&dir).unwrap();
        let mode = fs::metadata(&dir).unwrap().mode() & 0o777;
        assert_eq!(mode, 0o700);
        fs::set_permissions(&dir, fs::Permissions::from_mode(0o755)).unwrap();
        ensure_private_dir(&dir).unwrap();
        assert_eq!(fs::metadata(&dir).unwrap().mode() & 0o777, 0o700);
        // A symlink is refused.
        let link = base.join("link");
        std::os::unix::fs::symlink(&dir, &link).unwrap();
        assert!(matches!(
            ensure_private_dir(&link),
            Err(PathError::Unsafe { .. })
        ));
        fs::remove_dir_all(&base).unwrap();
    }
}
