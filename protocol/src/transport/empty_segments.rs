//! Empty shared-memory files a process was killed while making, removed before iceoryx2 opens them.
//!
//! iceoryx2 0.10 makes a segment (`shm_open`, then `ftruncate`, then its contents) and a
//! process killed between the first two leaves a file of zero bytes for ever. Opening such a
//! file, iceoryx2 retries a zero-length mapping every millisecond with no timeout
//! (`posix_shared_memory.rs`, the `MappingSizeIsZero` arm), and as root — where the file's
//! mode 0200 does not stop the open — that retry never ends. Every dead-node cleanup that
//! reaches the file (a new node's, a listing's, `--clean`'s) then hangs, and through the
//! host-wide sweep of stale domains so did every later launch of any run.

use std::os::unix::fs::MetadataExt;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use crate::private_fs;

/// How long after its grace a file still empty is waited for at most, in the worst case:
/// the waits of [`remove_empty_files`] are at most `grace` plus this.
const SLACK: Duration = Duration::from_millis(100);

/// Re-check period while a young empty file is waited for.
const RECHECK: Duration = Duration::from_millis(10);

/// Remove this user's zero-length regular files among `list()` once they have been empty for
/// `grace` (iceoryx2's creation timeout: a live creator sizes its file within microseconds),
/// and return their paths. A younger empty file is waited for, re-listing every 10 ms, until it
/// has a size (a live creator's) or its grace has passed (then removed), so no empty file is
/// left when this returns; the wait is bounded by `grace` + 100 ms.
pub(super) fn remove_empty_files(list: impl Fn() -> Vec<PathBuf>, grace: Duration) -> Vec<PathBuf> {
    let me = private_fs::effective_uid();
    let deadline = Instant::now() + grace + SLACK;
    let mut removed = Vec::new();
    loop {
        let mut young = false;
        for path in list() {
            let Ok(meta) = std::fs::symlink_metadata(&path) else {
                continue;
            };
            if !meta.is_file() || meta.len() != 0 || meta.uid() != me {
                continue;
            }
            let age = meta
                .modified()
                .ok()
                .and_then(|t| t.elapsed().ok())
                .unwrap_or(Duration::ZERO);
            if age >= grace {
                if std::fs::remove_file(&path).is_ok() {
                    removed.push(path);
                }
            } else {
                young = true;
            }
        }
        if !young || Instant::now() >= deadline {
            return removed;
        }
        // polling-ok: only while an empty file younger than its grace exists (a creator
        // between shm_open and ftruncate, microseconds, or a killed one), at most grace + 100 ms.
        std::thread::sleep(RECHECK);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("quadgain-empty-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("the temp dir is writable");
        d
    }

    fn files(d: &std::path::Path) -> impl Fn() -> Vec<PathBuf> + '_ {
        move || {
            std::fs::read_dir(d)
                .map(|r| r.flatten().map(|e| e.path()).collect())
                .unwrap_or_default()
        }
    }

    #[test]
    fn an_old_empty_file_goes_and_files_with_contents_stay() {
        let d = dir("old");
        std::fs::write(d.join("full"), b"x").unwrap();
        std::fs::write(d.join("empty"), b"").unwrap();
        std::fs::create_dir(d.join("a-dir")).unwrap();
        let removed = remove_empty_files(files(&d), Duration::ZERO);
        assert_eq!(removed, vec![d.join("empty")]);
        assert!(d.join("full").exists() && d.join("a-dir").exists());
        assert_eq!(
            remove_empty_files(files(&d), Duration::ZERO),
            Vec::<PathBuf>::new()
        );
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_young_empty_file_is_waited_for_then_removed_or_kept_once_sized() {
        let d = dir("young");
        let grace = Duration::from_millis(300);
        // Never sized: removed once its grace has passed, not before.
        std::fs::write(d.join("abandoned"), b"").unwrap();
        let t = Instant::now();
        assert_eq!(
            remove_empty_files(files(&d), grace),
            vec![d.join("abandoned")]
        );
        let waited = t.elapsed();
        assert!(
            waited >= Duration::from_millis(250) && waited < Duration::from_secs(2),
            "{waited:?}"
        );
        // Sized by its creator 50 ms in: kept, and the wait ends then, not at the grace (a long
        // one here, so a loaded machine cannot push the writer past it).
        let grace = Duration::from_secs(3);
        let f = d.join("being-made");
        std::fs::write(&f, b"").unwrap();
        let writer = {
            let f = f.clone();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(50));
                std::fs::write(f, b"contents").unwrap();
            })
        };
        let t = Instant::now();
        assert_eq!(remove_empty_files(files(&d), grace), Vec::<PathBuf>::new());
        assert!(t.elapsed() < Duration::from_secs(1), "{:?}", t.elapsed());
        writer.join().unwrap();
        assert_eq!(std::fs::read(&f).unwrap(), b"contents");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
