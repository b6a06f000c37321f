//! Reading a scenario (or any input) file: at most a stated number of bytes, whatever the file
//! system says its length is, and UTF-8 checked with the byte offset, line and column of the
//! first invalid byte. Shared by every path a scenario is read from (and open to the study
//! file's loader).

use std::io::Read;
use std::path::Path;

use super::diagnostics::line_col;

/// Why a file could not be read as text.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ReadError {
    /// The OS refused to open or read it.
    #[error("{reason}")]
    Io {
        /// OS message.
        reason: String,
    },
    /// It holds more than `limit` bytes (found by reading `limit + 1` of them, so a device
    /// such as `/dev/zero` or a pipe that reports no length cannot make the read unbounded).
    #[error("holds more than {limit} bytes; larger files are refused, read no further ({what})")]
    TooLarge {
        /// The limit, bytes.
        limit: u64,
        /// Where the limit is set (`limits::MAX_FILE_BYTES`).
        what: &'static str,
    },
    /// It is not UTF-8.
    #[error(
        "is not UTF-8 text: invalid byte 0x{byte:02x} at byte offset {offset} (line {line}, column {column})"
    )]
    NotUtf8 {
        /// The first invalid byte.
        byte: u8,
        /// Its offset from the start of the file.
        offset: usize,
        /// 1-based line of the offset.
        line: usize,
        /// 1-based column (in characters) of the offset.
        column: usize,
    },
}

/// Reads `path` as UTF-8 text of at most [`super::limits::MAX_FILE_BYTES`] bytes.
pub fn read_limited(path: &Path) -> Result<String, ReadError> {
    read_limited_to(
        path,
        super::limits::MAX_FILE_BYTES,
        "limits::MAX_FILE_BYTES",
    )
}

/// Reads `path` as UTF-8 text of at most `limit` bytes (`what` names the limit in the
/// message): never more than `limit + 1` bytes are read, whatever the file reports.
pub fn read_limited_to(path: &Path, limit: u64, what: &'static str) -> Result<String, ReadError> {
    let io = |e: std::io::Error| ReadError::Io {
        reason: e.to_string(),
    };
    let file = std::fs::File::open(path).map_err(io)?;
    // a reported length only sizes the buffer (capped), it is never trusted as the bound
    let hint = file
        .metadata()
        .map_or(0, |m| m.len())
        .min(limit.saturating_add(1));
    let mut bytes = Vec::with_capacity(usize::try_from(hint).unwrap_or(0));
    file.take(limit.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > limit {
        return Err(ReadError::TooLarge { limit, what });
    }
    decode_utf8(bytes)
}

/// `bytes` as text, or where the first invalid byte is.
pub fn decode_utf8(bytes: Vec<u8>) -> Result<String, ReadError> {
    String::from_utf8(bytes).map_err(|e| {
        let offset = e.utf8_error().valid_up_to();
        let valid = std::str::from_utf8(&e.as_bytes()[..offset]).unwrap_or_default();
        let (line, column) = line_col(valid, valid.len());
        ReadError::NotUtf8 {
            byte: e.as_bytes()[offset],
            offset,
            line,
            column,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_device_without_a_length_is_read_only_to_the_limit() {
        let e = read_limited_to(Path::new("/dev/zero"), 1000, "test").expect_err("endless");
        assert_eq!(
            e,
            ReadError::TooLarge {
                limit: 1000,
                what: "test"
            }
        );
    }

    #[test]
    fn invalid_utf8_is_placed() {
        let e = decode_utf8(b"ab\ncd\xffe".to_vec()).expect_err("invalid");
        assert_eq!(
            e,
            ReadError::NotUtf8 {
                byte: 0xff,
                offset: 5,
                line: 2,
                column: 3
            }
        );
    }
}
