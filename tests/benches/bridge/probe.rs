//! What the benchmark reads from outside the processes: CPU time from `/proc/<pid>/stat`,
//! exits seen without reaping (so a zombie's final CPU time can still be read), and a host's
//! veth byte counters.

use std::time::{Duration, Instant};

use quadgain_tests::hosts::Hosts;

/// CPU time (user + system) of process `pid` so far, s; `None` once it is reaped (or never
/// was). A zombie still reports its final times, so read it before reaping.
pub fn cpu_s(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the parenthesised command name: utime and stime are fields 14 and 15.
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: u64 = f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?;
    // SAFETY: sysconf with a valid name has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
    Some(ticks as f64 / hz)
}

/// Whether our child `pid` has exited, without reaping it (`waitid` with `WNOWAIT`): its
/// `/proc/<pid>/stat` then holds its final CPU time until it is reaped.
pub fn exited_unreaped(pid: u32) -> bool {
    // SAFETY: an all-zero siginfo_t is a valid value for waitid(2) to fill in.
    let mut info: libc::siginfo_t = unsafe { std::mem::zeroed() };
    // SAFETY: waitid(2) on our own child with a valid options mask and a valid out-pointer.
    let r = unsafe {
        libc::waitid(
            libc::P_PID,
            pid as libc::id_t,
            &mut info,
            libc::WEXITED | libc::WNOWAIT | libc::WNOHANG,
        )
    };
    // SAFETY: si_pid is the field waitid(2) sets for WEXITED; 0 means no child changed state.
    r == 0 && unsafe { info.si_pid() } != 0
}

/// Wait until our child `pid` has exited (not reaped) or `deadline` passes, calling `tick`
/// every 50 ms meanwhile; whether it exited.
pub fn wait_exit(pid: u32, deadline: Instant, mut tick: impl FnMut()) -> bool {
    loop {
        if exited_unreaped(pid) {
            return true;
        }
        if Instant::now() >= deadline {
            return false;
        }
        tick();
        std::thread::sleep(Duration::from_millis(50)); // polling-ok: bounded by the run's watchdog deadline; samples CPU between checks
    }
}

/// Bytes counted by host `i`'s end (`h0`) of its veth to host 0: (sent, received). Read from
/// the host's own sysfs (its mount namespace was made by `ip netns exec`, which mounts a sysfs
/// of the host's network namespace).
pub fn link_bytes(hosts: &Hosts, i: usize) -> Result<(u64, u64), String> {
    let read = |name: &str| -> Result<u64, String> {
        let p = hosts.path_on(i, format!("/sys/class/net/h0/statistics/{name}"));
        let text = std::fs::read_to_string(&p).map_err(|e| format!("{}: {e}", p.display()))?;
        text.trim()
            .parse()
            .map_err(|e| format!("{}: {text:?}: {e}", p.display()))
    };
    Ok((read("tx_bytes")?, read("rx_bytes")?))
}
