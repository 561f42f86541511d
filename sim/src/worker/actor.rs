//! The acting loop of a worker, on its own thread (physics must not block the runtime):
//! step every environment at the set rate on the newest policy, hand each transition to the
//! [`BatchSender`], publish stats, and drain at shutdown.

use super::args::{WorkerArgs, WorkerSummary};
use super::outbox::Outbox;
use super::policy_slot::PolicySlot;
use agents::envs::Environment;
use agents::model::ActionId;
use keyexprs::runtime::BatchSender;
use keyexprs::{Policy, WorkerStats};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::Session;

/// Episodes whose returns make up `mean_return`.
const RECENT_EPISODES: usize = 100;
/// The acting loop's tick when rate-limited.
const TICK: Duration = Duration::from_millis(10);

/// The acting loop's state.
pub struct Actor {
    /// This process's run id.
    pub run_id: u64,
    /// The environment instances.
    pub envs: Vec<Box<dyn Environment + Send>>,
    /// Each instance's exploratory-rule stream.
    pub rngs: Vec<ChaCha8Rng>,
    /// The discount of the fleet's task.
    pub gamma: f64,
    /// Actions of the model.
    pub n_actions: usize,
    /// The exactly-once sender of this run.
    pub sender: BatchSender<Outbox>,
    /// Where policies arrive.
    pub slot: Arc<PolicySlot>,
    /// The session (stats).
    pub session: Session,
    /// `stats/sim/<id>`.
    pub stats_key: String,
    /// The process start.
    pub started: Instant,
    /// The options.
    pub args: WorkerArgs,
}

/// What the loop accumulates as it acts.
struct Progress {
    returns: Vec<f64>,
    discounts: Vec<f64>,
    recent: VecDeque<f64>,
    episodes: u64,
    transitions: u64,
    policy: Option<Arc<Policy>>,
}

impl Actor {
    /// Acts until `stop`, then drains for `--drain-ms` and returns the summary.
    pub fn run(mut self, stop: &AtomicBool) -> anyhow::Result<WorkerSummary> {
        let n = self.envs.len();
        let mut p = Progress {
            returns: vec![0.0; n],
            discounts: vec![1.0; n],
            recent: VecDeque::new(),
            episodes: 0,
            transitions: 0,
            policy: None,
        };
        let stats_every = Duration::from_millis(self.args.stats_interval_ms.max(10));
        let mut last_stats = Instant::now();
        let mut credit = 0.0;
        let mut last_tick = Instant::now();
        while !stop.load(Ordering::Acquire) {
            self.switch_policy(&mut p);
            let now = Instant::now();
            let steps = if self.args.rate > 0.0 {
                // At most one tick's steps of credit (and one more, so a rate below one step
                // a tick still steps): an env slower than the rate then steps as fast as it
                // can instead of owing an ever larger backlog, and the loop looks at `stop`
                // at least once a tick's work.
                credit += self.args.rate * now.duration_since(last_tick).as_secs_f64();
                credit = credit.min(self.args.rate * TICK.as_secs_f64() + 1.0);
                let k = credit.floor();
                credit -= k;
                k as usize
            } else {
                self.args.batch.div_ceil(n)
            };
            last_tick = now;
            for _ in 0..steps {
                for i in 0..n {
                    self.step_env(i, &mut p)?;
                }
            }
            self.sender.poll()?;
            if last_stats.elapsed() >= stats_every {
                last_stats = Instant::now();
                self.publish_stats(&p);
            }
            if self.args.rate > 0.0 {
                std::thread::sleep(TICK.saturating_sub(now.elapsed()));
            }
        }
        let deadline = Instant::now() + Duration::from_millis(self.args.drain_ms);
        loop {
            self.sender.poll_draining()?;
            if self.sender.is_settled() || Instant::now() >= deadline {
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        self.publish_stats(&p);
        Ok(WorkerSummary {
            event: "summary",
            run_id: self.run_id,
            stats: self.stats(&p),
        })
    }

    /// Steps environment `i` once with the policy's action, or the exploratory rule.
    fn step_env(&mut self, i: usize, p: &mut Progress) -> anyhow::Result<()> {
        let s = self.envs[i].state() as usize;
        let action = match &p.policy {
            Some(policy) => policy.actions[s],
            None => self.rngs[i].random_range(0..self.n_actions) as ActionId,
        };
        let step = self.envs[i].step(action);
        let version = p.policy.as_ref().map_or(0, |policy| policy.version);
        self.sender.push(&step.transition, version)?;
        p.transitions += 1;
        p.returns[i] += p.discounts[i] * step.transition.reward as f64;
        p.discounts[i] *= self.gamma;
        if step.done {
            p.discounts[i] = 1.0;
            p.episodes += 1;
            if p.recent.len() == RECENT_EPISODES {
                p.recent.pop_front();
            }
            p.recent.push_back(p.returns[i]);
            p.returns[i] = 0.0;
        }
        Ok(())
    }

    /// Switches to a newer policy if one arrived (the sender closes the old version's batch
    /// at the next push).
    fn switch_policy(&mut self, p: &mut Progress) {
        let held = p.policy.as_ref().map_or(0, |policy| policy.version);
        if let Some(newer) = self.slot.newer_than(held) {
            // `age_ms`: since the learner issued it (one clock only if both share one).
            println!(
                "{{\"event\":\"policy\",\"version\":{},\"ms_since_start\":{},\"age_ms\":{}}}",
                newer.version,
                self.started.elapsed().as_millis(),
                keyexprs::unix_ms().saturating_sub(newer.issued_at_unix_ms)
            );
            p.policy = Some(newer);
        }
    }

    fn stats(&self, p: &Progress) -> WorkerStats {
        let out = self.sender.store();
        let sent = self.sender.counters();
        WorkerStats {
            id: self.args.id.clone(),
            env: self.args.env.env.name().to_owned(),
            n_envs: self.envs.len() as u32,
            policy_version: p.policy.as_ref().map_or(0, |policy| policy.version),
            transitions: p.transitions,
            batches_sent: sent.batches_sent,
            batches_resent: sent.batches_resent,
            acked_transitions: out.acked_transitions,
            buffered_batches: out.len() as u64,
            dropped_batches: out.dropped_batches,
            dropped_transitions: out.dropped_transitions,
            episodes: p.episodes,
            mean_return: if p.recent.is_empty() {
                0.0
            } else {
                p.recent.iter().sum::<f64>() / p.recent.len() as f64
            },
            learner_alive: self.sender.learner_alive(),
        }
    }

    fn publish_stats(&self, p: &Progress) {
        keyexprs::runtime::publish_stats(&self.session, &self.stats_key, &self.stats(p));
    }
}
