//! The control loop's inputs: the shared state it reads ([`Inputs`]) and everything that
//! writes it.
//!
//! - **Zenoh** (callbacks, never blocking): `policy`, and a `policy/latest` query at start
//!   and again each second while no policy is held or the held one is past half its permit
//!   (a policy is taken when its fleet, env-spec hash and sizes match, its issue stamp is not
//!   in the future, and it is newer than the one held), `cmd/estop`, `pose/<id>` (when the pose comes from Zenoh), and the
//!   learner's liveliness (for the courier's resends). Bad payloads are counted in
//!   `bad_inputs` and logged.
//! - **Local e-stop**: SIGUSR1 engages, SIGUSR2 releases; the e-stop file is polled every
//!   2 ms by its own thread. Both ring the loop's [`Doorbell`].
//!
//! Every e-stop is written to the [`EStopLatch`] before the loop is told of it, and only an
//! explicit release (a `cmd/estop` release, SIGUSR2) clears the latch: taking the e-stop
//! file away ends the file's e-stop, not the latch.

use crate::config::{BridgeConfig, PoseSourceKind};
use crate::latch::{EStopLatch, LatchRecord};
use crate::mdp::Pose2;
use crate::supervision::ThreadWatch;
use anyhow::Context;
use keyexprs::runtime::{fetch_latest_policy, LearnerPresence};
use keyexprs::{
    from_json, unix_ms, EStop, FleetKeys, Policy, PolicyGate, PoseMsg, SafetyState, SCHEMA_VERSION,
};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};
use zenoh::pubsub::Subscriber;
use zenoh::Session;

/// Wakes the control loop between ticks.
#[derive(Debug, Default)]
pub struct Doorbell {
    rung: Mutex<bool>,
    cv: Condvar,
}

impl Doorbell {
    /// Wakes the loop.
    pub fn ring(&self) {
        *self.rung.lock().unwrap_or_else(|e| e.into_inner()) = true;
        self.cv.notify_all();
    }

    /// Sleeps until `deadline` or a ring; returns whether it was rung.
    pub(crate) fn wait_until(&self, deadline: Instant) -> bool {
        let mut rung = self.rung.lock().unwrap_or_else(|e| e.into_inner());
        loop {
            if *rung {
                *rung = false;
                return true;
            }
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            rung = self
                .cv
                .wait_timeout(rung, deadline - now)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }
}

/// How far in the future (by this robot's clock) a policy's issue stamp may be: more, and
/// the clocks disagree too much for the permit to mean anything, so the policy is refused.
pub const MAX_CLOCK_AHEAD: Duration = Duration::from_secs(2);

/// A policy and when it arrived.
#[derive(Debug, Clone)]
pub struct HeldPolicy {
    pub policy: Arc<Policy>,
    /// When the bridge received it.
    pub received: Instant,
}

impl HeldPolicy {
    /// Its age as the dead-man permit counts it: since the learner issued it (its stamp, on
    /// this robot's clock), and never less than since it arrived (so a clock stepped back
    /// cannot make it young again).
    pub fn age(&self, now: Instant) -> Duration {
        let since_issued = unix_ms().saturating_sub(self.policy.issued_at_unix_ms);
        Duration::from_millis(since_issued).max(now.saturating_duration_since(self.received))
    }
}

/// What the Zenoh callbacks, the signal handlers and the courier tell the loop.
#[derive(Debug, Default)]
pub struct Inputs {
    policy: Mutex<Option<HeldPolicy>>,
    pose: Mutex<Option<(Pose2, Instant)>>,
    /// E-stop from the `cmd/estop` key.
    pub estop_remote: AtomicBool,
    /// E-stop from SIGUSR1 (released by SIGUSR2).
    pub estop_signal: AtomicBool,
    /// E-stop from the e-stop file.
    pub estop_file: AtomicBool,
    /// An e-stop is latched and not yet released.
    pub estop_latched: AtomicBool,
    /// Where e-stops are latched (`None`: not latched across restarts, as in-process tests
    /// without a state directory).
    latch: Option<EStopLatch>,
    /// The journal cannot take another record.
    pub journal_full: AtomicBool,
    /// Stop the loop (venting).
    pub stop: AtomicBool,
    /// Malformed or unusable inputs ignored.
    pub bad_inputs: AtomicU64,
    /// Wakes the loop.
    pub doorbell: Doorbell,
}

impl Inputs {
    /// Inputs whose e-stops are latched in `latch`; starts latched when the latch is set
    /// (or unreadable).
    pub fn with_latch(latch: EStopLatch) -> Inputs {
        let held = latch.read();
        if let Some(record) = &held {
            tracing::warn!(
                latch = %latch.path().display(),
                ?record,
                "starting with a latched e-stop: the robot stays vented until it is released"
            );
        }
        Inputs {
            estop_latched: AtomicBool::new(held.is_some()),
            latch: Some(latch),
            ..Inputs::default()
        }
    }

    /// Asks the loop to stop (it vents) and wakes it.
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::Release);
        self.doorbell.ring();
    }

    /// Takes `p` if it is newer than the held policy: a later version, or the same one
    /// issued later (a re-issue renews the permit). A policy stamped more than
    /// [`MAX_CLOCK_AHEAD`] in the future is refused and counted.
    pub fn offer_policy(&self, p: Policy) {
        let ahead_ms = p.issued_at_unix_ms.saturating_sub(unix_ms());
        if ahead_ms > MAX_CLOCK_AHEAD.as_millis() as u64 {
            return self.bad_input(&format!(
                "policy v{} issued {:.1} s in the future by this clock: synchronise the \
                 learner's and the robot's clocks",
                p.version,
                ahead_ms as f64 / 1000.0
            ));
        }
        let mut held = self.policy.lock().unwrap_or_else(|e| e.into_inner());
        let newer = held.as_ref().is_none_or(|h| {
            (p.version, p.issued_at_unix_ms) > (h.policy.version, h.policy.issued_at_unix_ms)
        });
        if newer {
            *held = Some(HeldPolicy {
                policy: Arc::new(p),
                received: Instant::now(),
            });
        }
    }

    /// The newest acceptable policy, if any.
    pub fn held_policy(&self) -> Option<HeldPolicy> {
        self.policy
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// Sets the latest pose, taken now.
    pub fn set_pose(&self, pose: Pose2) {
        *self.pose.lock().unwrap_or_else(|e| e.into_inner()) = Some((pose, Instant::now()));
    }

    /// The latest pose and when it was taken, if any.
    pub fn latest_pose(&self) -> Option<(Pose2, Instant)> {
        *self.pose.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Engages the e-stop `flag`: writes the latch first (fsynced; a failed write is
    /// logged and the e-stop engages all the same), then sets the flag and wakes the loop.
    pub fn engage_estop(&self, flag: &AtomicBool, record: LatchRecord) {
        if let Some(latch) = &self.latch {
            if !self.estop_latched.load(Ordering::Acquire) {
                if let Err(e) = latch.set(&record) {
                    tracing::error!("writing the e-stop latch {}: {e}", latch.path().display());
                }
            }
        }
        self.estop_latched.store(true, Ordering::Release);
        if !flag.swap(true, Ordering::AcqRel) {
            self.doorbell.ring();
        }
    }

    /// An explicit release by `by`: clears the latch and the e-stop `flag`. A latch that
    /// cannot be cleared stays set, and so does the e-stop.
    pub fn release_estop(&self, flag: &AtomicBool, by: &str) {
        if let Some(latch) = &self.latch {
            if let Err(e) = latch.clear() {
                tracing::error!("clearing the e-stop latch {}: {e}", latch.path().display());
                return;
            }
        }
        tracing::warn!(by, at_unix_ms = unix_ms(), "e-stop released");
        self.estop_latched.store(false, Ordering::Release);
        if flag.swap(false, Ordering::AcqRel) {
            self.doorbell.ring();
        }
    }

    /// Ends the e-stop file's e-stop (the file is gone); the latch stays.
    fn end_file_estop(&self) {
        if self.estop_file.swap(false, Ordering::AcqRel) {
            self.doorbell.ring();
        }
    }

    /// The e-stop state the inputs call for, if any: remote before local before latched.
    pub fn estop_state(&self) -> Option<SafetyState> {
        if self.estop_remote.load(Ordering::Acquire) {
            Some(SafetyState::EstopRemote)
        } else if self.estop_local() {
            Some(SafetyState::EstopLocal)
        } else if self.estop_latched.load(Ordering::Acquire) {
            Some(SafetyState::EstopLatched)
        } else {
            None
        }
    }

    /// Whether a local e-stop (signal or file) is engaged.
    pub(crate) fn estop_local(&self) -> bool {
        self.estop_signal.load(Ordering::Acquire) || self.estop_file.load(Ordering::Acquire)
    }

    /// Acts on `payload` if it is a policy that passes `gate`; counts and logs it otherwise.
    pub fn offer_policy_payload(&self, gate: &PolicyGate, payload: &[u8]) {
        match gate.admit(payload) {
            Ok(p) => self.offer_policy(p),
            Err(e) => self.bad_input(&e.to_string()),
        }
    }

    fn bad_input(&self, what: &str) {
        self.bad_inputs.fetch_add(1, Ordering::AcqRel);
        tracing::warn!("ignoring a bad input: {what}");
    }
}

/// The running input sources: held for the bridge's life.
pub(crate) struct Listeners {
    /// The Zenoh subscribers (dropping one ends it).
    pub(crate) subscribers: Vec<Subscriber<()>>,
    /// The learners' liveliness.
    pub(crate) learners: LearnerPresence,
}

/// Subscribes to every Zenoh input, asks `policy/latest` once, and starts the policy
/// re-query and the local e-stop watchers, each under a guard of `watch`.
pub(crate) async fn listen(
    session: &Session,
    keys: &FleetKeys,
    cfg: &BridgeConfig,
    gate: PolicyGate,
    inputs: &Arc<Inputs>,
    watch: &Arc<ThreadWatch>,
) -> anyhow::Result<Listeners> {
    let mut subscribers = Vec::new();
    {
        let (inputs, gate) = (inputs.clone(), gate.clone());
        subscribers.push(
            session
                .declare_subscriber(keys.policy())
                .callback(move |s| inputs.offer_policy_payload(&gate, &s.payload().to_bytes()))
                .await
                .map_err(anyhow::Error::from_boxed)?,
        );
    }
    {
        let (inputs, id) = (inputs.clone(), cfg.id.clone());
        subscribers.push(
            session
                .declare_subscriber(keys.all_estops())
                // Fail safe: only a well-formed release of the current schema, from the
                // operator its key names, releases; anything else on an e-stop key (another
                // schema, unreadable, a key that names nobody) engages. A well-formed e-stop
                // for another robot is not ours. The key, not the payload, says who.
                .callback(move |s| match from_json::<EStop>(&s.payload().to_bytes()) {
                    Ok(e) if e.schema_version == SCHEMA_VERSION => {
                        if e.robot.as_ref().is_some_and(|r| *r != id) {
                            return;
                        }
                        let operator = FleetKeys::estop_sender(s.key_expr().as_str());
                        let who = operator.unwrap_or("?");
                        tracing::warn!(engage = e.engage, by = ?who, claimed = ?e.by, reason = ?e.reason, "remote e-stop");
                        if e.engage {
                            let record = LatchRecord::now("key", who, &e.reason);
                            inputs.engage_estop(&inputs.estop_remote, record);
                        } else if operator.is_some_and(|o| e.by.is_empty() || e.by == o) {
                            inputs.release_estop(&inputs.estop_remote, &format!("key, by {who:?}"));
                        } else {
                            inputs.bad_input(&format!(
                                "an e-stop release on {:?} claims to be by {:?}: refused",
                                s.key_expr().as_str(),
                                e.by
                            ));
                        }
                    }
                    other => {
                        let why = match other {
                            Ok(e) => format!("e-stop of schema {}", e.schema_version),
                            Err(e) => format!("e-stop: {e}"),
                        };
                        inputs.bad_input(&format!("{why} (engaging)"));
                        let record = LatchRecord::now("key", "?", &why);
                        inputs.engage_estop(&inputs.estop_remote, record);
                    }
                })
                .await
                .map_err(anyhow::Error::from_boxed)?,
        );
    }
    if cfg.pose == PoseSourceKind::Zenoh {
        let inputs = inputs.clone();
        subscribers.push(
            session
                .declare_subscriber(keys.pose(&cfg.id)?)
                .callback(
                    move |s| match from_json::<PoseMsg>(&s.payload().to_bytes()) {
                        Ok(p) if p.schema_version == SCHEMA_VERSION && p.is_finite() => inputs
                            .set_pose(Pose2 {
                                x: p.x,
                                y: p.y,
                                theta: p.theta,
                            }),
                        Ok(_) => inputs.bad_input("pose of another schema or not finite"),
                        Err(e) => inputs.bad_input(&format!("pose: {e}")),
                    },
                )
                .await
                .map_err(anyhow::Error::from_boxed)?,
        );
    }
    let (learners, learner_watch) = LearnerPresence::watch(session, keys)
        .await
        .map_err(anyhow::Error::from_boxed)?;
    subscribers.push(learner_watch);
    let offer = |bytes: &[u8]| inputs.offer_policy_payload(&gate, bytes);
    if let Err(e) = fetch_latest_policy(session, keys, Duration::from_secs(1), offer).await {
        tracing::warn!("policy/latest query failed: {e}");
    }
    spawn_policy_requery(session, keys, gate, inputs, cfg.policy_max_age_s, watch);
    spawn_local_estops(cfg, inputs, watch)?;
    Ok(Listeners {
        subscribers,
        learners,
    })
}

/// Asks `policy/latest` again, once a second, while no policy is held or the held one is
/// past half its permit (`policy_max_age_s`): a bridge that started before the learner, or
/// missed its publications, fetches the policy instead of waiting for the next one.
fn spawn_policy_requery(
    session: &Session,
    keys: &FleetKeys,
    gate: PolicyGate,
    inputs: &Arc<Inputs>,
    policy_max_age_s: f64,
    watch: &Arc<ThreadWatch>,
) {
    let (session, keys, inputs) = (session.clone(), keys.clone(), inputs.clone());
    let renew_after = Duration::from_secs_f64(policy_max_age_s / 2.0);
    let guard = watch.guard("policy-requery");
    tokio::spawn(async move {
        let _guard = guard;
        while !inputs.stop.load(Ordering::Acquire) {
            tokio::time::sleep(Duration::from_secs(1)).await;
            let due = inputs
                .held_policy()
                .is_none_or(|h| h.age(Instant::now()) > renew_after);
            if due {
                let offer = |bytes: &[u8]| inputs.offer_policy_payload(&gate, bytes);
                if let Err(e) =
                    fetch_latest_policy(&session, &keys, Duration::from_secs(1), offer).await
                {
                    tracing::debug!("policy/latest query failed: {e}");
                }
            }
        }
    });
}

/// SIGUSR1/SIGUSR2 and the e-stop file.
fn spawn_local_estops(
    cfg: &BridgeConfig,
    inputs: &Arc<Inputs>,
    watch: &Arc<ThreadWatch>,
) -> anyhow::Result<()> {
    use tokio::signal::unix::{signal, SignalKind};
    let mut engage = signal(SignalKind::user_defined1()).context("SIGUSR1 handler")?;
    let mut release = signal(SignalKind::user_defined2()).context("SIGUSR2 handler")?;
    let i = inputs.clone();
    let guard = watch.guard("signal-estop");
    tokio::spawn(async move {
        let _guard = guard;
        loop {
            tokio::select! {
                Some(()) = engage.recv() => {
                    tracing::warn!("SIGUSR1: local e-stop");
                    i.engage_estop(&i.estop_signal, LatchRecord::now("signal", "SIGUSR1", ""));
                }
                Some(()) = release.recv() => i.release_estop(&i.estop_signal, "SIGUSR2"),
                else => break,
            }
        }
    });
    if let Some(path) = cfg.estop_file.clone() {
        let i = inputs.clone();
        let guard = watch.guard("estop-file");
        std::thread::Builder::new()
            .name("estop-file".into())
            .spawn(move || {
                let _guard = guard;
                let what = path.display().to_string();
                while !i.stop.load(Ordering::Acquire) {
                    match (path.exists(), i.estop_file.load(Ordering::Acquire)) {
                        (true, false) => i.engage_estop(
                            &i.estop_file,
                            LatchRecord::now("file", &what, "the e-stop file exists"),
                        ),
                        (false, true) => i.end_file_estop(),
                        _ => {}
                    }
                    std::thread::sleep(Duration::from_millis(2));
                }
            })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use keyexprs::Policy;

    fn policy(version: u64, issued_at_unix_ms: u64) -> Policy {
        Policy {
            issued_at_unix_ms,
            ..Policy::constant("f", 1, version, 4, 0)
        }
    }

    #[test]
    fn a_reissue_renews_the_permit_and_an_older_copy_does_not() {
        let inputs = Inputs::default();
        let now = unix_ms();
        inputs.offer_policy(policy(3, now - 4_000));
        let held = |i: &Inputs| i.held_policy().unwrap();
        assert!(held(&inputs).age(Instant::now()) >= Duration::from_millis(4_000));
        // The same version, issued later: taken, and young again.
        inputs.offer_policy(policy(3, now));
        assert!(held(&inputs).age(Instant::now()) < Duration::from_millis(1_000));
        // An older copy of it, or an older version, arriving late: not taken.
        inputs.offer_policy(policy(3, now - 4_000));
        inputs.offer_policy(policy(2, now + 1_000));
        assert_eq!(held(&inputs).policy.issued_at_unix_ms, now);
        assert_eq!(inputs.bad_inputs.load(Ordering::Acquire), 0);
    }

    #[test]
    fn a_policy_stamped_in_the_future_is_refused_and_counted() {
        let inputs = Inputs::default();
        let ahead = MAX_CLOCK_AHEAD.as_millis() as u64 + 5_000;
        inputs.offer_policy(policy(1, unix_ms() + ahead));
        assert!(inputs.held_policy().is_none());
        assert_eq!(inputs.bad_inputs.load(Ordering::Acquire), 1);
        // Within the tolerated skew it is taken, and counts as issued now.
        inputs.offer_policy(policy(1, unix_ms() + 1_000));
        assert!(inputs.held_policy().unwrap().age(Instant::now()) < Duration::from_millis(100));
    }
}
