//! Exclusive advisory locks held for a process's life (`flock(2)`): one learner per run id,
//! one live run per run directory. The kernel drops a lock when the last process holding its
//! open file exits, however it exits, so a crashed run never leaves its lock held.
//!
//! The file names its holders, one pid a line ([`ExclusiveLock::record_holder`] writes the
//! first, [`ExclusiveLock::inherit`] appends the pid of a process that was handed the locked
//! file); a refused taker names the first of them that is alive.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::fd::{AsRawFd, FromRawFd, RawFd};
use std::os::unix::fs::MetadataExt;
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
        /// The holder's pid, as it wrote it into the file (the first live one of those the
        /// file names).
        holder: Option<u32>,
    },
    /// The directory that holds the lock is not trustworthy (owner, mode, a link).
    #[error(transparent)]
    Untrusted(#[from] crate::private_fs::PrivateError),
    /// A descriptor handed to this process is not the locked file it should be.
    #[error("lock {}: inherited descriptor {fd} {why}", .path.display())]
    NotInherited {
        /// The lock file it should refer to.
        path: PathBuf,
        /// The descriptor.
        fd: RawFd,
        /// What is wrong with it.
        why: String,
    },
    /// The lock file could not be opened or locked.
    #[error("lock {}: {source}", .path.display())]
    Io {
        /// The lock file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// The first pid of a lock file's lines that names a live process (else the first pid named).
fn live_holder(text: &str) -> Option<u32> {
    let pids: Vec<u32> = text.lines().filter_map(|l| l.trim().parse().ok()).collect();
    let alive = |pid: u32| {
        let Ok(p) = libc::pid_t::try_from(pid) else {
            return false;
        };
        // SAFETY: kill with signal 0 only checks that the process exists; nothing is sent.
        p > 0
            && (unsafe { libc::kill(p, 0) } == 0
                || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM))
    };
    pids.iter()
        .copied()
        .find(|&p| alive(p))
        .or(pids.first().copied())
}

fn holder_text(pid: Option<u32>) -> String {
    pid.map_or_else(String::new, |p| format!(" (pid {p})"))
}

impl ExclusiveLock {
    /// Take the lock of `path` (created owner-only if missing; never through a symlink)
    /// without waiting, and write this process's pid into it.
    pub fn acquire(path: &Path) -> Result<Self, LockError> {
        let mut lock = Self::try_lock(path)?;
        lock.record_holder()?;
        Ok(lock)
    }

    /// Whether a live process holds the lock at `path`: `Some`, with the pid the file names if
    /// it names one. Asks without creating the file or keeping the lock (a missing file is no
    /// holder).
    pub fn holder(path: &Path) -> Option<Option<u32>> {
        if !path.is_file() {
            return None;
        }
        match Self::try_lock(path) {
            Err(LockError::Held { holder, .. }) => Some(holder),
            _ => None,
        }
    }

    /// Take the lock of `path` (created owner-only if missing; never through a symlink)
    /// without waiting, leaving the file's content as it is (see [`Self::record_holder`]): a
    /// taker that may find it has nothing to do changes no byte.
    pub fn try_lock(path: &Path) -> Result<Self, LockError> {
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
                    holder: live_holder(&text),
                });
            }
            return Err(io(e));
        }
        Ok(ExclusiveLock {
            _file: file,
            path: path.to_path_buf(),
        })
    }

    /// Make this process the file's only named holder (its pid replaces what was there).
    pub fn record_holder(&mut self) -> Result<(), LockError> {
        let pid = std::process::id();
        let file = &mut self._file;
        file.set_len(0)
            .and_then(|()| file.seek(SeekFrom::Start(0)))
            .and_then(|_| writeln!(file, "{pid}"))
            .map_err(|source| LockError::Io {
                path: self.path.clone(),
                source,
            })
    }

    /// The lock of `path` that this process was handed as descriptor `fd` (inherited across
    /// exec from the process that took it): checked to be that very file (device and inode of
    /// `path`, not followed through a symlink) and held through it (`flock` on the inherited
    /// open file succeeds at once: a lock belongs to the open file, so the taker's lock is
    /// this process's too, while any other open of the locked file would be refused). The
    /// descriptor is closed on exec from now on, and this process's pid is added to the
    /// holders the file names.
    pub fn inherit(fd: RawFd, path: &Path) -> Result<Self, LockError> {
        let not = |why: &str| LockError::NotInherited {
            path: path.to_path_buf(),
            fd,
            why: why.to_owned(),
        };
        // SAFETY: fcntl(F_GETFD) only queries the descriptor table; a closed fd gives -1.
        if fd < 0 || unsafe { libc::fcntl(fd, libc::F_GETFD) } == -1 {
            return Err(not("is not open"));
        }
        // SAFETY: the descriptor is open (checked above) and was handed to this process for
        // this lock alone (`--run-dir-lock-fd`), so nothing else in the process owns or closes
        // it; from here on the File owns it.
        let mut file = unsafe { File::from_raw_fd(fd) };
        let io = |source| LockError::Io {
            path: path.to_path_buf(),
            source,
        };
        let on_disk = std::fs::symlink_metadata(path).map_err(io)?;
        let held = file.metadata().map_err(io)?;
        if (held.dev(), held.ino()) != (on_disk.dev(), on_disk.ino()) {
            return Err(not("refers to another file"));
        }
        // SAFETY: fcntl and flock on the descriptor the File above owns.
        unsafe {
            if libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC) == -1 {
                return Err(io(std::io::Error::last_os_error()));
            }
            if libc::flock(fd, libc::LOCK_EX | libc::LOCK_NB) != 0 {
                return Err(not("does not hold the lock (another open file of it does)"));
            }
        }
        let pid = std::process::id();
        file.seek(SeekFrom::End(0))
            .and_then(|_| writeln!(file, "{pid}"))
            .map_err(io)?;
        Ok(ExclusiveLock {
            _file: file,
            path: path.to_path_buf(),
        })
    }

    /// The descriptor of the locked file, to hand to a child process that is to share the lock
    /// (made inheritable in the child only, between fork and exec).
    pub fn raw_fd(&self) -> RawFd {
        self._file.as_raw_fd()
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

    #[test]
    fn an_inherited_descriptor_must_be_the_held_lock_file() {
        let dir = std::env::temp_dir().join(format!("qg-inherit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("run.lock");
        let other = dir.join("other.lock");
        let lock = ExclusiveLock::try_lock(&path).unwrap();
        let mut other_lock = ExclusiveLock::acquire(&other).unwrap();
        // Another file's descriptor is refused by dev+ino.
        // SAFETY (test): dup of an open descriptor; the duplicate is handed to inherit.
        let dup = unsafe { libc::dup(other_lock.raw_fd()) };
        match ExclusiveLock::inherit(dup, &path) {
            Err(LockError::NotInherited { why, .. }) => assert!(why.contains("another file")),
            e => panic!("expected NotInherited, got {e:?}"),
        }
        // A second open of the locked file (not the holder's open file) holds nothing.
        let fresh = File::open(&path).unwrap();
        let fd = std::os::fd::IntoRawFd::into_raw_fd(fresh);
        match ExclusiveLock::inherit(fd, &path) {
            Err(LockError::NotInherited { why, .. }) => assert!(why.contains("does not hold")),
            e => panic!("expected NotInherited, got {e:?}"),
        }
        assert!(matches!(
            ExclusiveLock::inherit(9999, &path),
            Err(LockError::NotInherited { .. })
        ));
        // The holder's own open file (a dup shares it) is accepted and adds its pid.
        // SAFETY (test): dup of the lock's open descriptor.
        let shared = unsafe { libc::dup(lock.raw_fd()) };
        let inherited = ExclusiveLock::inherit(shared, &path).expect("the held open file");
        drop(lock);
        // Still held through the inherited descriptor.
        match ExclusiveLock::try_lock(&path) {
            Err(LockError::Held { holder, .. }) => assert_eq!(holder, Some(std::process::id())),
            e => panic!("expected Held, got {e:?}"),
        }
        drop(inherited);
        other_lock.record_holder().unwrap();
        drop(other_lock);
        ExclusiveLock::try_lock(&path).expect("free once every descriptor is closed");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_first_live_holder_is_named() {
        // pid 0 and an impossible pid are never alive; this process is.
        let me = std::process::id();
        assert_eq!(live_holder(&format!("0\n{me}\n")), Some(me));
        assert_eq!(live_holder(&format!("{me}\n4194305\n")), Some(me));
        assert_eq!(live_holder("4194305\n"), Some(4_194_305));
        assert_eq!(live_holder("junk\n"), None);
    }
}
