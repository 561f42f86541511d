//! The bridge under systemd, as `deploy/pi/robot-bridge.service` runs it (`Type=notify`,
//! `WatchdogSec=`, `Restart=always`), played by this test: the real `robot-bridge` process
//! with `NOTIFY_SOCKET` on a socket the test reads and `WATCHDOG_USEC` set. It says
//! `READY=1`, the control loop feeds the watchdog within every interval, and when the
//! journal returns ENOSPC while the robot acts, the process vents, says `STOPPING=1` and
//! exits non-zero (so that systemd restarts it) instead of living on without its courier.

use crate::common::{config, dir, peer_of, policy};
use keyexprs::runtime::{free_port, ChildProc};
use keyexprs::{encode, FleetKeys};
use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::time::{Duration, Instant};

const FLEET: &str = "systemd";
/// `WatchdogSec=1` as systemd passes it.
const WATCHDOG: Duration = Duration::from_secs(1);

#[tokio::test(flavor = "multi_thread")]
async fn the_bridge_feeds_the_watchdog_and_exits_non_zero_when_its_journal_fails() {
    // `config` starts from an empty scratch directory.
    let mut cfg = config("systemd");
    cfg.control_priority = Some(10);
    let scratch = dir("systemd");
    std::fs::create_dir_all(&scratch).unwrap();
    // A socket's path is limited to 107 bytes, which a deep checkout's `target/tmp` may pass.
    let socket_path =
        std::env::temp_dir().join(format!("bridge-notify-{}.sock", std::process::id()));
    let _ = std::fs::remove_file(&socket_path);
    let socket = UnixDatagram::bind(&socket_path).unwrap();
    socket
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let cfg_path = scratch.join("bridge.json");
    std::fs::write(&cfg_path, serde_json::to_vec(&cfg).unwrap()).unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port().unwrap());
    let args: Vec<String> = [
        "--config",
        cfg_path.to_str().unwrap(),
        "--fleet",
        FLEET,
        "--listen",
        &endpoint,
    ]
    .map(String::from)
    .to_vec();
    let usec = WATCHDOG.as_micros().to_string();
    let mut bridge = ChildProc::spawn_with_env(
        "robot-bridge",
        Path::new(env!("CARGO_BIN_EXE_robot-bridge")),
        &args,
        &[
            ("NOTIFY_SOCKET", socket_path.to_str().unwrap()),
            ("WATCHDOG_USEC", &usec),
            ("SNAKE_FAULT_SWITCHES", "journal_enospc"),
        ],
        &scratch,
    )
    .unwrap();

    let mut buf = [0u8; 256];
    let mut recv = || -> Option<String> {
        let n = socket.recv(&mut buf).ok()?;
        Some(String::from_utf8_lossy(&buf[..n]).trim().to_owned())
    };
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        assert!(Instant::now() < deadline, "no READY=1 from the bridge");
        assert!(
            bridge.exited().is_none(),
            "the bridge exited before READY=1"
        );
        if recv().as_deref() == Some("READY=1") {
            break;
        }
    }

    // The learner's side: a fresh policy every half second makes the robot act.
    let peer = peer_of(FLEET, endpoint).await;
    let policy_key = FleetKeys::new(FLEET).unwrap().policy();
    let mut last_put = None::<Instant>;
    let mut last_feed = Instant::now();
    let mut longest_gap = Duration::ZERO;
    let mut feeds = 0u32;
    let mut stopping = false;
    let deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        assert!(
            Instant::now() < deadline,
            "the bridge lived on after its journal failed"
        );
        if last_put.is_none_or(|t| t.elapsed() >= Duration::from_millis(500)) {
            last_put = Some(Instant::now());
            let payload = encode(&policy(FLEET, 1)).unwrap();
            peer.put(&policy_key, payload).await.unwrap();
        }
        match recv().as_deref() {
            Some("WATCHDOG=1") => {
                longest_gap = longest_gap.max(last_feed.elapsed());
                last_feed = Instant::now();
                feeds += 1;
            }
            Some("STOPPING=1") => stopping = true,
            _ => {}
        }
        if let Some(status) = bridge.exited() {
            break status;
        }
    };
    let _ = std::fs::remove_file(&socket_path);
    let log = std::fs::read_to_string(scratch.join("robot-bridge.log")).unwrap_or_default();
    assert!(
        !status.success(),
        "the bridge exited with {status}; its log:\n{log}"
    );
    assert!(log.contains("No space left on device"), "{log}");
    assert!(stopping, "no STOPPING=1 before the exit");
    assert!(feeds >= 2, "the watchdog was fed {feeds} times");
    assert!(
        longest_gap < WATCHDOG,
        "the watchdog went {longest_gap:?} unfed: systemd would have killed the bridge"
    );
    println!("watchdog: {feeds} feeds, longest gap {longest_gap:?}; exit {status}");
    peer.close().await.unwrap();
}
