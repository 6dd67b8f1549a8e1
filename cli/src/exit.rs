//! One exit code per class of failure, for every quadgain binary.
//!
//! | code | meaning |
//! |---|---|
//! | 0 | done |
//! | 1 | the job failed while it ran (I/O during the job, a learner or actor failure, …) |
//! | 2 | a bad flag or config value, an unreadable or malformed config file, an output that cannot be written: nothing was done (clap's parse errors exit 2 too) |
//! | 130 | interrupted by SIGINT/SIGTERM (a training run stays resumable) |
//!
//! A binary's `main` returns [`finish`] of a `Result<(), Failure>`: a `?` on any error makes
//! it a runtime failure (1); [`UsageContext::usage`] marks a checked flag or config value as a
//! usage error (2).

use std::fmt;
use std::io::Write;
use std::process::ExitCode;

/// The exit codes, as each binary's `--help` ends (`#[command(after_help = EXIT_CODES)]`).
pub const EXIT_CODES: &str = "Exit codes: 0 done; 1 failed while running; 2 a bad flag or config \
value, or an output that cannot be written (nothing was done); 130 interrupted by SIGINT/SIGTERM \
(quadgain-run, quadgain-learner, quadgain-eval --follow).";

/// Exit code of a successful run.
pub const OK: u8 = 0;
/// Exit code of a job that failed while it ran.
pub const FAILURE: u8 = 1;
/// Exit code of a bad flag or config value (nothing was done); also clap's.
pub const USAGE: u8 = 2;
/// Exit code of a run stopped by SIGINT/SIGTERM.
pub const INTERRUPTED: u8 = 130;

/// Why a binary ends unsuccessfully, and so its exit code.
#[derive(Debug)]
pub enum Failure {
    /// A bad flag or config value, or an output that cannot be written: [`USAGE`].
    Usage(anyhow::Error),
    /// The job failed while it ran: [`FAILURE`].
    Runtime(anyhow::Error),
    /// Stopped by a signal: [`INTERRUPTED`].
    Interrupted(anyhow::Error),
}

impl Failure {
    /// A usage error: a bad flag or config value.
    pub fn usage(e: impl Into<anyhow::Error>) -> Self {
        Self::Usage(e.into())
    }

    /// An interrupted run.
    pub fn interrupted(e: impl Into<anyhow::Error>) -> Self {
        Self::Interrupted(e.into())
    }

    /// The process exit code of this failure.
    pub fn code(&self) -> u8 {
        match self {
            Self::Usage(_) => USAGE,
            Self::Runtime(_) => FAILURE,
            Self::Interrupted(_) => INTERRUPTED,
        }
    }

    /// The error behind it.
    pub fn error(&self) -> &anyhow::Error {
        match self {
            Self::Usage(e) | Self::Runtime(e) | Self::Interrupted(e) => e,
        }
    }
}

/// Any error reached by `?` is a runtime failure, unless marked otherwise.
impl<E: Into<anyhow::Error>> From<E> for Failure {
    fn from(e: E) -> Self {
        Self::Runtime(e.into())
    }
}

impl fmt::Display for Failure {
    /// The error and its chain of causes, `outer: inner: …`; a cause whose words the text
    /// already ends with is left out (an error that quotes its source, as `cannot read F:
    /// {source}` does, would otherwise print the OS error twice).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut text = String::new();
        for cause in self.error().chain() {
            let words = cause.to_string();
            if text.is_empty() {
                text = words;
            } else if !text.ends_with(&words) {
                text.push_str(": ");
                text.push_str(&words);
            }
        }
        f.write_str(&text)
    }
}

/// Marks the error of a result as a usage error (exit 2).
pub trait UsageContext<T> {
    /// The error, if any, as [`Failure::Usage`].
    fn usage(self) -> Result<T, Failure>;
}

impl<T, E: Into<anyhow::Error>> UsageContext<T> for Result<T, E> {
    fn usage(self) -> Result<T, Failure> {
        self.map_err(Failure::usage)
    }
}

/// The exit code of `result`; a failure is first printed to stderr as `PROG: error: …` with
/// its chain of causes (an interrupted run as `PROG: …`, it is no error of the user's).
pub fn finish(prog: &str, result: Result<(), Failure>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::from(OK),
        Err(f) => {
            // A closed stderr loses the line, not the exit code.
            let _ = writeln!(std::io::stderr(), "{}", message(prog, &f));
            ExitCode::from(f.code())
        }
    }
}

/// The line [`finish`] prints for `f`.
fn message(prog: &str, f: &Failure) -> String {
    match f {
        Failure::Interrupted(e) => format!("{prog}: {e:#}"),
        _ => format!("{prog}: error: {f}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bad_flag() -> Result<(), Failure> {
        let n: u32 = "x"
            .parse()
            .map_err(|e| anyhow::anyhow!("--steps x: {e}"))
            .usage()?;
        let _ = n;
        Ok(())
    }

    fn io_failure() -> Result<(), Failure> {
        std::fs::read("/proc/nonexistent/file")?;
        Ok(())
    }

    #[test]
    fn each_class_has_its_code_and_message() {
        let usage = bad_flag().unwrap_err();
        assert_eq!(usage.code(), 2);
        assert_eq!(
            message("quadgain-x", &usage),
            "quadgain-x: error: --steps x: invalid digit found in string"
        );
        let runtime = io_failure().unwrap_err();
        assert_eq!(runtime.code(), 1);
        assert!(
            message("quadgain-x", &runtime).starts_with("quadgain-x: error: No such file"),
            "{runtime}"
        );
        let stop = Failure::interrupted(anyhow::anyhow!("interrupted after 3 updates"));
        assert_eq!(stop.code(), 130);
        assert_eq!(
            message("quadgain-x", &stop),
            "quadgain-x: interrupted after 3 updates"
        );
    }

    #[test]
    fn the_chain_of_causes_is_printed() {
        let e = Err::<(), _>(anyhow::anyhow!("inner cause").context("--config a.toml"))
            .usage()
            .unwrap_err();
        assert_eq!(e.to_string(), "--config a.toml: inner cause");
        // A cause the message already quotes is not repeated.
        #[derive(Debug)]
        struct Quoting(std::io::Error);
        impl fmt::Display for Quoting {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "cannot read f: {}", self.0)
            }
        }
        impl std::error::Error for Quoting {
            fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
                Some(&self.0)
            }
        }
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file");
        let e = Failure::from(Quoting(io));
        assert_eq!(e.to_string(), "cannot read f: No such file");
    }
}
