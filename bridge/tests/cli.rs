//! The binary refuses bad flags with exit code 2, naming the flag, before it opens anything.

use std::process::Command;

fn run(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_quadgain-bridge"))
        .args(args)
        .output()
        .expect("the bridge binary starts");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn bad_flags_exit_2_naming_the_flag() {
    let base = ["--run-id", "r1", "--connect", "tcp/127.0.0.1:9"];
    let cases: [(&[&str], &str); 6] = [
        (&["--role", "router", "--insecure-plain-tcp"], "--role"),
        (&["--role", "actor-host"], "--tls-cert"),
        (
            &[
                "--role",
                "actor-host",
                "--insecure-plain-tcp",
                "--listen",
                "udp/x:1",
            ],
            "--listen",
        ),
        (
            &[
                "--role",
                "actor-host",
                "--insecure-plain-tcp",
                "--window",
                "0",
            ],
            "--window",
        ),
        (
            &[
                "--role",
                "actor-host",
                "--insecure-plain-tcp",
                "--window",
                "18446744073709551615",
            ],
            "--window",
        ),
        (
            &[
                "--role",
                "learner-host",
                "--tls-cert",
                "/nonexistent/c.pem",
                "--tls-key",
                "/nonexistent/k.pem",
                "--tls-ca",
                "/nonexistent/ca.pem",
            ],
            "--tls-cert",
        ),
    ];
    for (extra, flag) in cases {
        let args: Vec<&str> = base.iter().chain(extra).copied().collect();
        let (code, stderr) = run(&args);
        assert_eq!(code, Some(2), "{args:?}: {stderr}");
        assert!(
            stderr.contains(&format!("error: {flag}")),
            "{args:?} should name {flag}: {stderr}"
        );
    }
}
