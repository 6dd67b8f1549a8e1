//! The learner-host bridge a launch starts beside its learner (`--bridge-listen`): its checked
//! endpoint and link security, and the remote actors it brings (`--remote-actors`).

use std::ffi::OsString;
use std::path::PathBuf;

/// Most actors of one run across all hosts (their ids are `0..MAX_RUN_ACTORS`).
pub const MAX_RUN_ACTORS: usize = quadgain_protocol::message::MAX_ACTOR_ID as usize;

/// How the bridge's link is secured.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BridgeSecurity {
    /// TLS with mutual authentication: this host's certificate and key, the deployment's CA.
    Tls {
        /// `--tls-cert`.
        cert: PathBuf,
        /// `--tls-key`.
        key: PathBuf,
        /// `--tls-ca`.
        ca: PathBuf,
    },
    /// `--insecure-plain-tcp`: no authentication, closed test networks only.
    InsecurePlainTcp,
}

/// A learner-host bridge to start with the run, checked.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BridgeListen {
    /// The endpoint it listens on, `tcp/ADDR:PORT`.
    pub endpoint: String,
    /// Its link's security.
    pub security: BridgeSecurity,
}

/// The bridge flags of `quadgain-run` as given.
#[derive(Debug, Clone, Default)]
pub struct BridgeFlags {
    /// `--bridge-listen tcp/ADDR:PORT`.
    pub listen: Option<String>,
    /// `--tls-cert`.
    pub tls_cert: Option<PathBuf>,
    /// `--tls-key`.
    pub tls_key: Option<PathBuf>,
    /// `--tls-ca`.
    pub tls_ca: Option<PathBuf>,
    /// `--insecure-plain-tcp`.
    pub insecure_plain_tcp: bool,
}

/// A bridge flag that cannot be used; the message names the flag.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{flag}: {why}")]
pub struct BridgeFlagError {
    /// The flag at fault.
    pub flag: &'static str,
    /// What is wrong.
    pub why: String,
}

fn flag_err(flag: &'static str, why: impl Into<String>) -> BridgeFlagError {
    BridgeFlagError {
        flag,
        why: why.into(),
    }
}

/// Check `tcp/HOST:PORT` (PORT 1..=65535, HOST not empty; an IPv6 host in brackets).
fn check_endpoint(e: &str) -> Result<(), BridgeFlagError> {
    let usage = || {
        flag_err(
            "--bridge-listen",
            format!("{e:?} is not tcp/ADDR:PORT (e.g. tcp/0.0.0.0:7447)"),
        )
    };
    let rest = e.strip_prefix("tcp/").ok_or_else(usage)?;
    let (host, port) = rest.rsplit_once(':').ok_or_else(usage)?;
    if host.is_empty() || host.contains('/') {
        return Err(usage());
    }
    match port.parse::<u16>() {
        Ok(p) if p > 0 => Ok(()),
        _ => Err(flag_err(
            "--bridge-listen",
            format!("{e:?}: the port is 1..=65535, not {port:?}"),
        )),
    }
}

impl BridgeListen {
    /// The bridge `flags` ask for, or `None` without `--bridge-listen` (then no TLS flag may
    /// be given). With it, exactly one of the three TLS files (all three, existing) or
    /// `--insecure-plain-tcp`.
    pub fn from_flags(flags: &BridgeFlags) -> Result<Option<Self>, BridgeFlagError> {
        let tls = [
            ("--tls-cert", &flags.tls_cert),
            ("--tls-key", &flags.tls_key),
            ("--tls-ca", &flags.tls_ca),
        ];
        let Some(endpoint) = &flags.listen else {
            if let Some((f, _)) = tls.iter().find(|(_, v)| v.is_some()) {
                return Err(flag_err(
                    f,
                    "is a setting of --bridge-listen, which is not given",
                ));
            }
            if flags.insecure_plain_tcp {
                return Err(flag_err(
                    "--insecure-plain-tcp",
                    "is a setting of --bridge-listen, which is not given",
                ));
            }
            return Ok(None);
        };
        check_endpoint(endpoint)?;
        let given: Vec<&str> = tls
            .iter()
            .filter(|(_, v)| v.is_some())
            .map(|(f, _)| *f)
            .collect();
        let security = match (given.len(), flags.insecure_plain_tcp) {
            (0, false) => {
                return Err(flag_err(
                    "--bridge-listen",
                    "needs --tls-cert, --tls-key and --tls-ca (make them with quadgain-certs), \
                     or --insecure-plain-tcp on a closed test network",
                ));
            }
            (0, true) => BridgeSecurity::InsecurePlainTcp,
            (_, true) => {
                return Err(flag_err(
                    "--insecure-plain-tcp",
                    format!("conflicts with {}", given.join(", ")),
                ));
            }
            (3, false) => {
                for (f, v) in &tls {
                    if let Some(p) = v.as_ref().filter(|p| !p.is_file()) {
                        return Err(flag_err(f, format!("{}: no such file", p.display())));
                    }
                }
                let path = |v: &Option<PathBuf>| v.clone().unwrap_or_default();
                BridgeSecurity::Tls {
                    cert: path(&flags.tls_cert),
                    key: path(&flags.tls_key),
                    ca: path(&flags.tls_ca),
                }
            }
            _ => {
                let (f, _) = tls.iter().find(|(_, v)| v.is_none()).unwrap_or(&tls[0]);
                return Err(flag_err(
                    f,
                    "is missing (--tls-cert, --tls-key and --tls-ca go together)",
                ));
            }
        };
        Ok(Some(Self {
            endpoint: endpoint.clone(),
            security,
        }))
    }

    /// The arguments of `quadgain-bridge` for run `run_id` on the learner host.
    pub fn args(&self, run_id: &str) -> Vec<OsString> {
        let mut a: Vec<OsString> = ["--run-id", run_id, "--role", "learner-host", "--listen"]
            .iter()
            .map(OsString::from)
            .collect();
        a.push(self.endpoint.clone().into());
        match &self.security {
            BridgeSecurity::Tls { cert, key, ca } => {
                for (f, p) in [("--tls-cert", cert), ("--tls-key", key), ("--tls-ca", ca)] {
                    a.push(f.into());
                    // Absolute: the bridge may resolve them from another working directory.
                    a.push(std::path::absolute(p).unwrap_or_else(|_| p.clone()).into());
                }
            }
            BridgeSecurity::InsecurePlainTcp => a.push("--insecure-plain-tcp".into()),
        }
        a
    }
}

/// Check `--remote-actors M` with `local` actors started here: it needs a bridge and the
/// total stays within [`MAX_RUN_ACTORS`]. Returns M (0 when not given).
pub fn check_remote_actors(
    remote: Option<usize>,
    local: usize,
    bridge: Option<&BridgeListen>,
) -> Result<usize, BridgeFlagError> {
    let Some(m) = remote else { return Ok(0) };
    if bridge.is_none() {
        return Err(flag_err(
            "--remote-actors",
            "needs --bridge-listen (remote actors reach the learner through that bridge)",
        ));
    }
    let max = MAX_RUN_ACTORS.saturating_sub(local);
    if m > max {
        return Err(flag_err(
            "--remote-actors",
            format!(
                "{m} is out of range: 0..={max} with {local} local actor(s) (--actors; at most \
                 {MAX_RUN_ACTORS} actors in a run across hosts)"
            ),
        ));
    }
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flags(listen: Option<&str>) -> BridgeFlags {
        BridgeFlags {
            listen: listen.map(str::to_owned),
            ..BridgeFlags::default()
        }
    }

    #[test]
    fn a_bridge_needs_a_valid_endpoint_and_exactly_one_security() {
        assert_eq!(BridgeListen::from_flags(&flags(None)), Ok(None));
        let e = BridgeListen::from_flags(&flags(Some("tcp/0.0.0.0:7447"))).unwrap_err();
        assert_eq!(e.flag, "--bridge-listen");
        assert!(e.why.contains("--tls-cert"), "{e}");
        let plain = BridgeFlags {
            insecure_plain_tcp: true,
            ..flags(Some("tcp/0.0.0.0:7447"))
        };
        let b = BridgeListen::from_flags(&plain)
            .expect("valid")
            .expect("a bridge");
        assert_eq!(b.security, BridgeSecurity::InsecurePlainTcp);
        for bad in [
            "0.0.0.0:7447",
            "tcp/0.0.0.0",
            "tcp/:7447",
            "tcp/x:0",
            "tcp/x:70000",
        ] {
            let f = BridgeFlags {
                listen: Some(bad.into()),
                ..plain.clone()
            };
            let e = BridgeListen::from_flags(&f).unwrap_err();
            assert_eq!(e.flag, "--bridge-listen", "{bad}: {e}");
        }
        let half = BridgeFlags {
            tls_cert: Some("/nonexistent.pem".into()),
            ..flags(Some("tcp/0.0.0.0:7447"))
        };
        assert_eq!(
            BridgeListen::from_flags(&half).unwrap_err().flag,
            "--tls-key"
        );
        let missing = BridgeFlags {
            tls_key: Some("/nonexistent.key".into()),
            tls_ca: Some("/nonexistent-ca.pem".into()),
            ..half.clone()
        };
        assert_eq!(
            BridgeListen::from_flags(&missing).unwrap_err().flag,
            "--tls-cert"
        );
        let both = BridgeFlags {
            insecure_plain_tcp: true,
            ..half
        };
        assert_eq!(
            BridgeListen::from_flags(&both).unwrap_err().flag,
            "--insecure-plain-tcp"
        );
        let stray = BridgeFlags {
            tls_ca: Some("ca.pem".into()),
            ..flags(None)
        };
        assert_eq!(
            BridgeListen::from_flags(&stray).unwrap_err().flag,
            "--tls-ca"
        );
    }

    #[test]
    fn remote_actors_need_a_bridge_and_fit_the_roster() {
        let b = BridgeListen {
            endpoint: "tcp/0.0.0.0:7447".into(),
            security: BridgeSecurity::InsecurePlainTcp,
        };
        assert_eq!(check_remote_actors(None, 3, None), Ok(0));
        assert_eq!(
            check_remote_actors(Some(2), 3, None).unwrap_err().flag,
            "--remote-actors"
        );
        // 1024 actors across hosts: 3 local leave 1021 remote.
        assert_eq!(check_remote_actors(Some(1021), 3, Some(&b)), Ok(1021));
        let e = check_remote_actors(Some(1022), 3, Some(&b)).unwrap_err();
        assert!(e.why.contains("0..=1021"), "{e}");
    }
}
