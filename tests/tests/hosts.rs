//! The "hosts on one machine" harness of issue 18 ([`quadgain_tests::hosts`]) does what it
//! promises: each host has its own `/dev/shm` and `/tmp`, the links form a star that carries
//! TCP to host 0 and nowhere else, a cut fails connections and a heal restores them, the loss
//! and rate faults apply and go, a quadgain process on a host keeps its runtime directory in
//! the host's `/tmp`, and nothing is left when the harness is dropped (a panic included).
//! Every command runs under a watchdog. Without root each test says so and checks nothing.

use std::path::Path;
use std::process::ExitStatus;
use std::time::{Duration, Instant};

use quadgain_tests::hosts::Hosts;
use quadgain_tests::{Proc, bin, run_with_timeout, temp_dir, wait_until};

/// The TCP probe binary of this crate.
const PROBE: &str = env!("CARGO_BIN_EXE_qg-net-probe");
/// Port of the probe listeners.
const PORT: u16 = 7000;
/// Watchdog of one short command on a host.
const SHORT: Duration = Duration::from_secs(10);

/// Whether the tests can run here; says why not.
fn root() -> bool {
    !Hosts::skip()
}

/// Run `program args` on host `i` to its end (watchdog [`SHORT`]): status, stdout, stderr.
fn run_on(
    hosts: &Hosts,
    i: usize,
    name: &str,
    program: impl AsRef<std::ffi::OsStr>,
    args: &[&str],
    log: &Path,
) -> (ExitStatus, String, String) {
    run_with_timeout(name, hosts.command(i, program).args(args), log, SHORT)
}

/// `sh -c script` on host `i`; asserts it exits 0 and returns its stdout.
fn sh_on(hosts: &Hosts, i: usize, script: &str, log: &Path) -> String {
    let (st, out, err) = run_on(hosts, i, &format!("sh-{i}"), "sh", &["-c", script], log);
    assert!(st.success(), "on host {i}: {script}: {st}: {err}");
    out
}

/// A TCP connect from host `from` to `addr` (probe timeout `ms`): whether it got the greeting,
/// and the probe's stderr.
fn connect(
    hosts: &Hosts,
    from: usize,
    addr: std::net::Ipv4Addr,
    ms: u64,
    log: &Path,
) -> (bool, String) {
    let target = format!("{addr}:{PORT}");
    let ms = ms.to_string();
    let (st, _, err) = run_on(
        hosts,
        from,
        "connect",
        PROBE,
        &["connect", &target, &ms],
        log,
    );
    (st.success(), err)
}

/// A probe listener on host `i`, up when this returns.
fn listen(hosts: &Hosts, i: usize, log: &Path) -> Proc {
    let mut cmd = hosts.command(i, PROBE);
    cmd.args(["listen", &format!("0.0.0.0:{PORT}")]);
    let p = Proc::spawn(&format!("listen-{i}"), &mut cmd, log);
    assert!(
        p.wait_for_log("listening", SHORT),
        "listener on host {i}: {}",
        p.log()
    );
    p
}

/// The command line of process `pid`, arguments joined by spaces.
fn cmdline(pid: u32) -> String {
    let raw = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
    raw.split(|b| *b == 0)
        .filter(|a| !a.is_empty())
        .map(|a| String::from_utf8_lossy(a).into_owned())
        .collect::<Vec<_>>()
        .join(" ")
}

/// Whether process `pid` is alive (a zombie's cmdline is empty).
fn alive(pid: u32) -> bool {
    std::fs::read(format!("/proc/{pid}/cmdline")).is_ok_and(|c| !c.is_empty())
}

/// Names in `ip netns list`.
fn netns_list() -> String {
    let o = std::process::Command::new("ip")
        .args(["netns", "list"])
        .output()
        .unwrap();
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Pids of live processes whose mount namespace is `mnt` (a `mnt:[…]` link).
fn in_mount_ns(mnt: &Path) -> Vec<u32> {
    std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter_map(|e| e.file_name().to_string_lossy().parse::<u32>().ok())
        .filter(|p| std::fs::read_link(format!("/proc/{p}/ns/mnt")).is_ok_and(|l| l == mnt))
        .collect()
}

#[test]
fn each_host_has_its_own_dev_shm_and_tmp() {
    if !root() {
        return;
    }
    let log = temp_dir("hosts-fs");
    let hosts = Hosts::create("fs", 3);
    let f = format!("qg-hosts-{}", std::process::id());
    sh_on(
        &hosts,
        1,
        &format!("echo one > /dev/shm/{f} && echo one > /tmp/{f}"),
        &log,
    );
    // Another process on host 1 sees both files.
    let seen = sh_on(&hosts, 1, &format!("cat /dev/shm/{f} /tmp/{f}"), &log);
    assert_eq!(seen, "one\none\n");
    // Host 2 does not, and its own files of those names leave host 1's alone.
    sh_on(
        &hosts,
        2,
        &format!("test ! -e /dev/shm/{f} && test ! -e /tmp/{f}"),
        &log,
    );
    sh_on(
        &hosts,
        2,
        &format!("echo two > /dev/shm/{f} && echo two > /tmp/{f}"),
        &log,
    );
    let seen = sh_on(&hosts, 1, &format!("cat /dev/shm/{f} /tmp/{f}"), &log);
    assert_eq!(seen, "one\none\n");
    // Nor does the machine, which sees host 1's through the holder's root only.
    assert!(!Path::new("/dev/shm").join(&f).exists());
    assert!(!Path::new("/tmp").join(&f).exists());
    let on1 = std::fs::read_to_string(hosts.path_on(1, format!("/tmp/{f}"))).unwrap();
    assert_eq!(on1, "one\n");
    // And the machine's /tmp is not visible on a host.
    sh_on(&hosts, 1, &format!("test ! -e {}", log.display()), &log);

    // nsenter execs the program: the Proc's pid is the program's, in host 1's namespaces, and
    // killing the Proc's process group ends it.
    let mut cmd = hosts.command(1, "sleep");
    cmd.arg("1000");
    let sleeper = Proc::spawn("sleeper", &mut cmd, &log);
    let pid = sleeper.pid();
    assert!(
        wait_until(SHORT, || cmdline(pid) == "sleep 1000"),
        "nsenter did not exec sleep: {:?}",
        cmdline(pid)
    );
    assert!(
        hosts.pids(1).contains(&pid),
        "sleep runs in host 1's network namespace"
    );
    let mnt = |p: u32| std::fs::read_link(format!("/proc/{p}/ns/mnt")).unwrap();
    assert_eq!(
        mnt(pid),
        mnt(hosts.holder_pid(1)),
        "and in its mount namespace"
    );
    drop(sleeper);
    assert!(
        !alive(pid),
        "killing the Proc's group kills the program on the host"
    );
    assert!(!hosts.pids(1).contains(&pid));
}

#[test]
fn tcp_goes_from_a_host_to_host_0_only_and_faults_come_and_go() {
    if !root() {
        return;
    }
    let log = temp_dir("hosts-net");
    let hosts = Hosts::create("net", 3);
    let _l0 = listen(&hosts, 0, &log);
    let _l2 = listen(&hosts, 2, &log);
    let (ok, err) = connect(&hosts, 1, hosts.learner_addr(1), 2000, &log);
    assert!(ok, "host 1 → host 0: {err}");
    let (ok, err) = connect(&hosts, 0, hosts.addr_of(2), 2000, &log);
    assert!(ok, "host 0 → host 2: {err}");
    // Host 1 has no route to host 2 …
    let (ok, err) = connect(&hosts, 1, hosts.addr_of(2), 1000, &log);
    assert!(!ok, "host 1 reached host 2");
    assert!(err.contains("unreachable"), "{err}");
    // … and host 0 does not forward when host 1 routes through it.
    let route = std::process::Command::new("ip")
        .args(["-n", hosts.ns_name(1), "route", "add", "10.213.0.0/16"])
        .args(["via", &hosts.learner_addr(1).to_string()])
        .status()
        .unwrap();
    assert!(route.success());
    let (ok, _) = connect(&hosts, 1, hosts.addr_of(2), 1000, &log);
    assert!(!ok, "host 0 forwarded host 1's packets to host 2");

    // A cut fails a connect at once; a heal brings it back.
    hosts.cut(1).unwrap();
    let t0 = Instant::now();
    let (ok, err) = connect(&hosts, 1, hosts.learner_addr(1), 2000, &log);
    assert!(!ok, "host 1 reached host 0 over a cut link");
    assert!(
        t0.elapsed() < Duration::from_secs(5),
        "{:?}: {err}",
        t0.elapsed()
    );
    let (ok, _) = connect(&hosts, 0, hosts.addr_of(1), 1000, &log);
    assert!(!ok, "host 0 reached host 1 over a cut link");
    hosts.heal(1).unwrap();
    assert!(
        wait_until(Duration::from_secs(5), || connect(
            &hosts,
            1,
            hosts.learner_addr(1),
            1000,
            &log
        )
        .0),
        "host 1 → host 0 after heal"
    );
    let (ok, err) = connect(&hosts, 2, hosts.learner_addr(2), 1000, &log);
    assert!(ok, "host 2's link was never cut: {err}");

    // Full loss is a one-way cut (the SYN goes nowhere); removing it heals.
    hosts.drop_random(1, 100).unwrap();
    let (ok, _) = connect(&hosts, 1, hosts.learner_addr(1), 1000, &log);
    assert!(!ok, "host 1 got through 100 % loss");
    hosts.drop_random(1, 0).unwrap();
    let (ok, err) = connect(&hosts, 1, hosts.learner_addr(1), 2000, &log);
    assert!(ok, "0 % loss replaced 100 %: {err}");
    hosts.stop_dropping(1).unwrap();
    hosts.stop_dropping(1).unwrap();

    // A rate limit is a tbf on both ends, and goes again.
    let qdisc = |i: usize, dev: &str| {
        let o = std::process::Command::new("tc")
            .args(["-n", hosts.ns_name(i), "qdisc", "show", "dev", dev])
            .output()
            .unwrap();
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    hosts.rate_limit(1, "100mbit").unwrap();
    assert!(qdisc(0, "h1").contains("tbf") && qdisc(1, "h0").contains("tbf"));
    let (ok, err) = connect(&hosts, 1, hosts.learner_addr(1), 2000, &log);
    assert!(ok, "through the rate limit: {err}");
    hosts.unlimit(1).unwrap();
    assert!(!qdisc(0, "h1").contains("tbf") && !qdisc(1, "h0").contains("tbf"));
    hosts.unlimit(1).unwrap();
}

#[test]
fn a_quadgain_process_on_a_host_keeps_its_runtime_dir_in_the_hosts_tmp() {
    if !root() {
        return;
    }
    let log = temp_dir("hosts-rt");
    let hosts = Hosts::create("rt", 3);
    let dir = hosts.path_on(1, "/tmp/qg-run");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("test.toml"),
        "[run]\nmode = \"sync\"\njoin_grace_s = 30.0\n\n[ppo]\nn_steps = 8\nn_envs = 1\n\
         batch_size = 8\ntotal_timesteps = 8\nn_epochs = 1\n",
    )
    .unwrap();
    let mut cmd = hosts.command(1, bin("quadgain-learner"));
    cmd.args(["--run-id", "t-hostsrt", "--run-dir", "/tmp/qg-run/run"])
        .args(["--no-progress", "--config", "/tmp/qg-run/test.toml"]);
    let learner = Proc::spawn("learner", &mut cmd, &log);
    assert!(
        learner.wait_for_log("waiting for actors", Duration::from_secs(20)),
        "learner on host 1: {}",
        learner.log()
    );
    // The default of a root process with no XDG_RUNTIME_DIR, in host 1's /tmp.
    assert!(
        learner.log().contains("path=/tmp/quadgain-0/"),
        "the learner's runtime dir is not /tmp/quadgain-0: {}",
        learner.log()
    );
    let rt = hosts.path_on(1, "/tmp/quadgain-0");
    assert!(
        rt.join("domain.secret").is_file(),
        "no runtime dir in host 1's /tmp"
    );
    assert!(hosts.path_on(1, "/tmp/qg-run/run").is_dir());
    let shm = |p: &Path| -> Vec<String> {
        std::fs::read_dir(p)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect()
    };
    let on1 = shm(&hosts.path_on(1, "/dev/shm"));
    assert!(
        !on1.is_empty(),
        "the learner's iceoryx2 files are in host 1's /dev/shm"
    );
    assert!(shm(&hosts.path_on(2, "/dev/shm")).is_empty());
    assert!(!hosts.path_on(2, "/tmp/quadgain-0").exists());
    let machine = shm(Path::new("/dev/shm"));
    assert!(
        on1.iter().all(|f| !machine.contains(f)),
        "host 1's files are not the machine's"
    );
}

#[test]
fn dropping_the_hosts_leaves_no_namespace_mount_or_process() {
    if !root() {
        return;
    }
    let log = temp_dir("hosts-gone");
    let hosts = Hosts::create("gone", 3);
    let names: Vec<String> = (0..3).map(|i| hosts.ns_name(i).to_owned()).collect();
    let holders: Vec<u32> = (0..3).map(|i| hosts.holder_pid(i)).collect();
    let mnts: Vec<_> = holders
        .iter()
        .map(|p| std::fs::read_link(format!("/proc/{p}/ns/mnt")).unwrap())
        .collect();
    // An orphan on host 2, no Proc guards it: only the Drop of Hosts can end it. `setsid`
    // takes it out of sh's process group, which sh_on's Proc kills when sh has exited (in
    // that group the orphan died at once, and this assertion raced that kill).
    let out = sh_on(
        &hosts,
        2,
        "setsid sleep 1000 >/dev/null 2>&1 & echo $!",
        &log,
    );
    let orphan: u32 = out.trim().parse().unwrap();
    assert!(wait_until(SHORT, || cmdline(orphan) == "sleep 1000"));
    let listed = netns_list();
    assert!(
        names.iter().all(|n| listed.contains(n.as_str())),
        "{listed}"
    );
    drop(hosts);
    let listed = netns_list();
    assert!(
        names.iter().all(|n| !listed.contains(n.as_str())),
        "{listed}"
    );
    assert!(holders.iter().all(|&p| !alive(p)), "a holder is left");
    assert!(
        wait_until(SHORT, || !alive(orphan)),
        "the orphan on host 2 is left"
    );
    for m in &mnts {
        assert!(in_mount_ns(m).is_empty(), "processes left in {m:?}");
    }

    // A panicking test cleans up the same way.
    let (tx, rx) = std::sync::mpsc::channel();
    let r = std::thread::spawn(move || {
        let hosts = Hosts::create("panic", 2);
        tx.send((hosts.ns_name(0).to_owned(), hosts.holder_pid(0)))
            .unwrap();
        panic!("a test failing with hosts up");
    })
    .join();
    assert!(r.is_err());
    let (name, holder) = rx.recv().unwrap();
    assert!(!netns_list().contains(name.as_str()));
    assert!(!alive(holder));
}

#[test]
fn leftovers_of_dead_test_processes_are_swept() {
    if !root() {
        return;
    }
    // A namespace named as a dead process's: the pid of a child that has exited.
    let mut c = std::process::Command::new("true").spawn().unwrap();
    let dead = c.id();
    c.wait().unwrap();
    let name = format!("qgleft{dead}-0");
    let live = format!("qgleft{}-0", std::process::id());
    for n in [&name, &live] {
        let st = std::process::Command::new("ip")
            .args(["netns", "add", n])
            .status()
            .unwrap();
        assert!(st.success());
    }
    let removed = Hosts::remove_leftovers("left");
    let listed = netns_list();
    // Clean up the live one before asserting.
    let _ = std::process::Command::new("ip")
        .args(["netns", "del", &live])
        .status();
    assert_eq!(removed, vec![name.clone()]);
    assert!(!listed.contains(name.as_str()));
    assert!(
        listed.contains(live.as_str()),
        "a live owner's namespace is kept"
    );
}
