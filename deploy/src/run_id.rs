//! Run ids derived from run directories: readable, valid for iceoryx2, unique per directory.

use std::path::Path;

/// A run id for `run_dir`: its base name (characters outside `A-Za-z0-9._-` become `_`, at most
/// 40 of them) and 8 hex digits of a hash of the absolute path, so two directories with the same
/// base name get different ids.
pub fn run_id_for_dir(run_dir: &Path) -> String {
    let abs = std::path::absolute(run_dir).unwrap_or_else(|_| run_dir.to_path_buf());
    let base: String = abs
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "run".to_owned())
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-') {
                c
            } else {
                '_'
            }
        })
        .take(40)
        .collect();
    let key = quadgain_protocol::message::run_key(&abs.to_string_lossy());
    format!("{base}-{:08x}", key as u32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadgain_protocol::transport::RunDomain;

    #[test]
    fn ids_are_valid_and_distinct() {
        let a = run_id_for_dir(Path::new("/tmp/x/runs/2026-12-12 10:00"));
        let b = run_id_for_dir(Path::new("/tmp/y/runs/2026-12-12 10:00"));
        assert!(a.starts_with("2026-12-12_10_00-"), "{a}");
        assert_ne!(a, b);
        RunDomain::new(&a).expect("a derived id is a valid run id");
        let long = run_id_for_dir(Path::new(&"é".repeat(100)));
        RunDomain::new(&long).expect("long and non-ASCII names are cut to a valid id");
    }
}
