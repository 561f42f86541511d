//! The [`Snapshot`] the page draws, made from what [`super::Dashboard`] gathered: every
//! value with its age and the age past which it is stale.

use super::{Gathered, MapKey, DEFAULT_STALE_S, POSE_FRESH_S, STALE_INTERVALS};
use crate::cmd::{NodeRow, SnakeTruth};
use keyexprs::{LearnerStats, Role};
use learner::curve::CurvePoint;
use serde::Serialize;
use std::collections::VecDeque;
use std::time::Instant;

/// Everything the page shows, at one instant (`server_unix_ms`).
#[derive(Debug, Clone, Serialize)]
pub struct Snapshot {
    /// The fleet.
    pub fleet: String,
    /// When the snapshot was made (the server's wall clock, ms since the Unix epoch).
    pub server_unix_ms: u64,
    /// The learner: live, stale or gone, and its latest stats.
    pub learner: LearnerView,
    /// The newest policy seen.
    pub policy: Option<PolicyView>,
    /// Every node whose liveliness token is present, sorted by role and id.
    pub nodes: Vec<NodeView>,
    /// Present sim workers.
    pub sim_workers: usize,
    /// Present robot bridges.
    pub robots: usize,
    /// The learning curve since the dashboard started, oldest first.
    pub curve: Vec<CurvePoint>,
    /// The learned type map beside the true terrain (`None`: no `--sim-config`).
    pub map: Option<MapView>,
    /// The robots' latest poses.
    pub poses: Vec<PoseView>,
    /// Messages refused, by kind.
    pub bad_inputs: super::BadInputs,
}

/// The learner as the page shows it.
#[derive(Debug, Clone, Serialize)]
pub struct LearnerView {
    /// `live` (token present, stats fresh), `stale` (token present, no stats for
    /// `stale_after_s`), `gone` (its token went away) or `absent` (never seen).
    pub status: &'static str,
    /// Whether a learner's liveliness token is present.
    pub alive: bool,
    /// Seconds since its latest stats (`None`: none yet).
    pub age_s: Option<f64>,
    /// The age past which its stats are stale: 3 stats intervals.
    pub stale_after_s: f64,
    /// Its latest stats.
    pub stats: Option<LearnerStats>,
    /// Transitions folded per second over the last [`RATE_WINDOW_S`] of its stats (batches
    /// arrive in bursts, so one stats period's `transitions_per_s` is often 0).
    pub ingest_per_s: Option<f64>,
}

/// The window of the learner's ingest rate on the page, s.
pub const RATE_WINDOW_S: f64 = 5.0;

/// Transitions folded per second between the newest curve point and the newest one at least
/// [`RATE_WINDOW_S`] older (or the oldest): `Δ(sim + real) / Δt`.
fn ingest_per_s(curve: &VecDeque<CurvePoint>) -> Option<f64> {
    let last = curve.back()?;
    let first = curve
        .iter()
        .rev()
        .find(|p| last.t_s - p.t_s >= RATE_WINDOW_S)
        .or(curve.front())?;
    let folded = |p: &CurvePoint| p.sim_samples + p.real_samples;
    let dt = last.t_s - first.t_s;
    (dt > 0.0).then(|| folded(last).saturating_sub(folded(first)) as f64 / dt)
}

/// The newest policy seen.
#[derive(Debug, Clone, Serialize)]
pub struct PolicyView {
    /// Its version.
    pub version: u64,
    /// The agent that made it.
    pub agent: String,
    /// Mean known-ness.
    pub known_fraction: f64,
    /// Types in its model.
    pub n_types: u32,
    /// Sim transitions it rests on.
    pub sim_transitions: u64,
    /// Real transitions it rests on.
    pub real_transitions: u64,
    /// Seconds since it arrived.
    pub age_s: f64,
    /// Seconds since the learner issued it (both wall clocks).
    pub issued_age_s: f64,
}

/// One present node.
#[derive(Debug, Clone, Serialize)]
pub struct NodeView {
    /// Its row as `snakectl top` shows it (with `stats_age_s`, the age of its numbers).
    #[serde(flatten)]
    pub row: NodeRow,
    /// The age past which its stats are stale (3 observed intervals).
    pub stale_after_s: f64,
    /// Whether its numbers are stale (or it published none yet).
    pub stale: bool,
}

/// The map of the newest policy.
#[derive(Debug, Clone, Serialize)]
pub struct MapView {
    /// The policy drawn (`None`: no policy yet).
    pub version: Option<u64>,
    /// The SVG (true terrain with the robots' poses, the learned types beside it).
    pub svg: Option<String>,
    /// Why nothing was drawn (no policy yet, or a policy of another MDP).
    pub error: Option<String>,
    /// Cells with a learned type.
    pub known_cells: usize,
    /// All cells.
    pub cells: usize,
    /// Known cells matching the terrain under the best type matching (as `snakectl render`).
    pub matched: Option<f64>,
    /// The adjusted Rand index of the known cells against the terrain.
    pub ari: Option<f64>,
    /// Seconds since the policy drawn arrived.
    pub age_s: Option<f64>,
}

/// A robot's latest pose.
#[derive(Debug, Clone, Serialize)]
pub struct PoseView {
    /// The robot.
    pub robot: String,
    /// Centre of mass x, m.
    pub x: f64,
    /// Centre of mass y, m.
    pub y: f64,
    /// Heading, rad.
    pub theta: f64,
    /// Seconds since it was taken.
    pub age_s: f64,
    /// The age past which it is not drawn.
    pub stale_after_s: f64,
    /// `pose` (the pose key) or `stats` (the bridge's stats).
    pub source: &'static str,
}

/// The staleness bound of a node publishing every `interval_s`.
fn stale_after(interval_s: Option<f64>) -> f64 {
    interval_s.map_or(DEFAULT_STALE_S, |i| (STALE_INTERVALS * i).max(0.3))
}

pub(super) fn snapshot(fleet: &str, truth: Option<&SnakeTruth>, g: &mut Gathered) -> Snapshot {
    let now = Instant::now();
    let rows = g.board.rows();
    let nodes: Vec<NodeView> = rows
        .into_iter()
        .filter(|r| r.alive)
        .map(|row| {
            let interval = g.cadence.get(&(row.role, row.id.clone()));
            let stale_after_s = stale_after(interval.and_then(|c| c.interval_s));
            let stale = row.stats_age_s.is_none_or(|a| a > stale_after_s);
            NodeView {
                row,
                stale_after_s,
                stale,
            }
        })
        .collect();
    let count = |role: Role| nodes.iter().filter(|n| n.row.role == role).count();
    let learner_alive = count(Role::Learner) > 0;
    let learner = {
        let age_s = g.learner.as_ref().map(|(at, _)| (now - *at).as_secs_f64());
        let stats = g.learner.as_ref().map(|(_, s)| s.clone());
        let stale_after_s = stale_after(stats.as_ref().and_then(|s| s.stats_interval_s));
        let status = match (learner_alive, age_s) {
            (false, _) if g.learner_seen => "gone",
            (false, _) => "absent",
            (true, Some(a)) if a <= stale_after_s => "live",
            (true, _) => "stale",
        };
        LearnerView {
            status,
            alive: learner_alive,
            age_s,
            stale_after_s,
            stats,
            ingest_per_s: ingest_per_s(&g.curve),
        }
    };
    let policy = g.policy.as_ref().map(|(at, p)| PolicyView {
        version: p.version,
        agent: p.agent.clone(),
        known_fraction: p.known_fraction(),
        n_types: p.n_types,
        sim_transitions: p.sim_transitions,
        real_transitions: p.real_transitions,
        age_s: (now - *at).as_secs_f64(),
        issued_age_s: keyexprs::unix_ms().saturating_sub(p.issued_at_unix_ms) as f64 / 1000.0,
    });
    let poses: Vec<PoseView> = g
        .poses
        .iter()
        .map(|(robot, p)| PoseView {
            robot: robot.clone(),
            x: p.pose.x,
            y: p.pose.y,
            theta: p.pose.theta,
            age_s: (now - p.at).as_secs_f64(),
            stale_after_s: POSE_FRESH_S,
            source: if p.from_key { "pose" } else { "stats" },
        })
        .collect();
    let map = truth.map(|t| map_view(t, fleet, g, &poses, now));
    Snapshot {
        fleet: fleet.to_owned(),
        server_unix_ms: keyexprs::unix_ms(),
        learner,
        policy,
        sim_workers: count(Role::Sim),
        robots: count(Role::Robot),
        nodes,
        curve: g.curve.iter().copied().collect(),
        map,
        poses,
        bad_inputs: g.bad,
    }
}

/// The map of the newest policy with the fresh poses' trails on the terrain, redrawn only
/// when the policy or a drawn pose changed.
fn map_view(
    truth: &SnakeTruth,
    fleet: &str,
    g: &mut Gathered,
    poses: &[PoseView],
    now: Instant,
) -> MapView {
    let Some((at, policy)) = &g.policy else {
        return MapView {
            version: None,
            svg: None,
            error: Some("no policy yet".into()),
            known_cells: 0,
            cells: 0,
            matched: None,
            ari: None,
            age_s: None,
        };
    };
    let age_s = Some((now - *at).as_secs_f64());
    let fresh: Vec<&str> = poses
        .iter()
        .filter(|p| p.age_s <= p.stale_after_s)
        .map(|p| p.robot.as_str())
        .collect();
    let trails: Vec<&[f64; 3]> = fresh
        .iter()
        .filter_map(|r| g.trails.get(*r))
        .flatten()
        .collect();
    let key: MapKey = (
        policy.version,
        trails
            .iter()
            .map(|q| q.map(|v| (v * 1000.0).round() as i64))
            .collect(),
    );
    if let Some((k, view)) = &g.map {
        if *k == key {
            return MapView {
                age_s,
                ..view.clone()
            };
        }
    }
    // Each pose is the body's chord (0.5 m, the body length) through the centre of mass,
    // oldest first; the newest is drawn darkest, so it is drawn twice when alone.
    let mut bodies: Vec<Vec<[f64; 2]>> = trails
        .iter()
        .map(|q| {
            let (dx, dy) = (0.25 * q[2].cos(), 0.25 * q[2].sin());
            vec![[q[0] - dx, q[1] - dy], [q[0] + dx, q[1] + dy]]
        })
        .collect();
    if bodies.len() == 1 {
        bodies.push(bodies[0].clone());
    }
    let drawn = truth
        .check(policy, fleet)
        .and_then(|()| truth.picture(policy, &bodies));
    let view = match drawn {
        Ok(pic) => MapView {
            version: Some(policy.version),
            svg: Some(pic.svg),
            error: None,
            known_cells: pic.cells.iter().flatten().count(),
            cells: pic.cells.len(),
            matched: pic.score.map(|s| s.matched),
            ari: pic.score.map(|s| s.ari),
            age_s,
        },
        Err(e) => MapView {
            version: Some(policy.version),
            svg: None,
            error: Some(format!("{e:#}")),
            known_cells: 0,
            cells: 0,
            matched: None,
            ari: None,
            age_s,
        },
    };
    g.map = Some((key, view.clone()));
    view
}
