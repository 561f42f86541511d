//! `snakectl dashboard`'s view of a fleet, gathered from what the nodes already publish:
//! the liveliness tokens (`alive/**`: which nodes are present), every node's stats
//! (`stats/**`, through `snakectl top`'s board: rates, lag, drops, rejects, errors, safety),
//! the policies (`policy`, and `policy/latest` once at start), and the robots' poses
//! (`pose/*`, and the pose in each robot bridge's stats).
//!
//! A [`Snapshot`] is what the page draws. Every value in it carries its age, taken when the
//! snapshot is made, and the age past which it is stale (3 of its publish intervals), so
//! that the page never shows an old number as live: it greys what is stale and puts up a
//! banner when the learner's stats are stale or its liveliness token is gone. A node is
//! listed only while its liveliness token is present (a killed node's token goes with its
//! session). Undecodable stats, policies and poses are counted, logged (rate-limited) and
//! skipped; the numbers of the last good message stay, with their growing age.

pub mod http;
mod view;

pub use view::{LearnerView, MapView, NodeView, PolicyView, PoseView, Snapshot};

use crate::cmd::top::Board;
use crate::cmd::SnakeTruth;
use keyexprs::runtime::{watch_stats, LogBudget, NodeStats};
use keyexprs::{from_json, FleetKeys, LearnerStats, Policy, PoseMsg, Role};
use learner::curve::{CurvePoint, Returns};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Session;

/// Stale after this many publish intervals without a message.
pub const STALE_INTERVALS: f64 = 3.0;
/// The staleness bound of a node whose publish interval is not known yet, s.
pub const DEFAULT_STALE_S: f64 = 3.0;
/// A pose older than this is not drawn on the map, s.
pub const POSE_FRESH_S: f64 = 2.0;
/// Points kept on the learning curve (past this, every other one is dropped).
pub const CURVE_POINTS: usize = 600;
/// Past poses of a robot drawn as its trail.
const TRAIL: usize = 8;

/// Messages refused, by kind.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct BadInputs {
    /// Stats that do not decode for their role.
    pub stats: u64,
    /// Policies that do not decode.
    pub policies: u64,
    /// Poses that do not decode or are not finite.
    pub poses: u64,
}

/// A node's publish interval, as observed between its last two stats.
#[derive(Debug, Clone, Copy)]
struct Cadence {
    last: Instant,
    interval_s: Option<f64>,
}

/// Where a pose came from and when.
#[derive(Debug, Clone, Copy)]
struct SeenPose {
    at: Instant,
    pose: PoseMsg,
    /// `true`: the `pose/<robot>` key; `false`: the bridge's stats.
    from_key: bool,
}

/// What the subscribers collect.
#[derive(Default)]
struct Gathered {
    board: Board,
    cadence: HashMap<(Role, String), Cadence>,
    /// The latest learner stats: `(when, stats)`.
    learner: Option<(Instant, LearnerStats)>,
    /// Whether a learner was ever seen (its token or its stats).
    learner_seen: bool,
    returns: Returns,
    curve: VecDeque<CurvePoint>,
    policy: Option<(Instant, Policy)>,
    poses: BTreeMap<String, SeenPose>,
    trails: BTreeMap<String, VecDeque<[f64; 3]>>,
    /// The last map drawn, by what it was drawn from.
    map: Option<(MapKey, MapView)>,
    bad: BadInputs,
    log: Option<LogBudget>,
}

/// What a map drawing depends on: the policy version and the poses drawn (mm, mrad).
type MapKey = (u64, Vec<[i64; 3]>);

impl Gathered {
    fn refuse(&mut self, what: &str, detail: &str) {
        let log = self.log.get_or_insert_with(|| LogBudget::new(10));
        if log.allow("refused inputs") {
            tracing::warn!("dashboard: skipping {what}: {detail}");
        }
    }

    fn on_stats(&mut self, role: Role, id: &str, stats: Option<NodeStats>) {
        let Some(stats) = stats else {
            self.bad.stats += 1;
            return self.refuse("stats", &format!("undecodable stats from {role}/{id}"));
        };
        let now = Instant::now();
        let cadence = self
            .cadence
            .entry((role, id.to_owned()))
            .or_insert(Cadence {
                last: now,
                interval_s: None,
            });
        if cadence.last != now {
            cadence.interval_s = Some(now.duration_since(cadence.last).as_secs_f64());
            cadence.last = now;
        }
        match &stats {
            NodeStats::Learner(l) => {
                self.learner_seen = true;
                self.learner = Some((now, l.clone()));
                self.push_curve(CurvePoint::of(l, &self.returns));
            }
            NodeStats::Sim(w) => {
                let entry = (w.mean_return, w.episodes);
                self.returns.insert((role, id.to_owned()), entry);
            }
            NodeStats::Robot(b) => {
                let w = &b.worker;
                self.returns
                    .insert((role, id.to_owned()), (w.mean_return, w.episodes));
                if let Some(pose) = b.pose.filter(PoseMsg::is_finite) {
                    let age = Duration::from_secs_f64(b.pose_age_s.clamp(0.0, 3600.0));
                    let at = now.checked_sub(age).unwrap_or(now);
                    self.on_pose(id, pose, at, false);
                }
            }
        }
        self.board.on_stats(role, id, Some(stats));
    }

    fn push_curve(&mut self, p: CurvePoint) {
        self.curve.push_back(p);
        if self.curve.len() > CURVE_POINTS {
            // Halve the resolution of the history, keeping the newest point.
            let n = self.curve.len();
            let kept: VecDeque<CurvePoint> = self
                .curve
                .iter()
                .enumerate()
                .filter(|(i, _)| (n - 1 - i).is_multiple_of(2))
                .map(|(_, p)| *p)
                .collect();
            self.curve = kept;
        }
    }

    fn on_policy(&mut self, bytes: &[u8]) {
        match keyexprs::decode::<Policy>(bytes) {
            Ok(p)
                if self
                    .policy
                    .as_ref()
                    .is_none_or(|(_, q)| p.version > q.version) =>
            {
                self.policy = Some((Instant::now(), p));
            }
            Ok(_) => {}
            Err(e) => {
                self.bad.policies += 1;
                self.refuse("a policy", &e.to_string());
            }
        }
    }

    fn on_pose_json(&mut self, robot: &str, bytes: &[u8]) {
        match from_json::<PoseMsg>(bytes) {
            Ok(p) if p.is_finite() => self.on_pose(robot, p, Instant::now(), true),
            Ok(_) => {
                self.bad.poses += 1;
                self.refuse("a pose", &format!("non-finite pose of {robot}"));
            }
            Err(e) => {
                self.bad.poses += 1;
                self.refuse("a pose", &format!("{robot}: {e}"));
            }
        }
    }

    /// Takes a pose unless a newer one of that robot is held.
    fn on_pose(&mut self, robot: &str, pose: PoseMsg, at: Instant, from_key: bool) {
        if self.poses.get(robot).is_some_and(|p| p.at > at) {
            return;
        }
        self.poses
            .insert(robot.to_owned(), SeenPose { at, pose, from_key });
        let trail = self.trails.entry(robot.to_owned()).or_default();
        let moved = trail
            .back()
            .is_none_or(|q| (q[0] - pose.x).hypot(q[1] - pose.y) > 0.05);
        if moved {
            trail.push_back([pose.x, pose.y, pose.theta]);
            if trail.len() > TRAIL {
                trail.pop_front();
            }
        }
    }
}

/// The dashboard's state: everything gathered from the fleet, and the true terrain when
/// a sim config was given.
pub struct Dashboard {
    fleet: String,
    truth: Option<SnakeTruth>,
    gathered: Mutex<Gathered>,
}

/// The subscribers that feed a [`Dashboard`]; they run while this lives.
pub struct Feeds {
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
}

impl Dashboard {
    /// Starts gathering the fleet of `keys` on `session` (liveliness with history, stats,
    /// policies, poses), and asks `policy/latest` once (for at most `timeout`). `truth`:
    /// the snake MDP whose terrain the map is drawn on.
    pub(crate) async fn start(
        session: &Session,
        keys: &FleetKeys,
        truth: Option<SnakeTruth>,
        timeout: Duration,
    ) -> anyhow::Result<(Arc<Dashboard>, Feeds)> {
        let dash = Arc::new(Dashboard {
            fleet: keys.fleet().to_owned(),
            truth,
            gathered: Mutex::new(Gathered::default()),
        });
        let boxed = anyhow::Error::from_boxed;
        let d = dash.clone();
        let stats = watch_stats(session, keys, move |role, id, stats| {
            d.lock().on_stats(role, id, stats)
        })
        .await
        .map_err(boxed)?;
        let d = dash.clone();
        let alive = session
            .liveliness()
            .declare_subscriber(keys.all_alive())
            .history(true)
            .callback(move |s| {
                if let Some((role, id)) = FleetKeys::role_and_id(s.key_expr().as_str()) {
                    let mut g = d.lock();
                    g.learner_seen |= role == Role::Learner;
                    g.board.on_alive(role, id, s.kind());
                }
            })
            .await
            .map_err(boxed)?;
        let d = dash.clone();
        let policy = session
            .declare_subscriber(keys.policy())
            .callback(move |s| d.lock().on_policy(&s.payload().to_bytes()))
            .await
            .map_err(boxed)?;
        let d = dash.clone();
        let poses = session
            .declare_subscriber(keys.all_poses())
            .callback(move |s| {
                let key = s.key_expr().as_str();
                let robot = key.rsplit('/').next().unwrap_or_default();
                d.lock().on_pose_json(robot, &s.payload().to_bytes());
            })
            .await
            .map_err(boxed)?;
        let d = dash.clone();
        keyexprs::runtime::fetch_latest_policy(session, keys, timeout, |bytes| {
            d.lock().on_policy(bytes)
        })
        .await
        .map_err(boxed)?;
        Ok((
            dash,
            Feeds {
                _subscribers: vec![stats, alive, policy, poses],
            },
        ))
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Gathered> {
        self.gathered.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// What the page shows, now.
    pub fn snapshot(&self) -> Snapshot {
        let mut g = self.lock();
        view::snapshot(&self.fleet, self.truth.as_ref(), &mut g)
    }
}
