//! Serving policies: the policy-maker thread (next policy, store as latest, publish) and
//! the `policy/latest` queryable.

use super::shared::{LatestPolicy, Shared};
use crate::policy_maker::{PolicyMaker, PolicyRequest};
use keyexprs::{encode, to_json, FleetKeys, Policy, WireMessage, POLICY_JSON_ENCODING};
use std::sync::atomic::Ordering;
use std::sync::mpsc::Receiver;
use std::sync::Arc;
use std::thread::JoinHandle;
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
/// checkpoint).
pub(super) fn spawn_policy_maker(
    maker: PolicyMaker,
    rx: Receiver<PolicyRequest>,
    publisher: Publisher<'static>,
    shared: Arc<Shared>,
    keep_agent: bool,
) -> std::io::Result<JoinHandle<PolicyMaker>> {
    std::thread::Builder::new()
        .name("policy-maker".into())
        .spawn(move || make_policies(maker, rx, publisher, &shared, keep_agent))
}

/// The policy-maker thread: next policy, store as latest, publish; until the request
/// channel closes.
fn make_policies(
    mut maker: PolicyMaker,
    rx: Receiver<PolicyRequest>,
    publisher: Publisher<'static>,
    shared: &Shared,
    keep_agent: bool,
) -> PolicyMaker {
    while let Ok(req) = rx.recv() {
        match maker.next_policy(req).and_then(|p| {
            Ok((
                p.version,
                p.known_fraction(),
                p.n_types,
                LatestPolicy {
                    postcard: encode(&p)?.into(),
                    json: to_json(&p)?.into(),
                },
            ))
        }) {
            Ok((version, known, n_types, latest)) => {
                *shared.latest.write().unwrap_or_else(|e| e.into_inner()) = Some(latest.clone());
                if keep_agent {
                    *shared.agent.lock().unwrap_or_else(|e| e.into_inner()) =
                        Some(maker.agent().clone());
                }
                shared
                    .known_fraction_bits
                    .store(known.to_bits(), Ordering::Release);
                shared.n_types.store(n_types as u64, Ordering::Release);
                shared.version.store(version, Ordering::Release);
                if let Err(e) = publisher.put(latest.postcard).wait() {
                    tracing::warn!("publishing policy v{version} failed: {e}");
                }
            }
            Err(e) => tracing::error!("making the next policy failed: {e:#}"),
        }
        shared.maker_idle.store(true, Ordering::Release);
    }
    maker
}
