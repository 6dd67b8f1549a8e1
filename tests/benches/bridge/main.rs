//! Local vs bridged (issue 18 item 6): the paper config, async with 2 actors, run on one host
//! and across two hosts of the hosts harness (`quadgain-bridge` on each), interleaved in one
//! invocation; env steps/s, fragment and weights latencies, bytes on the veth per env step and
//! the bridges' CPU per fragment, as a table (stdout) and JSON. `docs/bridge-bench.md` has the
//! figures and what they project to. `cargo bench --workspace --bench bridge [-- flags]`.

mod args;
mod probe;
mod report;
mod runs;

use std::time::Duration;

use quadgain_tests::across::Auth;
use quadgain_tests::hosts::Hosts;
use quadgain_tests::{bin, bin_dir, temp_dir};

use args::Args;
use runs::{Kind, Setup};

/// First port of the learner-host bridge; run `k` listens on `PORT + k` (no reuse of a port
/// a killed bridge may still hold).
const PORT: u16 = 7447;

fn main() {
    if let Err(e) = run() {
        eprintln!("bridge bench: {e}");
        std::process::exit(1);
    }
}

/// The whole benchmark; an error names what failed (every child is killed by then).
fn run() -> Result<(), String> {
    let target = bin_dir()
        .parent()
        .map(|p| p.to_path_buf())
        .ok_or("the binaries' directory has a parent (target/)")?;
    let args = Args::parse(std::env::args().skip(1), target.join("bridge-bench.json"))?;
    if !Hosts::available() {
        return Err("needs root (network namespaces)".into());
    }
    if !bin("quadgain-bridge").exists() {
        return Err("quadgain-bridge is missing: cargo build --release -p quadgain-bridge".into());
    }
    let timesteps = args.updates.map_or(runs::PAPER_TIMESTEPS, |u| {
        u * runs::N_STEPS * u64::from(runs::ACTORS)
    });
    let config = runs::config_text(timesteps);
    let context_before = machine();
    Hosts::remove_leftovers("bench");
    let log = temp_dir("bridge-bench");
    let hosts = Hosts::create("bench", 2);
    let auth = if args.quic { Auth::Tls } else { Auth::Plain };
    if auth == Auth::Tls {
        quadgain_tests::across::make_credentials(&hosts, &log, None);
    }
    let setup = Setup {
        hosts: &hosts,
        log: &log,
        config: config.clone(),
        timeout: Duration::from_secs(args.run_timeout_s),
        auth,
    };
    let mut figures = Vec::new();
    for rep in 0..args.reps {
        // Alternate which kind goes first, so a drift of the machine's load favours neither.
        let order = if rep % 2 == 0 {
            [Kind::Local, Kind::Bridged]
        } else {
            [Kind::Bridged, Kind::Local]
        };
        for kind in order {
            let name = format!("{}-{rep}", kind.name());
            let port = PORT + figures.len() as u16;
            eprintln!("bridge bench: {name} …");
            let f = runs::measure(&setup, kind, rep, &name, port)?;
            eprintln!(
                "bridge bench: {name}: {:.0} env steps/s, {} updates",
                f.steps_per_s,
                f.num(&["updates"])
            );
            figures.push(f);
        }
    }
    drop(hosts);
    let rows = report::rows(&figures);
    let table = report::table(&rows);
    println!("{table}");
    let context = serde_json::json!({
        "command": std::env::args().collect::<Vec<_>>(),
        "reps": args.reps,
        "config": config,
        "step_record_bytes": size_of::<quadgain_protocol::message::StepRecord>(),
        "weights_payload_bytes": 4 * quadgain_protocol::layout::N_PARAMS,
        "machine_before": context_before,
        "machine_after": machine(),
    });
    let json = report::json(context, &rows, &figures);
    let text = serde_json::to_string_pretty(&json).map_err(|e| format!("JSON: {e}"))?;
    std::fs::write(&args.json, text).map_err(|e| format!("{}: {e}", args.json.display()))?;
    println!("JSON: {}", args.json.display());
    Ok(())
}

/// The machine as it was: date (UTC), kernel, cores, load average, CPU model.
fn machine() -> serde_json::Value {
    let sh = |cmd: &str, args: &[&str]| {
        std::process::Command::new(cmd)
            .args(args)
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
            .unwrap_or_default()
    };
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = cpuinfo
        .lines()
        .find_map(|l| l.strip_prefix("model name"))
        .map(|m| m.trim_start_matches([' ', '\t', ':']).to_owned());
    serde_json::json!({
        "date_utc": sh("date", &["-u", "+%Y-%m-%dT%H:%M:%SZ"]),
        "kernel": sh("uname", &["-r"]),
        "cores": std::thread::available_parallelism().map_or(0, |n| n.get()),
        "cpu": model,
        "loadavg": std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim(),
    })
}
