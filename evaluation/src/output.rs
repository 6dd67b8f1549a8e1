//! Checks, before a long job starts, that the places its results go can be written: a file
//! flag's directory (created if missing) takes a probe file, a directory flag's directory
//! (created if missing) too. A job that would fail only at its end, after minutes of
//! evaluation or search, fails at once instead, naming the flag and the path.

use std::fs::OpenOptions;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// An output of a flag that cannot be written.
#[derive(Debug, thiserror::Error)]
#[error("{flag} {}: {reason}", .path.display())]
pub struct OutputError {
    /// The flag (or argument) naming the output, e.g. `--json`.
    pub flag: &'static str,
    /// The path given.
    pub path: PathBuf,
    /// Why, e.g. "cannot be written: creating directory /proc/x: No such file or directory".
    pub reason: String,
}

/// `flag`'s `path` cannot be written: `what` failed with `cause`.
fn error(flag: &'static str, path: &Path, what: String, cause: io::Error) -> OutputError {
    OutputError {
        flag,
        path: path.to_path_buf(),
        reason: format!("cannot be written: {what}: {cause}"),
    }
}

/// `path`, the file of `flag`, can be written: it is no directory, its directory exists (it
/// is created if missing) and takes a new file, and an existing `path` opens for writing
/// (it is not changed).
pub fn check_file(flag: &'static str, path: &Path) -> Result<(), OutputError> {
    if path.is_dir() {
        return Err(OutputError {
            flag,
            path: path.to_path_buf(),
            reason: "cannot be written: it is a directory".into(),
        });
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    check_dir(flag, parent).map_err(|e| OutputError {
        path: path.to_path_buf(),
        ..e
    })?;
    if path.exists() {
        OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(|e| error(flag, path, "opening it for writing".into(), e))?;
    }
    Ok(())
}

/// `dir`, the directory of `flag`, can be written: it is created if missing and takes a new
/// file (a probe, removed at once).
pub fn check_dir(flag: &'static str, dir: &Path) -> Result<(), OutputError> {
    std::fs::create_dir_all(dir).map_err(|e| {
        error(
            flag,
            dir,
            format!("creating directory {}", dir.display()),
            e,
        )
    })?;
    probe(flag, dir)
}

/// `dir`, an existing directory of `flag` (e.g. a run directory), takes a new file; it is not
/// created.
pub fn check_existing_dir(flag: &'static str, dir: &Path) -> Result<(), OutputError> {
    if !dir.is_dir() {
        let reason = if dir.exists() {
            "is not a directory"
        } else {
            "no such directory"
        };
        return Err(OutputError {
            flag,
            path: dir.to_path_buf(),
            reason: reason.into(),
        });
    }
    probe(flag, dir)
}

/// Create and remove a fresh file in `dir`.
fn probe(flag: &'static str, dir: &Path) -> Result<(), OutputError> {
    static N: AtomicU64 = AtomicU64::new(0);
    let file = dir.join(format!(
        ".quadgain-probe-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&file)
        .map_err(|e| {
            error(
                flag,
                dir,
                format!("creating a file in {}", dir.display()),
                e,
            )
        })?;
    std::fs::remove_file(&file)
        .map_err(|e| error(flag, dir, format!("removing {}", file.display()), e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("qg-output-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn entries(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn a_writable_file_passes_its_directory_made_and_no_probe_left() {
        let d = tmp("ok");
        let f = d.join("sub/dir/x.json");
        check_file("--json", &f).unwrap();
        assert!(d.join("sub/dir").is_dir());
        assert!(!f.exists(), "the file itself is not created");
        assert!(entries(&d.join("sub/dir")).is_empty());
        std::fs::write(&f, "kept").unwrap();
        check_file("--json", &f).unwrap();
        assert_eq!(std::fs::read_to_string(&f).unwrap(), "kept");
        check_dir("--plots", &d.join("plots")).unwrap();
        assert!(d.join("plots").is_dir() && entries(&d.join("plots")).is_empty());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn unwritable_places_name_the_flag_and_the_path() {
        let d = tmp("bad");
        let file = d.join("a-file");
        std::fs::write(&file, "x").unwrap();
        let under = file.join("x.json");
        let e = check_file("--json", &under).unwrap_err();
        assert_eq!((e.flag, e.path.as_path()), ("--json", under.as_path()));
        let msg = e.to_string();
        assert!(
            msg.starts_with(&format!(
                "--json {}: cannot be written: creating directory",
                under.display()
            )),
            "{msg}"
        );
        let e = check_dir("--plots", &file).unwrap_err();
        assert!(e.to_string().starts_with("--plots "), "{e}");
        let e = check_file("--json", &d).unwrap_err();
        assert!(e.to_string().contains("it is a directory"), "{e}");
        let e = check_file("--json", Path::new("/proc/nonexistent/x.json")).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("--json /proc/nonexistent/x.json: cannot be written"),
            "{e}"
        );
        let e = check_existing_dir("RUN_DIR", &d.join("missing")).unwrap_err();
        assert!(e.to_string().contains("no such directory"), "{e}");
        assert!(
            !d.join("missing").exists(),
            "a run directory is never created"
        );
        check_existing_dir("RUN_DIR", &d).unwrap();
        assert_eq!(entries(&d), ["a-file"]);
        std::fs::remove_dir_all(&d).unwrap();
    }
}
