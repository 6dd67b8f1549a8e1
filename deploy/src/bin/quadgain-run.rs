//! `quadgain-run`: the launcher behind `deploy/run-local.sh` — trains with a learner and N actor
//! processes, then evaluates the final policy.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use quadgain_cli::{Failure, finish};
use quadgain_deploy::bridge::BridgeFlags;
use quadgain_deploy::housekeeping::{
    CLEAN_SWEEP_LIMIT, LAUNCH_SWEEP_LIMIT, SweepTimedOut, sweep_within,
};
use quadgain_deploy::launch::{ActorNice, LaunchError, evaluate_run, launch};
use quadgain_deploy::ledger_table::ledger_table;
use quadgain_deploy::run_request::{RunRequest, RunRequestError};
use quadgain_learner::run_config::Mode;
use quadgain_protocol::run_dir::RunDir;
use quadgain_protocol::transport::{EMPTY_SEGMENT_REMOVED, RunDomain, SweepReport};

/// Train the paper's PPO gain scheduler with separate actor processes and evaluate it.
#[derive(Debug, Parser)]
#[command(name = "run-local.sh", version, after_help = quadgain_cli::exit::EXIT_CODES)]
struct Args {
    /// Actor processes, 0..=64 (0: the learner waits for actors started by hand).
    #[arg(long)]
    actors: Option<usize>,
    /// Environments per actor, 1..=32.
    #[arg(long)]
    envs_per_actor: Option<usize>,
    /// sync (the paper's semantics) or async.
    #[arg(long)]
    mode: Option<Mode>,
    /// Total steps to train for, rounded up to whole updates: environment steps, or with
    /// `ppo.action_repeat` > 1 (deploy/real-mix.toml) the policy's decisions
    /// (`ppo.total_timesteps`).
    #[arg(long)]
    steps: Option<u64>,
    /// Seed of the run.
    #[arg(long)]
    seed: Option<u64>,
    /// Run directory [default: runs/<UTC timestamp>].
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Run id [default: derived from the run directory; with --resume, the id the run was last
    /// launched with (launches.jsonl)].
    #[arg(long)]
    run_id: Option<String>,
    /// Continue the run in DIR from its latest checkpoint, with its saved configuration: flags
    /// that would change the run (--seed, --steps, --mode, --envs-per-actor, --config,
    /// --run-dir, --actors with another batch shape) are refused unless they give its values.
    /// A run that is complete is left as it is (exit 0).
    #[arg(long, value_name = "DIR")]
    resume: Option<PathBuf>,
    /// TOML configuration; the flags above override it [default: the built-in settings, the
    /// paper's; deploy/run-local.sh passes deploy/paper.toml].
    #[arg(long)]
    config: Option<PathBuf>,
    /// Skip the evaluation after training.
    #[arg(long)]
    no_eval: bool,
    /// Restart an actor that crashes while training goes on (back-off 0.5 s doubling to 8 s;
    /// same actor id).
    #[arg(long)]
    restart_actors: bool,
    /// Start the live evaluator beside the run: every new policy version is scored as it is
    /// broadcast (the newest when behind) into RUN_DIR/eval_curve.jsonl.
    #[arg(long)]
    live_eval: bool,
    /// Niceness added to the actor processes, 0..=19 [default: 19 in async mode, where actors
    /// and the two-thread update share the cores; 0 in sync mode].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u8).range(0..=19))]
    actor_nice: Option<u8>,
    /// Remove the iceoryx2 resources (`/dev/shm`, the user's runtime directory) of every quadgain run on
    /// this host that no process serves and that has not changed for a minute, then exit.
    /// Runs that did not finish keep theirs for `--resume` unless `--all`.
    #[arg(long, conflicts_with_all = [
        "resume", "run_dir", "config", "actors", "envs_per_actor", "mode", "steps", "seed",
        "run_id", "no_eval", "restart_actors", "live_eval", "actor_nice", "bridge_listen",
        "remote_actors", "tls_cert", "tls_key", "tls_ca", "insecure_plain_tcp",
    ])]
    clean: bool,
    /// With `--clean`: also remove unfinished runs' resume state (the session token and the
    /// actors' sampler positions; their checkpoints stay and `--resume` still works, with
    /// sampler streams restarted from the seed).
    #[arg(long)]
    all: bool,
    /// Also start a learner-host bridge listening on tcp/ADDR:PORT (e.g. tcp/0.0.0.0:7447) for
    /// actors on other hosts (deploy/run-actors.sh there); needs --tls-cert, --tls-key and
    /// --tls-ca, or --insecure-plain-tcp. Open that TCP port in the firewall.
    #[arg(long, value_name = "tcp/ADDR:PORT")]
    bridge_listen: Option<String>,
    /// Actors on other hosts, joining through the bridge: the learner expects the sum of
    /// --actors (local) and --remote-actors; the remote ones take the ids after the local
    /// ones. 0..=1024 minus the local actors (a run has at most 1024 actors across hosts).
    #[arg(long, value_name = "M")]
    remote_actors: Option<usize>,
    /// The bridge's certificate (PEM; quadgain-certs makes one per host).
    #[arg(long, value_name = "FILE")]
    tls_cert: Option<PathBuf>,
    /// The bridge's private key (PEM).
    #[arg(long, value_name = "FILE")]
    tls_key: Option<PathBuf>,
    /// The deployment's CA certificate (PEM); actor hosts must show a certificate it signed.
    #[arg(long, value_name = "FILE")]
    tls_ca: Option<PathBuf>,
    /// The bridge speaks plain TCP, unauthenticated: only on a closed test network.
    #[arg(long)]
    insecure_plain_tcp: bool,
    /// Directory of the quadgain binaries [default: this binary's directory].
    #[arg(long, hide = true)]
    bin_dir: Option<PathBuf>,
}

impl Args {
    /// The launch these flags ask for.
    fn request(self) -> RunRequest {
        RunRequest {
            actors: self.actors,
            envs_per_actor: self.envs_per_actor,
            mode: self.mode,
            steps: self.steps,
            seed: self.seed,
            run_dir: self.run_dir,
            run_id: self.run_id,
            resume: self.resume,
            config: self.config,
            evaluate: !self.no_eval,
            restart_actors: self.restart_actors,
            live_eval: self.live_eval,
            // Always some: clap checks the range.
            actor_nice: self.actor_nice.and_then(ActorNice::new),
            bin_dir: self.bin_dir,
            bridge: BridgeFlags {
                listen: self.bridge_listen,
                tls_cert: self.tls_cert,
                tls_key: self.tls_key,
                tls_ca: self.tls_ca,
                insecure_plain_tcp: self.insecure_plain_tcp,
            },
            remote_actors: self.remote_actors,
        }
    }
}

/// A complete run's iceoryx2 domain holds nothing a resume needs: what its stopped processes
/// left there (a stop after the last update keeps the session token, so no sweep without
/// `--all` would take it) goes, unless a process of it is alive. Only the run's own domain
/// (`None`: `--run-id` named another, perhaps an unfinished run's, which keeps its state).
fn remove_complete_runs_domain(run_id: Option<&str>) {
    if let Some(domain) = run_id.and_then(|id| RunDomain::new(id).ok()) {
        let _ = domain.purge();
    }
}

/// One line per empty segment a sweep removed (a killed process's, which would have hung
/// every later cleanup of its run).
fn print_empty_segments(report: &SweepReport) {
    for path in &report.empty_segments {
        tracing::warn!("{EMPTY_SEGMENT_REMOVED}: {}", path.display());
    }
}

/// `--clean`: sweep the host's stale run domains and say what was done (an error if the sweep
/// does not finish within [`CLEAN_SWEEP_LIMIT`]).
fn clean(all: bool) -> Result<(), SweepTimedOut> {
    let r = sweep_within(Duration::from_secs(60), all, CLEAN_SWEEP_LIMIT)?;
    print_empty_segments(&r);
    tracing::info!(
        "removed {} stale run domain(s) and {} orphaned shared-memory file(s); kept {} \
         with a live process, {} changed in the last minute, {} unfinished (for --resume; \
         --all removes them)",
        r.removed,
        r.orphan_files,
        r.alive,
        r.recent,
        r.resumable
    );
    Ok(())
}

fn main() -> ExitCode {
    quadgain_protocol::transport::owner_only_files();
    // The launcher's status lines, "quadgain: …" on stderr (a closed stderr loses them, not the
    // run: its learner and evaluation go on, and the run directory holds what they did).
    quadgain_cli::init_status_lines("quadgain");
    finish("quadgain-run", run(Args::parse()))
}

/// The run of `args`: a bad flag or config value (nothing started) is a usage error (exit
/// 2), an interrupted run exit 130 (resumable), any other failure exit 1.
fn run(args: Args) -> Result<(), Failure> {
    if args.clean {
        return clean(args.all).map_err(Failure::from);
    }
    if args.all {
        // Checked here, not with clap's `requires`: with `--config` given (run-local.sh adds
        // one), clap 4 let `--all` through alone and a training run started.
        return Err(Failure::usage(anyhow::anyhow!(
            "--all is an option of --clean (deploy/run-local.sh --clean --all)"
        )));
    }
    // What crashed runs left (shared memory, empty node records) goes before a new run adds
    // its own; only domains idle for 10 minutes with nothing to resume.
    match sweep_within(Duration::from_secs(600), false, LAUNCH_SWEEP_LIMIT) {
        Ok(swept) => {
            print_empty_segments(&swept);
            if swept.removed + swept.orphan_files > 0 {
                tracing::info!(
                    "removed the leftovers of {} finished or crashed run(s) ({} \
                     orphaned file(s))",
                    swept.removed,
                    swept.orphan_files
                );
            }
        }
        // Other runs' housekeeping: this run's own domain is cleaned by its learner.
        Err(e) => tracing::warn!("{e}; starting the run without it"),
    }
    let request = args.request();
    let (evaluate, bin_dir) = (request.evaluate, request.bin_dir.clone());
    let cfg = match request.resolve() {
        Ok(c) => c,
        Err(RunRequestError::Complete { dir, run_id, .. })
            if evaluate && evaluation_unfinished(&dir) =>
        {
            remove_complete_runs_domain(run_id.as_deref());
            // Training finished but its evaluation did not (stopped meanwhile): do that now.
            tracing::info!(
                "{} finished training; its evaluation did not finish: evaluating it",
                dir.display()
            );
            let bin_dir = match bin_dir {
                Some(d) => d,
                None => std::env::current_exe()
                    .context("cannot locate the quadgain binaries")?
                    .parent()
                    .context("cannot locate the quadgain binaries")?
                    .to_path_buf(),
            };
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .context("cannot start the supervisor runtime")?;
            return rt.block_on(evaluate_run(&bin_dir, &dir)).map_err(failure);
        }
        Err(e @ RunRequestError::Complete { .. }) => {
            // Asked to continue a run that is done: it is in the state asked for.
            tracing::info!("{e}");
            if let RunRequestError::Complete { run_id, .. } = &e {
                remove_complete_runs_domain(run_id.as_deref());
            }
            return Ok(());
        }
        Err(e @ (RunRequestError::CurrentExe(_) | RunRequestError::NoBinDir)) => {
            return Err(Failure::from(e));
        }
        Err(e) => return Err(Failure::usage(e)),
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the supervisor runtime")?;
    let summary_path = RunDir::new(&cfg.run_dir).summary();
    let out = rt.block_on(launch(cfg)).map_err(failure)?;
    print_ledger(&summary_path);
    tracing::info!(
        "training {:.1} s, evaluation {:.1} s",
        out.train_s,
        out.eval_s
    );
    Ok(())
}

/// A launch's failure: an interrupted run exits 130 (resumable), any other 1.
fn failure(e: LaunchError) -> Failure {
    match e {
        LaunchError::Interrupted(_) => Failure::interrupted(e),
        _ => Failure::from(e),
    }
}

/// The learner's fragment ledger of `summary.json` on stderr, as a table (or why not).
fn print_ledger(summary_path: &std::path::Path) {
    let summary = std::fs::read_to_string(summary_path)
        .map_err(|e| e.to_string())
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).map_err(|e| e.to_string()))
        .and_then(|v| ledger_table(&v).map_err(|e| e.to_string()));
    match summary {
        Ok(table) => tracing::info!("the learner's fragment ledger\n{table}"),
        Err(e) => tracing::info!("no ledger to show ({}: {e})", summary_path.display()),
    }
}

/// Whether the run in `dir` was launched to be evaluated (its last launch in
/// `launches.jsonl` says so) and its evaluation did not finish (`RunDir::evaluation_complete`:
/// the table, the tuned static gains and the report): stopped after training, during its
/// evaluation.
fn evaluation_unfinished(dir: &std::path::Path) -> bool {
    let layout = RunDir::new(dir);
    let last_launch = std::fs::read_to_string(layout.launches())
        .ok()
        .and_then(|t| t.lines().last().map(str::to_owned))
        .and_then(|l| serde_json::from_str::<serde_json::Value>(&l).ok());
    let wanted = last_launch.is_some_and(|l| l["evaluate"] == serde_json::Value::Bool(true));
    wanted && !layout.evaluation_complete()
}
