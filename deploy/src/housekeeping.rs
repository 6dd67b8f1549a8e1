//! The launcher's sweep of stale run domains, given a time limit so that housekeeping of other
//! runs never holds up a launch.

use std::time::Duration;

use quadgain_protocol::transport::{SweepReport, sweep_stale_domains};

/// How long a launch waits for its sweep (ordinarily a few milliseconds) before it starts its
/// run without it: 10 s.
pub const LAUNCH_SWEEP_LIMIT: Duration = Duration::from_secs(10);

/// How long `--clean` waits for its sweep before it gives up with an error: 60 s.
pub const CLEAN_SWEEP_LIMIT: Duration = Duration::from_secs(60);

/// The sweep had not finished when its time was up.
#[derive(Debug, thiserror::Error)]
#[error(
    "cleaning up stale run domains did not finish within {} s: an iceoryx2 call on a crashed \
     run's leftovers did not return (docs/hardening.md, \"Leftovers of a crashed run\")",
    .0.as_secs()
)]
pub struct SweepTimedOut(pub Duration);

/// [`sweep_stale_domains`]`(min_idle, include_resumable)` on a thread of its own, waited for at
/// most `limit`. A sweep that takes longer goes on in the background until the process ends;
/// it only ever removes what no live process uses.
pub fn sweep_within(
    min_idle: Duration,
    include_resumable: bool,
    limit: Duration,
) -> Result<SweepReport, SweepTimedOut> {
    within(limit, move || {
        sweep_stale_domains(min_idle, include_resumable)
    })
    .ok_or(SweepTimedOut(limit))
}

/// `f` on a thread of its own: its result if it returns within `limit`, `None` if it does not
/// (or no thread could be started).
fn within<T: Send + 'static>(limit: Duration, f: impl FnOnce() -> T + Send + 'static) -> Option<T> {
    let (tx, rx) = std::sync::mpsc::sync_channel(1);
    std::thread::Builder::new()
        .name("sweep".to_owned())
        .spawn(move || {
            // The receiver is gone once the time was up: nothing waits for the result.
            let _ = tx.send(f());
        })
        .ok()?;
    rx.recv_timeout(limit).ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    #[test]
    fn a_quick_job_gives_its_result_and_a_stuck_one_is_left_when_its_time_is_up() {
        assert_eq!(within(Duration::from_secs(5), || 7), Some(7));
        let t = Instant::now();
        let stuck = within(Duration::from_millis(100), || {
            std::thread::sleep(Duration::from_secs(3));
            7
        });
        assert_eq!(stuck, None);
        let waited = t.elapsed();
        assert!(
            waited >= Duration::from_millis(100) && waited < Duration::from_secs(2),
            "{waited:?}"
        );
        let e = SweepTimedOut(LAUNCH_SWEEP_LIMIT).to_string();
        assert!(e.contains("within 10 s"), "{e}");
    }
}
