//! `quadgain-certs`: makes a deployment's throwaway TLS credentials (a CA, one certificate and
//! key per host) for the bridges' `--tls-cert/--tls-key/--tls-ca` ([`quadgain_bridge::certs`]).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use quadgain_bridge::certs::{self, HostSpec};
use quadgain_cli::exit::EXIT_CODES;
use quadgain_cli::{Failure, UsageContext, finish};

/// Make a deployment CA and one certificate + key per host, owner-only files in DIR.
#[derive(Parser, Debug)]
#[command(name = "quadgain-certs", after_help = EXIT_CODES)]
struct Args {
    /// Directory to write into (created 0700; files 0600; nothing is overwritten).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// A host, by the names or IP addresses its peers use for it (comma-separated; the first
    /// names its files <NAME>.pem and <NAME>.key). Repeat for every host, the learner host
    /// included.
    #[arg(long, value_name = "NAME_OR_IP[,…]", required = true)]
    host: Vec<String>,
}

fn main() -> ExitCode {
    finish("quadgain-certs", run(Args::parse()))
}

fn run(a: Args) -> Result<(), Failure> {
    let hosts = a
        .host
        .iter()
        .map(|h| HostSpec::parse(h))
        .collect::<Result<Vec<_>, _>>()
        .usage()?;
    let deployment = certs::generate(&hosts).usage()?;
    let files = certs::write(&deployment, &a.out)?;
    for f in &files {
        eprintln!("quadgain-certs: wrote {}", f.display());
    }
    eprintln!(
        "quadgain-certs: copy ca.pem and a host's own .pem and .key to each host (owner-only); \
         valid {} days; the CA's key was not kept",
        certs::VALIDITY_DAYS
    );
    Ok(())
}
