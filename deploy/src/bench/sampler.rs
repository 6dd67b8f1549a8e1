//! Child-process accounting for the bench: exact CPU time of reaped children and periodic
//! `/proc` samples of every live child's CPU time and resident set.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// CPU time and peak RSS of this process's reaped children, from getrusage(RUSAGE_CHILDREN).
pub(crate) fn children_usage() -> (Duration, u64) {
    // SAFETY: getrusage fills the struct we own; RUSAGE_CHILDREN is always valid.
    let mut ru: libc::rusage = unsafe { core::mem::zeroed() };
    unsafe {
        libc::getrusage(libc::RUSAGE_CHILDREN, &mut ru);
    }
    let tv = |t: libc::timeval| Duration::new(t.tv_sec as u64, t.tv_usec as u32 * 1000);
    (tv(ru.ru_utime) + tv(ru.ru_stime), ru.ru_maxrss as u64)
}

/// One child process of the bench as sampled from `/proc`.
#[derive(Debug, Clone)]
pub(crate) struct Proc {
    /// `comm` of the process (`quadgain-learne`, `quadgain-actor`; 15 characters at most).
    pub(crate) name: String,
    /// utime + stime at the last sample, s.
    pub(crate) cpu_s: f64,
    /// (seconds since the sampler started, resident set KiB) per sample.
    pub(crate) rss: Vec<(f64, u64)>,
}

/// Samples every child of this process (the launcher's learner and actors, the evaluation)
/// every `interval`: CPU time and resident set from `/proc/PID/stat` and `/proc/PID/statm`.
pub(crate) struct Sampler {
    stop: Arc<AtomicBool>,
    handle: std::thread::JoinHandle<BTreeMap<i32, Proc>>,
}

impl Sampler {
    /// Starts sampling on a thread of its own.
    pub(crate) fn start(interval: Duration) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let handle = std::thread::spawn(move || {
            let t0 = Instant::now();
            let mut procs = BTreeMap::new();
            // SAFETY: sysconf only reads configuration values.
            let (tick, page_kib) = unsafe {
                (
                    libc::sysconf(libc::_SC_CLK_TCK).max(1) as f64,
                    (libc::sysconf(libc::_SC_PAGESIZE).max(1024) / 1024) as u64,
                )
            };
            while !flag.load(Ordering::Relaxed) {
                sample(&mut procs, t0.elapsed().as_secs_f64(), tick, page_kib);
                std::thread::sleep(interval);
            }
            procs
        });
        Self { stop, handle }
    }

    /// Stops sampling and returns every process seen, by pid.
    pub(crate) fn finish(self) -> BTreeMap<i32, Proc> {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().unwrap_or_default()
    }
}

/// One sample of every child of every thread of this process into `procs`.
fn sample(procs: &mut BTreeMap<i32, Proc>, t: f64, tick: f64, page_kib: u64) {
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
        return;
    };
    for task in tasks.flatten() {
        let Ok(children) = std::fs::read_to_string(task.path().join("children")) else {
            continue;
        };
        for pid in children
            .split_whitespace()
            .filter_map(|p| p.parse::<i32>().ok())
        {
            let (Ok(stat), Ok(statm)) = (
                std::fs::read_to_string(format!("/proc/{pid}/stat")),
                std::fs::read_to_string(format!("/proc/{pid}/statm")),
            ) else {
                continue;
            };
            // comm is in parentheses and may hold spaces; fields after it start at `state`.
            let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
                continue;
            };
            let name = stat[open + 1..close].to_owned();
            let rest: Vec<&str> = stat[close + 1..].split_whitespace().collect();
            let ticks = |i: usize| rest.get(i).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0);
            // utime and stime are fields 14 and 15 of stat, i.e. 11 and 12 after `comm`.
            let cpu_s = (ticks(11) + ticks(12)) as f64 / tick;
            let rss_kib = statm
                .split_whitespace()
                .nth(1)
                .and_then(|v| v.parse::<u64>().ok())
                .unwrap_or(0)
                * page_kib;
            let p = procs.entry(pid).or_insert_with(|| Proc {
                name: String::new(),
                cpu_s: 0.0,
                rss: Vec::new(),
            });
            // The newest name: a first sample may see the forked launcher before its exec.
            p.name = name;
            p.cpu_s = p.cpu_s.max(cpu_s);
            if rss_kib > 0 {
                p.rss.push((t, rss_kib));
            }
        }
    }
}
