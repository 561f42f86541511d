//! `snakectl top`: a refreshing table of every live node of a fleet, from the stats JSON each
//! node publishes on `stats/<role>/<id>` and the liveliness tokens on `alive/<role>/<id>`.
//!
//! Columns: the rate (the learner's ingest rate; an actor's transitions per second between
//! its last two stats), the policy version, the policy lag (the learner's mean
//! `published - acting` version over the actor's batches), drops (batches an actor dropped
//! unacknowledged from its full resend buffer), rejects (batches the learner refused; bad
//! inputs a robot bridge ignored), errors (a robot's control-loop overruns; the learner and
//! sim workers count their failures as rejects and drops) and the robot's safety state.

use keyexprs::runtime::{watch_stats, NodeStats, ZenohArgs};
use keyexprs::{FleetKeys, LearnerStats, Role, WorkerStats};
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::sample::SampleKind;

/// Options of `snakectl top`.
#[derive(Debug, Clone, clap::Args)]
pub struct TopArgs {
    /// Zenoh connection.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// Print one snapshot after `--collect-ms` and exit.
    #[arg(long)]
    pub once: bool,
    /// With `--once`: how long to collect stats (ms; two stats periods give actors a rate).
    #[arg(long, default_value_t = 1500)]
    pub collect_ms: u64,
    /// With `--once`: print the rows as one JSON array.
    #[arg(long)]
    pub json: bool,
    /// Refresh period (ms).
    #[arg(long, default_value_t = 1000)]
    pub interval_ms: u64,
}

/// One row of the table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NodeRow {
    /// The node's role.
    pub role: Role,
    /// Its id.
    pub id: String,
    /// Whether its liveliness token is visible.
    pub alive: bool,
    /// Seconds since its last stats.
    pub stats_age_s: Option<f64>,
    /// Transitions per second.
    pub rate: Option<f64>,
    /// Its policy version.
    pub policy_version: Option<u64>,
    /// Mean policy lag measured by the learner (actors).
    pub policy_lag: Option<f64>,
    /// Batches dropped unacknowledged (actors).
    pub drops: Option<u64>,
    /// Batches refused (learner) or bad inputs ignored (robot).
    pub rejects: Option<u64>,
    /// Control-loop overruns (robot).
    pub errors: Option<u64>,
    /// The robot's safety state.
    pub safety: Option<String>,
}

/// The latest stats of one node and what its rate is computed from.
#[derive(Debug, Clone)]
struct Seen {
    at: Instant,
    /// `None`: the latest stats were undecodable.
    stats: Option<NodeStats>,
    /// `(when, transitions)` of the previous and the latest stats of an actor.
    marks: Vec<(Instant, u64)>,
}

/// A node, sorted by role then id: `(role key segment, id)`.
type NodeKey = (&'static str, String);

/// What the subscribers collect (also what `snakectl dashboard` lists its nodes from).
#[derive(Debug, Default)]
pub(crate) struct Board {
    stats: BTreeMap<NodeKey, Seen>,
    alive: BTreeSet<NodeKey>,
}

impl Board {
    /// Takes a node's stats (`None`: undecodable).
    pub(crate) fn on_stats(&mut self, role: Role, id: &str, stats: Option<NodeStats>) {
        let now = Instant::now();
        let transitions = stats.as_ref().and_then(NodeStats::actor_transitions);
        let seen = self
            .stats
            .entry((role.as_str(), id.to_owned()))
            .or_insert_with(|| Seen {
                at: now,
                stats: None,
                marks: Vec::new(),
            });
        seen.at = now;
        seen.stats = stats;
        if let Some(t) = transitions {
            seen.marks.push((now, t));
            if seen.marks.len() > 2 {
                seen.marks.remove(0);
            }
        }
    }

    /// Takes a liveliness sample: a token of `role`/`id` appeared (`Put`) or went away.
    pub(crate) fn on_alive(&mut self, role: Role, id: &str, kind: SampleKind) {
        let key = (role.as_str(), id.to_owned());
        match kind {
            SampleKind::Put => self.alive.insert(key),
            SampleKind::Delete => self.alive.remove(&key),
        };
    }

    /// The rows of every node alive or with stats, sorted by role and id.
    pub(crate) fn rows(&self) -> Vec<NodeRow> {
        let learner: Option<&LearnerStats> = self
            .stats
            .iter()
            .filter(|((r, _), _)| *r == Role::Learner.as_str())
            .max_by_key(|(_, s)| s.at)
            .and_then(|(_, s)| match &s.stats {
                Some(NodeStats::Learner(l)) => Some(l),
                _ => None,
            });
        let names: BTreeSet<&NodeKey> = self.stats.keys().chain(&self.alive).collect();
        names
            .into_iter()
            .filter_map(|key| self.row(key, learner))
            .collect()
    }

    fn row(&self, key: &NodeKey, learner: Option<&LearnerStats>) -> Option<NodeRow> {
        let role = Role::parse(key.0)?;
        let id = &key.1;
        let mut row = NodeRow {
            role,
            id: id.clone(),
            alive: self.alive.contains(key),
            stats_age_s: None,
            rate: None,
            policy_version: None,
            policy_lag: None,
            drops: None,
            rejects: None,
            errors: None,
            safety: None,
        };
        let Some(seen) = self.stats.get(key) else {
            return Some(row);
        };
        row.stats_age_s = Some(seen.at.elapsed().as_secs_f64());
        if let [(t0, n0), (t1, n1)] = seen.marks[..] {
            let dt = t1.duration_since(t0).as_secs_f64();
            if dt > 0.0 {
                row.rate = Some(n1.saturating_sub(n0) as f64 / dt);
            }
        }
        let lag = || {
            learner
                .and_then(|l| l.lag.iter().find(|w| &w.worker_id == id))
                .map(|w| w.mean)
        };
        let actor = |row: &mut NodeRow, w: &WorkerStats| {
            row.policy_version = Some(w.policy_version);
            row.drops = Some(w.dropped_batches);
            row.policy_lag = lag();
        };
        match &seen.stats {
            Some(NodeStats::Learner(l)) => {
                row.rate = Some(l.transitions_per_s);
                row.policy_version = Some(l.policy_version);
                row.rejects = Some(l.rejected.total());
            }
            Some(NodeStats::Sim(w)) => actor(&mut row, w),
            Some(NodeStats::Robot(b)) => {
                actor(&mut row, &b.worker);
                row.rejects = Some(b.bad_inputs);
                row.errors = Some(b.jitter.overruns);
                row.safety = serde_json::to_value(b.safety)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_owned));
            }
            None => {}
        }
        Some(row)
    }
}

/// The table as text.
fn render(fleet: &str, rows: &[NodeRow]) -> String {
    let dash = || "-".to_owned();
    let num = |v: Option<u64>| v.map_or_else(dash, |x| x.to_string());
    let mut out = format!(
        "fleet {fleet}: {} node(s)\n{:<8} {:<14} {:<5} {:>10} {:>8} {:>7} {:>7} {:>8} {:>7} {:<14} {:>6}\n",
        rows.len(),
        "ROLE",
        "ID",
        "LIVE",
        "RATE/s",
        "POLICY",
        "LAG",
        "DROPS",
        "REJECTS",
        "ERRORS",
        "SAFETY",
        "AGE"
    );
    for r in rows {
        out.push_str(&format!(
            "{:<8} {:<14} {:<5} {:>10} {:>8} {:>7} {:>7} {:>8} {:>7} {:<14} {:>6}\n",
            r.role.as_str(),
            r.id,
            if r.alive { "yes" } else { "no" },
            r.rate.map_or_else(dash, |x| format!("{x:.0}")),
            num(r.policy_version),
            r.policy_lag.map_or_else(dash, |x| format!("{x:.2}")),
            num(r.drops),
            num(r.rejects),
            num(r.errors),
            r.safety.clone().unwrap_or_else(dash),
            r.stats_age_s.map_or_else(dash, |x| format!("{x:.1}s")),
        ));
    }
    out
}

/// Runs `snakectl top`.
pub(super) async fn run(args: &TopArgs) -> anyhow::Result<()> {
    let keys = FleetKeys::new(&args.zenoh.fleet)?;
    let session = args.zenoh.open().await.map_err(anyhow::Error::from_boxed)?;
    let board = Arc::new(Mutex::new(Board::default()));
    let _stats = {
        let board = board.clone();
        watch_stats(&session, &keys, move |role, id, stats| {
            board
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .on_stats(role, id, stats);
        })
        .await
        .map_err(anyhow::Error::from_boxed)?
    };
    let _alive = {
        let board = board.clone();
        session
            .liveliness()
            .declare_subscriber(keys.all_alive())
            .history(true)
            .callback(move |s| {
                if let Some((role, id)) = FleetKeys::role_and_id(s.key_expr().as_str()) {
                    let mut b = board.lock().unwrap_or_else(|e| e.into_inner());
                    b.on_alive(role, id, s.kind());
                }
            })
            .await
            .map_err(anyhow::Error::from_boxed)?
    };
    let rows = || board.lock().unwrap_or_else(|e| e.into_inner()).rows();
    if args.once {
        tokio::time::sleep(Duration::from_millis(args.collect_ms)).await;
        if args.json {
            println!("{}", serde_json::to_string(&rows())?);
        } else {
            print!("{}", render(keys.fleet(), &rows()));
        }
    } else {
        let stop = keyexprs::runtime::wait_for_stop(None);
        tokio::pin!(stop);
        let mut tick = tokio::time::interval(Duration::from_millis(args.interval_ms.max(100)));
        loop {
            tokio::select! {
                _ = &mut stop => break,
                _ = tick.tick() => {
                    // Clear the screen and draw from the top-left corner.
                    print!("\x1b[2J\x1b[H{}", render(keys.fleet(), &rows()));
                    use std::io::Write;
                    std::io::stdout().flush()?;
                }
            }
        }
    }
    session.close().await.map_err(anyhow::Error::from_boxed)
}
