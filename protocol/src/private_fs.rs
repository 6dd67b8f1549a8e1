//! Owner-only directories and files: made 0700 / 0600, verified before use, never opened
//! through a symbolic link, replaced atomically (or, for a record rewritten many times a second,
//! rewritten in place by its owner: [`open_private_rw`]).
//!
//! Everything of a run that other users must not read or replace (the run roots, the session
//! token, the domain secret, the actors' sampler positions and resume states, the lock files)
//! goes through these functions.

use std::ffi::OsStr;
use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt};
use std::path::{Path, PathBuf};

/// Why a directory or file is not trustworthy, or could not be made or read.
#[derive(Debug, thiserror::Error)]
pub enum PrivateError {
    /// The path is a symbolic link (another user may have planted it).
    #[error("{}: is a symbolic link; refusing to follow it", .0.display())]
    Symlink(PathBuf),
    /// The path is not of the expected kind (a directory, a regular file).
    #[error("{}: not a {expected}", .path.display())]
    WrongKind {
        /// The path.
        path: PathBuf,
        /// What it should be.
        expected: &'static str,
    },
    /// Another user owns it.
    #[error(
        "{}: owned by uid {owner}, not by this user (uid {me}); another user may have made it — \
         remove it, or set QUADGAIN_RUNTIME_DIR to a directory of your own",
        .path.display()
    )]
    NotOwned {
        /// The path.
        path: PathBuf,
        /// Its owner.
        owner: u32,
        /// The effective user.
        me: u32,
    },
    /// Others may read, write or enter it.
    #[error(
        "{}: mode {mode:03o} lets other users read or replace what is in it; it must be \
         owner-only (chmod {want:o} {})",
        .path.display(), .path.display()
    )]
    TooOpen {
        /// The path.
        path: PathBuf,
        /// Its permission bits.
        mode: u32,
        /// The mode it must have.
        want: u32,
    },
    /// Its parent lets other users rename or replace it.
    #[error(
        "{}: its directory {} is writable by other users and not sticky, so they could swap \
         it; use a runtime directory under a safe parent (QUADGAIN_RUNTIME_DIR)",
        .path.display(), .parent.display()
    )]
    UnsafeParent {
        /// The path.
        path: PathBuf,
        /// Its parent directory.
        parent: PathBuf,
    },
    /// An operating-system call failed.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

fn io_at(path: &Path) -> impl FnOnce(std::io::Error) -> PrivateError + '_ {
    move |source| PrivateError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The effective user id of this process.
pub fn effective_uid() -> u32 {
    // SAFETY: geteuid(2) has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// Check `meta` (from `lstat` of `path`) is `kind`, owned by the effective user and not open
/// to group or others.
fn verify(path: &Path, meta: &std::fs::Metadata, dir: bool) -> Result<(), PrivateError> {
    if meta.file_type().is_symlink() {
        return Err(PrivateError::Symlink(path.to_path_buf()));
    }
    let (ok, expected, want) = if dir {
        (meta.is_dir(), "directory", 0o700)
    } else {
        (meta.file_type().is_file(), "regular file", 0o600)
    };
    if !ok {
        return Err(PrivateError::WrongKind {
            path: path.to_path_buf(),
            expected,
        });
    }
    let me = effective_uid();
    if meta.uid() != me {
        return Err(PrivateError::NotOwned {
            path: path.to_path_buf(),
            owner: meta.uid(),
            me,
        });
    }
    if meta.mode() & 0o077 != 0 {
        return Err(PrivateError::TooOpen {
            path: path.to_path_buf(),
            mode: meta.mode() & 0o777,
            want,
        });
    }
    Ok(())
}

/// Make `dir` (mode 0700) if it does not exist — its parent must — and verify it: a directory,
/// not a symbolic link, owned by the effective user, mode not wider than 0700, in a parent
/// that others cannot rename it out of (not writable by others, or sticky like `/tmp`).
/// Never widens or narrows an existing directory: one that fails is refused, naming why.
pub fn ensure_private_dir(dir: &Path) -> Result<(), PrivateError> {
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(io_at(dir)(e)),
    }
    let meta = std::fs::symlink_metadata(dir).map_err(io_at(dir))?;
    verify(dir, &meta, true)?;
    if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
        let pm = std::fs::metadata(parent).map_err(io_at(parent))?;
        let others_write = pm.mode() & 0o022 != 0;
        let sticky = pm.mode() & 0o1000 != 0;
        let ours_or_root = pm.uid() == effective_uid() || pm.uid() == 0;
        if !ours_or_root || (others_write && !sticky) {
            return Err(PrivateError::UnsafeParent {
                path: dir.to_path_buf(),
                parent: parent.to_path_buf(),
            });
        }
    }
    Ok(())
}

/// Verify an existing directory as [`ensure_private_dir`] does, without making it; `Ok(false)`
/// when it does not exist.
pub fn private_dir_exists(dir: &Path) -> Result<bool, PrivateError> {
    match std::fs::symlink_metadata(dir) {
        Ok(meta) => verify(dir, &meta, true).map(|()| true),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(false),
        Err(e) => Err(io_at(dir)(e)),
    }
}

/// Open the existing file `path` for reading, never through a symbolic link, and verify the
/// opened file: regular, owned by the effective user, mode not wider than 0600.
pub fn open_private(path: &Path) -> Result<File, PrivateError> {
    verified_open(
        path,
        OpenOptions::new()
            .read(true)
            .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC | libc::O_NONBLOCK),
    )
}

/// Open `path` for reading and rewriting in place, creating it owner-only (0600) if missing,
/// never through a symbolic link, and verify the opened file as [`open_private`] does. For a
/// record its one writer replaces many times a second (an actor's sampler position after every
/// fragment), where [`write_private`]'s rename per write costs a flush of the file's data on
/// ext4 (its replace-by-rename heuristic). A rewrite is not atomic for a concurrent reader, so
/// such a record carries its own check (a CRC) and a reader drops a torn one.
pub fn open_private_rw(path: &Path) -> Result<File, PrivateError> {
    verified_open(
        path,
        OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC),
    )
}

/// `options.open(path)`, a link at `path` reported as [`PrivateError::Symlink`], then the
/// opened file verified: regular, owned by the effective user, mode not wider than 0600.
fn verified_open(path: &Path, options: &OpenOptions) -> Result<File, PrivateError> {
    let file = options.open(path).map_err(|e| {
        if e.raw_os_error() == Some(libc::ELOOP) {
            PrivateError::Symlink(path.to_path_buf())
        } else {
            io_at(path)(e)
        }
    })?;
    let meta = file.metadata().map_err(io_at(path))?;
    verify(path, &meta, false)?;
    Ok(file)
}

/// The bytes of the owner-only file `path` ([`open_private`]).
pub fn read_private(path: &Path) -> Result<Vec<u8>, PrivateError> {
    let mut bytes = Vec::new();
    open_private(path)?
        .read_to_end(&mut bytes)
        .map_err(io_at(path))?;
    Ok(bytes)
}

/// A fresh temporary name beside `path` (`.<name>.tmp-<pid>-<random>`), so two writers never
/// share one and no planted name is ever reused.
fn temp_beside(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .unwrap_or(OsStr::new("file"))
        .to_string_lossy();
    let salt = getrandom::u32().unwrap_or(0);
    path.with_file_name(format!(".{name}.tmp-{}-{salt:08x}", std::process::id()))
}

/// The name of the file a temporary file of [`write_private`] (or [`create_private`]) was
/// for — `X` for `.X.tmp-<pid>-<random>` — or `None` for any other name: a writer killed
/// before its rename leaves one, and whoever removes `X` removes it too.
pub fn temp_file_target(name: &str) -> Option<&str> {
    let (target, _) = name.strip_prefix('.')?.rsplit_once(".tmp-")?;
    (!target.is_empty()).then_some(target)
}

/// Write `bytes` to a new owner-only temporary file beside `path` (created exclusively, so
/// never through a planted symlink), optionally fsync it, and let `install` move it into place.
fn write_temp(
    path: &Path,
    bytes: &[u8],
    durable: bool,
    install: impl FnOnce(&Path) -> std::io::Result<()>,
) -> Result<(), PrivateError> {
    let tmp = temp_beside(path);
    let write = || -> std::io::Result<()> {
        let mut f = OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
            .open(&tmp)?;
        f.write_all(bytes)?;
        if durable {
            f.sync_all()?;
        }
        install(&tmp)
    };
    let result = write();
    let _ = std::fs::remove_file(&tmp);
    result.map_err(io_at(path))?;
    if durable && let Some(dir) = path.parent() {
        File::open(dir)
            .and_then(|d| d.sync_all())
            .map_err(io_at(dir))?;
    }
    Ok(())
}

/// Replace `path` atomically with an owner-only (0600) file holding `bytes`: readers see the
/// old or the new content, never a part; a symbolic link planted at `path` is replaced, not
/// followed. With `durable` the file and its directory are fsynced (survives a power cut).
pub fn write_private(path: &Path, bytes: &[u8], durable: bool) -> Result<(), PrivateError> {
    write_temp(path, bytes, durable, |tmp| std::fs::rename(tmp, path))
}

/// Create `path` as an owner-only file holding `bytes` unless it exists (atomically: two
/// processes racing get one file, whole). Returns whether this call made it.
pub fn create_private(path: &Path, bytes: &[u8]) -> Result<bool, PrivateError> {
    let mut made = false;
    let result = write_temp(path, bytes, true, |tmp| {
        match std::fs::hard_link(tmp, path) {
            Ok(()) => made = true,
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
            Err(e) => return Err(e),
        }
        Ok(())
    });
    result.map(|()| made)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("qg-private-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_private_dir_is_made_0700_and_a_wider_or_linked_one_is_refused() {
        let d = scratch("dir");
        ensure_private_dir(&d).unwrap();
        let mode = std::fs::metadata(&d).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o700);
        assert!(private_dir_exists(&d).unwrap());
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = ensure_private_dir(&d).unwrap_err();
        assert!(
            matches!(e, PrivateError::TooOpen { mode: 0o777, .. }),
            "{e}"
        );
        assert!(e.to_string().contains("mode 777"), "{e}");
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o700)).unwrap();
        let link = d.with_extension("link");
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink(&d, &link).unwrap();
        let e = ensure_private_dir(&link).unwrap_err();
        assert!(matches!(e, PrivateError::Symlink(_)), "{e}");
        assert!(e.to_string().contains("symbolic link"), "{e}");
        let file = d.join("f");
        std::fs::write(&file, "x").unwrap();
        let e = ensure_private_dir(&file).unwrap_err();
        assert!(matches!(e, PrivateError::WrongKind { .. }), "{e}");
        std::fs::remove_file(&link).unwrap();
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_dir_in_a_world_writable_non_sticky_parent_is_refused() {
        let parent = scratch("parent");
        std::fs::create_dir(&parent).unwrap();
        std::fs::set_permissions(&parent, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = ensure_private_dir(&parent.join("root")).unwrap_err();
        assert!(matches!(e, PrivateError::UnsafeParent { .. }), "{e}");
        std::fs::set_permissions(&parent, std::fs::Permissions::from_mode(0o1777)).unwrap();
        ensure_private_dir(&parent.join("root")).expect("a sticky parent like /tmp is safe");
        std::fs::remove_dir_all(&parent).unwrap();
    }

    #[test]
    fn private_files_replace_planted_links_and_refuse_foreign_ones() {
        let d = scratch("files");
        ensure_private_dir(&d).unwrap();
        let victim = d.join("victim");
        std::fs::write(&victim, "precious").unwrap();
        let path = d.join("token");
        std::os::unix::fs::symlink(&victim, &path).unwrap();
        // Reading through the planted link is refused ...
        let e = read_private(&path).unwrap_err();
        assert!(matches!(e, PrivateError::Symlink(_)), "{e}");
        // ... and writing replaces the link instead of writing through it.
        write_private(&path, b"new", false).unwrap();
        assert_eq!(std::fs::read(&victim).unwrap(), b"precious");
        assert_eq!(read_private(&path).unwrap(), b"new");
        let meta = std::fs::symlink_metadata(&path).unwrap();
        assert!(meta.is_file() && meta.mode() & 0o777 == 0o600);
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = read_private(&path).unwrap_err();
        assert!(matches!(e, PrivateError::TooOpen { .. }), "{e}");
        // create_private keeps what exists, whole.
        let s = d.join("secret");
        assert!(create_private(&s, b"one").unwrap());
        assert!(!create_private(&s, b"two").unwrap());
        assert_eq!(read_private(&s).unwrap(), b"one");
        // No temporary file is left behind.
        let names: Vec<String> = std::fs::read_dir(&d)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        assert!(names.iter().all(|n| !n.contains(".tmp-")), "{names:?}");
        let tmp = temp_beside(Path::new("/r/actor-3.sampler"));
        let tmp_name = tmp.file_name().unwrap().to_string_lossy().into_owned();
        assert_eq!(temp_file_target(&tmp_name), Some("actor-3.sampler"));
        for other in ["actor-3.sampler", ".tmp-1-2", "x.tmp-1", ".hidden"] {
            assert_eq!(temp_file_target(other), None, "{other}");
        }
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_file_rewritten_in_place_is_made_owner_only_and_never_opened_through_a_link() {
        use std::os::unix::fs::FileExt;
        let d = scratch("rw");
        ensure_private_dir(&d).unwrap();
        let path = d.join("record");
        let f = open_private_rw(&path).unwrap();
        f.write_all_at(b"first", 0).unwrap();
        let meta = std::fs::symlink_metadata(&path).unwrap();
        assert!(meta.is_file() && meta.mode() & 0o777 == 0o600);
        // Opened again, it keeps what it holds, and a rewrite lands in place.
        let g = open_private_rw(&path).unwrap();
        g.write_all_at(b"F", 0).unwrap();
        assert_eq!(read_private(&path).unwrap(), b"First");
        // A link planted at the path is refused, and its target is left alone.
        let victim = d.join("victim");
        std::fs::write(&victim, "precious").unwrap();
        let link = d.join("planted");
        std::os::unix::fs::symlink(&victim, &link).unwrap();
        let e = open_private_rw(&link).unwrap_err();
        assert!(matches!(e, PrivateError::Symlink(_)), "{e}");
        assert_eq!(std::fs::read(&victim).unwrap(), b"precious");
        // So is a file others may read.
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = open_private_rw(&path).unwrap_err();
        assert!(matches!(e, PrivateError::TooOpen { .. }), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
