//! The bridge process: opens the session, the journal and the hardware, starts the control
//! thread ([`crate::control`]), the input listeners ([`crate::inputs`]) and the courier
//! thread ([`crate::courier`]), and shuts them down in order.

use crate::config::{BridgeConfig, HardwareConfig, PoseSourceKind, RpiConfig, VirtualConfig};
use crate::control::{ControlParams, ControlStatus, Controller, Finished};
use crate::courier::Courier;
use crate::hardware::Hardware;
#[cfg(feature = "virtual")]
use crate::hardware::ValveProbe;
use crate::inputs::{listen, Inputs};
use crate::journal::Journal;
use crate::latch::EStopLatch;
use crate::mdp::RobotMdp;
use crate::safety::SafetyLimits;
use anyhow::Context;
use keyexprs::runtime::ZenohArgs;
use keyexprs::BridgeStats;
use keyexprs::{BatchStamp, FleetKeys, PolicyGate, Role, Source};
use serde::Serialize;
use std::sync::atomic::Ordering;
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

/// A running bridge.
pub struct Bridge {
    inputs: Arc<Inputs>,
    status: Arc<Mutex<ControlStatus>>,
    #[cfg(feature = "virtual")]
    probe: Option<Arc<ValveProbe>>,
    control: Option<JoinHandle<()>>,
    courier: Option<JoinHandle<anyhow::Result<BridgeSummary>>>,
    session: Session,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    _token: zenoh::liveliness::LivelinessToken,
}

/// The hardware backend and, for the virtual robot, its valve probe.
struct Backend {
    hardware: Box<dyn Hardware>,
    #[cfg(feature = "virtual")]
    probe: Option<Arc<ValveProbe>>,
}

fn make_hardware(cfg: &BridgeConfig) -> anyhow::Result<Backend> {
    match &cfg.hardware {
        HardwareConfig::Virtual(v) => virtual_robot(v, cfg),
        HardwareConfig::Rpi(r) => rpi_robot(r, cfg),
    }
}

/// The virtual robot on the physics of the bridge's sim config (its reality gap applied).
#[cfg(feature = "virtual")]
fn virtual_robot(v: &VirtualConfig, cfg: &BridgeConfig) -> anyhow::Result<Backend> {
    let sim = sim::config::SimConfig::load_or_default(cfg.sim_config.as_deref())?;
    let robot = crate::hardware::VirtualRobot::new(&sim, &v.gap, v.seed)?;
    let probe = robot.probe();
    Ok(Backend {
        hardware: Box::new(robot),
        probe: Some(probe),
    })
}

#[cfg(not(feature = "virtual"))]
fn virtual_robot(_: &VirtualConfig, _: &BridgeConfig) -> anyhow::Result<Backend> {
    anyhow::bail!(
        "this robot-bridge was built without the `virtual` feature: rebuild with --features virtual"
    )
}

#[cfg(feature = "rpi")]
fn rpi_robot(r: &RpiConfig, cfg: &BridgeConfig) -> anyhow::Result<Backend> {
    Ok(Backend {
        hardware: Box::new(crate::hardware::RpiRobot::new(
            r,
            cfg.control_hz,
            cfg.max_duty,
        )?),
        #[cfg(feature = "virtual")]
        probe: None,
    })
}

#[cfg(not(feature = "rpi"))]
fn rpi_robot(_: &RpiConfig, _: &BridgeConfig) -> anyhow::Result<Backend> {
    anyhow::bail!(
        "this robot-bridge was built without the `rpi` feature: rebuild with --features rpi"
    )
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
        let mdp = RobotMdp::load(cfg.sim_config.as_deref())?;
        let env_hash = mdp.spec.fingerprint();
        let sizes = *mdp.spec.ram.spec();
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
            upgraded = journal.counters.upgraded_batches,
            bytes = journal.bytes(),
            "journal open"
        );
        let backend = make_hardware(&cfg)?;
        let hardware_name = backend.hardware.name();
        let speedup = match &cfg.hardware {
            HardwareConfig::Virtual(v) => v.speedup,
            HardwareConfig::Rpi(_) => 1.0,
        };
        let inputs = Arc::new(Inputs::with_latch(EStopLatch::new(cfg.estop_latch_path())));

        let session = zenoh.open().await.map_err(anyhow::Error::from_boxed)?;
        let token = session
            .liveliness()
            .declare_token(keys.alive(Role::Robot, &cfg.id)?)
            .await
            .map_err(anyhow::Error::from_boxed)?;
        let gate = PolicyGate {
            fleet: zenoh.fleet.clone(),
            env_hash,
            n_states: sizes.n_states,
            n_actions: sizes.n_actions,
        };
        let listeners = listen(&session, &keys, &cfg, gate, &inputs).await?;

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
        let (fin_tx, fin_rx) = mpsc::channel::<Finished>();
        let controller = Controller::new(backend.hardware, params, inputs.clone(), fin_tx);
        let status = controller.status();
        let control = std::thread::Builder::new()
            .name("control".into())
            .spawn(move || controller.run())?;
        let courier = Courier {
            journal,
            stamp: BatchStamp {
                fleet: zenoh.fleet.clone(),
                env_hash,
                source: Source::Real,
                worker_id: cfg.id.clone(),
                run_id: keyexprs::new_run_id(),
            },
            keys: keys.clone(),
            fin_rx,
            stats_key: keys.stats(Role::Robot, &cfg.id)?,
            session: session.clone(),
            inputs: inputs.clone(),
            status: status.clone(),
            learners: listeners.learners,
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
            #[cfg(feature = "virtual")]
            probe: backend.probe,
            control: Some(control),
            courier: Some(courier),
            session,
            _subscribers: listeners.subscribers,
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
    #[cfg(feature = "virtual")]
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
