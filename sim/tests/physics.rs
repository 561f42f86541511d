//! Behaviour of the snake physics: locomotion laws that must hold for the right reasons.

use agents::envs::snake::Pose2;
use agents::envs::snake::{GaitParams, MotionPrimitive};
use sim::config::SimConfig;
use sim::config::SurfaceParams;
use sim::snake::{CurvatureWave, Drive};
use sim::terrain::{Terrain, TerrainType};
use sim::world::SnakeWorld;
use std::f64::consts::FRAC_PI_2;
use std::sync::Arc;

/// A large arena (20 m) so that walls never interfere, one uniform surface.
fn open_config(surface: Option<SurfaceParams>) -> SimConfig {
    let mut cfg = SimConfig::default();
    cfg.terrain.nx = 40;
    cfg.terrain.ny = 40;
    if let Some(s) = surface {
        cfg.terrain.surfaces.carpet = s;
    }
    cfg
}

const START: Pose2 = Pose2 {
    x: 10.0,
    y: 10.0,
    theta: 0.0,
};

fn world(cfg: &SimConfig) -> SnakeWorld {
    let mut w = SnakeWorld::new(cfg);
    w.add_snake(
        Arc::new(Terrain::uniform(&cfg.terrain, TerrainType::Carpet)),
        START,
    );
    w
}

fn gait(alpha: f64, a: f64, phi: f64) -> Drive {
    Drive::Gait {
        gait: GaitParams {
            omega_hz: 1.0,
            alpha,
        },
        primitive: MotionPrimitive::new(a, phi),
    }
}

fn steps(cfg: &SimConfig, seconds: f64) -> usize {
    (seconds / cfg.dt_s).round() as usize
}

/// Mean speed along the start heading (+x) after a 2 s warm-up, over `seconds`, m/s.
fn forward_speed(cfg: &SimConfig, drive: Drive, seconds: f64) -> f64 {
    let mut w = world(cfg);
    w.set_drive(0, drive);
    w.run(steps(cfg, 2.0));
    let x0 = w.snake(0).center_of_mass(w.physics())[0];
    w.run(steps(cfg, seconds));
    (w.snake(0).center_of_mass(w.physics())[0] - x0) / seconds
}

#[test]
fn zero_amplitude_gives_no_net_motion() {
    let cfg = open_config(None);
    let mut w = world(&cfg);
    w.set_drive(0, gait(FRAC_PI_2, 0.0, 0.5));
    w.run(steps(&cfg, 10.0));
    let p = w.snake(0).pose(w.physics());
    assert!(
        (p.x - START.x).abs() < 1e-5 && (p.y - START.y).abs() < 1e-5,
        "{p:?}"
    );
    assert!(p.theta.abs() < 1e-5, "{p:?}");
}

#[test]
fn without_friction_the_centre_of_mass_does_not_drift() {
    let frictionless = SurfaceParams {
        mu_forward: 0.0,
        mu_backward: 0.0,
        mu_normal: 0.0,
        drag_per_s: 0.0,
        slope_deg: 0.0,
        downhill_deg: 0.0,
    };
    let cfg = open_config(Some(frictionless));
    let mut w = world(&cfg);
    w.set_drive(0, gait(FRAC_PI_2, 1.0, 0.3));
    let mut max_drift: f64 = 0.0;
    let mut max_bend: f64 = 0.0;
    for _ in 0..20 {
        w.run(steps(&cfg, 1.0));
        let c = w.snake(0).center_of_mass(w.physics());
        max_drift = max_drift.max((c[0] - START.x).hypot(c[1] - START.y));
        let bends = w.snake(0).joint_angles(w.physics());
        max_bend = bends.iter().fold(max_bend, |m, a| m.max(a.abs()));
    }
    // The body really is moving (the joints bend), yet the centre of mass stays put;
    // on carpet the same gait travels about 4 m in 20 s.
    assert!(max_bend > 0.2, "the snake did not bend: {max_bend}");
    assert!(max_drift < 1e-3, "centre of mass drifted {max_drift} m");
    let p = w.snake(0).momentum(w.physics());
    assert!(p[0].hypot(p[1]) < 1e-5, "momentum {p:?}");
}

/// Over A = 0.3..0.6 of the soft snake. Below A ~ 0.25 a soft link cannot bend far enough
/// against Coulomb friction (a dead zone, absent from kinematic models), so the range starts
/// above it.
#[test]
fn speed_grows_with_amplitude_roughly_quadratically() {
    let cfg = open_config(None);
    let amps = [0.3, 0.4, 0.5, 0.6];
    let speeds: Vec<f64> = amps
        .iter()
        .map(|&a| forward_speed(&cfg, gait(FRAC_PI_2, a, 0.0), 4.0))
        .collect();
    for w in speeds.windows(2) {
        assert!(
            w[1] > w[0] && w[0] > 0.0,
            "speeds not increasing: {speeds:?}"
        );
    }
    // Least-squares slope of log v against log A.
    let xs: Vec<f64> = amps.iter().map(|a: &f64| a.ln()).collect();
    let ys: Vec<f64> = speeds.iter().map(|v| v.ln()).collect();
    let (mx, my) = (xs.iter().sum::<f64>() / 4.0, ys.iter().sum::<f64>() / 4.0);
    let slope = xs
        .iter()
        .zip(&ys)
        .map(|(x, y)| (x - mx) * (y - my))
        .sum::<f64>()
        / xs.iter().map(|x| (x - mx).powi(2)).sum::<f64>();
    assert!(
        (1.5..2.5).contains(&slope),
        "speed ~ A^{slope:.2}, expected about A^2: {speeds:?}"
    );
}

#[test]
fn the_sign_of_phi_sets_the_turn_direction() {
    let cfg = open_config(None);
    let turn = |phi: f64| {
        let mut w = world(&cfg);
        w.set_drive(0, gait(FRAC_PI_2, 1.0, phi));
        w.run(steps(&cfg, 4.0));
        w.snake(0).heading(w.physics())
    };
    let (left, right, straight) = (turn(0.5), turn(-0.5), turn(0.0));
    assert!(left > 0.5, "phi > 0 should turn left (ccw): {left}");
    assert!(right < -0.5, "phi < 0 should turn right (cw): {right}");
    assert!(
        straight.abs() < 0.25 * left.abs().min(right.abs()),
        "{straight}"
    );
}

#[test]
fn a_travelling_wave_beats_a_standing_wave() {
    let cfg = open_config(None);
    let travelling = forward_speed(&cfg, gait(FRAC_PI_2, 1.0, 0.0), 4.0);
    let standing = forward_speed(&cfg, gait(0.0, 1.0, 0.0), 4.0);
    assert!(travelling > 0.05, "travelling wave speed {travelling}");
    assert!(
        travelling > 10.0 * standing.abs(),
        "travelling {travelling} vs standing {standing}"
    );
}

/// Validation mode against the continuum snake of Hu et al. (2009): with isotropic friction
/// lateral undulation gives no net motion; the speed rises with the anisotropy
/// `mu_n / mu_t`, toward the wave speed (slip-free, "train on rails") in the limit.
#[test]
fn curvature_wave_matches_the_continuum_snake_limits() {
    let wave = CurvatureWave {
        amplitude_per_m: 3.0,
        wavelength_m: 0.48,
        frequency_hz: 1.0,
    };
    let c = wave.wavelength_m * wave.frequency_hz;
    let drive = Drive::Wave {
        wave,
        stiffness_gain: 20.0,
    };
    let ratio_speed = |mu_n: f64| {
        let s = SurfaceParams {
            mu_forward: 0.05,
            mu_backward: 0.05,
            mu_normal: mu_n,
            drag_per_s: 0.0,
            slope_deg: 0.0,
            downhill_deg: 0.0,
        };
        forward_speed(&open_config(Some(s)), drive, 4.0) / c
    };
    let ratios = [1.0, 4.0, 16.0, 100.0];
    let v: Vec<f64> = ratios.iter().map(|r| ratio_speed(0.05 * r)).collect();
    assert!(
        v[0].abs() < 0.02,
        "isotropic friction moved the snake: {v:?}"
    );
    for w in v.windows(2) {
        assert!(w[1] > w[0], "speed not increasing with anisotropy: {v:?}");
    }
    assert!(
        v[3] > 0.6,
        "high anisotropy should approach the wave speed: {v:?}"
    );
}

#[test]
fn ten_simulated_minutes_stay_bounded() {
    // The default seeded layout: every terrain type, walls, slopes.
    let cfg = SimConfig::default();
    let terrain = Arc::new(Terrain::from_config(&cfg.terrain).unwrap());
    let (w_m, h_m) = terrain.extent();
    let mut w = SnakeWorld::new(&cfg);
    w.add_snake(
        terrain,
        Pose2 {
            x: 1.0,
            y: 1.0,
            theta: 0.3,
        },
    );
    let prims = cfg.mdp.primitives.clone();
    let hold = cfg.steps_per_primitive();
    // Peak kinetic energy in each half of the run, and peak joint error.
    let (mut max_ke, mut max_err): ([f64; 2], f64) = ([0.0; 2], 0.0);
    let mut k = 0;
    while w.time() < 600.0 {
        let p = prims.primitives[(k * 7 + k / 9) % prims.len()];
        w.set_drive(
            0,
            Drive::Gait {
                gait: prims.gait,
                primitive: p,
            },
        );
        for _ in 0..hold / 4 {
            w.run(4);
            let snake = w.snake(0);
            let half = (w.time() >= 300.0) as usize;
            max_ke[half] = max_ke[half].max(snake.kinetic_energy(w.physics()));
            let err = snake
                .joint_angles(w.physics())
                .iter()
                .zip(snake.joint_targets(w.physics()))
                .map(|(a, t)| (a - t).abs())
                .fold(0.0, f64::max);
            max_err = max_err.max(err);
        }
        k += 1;
        let c = w.snake(0).center_of_mass(w.physics());
        assert!(c.iter().all(|v| v.is_finite()));
        assert!(
            (-0.1..w_m + 0.1).contains(&c[0]) && (-0.1..h_m + 0.1).contains(&c[1]),
            "left the arena: {c:?}"
        );
    }
    // A = 1 on carpet moves at ~0.2 m/s: KE ~0.01 J; stick-slip on sand briefly whips the
    // tail to ~0.1 J. 0.5 J would be the whole body at 1.6 m/s, eight times the fastest
    // gait. No growth: the second half peaks no higher than twice the first.
    assert!(
        max_ke[0] < 0.5 && max_ke[1] < 0.5,
        "kinetic energy peaked at {max_ke:?} J"
    );
    assert!(max_ke[1] < 2.0 * max_ke[0], "energy grows: {max_ke:?} J");
    // Joint error is bounded by the friction load over the stiffness.
    assert!(max_err < 0.5, "joint error peaked at {max_err} rad");
}
