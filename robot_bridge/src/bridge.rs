//! The bridge process: claims the valves and vents them first ([`Backend::claim`]), then
//! opens the journal, the latch and the session, starts the input listeners
//! ([`crate::inputs`]), the control thread ([`crate::control`]) and the courier thread
//! ([`crate::courier`]), and shuts them down in order.

use crate::config::{BridgeConfig, HardwareConfig, PoseSourceKind};
use crate::control::{ControlParams, ControlStatus, Controller, Finished};
use crate::courier::Courier;
use crate::hardware::Backend;
#[cfg(feature = "virtual")]
use crate::hardware::ValveProbe;
use crate::inputs::{listen, Inputs};
use crate::journal::Journal;
use crate::latch::EStopLatch;
use crate::mdp::RobotMdp;
use crate::realtime::make_current_thread_realtime;
use crate::safety::SafetyLimits;
use crate::supervision::ThreadWatch;
use crate::systemd;
use anyhow::Context;
use keyexprs::runtime::{claim_id, wait_for_stop, ZenohArgs, ID_CLAIM_GRACE};
use keyexprs::BridgeStats;
use keyexprs::{BatchStamp, FleetKeys, PolicyGate, Role, Source};
use serde::Serialize;
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;
use zenoh::Session;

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

/// What [`Bridge::start_threads`] started.
struct Running {
    status: Arc<Mutex<ControlStatus>>,
    control: JoinHandle<()>,
    courier: JoinHandle<anyhow::Result<BridgeSummary>>,
    session: Session,
    subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    token: zenoh::liveliness::LivelinessToken,
}

/// A running bridge.
pub struct Bridge {
    inputs: Arc<Inputs>,
    status: Arc<Mutex<ControlStatus>>,
    watch: Arc<ThreadWatch>,
    #[cfg(feature = "virtual")]
    probe: Option<Arc<ValveProbe>>,
    control: Option<JoinHandle<()>>,
    courier: Option<JoinHandle<anyhow::Result<BridgeSummary>>>,
    session: Session,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    _token: zenoh::liveliness::LivelinessToken,
}

/// The start-up steps after the valves are claimed and vented, in order: each may fail
/// (and the fault switch `startup_fails_at_<step>` makes it fail), and whatever fails leaves
/// the valves vented.
pub const STARTUP_STEPS: [&str; 8] = [
    "config", "mdp", "journal", "latch", "session", "listen", "control", "courier",
];

/// Fails when the fault switch `startup_fails_at_<step>` is armed (tests only).
fn startup_step(step: &str) -> anyhow::Result<()> {
    if keyexprs::fault_armed!(&format!("startup_fails_at_{step}")) {
        anyhow::bail!("start-up step {step:?} failed (fault switch)");
    }
    Ok(())
}

impl Bridge {
    /// Claims the valves and vents them ([`Backend::claim`]) before anything else, then
    /// [`Bridge::start_on`] them.
    pub async fn start(
        cfg: BridgeConfig,
        zenoh: &ZenohArgs,
        drain: Duration,
    ) -> anyhow::Result<Bridge> {
        let backend = Backend::claim(&cfg).context("claiming and venting the valves")?;
        Bridge::start_on(backend, cfg, zenoh, drain).await
    }

    /// On claimed, vented valves: checks the config, loads the MDP, opens the journal and
    /// the e-stop latch, opens the session, starts the listeners, the control thread and
    /// the courier thread ([`STARTUP_STEPS`]). On a failure the valves stay vented, and
    /// whatever already runs is stopped.
    pub async fn start_on(
        backend: Backend,
        cfg: BridgeConfig,
        zenoh: &ZenohArgs,
        drain: Duration,
    ) -> anyhow::Result<Bridge> {
        startup_step("config")?;
        cfg.validate()?;
        FleetKeys::new(&zenoh.fleet)?;
        startup_step("mdp")?;
        let mdp = RobotMdp::load(cfg.sim_config.as_deref())?;
        startup_step("journal")?;
        let mut journal = Journal::open(
            &cfg.journal.dir,
            cfg.journal.max_bytes,
            cfg.journal.segment_bytes,
            cfg.journal.fsync,
        )
        .with_context(|| format!("journal {}", cfg.journal.dir.display()))?;
        journal.trust_learner(&cfg.journal.trusted_learner);
        tracing::info!(
            recovered = journal.counters.recovered_batches,
            torn_bytes = journal.counters.torn_bytes,
            upgraded = journal.counters.upgraded_batches,
            bytes = journal.bytes(),
            "journal open"
        );
        startup_step("latch")?;
        let inputs = Arc::new(Inputs::with_latch(EStopLatch::new(cfg.estop_latch_path())));
        let watch = ThreadWatch::new(inputs.clone());
        #[cfg(feature = "virtual")]
        let probe = backend.probe().cloned();
        let started = Bridge::start_threads(backend, journal, cfg, zenoh, drain, &watch, mdp).await;
        match started {
            Ok(parts) => Ok(Bridge {
                inputs,
                status: parts.status,
                watch,
                #[cfg(feature = "virtual")]
                probe,
                control: Some(parts.control),
                courier: Some(parts.courier),
                session: parts.session,
                _subscribers: parts.subscribers,
                _token: parts.token,
            }),
            Err(e) => {
                // Ends the listeners' tasks and threads (the control thread is already
                // joined, the valves vented).
                inputs.request_stop();
                Err(e)
            }
        }
    }

    /// The steps that start something: the session and its liveliness token, the
    /// listeners, the control thread and the courier thread. If the courier cannot start,
    /// the control thread is stopped (venting) and joined before the error returns.
    async fn start_threads(
        backend: Backend,
        journal: Journal,
        cfg: BridgeConfig,
        zenoh: &ZenohArgs,
        drain: Duration,
        watch: &Arc<ThreadWatch>,
        mdp: RobotMdp,
    ) -> anyhow::Result<Running> {
        let inputs = watch.inputs();
        let keys = FleetKeys::new(&zenoh.fleet)?;
        let env_hash = mdp.spec.fingerprint();
        let sizes = *mdp.spec.ram.spec();
        let hardware_name = backend.hardware.name();
        let speedup = match &cfg.hardware {
            HardwareConfig::Virtual(v) => v.speedup,
            HardwareConfig::Rpi(_) => 1.0,
        };
        startup_step("session")?;
        let session = zenoh.open().await.map_err(anyhow::Error::from_boxed)?;
        let token = claim_id(&session, &keys, Role::Robot, &cfg.id, ID_CLAIM_GRACE).await?;
        let gate = PolicyGate {
            fleet: zenoh.fleet.clone(),
            env_hash,
            n_states: sizes.n_states,
            n_actions: sizes.n_actions,
        };
        startup_step("listen")?;
        let listeners = listen(&session, &keys, &cfg, gate, inputs, watch).await?;

        let limits = SafetyLimits {
            policy_max_age: Duration::from_secs_f64(cfg.policy_max_age_s),
            pose_timeout: Duration::from_secs_f64(cfg.pose_timeout_s),
        };
        let params = ControlParams {
            mdp,
            period_s: cfg.period_s(),
            wall_period: Duration::from_secs_f64(cfg.period_s() / speedup),
            max_duty: cfg.max_duty,
            limits,
            pose_from_hardware: cfg.pose == PoseSourceKind::Hardware,
            wall_margin_m: cfg.wall_margin_m,
        };
        let stats_key = keys.stats(Role::Robot, &cfg.id)?;
        startup_step("control")?;
        let (fin_tx, fin_rx) = mpsc::channel::<Finished>();
        let controller = Controller::new(backend.hardware, params, inputs.clone(), fin_tx);
        let status = controller.status();
        let guard = watch.guard("control");
        let priority = cfg.control_priority;
        let control = std::thread::Builder::new()
            .name("control".into())
            .spawn(move || {
                let _guard = guard;
                if let Some(p) = priority {
                    match make_current_thread_realtime(p) {
                        Ok(()) => tracing::info!(priority = p, "control thread: SCHED_FIFO"),
                        Err(e) => tracing::error!(
                            "control thread: SCHED_FIFO priority {p} refused ({e}): running at \
                             normal priority (allow it with LimitRTPRIO={p})"
                        ),
                    }
                }
                controller.run()
            })?;
        let courier = Courier {
            journal,
            stamp: BatchStamp {
                fleet: zenoh.fleet.clone(),
                env_hash,
                source: Source::Real,
                worker_id: cfg.id.clone(),
                run_id: keyexprs::new_run_id(),
            },
            keys,
            fin_rx,
            stats_key,
            session: session.clone(),
            inputs: inputs.clone(),
            status: status.clone(),
            learners: listeners.learners,
            hardware: hardware_name,
            cfg,
            drain,
        };
        let guard = watch.guard("courier");
        let courier = startup_step("courier").and_then(|()| {
            Ok(std::thread::Builder::new()
                .name("courier".into())
                .spawn(move || {
                    let _guard = guard;
                    courier.run()
                })?)
        });
        let courier = match courier {
            Ok(c) => c,
            Err(e) => {
                inputs.request_stop();
                if control.join().is_err() {
                    tracing::error!("the control thread panicked while stopping");
                }
                return Err(e);
            }
        };
        Ok(Running {
            status,
            control,
            courier,
            session,
            subscribers: listeners.subscribers,
            token,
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
    #[cfg(feature = "virtual")]
    pub fn probe(&self) -> Option<&Arc<ValveProbe>> {
        self.probe.as_ref()
    }

    /// Runs until SIGINT, SIGTERM or `duration` (seconds), then [`Bridge::shutdown`]. If a
    /// bridge thread ends before that (an error such as the journal's ENOSPC, or a panic;
    /// its guard, in the supervision module), the loop has already vented: the bridge shuts down and the
    /// error names the thread, so that the process exits non-zero.
    pub async fn run(self, duration: Option<f64>) -> anyhow::Result<BridgeSummary> {
        systemd::ready();
        let watch = self.watch.clone();
        let ended = tokio::select! {
            () = wait_for_stop(duration) => None,
            name = watch.first_end() => Some(name),
        };
        let Some(thread) = ended else {
            return self.shutdown().await;
        };
        tracing::error!(
            thread,
            "a bridge thread ended before a stop: vented, exiting"
        );
        let err = match self.shutdown().await {
            Ok(_) => anyhow::anyhow!("it returned"),
            Err(e) => e,
        };
        Err(err.context(format!("the {thread} thread ended before a stop")))
    }

    /// Stops the loop (venting), drains the courier for the configured time, closes. Both
    /// threads are joined and the session closed whatever either thread did; the first
    /// failure is returned.
    pub async fn shutdown(mut self) -> anyhow::Result<BridgeSummary> {
        systemd::stopping();
        self.inputs.request_stop();
        let control = match self.control.take() {
            Some(c) => c
                .join()
                .map_err(|_| anyhow::anyhow!("control thread panicked")),
            None => Ok(()),
        };
        let courier = match self.courier.take() {
            Some(c) => tokio::task::spawn_blocking(move || c.join())
                .await?
                .map_err(|_| anyhow::anyhow!("courier thread panicked"))
                .and_then(|r| r),
            None => Err(anyhow::anyhow!("courier already stopped")),
        };
        self.session
            .close()
            .await
            .map_err(anyhow::Error::from_boxed)?;
        control?;
        courier
    }
}
