//! `hexapod run --record FILE`: the MCAP file, its name after a restart, and what it holds
//! besides the channels (the URDF as an attachment and as metadata, the configuration).

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use foxglove::{Context, McapAttachment, McapWriterHandle};

/// Most numbered siblings tried before giving up.
const MAX_SUFFIX: u32 = 999;

/// The file to record into: `path` when it does not exist, else the first free
/// `<stem>.<n>.<ext>` (n = 1, 2, ...). The supervisor removes `path` when `hexapod run`
/// starts, so a web process restarted after a crash continues in `run.1.mcap`, `run.2.mcap`,
/// ... and never overwrites what its predecessor wrote.
pub fn free_path(path: &Path) -> Option<PathBuf> {
    if !path.exists() {
        return Some(path.to_owned());
    }
    let stem = path.file_stem()?.to_string_lossy().into_owned();
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    (1..=MAX_SUFFIX)
        .map(|n| path.with_file_name(format!("{stem}.{n}{ext}")))
        .find(|p| !p.exists())
}

/// Failure to start a recording.
#[derive(Debug)]
#[non_exhaustive]
pub enum RecordError {
    /// `path` and all its numbered siblings exist.
    NoFreeName(PathBuf),
    /// The writer could not be created or written.
    Mcap(PathBuf, foxglove::FoxgloveError),
}

impl core::fmt::Display for RecordError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            RecordError::NoFreeName(p) => {
                write!(
                    f,
                    "{} and {MAX_SUFFIX} numbered siblings exist",
                    p.display()
                )
            }
            RecordError::Mcap(p, e) => write!(f, "{}: {e}", p.display()),
        }
    }
}

impl std::error::Error for RecordError {}

/// An open recording.
pub type Recording = McapWriterHandle<BufWriter<File>>;

/// Starts recording every channel of `ctx` into a free name for `path` (see [`free_path`]),
/// with the URDF attached (`robot.urdf`) and in the metadata record `robot_description`, and
/// the effective configuration in the metadata record `hexapod_config`.
///
/// # Errors
/// [`RecordError`] when no file can be created.
pub fn start(
    ctx: &Arc<Context>,
    path: &Path,
    urdf: &str,
    config_toml: &str,
    unix_ns: u64,
) -> Result<(Recording, PathBuf), RecordError> {
    let file = free_path(path).ok_or_else(|| RecordError::NoFreeName(path.to_owned()))?;
    let mcap = ctx
        .mcap_writer()
        .create_new_buffered_file(&file)
        .map_err(|e| RecordError::Mcap(file.clone(), e))?;
    describe(&mcap, &file, urdf, config_toml, unix_ns)?;
    Ok((mcap, file))
}

/// As [`start`], into `path` itself, replacing a file of that name (`hexapod sim walk
/// --out`: a run that can be made again).
///
/// # Errors
/// [`RecordError::Mcap`] when the file cannot be created.
pub fn start_replacing(
    ctx: &Arc<Context>,
    path: &Path,
    urdf: &str,
    config_toml: &str,
    unix_ns: u64,
) -> Result<Recording, RecordError> {
    let fail = |e: foxglove::FoxgloveError| RecordError::Mcap(path.to_owned(), e);
    let f = File::create(path).map_err(|e| fail(e.into()))?;
    let mcap = ctx.mcap_writer().create(BufWriter::new(f)).map_err(fail)?;
    describe(&mcap, path, urdf, config_toml, unix_ns)?;
    Ok(mcap)
}

/// The URDF attachment and the metadata records of a new recording.
fn describe(
    mcap: &Recording,
    file: &Path,
    urdf: &str,
    config_toml: &str,
    unix_ns: u64,
) -> Result<(), RecordError> {
    let fail = |e| RecordError::Mcap(file.to_owned(), e);
    mcap.attach(&McapAttachment {
        log_time: unix_ns,
        create_time: unix_ns,
        name: "robot.urdf".into(),
        media_type: "application/xml".into(),
        data: Cow::Borrowed(urdf.as_bytes()),
    })
    .map_err(fail)?;
    mcap.write_metadata(
        "robot_description",
        BTreeMap::from([("urdf".to_owned(), urdf.to_owned())]),
    )
    .map_err(fail)?;
    mcap.write_metadata(
        "hexapod_config",
        BTreeMap::from([("toml".to_owned(), config_toml.to_owned())]),
    )
    .map_err(fail)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_restarted_recorder_takes_the_next_free_name() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("run.mcap");
        assert_eq!(free_path(&p).unwrap(), p);
        std::fs::write(&p, b"x").unwrap();
        assert_eq!(free_path(&p).unwrap(), dir.path().join("run.1.mcap"));
        std::fs::write(dir.path().join("run.1.mcap"), b"x").unwrap();
        assert_eq!(free_path(&p).unwrap(), dir.path().join("run.2.mcap"));
        let bare = dir.path().join("log");
        std::fs::write(&bare, b"x").unwrap();
        assert_eq!(free_path(&bare).unwrap(), dir.path().join("log.1"));
    }
}
