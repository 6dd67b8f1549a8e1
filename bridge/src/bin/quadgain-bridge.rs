//! The bridge process: parses its flags into a checked [`BridgeConfig`] (a bad value exits 2
//! naming the flag) and runs [`quadgain_bridge::serve`].
//!
//! It ends by itself after the run's end (exit 0), or at SIGINT/SIGTERM (exit 130); either
//! way it prints its summary as one JSON line on stdout.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use clap::Parser;
use quadgain_bridge::{BridgeConfig, Flags};
use quadgain_cli::exit::EXIT_CODES;
use quadgain_cli::{Failure, UsageContext, finish};

/// Carry one quadgain run between hosts over zenoh (TCP, TLS with mutual authentication).
#[derive(Parser, Debug)]
#[command(name = "quadgain-bridge", after_help = EXIT_CODES)]
struct Args {
    /// The run to serve.
    #[arg(long)]
    run_id: String,
    /// actor-host (serve the run's services to local actors) or learner-host (join the
    /// learner's services for remote actors).
    #[arg(long)]
    role: String,
    /// Endpoint to listen on, tcp/ADDR:PORT (repeatable).
    #[arg(long)]
    listen: Vec<String>,
    /// Endpoint to connect to, tcp/HOST:PORT (repeatable; retried until it answers).
    #[arg(long)]
    connect: Vec<String>,
    /// This host's certificate (PEM), signed by the deployment's CA.
    #[arg(long)]
    tls_cert: Option<PathBuf>,
    /// This host's private key (PEM).
    #[arg(long)]
    tls_key: Option<PathBuf>,
    /// The deployment's CA certificate (PEM); peers must show a certificate it signed.
    #[arg(long)]
    tls_ca: Option<PathBuf>,
    /// Plain TCP without authentication: anyone reaching the port is a peer. Only on a
    /// closed test network.
    #[arg(long)]
    insecure_plain_tcp: bool,
    /// Unacknowledged fragments and states an actor host holds before its actors wait.
    #[arg(long, default_value_t = 64)]
    window: usize,
    /// Seconds an actor host may be silent before the learner host closes its actors' nodes
    /// (the learner then sees them gone).
    #[arg(long, default_value_t = quadgain_bridge::config::DEFAULT_HOST_LEASE_S)]
    host_lease_s: f64,
    /// Actor host: keep the window's state (unacknowledged fragments and states) in this
    /// JSON file, rewritten at most every 100 ms while it changes.
    #[arg(long)]
    status_file: Option<PathBuf>,
}

fn main() -> ExitCode {
    quadgain_protocol::transport::owner_only_files();
    quadgain_cli::init_logging(None);
    finish("quadgain-bridge", run(Args::parse()))
}

fn run(a: Args) -> Result<(), Failure> {
    let config = BridgeConfig::from_flags(&Flags {
        run_id: a.run_id,
        role: a.role,
        listen: a.listen,
        connect: a.connect,
        tls_cert: a.tls_cert,
        tls_key: a.tls_key,
        tls_ca: a.tls_ca,
        insecure_plain_tcp: a.insecure_plain_tcp,
        window: a.window,
        host_lease_s: Some(a.host_lease_s),
        status_file: a.status_file,
    })
    .usage()?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .map_err(|e| anyhow::anyhow!("cannot install the signal handler: {e}"))?;
    }
    let report = quadgain_bridge::serve(&config, &stop)?;
    println!(
        "{}",
        serde_json::to_string(&report).expect("the report is plain numbers and always encodes")
    );
    if report.end == quadgain_bridge::End::Stopped {
        return Err(Failure::interrupted(anyhow::anyhow!(
            "stopped by a signal; unacknowledged fragments dropped: {}",
            report.unacked_fragments
        )));
    }
    Ok(())
}
