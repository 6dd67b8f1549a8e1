//! A tiny TCP probe for the `hosts` test: `qg-net-probe listen ADDR:PORT` accepts connections
//! and greets each with `hello`; `qg-net-probe connect ADDR:PORT TIMEOUT_MS` exits 0 when it
//! gets the greeting within the timeout, 1 (with the error on stderr) when not.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::time::Duration;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let usage = "usage: qg-net-probe listen ADDR:PORT | connect ADDR:PORT TIMEOUT_MS";
    let addr: SocketAddr = args
        .get(2)
        .and_then(|a| a.parse().ok())
        .unwrap_or_else(|| fail(usage));
    match args.get(1).map(String::as_str) {
        Some("listen") => {
            let l = TcpListener::bind(addr).unwrap_or_else(|e| fail(&format!("bind {addr}: {e}")));
            eprintln!("listening on {addr}");
            for s in l.incoming().flatten() {
                let mut s = s;
                let _ = s.write_all(b"hello\n");
            }
        }
        Some("connect") => {
            let ms: u64 = args
                .get(3)
                .and_then(|a| a.parse().ok())
                .unwrap_or_else(|| fail(usage));
            let t = Duration::from_millis(ms);
            let mut s = TcpStream::connect_timeout(&addr, t)
                .unwrap_or_else(|e| fail(&format!("connect {addr}: {e}")));
            s.set_read_timeout(Some(t))
                .unwrap_or_else(|e| fail(&format!("read timeout: {e}")));
            let mut got = [0u8; 6];
            s.read_exact(&mut got)
                .unwrap_or_else(|e| fail(&format!("read from {addr}: {e}")));
            if &got != b"hello\n" {
                fail(&format!("{addr} answered {got:?}"));
            }
            println!("connected to {addr}");
        }
        _ => fail(usage),
    }
}

/// Print `msg` and exit 1.
fn fail(msg: &str) -> ! {
    eprintln!("qg-net-probe: {msg}");
    std::process::exit(1)
}
