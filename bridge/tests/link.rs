//! Two zenoh sessions in one process over loopback: messages cross in both directions in
//! order, and with TLS a peer without a certificate of the deployment's CA gets nothing and
//! injects nothing.

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use quadgain_bridge::ledger::StreamId;
use quadgain_bridge::link::{Endpoint, Link, LinkConfig, Received, Security, TlsFiles};
use quadgain_bridge::wire::{Bytes, HostRole, LinkMsg};

const RUN_KEY: u64 = 0x5151;
const WAIT: Duration = Duration::from_secs(10);

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("the test can bind a loopback port")
        .port()
}

fn endpoint(port: u16) -> Endpoint {
    format!("tcp/127.0.0.1:{port}")
        .parse()
        .expect("a loopback endpoint parses")
}

fn config(role: HostRole, port: u16, security: Security) -> LinkConfig {
    let (listen, connect) = match role {
        HostRole::LearnerHost => (vec![endpoint(port)], vec![]),
        HostRole::ActorHost => (vec![], vec![endpoint(port)]),
    };
    LinkConfig {
        role,
        run_key: RUN_KEY,
        listen,
        connect,
        security,
        inbox: 256,
    }
}

fn fragment(host: u64, seq: u64) -> LinkMsg {
    LinkMsg::Fragment {
        host,
        stream: StreamId {
            actor: 1,
            incarnation: 9,
        },
        seq,
        header: Bytes(vec![seq as u8; 864]),
        records: Bytes(vec![7; 72 * 100]),
    }
}

/// Every message arriving at `link` within `within` (stops early after `want`).
fn drain(link: &Link, want: usize, within: Duration) -> Vec<LinkMsg> {
    let deadline = Instant::now() + within;
    let mut got = Vec::new();
    while got.len() < want {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            break;
        }
        match link.recv_timeout(left).expect("the link stays open") {
            Received::Msg(m) => got.push(m),
            Received::Malformed(e) => panic!("a malformed message on a clean link: {e}"),
            Received::Timeout => break,
        }
    }
    got
}

/// The learner host and an actor host see each other, then exchange `n` fragments one way
/// and an ack the other way, in order.
fn exchange(learner: &Link, actor: &Link, host: u64, n: u64) {
    assert!(
        actor.wait_for_peer(WAIT).expect("open"),
        "the learner host never subscribed"
    );
    assert!(
        learner.wait_for_peer(WAIT).expect("open"),
        "the actor host never subscribed"
    );
    for seq in 0..n {
        actor.send(&fragment(host, seq)).expect("send");
    }
    let got = drain(learner, n as usize, WAIT);
    let want: Vec<LinkMsg> = (0..n).map(|s| fragment(host, s)).collect();
    assert_eq!(got, want, "fragments lost, altered or reordered");
    let ack = LinkMsg::Ack {
        host,
        stream: StreamId {
            actor: 1,
            incarnation: 9,
        },
        upto: n,
    };
    learner.send(&ack).expect("send");
    assert_eq!(drain(actor, 1, WAIT), [ack]);
}

#[test]
fn two_sessions_exchange_messages_over_tcp() {
    let port = free_port();
    let learner = Link::open(&config(
        HostRole::LearnerHost,
        port,
        Security::InsecurePlainTcp,
    ))
    .expect("open");
    let actor = Link::open(&config(
        HostRole::ActorHost,
        port,
        Security::InsecurePlainTcp,
    ))
    .expect("open");
    exchange(&learner, &actor, 42, 200);
    // A session of another run shares the port but not the keys: it hears nothing.
    let other = Link::open(&LinkConfig {
        run_key: RUN_KEY + 1,
        ..config(HostRole::ActorHost, port, Security::InsecurePlainTcp)
    })
    .expect("open");
    assert!(!other.wait_for_peer(Duration::from_secs(2)).expect("open"));
    learner
        .send(&LinkMsg::Alive {
            host: 0,
            actors: vec![],
        })
        .expect("send");
    assert_eq!(drain(&other, 1, Duration::from_secs(2)), []);
    assert_eq!(drain(&actor, 1, WAIT).len(), 1);
    other.close().expect("close");
    actor.close().expect("close");
    learner.close().expect("close");
}

/// A CA, and certificates it signs for 127.0.0.1, written as PEM files in `dir`.
struct Ca {
    key: rcgen::KeyPair,
    cert: rcgen::Certificate,
    dir: PathBuf,
}

impl Ca {
    fn new(dir: &Path, name: &str) -> Self {
        let key = rcgen::KeyPair::generate().expect("a key pair");
        let mut p = rcgen::CertificateParams::new(Vec::<String>::new()).expect("CA params");
        p.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
        p.distinguished_name
            .push(rcgen::DnType::CommonName, format!("{name} CA"));
        p.key_usages = vec![
            rcgen::KeyUsagePurpose::KeyCertSign,
            rcgen::KeyUsagePurpose::CrlSign,
        ];
        let cert = p.self_signed(&key).expect("a self-signed CA");
        let dir = dir.join(name);
        std::fs::create_dir_all(&dir).expect("a test directory");
        std::fs::write(dir.join("ca.pem"), cert.pem()).expect("write");
        Self { key, cert, dir }
    }

    /// Files for a host: its certificate (signed by this CA), key, and `trust`'s CA file.
    fn host(&self, name: &str, trust: &Ca) -> TlsFiles {
        let key = rcgen::KeyPair::generate().expect("a key pair");
        let mut p =
            rcgen::CertificateParams::new(vec!["127.0.0.1".to_string()]).expect("host params");
        p.distinguished_name.push(rcgen::DnType::CommonName, name);
        p.extended_key_usages = vec![
            rcgen::ExtendedKeyUsagePurpose::ServerAuth,
            rcgen::ExtendedKeyUsagePurpose::ClientAuth,
        ];
        let cert = p.signed_by(&key, &self.cert, &self.key).expect("signed");
        let (c, k) = (
            self.dir.join(format!("{name}.pem")),
            self.dir.join(format!("{name}.key")),
        );
        std::fs::write(&c, cert.pem()).expect("write");
        std::fs::write(&k, key.serialize_pem()).expect("write");
        TlsFiles {
            cert: c,
            key: k,
            ca: trust.dir.join("ca.pem"),
        }
    }
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("quadgain-bridge-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("a temporary directory");
    d
}

#[test]
fn with_tls_only_holders_of_a_deployment_certificate_exchange_messages() {
    let dir = temp_dir("tls");
    let deploy = Ca::new(&dir, "deploy");
    let rogue = Ca::new(&dir, "rogue");
    let port = free_port();
    let tls = |f: TlsFiles| Security::Tls(f);
    let learner = Link::open(&config(
        HostRole::LearnerHost,
        port,
        tls(deploy.host("learner", &deploy)),
    ))
    .expect("open");
    // Outsiders first, so that they have had every chance by the time the insider is in.
    // One with its own CA throughout; one that trusts the deployment's CA (so it accepts
    // the learner host) but shows a certificate of another CA (so mTLS refuses it).
    let outsider = Link::open(&config(
        HostRole::ActorHost,
        port,
        tls(rogue.host("outsider", &rogue)),
    ))
    .expect("open");
    let impostor = Link::open(&config(
        HostRole::ActorHost,
        port,
        tls(rogue.host("impostor", &deploy)),
    ))
    .expect("open");
    let actor = Link::open(&config(
        HostRole::ActorHost,
        port,
        tls(deploy.host("actor", &deploy)),
    ))
    .expect("open");
    // The insider works (this is what shows the test can tell).
    exchange(&learner, &actor, 7, 20);
    for (name, l) in [("outsider", &outsider), ("impostor", &impostor)] {
        assert!(
            !l.wait_for_peer(Duration::from_secs(2)).expect("open"),
            "the {name} sees the learner host's subscriber"
        );
        l.send(&fragment(666, 0))
            .expect("a put without a peer is no error");
    }
    learner
        .send(&LinkMsg::Alive {
            host: 1,
            actors: vec![],
        })
        .expect("send");
    // The insider gets the learner host's message; the others nothing.
    assert_eq!(drain(&actor, 1, WAIT).len(), 1);
    for (name, l) in [("outsider", &outsider), ("impostor", &impostor)] {
        let got = drain(l, 1, Duration::from_secs(1));
        assert!(got.is_empty(), "the {name} received {got:?}");
    }
    // And nothing of theirs reached the learner host.
    let got = drain(&learner, 1, Duration::from_secs(2));
    assert!(got.is_empty(), "the learner host received {got:?}");
    for l in [actor, impostor, outsider, learner] {
        l.close().expect("close");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The next message of `link` that `pick` accepts, within `timeout`.
fn recv_where(link: &Link, timeout: Duration, pick: impl Fn(&LinkMsg) -> bool) -> Option<LinkMsg> {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        if let Received::Msg(m) = link.recv_timeout(Duration::from_millis(200)).expect("open")
            && pick(&m)
        {
            return Some(m);
        }
    }
    None
}

/// An actor-host bridge's configuration for run `tag-<pid>` (insecure, on a free loopback
/// port), the bare link of that run's learner host it will connect to, and the run's domain.
fn actor_host_under_test(
    tag: &str,
) -> (
    quadgain_bridge::BridgeConfig,
    Link,
    quadgain_protocol::transport::RunDomain,
) {
    let port = free_port();
    let run_id = format!("{tag}-{}", std::process::id());
    let actor = quadgain_bridge::BridgeConfig::from_flags(&quadgain_bridge::Flags {
        run_id: run_id.clone(),
        role: "actor-host".into(),
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        insecure_plain_tcp: true,
        window: 4,
        ..quadgain_bridge::Flags::default()
    })
    .expect("good flags");
    let learner = Link::open(&LinkConfig {
        run_key: actor.link.run_key,
        ..config(HostRole::LearnerHost, port, Security::InsecurePlainTcp)
    })
    .expect("open");
    let domain = quadgain_protocol::transport::RunDomain::new(&run_id).expect("a valid run id");
    (actor, learner, domain)
}

#[test]
fn an_actor_host_says_hello_installs_the_learners_token_and_reports_liveness() {
    use quadgain_bridge::wire::{Hello, WIRE_VERSION};
    use quadgain_protocol::transport::read_session_token;
    use std::sync::atomic::{AtomicBool, Ordering};
    // The learner host's side: a bare link of the run.
    let (actor, learner, domain) = actor_host_under_test("serve-test");
    let stop = AtomicBool::new(false);
    const TOKEN: u64 = 0x0123_4567_89ab_cdef;
    let report = std::thread::scope(|s| {
        let a = s.spawn(|| quadgain_bridge::serve(&actor, &stop));
        let hello = recv_where(&learner, Duration::from_secs(10), |m| {
            matches!(m, LinkMsg::Hello(_))
        });
        let Some(LinkMsg::Hello(h)) = hello else {
            panic!("no hello from the actor host");
        };
        assert_eq!(
            (h.role, h.session, h.run_key),
            (HostRole::ActorHost, 0, actor.link.run_key)
        );
        assert!(h.streams.is_empty(), "nothing was sent yet: {h:?}");
        learner
            .send(&LinkMsg::Hello(Hello {
                wire_version: WIRE_VERSION,
                host: 99,
                role: HostRole::LearnerHost,
                run_key: actor.link.run_key,
                session: TOKEN,
                streams: Vec::new(),
            }))
            .expect("send");
        // Once the services exist the actor host reports its (no) actors every second.
        let alive = recv_where(&learner, Duration::from_secs(10), |m| {
            matches!(m, LinkMsg::Alive { .. })
        });
        assert!(
            matches!(&alive, Some(LinkMsg::Alive { host, actors }) if *host == actor.host && actors.is_empty()),
            "{alive:?}"
        );
        assert_eq!(read_session_token(&domain).expect("installed"), TOKEN);
        stop.store(true, Ordering::Relaxed);
        a.join().expect("the actor-host bridge does not panic")
    });
    let report = report.expect("serve ends cleanly");
    assert!(report.received >= 1, "{report:?}");
    assert_eq!(report.malformed, 0, "{report:?}");
    learner.close().expect("close");
    domain.remove_if_unused(true);
}

#[test]
fn bytes_that_are_no_message_arrive_as_malformed_and_the_link_goes_on() {
    use zenoh::Wait;
    let port = free_port();
    let learner = Link::open(&config(
        HostRole::LearnerHost,
        port,
        Security::InsecurePlainTcp,
    ))
    .expect("open");
    // A raw zenoh peer on the same (insecure) link puts garbage, then a real message.
    let mut c = zenoh::Config::default();
    for (k, v) in [
        ("mode", "\"peer\"".to_string()),
        ("scouting/multicast/enabled", "false".to_string()),
        ("connect/endpoints", format!("[\"tcp/127.0.0.1:{port}\"]")),
    ] {
        c.insert_json5(k, &v).expect("a valid zenoh setting");
    }
    let raw = zenoh::open(c).wait().expect("open");
    let key = quadgain_bridge::link::key(RUN_KEY, HostRole::LearnerHost);
    let publisher = raw
        .declare_publisher(key)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .wait()
        .expect("declare");
    let listener = publisher.matching_listener().wait().expect("declare");
    if !publisher
        .matching_status()
        .wait()
        .expect("status")
        .matching()
    {
        let s = listener.recv_timeout(WAIT).expect("open");
        assert!(
            s.is_some_and(|s| s.matching()),
            "the learner host never subscribed"
        );
    }
    publisher.put(vec![200u8, 1, 2, 3]).wait().expect("put");
    publisher
        .put(fragment(5, 0).encode().expect("encodes"))
        .wait()
        .expect("put");
    let first = learner.recv_timeout(WAIT).expect("open");
    assert!(matches!(first, Received::Malformed(_)), "{first:?}");
    assert_eq!(drain(&learner, 1, WAIT), [fragment(5, 0)]);
    drop(listener);
    drop(publisher);
    raw.close().wait().expect("close");
    learner.close().expect("close");
}

/// A malformed broadcast from the learner host (a header or a parameter vector of the wrong
/// length) is dropped and counted by the actor host, which serves on: it used to end the
/// bridge, and with it the host's every actor.
#[test]
fn an_actor_host_counts_malformed_broadcasts_and_serves_on() {
    use quadgain_bridge::wire::{Hello, WIRE_VERSION};
    use quadgain_protocol::layout::N_PARAMS;
    use quadgain_protocol::message::WeightsHeader;
    use std::sync::atomic::{AtomicBool, Ordering};
    let (actor, learner, domain) = actor_host_under_test("malformed-test");
    let stop = AtomicBool::new(false);
    let header = std::mem::size_of::<WeightsHeader>();
    let report = std::thread::scope(|s| {
        let a = s.spawn(|| quadgain_bridge::serve(&actor, &stop));
        assert!(
            recv_where(&learner, WAIT, |m| matches!(m, LinkMsg::Hello(_))).is_some(),
            "no hello from the actor host"
        );
        learner
            .send(&LinkMsg::Hello(Hello {
                wire_version: WIRE_VERSION,
                host: 99,
                role: HostRole::LearnerHost,
                run_key: actor.link.run_key,
                session: 0x77,
                streams: Vec::new(),
            }))
            .expect("send");
        // Its services are up once it reports liveness.
        assert!(
            recv_where(&learner, WAIT, |m| matches!(m, LinkMsg::Alive { .. })).is_some(),
            "no liveness report"
        );
        let bad = [
            LinkMsg::Weights {
                version: 1,
                header: Bytes(vec![0; header - 1]),
                params: Bytes(vec![0; 4 * N_PARAMS]),
            },
            LinkMsg::Weights {
                version: 1,
                header: Bytes(vec![0; header]),
                params: Bytes(vec![0; 4 * (N_PARAMS + 1)]),
            },
            LinkMsg::Control {
                version: 1,
                msg: Bytes(vec![0; 3]),
            },
        ];
        for m in &bad {
            learner.send(m).expect("send");
        }
        // Still serving: it goes on reporting liveness after all three.
        std::thread::sleep(Duration::from_millis(500));
        assert!(
            !a.is_finished(),
            "the actor host ended on a malformed broadcast"
        );
        assert!(
            recv_where(&learner, WAIT, |m| matches!(m, LinkMsg::Alive { .. })).is_some(),
            "no liveness report after the malformed broadcasts"
        );
        stop.store(true, Ordering::Relaxed);
        a.join().expect("the actor-host bridge does not panic")
    });
    let report = report.expect("serve ends cleanly");
    assert_eq!(report.malformed, 3, "{report:?}");
    learner.close().expect("close");
    domain.remove_if_unused(true);
}

/// A malformed item from an actor host (a fragment header of the wrong length, a membership
/// message of the wrong length, an actor id no run has) is dropped and counted by the learner
/// host, which serves on; the fragment is acknowledged, so its stream goes on. Each of these
/// used to end the bridge, and with it the run.
#[test]
fn a_learner_host_counts_malformed_items_acknowledges_them_and_serves_on() {
    use quadgain_bridge::wire::{Hello, WIRE_VERSION};
    use quadgain_bridge::{BridgeConfig, Flags};
    use quadgain_protocol::layout::N_PARAMS;
    use quadgain_protocol::transport::{LearnerPorts, RunDomain, create_session_token};
    use std::sync::atomic::{AtomicBool, Ordering};
    let port = free_port();
    let run_id = format!("malformed-lh-{}", std::process::id());
    let bridge = BridgeConfig::from_flags(&Flags {
        run_id: run_id.clone(),
        role: "learner-host".into(),
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        insecure_plain_tcp: true,
        window: 64,
        ..Flags::default()
    })
    .expect("good flags");
    // The learner's side: its session token and services, as the learner makes them.
    let domain = RunDomain::new(&run_id).expect("a valid run id");
    create_session_token(&domain).expect("the test owns the domain");
    let services = LearnerPorts::create(&domain, N_PARAMS).expect("the services open");
    let actor_host = Link::open(&LinkConfig {
        run_key: bridge.link.run_key,
        ..config(HostRole::ActorHost, port, Security::InsecurePlainTcp)
    })
    .expect("open");
    let stop = AtomicBool::new(false);
    let stream = StreamId {
        actor: 1,
        incarnation: 9,
    };
    let report = std::thread::scope(|s| {
        let b = s.spawn(|| quadgain_bridge::serve(&bridge, &stop));
        actor_host.wait_for_peer(WAIT).expect("open");
        actor_host
            .send(&LinkMsg::Hello(Hello {
                wire_version: WIRE_VERSION,
                host: 5,
                role: HostRole::ActorHost,
                run_key: bridge.link.run_key,
                session: 0,
                streams: Vec::new(),
            }))
            .expect("send");
        assert!(
            recv_where(&actor_host, WAIT, |m| matches!(m, LinkMsg::Hello(_))).is_some(),
            "no hello from the learner host"
        );
        let bad = [
            LinkMsg::Fragment {
                host: 5,
                stream,
                seq: 0,
                header: Bytes(vec![0; 3]),
                records: Bytes(vec![0; 72 * 4]),
            },
            LinkMsg::Member {
                host: 5,
                stream,
                msg: Bytes(vec![0; 3]),
            },
            LinkMsg::Fragment {
                host: 5,
                stream: StreamId {
                    actor: 5000,
                    incarnation: 9,
                },
                seq: 0,
                header: Bytes(vec![0; 3]),
                records: Bytes(Vec::new()),
            },
        ];
        for m in &bad {
            actor_host.send(m).expect("send");
        }
        let ack = recv_where(&actor_host, WAIT, |m| matches!(m, LinkMsg::Ack { .. }));
        assert_eq!(
            ack,
            Some(LinkMsg::Ack {
                host: 5,
                stream,
                upto: 1
            }),
            "the malformed fragment is acknowledged"
        );
        std::thread::sleep(Duration::from_millis(300));
        assert!(
            !b.is_finished(),
            "the learner host ended on a malformed item"
        );
        stop.store(true, Ordering::Relaxed);
        b.join().expect("the learner-host bridge does not panic")
    });
    let report = report.expect("serve ends cleanly");
    assert_eq!(report.malformed, 3, "{report:?}");
    assert_eq!(report.fragments, 0, "nothing malformed reached the learner");
    drop(services);
    actor_host.close().expect("close");
    domain.remove_if_unused(true);
}
