//! The USV model of PLANNER.md §4 (eqs 1–4): a heading loop and a speed loop
//! with throttle/rudder saturation and rate limits (eqs 3–4), first-order
//! surge, first-order Nomoto yaw, and planar kinematics without sway (eq 1).
//! With the actuators held over a control step, surge and yaw are linear:
//! speed, yaw rate and heading are integrated in closed form, and the
//! position by Simpson's rule over the step (see [`Vessel::step`]).
//!
//! Shared by the headless simulator and the simulated boats. A real boat has
//! its own autopilot; this model is what the planner's guidance is tested on.

use crate::kinematics::{Observation, Vec2, small_sin_cos, wrap_angle};

/// Limits and time constants of the model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VesselParams {
    /// Maximum surge speed U_max, m/s.
    pub u_max: f64,
    /// ε_max
    pub throttle_max: f64,
    /// Δε per control step
    pub throttle_rate: f64,
    /// δ_max, rad
    pub rudder_max: f64,
    /// Δδ per control step, rad
    pub rudder_rate: f64,
    /// Control period, s.
    pub control_dt: f64,
    /// Surge time constant, s.
    pub surge_tau: f64,
    /// Nomoto time constant T, s.
    pub yaw_tau: f64,
    /// Nomoto gain K, 1/s (at full speed).
    pub yaw_gain: f64,
    /// Heading loop: δ_c = kp·ψ_e − kd·r.
    pub heading_kp: f64,
    pub heading_kd: f64,
    /// Speed loop: ε_c = U_d/U_max + kp·(U_d − u).
    pub speed_kp: f64,
}

impl VesselParams {
    /// Largest yaw rate at full speed and full rudder, rad/s.
    pub fn max_yaw_rate(&self) -> f64 {
        self.yaw_gain * self.rudder_max
    }
}

impl Default for VesselParams {
    fn default() -> Self {
        VesselParams {
            u_max: 2.0,
            throttle_max: 1.0,
            throttle_rate: 0.05,
            rudder_max: 30f64.to_radians(),
            rudder_rate: 3f64.to_radians(),
            control_dt: 0.1,
            surge_tau: 1.5,
            yaw_tau: 0.7,
            yaw_gain: 1.53,
            heading_kp: 1.5,
            heading_kd: 0.5,
            speed_kp: 0.5,
        }
    }
}

/// The state of one boat.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VesselState {
    /// East, m.
    pub x: f64,
    /// North, m.
    pub y: f64,
    /// ψ, rad from east, counter-clockwise.
    pub heading: f64,
    /// Surge speed u, m/s.
    pub speed: f64,
    /// Yaw rate r, rad/s.
    pub yaw_rate: f64,
    /// Rudder δ, rad (positive turns counter-clockwise).
    pub rudder: f64,
    /// Throttle ε in [0, ε_max].
    pub throttle: f64,
}

/// One simulated boat.
#[derive(Clone, Copy, Debug)]
pub struct Vessel {
    /// Private: [`Flow`] is derived from it once.
    params: VesselParams,
    pub state: VesselState,
    flow: Flow,
}

/// The free response of surge and yaw over a control step, at its middle
/// and its end (index 0 and 1): what [`Vessel::step`] needs of the time
/// constants, computed once a boat.
#[derive(Clone, Copy, Debug)]
struct Flow {
    /// e^(−t/τ_surge), e^(−t/τ_yaw).
    es: [f64; 2],
    ey: [f64; 2],
    /// The yaw rate's response to a speed error at the end: r gains
    /// k·(u0 − a)·g (the middle's yaw rate is not needed).
    g: f64,
    /// Its integral, the heading's: ∫₀ᵗ g.
    gi: [f64; 2],
    /// ∫₀ʰ e^(−t/τ_surge) dt: the distance's.
    es_int: f64,
}

impl Flow {
    fn of(p: &VesselParams) -> Self {
        let (ts, ty, h) = (p.surge_tau, p.yaw_tau, p.control_dt);
        let at = |t: f64| {
            let (es, ey) = ((-t / ts).exp(), (-t / ty).exp());
            // r' = (k·u − r)/τ_y driven by u − a = (u0 − a)·e^(−t/τ_s):
            // g = τ_s/(τ_s − τ_y)·(e^(−t/τ_s) − e^(−t/τ_y)), or its limit
            // (t/τ)·e^(−t/τ) where the two time constants meet
            let (g, gi) = if (ts - ty).abs() > 1e-6 * ts.max(ty) {
                let c = ts / (ts - ty);
                (c * (es - ey), c * (ts * (1.0 - es) - ty * (1.0 - ey)))
            } else {
                (t / ts * es, ts * (1.0 - es * (1.0 + t / ts)))
            };
            (es, ey, g, gi)
        };
        let (a, b) = (at(h / 2.0), at(h));
        Flow {
            es: [a.0, b.0],
            ey: [a.1, b.1],
            g: b.2,
            gi: [a.3, b.3],
            es_int: ts * (1.0 - b.0),
        }
    }
}

impl Vessel {
    /// A boat with `params` in `state`.
    pub fn at(params: VesselParams, state: VesselState) -> Self {
        Vessel {
            params,
            state,
            flow: Flow::of(&params),
        }
    }

    pub fn params(&self) -> &VesselParams {
        &self.params
    }

    /// A boat at (x, y) moving with velocity (vx, vy) (PLANNER.md §9: speed =
    /// ‖v0‖, heading = atan2(v0), throttle = speed/U_max, rudder 0).
    pub fn new(params: VesselParams, x: f64, y: f64, vx: f64, vy: f64) -> Self {
        let speed = vx.hypot(vy).min(params.u_max);
        let heading = if speed > 0.0 { vy.atan2(vx) } else { 0.0 };
        Vessel::at(
            params,
            VesselState {
                x,
                y,
                heading,
                speed,
                yaw_rate: 0.0,
                rudder: 0.0,
                throttle: (speed / params.u_max).min(params.throttle_max),
            },
        )
    }

    /// What the planner is told about this boat: position, velocity over
    /// ground and heading, from its true state.
    pub fn observation(&self) -> Observation {
        let (vx, vy) = self.velocity();
        Observation {
            position: Vec2::new(self.state.x, self.state.y),
            velocity: Vec2::new(vx, vy),
            heading_rad: self.state.heading,
            accuracy_m: 0.0,
        }
    }

    /// Velocity over ground, m/s.
    pub fn velocity(&self) -> (f64, f64) {
        let s = &self.state;
        (s.speed * s.heading.cos(), s.speed * s.heading.sin())
    }

    /// One control step: the heading and speed loops run once, with
    /// saturation and rate limits, and the dynamics are integrated over
    /// `control_dt` with the actuators held. Returns the distance travelled.
    ///
    /// Held actuators make surge and yaw linear with constant inputs: with
    /// a = U_max·ε and k = K·δ/U_max, u(t) = a + (u0 − a)·e^(−t/τ_s), and the
    /// yaw rate and heading follow in closed form (see [`Flow`]). Only the
    /// position, ∫u·(cos ψ, sin ψ), is a quadrature: Simpson's rule over the
    /// step, its error under 1e-6 m a step at the model's turn rates (the
    /// Euler sub-steps this replaces were 2 cm off in 6 s).
    pub fn step(&mut self, desired_heading: f64, desired_speed: f64) -> f64 {
        let p = self.params;
        let s = &mut self.state;
        actuate(&p, s, desired_heading, desired_speed);
        let f = &self.flow;
        let h = p.control_dt;
        let a = p.u_max * s.throttle;
        let k = p.yaw_gain / p.u_max * s.rudder;
        let (u0, r0) = (s.speed, s.yaw_rate);
        let (du, r_free) = (u0 - a, r0 - k * a);
        let (mut u, mut turn) = ([0.0; 2], [0.0; 2]);
        for i in 0..2 {
            let t = h * (i + 1) as f64 / 2.0;
            u[i] = a + du * f.es[i];
            turn[i] = k * a * t + r_free * p.yaw_tau * (1.0 - f.ey[i]) + k * du * f.gi[i];
        }
        // Simpson: the velocity at the start, the middle and the end
        let (sin0, cos0) = s.heading.sin_cos();
        let dir = |d: f64| {
            let (sd, cd) = small_sin_cos(d);
            (cos0 * cd - sin0 * sd, sin0 * cd + cos0 * sd)
        };
        let (c1, s1) = dir(turn[0]);
        let (c2, s2) = dir(turn[1]);
        let w = h / 6.0;
        s.x += w * (u0 * cos0 + 4.0 * u[0] * c1 + u[1] * c2);
        s.y += w * (u0 * sin0 + 4.0 * u[0] * s1 + u[1] * s2);
        s.heading = wrap_angle(s.heading + turn[1]);
        s.speed = u[1];
        s.yaw_rate = k * a + r_free * f.ey[1] + k * du * f.g;
        // u ≥ 0 throughout (a ≥ 0, u0 ≥ 0): the distance is ∫u
        a * h + du * f.es_int
    }

    /// True while the rudder is at its limit.
    pub fn rudder_saturated(&self) -> bool {
        self.state.rudder.abs() >= self.params.rudder_max - 1e-9
    }
}

/// The heading and speed loops (eqs 3–4), once a control step: the rudder
/// and throttle commands, saturated and rate-limited.
fn actuate(p: &VesselParams, s: &mut VesselState, desired_heading: f64, desired_speed: f64) {
    // heading loop, eq 4
    let psi_e = wrap_angle(desired_heading - s.heading);
    let d_cmd =
        (p.heading_kp * psi_e - p.heading_kd * s.yaw_rate).clamp(-p.rudder_max, p.rudder_max);
    s.rudder = (s.rudder + (d_cmd - s.rudder).clamp(-p.rudder_rate, p.rudder_rate))
        .clamp(-p.rudder_max, p.rudder_max);
    // speed loop, eq 3
    let u_d = desired_speed.clamp(0.0, p.u_max);
    let e_cmd = (u_d / p.u_max + p.speed_kp * (u_d - s.speed)).clamp(0.0, p.throttle_max);
    s.throttle = (s.throttle + (e_cmd - s.throttle).clamp(-p.throttle_rate, p.throttle_rate))
        .clamp(0.0, p.throttle_max);
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::PI;

    #[test]
    fn reaches_full_speed_and_turns_tightly() {
        let mut v = Vessel::new(VesselParams::default(), 0.0, 0.0, 0.0, 0.0);
        for _ in 0..300 {
            v.step(0.0, 2.0);
        }
        assert!((v.state.speed - 2.0).abs() < 0.05, "{}", v.state.speed);
        // full left rudder at full speed: r ≈ 0.8 rad/s, radius ≈ 2.5 m
        for _ in 0..300 {
            let h = v.state.heading + 1.0;
            v.step(h, 2.0);
        }
        assert!(
            (v.state.yaw_rate - 0.801).abs() < 0.02,
            "{}",
            v.state.yaw_rate
        );
        let radius = v.state.speed / v.state.yaw_rate;
        assert!((radius - 2.5).abs() < 0.1, "{radius}");
    }

    /// Eqs 1–2 as written, integrated by explicit Euler in `n` sub-steps
    /// of the control step after the same actuator update: as `n` grows,
    /// what the closed form must equal.
    fn step_reference(v: &mut Vessel, desired_heading: f64, desired_speed: f64, n: usize) {
        let p = v.params;
        let s = &mut v.state;
        actuate(&p, s, desired_heading, desired_speed);
        let h = p.control_dt / n as f64;
        for _ in 0..n {
            let du = (p.u_max * s.throttle - s.speed) / p.surge_tau;
            let dr = (p.yaw_gain * (s.speed / p.u_max) * s.rudder - s.yaw_rate) / p.yaw_tau;
            let (sin, cos) = s.heading.sin_cos();
            s.x += h * s.speed * cos;
            s.y += h * s.speed * sin;
            s.heading = wrap_angle(s.heading + h * s.yaw_rate);
            s.speed += h * du;
            s.yaw_rate += h * dr;
        }
    }

    #[test]
    fn the_closed_form_step_follows_the_equations() {
        // full rudder both ways, through ±π many times, full speed and
        // stops, for 2 000 steps; with the model's time constants, with
        // equal ones (the limit form), with a long control step
        let equal = VesselParams {
            yaw_tau: 1.5,
            ..VesselParams::default()
        };
        let long = VesselParams {
            control_dt: 0.5,
            ..VesselParams::default()
        };
        for params in [VesselParams::default(), equal, long] {
            let mut v = Vessel::new(params, 0.0, 0.0, 1.0, 0.5);
            for k in 0..2000 {
                let turn = if (k / 300) % 2 == 0 { 2.0 } else { -2.0 };
                let (h, u) = (
                    v.state.heading + turn,
                    if k % 500 < 450 { 2.0 } else { 0.0 },
                );
                // one step from the same state: the reference at sub-steps
                // of 50 µs is within ~1e-6 m of the exact solution
                let mut fine = v;
                step_reference(&mut fine, h, u, (params.control_dt / 5e-5) as usize);
                let d = v.step(h, u);
                let (a, b) = (v.state, fine.state);
                let tol = 1e-5 * params.control_dt / 0.1;
                assert!(
                    (a.x - b.x).abs() < tol && (a.y - b.y).abs() < tol,
                    "step {k}: {a:?} {b:?}"
                );
                assert!(wrap_angle(a.heading - b.heading).abs() < tol, "step {k}");
                assert!((a.speed - b.speed).abs() < tol && (a.yaw_rate - b.yaw_rate).abs() < tol);
                assert!(a.heading > -PI && a.heading <= PI);
                assert!(d >= 0.0 && d <= params.u_max * params.control_dt + 1e-12);
                v.state = b;
            }
        }
    }

    #[test]
    fn initial_state_from_velocity() {
        let v = Vessel::new(VesselParams::default(), 1.0, 2.0, 0.0, -1.0);
        assert!((v.state.heading + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(v.state.speed, 1.0);
        assert_eq!(v.state.throttle, 0.5);
        assert_eq!(v.state.rudder, 0.0);
    }

    proptest! {
        /// Under any guidance, the actuators stay within their limits and
        /// change by at most their rates per control step (eqs 3–4).
        #[test]
        fn actuator_limits_never_exceeded(cmds in proptest::collection::vec((-10.0f64..10.0, -3.0f64..5.0), 1..200), vx in -1.0f64..1.0, vy in -1.0f64..1.0) {
            let p = VesselParams::default();
            let mut v = Vessel::new(p, 0.0, 0.0, vx, vy);
            for (h, u) in cmds {
                let before = v.state;
                v.step(h, u);
                let s = v.state;
                prop_assert!(s.rudder.abs() <= p.rudder_max + 1e-12);
                prop_assert!((s.rudder - before.rudder).abs() <= p.rudder_rate + 1e-12);
                prop_assert!(s.throttle >= 0.0 && s.throttle <= p.throttle_max + 1e-12);
                prop_assert!((s.throttle - before.throttle).abs() <= p.throttle_rate + 1e-12);
                prop_assert!(s.speed <= p.u_max + 1e-9);
                prop_assert!(s.speed >= -1e-9);
            }
        }
    }
}
