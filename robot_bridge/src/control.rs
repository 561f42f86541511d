//! The 60 Hz control loop (its own thread; it never touches the disk or the network).
//!
//! Every tick: take the pose (from the virtual hardware, or the latest `pose/<id>` sample),
//! assess safety ([`crate::safety`]), then either vent (any state but `Acting`, cutting a
//! running primitive short) or drive the valves with Eq. 1 of the running primitive at
//! `t = tick * period`. At a primitive boundary the state is the discretised pose and the
//! action the latest policy's for it; the primitive's amplitude is capped at `max_duty`,
//! so `|mu_i| <= A <= max_duty` on every valve. When the primitive's hold ends, the
//! observed outcome `zeta(s, s')` (the sim MDP's discretisation) and the reward make the
//! finished transition, handed to the courier to journal and publish, tagged `real`.
//!
//! Timing: ticks run on absolute deadlines `start + k * period`; a tick more than one period
//! late skips the missed ticks (counted as overruns). An e-stop rings the
//! [`crate::inputs::Doorbell`], which wakes the loop between ticks to vent at once instead
//! of at the next deadline.

use crate::hardware::{Actuation, Hardware};
use crate::inputs::Inputs;
use crate::jitter::Jitter;
use crate::mdp::{Pose2, RobotMdp};
use crate::safety::{assess, SafetyInputs, SafetyLimits, SafetyTracker};
use crate::systemd::Watchdog;
use agents::envs::snake::{MotionPrimitive, N_LINKS};
use agents::model::{ActionId, StateId, Transition};
use keyexprs::{JitterStats, SafetyState};
use std::sync::atomic::Ordering;
use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Ticks between recomputations of the jitter percentiles (a sort of the window).
const JITTER_EVERY: u64 = 30;

/// A finished primitive, for the courier.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Finished {
    pub transition: Transition,
    /// The version of the policy that chose its action.
    pub policy_version: u64,
    /// Whether it entered a goal.
    pub done: bool,
}

/// What the loop reports (read by the stats publisher).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlStatus {
    /// The safety state and its counters.
    pub safety: SafetyTracker,
    /// Primitives cut short.
    pub aborted_primitives: u64,
    /// Transitions finished.
    pub transitions: u64,
    /// Episodes ended at a goal.
    pub episodes: u64,
    /// The largest |duty| commanded.
    pub max_duty_commanded: f64,
    pub jitter: JitterStats,
    /// The policy version acted on.
    pub policy_version: u64,
    /// Age of the held policy, since the learner issued it ([`crate::inputs::HeldPolicy::age`]).
    pub policy_age: Option<Duration>,
    /// Age of the last pose.
    pub pose_age: Option<Duration>,
    /// Latest curvature readings, 1/m.
    pub curvature: [f64; N_LINKS],
    /// When the valves were last vented by an e-stop (for latency measurements).
    pub estop_vented_at: Option<Instant>,
}

/// The loop's fixed parameters.
#[derive(Debug, Clone)]
pub struct ControlParams {
    /// The MDP the loop acts in (the learner's).
    pub mdp: RobotMdp,
    /// Simulated control period, s (1 / control_hz).
    pub period_s: f64,
    /// Wall-clock period (the simulated one divided by the virtual speed-up).
    pub wall_period: Duration,
    /// The cap on |duty| of every valve.
    pub max_duty: f64,
    pub limits: SafetyLimits,
    /// Whether the hardware gives the pose.
    pub pose_from_hardware: bool,
    /// Closer than this to the arena's edge (m) the body counts as touching the wall.
    pub wall_margin_m: f64,
}

/// The primitive being held.
#[derive(Debug, Clone, Copy)]
struct Running {
    state: StateId,
    action: ActionId,
    /// The pose the primitive's hold began at (after its settle): the relocation's origin.
    start: Pose2,
    /// Whether the pose came within the wall margin during the hold.
    near_wall: bool,
    primitive: MotionPrimitive,
    policy_version: u64,
    tick: u64,
}

/// The control loop.
pub struct Controller {
    hw: Box<dyn Hardware>,
    p: ControlParams,
    inputs: Arc<Inputs>,
    status: Arc<Mutex<ControlStatus>>,
    out: Sender<Finished>,
    jitter: Jitter,
    safety: SafetyTracker,
    running: Option<Running>,
    ticks_per_primitive: u64,
    /// Control periods of the settle before each primitive (`mdp.primitives.settle_s`).
    settle_ticks: u64,
    awaiting_reset: bool,
    hardware_fault: bool,
    aborted: u64,
    transitions: u64,
    episodes: u64,
    max_duty: f64,
    curvature: [f64; N_LINKS],
    estop_vented_at: Option<Instant>,
    vented: bool,
    ticks: u64,
    watchdog: Watchdog,
}

/// However the loop ends, a panic among them, the valves are left vented.
impl Drop for Controller {
    fn drop(&mut self) {
        if !self.vented {
            if let Err(e) = self.hw.vent() {
                tracing::error!("venting as the control thread ends failed: {e}");
            }
        }
    }
}

impl Controller {
    /// A loop over `hw`; finished transitions go to `out`.
    pub fn new(
        hw: Box<dyn Hardware>,
        p: ControlParams,
        inputs: Arc<Inputs>,
        out: Sender<Finished>,
    ) -> Self {
        let ticks_per_primitive =
            (p.mdp.primitives.duration_s / p.period_s).round().max(1.0) as u64;
        let settle_ticks = (p.mdp.primitives.settle_s / p.period_s).round() as u64;
        let jitter = Jitter::new(p.wall_period);
        Controller {
            hw,
            inputs,
            status: Arc::new(Mutex::new(ControlStatus {
                safety: SafetyTracker::default(),
                aborted_primitives: 0,
                transitions: 0,
                episodes: 0,
                max_duty_commanded: 0.0,
                jitter: jitter.stats(),
                policy_version: 0,
                policy_age: None,
                pose_age: None,
                curvature: [0.0; N_LINKS],
                estop_vented_at: None,
            })),
            out,
            jitter,
            safety: SafetyTracker::default(),
            running: None,
            ticks_per_primitive,
            settle_ticks,
            awaiting_reset: false,
            hardware_fault: false,
            aborted: 0,
            transitions: 0,
            episodes: 0,
            max_duty: 0.0,
            curvature: [0.0; N_LINKS],
            estop_vented_at: None,
            vented: false,
            ticks: 0,
            watchdog: Watchdog::from_env(),
            p,
        }
    }

    /// The status the loop publishes.
    pub fn status(&self) -> Arc<Mutex<ControlStatus>> {
        self.status.clone()
    }

    /// Runs until `inputs.stop`, then vents.
    pub fn run(mut self) {
        let period = self.p.wall_period;
        let mut next = Instant::now();
        let mut last_tick: Option<Instant> = None;
        'run: loop {
            loop {
                if self.inputs.stop.load(Ordering::Acquire) {
                    break 'run;
                }
                if Instant::now() >= next {
                    break;
                }
                if self.inputs.doorbell.wait_until(next) {
                    self.urgent();
                }
            }
            let now = Instant::now();
            if let Some(prev) = last_tick {
                self.jitter.record(now - prev);
            }
            last_tick = Some(now);
            next += period;
            if now > next {
                let behind = (now - next).as_secs_f64() / period.as_secs_f64();
                self.jitter.overrun(behind.ceil() as u64);
                next = now + period;
            }
            self.tick(now);
            self.watchdog.feed(now);
            if !self.safety.state.is_estop() {
                if let Err(e) = self.hw.heartbeat() {
                    tracing::error!("{e}");
                    self.hardware_fault = true;
                }
            }
            self.ticks += 1;
            self.publish_status(now);
        }
        if let Err(e) = self.hw.vent() {
            tracing::error!("venting at shutdown failed: {e}");
        }
        self.vented = true;
        self.safety.enter(SafetyState::Stopped);
        self.publish_status(Instant::now());
    }

    /// Between ticks: an e-stop vents at once.
    fn urgent(&mut self) {
        if let Some(state) = self.inputs.estop_state() {
            self.stop_now();
            self.estop_vented_at = Some(Instant::now());
            self.safety.enter(state);
            self.publish_status(Instant::now());
        }
    }

    /// Vents and cuts the running primitive short.
    fn stop_now(&mut self) {
        if self.running.take().is_some() {
            self.aborted += 1;
        }
        if !self.vented {
            if let Err(e) = self.hw.vent() {
                tracing::error!("venting failed: {e}");
                self.hardware_fault = true;
            }
            self.vented = true;
        }
    }

    fn tick(&mut self, now: Instant) {
        if self.p.pose_from_hardware {
            if let Some(pose) = self.hw.pose() {
                self.inputs.set_pose(pose);
            }
        }
        let pose = self.inputs.latest_pose();
        let policy = self.inputs.held_policy();
        if self.awaiting_reset {
            if let Some((pose, _)) = pose {
                let s = self.discretise(pose);
                self.awaiting_reset = self.p.mdp.spec.task.terminal[s as usize];
            }
        }
        let inputs = SafetyInputs {
            estop_remote: self.inputs.estop_remote.load(Ordering::Acquire),
            estop_local: self.inputs.estop_local(),
            estop_latched: self.inputs.estop_latched.load(Ordering::Acquire),
            hardware_fault: self.hardware_fault,
            pose_age: pose.map(|(_, t)| now.saturating_duration_since(t)),
            policy_age: policy.as_ref().map(|h| h.age(now)),
            journal_full: self.inputs.journal_full.load(Ordering::Acquire),
            awaiting_reset: self.awaiting_reset,
        };
        let state = assess(&inputs, &self.p.limits);
        let changed = self.safety.enter(state);
        match self.hw.curvature() {
            Ok(k) => self.curvature = k,
            Err(e) => {
                tracing::error!("{e}");
                self.hardware_fault = true;
            }
        }
        let (Some((pose, _)), Some(held), SafetyState::Acting) = (pose, policy, state) else {
            self.stop_now();
            if changed && state.is_estop() {
                self.estop_vented_at = Some(Instant::now());
            }
            // The virtual robot's physics goes on while vented.
            if let Err(e) = self.hw.actuate(&Actuation::Vent, self.p.period_s) {
                tracing::error!("{e}");
                self.hardware_fault = true;
            }
            return;
        };
        let run = match self.running {
            Some(r) => r,
            None => {
                let s = self.discretise(pose);
                let a = held.policy.actions[s as usize];
                let prim = self.p.mdp.primitives.primitives[a as usize];
                Running {
                    state: s,
                    action: a,
                    start: pose,
                    near_wall: false,
                    primitive: MotionPrimitive::new(
                        prim.amplitude.min(self.p.max_duty),
                        prim.offset,
                    ),
                    policy_version: held.policy.version,
                    tick: 0,
                }
            }
        };
        let gait = self.p.mdp.primitives.gait;
        let (act, run) = match run.tick.checked_sub(self.settle_ticks) {
            None => (
                Actuation::Settle {
                    gait,
                    primitive: run.primitive,
                },
                run,
            ),
            Some(held) => (
                Actuation::Gait {
                    gait,
                    primitive: run.primitive,
                    t: held as f64 * self.p.period_s,
                },
                // The hold starts here: the relocation is measured from this pose.
                if held == 0 {
                    Running {
                        start: pose,
                        near_wall: false,
                        ..run
                    }
                } else {
                    run
                },
            ),
        };
        self.max_duty = self.max_duty.max(act.peak_duty());
        if let Err(e) = self.hw.actuate(&act, self.p.period_s) {
            tracing::error!("{e}");
            self.hardware_fault = true;
            return;
        }
        self.vented = false;
        if keyexprs::fault_armed!("control_panic") {
            panic!("the control thread panics while the valves are driven (fault switch)");
        }
        let run = Running {
            tick: run.tick + 1,
            near_wall: run.near_wall || self.near_wall(pose),
            ..run
        };
        if run.tick < self.settle_ticks + self.ticks_per_primitive {
            self.running = Some(run);
            return;
        }
        self.running = None;
        // The pose after the hold: from the hardware now, or the latest external sample.
        let after = if self.p.pose_from_hardware {
            self.hw.pose().unwrap_or(pose)
        } else {
            pose
        };
        self.finish(run, after);
    }

    fn finish(&mut self, run: Running, after: Pose2) {
        let next = self.discretise(after);
        let near_wall = run.near_wall || self.near_wall(after);
        let mdp = &self.p.mdp;
        let displacement =
            mdp.on_cell
                .displacement((mdp.grid, mdp.cell_m), run.start, after, near_wall);
        let (outcome, _saturated) =
            self.p
                .mdp
                .grid
                .observe(run.state, next, displacement.turn_rad as f64);
        let done = self.p.mdp.spec.task.terminal[next as usize];
        let transition = Transition {
            state: run.state,
            action: run.action,
            outcome,
            reward: self.p.mdp.spec.task.reward(next as usize) as f32,
            displacement: Some(displacement),
        };
        self.transitions += 1;
        if self
            .out
            .send(Finished {
                transition,
                policy_version: run.policy_version,
                done,
            })
            .is_err()
        {
            tracing::error!("the courier is gone: stopping");
            self.inputs.stop.store(true, Ordering::Release);
        }
        if done {
            self.episodes += 1;
            if self.hw.reset_episode() {
                if let Some(p) = self.hw.pose() {
                    self.inputs.set_pose(p);
                }
            } else {
                self.awaiting_reset = true;
            }
        }
    }

    fn discretise(&self, pose: Pose2) -> StateId {
        self.p.mdp.discretise(pose)
    }

    /// Whether `pose` is within the wall margin of the arena's edge.
    fn near_wall(&self, pose: Pose2) -> bool {
        self.p.mdp.grid.wall_clearance(self.p.mdp.cell_m, pose) < self.p.wall_margin_m
    }

    fn publish_status(&self, now: Instant) {
        let policy = self.inputs.held_policy();
        let pose = self.inputs.latest_pose();
        let mut s = self.status.lock().unwrap_or_else(|e| e.into_inner());
        *s = ControlStatus {
            safety: self.safety,
            aborted_primitives: self.aborted,
            transitions: self.transitions,
            episodes: self.episodes,
            max_duty_commanded: self.max_duty,
            jitter: if self.ticks.is_multiple_of(JITTER_EVERY)
                || self.safety.state == SafetyState::Stopped
            {
                self.jitter.stats()
            } else {
                s.jitter
            },
            policy_version: policy.as_ref().map_or(0, |h| h.policy.version),
            policy_age: policy.map(|h| h.age(now)),
            pose_age: pose.map(|(_, t)| now.saturating_duration_since(t)),
            curvature: self.curvature,
            estop_vented_at: self.estop_vented_at,
        };
    }
}
