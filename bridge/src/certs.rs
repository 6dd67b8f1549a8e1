//! Throwaway TLS credentials for one deployment: a CA and one certificate and key per host, as
//! the bridge's `--tls-cert/--tls-key/--tls-ca` take them (`quadgain-certs`, docs/deploy.md).
//!
//! Every host certificate is signed by the deployment's CA, names its host (DNS names and IP
//! addresses as subject alternative names: the connecting bridge checks the listening one's
//! name, `verify_name_on_connect`), and is good for both ends of a TLS link (server and client
//! authentication: the link is mutually authenticated). Keys are ECDSA P-256. Certificates are
//! valid from an hour before they were made (clocks differ a little between machines) for
//! [`VALIDITY_DAYS`] days. The CA's private key is never written: to add a host, make a new
//! set for every host.

use std::io::Write;
use std::net::IpAddr;
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// Days a made certificate (the CA's too) stays valid.
pub const VALIDITY_DAYS: u64 = 365;
/// File name of the deployment's CA certificate in the output directory.
pub const CA_FILE: &str = "ca.pem";

/// Why credentials could not be made or written.
#[derive(Debug, thiserror::Error)]
pub enum CertError {
    /// A `--host` value is not a list of host names or IP addresses.
    #[error("--host {value:?}: {why}")]
    BadHost {
        /// The value given.
        value: String,
        /// What is wrong with it.
        why: String,
    },
    /// No host was given.
    #[error("--host: give at least one host (the learner host and every actor host)")]
    NoHosts,
    /// Two hosts would write the same files.
    #[error("--host {0:?} is given twice (its files would overwrite each other)")]
    DuplicateHost(String),
    /// rcgen refused to make a key or certificate.
    #[error("cannot make {what}: {source}")]
    Generate {
        /// Which key or certificate.
        what: String,
        /// rcgen's error.
        source: rcgen::Error,
    },
    /// The output directory already holds credentials.
    #[error("{} already exists: {} already holds credentials (remove them or pick another --out)", .0.display(), .0.parent().unwrap_or(Path::new(".")).display())]
    Exists(PathBuf),
    /// A file or the directory could not be written.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// One host to certify: its names (DNS names or IP addresses); the first names its files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HostSpec {
    names: Vec<String>,
}

impl HostSpec {
    /// Parse `NAME[,NAME…]`: host names (letters, digits, `-`, `.`) or IP addresses, e.g.
    /// `learner.lan,10.0.0.5` for a learner host reached under both.
    pub fn parse(value: &str) -> Result<Self, CertError> {
        let bad = |why: &str| CertError::BadHost {
            value: value.to_owned(),
            why: why.to_owned(),
        };
        let names: Vec<String> = value.split(',').map(|n| n.trim().to_owned()).collect();
        for n in &names {
            if n.is_empty() {
                return Err(bad("an empty name (NAME[,NAME…])"));
            }
            if n.parse::<IpAddr>().is_err() && !is_dns_name(n) {
                return Err(bad(&format!(
                    "{n:?} is neither an IP address nor a host name (letters, digits, '-', '.')"
                )));
            }
        }
        Ok(Self { names })
    }

    /// The names the certificate carries.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The stem of the host's files: its first name (`<stem>.pem`, `<stem>.key`).
    pub fn file_stem(&self) -> &str {
        &self.names[0]
    }
}

/// Whether `n` is a plausible DNS name: labels of ASCII letters, digits and `-`, not starting
/// or ending with `-`, at most 253 characters.
fn is_dns_name(n: &str) -> bool {
    n.len() <= 253
        && n.split('.').all(|l| {
            !l.is_empty()
                && l.len() <= 63
                && !l.starts_with('-')
                && !l.ends_with('-')
                && l.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-')
        })
}

/// One host's credentials, PEM.
#[derive(Debug, Clone)]
pub struct HostCredentials {
    /// The host as asked for.
    pub host: HostSpec,
    /// Its certificate, signed by the deployment's CA.
    pub cert_pem: String,
    /// Its private key (PKCS#8).
    pub key_pem: String,
    /// Its certificate, DER (for checks).
    pub cert_der: Vec<u8>,
}

/// A deployment's credentials: its CA certificate and every host's.
#[derive(Debug, Clone)]
pub struct Deployment {
    /// The CA certificate, PEM.
    pub ca_pem: String,
    /// The CA certificate, DER (for checks).
    pub ca_der: Vec<u8>,
    /// One entry per host, in the order given.
    pub hosts: Vec<HostCredentials>,
}

/// Validity of certificates made now: an hour back (clock differences) to
/// [`VALIDITY_DAYS`] ahead.
fn validity(p: &mut rcgen::CertificateParams) {
    let now = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or(Duration::ZERO);
    let epoch = rcgen::date_time_ymd(1970, 1, 1);
    p.not_before = epoch + now.saturating_sub(Duration::from_secs(3600));
    p.not_after = epoch + now + Duration::from_secs(VALIDITY_DAYS * 86_400);
}

fn generate_err(what: impl Into<String>) -> impl FnOnce(rcgen::Error) -> CertError {
    let what = what.into();
    move |source| CertError::Generate { what, source }
}

/// Make a new CA and one certificate and key per host of `hosts` (at least one; distinct
/// file stems).
pub fn generate(hosts: &[HostSpec]) -> Result<Deployment, CertError> {
    if hosts.is_empty() {
        return Err(CertError::NoHosts);
    }
    for (i, h) in hosts.iter().enumerate() {
        if hosts[..i].iter().any(|o| o.file_stem() == h.file_stem()) {
            return Err(CertError::DuplicateHost(h.file_stem().to_owned()));
        }
    }
    let ca_key = rcgen::KeyPair::generate().map_err(generate_err("the CA's key"))?;
    let mut ca = rcgen::CertificateParams::new(Vec::<String>::new())
        .map_err(generate_err("the CA's certificate"))?;
    ca.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Constrained(0));
    ca.distinguished_name
        .push(rcgen::DnType::CommonName, "quadgain deployment CA");
    ca.key_usages = vec![
        rcgen::KeyUsagePurpose::KeyCertSign,
        rcgen::KeyUsagePurpose::CrlSign,
    ];
    validity(&mut ca);
    let ca_cert = ca
        .self_signed(&ca_key)
        .map_err(generate_err("the CA's certificate"))?;
    let mut out = Vec::with_capacity(hosts.len());
    for h in hosts {
        let what = format!("the certificate of {}", h.file_stem());
        let key = rcgen::KeyPair::generate().map_err(generate_err(what.clone()))?;
        let mut p =
            rcgen::CertificateParams::new(h.names.clone()).map_err(generate_err(what.clone()))?;
        p.distinguished_name
            .push(rcgen::DnType::CommonName, h.file_stem());
        p.key_usages = vec![
            rcgen::KeyUsagePurpose::DigitalSignature,
            rcgen::KeyUsagePurpose::KeyEncipherment,
        ];
        p.extended_key_usages = vec![
            rcgen::ExtendedKeyUsagePurpose::ServerAuth,
            rcgen::ExtendedKeyUsagePurpose::ClientAuth,
        ];
        validity(&mut p);
        let cert = p
            .signed_by(&key, &ca_cert, &ca_key)
            .map_err(generate_err(what))?;
        out.push(HostCredentials {
            host: h.clone(),
            cert_pem: cert.pem(),
            key_pem: key.serialize_pem(),
            cert_der: cert.der().to_vec(),
        });
    }
    Ok(Deployment {
        ca_pem: ca_cert.pem(),
        ca_der: ca_cert.der().to_vec(),
        hosts: out,
    })
}

/// Write `d` into `dir` (created owner-only, 0700, if missing; an existing one is set to
/// 0700): `ca.pem`, and `<host>.pem` and `<host>.key` per host, every file 0600 and new (an
/// existing file is an error: nothing is overwritten). Returns the files written.
pub fn write(d: &Deployment, dir: &Path) -> Result<Vec<PathBuf>, CertError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| CertError::Io { path, source }
    };
    let mut files = vec![(dir.join(CA_FILE), d.ca_pem.as_str())];
    for h in &d.hosts {
        let stem = h.host.file_stem();
        files.push((dir.join(format!("{stem}.pem")), h.cert_pem.as_str()));
        files.push((dir.join(format!("{stem}.key")), h.key_pem.as_str()));
    }
    // Two files of one name (a host whose first name is "ca", or two hosts with the same
    // first name) would have the second write fail halfway, after the first ones were made.
    for (i, (p, _)) in files.iter().enumerate() {
        if files[..i].iter().any(|(q, _)| q == p) {
            let stem = p
                .file_stem()
                .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
            return Err(CertError::BadHost {
                value: stem,
                why: format!(
                    "two files would be {}: each host's first name must differ from the \
                     others' and from \"ca\" (the CA's file)",
                    p.display()
                ),
            });
        }
    }
    if let Some((p, _)) = files.iter().find(|(p, _)| p.exists()) {
        return Err(CertError::Exists(p.clone()));
    }
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(dir)
        .map_err(io(dir))?;
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700)).map_err(io(dir))?;
    let mut written = Vec::with_capacity(files.len());
    for (path, text) in files {
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(&path)
            .map_err(io(&path))?;
        f.write_all(text.as_bytes())
            .and_then(|()| f.sync_all())
            .map_err(io(&path))?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rustls_pki_types::pem::PemObject;
    use rustls_pki_types::{CertificateDer, ServerName, UnixTime};

    fn hosts(v: &[&str]) -> Vec<HostSpec> {
        v.iter()
            .map(|h| HostSpec::parse(h).expect("a valid test host"))
            .collect()
    }

    /// Verify `cert` against `ca` as a TLS server (and client) certificate for `name`.
    fn verify(ca: &[u8], cert: &[u8], name: &str) -> Result<(), webpki::Error> {
        let ca = CertificateDer::from(ca.to_vec());
        let anchor = webpki::anchor_from_trusted_cert(&ca)?.to_owned();
        let cert = CertificateDer::from(cert.to_vec());
        let ee = webpki::EndEntityCert::try_from(&cert)?;
        let now = UnixTime::now();
        // rcgen makes ECDSA P-256 keys, so every signature here is this algorithm.
        let algs = &[webpki::ring::ECDSA_P256_SHA256];
        for usage in [
            webpki::KeyUsage::server_auth(),
            webpki::KeyUsage::client_auth(),
        ] {
            ee.verify_for_usage(
                algs,
                std::slice::from_ref(&anchor),
                &[],
                now,
                usage,
                None,
                None,
            )?;
        }
        let name = ServerName::try_from(name.to_owned()).map_err(|_| webpki::Error::BadDer)?;
        ee.verify_is_valid_for_subject_name(&name)
    }

    #[test]
    fn every_host_certificate_verifies_against_the_ca_for_its_names_only() {
        let d = generate(&hosts(&["10.214.1.1,10.214.2.1,learner.lan", "10.214.1.2"]))
            .expect("credentials");
        assert_eq!(d.hosts.len(), 2);
        for n in ["10.214.1.1", "10.214.2.1", "learner.lan"] {
            verify(&d.ca_der, &d.hosts[0].cert_der, n).expect("valid for each of its names");
        }
        verify(&d.ca_der, &d.hosts[1].cert_der, "10.214.1.2").expect("the actor host's");
        assert!(verify(&d.ca_der, &d.hosts[1].cert_der, "10.214.1.1").is_err());
        assert!(verify(&d.ca_der, &d.hosts[0].cert_der, "other.lan").is_err());
        // Another deployment's CA does not vouch for these certificates.
        let other = generate(&hosts(&["10.214.1.1"])).expect("credentials");
        assert!(verify(&other.ca_der, &d.hosts[0].cert_der, "10.214.1.1").is_err());
    }

    #[test]
    fn hosts_whose_files_would_clash_are_refused_before_anything_is_written() {
        let base = std::env::temp_dir().join(format!("qg-certs-clash-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        // (Two hosts of one first name are refused by `generate` already.)
        for clash in [&["ca", "actor-a"][..], &["actor-a", "ca,10.0.0.2"][..]] {
            let d = generate(&hosts(clash)).expect("credentials");
            let e = write(&d, &base).expect_err("a clash is refused");
            assert!(matches!(e, CertError::BadHost { .. }), "{clash:?}: {e}");
            assert!(e.to_string().contains("must differ"), "{e}");
            assert!(!base.exists(), "{clash:?}: nothing written");
        }
    }

    #[test]
    fn files_are_owner_only_parse_back_and_are_never_overwritten() {
        let base = std::env::temp_dir().join(format!("qg-certs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        let dir = base.join("creds");
        let d = generate(&hosts(&["127.0.0.1", "actor-a"])).expect("credentials");
        let files = write(&d, &dir).expect("written");
        let names: Vec<String> = files
            .iter()
            .map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .map(|n| n.unwrap_or_default())
            .collect();
        assert_eq!(
            names,
            [
                "ca.pem",
                "127.0.0.1.pem",
                "127.0.0.1.key",
                "actor-a.pem",
                "actor-a.key"
            ]
        );
        let mode = |p: &Path| {
            std::fs::metadata(p)
                .map(|m| m.permissions().mode() & 0o777)
                .unwrap_or(0)
        };
        assert_eq!(mode(&dir), 0o700);
        for f in &files {
            assert_eq!(mode(f), 0o600, "{}", f.display());
        }
        let ca = CertificateDer::from_pem_file(dir.join("ca.pem")).expect("the CA parses back");
        let cert =
            CertificateDer::from_pem_file(dir.join("127.0.0.1.pem")).expect("a cert parses back");
        verify(&ca, &cert, "127.0.0.1").expect("the written certificate verifies");
        rustls_pki_types::PrivateKeyDer::from_pem_file(dir.join("127.0.0.1.key"))
            .expect("the key parses back");
        let again = generate(&hosts(&["127.0.0.1"])).expect("credentials");
        assert!(matches!(write(&again, &dir), Err(CertError::Exists(_))));
        let _ = std::fs::remove_dir_all(&base);
    }

    #[test]
    fn bad_hosts_are_refused_by_name() {
        for bad in ["", "a,,b", "-x", "a/b", "x y", "../etc"] {
            assert!(
                matches!(HostSpec::parse(bad), Err(CertError::BadHost { .. })),
                "{bad:?}"
            );
        }
        assert!(matches!(generate(&[]), Err(CertError::NoHosts)));
        assert!(matches!(
            generate(&hosts(&["a", "a,10.0.0.1"])),
            Err(CertError::DuplicateHost(_))
        ));
    }
}
