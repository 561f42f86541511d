//! Serving policies: the policy-maker thread (next policy, store as latest, publish; the
//! latest re-issued on the permit cadence) and the `policy/latest` queryable.

use super::shared::{LatestPolicy, Shared};
use crate::policy_maker::{PolicyMaker, PolicyRequest};
use keyexprs::{encode, to_json, FleetKeys, Policy, WireMessage, POLICY_JSON_ENCODING};
use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;
use zenoh::query::{Query, Queryable};
use zenoh::{Session, Wait};

/// Declares the policy publisher and the `policy/latest` queryable, and spawns the task
/// answering it.
pub(super) async fn declare(
    session: &Session,
    keys: &FleetKeys,
    shared: &Arc<Shared>,
) -> anyhow::Result<(Publisher<'static>, tokio::task::JoinHandle<()>)> {
    let publisher = session
        .declare_publisher(keys.policy())
        .congestion_control(CongestionControl::Block)
        .encoding(Policy::ENCODING)
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let queryable = session
        .declare_queryable(keys.policy_latest())
        .await
        .map_err(anyhow::Error::from_boxed)?;
    let answering = tokio::spawn(answer_latest(
        queryable,
        keys.policy_latest(),
        shared.clone(),
    ));
    Ok((publisher, answering))
}

/// Answers `policy/latest`: postcard, or JSON for `?format=json`.
async fn answer_latest(
    queryable: Queryable<FifoChannelHandler<Query>>,
    key: String,
    shared: Arc<Shared>,
) {
    while let Ok(q) = queryable.recv_async().await {
        let latest = shared
            .latest
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        let res = match latest {
            None => q.reply_err("no policy published yet").await,
            Some(l) => {
                let json =
                    q.parameters().get(keyexprs::FORMAT_PARAM) == Some(keyexprs::FORMAT_JSON);
                if json {
                    q.reply(&key, l.json).encoding(POLICY_JSON_ENCODING).await
                } else {
                    q.reply(&key, l.postcard).encoding(Policy::ENCODING).await
                }
            }
        };
        if let Err(e) = res {
            tracing::warn!("answering policy/latest failed: {e}");
        }
    }
}

/// Starts the policy-maker thread; it hands the maker back when the request channel closes.
/// With `keep_agent` it also leaves the agent behind each policy in [`Shared`] (for the
/// checkpoint). With no request for `permit_interval`, it re-issues the latest policy.
pub(super) fn spawn_policy_maker(
    maker: PolicyMaker,
    rx: Receiver<PolicyRequest>,
    publisher: Publisher<'static>,
    shared: Arc<Shared>,
    keep_agent: bool,
    permit_interval: Duration,
) -> std::io::Result<JoinHandle<PolicyMaker>> {
    std::thread::Builder::new()
        .name("policy-maker".into())
        .spawn(move || {
            let serving = Serving {
                publisher,
                shared: &shared,
            };
            make_policies(maker, rx, &serving, keep_agent, permit_interval)
        })
}

/// Where the policy-maker thread puts each policy.
struct Serving<'a> {
    publisher: Publisher<'static>,
    shared: &'a Shared,
}

impl Serving<'_> {
    /// Stores `p` as the latest policy (for `policy/latest`) and publishes it.
    fn serve(&self, p: &Policy) -> anyhow::Result<()> {
        let latest = LatestPolicy {
            postcard: encode(p)?.into(),
            json: to_json(p)?.into(),
        };
        *self
            .shared
            .latest
            .write()
            .unwrap_or_else(|e| e.into_inner()) = Some(latest.clone());
        self.publisher
            .put(latest.postcard)
            .wait()
            .map_err(|e| anyhow::anyhow!("publishing policy v{} failed: {e}", p.version))
    }
}

/// The policy-maker thread: next policy, store as latest, publish; until the request
/// channel closes. Between requests, every `permit_interval` it re-issues the latest policy
/// unchanged with a fresh `issued_at_unix_ms`: an idle learner keeps granting the robot its
/// permit to act, and a learner that stops issuing takes the permit away.
fn make_policies(
    mut maker: PolicyMaker,
    rx: Receiver<PolicyRequest>,
    serving: &Serving,
    keep_agent: bool,
    permit_interval: Duration,
) -> PolicyMaker {
    let shared = serving.shared;
    let _alive = PlannerAlive::new(shared);
    let mut latest: Option<Policy> = None;
    loop {
        let req = match rx.recv_timeout(permit_interval) {
            Ok(req) => req,
            Err(RecvTimeoutError::Timeout) => {
                if let Some(p) = &mut latest {
                    p.issued_at_unix_ms = keyexprs::unix_ms();
                    if let Err(e) = serving.serve(p) {
                        tracing::warn!("re-issuing the policy: {e:#}");
                    }
                }
                continue;
            }
            Err(RecvTimeoutError::Disconnected) => break,
        };
        if keyexprs::fault_armed!("planner_panic") {
            panic!("fault switch planner_panic");
        }
        let started = Instant::now();
        match maker.next_policy(req) {
            Ok(p) => {
                *shared.last_plan.lock().unwrap_or_else(|e| e.into_inner()) =
                    Some((Instant::now(), started.elapsed()));
                if keep_agent {
                    *shared.agent.lock().unwrap_or_else(|e| e.into_inner()) =
                        Some(maker.agent().clone());
                }
                shared
                    .known_fraction_bits
                    .store(p.known_fraction().to_bits(), Ordering::Release);
                shared.n_types.store(p.n_types as u64, Ordering::Release);
                if let Err(e) = serving.serve(&p) {
                    tracing::warn!("{e:#}");
                }
                shared.version.store(p.version, Ordering::Release);
                latest = Some(p);
            }
            Err(e) => tracing::error!("making the next policy failed: {e:#}"),
        }
        shared.maker_idle.store(true, Ordering::Release);
    }
    maker
}

/// Marks the policy-maker thread alive in [`Shared`] while it lives (a panic included).
struct PlannerAlive<'a>(&'a Shared);

impl<'a> PlannerAlive<'a> {
    fn new(shared: &'a Shared) -> Self {
        shared.planner_alive.store(true, Ordering::Release);
        PlannerAlive(shared)
    }
}

impl Drop for PlannerAlive<'_> {
    fn drop(&mut self) {
        self.0.planner_alive.store(false, Ordering::Release);
    }
}
