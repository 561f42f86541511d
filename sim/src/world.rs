//! Many snakes in one Rapier world, each on its own terrain layout, none touching another.
//!
//! **Isolation.** The segments carry no colliders (their mass and inertia are set directly),
//! so no contact can ever form between snakes, nor within one: this is collision-group
//! filtering taken to its limit (every pair filtered), and it costs no broad phase at all.
//! Snake-terrain interaction is the force model of [`crate::friction`] and the arena walls of
//! [`Terrain::wall_force`]. Every snake is its own island of bodies and joints, so the cost of
//! a step is linear in the number of snakes, and one snake's trajectory does not depend on
//! who else is in the world (tested bit for bit).
//!
//! **Threads.** Worlds are independent: [`step_worlds`] runs a slice of them on a fixed number
//! of threads with a fixed assignment (world `w` on thread `w % threads`), so results do not
//! depend on scheduling.

use crate::config::SimConfig;
use crate::snake::{Drive, Snake};
use crate::terrain::Terrain;
use agents::envs::snake::Pose2;
use rapier2d::prelude::*;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Where the time of [`SnakeWorld::step_profiled`] went, summed over steps.
#[derive(Debug, Clone, Copy, Default)]
pub struct StepProfile {
    /// Steps profiled.
    pub steps: u64,
    /// Valve/pressure dynamics, joint targets, friction and wall forces (this crate).
    pub actuation_and_forces: Duration,
    /// The whole `PhysicsWorld::step`.
    pub rapier_step: Duration,
    /// Rapier: constraint resolution and integration.
    pub rapier_solver: Duration,
    /// Rapier: islands and solver-graph maintenance.
    pub rapier_islands: Duration,
    /// Rapier: body updates and propagation of user changes.
    pub rapier_update: Duration,
    /// Rapier: broad and narrow phase (empty: the snakes have no colliders).
    pub rapier_collision: Duration,
}

/// A Rapier world holding several independent snakes.
pub struct SnakeWorld {
    cfg: SimConfig,
    physics: PhysicsWorld,
    snakes: Vec<Snake>,
    terrains: Vec<Arc<Terrain>>,
    time: f64,
}

impl SnakeWorld {
    /// An empty world with the config's time step and solver iterations. Gravity is applied
    /// by the surface model (it loads the wheels and acts in the plane only on slopes).
    pub fn new(cfg: &SimConfig) -> Self {
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vector::ZERO;
        physics.integration_parameters.dt = cfg.dt_s as f32;
        physics.integration_parameters.num_solver_iterations = cfg.solver_iterations;
        // Rapier times its stages by default; only [`SnakeWorld::step_profiled`] wants that.
        physics.physics_pipeline.counters.disable();
        SnakeWorld {
            cfg: cfg.clone(),
            physics,
            snakes: Vec::new(),
            terrains: Vec::new(),
            time: 0.0,
        }
    }

    /// Adds a snake at rest on `terrain`, straight and centred on `pose`; returns its index.
    pub fn add_snake(&mut self, terrain: Arc<Terrain>, pose: Pose2) -> usize {
        let snake = Snake::spawn(&mut self.physics, &self.cfg, pose);
        self.snakes.push(snake);
        self.terrains.push(terrain);
        self.snakes.len() - 1
    }

    /// Advances every snake by one time step.
    pub fn step(&mut self) {
        self.actuate();
        self.physics.step();
        self.time += self.cfg.dt_s;
    }

    /// [`SnakeWorld::step`], adding where the time went to `profile`.
    pub fn step_profiled(&mut self, profile: &mut StepProfile) {
        let t0 = Instant::now();
        self.actuate();
        let t1 = Instant::now();
        self.physics.physics_pipeline.counters.enable();
        self.physics.step();
        self.physics.physics_pipeline.counters.disable();
        let t2 = Instant::now();
        let c = &self.physics.physics_pipeline.counters;
        profile.actuation_and_forces += t1 - t0;
        profile.rapier_step += t2 - t1;
        profile.rapier_solver += c.stages.solver_time.time();
        profile.rapier_islands += c.stages.island_construction_time.time()
            + c.stages.island_constraints_collection_time.time();
        profile.rapier_update += c.stages.update_time.time() + c.stages.user_changes.time();
        profile.rapier_collision += c.stages.collision_detection_time.time();
        profile.steps += 1;
        self.time += self.cfg.dt_s;
    }

    /// Actuators, joint targets and surface forces of every snake for the coming step.
    fn actuate(&mut self) {
        for (snake, terrain) in self.snakes.iter_mut().zip(&self.terrains) {
            snake.pre_step(&mut self.physics, terrain, &self.cfg);
        }
    }

    /// Advances every snake by `n` time steps.
    pub fn run(&mut self, n: usize) {
        for _ in 0..n {
            self.step();
        }
    }

    /// Starts a new drive for snake `i`.
    pub fn set_drive(&mut self, i: usize, drive: Drive) {
        self.snakes[i].set_drive(drive);
    }

    /// Runs one motion primitive on each snake of `primitives` (`(snake, action)`, actions
    /// of the config's set): the settle into its opening shape for `mdp.primitives.settle_s`
    /// ([`Drive::Settle`]), then the hold for `duration_s` ([`Drive::Gait`]). Returns each
    /// listed snake's pose at the start of its hold, which its relocation is measured from;
    /// its wall flag covers the hold. Snakes not listed keep their drives.
    pub fn run_primitives(&mut self, primitives: &[(usize, usize)]) -> Vec<Pose2> {
        let prims = &self.cfg.mdp.primitives;
        let drives: Vec<(usize, Drive, Drive)> = primitives
            .iter()
            .map(|&(k, a)| {
                let (gait, primitive) = (prims.gait, prims.primitives[a]);
                let settle = Drive::Settle { gait, primitive };
                (k, settle, Drive::Gait { gait, primitive })
            })
            .collect();
        let (settle, hold) = (self.cfg.steps_per_settle(), self.cfg.steps_per_primitive());
        if settle > 0 {
            for &(k, opening, _) in &drives {
                self.snakes[k].set_drive(opening);
            }
            self.run(settle);
        }
        let mut starts = Vec::with_capacity(drives.len());
        for &(k, _, gait) in &drives {
            self.snakes[k].set_drive(gait);
            starts.push(self.snakes[k].pose(&self.physics));
        }
        self.run(hold);
        starts
    }

    /// Puts snake `i` back at rest, straight, at `pose`.
    pub fn reset_snake(&mut self, i: usize, pose: Pose2) {
        self.snakes[i].reset(&mut self.physics, pose);
    }

    /// Snake `i`.
    pub fn snake(&self, i: usize) -> &Snake {
        &self.snakes[i]
    }

    /// The terrain of snake `i`.
    pub fn terrain(&self, i: usize) -> &Arc<Terrain> {
        &self.terrains[i]
    }

    /// Number of snakes.
    pub fn len(&self) -> usize {
        self.snakes.len()
    }

    /// Whether the world has no snake.
    pub fn is_empty(&self) -> bool {
        self.snakes.is_empty()
    }

    /// The Rapier world (for observables).
    pub fn physics(&self) -> &PhysicsWorld {
        &self.physics
    }

    /// The Rapier world, mutable (for profiling counters).
    pub fn physics_mut(&mut self) -> &mut PhysicsWorld {
        &mut self.physics
    }

    /// Simulated time since creation, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }
}

/// Runs `f` on every item (worlds, or whole `MultiSnakeMdp`es) on `threads` threads, item `w`
/// always on thread `w % threads`.
pub fn for_each_world<T, F>(items: &mut [T], threads: usize, f: F)
where
    T: Send,
    F: Fn(&mut T) + Sync,
{
    let threads = threads.clamp(1, items.len().max(1));
    if threads == 1 {
        items.iter_mut().for_each(&f);
        return;
    }
    let mut lanes: Vec<Vec<&mut T>> = (0..threads).map(|_| Vec::new()).collect();
    for (w, item) in items.iter_mut().enumerate() {
        lanes[w % threads].push(item);
    }
    std::thread::scope(|scope| {
        for lane in lanes {
            let f = &f;
            scope.spawn(move || lane.into_iter().for_each(f));
        }
    });
}

/// Runs `f` on every job on `threads` threads, each thread taking the next job when it
/// finishes one (for jobs of unequal length, such as whole learning runs), and returns the
/// results in job order.
pub fn map_jobs<J, R, F>(jobs: &[J], threads: usize, f: F) -> Vec<R>
where
    J: Sync,
    R: Send,
    F: Fn(&J) -> R + Sync,
{
    let next = std::sync::atomic::AtomicUsize::new(0);
    let done = std::sync::Mutex::new(Vec::with_capacity(jobs.len()));
    std::thread::scope(|scope| {
        for _ in 0..threads.clamp(1, jobs.len().max(1)) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(job) = jobs.get(i) else {
                    break;
                };
                let r = f(job);
                done.lock().unwrap_or_else(|e| e.into_inner()).push((i, r));
            });
        }
    });
    let mut done = done.into_inner().unwrap_or_else(|e| e.into_inner());
    done.sort_by_key(|(i, _)| *i);
    done.into_iter().map(|(_, r)| r).collect()
}

/// Advances every world by `n` steps on `threads` threads (see [`for_each_world`]).
pub fn step_worlds(worlds: &mut [SnakeWorld], threads: usize, n: usize) {
    for_each_world(worlds, threads, |w| w.run(n));
}
