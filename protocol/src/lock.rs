//! Exclusive advisory locks held for a process's life (`flock(2)`): one learner per run id.
//! The kernel drops a lock when its holder exits, however it exits, so a crashed learner never
//! leaves its run locked.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::fd::AsRawFd;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

/// A held lock; dropping it (or the process ending) releases it.
#[derive(Debug)]
pub struct ExclusiveLock {
    _file: File,
    path: PathBuf,
}

/// Why a lock could not be taken.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another live process holds it.
    #[error("{} is held by another live process{}", .path.display(), holder_text(*.holder))]
    Held {
        /// The lock file.
        path: PathBuf,
        /// The holder's pid, as it wrote it into the file.
        holder: Option<u32>,
    },
    /// The directory that holds the lock is not trustworthy (owner, mode, a link).
    #[error(transparent)]
    Untrusted(#[from] crate::private_fs::PrivateError),
    /// The lock file could not be opened or locked.
    #[error("lock {}: {source}", .path.display())]
    Io {
        /// The lock file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

fn holder_text(pid: Option<u32>) -> String {
    pid.map_or_else(String::new, |p| format!(" (pid {p})"))
}

impl ExclusiveLock {
    /// Take the lock of `path` (created owner-only if missing; never through a symlink)
    /// without waiting, and write this process's pid into it.
    pub fn acquire(path: &Path) -> Result<Self, LockError> {
        let io = |source| LockError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
            .open(path)
            .map_err(io)?;
        // SAFETY: flock on a file descriptor this function owns; no memory is shared.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let e = std::io::Error::last_os_error();
            if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
                let mut text = String::new();
                let _ = file.read_to_string(&mut text);
                return Err(LockError::Held {
                    path: path.to_path_buf(),
                    holder: text.trim().parse().ok(),
                });
            }
            return Err(io(e));
        }
        let pid = std::process::id();
        file.set_len(0)
            .and_then(|()| file.seek(SeekFrom::Start(0)))
            .and_then(|_| writeln!(file, "{pid}"))
            .map_err(io)?;
        Ok(ExclusiveLock {
            _file: file,
            path: path.to_path_buf(),
        })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_until_the_first_lets_go() {
        let dir = std::env::temp_dir().join(format!("qg-lock-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("learner.lock");
        let first = ExclusiveLock::acquire(&path).expect("a free lock is taken");
        // flock locks belong to the open file: a second open, even in this process, is refused.
        match ExclusiveLock::acquire(&path) {
            Err(LockError::Held { holder, .. }) => assert_eq!(holder, Some(std::process::id())),
            other => panic!("expected Held, got {other:?}"),
        }
        let e = ExclusiveLock::acquire(&path).unwrap_err().to_string();
        assert!(
            e.contains("held by another live process") && e.contains("pid"),
            "{e}"
        );
        drop(first);
        let again = ExclusiveLock::acquire(&path).expect("released on drop");
        drop(again);
        // Never through a symlink.
        let link = dir.join("link.lock");
        std::os::unix::fs::symlink(&path, &link).unwrap();
        assert!(matches!(
            ExclusiveLock::acquire(&link),
            Err(LockError::Io { .. })
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
