//! The potential-field functions of the paper (eqs 11–17), as PLANNER.md §2–§3
//! reads them.
//!
//! All functions are pure and allocation-free; the control law in
//! [`control`] combines them for one vessel.

use super::Vec2;
use super::config::{Action, PlannerConfig};

/// σ-norm (eq 11): `(sqrt(1 + ε‖z‖²) − 1) / ε`, written for the length ‖z‖.
pub fn sigma_norm(len: f64, epsilon: f64) -> f64 {
    ((1.0 + epsilon * len * len).sqrt() - 1.0) / epsilon
}

/// Gradient of the σ-norm (eq 16): `n_ij = (p_j − p_i) / sqrt(1 + ε‖p_j − p_i‖²)`.
/// Points from `i` to `j`.
pub fn n_ij(pi: Vec2, pj: Vec2, epsilon: f64) -> Vec2 {
    let d = pj - pi;
    d / (1.0 + epsilon * d.norm_squared()).sqrt()
}

/// σ₁(s) = s / sqrt(1 + s²).
pub fn sigma_1(s: f64) -> f64 {
    s / (1.0 + s * s).sqrt()
}

/// Bump function ρ_h (eq 12): 1 on [0, h), a cosine ramp on [h, 1], 0 elsewhere.
pub fn bump(z: f64, h: f64) -> f64 {
    if (0.0..h).contains(&z) {
        1.0
    } else if (h..=1.0).contains(&z) {
        0.5 * (1.0 + (std::f64::consts::PI * (z - h) / (1.0 - h)).cos())
    } else {
        0.0
    }
}

/// The constants of the field that depend only on the configuration, computed
/// once per planner.
#[derive(Clone, Copy, Debug)]
pub struct FieldConsts {
    pub epsilon: f64,
    /// d_α = ‖d_a‖_σ
    pub d_alpha: f64,
    /// r_α = ‖r‖_σ
    pub r_alpha: f64,
    pub h_a: f64,
    pub h_phi: f64,
    pub action: Action,
}

impl FieldConsts {
    pub fn new(cfg: &PlannerConfig) -> Self {
        FieldConsts {
            epsilon: cfg.epsilon,
            d_alpha: sigma_norm(cfg.d_a, cfg.epsilon),
            r_alpha: sigma_norm(cfg.adjacency_range(), cfg.epsilon),
            h_a: cfg.h_a,
            h_phi: cfg.h_phi,
            action: cfg.action,
        }
    }

    /// Adjacency a_ij (eq 13) for a σ-norm distance `z`.
    pub fn adjacency(&self, z: f64) -> f64 {
        bump(z / self.r_alpha, self.h_a)
    }

    /// Action function φ_α for a σ-norm distance `z` (purely repulsive: ≤ 0).
    pub fn action(&self, z: f64) -> f64 {
        match self.action {
            Action::Beta => bump(z / self.d_alpha, self.h_phi) * (sigma_1(z - self.d_alpha) - 1.0),
            Action::Ganganath => {
                if z <= self.d_alpha {
                    let half_pi = std::f64::consts::FRAC_PI_2;
                    -(half_pi / self.d_alpha) * (half_pi * (z / self.d_alpha + 1.0)).sin()
                } else {
                    0.0
                }
            }
        }
    }
}

/// Position and velocity of one vessel, as the field sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Kin {
    pub p: Vec2,
    pub v: Vec2,
}

/// u_α (eq 16): repulsion from, and velocity matching with, the neighbours.
pub fn u_alpha(cfg: &PlannerConfig, k: &FieldConsts, me: Kin, neighbours: &[Kin]) -> Vec2 {
    let mut rep = Vec2::zeros();
    let mut align = Vec2::zeros();
    for nb in neighbours {
        let z = sigma_norm((nb.p - me.p).norm(), k.epsilon);
        rep += k.action(z) * n_ij(me.p, nb.p, k.epsilon);
        align += k.adjacency(z) * (nb.v - me.v);
    }
    cfg.c1_alpha * rep + cfg.c2_alpha * align
}

/// u_γ (eq 17): tracking of the virtual target.
pub fn u_gamma(cfg: &PlannerConfig, me: Kin, target: Vec2) -> Vec2 {
    -cfg.c1_gamma * (me.p - target) - cfg.c2_gamma * me.v
}

pub use crate::kinematics::wrap_angle;

/// The output of the control law for one vessel (PLANNER.md §3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    pub velocity: Vec2,
    pub heading_rad: f64,
    pub speed_mps: f64,
}

/// Eqs 14–17 and the desired heading/speed of PLANNER.md §3.
pub fn control(
    cfg: &PlannerConfig,
    k: &FieldConsts,
    me: Kin,
    heading_rad: f64,
    neighbours: &[Kin],
    target: Vec2,
) -> Command {
    let u = u_alpha(cfg, k, me, neighbours) + u_gamma(cfg, me, target); // eq 14
    let v_d = me.v + u * cfg.dt;
    let psi_d = v_d.y.atan2(v_d.x);
    let psi_e = wrap_angle(psi_d - heading_rad);
    let speed = v_d.norm().min(cfg.u_max) * psi_e.cos().clamp(cfg.s_min, 1.0);
    Command {
        velocity: v_d,
        heading_rad: psi_d,
        speed_mps: speed,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn consts(action: Action) -> FieldConsts {
        let cfg = PlannerConfig {
            action,
            ..PlannerConfig::default()
        };
        FieldConsts::new(&cfg)
    }

    #[test]
    fn sigma_norm_reference_values() {
        assert!((sigma_norm(9.5, 0.1) - 21.662).abs() < 5e-4);
        assert!((sigma_norm(20.0, 0.1) - 54.031).abs() < 5e-4);
        assert_eq!(sigma_norm(0.0, 0.1), 0.0);
    }

    #[test]
    fn n_ij_points_from_i_to_j() {
        let n = n_ij(Vec2::new(0.0, 0.0), Vec2::new(3.0, 4.0), 0.1);
        assert!(n.x > 0.0 && n.y > 0.0);
        assert!((n.norm() - 5.0 / (1.0f64 + 2.5).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn bump_is_continuous_and_bounded() {
        for h in [0.2, 0.5, 0.9] {
            assert_eq!(bump(0.0, h), 1.0);
            assert_eq!(bump(h - 1e-12, h), 1.0);
            assert!((bump(h, h) - 1.0).abs() < 1e-12);
            assert!(bump(1.0, h).abs() < 1e-12);
            assert_eq!(bump(1.0 + 1e-9, h), 0.0);
            assert_eq!(bump(-0.1, h), 0.0);
            // no jump anywhere on a fine sweep (the ramp's slope is at most
            // π / (2 (1 − h))), and monotone non-increasing
            let max_step = std::f64::consts::PI / (2.0 * (1.0 - h)) * 0.001 * 1.001;
            let mut prev = bump(0.0, h);
            for k in 1..=2000 {
                let z = k as f64 * 0.001;
                let b = bump(z, h);
                assert!((0.0..=1.0).contains(&b));
                assert!(b <= prev + 1e-12, "bump not monotone at {z}");
                assert!((prev - b).abs() <= max_step, "bump jumps at z={z}, h={h}");
                prev = b;
            }
        }
    }

    #[test]
    fn action_values_and_sign() {
        let k = consts(Action::Beta);
        // φ_α(0) ≈ −1.999, range [−2, 0], zero beyond d_α
        assert!((k.action(0.0) + 1.999).abs() < 1e-3, "{}", k.action(0.0));
        for i in 0..=600 {
            let z = i as f64 * 0.1;
            let a = k.action(z);
            assert!((-2.0..=0.0).contains(&a), "φ_α({z}) = {a}");
        }
        assert_eq!(k.action(k.d_alpha), 0.0);
        assert_eq!(k.action(k.d_alpha + 1.0), 0.0);
        let g = consts(Action::Ganganath);
        assert!(g.action(0.0) < 0.0);
        assert!(g.action(k.d_alpha * 0.5) < 0.0);
        assert_eq!(g.action(g.d_alpha + 0.1), 0.0);
        // the ganganath form is much weaker on σ-norm values (PLANNER.md §9)
        assert!(k.action(5.0) / g.action(5.0) > 10.0);
    }

    #[test]
    fn repulsion_is_equal_and_opposite() {
        let cfg = PlannerConfig::default();
        let k = FieldConsts::new(&cfg);
        let a = Kin {
            p: Vec2::new(1.0, 2.0),
            v: Vec2::zeros(),
        };
        let b = Kin {
            p: Vec2::new(4.0, 6.0),
            v: Vec2::zeros(),
        };
        let ua = u_alpha(&cfg, &k, a, &[b]);
        let ub = u_alpha(&cfg, &k, b, &[a]);
        assert!((ua + ub).norm() < 1e-9);
        // repulsive: a is pushed away from b
        assert!(ua.dot(&(b.p - a.p)) < 0.0);
        // no force beyond d_a
        let far = Kin {
            p: Vec2::new(1.0, 2.0 + cfg.d_a + 0.01),
            v: Vec2::zeros(),
        };
        assert_eq!(u_alpha(&cfg, &k, a, &[far]).norm(), 0.0);
    }

    #[test]
    fn wrap_angle_range() {
        use std::f64::consts::PI;
        for k in -100..100 {
            let a = k as f64 * 0.37;
            let w = wrap_angle(a);
            assert!(w > -PI - 1e-12 && w <= PI + 1e-12);
            assert!(
                ((a - w) / (2.0 * PI)).fract().abs() < 1e-9
                    || ((a - w) / (2.0 * PI)).fract().abs() > 1.0 - 1e-9
            );
        }
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
    }

    #[test]
    fn control_respects_speed_limit_and_slowdown() {
        let mut cfg = PlannerConfig::default();
        let k = FieldConsts::new(&cfg);
        let me = Kin {
            p: Vec2::zeros(),
            v: Vec2::new(1.0, 0.0),
        };
        let c = control(&cfg, &k, me, 0.0, &[], Vec2::new(100.0, 0.0));
        assert!(c.speed_mps <= cfg.u_max);
        assert!(c.heading_rad.abs() < 1e-9);
        // target behind: with s_min = 0.25 the boat slows down to turn
        cfg.s_min = 0.25;
        let c = control(&cfg, &k, me, 0.0, &[], Vec2::new(-100.0, 0.1));
        assert!((c.speed_mps - 0.25 * c.velocity.norm().min(cfg.u_max)).abs() < 1e-9);
    }
}
