//! The benchmark's flags.

use std::path::PathBuf;

/// What to measure and where to write it.
#[derive(Debug, Clone)]
pub struct Args {
    /// Runs of each kind (local, bridged), interleaved.
    pub reps: usize,
    /// Updates per run; `None`: the paper's `total_timesteps` (rounded up to whole updates).
    pub updates: Option<u64>,
    /// Watchdog of one run, s: past it every process of the run is killed and the bench fails.
    pub run_timeout_s: u64,
    /// Where the JSON goes.
    pub json: PathBuf,
    /// `--quic`: bridge over QUIC with mutual TLS (credentials made for the bench), as a real
    /// deployment does; default plain TCP.
    pub quic: bool,
}

/// Usage text.
pub const USAGE: &str = "usage: cargo bench --workspace --bench bridge -- \
[--reps N (1..=10, default 3)] [--updates N (1..=1000, default: the paper's)] \
[--run-timeout-s S (10..=3600, default 600)] [--json PATH (default <target>/bridge-bench.json)] \
[--quic (the link as deployed: QUIC, mutual TLS; default plain TCP)]";

impl Args {
    /// Parse `args` (without the program name); `cargo bench` adds `--bench`, which is ignored.
    pub fn parse(
        args: impl IntoIterator<Item = String>,
        default_json: PathBuf,
    ) -> Result<Args, String> {
        let mut a = Args {
            reps: 3,
            updates: None,
            run_timeout_s: 600,
            json: default_json,
            quic: false,
        };
        let mut it = args.into_iter();
        while let Some(flag) = it.next() {
            let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
            match flag.as_str() {
                "--bench" => {}
                "--reps" => a.reps = number(&flag, &value()?, 1, 10)? as usize,
                "--updates" => a.updates = Some(number(&flag, &value()?, 1, 1000)?),
                "--run-timeout-s" => a.run_timeout_s = number(&flag, &value()?, 10, 3600)?,
                "--json" => a.json = PathBuf::from(value()?),
                "--quic" => a.quic = true,
                "-h" | "--help" => return Err(USAGE.into()),
                other => return Err(format!("unknown flag {other}\n{USAGE}")),
            }
        }
        Ok(a)
    }
}

/// `text` as an integer in `lo..=hi`, or an error naming `flag`.
fn number(flag: &str, text: &str, lo: u64, hi: u64) -> Result<u64, String> {
    match text.parse::<u64>() {
        Ok(n) if (lo..=hi).contains(&n) => Ok(n),
        _ => Err(format!(
            "{flag} takes an integer in {lo}..={hi}, not {text:?}"
        )),
    }
}
