//! A quadgain run across the hosts of [`crate::hosts::Hosts`] for cross-process tests: the
//! learner and a learner-host bridge on host 0, actor-host bridges and actors on the others,
//! their files in the hosts' private `/tmp`, TLS credentials made with `quadgain-certs`.

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::hosts::Hosts;
use crate::{Proc, bin, metrics};

/// Port of the learner host's bridge.
pub const PORT: u16 = 7447;
/// The run's directory on host 0 (in its private `/tmp`).
pub const RUN_DIR: &str = "/tmp/qg-run/run";
/// The run's config on host 0.
const CONFIG: &str = "/tmp/qg-run/test.toml";
/// Where each host keeps its credentials (in its private `/tmp`).
const CERTS: &str = "/tmp/qg-certs";

/// How the bridges authenticate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Auth {
    /// `--insecure-plain-tcp`.
    Plain,
    /// Certificates of one deployment CA, made by [`make_credentials`].
    Tls,
}

/// Make a deployment CA and a certificate for every host of `hosts` (named `h<i>`, for its
/// addresses), and copy each host's own files and the CA into its `/tmp/qg-certs`. With
/// `skip`, that host gets a certificate of a CA of its own instead (an outsider).
pub fn make_credentials(hosts: &Hosts, log: &Path, skip: Option<usize>) {
    let run = |dir: &str, names: Vec<String>| {
        let mut c = hosts.command(0, bin("quadgain-certs"));
        c.args(["--out", dir]);
        for n in names {
            c.args(["--host", &n]);
        }
        let mut p = Proc::spawn("certs", &mut c, log);
        let (st, _) = p.expect_exit(Duration::from_secs(30));
        assert!(st.success(), "quadgain-certs: {}", p.log());
    };
    let names = |i: usize| -> String {
        if i == 0 {
            let mut all = vec!["h0".to_owned()];
            all.extend((1..hosts.len()).map(|k| hosts.learner_addr(k).to_string()));
            all.join(",")
        } else {
            format!("h{i},{}", hosts.addr_of(i))
        }
    };
    run(
        "/tmp/qg-ca",
        (0..hosts.len())
            .filter(|&i| Some(i) != skip)
            .map(names)
            .collect(),
    );
    if let Some(o) = skip {
        run("/tmp/qg-ca-other", vec![names(o)]);
    }
    for i in 0..hosts.len() {
        let from = hosts.path_on(
            0,
            if Some(i) == skip {
                "/tmp/qg-ca-other"
            } else {
                "/tmp/qg-ca"
            },
        );
        let to = hosts.path_on(i, CERTS);
        std::fs::create_dir_all(&to).expect("a host's /tmp is writable");
        for (src, dst) in [
            (format!("h{i}.pem"), "host.pem"),
            (format!("h{i}.key"), "host.key"),
            ("ca.pem".to_owned(), "ca.pem"),
        ] {
            std::fs::copy(from.join(&src), to.join(dst))
                .unwrap_or_else(|e| panic!("copy {src} to host {i}: {e}"));
        }
    }
}

/// The authentication flags of a bridge (TLS: the files [`make_credentials`] put on its host).
pub fn auth_args(auth: Auth) -> Vec<String> {
    match auth {
        Auth::Plain => vec!["--insecure-plain-tcp".into()],
        Auth::Tls => ["cert", "key", "ca"]
            .iter()
            .zip(["host.pem", "host.key", "ca.pem"])
            .flat_map(|(f, file)| [format!("--tls-{f}"), format!("{CERTS}/{file}")])
            .collect(),
    }
}

/// Write `config` to host 0 and start the learner of run `id` there; waits until it waits
/// for actors.
pub fn start_learner(hosts: &Hosts, id: &str, config: &str, log: &Path) -> Proc {
    let dir = hosts.path_on(0, "/tmp/qg-run");
    std::fs::create_dir_all(&dir).expect("host 0's /tmp is writable");
    std::fs::write(hosts.path_on(0, CONFIG), config).expect("host 0's /tmp is writable");
    let mut c = hosts.command(0, bin("quadgain-learner"));
    c.args(["--run-id", id, "--run-dir", RUN_DIR, "--no-progress"])
        .args(["--config", CONFIG]);
    let learner = Proc::spawn("learner", &mut c, log);
    assert!(
        learner.wait_for_log("waiting for actors", Duration::from_secs(30)),
        "learner on host 0: {}",
        learner.log()
    );
    learner
}

/// Start the bridge of host `i` (learner host for 0, else actor host connecting to host 0),
/// logging as `name`, with `extra` flags.
pub fn start_bridge(
    hosts: &Hosts,
    i: usize,
    id: &str,
    auth: Auth,
    extra: &[String],
    name: &str,
    log: &Path,
) -> Proc {
    let mut c = hosts.command(i, bin("quadgain-bridge"));
    c.args(["--run-id", id]).args(auth_args(auth));
    if i == 0 {
        c.args(["--role", "learner-host", "--listen"])
            .arg(format!("tcp/0.0.0.0:{PORT}"));
    } else {
        c.args(["--role", "actor-host", "--connect"])
            .arg(format!("tcp/{}:{PORT}", hosts.learner_addr(i)));
    }
    c.args(extra);
    Proc::spawn(name, &mut c, log)
}

/// Start actor `actor` of run `id` on host `h`; it waits up to 60 s for its host's services
/// (a bridge may be restarting).
pub fn start_actor(hosts: &Hosts, h: usize, id: &str, actor: u32, log: &Path) -> Proc {
    let mut c = hosts.command(h, bin("quadgain-actor"));
    c.args(["--run-id", id, "--actor-id", &actor.to_string()])
        .args(["--learner-timeout-s", "60"]);
    Proc::spawn(&format!("actor-{actor}"), &mut c, log)
}

/// Updates the learner on host 0 has recorded so far.
pub fn updates_done(hosts: &Hosts) -> usize {
    metrics(&hosts.path_on(0, RUN_DIR)).len()
}

/// A file of host `i`'s private `/tmp`, as the test process sees it.
pub fn host_file(hosts: &Hosts, i: usize, name: &str) -> PathBuf {
    hosts.path_on(i, format!("/tmp/{name}"))
}
