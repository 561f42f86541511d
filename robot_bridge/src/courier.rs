//! The courier: the thread that hands finished transitions to the shared exactly-once
//! `BatchSender` over the on-disk [`Journal`] (journaled and fsynced *before* they are
//! published), and publishes [`BridgeStats`] on `stats/robot/<id>`. When the journal is at its
//! bound the sender defers batches in memory (never dropping one) and the courier raises
//! `journal_full`, so the loop stops taking samples.

use crate::bridge::BridgeSummary;
use crate::config::BridgeConfig;
use crate::control::{ControlStatus, Finished};
use crate::inputs::Inputs;
use crate::journal::Journal;
use keyexprs::runtime::{BatchSender, LearnerPresence, SenderConfig};
use keyexprs::{BatchStamp, BridgeStats, FleetKeys, JournalStats, PoseMsg, WorkerStats};
use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Session;

/// A partial batch is sent once this old.
const BATCH_AGE: Duration = Duration::from_millis(50);
/// Room kept for one more record when deciding whether the journal is full, bytes (a
/// batch of up to 256 transitions and its header).
pub(crate) const RECORD_RESERVE: u64 = 4096;

/// What the courier thread starts from.
pub(crate) struct Courier {
    /// The journal, with whatever it recovered.
    pub(crate) journal: Journal,
    /// What every batch of this run carries.
    pub(crate) stamp: BatchStamp,
    /// The fleet's keys.
    pub(crate) keys: FleetKeys,
    /// The control loop's finished transitions.
    pub(crate) fin_rx: Receiver<Finished>,
    /// `stats/robot/<id>`.
    pub(crate) stats_key: String,
    /// The bridge's session.
    pub(crate) session: Session,
    /// The loop's inputs (`journal_full` is raised here).
    pub(crate) inputs: Arc<Inputs>,
    /// The loop's status, for the stats.
    pub(crate) status: Arc<Mutex<ControlStatus>>,
    /// The learners' liveliness.
    pub(crate) learners: LearnerPresence,
    /// The backend's name.
    pub(crate) hardware: &'static str,
    /// The bridge's config.
    pub(crate) cfg: BridgeConfig,
    /// How long to wait for the last acks at shutdown.
    pub(crate) drain: Duration,
}

/// The running courier.
struct Running {
    sender: BatchSender<Journal>,
    /// (sum of returns of finished episodes, running return, episodes).
    returns: (f64, f64, u64),
}

impl Courier {
    /// Runs until the control loop has ended and the drain is over; returns the summary.
    /// On an error (the journal's disk) it returns at once: its thread's guard then stops
    /// the loop, which vents ([`crate::supervision`]).
    pub(crate) fn run(self) -> anyhow::Result<BridgeSummary> {
        let cfg = SenderConfig {
            batch: self.cfg.batch,
            batch_age: BATCH_AGE,
            resend_after: Duration::from_millis(self.cfg.resend_after_ms),
        };
        let sender = BatchSender::open(
            &self.session,
            &self.keys,
            self.stamp.clone(),
            self.journal,
            self.learners,
            cfg,
        )
        .map_err(anyhow::Error::from_boxed)?;
        let mut run = Running {
            sender,
            returns: (0.0, 0.0, 0),
        };
        let c = Context {
            session: self.session,
            stats_key: self.stats_key,
            inputs: self.inputs,
            status: self.status,
            hardware: self.hardware,
            cfg: self.cfg,
            run_id: self.stamp.run_id,
        };
        // Everything recovered from disk goes out first.
        run.sender.resend_all();
        if let Err(e) = run.serve(&self.fin_rx, &c, self.drain) {
            let (_, unjournaled) = run.sender.deferred();
            tracing::error!(
                unjournaled_transitions = unjournaled,
                "the courier failed, the robot vents: {e}"
            );
            c.publish_stats(&run);
            return Err(e);
        }
        c.publish_stats(&run);
        Ok(BridgeSummary {
            event: "summary",
            run_id: c.run_id,
            stats: c.stats(&run),
        })
    }
}

impl Running {
    /// Takes the loop's transitions and polls the sender until the loop has ended and the
    /// drain is over.
    fn serve(
        &mut self,
        fin_rx: &Receiver<Finished>,
        c: &Context,
        drain: Duration,
    ) -> anyhow::Result<()> {
        let stats_every = Duration::from_millis(c.cfg.stats_interval_ms.max(10));
        let mut last_stats = Instant::now();
        let mut drain_until: Option<Instant> = None;
        loop {
            match fin_rx.recv_timeout(Duration::from_millis(10)) {
                Ok(f) => self.take(f)?,
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    // The control loop ended: drain acks for a while.
                    drain_until.get_or_insert_with(|| Instant::now() + drain);
                }
            }
            match drain_until {
                Some(_) => self.sender.poll_draining()?,
                None => self.sender.poll()?,
            }
            let (deferred, _) = self.sender.deferred();
            c.inputs.journal_full.store(
                deferred > 0 || !self.sender.store().has_room(RECORD_RESERVE),
                Ordering::Release,
            );
            if last_stats.elapsed() >= stats_every {
                last_stats = Instant::now();
                c.publish_stats(self);
            }
            if let Some(t) = drain_until {
                if self.sender.is_settled() || Instant::now() >= t {
                    return Ok(());
                }
            }
        }
    }

    fn take(&mut self, f: Finished) -> anyhow::Result<()> {
        if keyexprs::fault_armed!("courier_panic") {
            panic!("the courier thread panics (fault switch)");
        }
        self.sender.push(&f.transition, f.policy_version)?;
        let (sum, running, episodes) = &mut self.returns;
        *running += f.transition.reward as f64;
        if f.done {
            *sum += *running;
            *running = 0.0;
            *episodes += 1;
        }
        Ok(())
    }
}

/// What the stats are made of besides the sender.
struct Context {
    session: Session,
    stats_key: String,
    inputs: Arc<Inputs>,
    status: Arc<Mutex<ControlStatus>>,
    hardware: &'static str,
    cfg: BridgeConfig,
    run_id: u64,
}

impl Context {
    fn stats(&self, run: &Running) -> BridgeStats {
        let st = *self.status.lock().unwrap_or_else(|e| e.into_inner());
        let journal = run.sender.store();
        let c = journal.counters;
        let sent = run.sender.counters();
        let (deferred_batches, deferred_transitions) = run.sender.deferred();
        let (sum, _, episodes) = run.returns;
        let age = |d: Option<Duration>| d.map_or(-1.0, |d| d.as_secs_f64());
        BridgeStats {
            worker: WorkerStats {
                id: self.cfg.id.clone(),
                env: "snake".into(),
                n_envs: 1,
                policy_version: st.policy_version,
                transitions: st.transitions,
                batches_sent: sent.batches_sent,
                batches_resent: sent.batches_resent,
                acked_transitions: c.acked_transitions,
                buffered_batches: journal.unacked_batches() + deferred_batches,
                dropped_batches: 0,
                dropped_transitions: 0,
                episodes: st.episodes,
                mean_return: if episodes == 0 {
                    0.0
                } else {
                    sum / episodes as f64
                },
                learner_alive: run.sender.learner_alive(),
            },
            hardware: self.hardware.to_owned(),
            safety: st.safety.state,
            safe_stops: st.safety.safe_stops,
            estops: st.safety.estops,
            aborted_primitives: st.aborted_primitives,
            policy_age_s: age(st.policy_age),
            pose_age_s: age(st.pose_age),
            max_duty_commanded: st.max_duty_commanded,
            jitter: st.jitter,
            journal: JournalStats {
                bytes: journal.bytes(),
                max_bytes: journal.max_bytes(),
                unacked_batches: journal.unacked_batches(),
                unacked_transitions: journal.unacked_transitions() + deferred_transitions,
                recovered_batches: c.recovered_batches,
                torn_bytes: c.torn_bytes,
                corrupt_records: c.corrupt_records,
                corrupt_bytes: c.corrupt_bytes,
                quarantined_segments: c.quarantined_segments,
                upgraded_batches: c.upgraded_batches,
                full_stops: st.safety.journal_full_stops,
                untrusted_acks: c.untrusted_acks,
                stale_epoch_acks: c.stale_epoch_acks,
                epoch_changes: c.epoch_changes,
            },
            bad_inputs: self.inputs.bad_inputs.load(Ordering::Acquire) + sent.bad_acks,
            pose: self.inputs.latest_pose().map(|(p, _)| PoseMsg {
                schema_version: keyexprs::SCHEMA_VERSION,
                x: p.x,
                y: p.y,
                theta: p.theta,
            }),
        }
    }

    fn publish_stats(&self, run: &Running) {
        keyexprs::runtime::publish_stats(&self.session, &self.stats_key, &self.stats(run));
    }
}
