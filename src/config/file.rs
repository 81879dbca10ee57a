//! Reading a configuration file: only a regular file, and only up to [`MAX_CONFIG_BYTES`], so
//! that `--config /dev/zero`, a FIFO or a huge file cannot hang the daemon or fill its memory.

use std::io::Read;
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::Path;

use super::error::ConfigError;

/// Largest configuration file read. The shipped one is about 14 KiB; [`super::MAX_PAIRS`]
/// fully written-out pairs with their comments fit many times over. The same bound as a
/// capture header ([`crate::capture::MAX_HEADER_BYTES`]), which carries a configuration too.
pub const MAX_CONFIG_BYTES: u64 = crate::capture::MAX_HEADER_BYTES as u64;

/// The text of the configuration file at `path`, or why it is refused (no line: the file as a
/// whole is wrong).
pub fn read(path: &Path, origin: &str) -> Result<String, ConfigError> {
    let refuse = |m: String| ConfigError::single(origin, None, m);
    // O_NONBLOCK: opening a FIFO must not wait for a writer; it is refused below anyway.
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(|e| refuse(format!("cannot read: {e}")))?;
    let meta = file
        .metadata()
        .map_err(|e| refuse(format!("cannot read: {e}")))?;
    let ft = meta.file_type();
    if !ft.is_file() {
        let what = if ft.is_dir() {
            "a directory"
        } else if ft.is_fifo() {
            "a FIFO"
        } else if ft.is_char_device() || ft.is_block_device() {
            "a device"
        } else if ft.is_socket() {
            "a socket"
        } else {
            "not a regular file"
        };
        return Err(refuse(format!(
            "is {what}: a configuration must be a regular file"
        )));
    }
    if meta.len() > MAX_CONFIG_BYTES {
        return Err(refuse(too_long(meta.len())));
    }
    let mut text = Vec::new();
    // The file may grow after the check: never read past the bound.
    (&file)
        .take(MAX_CONFIG_BYTES + 1)
        .read_to_end(&mut text)
        .map_err(|e| refuse(format!("cannot read: {e}")))?;
    if text.len() as u64 > MAX_CONFIG_BYTES {
        return Err(refuse(too_long(text.len() as u64)));
    }
    String::from_utf8(text).map_err(|e| {
        let (line, _) = super::locate::line_col(
            &String::from_utf8_lossy(&e.as_bytes()[..e.utf8_error().valid_up_to()]),
            usize::MAX,
        );
        ConfigError::single(origin, Some(line), "is not valid UTF-8 text".into())
    })
}

fn too_long(len: u64) -> String {
    format!("is {len} bytes, more than the {MAX_CONFIG_BYTES} a configuration may have")
}
