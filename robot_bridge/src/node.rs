//! The bridge process: Zenoh wiring, the control thread, the courier thread, the local
//! e-stop watchers, and shutdown.
//!
//! - **Inputs** (Zenoh callbacks, never blocking): `policy` and a `policy/latest` query at
//!   start (a policy is taken when its fleet, env-spec hash and sizes match and it is not
//!   older than the one held), `cmd/estop`, `pose/<id>` (when the pose comes from Zenoh),
//!   `ack/<id>`, and the learner's liveliness (its appearance triggers a resend of
//!   everything journaled). Bad payloads are counted in `bad_inputs` and logged.
//! - **Local e-stop**: SIGUSR1 engages, SIGUSR2 releases; the e-stop file is polled every
//!   2 ms by its own thread. Both ring the control loop's doorbell.
//! - **Courier** (owns the [`Journal`]): batches finished transitions, journals each batch
//!   (fsync) *before* publishing it, resends unacknowledged batches, applies acks, and
//!   publishes [`BridgeStats`] on `stats/robot/<id>`. At the journal's bound it keeps the
//!   batch in memory and raises `journal_full`, so the loop stops taking samples.

use crate::config::{BridgeConfig, HardwareConfig, PoseSourceKind};
use crate::control::{ControlParams, ControlStatus, Controller, Finished, Inputs};
use crate::hardware::virtual_robot::{ValveProbe, VirtualRobot};
use crate::hardware::Hardware;
use crate::journal::Journal;
use crate::safety::SafetyLimits;
use anyhow::Context;
use keyexprs::latest;
use keyexprs::runtime::LearnerPresence;
use keyexprs::{BridgeStats, EStop, JournalStats, PoseMsg};
use keyexprs::{Ack, FleetKeys, PackedTransitions, Policy, Role, SCHEMA_VERSION, Source, TransitionBatch, WireMessage, WorkerStats, decode, encode, from_json};
use keyexprs::runtime::ZenohArgs;
use serde::Serialize;
use agents::envs::snake::SnakeGrid;
use sim::config::SimConfig;
use sim::terrain::{Terrain, TerrainType};
use std::borrow::Cow;
use std::sync::atomic::Ordering;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use zenoh::qos::CongestionControl;
use zenoh::{Session, Wait};

/// What the bridge prints on stdout when it stops.
#[derive(Debug, Clone, Serialize)]
pub struct BridgeSummary {
    /// Always `"summary"`.
    pub event: &'static str,
    /// This process's run id.
    pub run_id: u64,
    /// The final stats.
    #[serde(flatten)]
    pub stats: BridgeStats,
}

/// A running bridge.
pub struct Bridge {
    inputs: Arc<Inputs>,
    status: Arc<Mutex<ControlStatus>>,
    probe: Option<Arc<ValveProbe>>,
    control: Option<JoinHandle<()>>,
    courier: Option<JoinHandle<anyhow::Result<BridgeSummary>>>,
    session: Session,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    _token: zenoh::liveliness::LivelinessToken,
}

/// The MDP the bridge acts in: the learner's snake spec for `cfg.sim_config`.
pub fn load_sim_config(cfg: &BridgeConfig) -> anyhow::Result<SimConfig> {
    Ok(SimConfig::load_or_default(cfg.sim_config.as_deref())?)
}

/// The hardware backend and, for the virtual robot, its valve probe.
type Backend = (Box<dyn Hardware>, Option<Arc<ValveProbe>>);

fn make_hardware(cfg: &BridgeConfig, sim: &SimConfig) -> anyhow::Result<Backend> {
    match &cfg.hardware {
        HardwareConfig::Virtual(v) => {
            let robot = VirtualRobot::new(sim, &v.gap, v.seed)?;
            let probe = robot.probe();
            Ok((Box::new(robot), Some(probe)))
        }
        #[cfg(feature = "rpi")]
        HardwareConfig::Rpi(r) => Ok((
            Box::new(crate::hardware::rpi::RpiRobot::new(
                r,
                cfg.control_hz,
                cfg.max_duty,
            )?),
            None,
        )),
        #[cfg(not(feature = "rpi"))]
        HardwareConfig::Rpi(_) => anyhow::bail!(
            "this robot-bridge was built without the `rpi` feature: rebuild with --features rpi"
        ),
    }
}

impl Bridge {
    /// Opens the session, the journal and the hardware, and starts every thread.
    pub async fn start(
        cfg: BridgeConfig,
        zenoh: &ZenohArgs,
        drain: Duration,
    ) -> anyhow::Result<Bridge> {
        cfg.validate()?;
        let keys = FleetKeys::new(&zenoh.fleet)?;
        let sim = load_sim_config(&cfg)?;
        let spec = sim.task().spec();
        let env_hash = spec.fingerprint();
        let sizes = *spec.ram.spec();
        let journal = Journal::open(
            &cfg.journal.dir,
            cfg.journal.max_bytes,
            cfg.journal.segment_bytes,
            cfg.journal.fsync,
        )
        .with_context(|| format!("journal {}", cfg.journal.dir.display()))?;
        tracing::info!(
            recovered = journal.counters.recovered_batches,
            torn_bytes = journal.counters.torn_bytes,
            bytes = journal.bytes(),
            "journal open"
        );
        let (hw, probe) = make_hardware(&cfg, &sim)?;
        let hardware_name = hw.name();
        let speedup = match &cfg.hardware {
            HardwareConfig::Virtual(v) => v.speedup,
            HardwareConfig::Rpi(_) => 1.0,
        };
        let inputs = Arc::new(Inputs::default());

        let session = zenoh.open().await.map_err(anyhow::Error::from_boxed)?;
        let token = session
            .liveliness()
            .declare_token(keys.alive(Role::Robot, &cfg.id)?)
            .await
            .map_err(anyhow::Error::from_boxed)?;
        let mut subs = Vec::new();
        let accept = PolicyFilter {
            fleet: zenoh.fleet.clone(),
            env_hash,
            n_states: sizes.n_states,
            n_actions: sizes.n_actions,
        };
        {
            let (inputs, accept) = (inputs.clone(), accept.clone());
            subs.push(
                session
                    .declare_subscriber(keys.policy())
                    .callback(move |s| accept.offer(&inputs, &s.payload().to_bytes()))
                    .await
                    .map_err(anyhow::Error::from_boxed)?,
            );
        }
        {
            let inputs = inputs.clone();
            subs.push(
                session
                    .declare_subscriber(keys.estop())
                    .callback(move |s| match from_json::<EStop>(&s.payload().to_bytes()) {
                        Ok(e) if e.schema_version == SCHEMA_VERSION => {
                            tracing::warn!(engage = e.engage, reason = %e.reason, "remote e-stop");
                            inputs.set_estop(&inputs.estop_remote, e.engage);
                        }
                        Ok(e) => {
                            bad_input(&inputs, &format!("e-stop of schema {}", e.schema_version))
                        }
                        Err(e) => bad_input(&inputs, &format!("e-stop: {e}")),
                    })
                    .await
                    .map_err(anyhow::Error::from_boxed)?,
            );
        }
        if cfg.pose == PoseSourceKind::Zenoh {
            let inputs = inputs.clone();
            subs.push(
                session
                    .declare_subscriber(keys.pose(&cfg.id)?)
                    .callback(
                        move |s| match from_json::<PoseMsg>(&s.payload().to_bytes()) {
                            Ok(p) if p.schema_version == SCHEMA_VERSION && p.is_finite() => inputs
                                .set_pose(agents::envs::snake::Pose2 {
                                    x: p.x,
                                    y: p.y,
                                    theta: p.theta,
                                }),
                            Ok(_) => bad_input(&inputs, "pose of another schema or not finite"),
                            Err(e) => bad_input(&inputs, &format!("pose: {e}")),
                        },
                    )
                    .await
                    .map_err(anyhow::Error::from_boxed)?,
            );
        }
        let (ack_tx, ack_rx) = mpsc::channel::<Ack>();
        {
            let inputs = inputs.clone();
            subs.push(
                session
                    .declare_subscriber(keys.ack(&cfg.id)?)
                    .callback(move |s| match decode::<Ack>(&s.payload().to_bytes()) {
                        Ok(a) => {
                            let _ = ack_tx.send(a);
                        }
                        Err(e) => bad_input(&inputs, &format!("ack: {e}")),
                    })
                    .await
                    .map_err(anyhow::Error::from_boxed)?,
            );
        }
        let (learners, learner_watch) = LearnerPresence::watch(&session, &keys)
            .await
            .map_err(anyhow::Error::from_boxed)?;
        subs.push(learner_watch);
        fetch_latest_policy(&session, &keys, &inputs, &accept).await;
        spawn_local_estops(&cfg, &inputs)?;

        let limits = SafetyLimits {
            policy_max_age: Duration::from_secs_f64(cfg.policy_max_age_s),
            pose_timeout: Duration::from_secs_f64(cfg.pose_timeout_s),
        };
        let params = ControlParams {
            grid: SnakeGrid {
                nx: sim.terrain.nx,
                ny: sim.terrain.ny,
            },
            arena: Terrain::uniform(&sim.terrain, TerrainType::Carpet),
            primitives: sim.mdp.primitives.clone(),
            period_s: cfg.period_s(),
            wall_period: Duration::from_secs_f64(cfg.period_s() / speedup),
            max_duty: cfg.max_duty,
            limits,
            pose_from_hardware: cfg.pose == PoseSourceKind::Hardware,
            spec,
        };
        let (fin_tx, fin_rx) = mpsc::channel::<Finished>();
        let controller = Controller::new(hw, params, inputs.clone(), fin_tx);
        let status = controller.status();
        let control = std::thread::Builder::new()
            .name("control".into())
            .spawn(move || controller.run())?;
        let courier = Courier {
            run_id: keyexprs::new_run_id(),
            journal,
            fin_rx,
            ack_rx,
            batch: PackedTransitions::with_capacity(cfg.batch),
            batch_policy: 0,
            batch_started: Instant::now(),
            held: Vec::new(),
            next_seq: 0,
            batches_sent: 0,
            batches_resent: 0,
            returns: (0.0, 0.0, 0),
            fleet: zenoh.fleet.clone(),
            env_hash,
            transitions_key: keys.transitions(Source::Real, &cfg.id)?,
            stats_key: keys.stats(Role::Robot, &cfg.id)?,
            session: session.clone(),
            inputs: inputs.clone(),
            status: status.clone(),
            learners,
            hardware: hardware_name,
            cfg: cfg.clone(),
            drain,
        };
        let courier = std::thread::Builder::new()
            .name("courier".into())
            .spawn(move || courier.run())?;
        Ok(Bridge {
            inputs,
            status,
            probe,
            control: Some(control),
            courier: Some(courier),
            session,
            _subscribers: subs,
            _token: token,
        })
    }

    /// The loop's inputs (tests engage e-stops and feed poses through them).
    pub fn inputs(&self) -> &Arc<Inputs> {
        &self.inputs
    }

    /// The loop's status.
    pub fn status(&self) -> ControlStatus {
        *self.status.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The virtual robot's valve probe (none on the Pi).
    pub fn probe(&self) -> Option<&Arc<ValveProbe>> {
        self.probe.as_ref()
    }

    /// Stops the loop (venting), drains the courier for the configured time, closes.
    pub async fn shutdown(mut self) -> anyhow::Result<BridgeSummary> {
        self.inputs.stop.store(true, Ordering::Release);
        self.inputs.doorbell.ring();
        if let Some(c) = self.control.take() {
            c.join()
                .map_err(|_| anyhow::anyhow!("control thread panicked"))?;
        }
        let summary = match self.courier.take() {
            Some(c) => tokio::task::spawn_blocking(move || c.join())
                .await?
                .map_err(|_| anyhow::anyhow!("courier thread panicked"))??,
            None => anyhow::bail!("courier already stopped"),
        };
        self.session
            .close()
            .await
            .map_err(anyhow::Error::from_boxed)?;
        Ok(summary)
    }
}

fn bad_input(inputs: &Inputs, what: &str) {
    inputs.bad_inputs.fetch_add(1, Ordering::AcqRel);
    tracing::warn!("ignoring a bad input: {what}");
}

/// What a policy must match to be acted on.
#[derive(Debug, Clone)]
struct PolicyFilter {
    fleet: String,
    env_hash: u64,
    n_states: usize,
    n_actions: usize,
}

impl PolicyFilter {
    fn offer(&self, inputs: &Inputs, payload: &[u8]) {
        match decode::<Policy>(payload) {
            Ok(p)
                if p.fleet == self.fleet
                    && p.env_hash == self.env_hash
                    && p.is_consistent(self.n_states)
                    && p.actions.iter().all(|&a| (a as usize) < self.n_actions) =>
            {
                inputs.offer_policy(p)
            }
            Ok(p) => bad_input(
                inputs,
                &format!(
                    "policy v{} of fleet {:?} env hash {:#x} does not fit this robot",
                    p.version, p.fleet, p.env_hash
                ),
            ),
            Err(e) => bad_input(inputs, &format!("policy: {e}")),
        }
    }
}

/// Asks `policy/latest` once (bounded by 1 s).
async fn fetch_latest_policy(
    session: &Session,
    keys: &FleetKeys,
    inputs: &Inputs,
    f: &PolicyFilter,
) {
    let offer = |bytes: &[u8]| f.offer(inputs, bytes);
    if let Err(e) = latest::fetch_latest_policy(session, keys, Duration::from_secs(1), offer).await
    {
        tracing::warn!("policy/latest query failed: {e}");
    }
}

/// SIGUSR1/SIGUSR2 and the e-stop file.
fn spawn_local_estops(cfg: &BridgeConfig, inputs: &Arc<Inputs>) -> anyhow::Result<()> {
    use tokio::signal::unix::{signal, SignalKind};
    let mut engage = signal(SignalKind::user_defined1()).context("SIGUSR1 handler")?;
    let mut release = signal(SignalKind::user_defined2()).context("SIGUSR2 handler")?;
    let i = inputs.clone();
    tokio::spawn(async move {
        loop {
            tokio::select! {
                Some(()) = engage.recv() => {
                    tracing::warn!("SIGUSR1: local e-stop");
                    i.set_estop(&i.estop_signal, true);
                }
                Some(()) = release.recv() => {
                    tracing::warn!("SIGUSR2: local e-stop released");
                    i.set_estop(&i.estop_signal, false);
                }
                else => break,
            }
        }
    });
    if let Some(path) = cfg.estop_file.clone() {
        let i = inputs.clone();
        std::thread::Builder::new()
            .name("estop-file".into())
            .spawn(move || {
                while !i.stop.load(Ordering::Acquire) {
                    i.set_estop(&i.estop_file, path.exists());
                    std::thread::sleep(Duration::from_millis(2));
                }
            })?;
    }
    Ok(())
}

/// The courier's state.
struct Courier {
    run_id: u64,
    journal: Journal,
    fin_rx: Receiver<Finished>,
    ack_rx: Receiver<Ack>,
    batch: PackedTransitions<'static>,
    batch_policy: u64,
    batch_started: Instant,
    /// Encoded batches the journal refused at its bound, oldest first: never dropped.
    held: Vec<(u64, u64, Vec<u8>)>,
    next_seq: u64,
    batches_sent: u64,
    batches_resent: u64,
    /// (sum of returns of finished episodes in the window, running return, episodes).
    returns: (f64, f64, u64),
    fleet: String,
    env_hash: u64,
    transitions_key: String,
    stats_key: String,
    session: Session,
    inputs: Arc<Inputs>,
    status: Arc<Mutex<ControlStatus>>,
    learners: LearnerPresence,
    hardware: &'static str,
    cfg: BridgeConfig,
    drain: Duration,
}

/// Room kept for one more record when deciding whether the journal is full, bytes (a
/// batch of up to 256 transitions and its header).
const RECORD_RESERVE: u64 = 4096;

impl Courier {
    fn run(mut self) -> anyhow::Result<BridgeSummary> {
        let publisher = self
            .session
            .declare_publisher(self.transitions_key.clone())
            .congestion_control(CongestionControl::Block)
            .encoding(TransitionBatch::ENCODING)
            .wait()
            .map_err(anyhow::Error::from_boxed)?;
        let send = |p: Vec<u8>| {
            if let Err(e) = publisher.put(p).wait() {
                tracing::warn!("publishing a batch failed: {e}");
            }
        };
        // Everything recovered from disk goes out first.
        for p in self.journal.due(Instant::now(), Duration::ZERO) {
            self.batches_resent += 1;
            send(p);
        }
        let resend_after = Duration::from_millis(self.cfg.resend_after_ms);
        let stats_every = Duration::from_millis(self.cfg.stats_interval_ms.max(10));
        let mut last_stats = Instant::now();
        let mut seen = self.learners.appearances();
        let mut drain_until: Option<Instant> = None;
        loop {
            match self.fin_rx.recv_timeout(Duration::from_millis(10)) {
                Ok(f) => self.take(f, &send)?,
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    // The control loop ended: flush, then drain acks for a while.
                    if drain_until.is_none() {
                        self.flush(&send)?;
                        drain_until = Some(Instant::now() + self.drain);
                    }
                }
            }
            if !self.batch.is_empty() && self.batch_started.elapsed() >= Duration::from_millis(50) {
                self.flush(&send)?;
            }
            self.take_acks()?;
            self.retry_held(&send)?;
            if let Some(after) = self.learners.resend_delay(&mut seen, resend_after) {
                for p in self.journal.due(Instant::now(), after) {
                    self.batches_resent += 1;
                    send(p);
                }
            }
            self.inputs.journal_full.store(
                !self.held.is_empty() || !self.journal.has_room(RECORD_RESERVE),
                Ordering::Release,
            );
            if last_stats.elapsed() >= stats_every {
                last_stats = Instant::now();
                self.publish_stats();
            }
            if let Some(t) = drain_until {
                let settled = self.journal.unacked_batches() == 0 && self.held.is_empty();
                if settled || Instant::now() >= t {
                    break;
                }
            }
        }
        self.publish_stats();
        Ok(BridgeSummary {
            event: "summary",
            run_id: self.run_id,
            stats: self.stats(),
        })
    }

    fn take(&mut self, f: Finished, send: &impl Fn(Vec<u8>)) -> anyhow::Result<()> {
        if !self.batch.is_empty() && f.policy_version != self.batch_policy {
            self.flush(send)?;
        }
        if self.batch.is_empty() {
            self.batch_started = Instant::now();
            self.batch_policy = f.policy_version;
        }
        self.batch.push(&f.transition);
        let (sum, running, episodes) = &mut self.returns;
        *running += f.transition.reward as f64;
        if f.done {
            *sum += *running;
            *running = 0.0;
            *episodes += 1;
        }
        if self.batch.len() >= self.cfg.batch {
            self.flush(send)?;
        }
        Ok(())
    }

    /// Numbers, journals (durably), then publishes the current batch.
    fn flush(&mut self, send: &impl Fn(Vec<u8>)) -> anyhow::Result<()> {
        if self.batch.is_empty() {
            return Ok(());
        }
        let seq = self.next_seq;
        let low_water = self
            .held
            .first()
            .map(|h| h.1)
            .or_else(|| self.journal.lowest_pending(self.run_id))
            .unwrap_or(seq);
        let payload = encode(&TransitionBatch {
            schema_version: SCHEMA_VERSION,
            fleet: Cow::Borrowed(&self.fleet),
            env_hash: self.env_hash,
            source: Source::Real,
            worker_id: Cow::Borrowed(&self.cfg.id),
            run_id: self.run_id,
            seq,
            low_water,
            policy_version: self.batch_policy,
            transitions: self.batch.view(),
        })?;
        let n = self.batch.len() as u64;
        self.batch.clear();
        self.next_seq += 1;
        self.batches_sent += 1;
        if !self.held.is_empty() {
            self.held.push((n, seq, payload));
            return Ok(());
        }
        match self.journal.append(self.run_id, seq, n, &payload) {
            Ok(()) => send(payload),
            Err(crate::journal::JournalError::Full { .. }) => {
                tracing::warn!("journal full: batch {seq} held in memory, robot stopped");
                self.held.push((n, seq, payload));
            }
            Err(e) => return Err(e.into()),
        }
        Ok(())
    }

    /// Journals held batches once acks have freed room.
    fn retry_held(&mut self, send: &impl Fn(Vec<u8>)) -> anyhow::Result<()> {
        while let Some((n, seq, payload)) = self.held.first().cloned() {
            match self.journal.append(self.run_id, seq, n, &payload) {
                Ok(()) => {
                    self.held.remove(0);
                    send(payload);
                }
                Err(crate::journal::JournalError::Full { .. }) => break,
                Err(e) => return Err(e.into()),
            }
        }
        Ok(())
    }

    fn take_acks(&mut self) -> anyhow::Result<()> {
        while let Ok(ack) = self.ack_rx.try_recv() {
            if ack.fleet == self.fleet && ack.worker_id == self.cfg.id {
                self.journal.ack(&ack)?;
            }
        }
        Ok(())
    }

    fn stats(&self) -> BridgeStats {
        let st = *self.status.lock().unwrap_or_else(|e| e.into_inner());
        let c = self.journal.counters;
        let (sum, _, episodes) = self.returns;
        let age = |d: Option<Duration>| d.map_or(-1.0, |d| d.as_secs_f64());
        BridgeStats {
            worker: WorkerStats {
                id: self.cfg.id.clone(),
                env: "snake".into(),
                n_envs: 1,
                policy_version: st.policy_version,
                transitions: st.transitions,
                batches_sent: self.batches_sent,
                batches_resent: self.batches_resent,
                acked_transitions: c.acked_transitions,
                buffered_batches: self.journal.unacked_batches() + self.held.len() as u64,
                dropped_batches: 0,
                dropped_transitions: 0,
                episodes: st.episodes,
                mean_return: if episodes == 0 {
                    0.0
                } else {
                    sum / episodes as f64
                },
                learner_alive: self.learners.any_alive(),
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
                bytes: self.journal.bytes(),
                max_bytes: self.journal.max_bytes(),
                unacked_batches: self.journal.unacked_batches(),
                unacked_transitions: self.journal.unacked_transitions()
                    + self.held.iter().map(|h| h.0).sum::<u64>(),
                recovered_batches: c.recovered_batches,
                torn_bytes: c.torn_bytes,
                full_stops: st.safety.journal_full_stops,
            },
            bad_inputs: self.inputs.bad_inputs.load(Ordering::Acquire),
        }
    }

    fn publish_stats(&self) {
        keyexprs::runtime::publish_stats(&self.session, &self.stats_key, &self.stats());
    }
}
