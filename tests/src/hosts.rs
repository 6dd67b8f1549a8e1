//! Several "hosts" on one machine for tests of quadgain across hosts (issue 18): each host is a
//! Linux network namespace with a mount namespace of its own (private `/dev/shm` and `/tmp`),
//! joined to host 0 by a veth pair, with faults (cut, random loss, rate limit) to inject.
//!
//! # What a host is
//!
//! Host `i` of `Hosts::create(tag, n)` is
//! - the network namespace `qg<tag><pid>-<i>` (`ip netns list` shows it), with `lo` up;
//! - a persistent mount namespace, held by a holder process (`sh`, waiting on a pipe from the
//!   test process, so it also ends when the test process dies however it dies), in which
//!   `/dev/shm` and `/tmp` are fresh tmpfs mounts. Every process started on the host with
//!   [`Hosts::command`] shares that host's `/dev/shm` and `/tmp`, and nothing in them with the
//!   machine or another host; the rest of the file system (the repository, `target/`) is the
//!   machine's.
//!
//! Host 0 is the learner host; host `i ≥ 1` is joined to it by one veth pair (a star): host 0's
//! end is `h<i>` with [`Hosts::learner_addr`]`(i)` = `10.213.<i>.1/30`, host `i`'s end is
//! `h0` with [`Hosts::addr_of`]`(i)` = `10.213.<i>.2/30`. Nothing forwards between the links
//! (a new namespace has `ip_forward` 0 and the hosts have no routes beyond their own link), so
//! host 1 cannot reach host 2. Interface names are per namespace, so they stay short (the
//! kernel's limit is 15 bytes) whatever the tag.
//!
//! # Processes on a host
//!
//! [`Hosts::command`] is `nsenter --mount=/proc/<holder>/ns/mnt --net=/run/netns/<ns> --
//! program` without `--fork`: nsenter enters the namespaces and execs the program, so the
//! program keeps the pid (and the process group) that [`crate::Proc::spawn`] gave nsenter, and
//! killing the Proc's process group kills the program. Its environment is cleared and only
//! `PATH` (and `RUST_LOG` when set) passed on; whatever else the program needs the caller adds
//! with `.env(..)`. Its working directory is `/` (entering a mount namespace resets it), so
//! give it absolute paths — and paths outside `/tmp`, or inside the host's own `/tmp`: the
//! machine's `/tmp` (where [`crate::temp_dir`] makes its directories) is not visible on a host.
//! [`Hosts::path_on`] names a file of a host's private `/tmp` or `/dev/shm` as the test
//! process sees it (through `/proc/<holder>/root`). Log files of [`crate::Proc::spawn`] are
//! opened by the test process, so they can stay in the machine's temp dir.
//!
//! A quadgain process on a host resolves its runtime directory with `XDG_RUNTIME_DIR` and
//! `QUADGAIN_RUNTIME_DIR` unset (the environment is cleared), so to the default
//! `/tmp/quadgain-<uid>` (`/tmp/quadgain-0` as root) of the host's private `/tmp`; its iceoryx2
//! files go to the host's private `/dev/shm`. Two hosts' runs therefore never see each other
//! over shared memory, as on real machines (the `hosts` test shows it with a learner).
//!
//! # Cleanup
//!
//! Dropping [`Hosts`] (also while a test panics) SIGKILLs every process in the hosts' network
//! namespaces (`ip netns pids`), the holders among them, and deletes the namespaces (their
//! veths and mounts go with them). Make the `Hosts` before the [`crate::Proc`]s that run on it,
//! so those are dropped (killed and reaped) first. A test process killed before its drop
//! leaves its namespaces in `/run/netns`; [`Hosts::remove_leftovers`] removes those of dead
//! test processes.
//!
//! Everything here needs root ([`Hosts::available`]); random loss needs `nft` (nftables).

use std::ffi::OsStr;
use std::net::Ipv4Addr;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::time::{Duration, Instant};

use crate::wait_until;

/// Longest a helper command (`ip`, `tc`, `nft`) may take before it is killed and failed.
const TOOL_TIMEOUT: Duration = Duration::from_secs(10);
/// Longest a holder may take to set up its mounts.
const HOLDER_TIMEOUT: Duration = Duration::from_secs(10);
/// Name of the nftables table the loss fault uses on a host.
const NFT_TABLE: &str = "qgfault";

/// One host: its network namespace and the holder of its mount namespace.
struct Host {
    ns: String,
    holder: Child,
    /// The write end of the holder's stdin: the holder exits at its EOF.
    _holder_stdin: Option<ChildStdin>,
}

/// `n` hosts on this machine (see the module docs); removed when dropped.
pub struct Hosts {
    hosts: Vec<Host>,
}

impl Hosts {
    /// Whether hosts can be made here: this process is root.
    pub fn available() -> bool {
        // SAFETY: geteuid(2) has no preconditions and cannot fail.
        unsafe { libc::geteuid() == 0 }
    }

    /// True (after saying so on stderr) when hosts cannot be made here: a test then checks
    /// nothing and returns.
    pub fn skip() -> bool {
        let skip = !Hosts::available();
        if skip {
            eprintln!("not root: cannot make network namespaces, this test checks nothing here");
        }
        skip
    }

    /// Make `n` hosts (indices `0..n`, `1 ≤ n ≤ 255`) named after `tag` (lowercase ASCII
    /// letters, unique among the tests of one test binary) and this process. Panics (after
    /// removing what it made) when a step fails, naming the step.
    pub fn create(tag: &str, n: usize) -> Hosts {
        assert!(
            !tag.is_empty() && tag.bytes().all(|b| b.is_ascii_lowercase()),
            "a hosts tag is lowercase ASCII letters (the owner's pid follows it): {tag:?}"
        );
        assert!((1..=255).contains(&n), "1 to 255 hosts, not {n}");
        assert!(Hosts::available(), "hosts need root");
        let pid = std::process::id();
        let mut hosts = Hosts { hosts: Vec::new() };
        for i in 0..n {
            let ns = format!("qg{tag}{pid}-{i}");
            // A namespace of an earlier process with this pid and tag.
            if Path::new("/run/netns").join(&ns).exists() {
                remove_namespace(&ns);
            }
            tool(Command::new("ip").args(["netns", "add", &ns])).unwrap_or_else(|e| panic!("{e}"));
            let (holder, stdin) = match start_holder(&ns) {
                Ok(h) => h,
                Err(e) => {
                    remove_namespace(&ns);
                    panic!("host {i}: {e}");
                }
            };
            hosts.hosts.push(Host {
                ns,
                holder,
                _holder_stdin: Some(stdin),
            });
            hosts
                .ip(i, &["link", "set", "lo", "up"])
                .unwrap_or_else(|e| panic!("{e}"));
        }
        for i in 1..n {
            let (ns0, nsi) = (hosts.hosts[0].ns.clone(), hosts.hosts[i].ns.clone());
            let h0 = format!("h{i}");
            tool(Command::new("ip").args([
                "link", "add", &h0, "netns", &ns0, "type", "veth", "peer", "name", "h0", "netns",
                &nsi,
            ]))
            .unwrap_or_else(|e| panic!("{e}"));
            let a0 = format!("{}/30", hosts.learner_addr(i));
            let ai = format!("{}/30", hosts.addr_of(i));
            for r in [
                hosts.ip(0, &["addr", "add", &a0, "dev", &h0]),
                hosts.ip(i, &["addr", "add", &ai, "dev", "h0"]),
                hosts.ip(0, &["link", "set", &h0, "up"]),
                hosts.ip(i, &["link", "set", "h0", "up"]),
            ] {
                r.unwrap_or_else(|e| panic!("{e}"));
            }
        }
        hosts
    }

    /// Number of hosts.
    pub fn len(&self) -> usize {
        self.hosts.len()
    }

    /// Whether there are no hosts (never, after [`Hosts::create`]).
    pub fn is_empty(&self) -> bool {
        self.hosts.is_empty()
    }

    /// Name of host `i`'s network namespace (`/run/netns/<name>`).
    pub fn ns_name(&self, i: usize) -> &str {
        &self.hosts[i].ns
    }

    /// Pid of the process holding host `i`'s mount namespace.
    pub fn holder_pid(&self, i: usize) -> u32 {
        self.hosts[i].holder.id()
    }

    /// Host `i`'s address (`i ≥ 1`) as host 0 sees it: `10.213.<i>.2`.
    pub fn addr_of(&self, i: usize) -> Ipv4Addr {
        assert!(
            (1..self.len()).contains(&i),
            "host {i} has no link to host 0"
        );
        Ipv4Addr::new(10, 213, i as u8, 2)
    }

    /// Host 0's address as host `i` (`i ≥ 1`) sees it: `10.213.<i>.1`.
    pub fn learner_addr(&self, i: usize) -> Ipv4Addr {
        assert!(
            (1..self.len()).contains(&i),
            "host {i} has no link to host 0"
        );
        Ipv4Addr::new(10, 213, i as u8, 1)
    }

    /// Path under which the test process sees path `p` (absolute) of host `i`'s file system,
    /// e.g. `path_on(1, "/tmp/quadgain-0")` for host 1's private runtime directory.
    pub fn path_on(&self, i: usize, p: impl AsRef<Path>) -> PathBuf {
        let p = p.as_ref();
        assert!(
            p.is_absolute(),
            "a path on a host is absolute: {}",
            p.display()
        );
        let rel = p.strip_prefix("/").expect("an absolute path starts at /");
        PathBuf::from(format!("/proc/{}/root", self.holder_pid(i))).join(rel)
    }

    /// A command that runs `program` on host `i` (see the module docs): through `nsenter`
    /// (which execs `program`, so the pid and process group are the program's), environment
    /// cleared but for `PATH` and `RUST_LOG` (when set); add arguments and variables to it.
    pub fn command(&self, i: usize, program: impl AsRef<OsStr>) -> Command {
        let mut c = Command::new("nsenter");
        c.arg(format!("--mount=/proc/{}/ns/mnt", self.holder_pid(i)))
            .arg(format!("--net=/run/netns/{}", self.hosts[i].ns))
            .arg("--")
            .arg(program)
            .env_clear();
        for k in ["PATH", "RUST_LOG"] {
            if let Some(v) = std::env::var_os(k) {
                c.env(k, v);
            }
        }
        c
    }

    /// Pids of the processes in host `i`'s network namespace (its holder among them).
    pub fn pids(&self, i: usize) -> Vec<u32> {
        netns_pids(&self.hosts[i].ns)
    }

    /// Cut host `i`'s link to host 0 (`i ≥ 1`): both ends of the veth down. Connections over
    /// it fail at once ("network unreachable": the link's route goes with it). [`Hosts::heal`]
    /// undoes it.
    pub fn cut(&self, i: usize) -> Result<(), String> {
        self.link(i, "down")
    }

    /// Bring host `i`'s link to host 0 back up (both ends), undoing [`Hosts::cut`]; the
    /// addresses stay, so connections work again at once.
    pub fn heal(&self, i: usize) -> Result<(), String> {
        self.link(i, "up")
    }

    /// Drop about `percent` % (0..=100) of the packets host `i` (`i ≥ 1`) sends over its link
    /// to host 0, at random (nftables `numgen random mod 100 < percent drop` on host `i`'s
    /// output to `h0`; 100 is a one-way cut). Replaces an earlier loss rule of host `i`; undo
    /// with [`Hosts::stop_dropping`]. Fails naming the tool when `nft` is not installed
    /// (`apt-get install -y nftables`).
    pub fn drop_random(&self, i: usize, percent: u8) -> Result<(), String> {
        assert!(percent <= 100, "a percentage, not {percent}");
        self.addr_of(i);
        self.stop_dropping(i)?;
        let chain = "{ type filter hook output priority 0 ; }";
        self.nft(i, &["add", "table", "inet", NFT_TABLE])?;
        self.nft(i, &["add", "chain", "inet", NFT_TABLE, "out", chain])?;
        let p = percent.to_string();
        let mut rule = vec!["add", "rule", "inet", NFT_TABLE, "out", "oifname", "h0"];
        // `numgen random mod 100` is 0..=99: at 100 % the rule drops without it.
        if percent < 100 {
            rule.extend(["numgen", "random", "mod", "100", "<", &p]);
        }
        rule.push("drop");
        self.nft(i, &rule)
    }

    /// Remove host `i`'s loss rule of [`Hosts::drop_random`] (if any).
    pub fn stop_dropping(&self, i: usize) -> Result<(), String> {
        // Adding an existing table is a no-op, so the delete always has a table to delete.
        self.nft(i, &["add", "table", "inet", NFT_TABLE])?;
        self.nft(i, &["delete", "table", "inet", NFT_TABLE])
    }

    /// Limit host `i`'s link to host 0 (`i ≥ 1`) to `rate` (a tc rate: `"100mbit"`) in both
    /// directions: a tbf qdisc on both ends of the veth (burst 64 kB, latency 50 ms, so a
    /// queue behind it adds some delay under load). Replaces an earlier limit; undo with
    /// [`Hosts::unlimit`].
    pub fn rate_limit(&self, i: usize, rate: &str) -> Result<(), String> {
        let h0 = format!("h{i}");
        self.addr_of(i);
        for (host, dev) in [(0, h0.as_str()), (i, "h0")] {
            self.tc(
                host,
                &[
                    "qdisc", "replace", "dev", dev, "root", "tbf", "rate", rate, "burst", "64kb",
                    "latency", "50ms",
                ],
            )?;
        }
        Ok(())
    }

    /// Limit only what host `i` (`i ≥ 1`) sends over its link to host 0 to `rate` (a tbf qdisc
    /// on host `i`'s end, as [`Hosts::rate_limit`]); undo with [`Hosts::unlimit`].
    pub fn rate_limit_out(&self, i: usize, rate: &str) -> Result<(), String> {
        self.addr_of(i);
        self.tc(
            i,
            &[
                "qdisc", "replace", "dev", "h0", "root", "tbf", "rate", rate, "burst", "16kb",
                "latency", "2s",
            ],
        )
    }

    /// Remove the limit of [`Hosts::rate_limit`] from host `i`'s link (if any).
    pub fn unlimit(&self, i: usize) -> Result<(), String> {
        let h0 = format!("h{i}");
        self.addr_of(i);
        for (host, dev) in [(0, h0.as_str()), (i, "h0")] {
            // Replacing by the default qdisc first makes the delete succeed when no limit is on.
            self.tc(host, &["qdisc", "replace", "dev", dev, "root", "pfifo"])?;
            self.tc(host, &["qdisc", "del", "dev", dev, "root"])?;
        }
        Ok(())
    }

    /// Remove the namespaces (and kill their processes) of hosts whose names start with
    /// `qg<tag_prefix>` and whose owner — the test process whose pid is in the name — is dead:
    /// what a killed test process left. Returns the names removed.
    pub fn remove_leftovers(tag_prefix: &str) -> Vec<String> {
        let prefix = format!("qg{tag_prefix}");
        let mut removed = Vec::new();
        for ns in netns_list() {
            let Some(rest) = ns.strip_prefix(&prefix) else {
                continue;
            };
            // `<rest of tag><pid>-<i>`: the tag is letters, so the pid is the digits before '-'.
            let Some((head, _)) = rest.rsplit_once('-') else {
                continue;
            };
            let digits: String = head
                .chars()
                .rev()
                .take_while(char::is_ascii_digit)
                .collect::<Vec<_>>()
                .into_iter()
                .rev()
                .collect();
            let Ok(owner) = digits.parse::<u32>() else {
                continue;
            };
            if owner != std::process::id() && !Path::new(&format!("/proc/{owner}")).exists() {
                remove_namespace(&ns);
                removed.push(ns);
            }
        }
        removed
    }

    /// `ip` with `args` in host `i`'s network namespace.
    fn ip(&self, i: usize, args: &[&str]) -> Result<(), String> {
        tool(
            Command::new("ip")
                .arg("-n")
                .arg(&self.hosts[i].ns)
                .args(args),
        )
    }

    /// `tc` with `args` in host `i`'s network namespace.
    fn tc(&self, i: usize, args: &[&str]) -> Result<(), String> {
        self.in_netns(i, "tc", args)
    }

    /// `nft` with `args` in host `i`'s network namespace.
    fn nft(&self, i: usize, args: &[&str]) -> Result<(), String> {
        if !on_path("nft") {
            return Err("nft is not installed (apt-get install -y nftables)".into());
        }
        self.in_netns(i, "nft", args)
    }

    /// `program args` in host `i`'s network namespace only (the machine's mounts).
    fn in_netns(&self, i: usize, program: &str, args: &[&str]) -> Result<(), String> {
        tool(
            Command::new("nsenter")
                .arg(format!("--net=/run/netns/{}", self.hosts[i].ns))
                .arg("--")
                .arg(program)
                .args(args),
        )
    }

    /// Both ends of host `i`'s link `up` or `down`.
    fn link(&self, i: usize, state: &str) -> Result<(), String> {
        let h0 = format!("h{i}");
        self.addr_of(i);
        self.ip(0, &["link", "set", &h0, state])?;
        self.ip(i, &["link", "set", "h0", state])
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for h in &mut self.hosts {
            // Closing the holder's stdin ends it; kill it anyway, with everything else there.
            h._holder_stdin = None;
            kill_netns_processes(&h.ns);
            let _ = h.holder.kill();
            let _ = h.holder.wait();
        }
        for h in &self.hosts {
            // Deleting a namespace deletes the veth ends in it, and so the pairs.
            if let Err(e) = tool(Command::new("ip").args(["netns", "del", &h.ns])) {
                eprintln!("hosts: {e}");
            }
        }
    }
}

/// Start the holder of namespace `ns`'s mount namespace and wait until its private tmpfs
/// mounts on `/dev/shm` and `/tmp` are in place.
fn start_holder(ns: &str) -> Result<(Child, ChildStdin), String> {
    use std::os::unix::process::CommandExt;
    // `ip netns exec` and `unshare` exec, so the child is the `sh`, which stays until its
    // stdin (a pipe from this process) reaches EOF.
    let script = "mount -t tmpfs none /dev/shm && mount -t tmpfs none /tmp && read _";
    let mut child = Command::new("ip")
        .args(["netns", "exec", ns, "unshare", "--mount", "--propagation"])
        .args(["private", "--", "sh", "-c", script])
        .process_group(0)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot start the mount holder of {ns}: {e}"))?;
    let stdin = child.stdin.take().expect("stdin was piped");
    let pid = child.id();
    let mut exited = None;
    let ready = wait_until(HOLDER_TIMEOUT, || {
        if let Ok(Some(st)) = child.try_wait() {
            exited = Some(st);
            return true;
        }
        private_tmpfs(pid, "/dev/shm") && private_tmpfs(pid, "/tmp")
    });
    if ready && exited.is_none() && own_mount_ns(pid) {
        return Ok((child, stdin));
    }
    let _ = child.kill();
    let out = child.wait_with_output();
    let err = out
        .map(|o| String::from_utf8_lossy(&o.stderr).into_owned())
        .unwrap_or_default();
    Err(format!(
        "the mount holder of {ns} did not set up private /dev/shm and /tmp within \
         {HOLDER_TIMEOUT:?} (exit {exited:?}): {err}"
    ))
}

/// Whether the top mount on `point` in process `pid`'s mount namespace is the holder's own
/// tmpfs (source `none`; the machine's tmpfs mounts have other sources).
fn private_tmpfs(pid: u32, point: &str) -> bool {
    let info = std::fs::read_to_string(format!("/proc/{pid}/mountinfo")).unwrap_or_default();
    // `id parent major:minor root point options [optional…] - fstype source super-options`;
    // a later line on the same point is mounted over the earlier ones.
    info.lines()
        .rfind(|l| l.split_whitespace().nth(4) == Some(point))
        .and_then(|l| l.split_once(" - "))
        .is_some_and(|(_, tail)| {
            let mut f = tail.split_whitespace();
            f.next() == Some("tmpfs") && f.next() == Some("none")
        })
}

/// Whether process `pid` is in a mount namespace other than this process's.
fn own_mount_ns(pid: u32) -> bool {
    let theirs = std::fs::read_link(format!("/proc/{pid}/ns/mnt"));
    let ours = std::fs::read_link("/proc/self/ns/mnt");
    matches!((theirs, ours), (Ok(a), Ok(b)) if a != b)
}

/// Names in `ip netns list`.
fn netns_list() -> Vec<String> {
    let out = Command::new("ip").args(["netns", "list"]).output();
    out.map(|o| {
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .filter_map(|l| l.split_whitespace().next().map(str::to_owned))
            .collect()
    })
    .unwrap_or_default()
}

/// Pids in network namespace `ns` (`ip netns pids`).
fn netns_pids(ns: &str) -> Vec<u32> {
    let out = Command::new("ip").args(["netns", "pids", ns]).output();
    out.map(|o| {
        String::from_utf8_lossy(&o.stdout)
            .split_whitespace()
            .filter_map(|p| p.parse().ok())
            .collect()
    })
    .unwrap_or_default()
}

/// SIGKILL every process in network namespace `ns` until none is left (5 s at most: a
/// process forking as it is killed is caught by the next round).
fn kill_netns_processes(ns: &str) {
    let me = std::process::id();
    let gone = wait_until(Duration::from_secs(5), || {
        let pids: Vec<u32> = netns_pids(ns).into_iter().filter(|&p| p != me).collect();
        for &p in &pids {
            // SAFETY: kill(2) with a valid signal on a process of a namespace this test made.
            unsafe {
                libc::kill(p as libc::pid_t, libc::SIGKILL);
            }
        }
        pids.is_empty()
    });
    if !gone {
        eprintln!("hosts: processes left in {ns}: {:?}", netns_pids(ns));
    }
}

/// Kill what runs in namespace `ns` and delete it.
fn remove_namespace(ns: &str) {
    kill_netns_processes(ns);
    if let Err(e) = tool(Command::new("ip").args(["netns", "del", ns])) {
        eprintln!("hosts: {e}");
    }
}

/// Whether `program` is an executable file in a directory of `PATH`.
fn on_path(program: &str) -> bool {
    use std::os::unix::fs::PermissionsExt;
    std::env::var_os("PATH").is_some_and(|path| {
        std::env::split_paths(&path).any(|d| {
            std::fs::metadata(d.join(program))
                .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
        })
    })
}

/// Run a short administration command (`ip`, `tc`, `nft`) within [`TOOL_TIMEOUT`]: `Ok` when
/// it exits 0, else an error with the command line and its stderr.
fn tool(cmd: &mut Command) -> Result<(), String> {
    let line = format!("{cmd:?}");
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("{line}: cannot start: {e}"))?;
    let t0 = Instant::now();
    // Its stderr is a few lines at most, so it cannot block on a full pipe.
    let done = wait_until(TOOL_TIMEOUT, || matches!(child.try_wait(), Ok(Some(_))));
    if !done {
        let _ = child.kill();
    }
    let out = child
        .wait_with_output()
        .map_err(|e| format!("{line}: {e}"))?;
    if !done {
        return Err(format!("{line}: no exit within {:?}", t0.elapsed()));
    }
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "{line}: {}: {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}
