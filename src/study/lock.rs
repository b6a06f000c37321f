//! One writer per study folder: `study.lock` in the folder, held with an exclusive advisory lock
//! ([`std::fs::File::try_lock`]) for as long as a study or a merge writes there.
//!
//! The operating system releases the lock when its process ends, however it ends (a kill, a
//! crash, a power loss), so a lock is never stale: a later `--resume` takes it again. The file
//! itself stays (it holds the pid of the last holder, for the message of a refused second
//! writer); removing it while another process waits on it would let two writers in.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::Write as _;
use std::path::Path;

use super::StudyError;

/// Name of the lock file in a study folder.
pub const LOCK_FILE: &str = "study.lock";

/// A held lock; dropping it (or the process ending) releases it.
#[derive(Debug)]
pub struct FolderLock {
    _file: File,
}

impl FolderLock {
    /// Takes the lock of `dir` (which exists), or refuses: another process holds it. `what`
    /// names the command in the message (`--out`, `merge`).
    pub fn acquire(dir: &Path, what: &str) -> Result<Self, StudyError> {
        let path = dir.join(LOCK_FILE);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| StudyError::output(&path, e))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let holder = super::read_limited(&path, 4096)
                    .ok()
                    .map(|t| t.trim().to_string())
                    .filter(|t| !t.is_empty())
                    .unwrap_or_else(|| "pid unknown".into());
                return Err(StudyError::Refused(format!(
                    "{what} {}: another flotilla process ({holder}) is writing into this folder now; wait for it to end, or choose another folder",
                    dir.display()
                )));
            }
            Err(TryLockError::Error(e)) => {
                return Err(StudyError::output(
                    &path,
                    format!("cannot lock the folder for this study: {e}"),
                ));
            }
        }
        // the pid of the holder, for the message of a second writer
        let _ = file.set_len(0);
        let _ = writeln!(file, "pid {}", std::process::id());
        Ok(Self { _file: file })
    }
}

/// The refusal for a folder whose lock another process holds now (`None` when the folder has
/// no lock file or nobody holds it). Creates nothing.
pub fn held_elsewhere(dir: &Path, what: &str) -> Option<StudyError> {
    let path = dir.join(LOCK_FILE);
    let file = OpenOptions::new().read(true).open(&path).ok()?;
    match file.try_lock() {
        Err(TryLockError::WouldBlock) => {
            let holder = super::read_limited(&path, 4096)
                .ok()
                .map(|t| t.trim().to_string())
                .filter(|t| !t.is_empty())
                .unwrap_or_else(|| "pid unknown".into());
            Some(StudyError::Refused(format!(
                "{what} {}: another flotilla process ({holder}) is writing into this folder now; wait for it to end, or choose another folder",
                dir.display()
            )))
        }
        _ => None,
    }
}

/// Does `dir` hold anything but a lock file?
pub fn holds_anything(dir: &Path) -> bool {
    std::fs::read_dir(dir)
        .map(|d| d.flatten().any(|e| e.file_name() != LOCK_FILE))
        .unwrap_or(false)
}
