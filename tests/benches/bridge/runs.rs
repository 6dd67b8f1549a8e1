//! One measured run of the paper config (async, 2 actors) on the hosts harness: local (learner
//! and actors on host 0) or bridged (learner and a learner-host bridge on host 0, an actor-host
//! bridge and the actors on host 1), with what it cost read from outside the processes.

use std::path::Path;
use std::time::{Duration, Instant};

use quadgain_tests::across::{self, Auth};
use quadgain_tests::hosts::Hosts;
use quadgain_tests::{Proc, bin};

use crate::probe::{cpu_s, exited_unreaped, link_bytes, wait_exit};

/// Actors of every run (the brief's paper config, async, 2 actors).
pub const ACTORS: u32 = 2;
/// Steps per environment per update (the paper's `n_steps`).
pub const N_STEPS: u64 = 2048;
/// The paper's `total_timesteps`.
pub const PAPER_TIMESTEPS: u64 = 240_000;
/// Longest the actors may take to exit after the learner's summary.
const ACTORS_EXIT: Duration = Duration::from_secs(30);
/// Longest the learner may take to come up.
const LEARNER_UP: Duration = Duration::from_secs(30);

/// Where the run's processes go.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Everything on host 0, over iceoryx2 only.
    Local,
    /// The actors on host 1, carried by two `quadgain-bridge`s over the veth (plain TCP).
    Bridged,
}

impl Kind {
    /// Lowercase name, for tables, JSON and file names.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Local => "local",
            Kind::Bridged => "bridged",
        }
    }
}

/// The config text of every run: the paper's defaults but async with 2 actors (2
/// environments per update), `total_timesteps` as given, and 20 s of join grace (the bridges'
/// discovery takes a moment; the steady rate below excludes the first update anyway).
pub fn config_text(total_timesteps: u64) -> String {
    format!(
        "[run]\nmode = \"async\"\nactors = {ACTORS}\njoin_grace_s = 20.0\n\n\
         [ppo]\nn_envs = {ACTORS}\nn_steps = {N_STEPS}\ntotal_timesteps = {total_timesteps}\n"
    )
}

/// What one run measured.
#[derive(Debug, Clone)]
pub struct Figures {
    /// Local or bridged.
    pub kind: Kind,
    /// Repetition index of its kind.
    pub rep: usize,
    /// The learner's summary.
    pub summary: serde_json::Value,
    /// Steady env steps/s: steps between the first and the last update over the wall time
    /// between them (start-up, joining and the bridges' discovery excluded).
    pub steps_per_s: f64,
    /// CPU time of the learner, s (its zombie's final figure).
    pub learner_cpu_s: f64,
    /// CPU time of the learner-host and the actor-host bridge, s (bridged only): the last
    /// sample before they exited or were killed.
    pub bridge_cpu_s: Option<(f64, f64)>,
    /// Whether each bridge had exited by itself by the time the actors were gone.
    pub bridge_exited: Option<(bool, bool)>,
    /// Bytes host 1 sent to host 0 and received from it over the veth during the run
    /// (bridged only; IP, TCP and zenoh overhead included).
    pub link_bytes: Option<(u64, u64)>,
    /// Actors that had not exited [`ACTORS_EXIT`] after the learner (then killed).
    pub actors_left: usize,
}

impl Figures {
    /// A number of the learner's summary (`path` of object keys), NaN if absent.
    pub fn num(&self, path: &[&str]) -> f64 {
        let mut v = &self.summary;
        for k in path {
            v = &v[*k];
        }
        v.as_f64().unwrap_or(f64::NAN)
    }
}

/// The hosts, the log directory and the limits the runs share.
pub struct Setup<'a> {
    /// Two hosts: 0 the learner host, 1 the actor host.
    pub hosts: &'a Hosts,
    /// Where every process's stderr goes (on the machine's file system).
    pub log: &'a Path,
    /// The run config's text.
    pub config: String,
    /// Watchdog of one run.
    pub timeout: Duration,
    /// How the bridges authenticate (TLS: over QUIC, credentials on each host).
    pub auth: Auth,
}

/// Run `kind` once as run `name` (unique in this bench); a bridged run's learner-host bridge
/// listens on `port`. Every process of the run is killed when this returns, whatever it
/// returns; an error says what failed, with the log of the process concerned.
pub fn measure(
    s: &Setup,
    kind: Kind,
    rep: usize,
    name: &str,
    port: u16,
) -> Result<Figures, String> {
    let deadline = Instant::now() + s.timeout;
    let hosts = s.hosts;
    let dir = format!("/tmp/qgbench/{name}");
    let dir_seen = hosts.path_on(0, &dir);
    std::fs::create_dir_all(&dir_seen).map_err(|e| format!("{}: {e}", dir_seen.display()))?;
    let cfg = format!("{dir}/run.toml");
    std::fs::write(hosts.path_on(0, &cfg), &s.config).map_err(|e| format!("{cfg}: {e}"))?;
    let run_dir = format!("{dir}/run");
    let id = format!("bb-{name}-{}", std::process::id());
    let spawn = |host: usize, what: &str, program: &str, args: &[String]| {
        let mut c = hosts.command(host, bin(program));
        c.args(args);
        Proc::spawn(&format!("{name}-{what}"), &mut c, s.log)
    };
    let strs = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();

    let bytes0 = match kind {
        Kind::Bridged => Some(link_bytes(hosts, 1)?),
        Kind::Local => None,
    };
    let mut learner = spawn(
        0,
        "learner",
        "quadgain-learner",
        &strs(&[
            "--run-id",
            &id,
            "--run-dir",
            &run_dir,
            "--no-progress",
            "--config",
            &cfg,
        ]),
    );
    if !learner.wait_for_log("waiting for actors", LEARNER_UP) {
        return Err(format!(
            "{name}: the learner did not come up: {}",
            learner.log()
        ));
    }
    let mut bridges = Vec::new();
    let actor_host = match kind {
        Kind::Local => 0,
        Kind::Bridged => {
            let auth = across::auth_args(s.auth);
            let auth: Vec<&str> = auth.iter().map(String::as_str).collect();
            let common = [&["--run-id", &id][..], &auth].concat();
            let listen = format!("tcp/0.0.0.0:{port}");
            let connect = format!("tcp/{}:{port}", hosts.learner_addr(1));
            let b0 = [
                &common[..],
                &["--role", "learner-host", "--listen", &listen],
            ]
            .concat();
            let b1 = [
                &common[..],
                &["--role", "actor-host", "--connect", &connect],
            ]
            .concat();
            bridges.push(spawn(0, "bridge-0", "quadgain-bridge", &strs(&b0)));
            bridges.push(spawn(1, "bridge-1", "quadgain-bridge", &strs(&b1)));
            1
        }
    };
    let mut actors: Vec<Proc> = (0..ACTORS)
        .map(|a| {
            let args = strs(&["--run-id", &id, "--actor-id", &a.to_string()]);
            spawn(actor_host, &format!("actor-{a}"), "quadgain-actor", &args)
        })
        .collect();

    // The bridges' CPU, sampled while the run goes on: the last sample stands if one exits.
    let mut bridge_cpu = vec![0.0f64; bridges.len()];
    let mut last_sample = Instant::now() - Duration::from_secs(1);
    let mut sample = |bridges: &[Proc], force: bool| {
        if force || last_sample.elapsed() >= Duration::from_millis(200) {
            last_sample = Instant::now();
            for (b, c) in bridges.iter().zip(bridge_cpu.iter_mut()) {
                if let Some(x) = cpu_s(b.pid()) {
                    *c = x;
                }
            }
        }
    };
    if !wait_exit(learner.pid(), deadline, || sample(&bridges, false)) {
        return Err(format!(
            "watchdog: {name} did not finish within {:?}; learner log:\n{}",
            s.timeout,
            tail(&learner.log())
        ));
    }
    let learner_cpu_s = cpu_s(learner.pid()).unwrap_or(f64::NAN);
    let (st, out) = learner.expect_exit(Duration::from_secs(5));
    if !st.success() {
        return Err(format!(
            "{name}: the learner failed ({st}): {}",
            tail(&learner.log())
        ));
    }
    let summary: serde_json::Value = serde_json::from_str(out.trim())
        .map_err(|e| format!("{name}: the learner's summary is not JSON ({e}): {out}"))?;
    let actors_deadline = deadline.min(Instant::now() + ACTORS_EXIT);
    let mut actors_left = 0;
    for a in &mut actors {
        if !wait_exit(a.pid(), actors_deadline, || sample(&bridges, false)) {
            actors_left += 1;
            eprintln!(
                "{name}: {} still running {ACTORS_EXIT:?} after the learner",
                a.name
            );
        }
    }
    sample(&bridges, true);
    let link = match bytes0 {
        Some((tx0, rx0)) => {
            let (tx1, rx1) = link_bytes(hosts, 1)?;
            Some((tx1.saturating_sub(tx0), rx1.saturating_sub(rx0)))
        }
        None => None,
    };
    let exited: Vec<bool> = bridges.iter().map(|b| exited_unreaped(b.pid())).collect();
    drop(bridges);
    drop(actors);

    let metrics_path = hosts.path_on(0, format!("{run_dir}/metrics.jsonl"));
    let metrics = std::fs::read_to_string(&metrics_path)
        .map_err(|e| format!("{}: {e}", metrics_path.display()))?;
    let steps_per_s = steady_rate(&metrics)
        .ok_or_else(|| format!("{name}: fewer than 2 updates in {}", metrics_path.display()))?;
    Ok(Figures {
        kind,
        rep,
        summary,
        steps_per_s,
        learner_cpu_s,
        bridge_cpu_s: (kind == Kind::Bridged).then(|| (bridge_cpu[0], bridge_cpu[1])),
        bridge_exited: (kind == Kind::Bridged).then(|| (exited[0], exited[1])),
        link_bytes: link,
        actors_left,
    })
}

/// Steps between the first and the last line of `metrics.jsonl` over the wall time between
/// them; `None` with fewer than two lines.
fn steady_rate(metrics: &str) -> Option<f64> {
    let at = |l: &str| -> Option<(f64, f64)> {
        let v: serde_json::Value = serde_json::from_str(l).ok()?;
        Some((v["env_steps"].as_f64()?, v["wall_s"].as_f64()?))
    };
    let lines: Vec<&str> = metrics.lines().filter(|l| !l.trim().is_empty()).collect();
    if lines.len() < 2 {
        return None;
    }
    let ((s0, t0), (s1, t1)) = (at(lines[0])?, at(lines[lines.len() - 1])?);
    Some((s1 - s0) / (t1 - t0))
}

/// The last 40 lines of a log.
fn tail(log: &str) -> String {
    let lines: Vec<&str> = log.lines().collect();
    lines[lines.len().saturating_sub(40)..].join("\n")
}
