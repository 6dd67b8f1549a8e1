//! Where one user's runs live: a runtime directory of their own, verified owner-only, holding
//! the run roots and the secret that makes the runs' shared-memory names unpredictable.
//!
//! The directory is, in this order of choice:
//! 1. `$QUADGAIN_RUNTIME_DIR` if set (absolute; for a host where `/tmp` is not usable);
//! 2. `$XDG_RUNTIME_DIR/quadgain` if `XDG_RUNTIME_DIR` is set and absolute (the login
//!    session's private directory, `/run/user/<uid>`);
//! 3. `/tmp/quadgain-<effective uid>`.
//!
//! Every process of a run (learner, actors, evaluator, launcher) resolves it the same way from
//! the same environment; the launcher passes its environment to its children. Whichever it is,
//! it is made 0700 if missing and otherwise used only when it passes
//! [`crate::private_fs::ensure_private_dir`]; a directory another user made first (to plant
//! links, or to deny the run) is refused, naming the path and the problem.

use std::path::{Path, PathBuf};

use crate::private_fs::{PrivateError, create_private, ensure_private_dir, read_private};

/// The environment variable that names a runtime directory explicitly.
pub const RUNTIME_DIR_ENV: &str = "QUADGAIN_RUNTIME_DIR";
/// File name of the runtime directory's secret (32 hex digits, 128 bits from the OS).
pub const SECRET_FILE: &str = "domain.secret";
/// Longest runtime directory path: a run's iceoryx2 socket paths under it must stay within
/// the 108 bytes of a Unix socket address.
pub const MAX_RUNTIME_DIR_LEN: usize = 40;

/// Why the runtime directory cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeDirError {
    /// It exists but is not trustworthy, or cannot be made.
    #[error("runtime directory: {0}")]
    Untrusted(#[from] PrivateError),
    /// The chosen path is relative or too long for the run's socket paths.
    #[error(
        "runtime directory {path:?} (from {source_var}) must be an absolute path of at most \
         {MAX_RUNTIME_DIR_LEN} bytes (its runs' Unix socket paths must fit 108 bytes)"
    )]
    BadPath {
        /// The path.
        path: String,
        /// Where it came from.
        source_var: &'static str,
    },
    /// The secret file is there but not 32 hex digits.
    #[error("{}: not 32 hex digits of a domain secret; remove it (no run of yours may be live)", .0.display())]
    BadSecret(PathBuf),
    /// The OS random generator failed.
    #[error("getrandom: {0}")]
    Random(String),
}

/// The runtime directory's path as the environment chooses it (not yet checked).
fn chosen_path() -> Result<PathBuf, RuntimeDirError> {
    let (path, source_var) = if let Some(p) = std::env::var_os(RUNTIME_DIR_ENV) {
        (PathBuf::from(p), RUNTIME_DIR_ENV)
    } else if let Some(x) = std::env::var_os("XDG_RUNTIME_DIR").filter(|x| !x.is_empty()) {
        (PathBuf::from(x).join("quadgain"), "XDG_RUNTIME_DIR")
    } else {
        let uid = crate::private_fs::effective_uid();
        (PathBuf::from(format!("/tmp/quadgain-{uid}")), "the default")
    };
    if !path.is_absolute() || path.as_os_str().len() > MAX_RUNTIME_DIR_LEN {
        return Err(RuntimeDirError::BadPath {
            path: path.display().to_string(),
            source_var,
        });
    }
    Ok(path)
}

/// The verified runtime directory of this user (made 0700 if missing).
pub fn runtime_dir() -> Result<PathBuf, RuntimeDirError> {
    let path = chosen_path()?;
    ensure_private_dir(&path)?;
    Ok(path)
}

/// The runtime directory's path without making or checking it (for messages and sweeps that
/// must not create it).
pub fn runtime_dir_path() -> Result<PathBuf, RuntimeDirError> {
    chosen_path()
}

/// The 128-bit secret of the runtime directory `dir`, made from the OS generator the first
/// time any process of this user needs it and kept owner-only in `dir/domain.secret`.
pub fn domain_secret(dir: &Path) -> Result<[u64; 2], RuntimeDirError> {
    let path = dir.join(SECRET_FILE);
    let parse = |bytes: &[u8]| -> Option<[u64; 2]> {
        let t = std::str::from_utf8(bytes).ok()?.trim();
        if t.len() != 32 || !t.bytes().all(|b| b.is_ascii_hexdigit()) {
            return None;
        }
        Some([
            u64::from_str_radix(&t[..16], 16).ok()?,
            u64::from_str_radix(&t[16..], 16).ok()?,
        ])
    };
    match read_private(&path) {
        Ok(bytes) => return parse(&bytes).ok_or(RuntimeDirError::BadSecret(path)),
        Err(PrivateError::Io { source, .. }) if source.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(e.into()),
    }
    let mut fresh = [0u8; 16];
    getrandom::fill(&mut fresh).map_err(|e| RuntimeDirError::Random(e.to_string()))?;
    let hex: String = fresh.iter().map(|b| format!("{b:02x}")).collect();
    // Two processes racing: one file wins whole, both read it.
    create_private(&path, format!("{hex}\n").as_bytes())?;
    let bytes = read_private(&path)?;
    parse(&bytes).ok_or(RuntimeDirError::BadSecret(path))
}

/// The 48 bits that name run key `key`'s shared-memory files under `secret`: SipHash-2-4, a
/// keyed pseudo-random function, so another user who sees the names of some runs in
/// `/dev/shm` can predict no other run's.
pub fn shm_name_bits(secret: [u64; 2], key: u64) -> u64 {
    use core::hash::Hasher;
    let mut h = siphasher::sip::SipHasher24::new_with_keys(secret[0], secret[1]);
    h.write_u64(key);
    h.finish() >> 16
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_secret_is_made_once_and_keeps_names_unpredictable() {
        let dir = std::env::temp_dir().join(format!("qg-rt-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        ensure_private_dir(&dir).unwrap();
        let s = domain_secret(&dir).unwrap();
        assert_eq!(domain_secret(&dir).unwrap(), s, "the secret is kept");
        assert_ne!(s, [0, 0]);
        let a = shm_name_bits(s, 1);
        assert!(a < 1 << 48);
        assert_ne!(a, shm_name_bits(s, 2));
        assert_ne!(
            a,
            shm_name_bits([s[0] ^ 1, s[1]], 1),
            "another secret, other names"
        );
        std::fs::write(dir.join(SECRET_FILE), "zz\n").unwrap();
        let e = domain_secret(&dir).unwrap_err();
        assert!(matches!(e, RuntimeDirError::BadSecret(_)), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn siphash_matches_its_reference_vector() {
        // The SipHash paper's key 00..0f; message 00..07 gives 0x93f5f5799a932462.
        use core::hash::Hasher;
        let k0 = u64::from_le_bytes([0, 1, 2, 3, 4, 5, 6, 7]);
        let k1 = u64::from_le_bytes([8, 9, 10, 11, 12, 13, 14, 15]);
        let mut h = siphasher::sip::SipHasher24::new_with_keys(k0, k1);
        h.write(&[0, 1, 2, 3, 4, 5, 6, 7]);
        assert_eq!(h.finish(), 0x93f5_f579_9a93_2462);
    }
}
