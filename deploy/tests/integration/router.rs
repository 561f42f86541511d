//! `snakectl router` is secure by default: a real router process refuses a non-loopback
//! endpoint without an access-control list, binds nothing, and says why; on loopback it
//! serves as before.

use crate::common;

use keyexprs::runtime::{free_port, ChildProc};
use std::net::TcpStream;
use std::time::Duration;

fn router(dir: &std::path::Path, name: &str, listen: &str) -> ChildProc {
    let args = ["router", "--listen", listen].map(str::to_owned);
    ChildProc::spawn(name, common::snakectl(), &args, dir).unwrap()
}

#[test]
fn a_router_beyond_loopback_without_an_acl_is_refused_and_binds_nothing() {
    let dir = std::env::temp_dir().join(format!("router-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let port = free_port().unwrap();
    let mut open = router(&dir, "open", &format!("tcp/0.0.0.0:{port}"));
    let status = open
        .wait_or_kill(Duration::from_secs(10))
        .expect("the router should refuse at once");
    assert!(!status.success());
    let log = std::fs::read_to_string(dir.join("open.log")).unwrap();
    assert!(
        log.contains("refusing to listen on tcp/0.0.0.0:") && log.contains("--insecure"),
        "{log}"
    );
    assert!(TcpStream::connect(("127.0.0.1", port)).is_err());

    // The same router on loopback runs and accepts connections.
    let port = free_port().unwrap();
    let mut local = router(&dir, "local", &format!("tcp/127.0.0.1:{port}"));
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(local.exited().is_none(), "the loopback router exited");
        assert!(std::time::Instant::now() < deadline, "nothing listens");
        std::thread::sleep(Duration::from_millis(50));
    }
    while local.stdout_lines().is_empty() {
        assert!(std::time::Instant::now() < deadline, "no start-up line");
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(local.stdout_lines()[0].contains("listening on"));
    // Its SIGTERM handler is installed just after that line.
    std::thread::sleep(Duration::from_millis(300));
    assert!(local
        .stop(Duration::from_secs(10))
        .is_some_and(|s| s.success()));
    let _ = std::fs::remove_dir_all(&dir);
}
