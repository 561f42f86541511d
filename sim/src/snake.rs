//! One four-link soft snake in a Rapier world: the body, its actuation and its observables.
//!
//! **Body.** Each soft link of length `L` is `n` rigid segments of length `h = L/n` joined by
//! revolute impulse joints (the centre line cannot stretch: the joints are bilateral). The
//! chain runs tail (segment 0, link 0) to head (the last segment, link 3): Eq. 1's wave
//! `sin(2 pi omega t + alpha i)` travels from link 3 toward link 0 when `alpha > 0`, and with
//! anisotropic friction a snake moves against its wave, so link 3 leads.
//!
//! **Bending.** The joint at arc length `s` from the tail is a spring (a position motor,
//! solved implicitly by Rapier) toward the rest angle `h * kappa(s)`: the discretised
//! constant-curvature arc of the link around it (the mean of both links' curvatures at a
//! link boundary). In gait mode `kappa_i = p_i * max_bend / L` with `p_i` the normalised
//! chamber pressure difference of link `i`:
//!
//! ```text
//! mu_i  = Eq. 1 duty cycle, sampled by the PWM at 60 Hz (zero-order hold)
//! p_i  <- p_i + (mu_i - p_i) (1 - exp(-dt / tau))        (tau dp/dt = mu - p, exact step)
//! ```
//!
//! In validation mode the rest curvature is a prescribed travelling wave (see [`Drive`]).
//! The joints exchange equal and opposite impulses, so the actuation cannot move the centre
//! of mass; only the surface forces of [`crate::friction`] can.

use crate::config::SimConfig;
use crate::friction::{surface_force, Element};
use crate::terrain::Terrain;
use agents::envs::snake::{duty_cycles, GaitParams, MotionPrimitive, Pose2, N_LINKS};
use rapier2d::prelude::*;
use std::f64::consts::TAU;

/// A prescribed curvature wave `kappa(s, t) = kappa0 sin(2 pi (s / lambda + f t))`, `s` the arc
/// length from the tail: it travels tailward at `lambda f`, so the snake should move headward.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvatureWave {
    /// Amplitude `kappa0`, 1/m.
    pub amplitude_per_m: f64,
    /// Wavelength `lambda`, m.
    pub wavelength_m: f64,
    /// Frequency `f`, Hz.
    pub frequency_hz: f64,
}

impl CurvatureWave {
    /// `kappa(s, t)`, 1/m.
    pub fn curvature(&self, s: f64, t: f64) -> f64 {
        self.amplitude_per_m * (TAU * (s / self.wavelength_m + self.frequency_hz * t)).sin()
    }
}

/// What drives the joints.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// The robot's actuation: Eq. 1 duty cycles through PWM and first-order chambers.
    Gait {
        /// Frequency and phase delay.
        gait: GaitParams,
        /// Amplitude and offset.
        primitive: MotionPrimitive,
    },
    /// A primitive's opening shape: the valves held at Eq. 1's duty cycles at `t = 0`
    /// through the same PWM and chambers, so the pressures settle on the primitive's first
    /// values (`mdp.primitives.settle_s`).
    Settle {
        /// Frequency and phase delay.
        gait: GaitParams,
        /// Amplitude and offset.
        primitive: MotionPrimitive,
    },
    /// Validation mode: joints driven straight to a prescribed curvature wave, bypassing
    /// the valves, with joint springs `stiffness_gain` times stiffer than the soft links.
    Wave {
        /// The wave.
        wave: CurvatureWave,
        /// Stiffness multiplier over the configured joint stiffness.
        stiffness_gain: f64,
    },
}

/// One snake: its bodies and joints in the shared world, and its actuator state.
#[derive(Debug, Clone)]
pub struct Snake {
    segments: Vec<RigidBodyHandle>,
    joints: Vec<ImpulseJointHandle>,
    seg_len: f64,
    seg_mass: f64,
    segments_per_link: usize,
    pressure: [f64; N_LINKS],
    held_duty: [f64; N_LINKS],
    next_pwm_sample: f64,
    drive: Drive,
    drive_time: f64,
    /// Per segment: the velocity and the external force of the previous step (to measure
    /// the joints' acceleration for the friction predictor).
    last_velocity: Vec<[f64; 2]>,
    last_force: Vec<[f64; 2]>,
    /// Whether a wall has pushed any segment since the drive began.
    touched_wall: bool,
}

impl Snake {
    /// Inserts a straight snake centred on `pose`, at rest, with its valves closed.
    pub fn spawn(world: &mut PhysicsWorld, cfg: &SimConfig, pose: Pose2) -> Self {
        let b = &cfg.body;
        let n_seg = N_LINKS * b.segments_per_link;
        let seg_len = b.link_length_m / b.segments_per_link as f64;
        let seg_mass = b.link_mass_kg / b.segments_per_link as f64;
        let inertia = seg_mass * (seg_len.powi(2) + b.width_m.powi(2)) / 12.0;
        let segments: Vec<RigidBodyHandle> = (0..n_seg)
            .map(|_| {
                world.bodies.insert(
                    RigidBodyBuilder::dynamic()
                        .additional_mass_properties(MassProperties::new(
                            Vector::ZERO,
                            seg_mass as f32,
                            inertia as f32,
                        ))
                        .can_sleep(false),
                )
            })
            .collect();
        let a = &cfg.actuation;
        let joints = segments
            .windows(2)
            .map(|pair| {
                let joint = RevoluteJointBuilder::new()
                    .local_anchor1(Vector::new(seg_len as f32 / 2.0, 0.0))
                    .local_anchor2(Vector::new(-seg_len as f32 / 2.0, 0.0))
                    .motor_model(MotorModel::ForceBased)
                    .motor_position(
                        0.0,
                        a.joint_stiffness_nm_per_rad as f32,
                        a.joint_damping_nms_per_rad as f32,
                    );
                world.impulse_joints.insert(pair[0], pair[1], joint, true)
            })
            .collect();
        let mut snake = Snake {
            segments,
            joints,
            seg_len,
            seg_mass,
            segments_per_link: b.segments_per_link,
            pressure: [0.0; N_LINKS],
            held_duty: [0.0; N_LINKS],
            next_pwm_sample: 0.0,
            drive: Drive::Gait {
                gait: GaitParams::default(),
                primitive: MotionPrimitive::new(0.0, 0.0),
            },
            drive_time: 0.0,
            last_velocity: vec![[0.0; 2]; n_seg],
            last_force: vec![[0.0; 2]; n_seg],
            touched_wall: false,
        };
        snake.reset(world, pose);
        snake
    }

    /// Puts the snake back straight at `pose`, at rest, with zero pressure and no drive.
    pub fn reset(&mut self, world: &mut PhysicsWorld, pose: Pose2) {
        let (s, c) = pose.theta.sin_cos();
        let n = self.segments.len() as f64;
        for (k, &h) in self.segments.iter().enumerate() {
            let along = (k as f64 + 0.5 - n / 2.0) * self.seg_len;
            let rb = &mut world.bodies[h];
            rb.set_position(
                Pose::new(
                    Vector::new((pose.x + along * c) as f32, (pose.y + along * s) as f32),
                    pose.theta as f32,
                ),
                false,
            );
            rb.set_linvel(Vector::ZERO, false);
            rb.set_angvel(0.0, false);
            rb.reset_forces(false);
        }
        for &j in &self.joints {
            if let Some(joint) = world.impulse_joints.get_mut(j, false) {
                joint.impulses = Default::default();
            }
        }
        self.pressure = [0.0; N_LINKS];
        self.held_duty = [0.0; N_LINKS];
        self.last_velocity.fill([0.0; 2]);
        self.last_force.fill([0.0; 2]);
        self.set_drive(Drive::Gait {
            gait: GaitParams::default(),
            primitive: MotionPrimitive::new(0.0, 0.0),
        });
    }

    /// Starts a new drive; its clock (Eq. 1's `t`) restarts at 0. Pressures carry over.
    pub fn set_drive(&mut self, drive: Drive) {
        self.drive = drive;
        self.drive_time = 0.0;
        self.next_pwm_sample = 0.0;
        self.touched_wall = false;
    }

    /// Whether the arena's wall has pushed the body since the current drive began (set by
    /// [`Snake::set_drive`], so for the MDP: during the primitive being held).
    pub fn touched_wall(&self) -> bool {
        self.touched_wall
    }

    /// Advances the actuators by `dt` and sets joint targets and surface forces for the next
    /// physics step. Call once before every `PhysicsWorld::step`.
    pub fn pre_step(&mut self, world: &mut PhysicsWorld, terrain: &Terrain, cfg: &SimConfig) {
        let dt = cfg.dt_s;
        let a = &cfg.actuation;
        let (kappa, stiffness): ([f64; N_LINKS], f64) = match self.drive {
            Drive::Gait { gait, primitive } | Drive::Settle { gait, primitive } => {
                if self.drive_time + 1e-12 >= self.next_pwm_sample {
                    let t = match self.drive {
                        Drive::Settle { .. } => 0.0,
                        _ => self.drive_time,
                    };
                    self.held_duty = duty_cycles(&gait, &primitive, t);
                    self.next_pwm_sample += 1.0 / a.pwm_hz;
                }
                let blend = 1.0 - (-dt / a.pressure_tau_s).exp();
                let bend_per_m = a.max_bend_rad / cfg.body.link_length_m;
                for (p, mu) in self.pressure.iter_mut().zip(self.held_duty) {
                    *p += (mu - *p) * blend;
                }
                (
                    self.pressure.map(|p| p * bend_per_m),
                    a.joint_stiffness_nm_per_rad,
                )
            }
            Drive::Wave { stiffness_gain, .. } => (
                [0.0; N_LINKS],
                a.joint_stiffness_nm_per_rad * stiffness_gain,
            ),
        };
        for (j, &handle) in self.joints.iter().enumerate() {
            let s = (j + 1) as f64 * self.seg_len;
            let curvature = match self.drive {
                Drive::Wave { wave, .. } => wave.curvature(s, self.drive_time),
                Drive::Gait { .. } | Drive::Settle { .. } => {
                    let k = j + 1;
                    let link = k / self.segments_per_link;
                    if k % self.segments_per_link == 0 {
                        (kappa[link - 1] + kappa[link]) / 2.0
                    } else {
                        kappa[link]
                    }
                }
            };
            if let Some(joint) = world.impulse_joints.get_mut(handle, false) {
                joint.data.set_motor_position(
                    JointAxis::AngX,
                    (curvature * self.seg_len) as f32,
                    stiffness as f32,
                    a.joint_damping_nms_per_rad as f32,
                );
            }
        }
        let m = self.seg_mass;
        for (k, &h) in self.segments.iter().enumerate() {
            let rb = &mut world.bodies[h];
            let p = rb.translation();
            let rot = rb.rotation();
            let v = rb.linvel();
            let v = [v.x as f64, v.y as f64];
            let (v0, f0) = (self.last_velocity[k], self.last_force[k]);
            let e = Element {
                mass: m,
                velocity: v,
                constraint_accel: [
                    (v[0] - v0[0]) / dt - f0[0] / m,
                    (v[1] - v0[1]) / dt - f0[1] / m,
                ],
                tangent: [rot.cos() as f64, rot.sin() as f64],
            };
            let (px, py) = (p.x as f64, p.y as f64);
            let f = surface_force(&e, terrain.surface_at(px, py), cfg.gravity, dt);
            let w = terrain.wall_force([px, py], v, m, dt);
            self.touched_wall |= w != [0.0, 0.0];
            let total = [f[0] + w[0], f[1] + w[1]];
            rb.reset_forces(false);
            rb.add_force(Vector::new(total[0] as f32, total[1] as f32), false);
            self.last_velocity[k] = v;
            self.last_force[k] = total;
        }
        self.drive_time += dt;
    }

    /// The centre of mass, m.
    pub fn center_of_mass(&self, world: &PhysicsWorld) -> [f64; 2] {
        let n = self.segments.len() as f64;
        let sum = self.segments.iter().fold([0.0, 0.0], |acc, &h| {
            let p = world.bodies[h].translation();
            [acc[0] + p.x as f64, acc[1] + p.y as f64]
        });
        [sum[0] / n, sum[1] / n]
    }

    /// The heading: the direction of the tail-to-head chord (the sum of segment tangents).
    pub fn heading(&self, world: &PhysicsWorld) -> f64 {
        let (s, c) = self.segments.iter().fold((0.0, 0.0), |acc, &h| {
            let r = world.bodies[h].rotation();
            (acc.0 + r.sin() as f64, acc.1 + r.cos() as f64)
        });
        s.atan2(c)
    }

    /// The centre of mass and heading.
    pub fn pose(&self, world: &PhysicsWorld) -> Pose2 {
        let [x, y] = self.center_of_mass(world);
        Pose2 {
            x,
            y,
            theta: self.heading(world),
        }
    }

    /// Joint angles, tail to head, rad (positive bends the head end to the left).
    pub fn joint_angles(&self, world: &PhysicsWorld) -> Vec<f64> {
        self.segments
            .windows(2)
            .map(|p| {
                let r1 = *world.bodies[p[0]].rotation();
                let r2 = *world.bodies[p[1]].rotation();
                (r2 * r1.inverse()).angle() as f64
            })
            .collect()
    }

    /// The joint rest angles currently commanded, rad.
    pub fn joint_targets(&self, world: &PhysicsWorld) -> Vec<f64> {
        self.joints
            .iter()
            .map(|&j| {
                world
                    .impulse_joints
                    .get(j)
                    .and_then(|joint| joint.data.motor(JointAxis::AngX))
                    .map_or(0.0, |m| m.target_pos as f64)
            })
            .collect()
    }

    /// The true mean curvature of each link, 1/m: its total bend over its length (joints
    /// inside the link count fully, joints at a link boundary half to each side).
    pub fn link_curvatures(&self, world: &PhysicsWorld) -> [f64; N_LINKS] {
        let angles = self.joint_angles(world);
        let n = self.segments_per_link;
        let mut bend = [0.0; N_LINKS];
        for (j, a) in angles.iter().enumerate() {
            let k = j + 1;
            if k % n == 0 {
                bend[k / n - 1] += a / 2.0;
                bend[k / n] += a / 2.0;
            } else {
                bend[k / n] += a;
            }
        }
        bend.map(|b| b / (n as f64 * self.seg_len))
    }

    /// The normalised chamber pressure difference of each link, in `[-1, 1]`.
    pub fn pressures(&self) -> [f64; N_LINKS] {
        self.pressure
    }

    /// Total linear momentum, kg m/s.
    pub fn momentum(&self, world: &PhysicsWorld) -> [f64; 2] {
        self.segments.iter().fold([0.0, 0.0], |acc, &h| {
            let v = world.bodies[h].linvel();
            [
                acc[0] + self.seg_mass * v.x as f64,
                acc[1] + self.seg_mass * v.y as f64,
            ]
        })
    }

    /// Total kinetic energy, J.
    pub fn kinetic_energy(&self, world: &PhysicsWorld) -> f64 {
        self.segments
            .iter()
            .map(|&h| world.bodies[h].kinetic_energy() as f64)
            .sum()
    }

    /// Segment end points tail to head (`n + 1` points), m: the drawn centre line.
    pub fn centre_line(&self, world: &PhysicsWorld) -> Vec<[f64; 2]> {
        let half = self.seg_len / 2.0;
        let mut pts = Vec::with_capacity(self.segments.len() + 1);
        for (k, &h) in self.segments.iter().enumerate() {
            let rb = &world.bodies[h];
            let p = rb.translation();
            let r = rb.rotation();
            let (c, s) = (r.cos() as f64, r.sin() as f64);
            if k == 0 {
                pts.push([p.x as f64 - half * c, p.y as f64 - half * s]);
            }
            pts.push([p.x as f64 + half * c, p.y as f64 + half * s]);
        }
        pts
    }

    /// Body length, m.
    pub fn length(&self) -> f64 {
        self.seg_len * self.segments.len() as f64
    }
}
