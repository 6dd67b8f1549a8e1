//! An actor's sampler position in the run's root (`actor-<id>.sampler`): rewritten in place after
//! every delivered fragment, each line checked by its CRC, so that a restarted actor continues its
//! noise stream exactly.
//!
//! The file holds one line, `seed n_envs env_steps word_pos… next_episode_seed… crc32=XXXXXXXX`,
//! its fields padded with spaces to the longest line of its `n_envs`, so every rewrite has the
//! same length and the file never holds a tail of an older one. The writer keeps it open and
//! rewrites it with one `pwrite` (`private_fs::open_private_rw`) instead of replacing it by a
//! rename: on ext4 each such rename flushed the file's data, a disk write per fragment that held
//! the actor off the CPU (docs/update-kernels.md, "2026-12-25, later"). A reader that catches a rewrite
//! half done, or a machine that crashed in one, sees a line whose CRC does not match: it is
//! dropped as a missing position is (the stream then starts again from its beginning).

use std::fmt::Write as _;
use std::fs::File;
use std::os::unix::fs::{FileExt, MetadataExt};
use std::path::PathBuf;

use quadgain_protocol::private_fs::{self, PrivateError};
use quadgain_protocol::transport::RunDomain;

use crate::rollout::SamplerPosition;

/// File in the run's root that holds actor `id`'s sampler position.
pub fn sampler_file(domain: &RunDomain, id: u32) -> PathBuf {
    domain.root_dir().join(format!("actor-{id}.sampler"))
}

/// What separates a line's fields from its CRC (of everything before it, in hex).
const CRC_TAG: &str = " crc32=";

/// Characters of the longest fields of a line for `n_envs` environments: a `u64` seed (20
/// digits), `n_envs` (2: at most `MAX_ENVS_PER_ACTOR`, 32), a `u64` step count, then per env a
/// `u128` word position (39) and a `u64` episode seed, each after a space.
fn padded_len(n_envs: usize) -> usize {
    20 + 1 + 2 + 1 + 20 + n_envs * (1 + 39 + 1 + 20)
}

/// Appends the stored line of a sampler position to `out`: its fields padded to
/// [`padded_len`], the CRC and a newline.
fn write_line(out: &mut String, seed: u64, pos: &SamplerPosition) {
    let start = out.len();
    // Writing to a String cannot fail.
    let _ = write!(out, "{seed} {} {}", pos.word_pos.len(), pos.env_steps);
    for w in &pos.word_pos {
        let _ = write!(out, " {w}");
    }
    for s in &pos.next_episode_seed {
        let _ = write!(out, " {s}");
    }
    let width = start + padded_len(pos.word_pos.len());
    while out.len() < width {
        out.push(' ');
    }
    let crc = crc32fast::hash(&out.as_bytes()[start..]);
    let _ = writeln!(out, "{CRC_TAG}{crc:08x}");
}

/// The fields of a stored line (the file's first line) if its CRC matches; `None` for a line
/// without one, torn, or cut short.
fn checked_fields(text: &str) -> Option<&str> {
    let (line, _) = text.split_once('\n')?;
    let (fields, crc) = line.rsplit_once(CRC_TAG)?;
    (crc.len() == 8 && u32::from_str_radix(crc, 16).ok()? == crc32fast::hash(fields.as_bytes()))
        .then_some(fields)
}

/// The run seed and position in a line's fields ([`write_line`]'s: `k` word positions, then
/// `k` episode seeds), if they are well formed.
fn parse_fields(fields: &str) -> Option<(u64, SamplerPosition)> {
    let mut it = fields.split_whitespace();
    let seed: u64 = it.next()?.parse().ok()?;
    let k: usize = it.next()?.parse().ok()?;
    let env_steps: u64 = it.next()?.parse().ok()?;
    let rest: Vec<&str> = it.collect();
    if rest.len() != 2 * k {
        return None;
    }
    let word_pos: Vec<u128> = rest[..k]
        .iter()
        .map(|w| w.parse().ok())
        .collect::<Option<_>>()?;
    let next_episode_seed: Vec<u64> = rest[k..]
        .iter()
        .map(|w| w.parse().ok())
        .collect::<Option<_>>()?;
    let pos = SamplerPosition {
        env_steps,
        word_pos,
        next_episode_seed,
    };
    Some((seed, pos))
}

/// The seed and position a stored file's text holds, if its line is whole and well formed.
fn parse_stored(text: &str) -> Option<(u64, SamplerPosition)> {
    checked_fields(text).and_then(parse_fields)
}

/// The stored text of actor `id`'s file, read without following a link and only from an
/// owner-only file of this user.
fn read_stored(domain: &RunDomain, id: u32) -> Option<String> {
    let bytes = private_fs::read_private(&sampler_file(domain, id)).ok()?;
    String::from_utf8(bytes).ok()
}

/// The position actor `id` stored for this seed and number of environments, if any (a
/// previous process of this actor id in this run).
pub fn load_sampler(
    domain: &RunDomain,
    id: u32,
    seed: u64,
    n_envs: usize,
) -> Option<SamplerPosition> {
    position_for(&read_stored(domain, id)?, seed, n_envs)
}

/// The position in a stored file's text if it is whole, well formed and for this seed and
/// number of environments.
fn position_for(text: &str, seed: u64, n_envs: usize) -> Option<SamplerPosition> {
    parse_stored(text)
        .and_then(|(s, pos)| (s == seed && pos.word_pos.len() == n_envs).then_some(pos))
}

/// Environment steps actor `id` had taken at its last delivered fragment, from the sampler
/// position it stores after every delivery (`None` before its first delivery, once the run
/// removed the file, or when the read caught a rewrite half done: ask again). For tools that
/// follow a run's progress from outside.
pub fn stored_env_steps(domain: &RunDomain, id: u32) -> Option<u64> {
    parse_stored(&read_stored(domain, id)?).map(|(_, pos)| pos.env_steps)
}

/// The writer of one actor's sampler file: opened on its first save and kept open, the line
/// built in a buffer it reuses.
pub struct SamplerStore {
    path: PathBuf,
    file: Option<File>,
    line: String,
    /// Whether the last save failed ([`SamplerStore::store`] warns once per failing stretch).
    failing: bool,
}

impl SamplerStore {
    /// The store of actor `id` of the run `domain`; nothing is opened yet.
    pub fn new(domain: &RunDomain, id: u32) -> Self {
        SamplerStore {
            path: sampler_file(domain, id),
            file: None,
            line: String::new(),
            failing: false,
        }
    }

    /// Store `pos` of the run `seed` (one rewrite of the line in place), logged: a warning when
    /// saves start failing (a full or removed runtime directory; not fatal, a restart would then
    /// replay part of the stream) and a note when they work again, not a line per fragment.
    pub fn store(&mut self, seed: u64, pos: &SamplerPosition) {
        let result = self.save(seed, pos);
        match (&result, self.failing) {
            (Err(e), false) => tracing::warn!(
                "cannot store the sampler position (no more warnings until it works again): {e}"
            ),
            (Ok(()), true) => tracing::info!("storing the sampler position again"),
            _ => {}
        }
        self.failing = result.is_err();
    }

    /// Store `pos` of the run `seed`: one rewrite of the whole line in place. No fsync: it must
    /// survive the process, not the machine. If the run removed the file meanwhile (a learner
    /// starting the run afresh), it is made again.
    fn save(&mut self, seed: u64, pos: &SamplerPosition) -> Result<(), PrivateError> {
        self.line.clear();
        write_line(&mut self.line, seed, pos);
        let linked = |f: &File| f.metadata().is_ok_and(|m| m.nlink() > 0);
        let file = match self.file.take() {
            Some(f) if linked(&f) => f,
            _ => private_fs::open_private_rw(&self.path)?,
        };
        let file = self.file.insert(file);
        file.write_all_at(self.line.as_bytes(), 0)
            .map_err(|source| PrivateError::Io {
                path: self.path.clone(),
                source,
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line_of(seed: u64, pos: &SamplerPosition) -> String {
        let mut s = String::new();
        write_line(&mut s, seed, pos);
        s
    }

    #[test]
    fn a_stored_line_round_trips_and_bad_torn_or_foreign_lines_are_ignored() {
        let pos = SamplerPosition {
            env_steps: 6144,
            word_pos: vec![3, u128::MAX],
            next_episode_seed: vec![17, u64::MAX],
        };
        let line = line_of(9, &pos);
        let fields = format!("9 2 6144 3 {} 17 {}", u128::MAX, u64::MAX);
        assert!(line.starts_with(&fields), "{line:?}");
        // The fields padded to their widest; the CRC and the newline follow.
        assert_eq!(line.len(), padded_len(2) + CRC_TAG.len() + 8 + 1);
        // The widest of all (every field at its maximum, 32 envs) fill the padding exactly.
        let widest = SamplerPosition {
            env_steps: u64::MAX,
            word_pos: vec![u128::MAX; 32],
            next_episode_seed: vec![u64::MAX; 32],
        };
        let widest_line = line_of(u64::MAX, &widest);
        assert!(!widest_line[..padded_len(32)].ends_with(' '));
        assert_eq!(widest_line.len(), padded_len(32) + CRC_TAG.len() + 8 + 1);
        assert_eq!(parse_stored(&widest_line), Some((u64::MAX, widest)));
        assert_eq!(parse_stored(&line), Some((9, pos.clone())));
        assert_eq!(position_for(&line, 9, 2), Some(pos.clone()));
        // Another run seed or environment count: not this actor's position.
        assert_eq!(position_for(&line, 8, 2), None);
        assert_eq!(position_for(&line, 9, 3), None);
        // A small position pads to the same length: a rewrite never leaves a tail.
        let small = SamplerPosition {
            env_steps: 0,
            word_pos: vec![0, 0],
            next_episode_seed: vec![0, 0],
        };
        assert_eq!(line_of(0, &small).len(), line.len());
        // A line cut short, one byte changed, no CRC, no newline: nothing.
        let changed = line.replacen("6144", "6145", 1);
        for text in [
            &line[..line.len() / 2],
            &line[..line.len() - 1],
            changed.as_str(),
            fields.as_str(),
            "",
        ] {
            assert_eq!(parse_stored(text), None, "{text:?}");
        }
        // A read that caught a rewrite half done: the new line's start, the old one's end.
        let newer = line_of(
            9,
            &SamplerPosition {
                env_steps: 8192,
                ..pos.clone()
            },
        );
        let torn = format!("{}{}", &newer[..10], &line[10..]);
        assert_eq!(parse_stored(&torn), None);
        // Well formed, checked, and of another field count (word positions without episode
        // seeds, as stored before the CRC, included): nothing.
        for fields in [
            "9 2 6144 3",
            "9 2 6144 3 4",
            "9 2 6144 3 4 5",
            "9 2 6144 3 x",
            "9 2 6144 3 x 5 6",
        ] {
            assert_eq!(parse_fields(fields), None, "{fields:?}");
        }
    }

    #[test]
    fn the_store_rewrites_in_place_and_makes_the_file_again_once_removed() {
        let dir = std::env::temp_dir().join(format!("qg-sampler-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        private_fs::ensure_private_dir(&dir).unwrap();
        let path = dir.join("actor-0.sampler");
        let mut store = SamplerStore {
            path: path.clone(),
            file: None,
            line: String::new(),
            failing: false,
        };
        let mut pos = SamplerPosition {
            env_steps: 2048,
            word_pos: vec![u128::MAX],
            next_episode_seed: vec![5],
        };
        store.save(1, &pos).unwrap();
        let inode = std::fs::metadata(&path).unwrap().ino();
        pos.env_steps = 4096;
        pos.word_pos = vec![7];
        store.save(1, &pos).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(parse_stored(&text), Some((1, pos.clone())));
        assert_eq!(text.lines().count(), 1, "{text:?}");
        assert_eq!(
            std::fs::metadata(&path).unwrap().ino(),
            inode,
            "rewritten, not replaced"
        );
        // The run removed it (a learner starting afresh): the next save makes it again.
        std::fs::remove_file(&path).unwrap();
        pos.env_steps = 6144;
        store.save(1, &pos).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(parse_stored(&text).map(|(_, p)| p.env_steps), Some(6144));
        // With the directory gone a save fails (and `store` remembers it, to warn once); once
        // the directory is back, the next one works again.
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(store.save(1, &pos).is_err());
        store.store(1, &pos);
        assert!(store.failing);
        private_fs::ensure_private_dir(&dir).unwrap();
        store.store(1, &pos);
        assert!(!store.failing);
        assert!(std::fs::read_to_string(&path).is_ok_and(|t| parse_stored(&t).is_some()));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
