//! Helpers for cross-process tests: locating the release binaries, child processes that are
//! killed when a test ends or fails, watchdog waits, CPU time from /proc, temporary run dirs.

pub mod across;
pub mod hosts;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

/// Directory of the release binaries (`target/release`), found from the test executable.
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("the test binary knows its own path");
    // target/release/deps/<test> → target/release
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("test binaries live in target/<profile>/deps")
        .to_path_buf();
    for b in [
        "quadgain-learner",
        "quadgain-actor",
        "quadgain-eval",
        "quadgain-run",
        "quadgain-report",
    ] {
        assert!(
            dir.join(b).exists(),
            "{} is missing: build the binaries first (cargo build --release --workspace --bins, \
             as deploy/test.sh does)",
            dir.join(b).display()
        );
    }
    dir
}

/// Path of the release binary `name`.
pub fn bin(name: &str) -> PathBuf {
    bin_dir().join(name)
}

/// Root of the repository.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the tests crate sits in the repository root")
        .to_path_buf()
}

/// A test's temporary directory: removed when dropped, but kept (its path printed) when the
/// test is failing, so its logs, checkpoints and metrics stay for inspection.
pub struct TestDir(PathBuf);

impl std::ops::Deref for TestDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for TestDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<std::ffi::OsStr> for TestDir {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.0.as_os_str()
    }
}

impl Drop for TestDir {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("kept {} for inspection", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// A fresh, empty temporary directory named after `tag` and this process.
pub fn temp_dir(tag: &str) -> TestDir {
    let d = std::env::temp_dir().join(format!("quadgain-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("the temp dir is writable");
    TestDir(d)
}

/// A test's run id: when dropped — after the test's processes, if made before them — every
/// trace of the run's iceoryx2 domain goes (crashed nodes' shared memory included), so tests
/// that kill processes leave nothing in `/dev/shm` or the runtime directory.
pub struct TestRunId(String);

impl std::ops::Deref for TestRunId {
    type Target = str;
    fn deref(&self) -> &str {
        &self.0
    }
}

impl AsRef<std::ffi::OsStr> for TestRunId {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.0.as_ref()
    }
}

impl std::fmt::Display for TestRunId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl Drop for TestRunId {
    fn drop(&mut self) {
        if let Ok(domain) = quadgain_protocol::transport::RunDomain::new(&self.0) {
            // A launcher's grandchildren die with its process group but are reaped by init:
            // give their nodes a moment to read as dead.
            wait_until(Duration::from_secs(5), || domain.purge().unwrap_or(false));
        }
    }
}

/// A run id unique to this test process.
pub fn run_id(tag: &str) -> TestRunId {
    TestRunId(format!("t-{tag}-{}", std::process::id()))
}

/// A child process that is killed (SIGKILL, with its whole process group, so a launcher's
/// children go too) and reaped when dropped, so a failing or panicking test never leaves
/// processes behind.
pub struct Proc {
    /// What it is, for messages.
    pub name: String,
    child: Option<Child>,
    status: Option<ExitStatus>,
    log: PathBuf,
}

impl Proc {
    /// Start `cmd`; its stderr goes to `<log_dir>/<name>.log` (shown in failure messages).
    pub fn spawn(name: &str, cmd: &mut Command, log_dir: &Path) -> Proc {
        let log = log_dir.join(format!("{name}.log"));
        let file = std::fs::File::create(&log).expect("the log dir is writable");
        use std::os::unix::process::CommandExt;
        let child = cmd
            .process_group(0)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(file)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        Proc {
            name: name.to_owned(),
            child: Some(child),
            status: None,
            log,
        }
    }

    /// OS process id.
    pub fn pid(&self) -> u32 {
        self.child.as_ref().map(|c| c.id()).unwrap_or(0)
    }

    /// The stderr log so far.
    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Wait up to `timeout` for the process to exit; `None` if it is still running.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        if self.status.is_some() {
            return self.status;
        }
        let child = self.child.as_mut()?;
        let t0 = Instant::now();
        loop {
            match child.try_wait() {
                Ok(Some(st)) => {
                    self.status = Some(st);
                    return self.status;
                }
                Ok(None) if t0.elapsed() < timeout => std::thread::sleep(Duration::from_millis(20)),
                _ => return None,
            }
        }
    }

    /// Wait up to `timeout` for exit and return stdout; panics (after killing it) if it does
    /// not exit in time.
    pub fn expect_exit(&mut self, timeout: Duration) -> (ExitStatus, String) {
        match self.wait_timeout(timeout) {
            Some(st) => {
                let mut out = String::new();
                if let Some(mut so) = self.child.as_mut().and_then(|c| c.stdout.take()) {
                    use std::io::Read;
                    let _ = so.read_to_string(&mut out);
                }
                (st, out)
            }
            None => {
                self.kill();
                panic!(
                    "watchdog: {} did not exit within {timeout:?}; log:\n{}",
                    self.name,
                    self.log()
                );
            }
        }
    }

    /// Send a signal.
    pub fn signal(&self, sig: i32) {
        if self.status.is_none() {
            // SAFETY: kill(2) on our own child's pid with a valid signal number.
            unsafe {
                libc::kill(self.pid() as libc::pid_t, sig);
            }
        }
    }

    /// SIGKILL the process and its process group, and reap it.
    pub fn kill(&mut self) {
        if let Some(c) = self.child.as_mut() {
            // SAFETY: kill(2) on the process group this child leads (process_group(0) above).
            unsafe {
                libc::kill(-(c.id() as libc::pid_t), libc::SIGKILL);
            }
            if self.status.is_none() {
                let _ = c.kill();
                self.status = c.wait().ok();
            }
        }
    }

    /// Wait (up to `timeout`) until the process's log contains `needle`.
    pub fn wait_for_log(&self, needle: &str, timeout: Duration) -> bool {
        wait_until(timeout, || self.log().contains(needle))
    }

    /// CPU time (user + system) the process has used so far, from /proc/PID/stat.
    pub fn cpu_time(&self) -> Duration {
        cpu_time_of(self.pid())
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.kill();
    }
}

/// CPU time (user + system) of process `pid`, from /proc/PID/stat.
pub fn cpu_time_of(pid: u32) -> Duration {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: u64 = f.get(11).and_then(|x| x.parse().ok()).unwrap_or(0)
        + f.get(12).and_then(|x| x.parse().ok()).unwrap_or(0);
    // SAFETY: sysconf with a valid name has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as u64;
    Duration::from_millis(ticks * 1000 / hz)
}

/// A learner command for run `run_id` in `run_dir` with `extra` arguments.
pub fn learner_cmd(run_id: &str, run_dir: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(bin("quadgain-learner"));
    c.arg("--run-id")
        .arg(run_id)
        .arg("--run-dir")
        .arg(run_dir)
        .arg("--no-progress")
        .args(extra);
    c
}

/// Start a learner for run `run_id` in `run_dir` with config file `config` and wait (20 s at
/// most, else the test fails) until it waits for actors: its services exist then.
pub fn start_learner(run_id: &str, run_dir: &Path, config: &Path, log_dir: &Path) -> Proc {
    let config = config.to_str().expect("test paths are UTF-8");
    let learner = Proc::spawn(
        "learner",
        &mut learner_cmd(run_id, run_dir, &["--config", config]),
        log_dir,
    );
    assert!(
        learner.wait_for_log("waiting for actors", Duration::from_secs(20)),
        "learner did not come up: {}",
        learner.log()
    );
    learner
}

/// An actor command for run `run_id` with `extra` arguments.
pub fn actor_cmd(run_id: &str, extra: &[&str]) -> Command {
    let mut c = Command::new(bin("quadgain-actor"));
    c.arg("--run-id").arg(run_id).args(extra);
    c
}

/// Run a command to completion within `timeout` (killed and failed otherwise).
pub fn run_with_timeout(
    name: &str,
    cmd: &mut Command,
    log_dir: &Path,
    timeout: Duration,
) -> (ExitStatus, String, String) {
    let mut p = Proc::spawn(name, cmd, log_dir);
    let (st, out) = p.expect_exit(timeout);
    (st, out, p.log())
}

/// The lines of a run's `metrics.jsonl`.
pub fn metrics(run_dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(run_dir.join("metrics.jsonl"))
        .unwrap_or_default()
        .lines()
        .map(|l| serde_json::from_str(l).expect("metrics.jsonl holds one JSON object per line"))
        .collect()
}

/// The fields of a `metrics.jsonl` line that are timings (they differ between equal runs).
pub const TIMING_FIELDS: [&str; 8] = [
    "wall_s",
    "env_steps_per_s",
    "ipc_latency_us_max",
    "wait_s",
    "rollout_s",
    "assemble_s",
    "update_s",
    "io_s",
];

/// The run's `metrics.jsonl` lines without their [`TIMING_FIELDS`]: what two bit-identical
/// runs agree on.
pub fn metrics_without_timings(run_dir: &Path) -> Vec<serde_json::Value> {
    metrics(run_dir)
        .into_iter()
        .map(|mut l| {
            if let Some(o) = l.as_object_mut() {
                for k in TIMING_FIELDS {
                    o.remove(k);
                }
            }
            l
        })
        .collect()
}

/// Wait (up to `timeout`) until `f` holds, checking every 50 ms.
pub fn wait_until(timeout: Duration, mut f: impl FnMut() -> bool) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    f()
}

/// Outputs of a finished command, as text.
pub fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// A learner and `n_actors` actors (ids 0..n) of run `id` in `run_dir`, learner flags
/// `learner_args`; every process logs into `log_dir`.
pub fn start_run(
    id: &str,
    run_dir: &Path,
    log_dir: &Path,
    learner_args: &[&str],
    n_actors: u32,
) -> (Proc, Vec<Proc>) {
    let learner = Proc::spawn(
        "learner",
        &mut learner_cmd(id, run_dir, learner_args),
        log_dir,
    );
    let actors = (0..n_actors)
        .map(|i| {
            Proc::spawn(
                &format!("actor-{i}"),
                &mut actor_cmd(id, &["--actor-id", &i.to_string()]),
                log_dir,
            )
        })
        .collect();
    (learner, actors)
}

/// Wait for every actor to exit and assert each exited 0.
pub fn expect_actors_exit_cleanly(actors: &mut [Proc], timeout: Duration) {
    for a in actors {
        let (st, _) = a.expect_exit(timeout);
        assert!(
            st.success(),
            "{} should exit 0 on shutdown: {}",
            a.name,
            a.log()
        );
    }
}

/// Pids of processes whose command line (arguments joined by single spaces) contains every one
/// of `needles`, e.g. `"quadgain-actor"` and `"--actor-id 1 "`.
pub fn find_pids(needles: &[&str]) -> Vec<u32> {
    let mut out = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return out;
    };
    for entry in dir.flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(raw) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let line: String = raw
            .split(|b| *b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned() + " ")
            .collect();
        if needles.iter().all(|n| line.contains(n)) {
            out.push(pid);
        }
    }
    out
}

/// Environment steps actor `actor` of run `run_id` had taken after its last delivered
/// fragment, from the sampler position it stores in the run's root after every delivery
/// (`None` before its first delivery or once the run removed the file).
pub fn actor_delivered_steps(run_id: &str, actor: u32) -> Option<u64> {
    let domain = quadgain_protocol::transport::RunDomain::new(run_id).ok()?;
    // A read that catches a rewrite half done fails its CRC and gives `None`: callers poll.
    quadgain_actor::sampler_store::stored_env_steps(&domain, actor)
}

/// Whether process `pid` is alive (not gone, not a zombie: a zombie's cmdline is empty).
fn alive(pid: u32) -> bool {
    std::fs::read(format!("/proc/{pid}/cmdline")).is_ok_and(|c| !c.is_empty())
}

/// SIGKILL actor `actor` of run `run_id` at a training-progress point: right after it has
/// delivered the fragment that brings its environment steps to `steps` (and before it
/// delivers the next one), found from its stored sampler position, checked every 1 ms for up
/// to `timeout`. In sync mode the next fragment needs a whole PPO update first, so the window
/// is an update long. Returns the pid killed, or why the kill missed its point (the actor
/// passed `steps`, or never reached it).
pub fn kill_actor_after(
    run_id: &str,
    actor: u32,
    steps: u64,
    timeout: Duration,
) -> Result<u32, String> {
    signal_actor_after(run_id, actor, steps, libc::SIGKILL, timeout)
}

/// As [`kill_actor_after`] with signal `sig`: `SIGKILL` (waits until the process is dead) or
/// `SIGSTOP` (waits until it is stopped; continue it with `SIGCONT` on the pid returned).
pub fn signal_actor_after(
    run_id: &str,
    actor: u32,
    steps: u64,
    sig: i32,
    timeout: Duration,
) -> Result<u32, String> {
    let needle = format!("--run-id {run_id} --actor-id {actor} ");
    let t0 = Instant::now();
    let mut pid = None;
    loop {
        if t0.elapsed() > timeout {
            return Err(format!(
                "actor {actor} did not reach {steps} steps within {timeout:?} (at {:?})",
                actor_delivered_steps(run_id, actor)
            ));
        }
        if !pid.is_some_and(alive) {
            // The process of this id now (a restarted actor has a new pid).
            pid = match find_pids(&["quadgain-actor ", &needle])[..] {
                [p] => Some(p),
                _ => None,
            };
        }
        let at = actor_delivered_steps(run_id, actor).unwrap_or(0);
        if at > steps {
            return Err(format!(
                "actor {actor} passed its point: {at} > {steps} steps"
            ));
        }
        if let (true, Some(p)) = (at == steps, pid) {
            // SAFETY: kill(2) on the pid of this run's actor, found just above.
            unsafe {
                libc::kill(p as libc::pid_t, sig);
            }
            let settled = if sig == libc::SIGKILL {
                wait_until(Duration::from_secs(10), || !alive(p))
            } else {
                wait_until(Duration::from_secs(10), || stopped(p))
            };
            if !settled {
                return Err(format!("actor {actor} (pid {p}) did not take signal {sig}"));
            }
            // Dead or stopped now, so the file stays put: it must still be at the point.
            let after = actor_delivered_steps(run_id, actor).unwrap_or(0);
            return if after == steps {
                Ok(p)
            } else {
                Err(format!(
                    "actor {actor} delivered another fragment before the signal: {after} > {steps}"
                ))
            };
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Whether process `pid` is stopped (state `T` in /proc/PID/stat).
fn stopped(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| {
        // `pid (comm) state …`; comm may hold spaces, so read after the last ')'.
        s.rsplit_once(')')
            .is_some_and(|(_, rest)| rest.trim_start().starts_with('T'))
    })
}

/// A second Unix user made for one test (the tests run as root in CI) and removed, with its
/// runtime directory and shared-memory files, when dropped. `None` when this process is not
/// root (it cannot make users).
pub struct OtherUser {
    /// Login name.
    pub name: String,
    /// Its uid.
    pub uid: u32,
    /// Its primary gid.
    pub gid: u32,
}

impl OtherUser {
    /// Make a system user `qg<tag><pid>` with no home and no login shell.
    pub fn create(tag: &str) -> Option<OtherUser> {
        // SAFETY: geteuid(2) has no preconditions and cannot fail.
        if unsafe { libc::geteuid() } != 0 {
            eprintln!("not root: cannot make a second user, this test checks nothing here");
            return None;
        }
        let name = format!("qg{tag}{}", std::process::id());
        let _ = Command::new("userdel").arg(&name).output();
        let out = Command::new("useradd")
            .args([
                "--system",
                "--no-create-home",
                "--shell",
                "/usr/sbin/nologin",
            ])
            .arg(&name)
            .output()
            .expect("useradd runs");
        assert!(out.status.success(), "useradd {name}: {out:?}");
        let id = |flag: &str| -> u32 {
            let o = Command::new("id")
                .arg(flag)
                .arg(&name)
                .output()
                .expect("id runs");
            String::from_utf8_lossy(&o.stdout)
                .trim()
                .parse()
                .expect("id prints a number")
        };
        Some(OtherUser {
            uid: id("-u"),
            gid: id("-g"),
            name,
        })
    }

    /// `cmd` set to run as this user, with an environment of PATH only.
    pub fn command(&self, cmd: &mut Command) {
        use std::os::unix::process::CommandExt;
        cmd.env_clear()
            .env("PATH", "/usr/bin:/bin")
            .uid(self.uid)
            .gid(self.gid);
    }

    /// A directory `dir/name` this user owns (mode 0700).
    pub fn own_dir(&self, dir: &Path, name: &str) -> PathBuf {
        let d = dir.join(name);
        std::fs::create_dir_all(&d).expect("the temp dir is writable");
        std::os::unix::fs::chown(&d, Some(self.uid), Some(self.gid)).expect("root may chown");
        d
    }
}

impl Drop for OtherUser {
    fn drop(&mut self) {
        // Its processes are gone (each test's Proc guards end first); its files go with it.
        let _ = std::fs::remove_dir_all(format!("/tmp/quadgain-{}", self.uid));
        if let Ok(dir) = std::fs::read_dir("/dev/shm") {
            use std::os::unix::fs::MetadataExt;
            for e in dir.flatten() {
                if e.metadata().is_ok_and(|m| m.uid() == self.uid) {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
        let _ = Command::new("userdel").arg(&self.name).output();
    }
}

/// A `quadgain-run` command (the launcher behind `deploy/run-local.sh`) with `args`.
/// `QUADGAIN_NO_BUILD=1` for the scripts it might start (the tests' bins are built already).
pub fn launcher_cmd(args: &[&str]) -> Command {
    let mut c = Command::new(bin("quadgain-run"));
    c.args(args).env("QUADGAIN_NO_BUILD", "1");
    c
}

/// A `deploy/<script>` command (e.g. `run-local.sh`) with `QUADGAIN_NO_BUILD=1`: the script
/// uses the bins as built, since `cargo test` relinks them with dev-dependency features and a
/// rebuild inside a test takes minutes.
pub fn deploy_script(script: &str) -> Command {
    let mut c = Command::new(repo_root().join("deploy").join(script));
    c.env("QUADGAIN_NO_BUILD", "1");
    c
}

/// Every file under `dir` (recursively) with its bytes and modification time, to show that a
/// command changed nothing.
pub fn snapshot(
    dir: &Path,
) -> std::collections::BTreeMap<PathBuf, (Vec<u8>, std::time::SystemTime)> {
    let mut out = std::collections::BTreeMap::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d)
            .expect("the run dir is readable")
            .flatten()
        {
            let p = e.path();
            let meta = std::fs::symlink_metadata(&p).expect("a listed file has metadata");
            if meta.is_dir() {
                todo.push(p);
            } else {
                let bytes = std::fs::read(&p).unwrap_or_default();
                out.insert(p, (bytes, meta.modified().expect("mtime is supported")));
            }
        }
    }
    out
}

/// SIGSTOP (`stop`) or SIGCONT every process whose command line contains all of `needles`.
pub fn stop_or_continue(needles: &[&str], stop: bool) -> usize {
    let pids = find_pids(needles);
    for &p in &pids {
        // SAFETY: kill(2) with a valid signal on a pid of this test's own run.
        unsafe {
            libc::kill(
                p as libc::pid_t,
                if stop { libc::SIGSTOP } else { libc::SIGCONT },
            );
        }
    }
    pids.len()
}

/// Check the fragment ledger of a learner summary: every row and the total balance
/// (`produced = trained + stale + rejected + unused + after_end + lost`), the total is the
/// sum of the rows, and `lost` is `lost` in all. Returns the total row.
pub fn assert_ledger_balanced(summary: &serde_json::Value, lost: u64) -> serde_json::Value {
    const COLUMNS: [&str; 6] = [
        "trained",
        "stale",
        "rejected",
        "unused",
        "after_end",
        "lost",
    ];
    let get = |r: &serde_json::Value, k: &str| -> u64 {
        r[k].as_u64()
            .unwrap_or_else(|| panic!("ledger row lacks {k}: {r}"))
    };
    let rows = summary["ledger"]
        .as_array()
        .unwrap_or_else(|| panic!("the summary has a ledger: {summary}"));
    let total = &summary["ledger_total"];
    for r in rows.iter().chain([total]) {
        let counted: u64 = COLUMNS.iter().map(|k| get(r, k)).sum();
        assert_eq!(get(r, "produced"), counted, "unbalanced ledger row: {r}");
    }
    for k in COLUMNS.iter().chain(&["produced"]) {
        let sum: u64 = rows.iter().map(|r| get(r, k)).sum();
        assert_eq!(
            get(total, k),
            sum,
            "the total's {k} is the rows' sum: {summary}"
        );
    }
    assert_eq!(get(total, "lost"), lost, "lost fragments: {total}");
    total.clone()
}
