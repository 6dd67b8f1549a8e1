//! Learner checkpoints: weights, Adam state, RNG state and the run's resume state (the
//! learner's statistics and every actor's state at the same update boundary) in a checksummed,
//! atomically written file.
//!
//! File format (all integers little-endian):
//!
//! | bytes | content |
//! |---|---|
//! | 0..8 | magic [`MAGIC`] = `b"QGAINCKP"` |
//! | 8..12 | format version `u32` ([`FORMAT_VERSION`]) |
//! | 12..20 | parameter layout id `u64` ([`crate::layout::LAYOUT_ID`]) |
//! | 20..28 | payload length `u64` (at most [`MAX_PAYLOAD_BYTES`]) |
//! | 28..32 | CRC32 (IEEE) of the payload `u32` |
//! | 32.. | payload: bincode 2 (standard config, serde) of [`Checkpoint`] |
//!
//! Format 2 added [`Checkpoint::resume`]; a format-1 file still loads, with an empty one (its
//! run resumes, but not bit for bit).
//!
//! The file ends exactly where the payload ends. Loading checks, in this order: the fixed
//! preamble is complete, magic, version, layout id, the payload length against the limit and the
//! file size, the checksum, then decodes with bincode's allocation limit (so a corrupted length
//! inside the payload cannot allocate more than [`MAX_PAYLOAD_BYTES`]) and validates the vector
//! lengths and finiteness. Every failure is a [`CheckpointError`] naming the file.
//!
//! Saving writes a temporary file in the same directory, fsyncs it, renames it over the target
//! and fsyncs the directory, so a crash leaves either the old or the new checkpoint, never a
//! torn one.

use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use serde::{Deserialize, Serialize};

use crate::layout::{LAYOUT_ID, N_PARAMS};

/// First eight bytes of every checkpoint file.
pub const MAGIC: [u8; 8] = *b"QGAINCKP";
/// The format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 2;
/// The oldest format version this build still reads.
pub const OLDEST_FORMAT_VERSION: u32 = 1;
/// Size of the fixed preamble before the payload.
pub const PREAMBLE_LEN: usize = 32;
/// Upper bound on the payload, and bincode's allocation limit while decoding it (64 MiB; a
/// real checkpoint is about 120 kB plus the config text).
pub const MAX_PAYLOAD_BYTES: usize = 64 << 20;

/// Metadata about the run and the moment the checkpoint was taken.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CheckpointHeader {
    /// The run configuration, serialised by the learner (JSON of its config).
    pub run_config: String,
    /// Version of the policy stored in `params` (incremented per update).
    pub policy_version: u64,
    /// Environment steps consumed so far.
    pub env_steps: u64,
    /// Number of PPO updates completed.
    pub update_index: u64,
}

/// Adam's moment estimates and step count (one entry per parameter).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdamState {
    /// First-moment estimate `m`.
    pub m: Vec<f32>,
    /// Second-moment estimate `v`.
    pub v: Vec<f32>,
    /// Number of steps taken (the `t` of the bias correction).
    pub step: u64,
}

impl AdamState {
    /// Zero moments at step 0.
    pub fn zeros(n: usize) -> Self {
        Self {
            m: vec![0.0; n],
            v: vec![0.0; n],
            step: 0,
        }
    }
}

/// Position of a ChaCha random number generator (`rand_chacha`'s `get_seed`, `get_stream`,
/// `get_word_pos`), so the learner resumes with the same stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RngState {
    /// The 32-byte key.
    pub seed: [u8; 32],
    /// Stream id.
    pub stream: u64,
    /// Position in the stream, in 32-bit words.
    pub word_pos: u128,
}

/// One actor's whole state as it sent it just before its fragment of `policy_version`: the
/// actor's own encoding, opaque to the learner. (No sequence number: that numbers one
/// process's messages, and a resumed run's checkpoints must equal the uninterrupted run's.)
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ActorSnapshot {
    /// The actor id.
    pub actor_id: u32,
    /// Policy version of the fragment the state followed.
    pub policy_version: u64,
    /// The actor's environments.
    pub n_envs: u32,
    /// The actor's state encoding version.
    pub format: u32,
    /// The encoded state.
    pub bytes: Vec<u8>,
}

/// What a resumed run needs beyond the policy and the optimiser.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct ResumeState {
    /// The learner's running statistics (its own encoding, opaque here); empty when unknown.
    pub learner: Vec<u8>,
    /// Every actor's state after its fragment trained on by the update this checkpoint
    /// follows, by actor id; an actor missing here restarts its episodes on resume.
    pub actors: Vec<ActorSnapshot>,
}

/// Everything needed to resume training or to evaluate the policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Run metadata.
    pub header: CheckpointHeader,
    /// The flat parameter vector ([`crate::layout`]), `N_PARAMS` values.
    pub params: Vec<f32>,
    /// Optimiser state.
    pub adam: AdamState,
    /// The learner's RNG.
    pub rng: RngState,
    /// The run's resume state (format 2; empty when read from a format-1 file).
    pub resume: ResumeState,
}

/// A format-1 checkpoint as it was stored (no resume state).
#[derive(Deserialize)]
struct CheckpointV1 {
    header: CheckpointHeader,
    params: Vec<f32>,
    adam: AdamState,
    rng: RngState,
}

/// Why a checkpoint could not be written or read; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// An operating-system error.
    #[error("checkpoint {}: {op}: {source}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What was being done.
        op: &'static str,
        /// The underlying error.
        #[source]
        source: io::Error,
    },
    /// The file ends before the preamble or the payload it announces.
    #[error("checkpoint {}: truncated: {needed} bytes expected, file has {actual}", .path.display())]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Bytes the preamble announces (or the preamble length).
        needed: u64,
        /// Bytes present.
        actual: u64,
    },
    /// The file continues past the payload.
    #[error("checkpoint {}: {extra} unexpected bytes after the payload", .path.display())]
    TrailingBytes {
        /// The file.
        path: PathBuf,
        /// Bytes past the end.
        extra: u64,
    },
    /// The first eight bytes are not [`MAGIC`].
    #[error("checkpoint {}: not a quadgain checkpoint (magic {found:02x?})", .path.display())]
    BadMagic {
        /// The file.
        path: PathBuf,
        /// The bytes found.
        found: [u8; 8],
    },
    /// A format version this build does not read.
    #[error("checkpoint {}: format version {found}, this build reads version {expected}", .path.display())]
    UnsupportedVersion {
        /// The file.
        path: PathBuf,
        /// Version in the file.
        found: u32,
        /// [`FORMAT_VERSION`].
        expected: u32,
    },
    /// Parameters laid out differently from this build's [`crate::layout`].
    #[error("checkpoint {}: parameter layout {found:#018x}, this build uses {expected:#018x}", .path.display())]
    LayoutMismatch {
        /// The file.
        path: PathBuf,
        /// Layout id in the file.
        found: u64,
        /// [`LAYOUT_ID`].
        expected: u64,
    },
    /// The announced payload exceeds [`MAX_PAYLOAD_BYTES`].
    #[error("checkpoint {}: payload of {len} bytes exceeds the limit of {limit}", .path.display())]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Announced length.
        len: u64,
        /// [`MAX_PAYLOAD_BYTES`].
        limit: u64,
    },
    /// The payload's CRC32 differs from the stored one: the file is corrupted.
    #[error("checkpoint {}: corrupted: checksum {computed:#010x} != stored {stored:#010x}", .path.display())]
    Checksum {
        /// The file.
        path: PathBuf,
        /// CRC in the preamble.
        stored: u32,
        /// CRC of the payload as read.
        computed: u32,
    },
    /// The payload does not decode (or decodes to fewer bytes than announced).
    #[error("checkpoint {}: payload does not decode: {reason}", .path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// bincode's error, or the number of unread bytes.
        reason: String,
    },
    /// The checkpoint could not be encoded (only possible for an oversized config string).
    #[error("checkpoint {}: cannot encode: {reason}", .path.display())]
    Encode {
        /// The file.
        path: PathBuf,
        /// bincode's error or the size problem.
        reason: String,
    },
    /// A vector has the wrong length.
    #[error("checkpoint {}: {field} has {found} values, expected {expected}", .path.display())]
    Shape {
        /// The file.
        path: PathBuf,
        /// Which vector.
        field: &'static str,
        /// Its length.
        found: usize,
        /// [`N_PARAMS`].
        expected: usize,
    },
    /// A vector contains NaN or infinity.
    #[error("checkpoint {}: {field} contains non-finite values", .path.display())]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// Which vector.
        field: &'static str,
    },
}

fn bincode_config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_PAYLOAD_BYTES>()
}

impl Checkpoint {
    /// Checks lengths (`N_PARAMS` each) and finiteness; `origin` names the file in errors.
    pub fn validate(&self, origin: &Path) -> Result<(), CheckpointError> {
        for (field, v) in [
            ("params", &self.params),
            ("adam.m", &self.adam.m),
            ("adam.v", &self.adam.v),
        ] {
            if v.len() != N_PARAMS {
                return Err(CheckpointError::Shape {
                    path: origin.to_path_buf(),
                    field,
                    found: v.len(),
                    expected: N_PARAMS,
                });
            }
            if !v.iter().all(|x| x.is_finite()) {
                return Err(CheckpointError::NonFinite {
                    path: origin.to_path_buf(),
                    field,
                });
            }
        }
        Ok(())
    }

    /// The complete file contents (preamble and payload); `origin` names the file in errors.
    pub fn to_bytes(&self, origin: &Path) -> Result<Vec<u8>, CheckpointError> {
        self.validate(origin)?;
        let payload = bincode::serde::encode_to_vec(self, bincode_config()).map_err(|e| {
            CheckpointError::Encode {
                path: origin.to_path_buf(),
                reason: e.to_string(),
            }
        })?;
        if payload.len() > MAX_PAYLOAD_BYTES {
            return Err(CheckpointError::Encode {
                path: origin.to_path_buf(),
                reason: format!(
                    "payload of {} bytes exceeds {MAX_PAYLOAD_BYTES}",
                    payload.len()
                ),
            });
        }
        let mut out = Vec::with_capacity(PREAMBLE_LEN + payload.len());
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&LAYOUT_ID.to_le_bytes());
        out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        out.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
        out.extend_from_slice(&payload);
        Ok(out)
    }

    /// Parses and verifies file contents; `origin` names the file in errors.
    pub fn from_bytes(bytes: &[u8], origin: &Path) -> Result<Self, CheckpointError> {
        let path = || origin.to_path_buf();
        let actual = bytes.len() as u64;
        if bytes.len() < PREAMBLE_LEN {
            // Say "bad magic" rather than "truncated" if even the magic is wrong.
            if bytes.len() >= MAGIC.len() && bytes[..MAGIC.len()] != MAGIC {
                return Err(CheckpointError::BadMagic {
                    path: path(),
                    found: le_array(&bytes[..8]),
                });
            }
            return Err(CheckpointError::Truncated {
                path: path(),
                needed: PREAMBLE_LEN as u64,
                actual,
            });
        }
        let magic: [u8; 8] = le_array(&bytes[0..8]);
        if magic != MAGIC {
            return Err(CheckpointError::BadMagic {
                path: path(),
                found: magic,
            });
        }
        let version = u32::from_le_bytes(le_array(&bytes[8..12]));
        if !(OLDEST_FORMAT_VERSION..=FORMAT_VERSION).contains(&version) {
            return Err(CheckpointError::UnsupportedVersion {
                path: path(),
                found: version,
                expected: FORMAT_VERSION,
            });
        }
        let layout = u64::from_le_bytes(le_array(&bytes[12..20]));
        if layout != LAYOUT_ID {
            return Err(CheckpointError::LayoutMismatch {
                path: path(),
                found: layout,
                expected: LAYOUT_ID,
            });
        }
        let len = u64::from_le_bytes(le_array(&bytes[20..28]));
        if len > MAX_PAYLOAD_BYTES as u64 {
            return Err(CheckpointError::TooLarge {
                path: path(),
                len,
                limit: MAX_PAYLOAD_BYTES as u64,
            });
        }
        let needed = PREAMBLE_LEN as u64 + len;
        if actual < needed {
            return Err(CheckpointError::Truncated {
                path: path(),
                needed,
                actual,
            });
        }
        if actual > needed {
            return Err(CheckpointError::TrailingBytes {
                path: path(),
                extra: actual - needed,
            });
        }
        let stored = u32::from_le_bytes(le_array(&bytes[28..32]));
        let payload = &bytes[PREAMBLE_LEN..];
        let computed = crc32fast::hash(payload);
        if computed != stored {
            return Err(CheckpointError::Checksum {
                path: path(),
                stored,
                computed,
            });
        }
        let decode_err = |e: bincode::error::DecodeError| CheckpointError::Decode {
            path: path(),
            reason: e.to_string(),
        };
        let (ckpt, read): (Checkpoint, usize) = if version == 1 {
            let (v1, read): (CheckpointV1, usize) =
                bincode::serde::decode_from_slice(payload, bincode_config()).map_err(decode_err)?;
            let ckpt = Checkpoint {
                header: v1.header,
                params: v1.params,
                adam: v1.adam,
                rng: v1.rng,
                resume: ResumeState::default(),
            };
            (ckpt, read)
        } else {
            bincode::serde::decode_from_slice(payload, bincode_config()).map_err(decode_err)?
        };
        if read != payload.len() {
            return Err(CheckpointError::Decode {
                path: path(),
                reason: format!("{} bytes left after decoding", payload.len() - read),
            });
        }
        ckpt.validate(origin)?;
        Ok(ckpt)
    }

    /// Writes the checkpoint atomically: temp file in the same directory, write, fsync,
    /// rename over `path`, fsync the directory.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let bytes = self.to_bytes(path)?;
        write_atomically(path, &bytes)
    }

    /// Reads and verifies a checkpoint file.
    pub fn load(path: &Path) -> Result<Self, CheckpointError> {
        let io_err = |op, source| CheckpointError::Io {
            path: path.to_path_buf(),
            op,
            source,
        };
        let size = fs::metadata(path).map_err(|e| io_err("stat", e))?.len();
        // Refuse before reading a file that cannot be valid, so a huge file is never loaded.
        if size > (PREAMBLE_LEN + MAX_PAYLOAD_BYTES) as u64 {
            return Err(CheckpointError::TooLarge {
                path: path.to_path_buf(),
                len: size.saturating_sub(PREAMBLE_LEN as u64),
                limit: MAX_PAYLOAD_BYTES as u64,
            });
        }
        let bytes = fs::read(path).map_err(|e| io_err("read", e))?;
        Self::from_bytes(&bytes, path)
    }
}

/// Copies a slice of known length `N` into an array.
fn le_array<const N: usize>(s: &[u8]) -> [u8; N] {
    let mut a = [0u8; N];
    a.copy_from_slice(&s[..N]);
    a
}

static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// Whether `name` is a temporary file [`write_atomically`] makes (`.<name>.tmp-<pid>-<n>`).
fn is_temp_name(name: &str) -> bool {
    name.starts_with('.') && name.contains(".tmp-")
}

/// Remove the temporary files of [`write_atomically`] that a killed writer left in `dir`
/// (a kill -9 between create and rename leaves one); returns how many went. Only for a
/// directory no other process writes meanwhile (the caller holds the run directory's lock).
pub fn remove_temp_files(dir: &Path) -> usize {
    let Ok(entries) = fs::read_dir(dir) else {
        return 0;
    };
    entries
        .flatten()
        .filter(|e| is_temp_name(&e.file_name().to_string_lossy()))
        .filter(|e| e.file_type().is_ok_and(|t| t.is_file()) && fs::remove_file(e.path()).is_ok())
        .count()
}

/// Writes `bytes` to `path` so that readers see either the old file or the complete new one.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let io_err = |op, source| CheckpointError::Io {
        path: path.to_path_buf(),
        op,
        source,
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path.file_name().ok_or_else(|| {
        io_err(
            "name",
            io::Error::new(io::ErrorKind::InvalidInput, "path has no file name"),
        )
    })?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}-{}",
        name.to_string_lossy(),
        std::process::id(),
        TEMP_COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let result = (|| {
        let mut f: File = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
            .map_err(|e| io_err("create temporary file", e))?;
        f.write_all(bytes)
            .map_err(|e| io_err("write temporary file", e))?;
        f.sync_all()
            .map_err(|e| io_err("fsync temporary file", e))?;
        drop(f);
        fs::rename(&tmp, path).map_err(|e| io_err("rename temporary file", e))?;
        // Make the rename itself durable.
        File::open(&dir)
            .and_then(|d| d.sync_all())
            .map_err(|e| io_err("fsync directory", e))
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    struct TempDir(PathBuf);
    impl TempDir {
        fn new(tag: &str) -> Self {
            let d = std::env::temp_dir().join(format!(
                "quadgain-ckpt-{tag}-{}-{}",
                std::process::id(),
                TEMP_COUNTER.fetch_add(1, Ordering::Relaxed)
            ));
            fs::create_dir_all(&d).expect("temp dir must be creatable for the test");
            Self(d)
        }
    }
    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = fs::remove_dir_all(&self.0);
        }
    }

    fn sample() -> Checkpoint {
        Checkpoint {
            header: CheckpointHeader {
                run_config: r#"{"seed":7,"n_envs":3}"#.to_string(),
                policy_version: 12,
                env_steps: 73_728,
                update_index: 12,
            },
            params: (0..N_PARAMS).map(|i| (i as f32 * 0.37).sin()).collect(),
            adam: AdamState {
                m: (0..N_PARAMS).map(|i| i as f32 * 1e-6).collect(),
                v: (0..N_PARAMS).map(|i| i as f32 * 1e-9).collect(),
                step: 1152,
            },
            rng: RngState {
                seed: core::array::from_fn(|i| i as u8),
                stream: 3,
                word_pos: (1u128 << 70) + 5,
            },
            resume: ResumeState {
                learner: vec![1, 2, 3],
                actors: vec![ActorSnapshot {
                    actor_id: 2,
                    policy_version: 11,
                    n_envs: 3,
                    format: 1,
                    bytes: vec![9; 40],
                }],
            },
        }
    }

    #[test]
    fn a_format_1_checkpoint_still_loads_with_an_empty_resume_state() {
        #[derive(Serialize)]
        struct V1<'a> {
            header: &'a CheckpointHeader,
            params: &'a [f32],
            adam: &'a AdamState,
            rng: &'a RngState,
        }
        let c = sample();
        let payload = bincode::serde::encode_to_vec(
            V1 {
                header: &c.header,
                params: &c.params,
                adam: &c.adam,
                rng: &c.rng,
            },
            bincode_config(),
        )
        .unwrap();
        let mut bytes = Vec::new();
        bytes.extend_from_slice(&MAGIC);
        bytes.extend_from_slice(&1u32.to_le_bytes());
        bytes.extend_from_slice(&LAYOUT_ID.to_le_bytes());
        bytes.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        bytes.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
        bytes.extend_from_slice(&payload);
        let old = Checkpoint::from_bytes(&bytes, Path::new("v1.ckpt")).unwrap();
        assert_eq!(old.resume, ResumeState::default());
        assert_eq!((old.params, old.adam, old.rng), (c.params, c.adam, c.rng));
    }

    fn saved(dir: &TempDir) -> (PathBuf, Vec<u8>) {
        let path = dir.0.join("ckpt.bin");
        sample().save(&path).expect("save");
        let bytes = fs::read(&path).expect("read back");
        (path, bytes)
    }

    fn names_file(e: &CheckpointError, path: &Path) {
        let msg = e.to_string();
        assert!(
            msg.contains(&path.display().to_string()),
            "error must name the file: {msg}"
        );
    }

    #[test]
    fn roundtrip_and_no_temp_left() {
        let dir = TempDir::new("roundtrip");
        let (path, bytes) = saved(&dir);
        assert_eq!(&bytes[..8], b"QGAINCKP");
        assert_eq!(Checkpoint::load(&path).expect("load"), sample());
        // Overwriting works and leaves only the target in the directory.
        let mut c = sample();
        c.header.update_index = 13;
        c.save(&path).expect("overwrite");
        assert_eq!(
            Checkpoint::load(&path).expect("load").header.update_index,
            13
        );
        let entries: Vec<_> = fs::read_dir(&dir.0).expect("list").collect();
        assert_eq!(entries.len(), 1, "temporary file left behind");
    }

    #[test]
    fn truncated_files_are_rejected() {
        let dir = TempDir::new("trunc");
        let (path, bytes) = saved(&dir);
        for cut in [
            0,
            5,
            PREAMBLE_LEN - 1,
            PREAMBLE_LEN,
            bytes.len() / 2,
            bytes.len() - 1,
        ] {
            fs::write(&path, &bytes[..cut]).expect("write");
            let e = Checkpoint::load(&path).expect_err("truncated must fail");
            assert!(
                matches!(e, CheckpointError::Truncated { actual, .. } if actual == cut as u64),
                "cut {cut}: {e}"
            );
            names_file(&e, &path);
        }
    }

    #[test]
    fn corrupted_payload_fails_checksum() {
        let dir = TempDir::new("crc");
        let (path, mut bytes) = saved(&dir);
        let i = PREAMBLE_LEN + (bytes.len() - PREAMBLE_LEN) / 3;
        bytes[i] ^= 0x10;
        fs::write(&path, &bytes).expect("write");
        let e = Checkpoint::load(&path).expect_err("corruption must fail");
        assert!(matches!(e, CheckpointError::Checksum { .. }), "{e}");
        assert!(e.to_string().contains("corrupted"));
        names_file(&e, &path);
    }

    #[test]
    fn wrong_magic_is_rejected() {
        let dir = TempDir::new("magic");
        let (path, mut bytes) = saved(&dir);
        bytes[0] = b'X';
        fs::write(&path, &bytes).expect("write");
        let e = Checkpoint::load(&path).expect_err("bad magic must fail");
        assert!(matches!(e, CheckpointError::BadMagic { .. }), "{e}");
        names_file(&e, &path);
        // A short file of something else is also "not a checkpoint".
        fs::write(&path, b"hello world, not ours").expect("write");
        let e = Checkpoint::load(&path).expect_err("foreign file must fail");
        assert!(matches!(e, CheckpointError::BadMagic { .. }), "{e}");
    }

    #[test]
    fn wrong_version_and_layout_are_rejected() {
        let dir = TempDir::new("version");
        let (path, bytes) = saved(&dir);
        let mut v = bytes.clone();
        v[8..12].copy_from_slice(&3u32.to_le_bytes());
        fs::write(&path, &v).expect("write");
        let e = Checkpoint::load(&path).expect_err("version must fail");
        assert!(
            matches!(
                e,
                CheckpointError::UnsupportedVersion {
                    found: 3,
                    expected: 2,
                    ..
                }
            ),
            "{e}"
        );
        names_file(&e, &path);
        let mut l = bytes;
        l[12] ^= 1;
        fs::write(&path, &l).expect("write");
        let e = Checkpoint::load(&path).expect_err("layout must fail");
        assert!(matches!(e, CheckpointError::LayoutMismatch { .. }), "{e}");
    }

    #[test]
    fn huge_lengths_do_not_allocate() {
        let dir = TempDir::new("huge");
        let (path, bytes) = saved(&dir);
        // Announced payload length far beyond the limit.
        let mut h = bytes.clone();
        h[20..28].copy_from_slice(&(u64::MAX / 2).to_le_bytes());
        fs::write(&path, &h).expect("write");
        let e = Checkpoint::load(&path).expect_err("huge length must fail");
        assert!(matches!(e, CheckpointError::TooLarge { .. }), "{e}");

        // A payload whose first length prefix (the config string) claims ~2^60 bytes, with a
        // valid checksum so decoding is reached: bincode's limit must stop it.
        let mut payload = vec![0xFDu8]; // varint tag: u64 follows
        payload.extend_from_slice(&(1u64 << 60).to_le_bytes());
        payload.extend_from_slice(&[0u8; 64]);
        let mut file = Vec::new();
        file.extend_from_slice(&bytes[..20]);
        file.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        file.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
        file.extend_from_slice(&payload);
        fs::write(&path, &file).expect("write");
        let e = Checkpoint::load(&path).expect_err("bogus inner length must fail");
        assert!(matches!(e, CheckpointError::Decode { .. }), "{e}");
        names_file(&e, &path);
    }

    #[test]
    fn trailing_bytes_missing_file_and_bad_shapes() {
        let dir = TempDir::new("misc");
        let (path, mut bytes) = saved(&dir);
        bytes.push(0);
        fs::write(&path, &bytes).expect("write");
        let e = Checkpoint::load(&path).expect_err("trailing must fail");
        assert!(
            matches!(e, CheckpointError::TrailingBytes { extra: 1, .. }),
            "{e}"
        );

        let missing = dir.0.join("nope.bin");
        let e = Checkpoint::load(&missing).expect_err("missing must fail");
        assert!(matches!(e, CheckpointError::Io { .. }), "{e}");
        names_file(&e, &missing);

        let mut c = sample();
        c.params.pop();
        let e = c.save(&path).expect_err("short params must fail");
        assert!(
            matches!(
                e,
                CheckpointError::Shape {
                    field: "params",
                    ..
                }
            ),
            "{e}"
        );
        let mut c = sample();
        c.adam.v[3] = f32::NAN;
        let e = c.save(&path).expect_err("NaN must fail");
        assert!(
            matches!(
                e,
                CheckpointError::NonFinite {
                    field: "adam.v",
                    ..
                }
            ),
            "{e}"
        );
    }
}
