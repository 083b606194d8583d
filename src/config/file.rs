//! Reading the files a cell names (the cell TOML, robot, camera YAML, parts library, gripper,
//! background image, calibration versions): only regular files, and at most a cap of bytes. A robot
//! file at `/dev/zero` once read until memory ran out, and a FIFO named by a posted cell blocked a
//! worker forever; here both are refused with the file named.
//!
//! The path is checked before it is opened (so a device is never opened), opened non-blocking (so a
//! FIFO swapped in meanwhile does not wait for a writer), and the opened handle checked again (so
//! what is read is what was checked); then at most the cap plus one byte is read.

use std::fs::FileType;
use std::io::Read;
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::Path;

/// The most bytes of a text configuration file (cell, robot, camera, parts, gripper): 16 MiB, a
/// thousand times the largest shipped one.
pub const MAX_TEXT_BYTES: u64 = 16 << 20;

/// The most bytes of a reference image (`vision.background`): 64 MiB, an uncompressed 16-bit
/// 5472×3648 frame with room to spare (its pixels are limited by `vision.max_pixels` as well).
pub const MAX_IMAGE_BYTES: u64 = 64 << 20;

/// Why a configuration file was not read; every variant names the file.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ReadError {
    #[error("{file}: {reason}")]
    Io { file: String, reason: String },
    #[error("{file}: not a regular file (a {kind})")]
    NotRegular { file: String, kind: &'static str },
    #[error("{file}: larger than {max_bytes} bytes")]
    TooLarge { file: String, max_bytes: u64 },
    #[error("{file}: not UTF-8 text")]
    NotText { file: String },
}

/// The bytes of the regular file `path`, at most `max_bytes` of them (see the module).
pub fn read_config_file(path: &Path, max_bytes: u64) -> Result<Vec<u8>, ReadError> {
    let file = path.display().to_string();
    let io = |e: std::io::Error| ReadError::Io {
        file: file.clone(),
        reason: e.to_string(),
    };
    regular(&file, std::fs::metadata(path).map_err(io)?.file_type())?;
    let handle = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK | libc::O_NOCTTY)
        .open(path)
        .map_err(io)?;
    let meta = handle.metadata().map_err(io)?;
    regular(&file, meta.file_type())?;
    let too_large = || ReadError::TooLarge {
        file: file.clone(),
        max_bytes,
    };
    if meta.len() > max_bytes {
        return Err(too_large());
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    handle
        .take(max_bytes.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > max_bytes {
        return Err(too_large());
    }
    Ok(bytes)
}

/// [`read_config_file`] as UTF-8 text.
pub fn read_config_text(path: &Path, max_bytes: u64) -> Result<String, ReadError> {
    let bytes = read_config_file(path, max_bytes)?;
    String::from_utf8(bytes).map_err(|_| ReadError::NotText {
        file: path.display().to_string(),
    })
}

/// Refuses anything but a regular file, naming what it is.
fn regular(file: &str, t: FileType) -> Result<(), ReadError> {
    if t.is_file() {
        return Ok(());
    }
    Err(ReadError::NotRegular {
        file: file.to_string(),
        kind: kind_name(t),
    })
}

/// What a file that is not regular is, for messages.
pub fn kind_name(t: FileType) -> &'static str {
    if t.is_dir() {
        "directory"
    } else if t.is_fifo() {
        "FIFO"
    } else if t.is_char_device() {
        "character device"
    } else if t.is_block_device() {
        "block device"
    } else if t.is_socket() {
        "socket"
    } else if t.is_file() {
        "regular file"
    } else {
        "special file"
    }
}
