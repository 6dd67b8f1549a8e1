//! The bridge's settings, checked: every bad value is a [`FlagError`] naming its flag (the
//! binary exits 2 with it).

use std::num::NonZeroUsize;
use std::path::PathBuf;

use quadgain_protocol::hash::Fnv1a;
use quadgain_protocol::message::{monotonic_ns, run_key};

use crate::link::{Endpoint, LinkConfig, Security, TlsFiles};
use crate::wire::{HostId, HostRole};

/// The flags as given, before any check (the binary's clap parser fills it).
#[derive(Debug, Clone, Default)]
pub struct Flags {
    /// `--run-id`.
    pub run_id: String,
    /// `--role`: `actor-host` or `learner-host`.
    pub role: String,
    /// `--listen`, repeatable.
    pub listen: Vec<String>,
    /// `--connect`, repeatable.
    pub connect: Vec<String>,
    /// `--tls-cert`.
    pub tls_cert: Option<PathBuf>,
    /// `--tls-key`.
    pub tls_key: Option<PathBuf>,
    /// `--tls-ca`.
    pub tls_ca: Option<PathBuf>,
    /// `--insecure-plain-tcp`: no TLS, anyone reaching the port is a peer.
    pub insecure_plain_tcp: bool,
    /// `--window`: unacknowledged fragments and states held on an actor host.
    pub window: usize,
    /// `--host-lease-s`: seconds an actor host may be silent before the learner host closes
    /// its actors' nodes (default [`DEFAULT_HOST_LEASE_S`]).
    pub host_lease_s: Option<f64>,
    /// `--status-file`: where an actor host keeps its window's state (JSON).
    pub status_file: Option<PathBuf>,
}

/// Default of `--host-lease-s`: a link lost for longer closes the remote actors' nodes, so the
/// learner sees them gone (its own stall timeout drops a silent member earlier anyway).
pub const DEFAULT_HOST_LEASE_S: f64 = 10.0;

/// The largest `--window`: unacknowledged items an actor host holds, each up to a fragment of
/// a few MB (a larger window only holds more memory, and `--window` sizes the link's inbox).
pub const MAX_WINDOW: usize = 4096;

/// A bad flag value.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{flag}: {reason}")]
pub struct FlagError {
    /// The flag.
    pub flag: &'static str,
    /// What is wrong with its value.
    pub reason: String,
}

fn bad(flag: &'static str, reason: impl Into<String>) -> FlagError {
    FlagError {
        flag,
        reason: reason.into(),
    }
}

/// The bridge's checked settings.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BridgeConfig {
    /// The run served.
    pub run_id: String,
    /// This bridge's id in the run's link (fresh at every start).
    pub host: HostId,
    /// The link.
    pub link: LinkConfig,
    /// Capacity of the actor host's send window.
    pub window: NonZeroUsize,
    /// How long an actor host may be silent before the learner host closes its actors.
    pub host_lease: std::time::Duration,
    /// The actor host's status file ([`crate::actor_host::Status`]), if any.
    pub status_file: Option<PathBuf>,
}

impl BridgeConfig {
    /// Check `flags`: the run id's form, the role, every endpoint, the TLS files (all three,
    /// readable) or an explicit `--insecure-plain-tcp`, the window.
    pub fn from_flags(flags: &Flags) -> Result<Self, FlagError> {
        let id = &flags.run_id;
        // The form quadgain_protocol::transport::RunDomain::new accepts.
        if id.is_empty()
            || id.len() > 64
            || !id
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'-'))
        {
            return Err(bad(
                "--run-id",
                format!("{id:?} is no run id (1-64 characters of A-Za-z0-9._-)"),
            ));
        }
        let role = match flags.role.as_str() {
            "actor-host" => HostRole::ActorHost,
            "learner-host" => HostRole::LearnerHost,
            r => {
                return Err(bad(
                    "--role",
                    format!("{r:?}: write actor-host or learner-host"),
                ));
            }
        };
        let parse = |flag: &'static str, list: &[String]| -> Result<Vec<Endpoint>, FlagError> {
            list.iter()
                .map(|s| s.parse::<Endpoint>().map_err(|e| bad(flag, e.to_string())))
                .collect()
        };
        let listen = parse("--listen", &flags.listen)?;
        let connect = parse("--connect", &flags.connect)?;
        let security = match (&flags.tls_cert, &flags.tls_key, &flags.tls_ca) {
            (None, None, None) if flags.insecure_plain_tcp => Security::InsecurePlainTcp,
            (None, None, None) => {
                return Err(bad(
                    "--tls-cert",
                    "the link must be authenticated: give --tls-cert, --tls-key and --tls-ca \
                     (or --insecure-plain-tcp on a closed test network)",
                ));
            }
            (Some(cert), Some(key), Some(ca)) => {
                if flags.insecure_plain_tcp {
                    return Err(bad(
                        "--insecure-plain-tcp",
                        "given together with the TLS files",
                    ));
                }
                for (flag, p) in [("--tls-cert", cert), ("--tls-key", key), ("--tls-ca", ca)] {
                    std::fs::File::open(p)
                        .map_err(|e| bad(flag, format!("{}: {e}", p.display())))?;
                }
                Security::Tls(TlsFiles {
                    cert: cert.clone(),
                    key: key.clone(),
                    ca: ca.clone(),
                })
            }
            (cert, key, _) => {
                let missing = if cert.is_none() {
                    "--tls-cert"
                } else if key.is_none() {
                    "--tls-key"
                } else {
                    "--tls-ca"
                };
                return Err(bad(
                    missing,
                    "missing: TLS needs --tls-cert, --tls-key and --tls-ca",
                ));
            }
        };
        let window = NonZeroUsize::new(flags.window)
            .filter(|w| w.get() <= MAX_WINDOW)
            .ok_or_else(|| {
                bad(
                    "--window",
                    format!("{}: allowed 1..={MAX_WINDOW}", flags.window),
                )
            })?;
        let lease = flags.host_lease_s.unwrap_or(DEFAULT_HOST_LEASE_S);
        if !(lease.is_finite() && (0.1..=3600.0).contains(&lease)) {
            return Err(bad(
                "--host-lease-s",
                format!("{lease}: allowed 0.1..=3600"),
            ));
        }
        let link = LinkConfig {
            role,
            run_key: run_key(id),
            listen,
            connect,
            security,
            // Room for a full window of one actor host many times over, and control.
            inbox: window.get().saturating_mul(8).max(256),
        };
        link.validate().map_err(|e| {
            let flag = match e {
                crate::link::ConfigError::NoEndpoint => "--listen",
                crate::link::ConfigError::Path { flag, .. } => flag,
                crate::link::ConfigError::TlsWithoutFiles(_) => "--tls-cert",
                crate::link::ConfigError::Endpoint(_) => "--listen",
            };
            bad(flag, e.to_string())
        })?;
        Ok(Self {
            run_id: id.clone(),
            host: fresh_host_id(),
            link,
            window,
            host_lease: std::time::Duration::from_secs_f64(lease),
            status_file: match &flags.status_file {
                Some(p) if role == HostRole::LearnerHost => {
                    return Err(bad(
                        "--status-file",
                        format!("{}: only an actor host keeps one", p.display()),
                    ));
                }
                Some(p) if p.file_name().is_none() || p.is_dir() => {
                    return Err(bad(
                        "--status-file",
                        format!("{}: not a file path", p.display()),
                    ));
                }
                p => p.clone(),
            },
        })
    }
}

/// A host id unlikely to repeat: this process, this instant.
fn fresh_host_id() -> HostId {
    let mut h = Fnv1a::new();
    h.write(&std::process::id().to_le_bytes());
    h.write(&monotonic_ns().to_le_bytes());
    let wall = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    h.write(&wall.to_le_bytes());
    h.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXISTS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml");

    fn ok_flags() -> Flags {
        Flags {
            run_id: "r1".into(),
            role: "actor-host".into(),
            connect: vec!["tcp/10.0.0.2:7447".into()],
            insecure_plain_tcp: true,
            window: 16,
            ..Flags::default()
        }
    }

    fn flag_of(f: Flags) -> &'static str {
        BridgeConfig::from_flags(&f)
            .expect_err("a bad flag set is refused")
            .flag
    }

    #[test]
    fn good_flags_pass() {
        let c = BridgeConfig::from_flags(&ok_flags()).expect("good flags");
        assert_eq!(c.link.role, HostRole::ActorHost);
        assert_eq!(c.link.security, Security::InsecurePlainTcp);
        assert_eq!(c.link.run_key, run_key("r1"));
    }

    #[test]
    fn each_bad_value_names_its_flag() {
        assert_eq!(
            flag_of(Flags {
                run_id: "a b".into(),
                ..ok_flags()
            }),
            "--run-id"
        );
        assert_eq!(
            flag_of(Flags {
                role: "router".into(),
                ..ok_flags()
            }),
            "--role"
        );
        assert_eq!(
            flag_of(Flags {
                connect: vec!["udp/1.2.3.4:5".into()],
                ..ok_flags()
            }),
            "--connect"
        );
        assert_eq!(
            flag_of(Flags {
                listen: vec!["tcp/0.0.0.0:99999".into()],
                ..ok_flags()
            }),
            "--listen"
        );
        assert_eq!(
            flag_of(Flags {
                connect: vec![],
                ..ok_flags()
            }),
            "--listen"
        );
        assert_eq!(
            flag_of(Flags {
                insecure_plain_tcp: false,
                ..ok_flags()
            }),
            "--tls-cert"
        );
        assert_eq!(
            flag_of(Flags {
                connect: vec!["tls/h:1".into()],
                ..ok_flags()
            }),
            "--tls-cert"
        );
        assert_eq!(
            flag_of(Flags {
                insecure_plain_tcp: false,
                tls_cert: Some(EXISTS.into()),
                tls_key: Some(EXISTS.into()),
                ..ok_flags()
            }),
            "--tls-ca"
        );
        assert_eq!(
            flag_of(Flags {
                insecure_plain_tcp: false,
                tls_cert: Some(EXISTS.into()),
                tls_key: Some("/nonexistent/key.pem".into()),
                tls_ca: Some(EXISTS.into()),
                ..ok_flags()
            }),
            "--tls-key"
        );
        assert_eq!(
            flag_of(Flags {
                window: 0,
                ..ok_flags()
            }),
            "--window"
        );
        assert_eq!(
            flag_of(Flags {
                host_lease_s: Some(0.0),
                ..ok_flags()
            }),
            "--host-lease-s"
        );
    }
}
