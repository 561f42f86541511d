//! `snakectl dashboard` in a real browser: a learner and two sim workers on the snake MDP
//! (127.0.0.1, explicit endpoints), the dashboard with the sim config, and the page loaded
//! in headless Chromium. The rendered DOM must show both workers, a policy version that
//! rises between two loads, the type map with its ARI, a pose published on the pose key; a
//! SIGKILLed worker must leave the page within [`GONE_WITHIN`], and a SIGKILLed learner must
//! put up the banner and mark the numbers stale within the same bound. Screenshots are
//! saved as `target/dashboard.png` (live) and `target/dashboard-learner-gone.png`.

use crate::common;

use common::Cluster;
use keyexprs::runtime::ChildProc;
use keyexprs::{PoseMsg, Role, SCHEMA_VERSION};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Debian's Chromium, which `deploy/test-deps.sh` installs.
const CHROMIUM: &str = "/usr/bin/chromium";
/// A SIGKILLed node is off the page (and a killed learner flagged) within this, measured
/// from the kill to a loaded page without it: the liveliness drop at the router, the next
/// push (500 ms) and one page load.
const GONE_WITHIN: Duration = Duration::from_secs(8);
/// How long one page load may take.
const LOAD_LIMIT: Duration = Duration::from_secs(25);

/// Headless Chromium runs: each with a fresh profile, its whole process group SIGKILLed
/// when done or when the test fails.
struct Browser {
    dir: PathBuf,
    runs: u32,
}

/// Kills a Chromium's process group (its zygote and renderers too) on drop.
struct Group(ChildProc);

impl Drop for Group {
    fn drop(&mut self) {
        // SAFETY: kill(2) has no memory-safety preconditions; the child leads its own group.
        unsafe {
            libc::kill(-(self.0.pid() as libc::pid_t), libc::SIGKILL);
        }
    }
}

impl Browser {
    fn new(dir: &Path) -> Browser {
        assert!(
            Path::new(CHROMIUM).exists(),
            "{CHROMIUM} is missing: run `bash deploy/test-deps.sh` (it installs chromium)"
        );
        Browser {
            dir: dir.to_owned(),
            runs: 0,
        }
    }

    /// Runs Chromium on `url` with `extra` flags; returns what it printed on stdout.
    fn run(&mut self, url: &str, extra: &[String]) -> String {
        self.runs += 1;
        let name = format!("chromium{}", self.runs);
        let profile = self.dir.join(format!("{name}-profile"));
        std::fs::create_dir_all(&profile).unwrap();
        let mut args: Vec<String> = [
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        args.push(format!("--user-data-dir={}", profile.display()));
        args.extend(extra.iter().cloned());
        args.push(url.to_owned());
        let child = ChildProc::spawn(&name, Path::new(CHROMIUM), &args, &self.dir).unwrap();
        let mut group = Group(child);
        let status = group.0.wait_or_kill(LOAD_LIMIT);
        let out = std::fs::read_to_string(self.dir.join(format!("{name}.out"))).unwrap();
        let log = std::fs::read_to_string(self.dir.join(format!("{name}.log"))).unwrap();
        assert!(
            status.is_some_and(|s| s.success()),
            "chromium did not finish within {LOAD_LIMIT:?} ({status:?}): {log}"
        );
        out
    }

    /// The DOM after the page has loaded and rendered (3 s after the navigation: virtual time would wait for ever on the open event stream).
    fn dom(&mut self, url: &str) -> String {
        let dom = self.run(url, &["--timeout=3000".into(), "--dump-dom".into()]);
        assert!(
            attr(&dom, "<body", "data-loaded").as_deref() == Some("1"),
            "the page did not render: {dom}"
        );
        dom
    }

    /// A 1280x1000 screenshot of the page to `path`.
    fn screenshot(&mut self, url: &str, path: &Path) {
        let _ = std::fs::remove_file(path);
        self.run(
            url,
            &[
                "--timeout=3000".into(),
                "--window-size=1280,1000".into(),
                format!("--screenshot={}", path.display()),
            ],
        );
        let png = std::fs::read(path).unwrap_or_default();
        assert!(png.starts_with(b"\x89PNG"), "no screenshot at {path:?}");
    }
}

/// Attribute `name` of the first start tag that contains `needle` (`None`: no such tag or
/// attribute).
fn attr(dom: &str, needle: &str, name: &str) -> Option<String> {
    let at = dom.find(needle)?;
    let start = dom[..=at].rfind('<')?;
    let tag = &dom[start..start + dom[start..].find('>')?];
    let key = format!(" {name}=\"");
    let from = tag.find(&key)? + key.len();
    Some(tag[from..from + tag[from..].find('"')?].to_owned())
}

/// The `data-value` of the element with id `id`, as a number.
fn value(dom: &str, id: &str) -> f64 {
    attr(dom, &format!("id=\"{id}\""), "data-value")
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no numeric data-value on #{id}: {dom}"))
}

/// Whether the node table has a row for `role`/`id`.
fn has_row(dom: &str, role: &str, id: &str) -> bool {
    dom.contains(&format!("data-role=\"{role}\" data-id=\"{id}\""))
}

/// `GET path` of the dashboard at `base` (`http://ADDR/`); the body.
fn http_get(base: &str, path: &str) -> String {
    let addr = base.trim_start_matches("http://").trim_end_matches('/');
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    write!(s, "GET {path} HTTP/1.0\r\nHost: {addr}\r\n\r\n").unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    let (head, body) = text.split_once("\r\n\r\n").unwrap();
    assert!(
        head.starts_with("HTTP/1.0 200") || head.starts_with("HTTP/1.1 200"),
        "{head}"
    );
    body.to_owned()
}

/// The first `state` event of the dashboard's `/events` stream, decoded (bounded).
fn first_event(base: &str) -> serde_json::Value {
    let addr = base.trim_start_matches("http://").trim_end_matches('/');
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    write!(s, "GET /events HTTP/1.1\r\nHost: {addr}\r\n\r\n").unwrap();
    let (mut text, mut buf) = (String::new(), [0u8; 65536]);
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        if let Some(at) = text.find("event: state\ndata: ") {
            let rest = &text[at + 19..];
            if let Some(end) = rest.find('\n') {
                return serde_json::from_str(&rest[..end]).unwrap();
            }
        }
        assert!(Instant::now() < deadline, "no state event: {text}");
        let n = s.read(&mut buf).unwrap();
        assert!(n > 0, "the event stream closed: {text}");
        text.push_str(&String::from_utf8_lossy(&buf[..n]));
    }
}

/// The dashboard's URL, from the line it prints once listening (bounded).
fn listening_url(dash: &ChildProc, limit: Duration) -> String {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(v) = dash.last_json_line(|v| v["event"] == "listening") {
            return v["url"].as_str().unwrap().to_owned();
        }
        assert!(Instant::now() < deadline, "the dashboard never listened");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Loads the page until `done(dom)` holds; the time from `since` and the DOM. Fails past
/// `limit`.
fn load_until(
    b: &mut Browser,
    url: &str,
    since: Instant,
    limit: Duration,
    what: &str,
    done: impl Fn(&str) -> bool,
) -> (Duration, String) {
    loop {
        let dom = b.dom(url);
        let took = since.elapsed();
        if done(&dom) {
            return (took, dom);
        }
        assert!(took < limit, "{what} not within {limit:?}: {dom}");
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn the_page_shows_the_live_fleet_and_drops_what_died() {
    let c = Cluster::new("dash").await;
    let mut browser = Browser::new(&c.dir);
    let sim_config = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../sim/config/snake.default.json"
    );
    let snake = ["--env", "snake"];
    let mut learner = c.learner("learner", &snake);
    c.wait_alive(Role::Learner, "learner", Duration::from_secs(10))
        .await;
    let w0 = c.worker("w0", 0, "500", &snake);
    let mut w1 = c.worker("w1", 1, "500", &snake);
    c.wait_policy(Duration::from_secs(30), |p| p.sim_transitions > 500)
        .await;
    let mut dash = c.spawn(
        "dashboard",
        &["dashboard"],
        &["--http", "127.0.0.1:0", "--sim-config", sim_config],
    );
    let url = listening_url(&dash, Duration::from_secs(20));
    for w in ["w0", "w1"] {
        c.wait_alive(Role::Sim, w, Duration::from_secs(10)).await;
    }
    // A pose on the pose key, as a localisation relay puts it, and stats that do not decode.
    let pose_key = c.keys.pose("pi").unwrap();
    let posing = {
        let session = c.session.clone();
        tokio::spawn(async move {
            loop {
                let p = PoseMsg {
                    schema_version: SCHEMA_VERSION,
                    x: 2.5,
                    y: 3.25,
                    theta: 0.5,
                };
                let json = keyexprs::to_json(&p).unwrap();
                session.put(&pose_key, json).await.unwrap();
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
        })
    };
    let bad_key = c.keys.stats(Role::Sim, "garbage").unwrap();
    c.session.put(&bad_key, "{not json").await.unwrap();
    tokio::time::sleep(Duration::from_millis(1500)).await;

    let first = browser.dom(&url);
    assert_eq!(
        attr(&first, "<body", "data-learner").as_deref(),
        Some("live")
    );
    assert_eq!(value(&first, "worker-count"), 2.0, "{first}");
    assert!(has_row(&first, "sim", "w0") && has_row(&first, "sim", "w1"));
    assert!(has_row(&first, "learner", "learner"));
    assert!(
        !has_row(&first, "sim", "garbage"),
        "stats alone are no presence"
    );
    let v1 = value(&first, "policy-version");
    assert!(v1 > 0.0);
    assert_eq!(
        attr(&first, "id=\"policy-version\"", "data-stale").as_deref(),
        Some("false")
    );
    assert!(
        attr(&first, "id=\"banner\"", "hidden").is_some(),
        "a banner while live"
    );
    // Wait (bounded) until some cell has a known type, so that the map has an ARI.
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let state: serde_json::Value = serde_json::from_str(&http_get(&url, "/api/state")).unwrap();
        if state["map"]["ari"].is_number() {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "no known cell on the map: {}",
            state["map"]
        );
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    let second = browser.dom(&url);
    let v2 = value(&second, "policy-version");
    assert!(
        v2 > v1,
        "the policy version did not rise between loads: {v1} then {v2}"
    );
    // Two workers stepping: the rate over the last 5 s of stats is not one bursty period's.
    let ingest = value(&second, "ingest-rate");
    assert!(
        ingest > 10.0,
        "ingest rate {ingest}/s with two workers stepping"
    );
    let ari = attr(&second, "id=\"map-score\"", "data-ari").unwrap();
    let ari: f64 = ari
        .parse()
        .unwrap_or_else(|_| panic!("no ARI on the map: {second}"));
    assert!((-1.0..=1.0).contains(&ari), "{ari}");
    assert!(second.contains("id=\"map-img\"") && second.contains("src=\"data:image/svg+xml"));
    assert_eq!(
        attr(&second, "data-robot=\"pi\"", "data-x").as_deref(),
        Some("2.5")
    );
    let state: serde_json::Value = serde_json::from_str(&http_get(&url, "/api/state")).unwrap();
    assert!(
        state["bad_inputs"]["stats"].as_u64().unwrap() >= 1,
        "{state}"
    );
    assert_eq!(state["sim_workers"], 2);
    let event = first_event(&url);
    assert_eq!(event["sim_workers"], 2, "{event}");
    assert!(
        state["nodes"][0]["stats_age_s"].as_f64().is_some(),
        "values carry their age"
    );
    let shot = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/dashboard.png");
    browser.screenshot(&url, &shot);

    // A SIGKILLed worker: its session, and with it its liveliness token, is gone.
    w1.kill();
    let killed = Instant::now();
    let (gone, dom) = load_until(
        &mut browser,
        &url,
        killed,
        GONE_WITHIN,
        "w1 off the page",
        |d| !has_row(d, "sim", "w1"),
    );
    assert_eq!(value(&dom, "worker-count"), 1.0, "{dom}");
    assert!(has_row(&dom, "sim", "w0"));
    eprintln!("dashboard: a SIGKILLed worker left the page after {gone:?} (bound {GONE_WITHIN:?})");

    // A SIGKILLed learner: the banner goes up and its numbers are marked stale.
    learner.kill();
    let killed = Instant::now();
    let (flagged, dom) = load_until(
        &mut browser,
        &url,
        killed,
        GONE_WITHIN,
        "the learner flagged gone",
        |d| attr(d, "<body", "data-learner").as_deref() == Some("gone"),
    );
    assert!(
        attr(&dom, "id=\"banner\"", "hidden").is_none(),
        "no banner: {dom}"
    );
    assert!(dom.contains("Learner gone"), "{dom}");
    assert_eq!(
        attr(&dom, "id=\"policy-version\"", "data-stale").as_deref(),
        Some("true")
    );
    eprintln!(
        "dashboard: a SIGKILLed learner was flagged gone after {flagged:?} (bound {GONE_WITHIN:?})"
    );
    let shot = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/dashboard-learner-gone.png");
    browser.screenshot(&url, &shot);
    posing.abort();
    dash.terminate();
    c.finished_plain(&mut dash, Duration::from_secs(10));
    drop(w0);
}
