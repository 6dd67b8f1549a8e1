//! The binaries' shared edge: one logging set-up for every quadgain process, and one mapping
//! of failures to exit codes ([`exit`]: 0 ok, 1 runtime failure, 2 bad flag or config value,
//! 130 interrupted).
//!
//! Logs go to stderr, filtered by `RUST_LOG` (default `info`), coloured only on a terminal (a
//! launcher's `logs/*.log` files get plain text). A binary that shows a live progress line
//! hands it to [`init_logging`]: every log line is then written with the line cleared and
//! redrawn after it, so lines print above the bar and never through it. A supervisor whose
//! log lines are status lines for a person (the launcher) installs [`init_status_lines`]
//! instead. Either way a closed stderr (a pipe's reader gone) loses the lines, never the run.

pub mod exit;

pub use exit::{Failure, UsageContext, finish};

use std::io::{IsTerminal, Write};

use indicatif::ProgressBar;
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::fmt::format::Writer;
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields, MakeWriter};
use tracing_subscriber::registry::LookupSpan;

/// Install the process's logger. `progress` is the live progress line log lines must print
/// above (a hidden bar, or none, for no progress line). A second call does nothing.
pub fn init_logging(progress: Option<ProgressBar>) {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(AboveProgress { bar: progress })
        .try_init();
}

/// Install the process's logger for status lines: `PREFIX: message key=value…`, and
/// `PREFIX: warning: …` at WARN and ERROR; no time, level or target (a launcher's lines, read
/// beside its children's own logs). Filtered by `RUST_LOG` (default `info`). A second call
/// does nothing.
pub fn init_status_lines(prefix: &'static str) {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_ansi(false)
        .event_format(StatusLine { prefix })
        .with_writer(AboveProgress { bar: None })
        .try_init();
}

/// The format of [`init_status_lines`].
struct StatusLine {
    prefix: &'static str,
}

impl<S, N> FormatEvent<S, N> for StatusLine
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
{
    fn format_event(
        &self,
        ctx: &FmtContext<'_, S, N>,
        mut writer: Writer<'_>,
        event: &Event<'_>,
    ) -> std::fmt::Result {
        write!(writer, "{}: ", self.prefix)?;
        // tracing orders levels by verbosity: WARN and ERROR are the two least verbose.
        if *event.metadata().level() <= Level::WARN {
            write!(writer, "warning: ")?;
        }
        ctx.field_format().format_fields(writer.by_ref(), event)?;
        writeln!(writer)
    }
}

/// Makes one [`LineWriter`] per log event.
struct AboveProgress {
    bar: Option<ProgressBar>,
}

impl<'a> MakeWriter<'a> for AboveProgress {
    type Writer = LineWriter;

    fn make_writer(&'a self) -> LineWriter {
        LineWriter {
            bar: self.bar.clone(),
            buf: Vec::new(),
        }
    }
}

/// Collects one event's text and writes it to stderr in one piece when dropped, with the
/// progress line (if any) suspended meanwhile.
struct LineWriter {
    bar: Option<ProgressBar>,
    buf: Vec<u8>,
}

impl Write for LineWriter {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        self.buf.extend_from_slice(bytes);
        Ok(bytes.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Drop for LineWriter {
    fn drop(&mut self) {
        if self.buf.is_empty() {
            return;
        }
        let write = || {
            let _ = std::io::stderr().lock().write_all(&self.buf);
        };
        match &self.bar {
            Some(bar) => bar.suspend(write),
            None => write(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_lines_are_prefixed_warnings_say_so_and_fields_follow() {
        use std::sync::{Arc, Mutex};
        #[derive(Clone, Default)]
        struct Shared(Arc<Mutex<Vec<u8>>>);
        impl Write for Shared {
            fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
                self.0.lock().unwrap().extend_from_slice(b);
                Ok(b.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let out = Shared::default();
        let sink = out.clone();
        let subscriber = tracing_subscriber::fmt()
            .with_ansi(false)
            .event_format(StatusLine { prefix: "quadgain" })
            .with_writer(move || sink.clone())
            .finish();
        tracing::subscriber::with_default(subscriber, || {
            tracing::info!("run {} started", "r1");
            tracing::warn!(actor = 2, "actor exited");
            tracing::error!("gone");
        });
        let text = String::from_utf8(out.0.lock().unwrap().clone()).unwrap();
        assert_eq!(
            text,
            "quadgain: run r1 started\nquadgain: warning: actor exited actor=2\nquadgain: \
             warning: gone\n"
        );
    }

    #[test]
    fn an_event_is_written_whole_when_its_writer_is_dropped() {
        let make = AboveProgress {
            bar: Some(ProgressBar::hidden()),
        };
        let mut w = make.make_writer();
        w.write_all(b"first half, ").unwrap();
        w.write_all(b"second half\n").unwrap();
        assert_eq!(w.buf, b"first half, second half\n");
        // Dropping writes it (to stderr) with the hidden bar suspended: no panic, no deadlock.
        drop(w);
    }
}
