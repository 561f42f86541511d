//! Anisotropic Coulomb friction of Hu, Nirody, Scott and Shelley (PNAS 2009), Eq. 2:
//!
//! ```text
//! f = -m g [ mu_n (u . n) n + (mu_f H(u . t) + mu_b (1 - H(u . t))) (u . t) t ]
//! ```
//!
//! `u = v / |v|` is the unit velocity of a body element, `t` its unit tangent (pointing to the
//! head), `n` the normal, `H` the Heaviside step. Rapier has no anisotropic friction, so each
//! segment gets this force (plus the surface's viscous drag and in-plane gravity) as an
//! external force every step. Coulomb friction is discontinuous at `v = 0`; integrated
//! explicitly, with the force taken from the velocity at the start of the step, it would make
//! a segment that the joints push gently creep at `F dt / m` instead of sticking, which at
//! 1/240 s is centimetres per second and swamps small gaits. So the law is applied to the
//! velocity the element would have at the end of the step without friction,
//!
//! ```text
//! v' = v + (a_c + g_plane) dt
//! ```
//!
//! with `a_c` the constraint (joint) acceleration the element felt during the previous step
//! (one step lagged; the body measures it as velocity change minus the known external
//! forces), and each component is capped so that one step's impulse can at most bring it to
//! zero, never reverse it: `|f_t| dt <= m |v'_t|`, `|f_n| dt <= m |v'_n|`. An element pushed
//! by less than its friction limit therefore sticks (static friction) instead of creeping.

use crate::config::SurfaceParams;

/// Below this speed (m/s) a segment is at rest and feels no friction.
const REST_SPEED: f64 = 1e-9;

/// The state of one body element that the friction law needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Element {
    /// Mass carried by the element's wheels, kg.
    pub mass: f64,
    /// Velocity of the element's centre, m/s.
    pub velocity: [f64; 2],
    /// Acceleration the joints gave the element over the last step, m/s^2.
    pub constraint_accel: [f64; 2],
    /// Unit tangent, pointing toward the head.
    pub tangent: [f64; 2],
}

/// The in-plane force on an element, N: capped Hu et al. friction, capped viscous drag and
/// the downhill component of gravity, `g` being the gravity magnitude.
pub fn surface_force(e: &Element, s: &SurfaceParams, g: f64, dt: f64) -> [f64; 2] {
    let (slope_sin, slope_cos) = s.slope_deg.to_radians().sin_cos();
    let downhill = s.downhill_deg.to_radians();
    let load = e.mass * g * slope_cos;
    let gravity = [
        e.mass * g * slope_sin * downhill.cos(),
        e.mass * g * slope_sin * downhill.sin(),
    ];
    let [tx, ty] = e.tangent;
    let (nx, ny) = (-ty, tx);
    let vx = e.velocity[0] + (e.constraint_accel[0] + gravity[0] / e.mass) * dt;
    let vy = e.velocity[1] + (e.constraint_accel[1] + gravity[1] / e.mass) * dt;
    let vt = vx * tx + vy * ty;
    let vn = vx * nx + vy * ny;
    let speed = vt.hypot(vn);
    if speed < REST_SPEED {
        return gravity;
    }
    let mu_t = if vt > 0.0 {
        s.mu_forward
    } else {
        s.mu_backward
    };
    // Coulomb (direction only) plus drag (proportional to velocity), per component.
    let ft = -(load * mu_t * vt / speed + e.mass * s.drag_per_s * vt);
    let fn_ = -(load * s.mu_normal * vn / speed + e.mass * s.drag_per_s * vn);
    let ft = cap(ft, e.mass * vt.abs() / dt);
    let fn_ = cap(fn_, e.mass * vn.abs() / dt);
    [
        gravity[0] + ft * tx + fn_ * nx,
        gravity[1] + ft * ty + fn_ * ny,
    ]
}

fn cap(f: f64, limit: f64) -> f64 {
    f.clamp(-limit, limit)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Surfaces;

    fn carpet() -> SurfaceParams {
        Surfaces::default().carpet
    }

    fn el(v: [f64; 2]) -> Element {
        Element {
            mass: 0.05,
            velocity: v,
            constraint_accel: [0.0, 0.0],
            tangent: [1.0, 0.0],
        }
    }

    #[test]
    fn a_gently_pushed_element_sticks() {
        let s = carpet();
        let (g, dt, m) = (9.81, 1.0 / 240.0, 0.05);
        // Joints push sideways with half the friction limit: friction must cancel the push.
        let push = 0.5 * s.mu_normal * g;
        let e = Element {
            constraint_accel: [0.0, push],
            ..el([0.0, 0.0])
        };
        let f = surface_force(&e, &s, g, dt);
        assert!(
            (f[1] / m + push).abs() < 1e-9 && f[0].abs() < 1e-12,
            "{f:?}"
        );
        // A push beyond the limit wins, against the full Coulomb force.
        let e = Element {
            constraint_accel: [0.0, 3.0 * push],
            ..e
        };
        let f = surface_force(&e, &s, g, dt);
        assert!((f[1] + s.mu_normal * m * g).abs() < 1e-9);
    }

    #[test]
    fn coefficients_follow_the_sliding_direction() {
        let s = carpet();
        let (g, dt) = (9.81, 1e-3);
        let w = 0.05 * g;
        let fwd = surface_force(&el([0.2, 0.0]), &s, g, dt);
        let back = surface_force(&el([-0.2, 0.0]), &s, g, dt);
        let side = surface_force(&el([0.0, 0.2]), &s, g, dt);
        assert!((fwd[0] + s.mu_forward * w).abs() < 1e-12 && fwd[1] == 0.0);
        assert!((back[0] - s.mu_backward * w).abs() < 1e-12);
        assert!((side[1] + s.mu_normal * w).abs() < 1e-12 && side[0].abs() < 1e-12);
    }

    #[test]
    fn oblique_sliding_splits_by_the_unit_velocity() {
        let s = carpet();
        let f = surface_force(&el([0.3, 0.4]), &s, 9.81, 1e-3);
        let w = 0.05 * 9.81;
        assert!((f[0] + s.mu_forward * w * 0.6).abs() < 1e-12);
        assert!((f[1] + s.mu_normal * w * 0.8).abs() < 1e-12);
    }

    #[test]
    fn one_step_never_reverses_a_velocity() {
        let s = carpet();
        let dt = 0.01;
        for v in [[1e-4, 0.0], [0.0, -3e-5], [2e-5, 1e-5]] {
            let e = el(v);
            let f = surface_force(&e, &s, 9.81, dt);
            for k in 0..2 {
                let after = v[k] + f[k] * dt / e.mass;
                assert!(
                    after * v[k] >= -1e-18,
                    "component {k} reversed: {v:?} -> {after}"
                );
            }
        }
    }

    #[test]
    fn friction_holds_a_resting_element_on_a_gentle_slope() {
        let s = Surfaces::default().slope;
        assert!(s.mu_backward > s.slope_deg.to_radians().tan());
        let f = surface_force(&el([0.0, 0.0]), &s, 9.81, 1e-3);
        assert!(f[0].abs() < 1e-12 && f[1].abs() < 1e-12, "{f:?}");
    }

    #[test]
    fn a_frictionless_slope_accelerates_downhill() {
        let s = SurfaceParams {
            mu_forward: 0.0,
            mu_backward: 0.0,
            mu_normal: 0.0,
            ..Surfaces::default().slope
        };
        let f = surface_force(&el([0.0, 0.0]), &s, 9.81, 1e-3);
        let expect = -0.05 * 9.81 * s.slope_deg.to_radians().sin();
        assert!(f[0].abs() < 1e-12 && (f[1] - expect).abs() < 1e-12);
    }
}
