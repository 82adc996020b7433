//! The USV model of PLANNER.md §4 (eqs 1–4): a heading loop and a speed loop
//! with throttle/rudder saturation and rate limits (eqs 3–4), first-order
//! surge, first-order Nomoto yaw, and planar kinematics without sway (eq 1),
//! integrated with explicit Euler sub-steps.
//!
//! Shared by the headless simulator and the simulated boats. A real boat has
//! its own autopilot; this model is what the planner's guidance is tested on.

use crate::kinematics::{Observation, Vec2, wrap_angle};

/// Integration sub-step, s.
pub const SUBSTEP_S: f64 = 0.01;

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
    pub params: VesselParams,
    pub state: VesselState,
}

impl Vessel {
    /// A boat at (x, y) moving with velocity (vx, vy) (PLANNER.md §9: speed =
    /// ‖v0‖, heading = atan2(v0), throttle = speed/U_max, rudder 0).
    pub fn new(params: VesselParams, x: f64, y: f64, vx: f64, vy: f64) -> Self {
        let speed = vx.hypot(vy).min(params.u_max);
        let heading = if speed > 0.0 { vy.atan2(vx) } else { 0.0 };
        Vessel {
            params,
            state: VesselState {
                x,
                y,
                heading,
                speed,
                yaw_rate: 0.0,
                rudder: 0.0,
                throttle: (speed / params.u_max).min(params.throttle_max),
            },
        }
    }

    /// What the planner is told about this boat: position, velocity over
    /// ground and heading, from its true state.
    pub fn observation(&self) -> Observation {
        let (vx, vy) = self.velocity();
        Observation {
            position: Vec2::new(self.state.x, self.state.y),
            velocity: Vec2::new(vx, vy),
            heading_rad: self.state.heading,
        }
    }

    /// Velocity over ground, m/s.
    pub fn velocity(&self) -> (f64, f64) {
        let s = &self.state;
        (s.speed * s.heading.cos(), s.speed * s.heading.sin())
    }

    /// One control step: the heading and speed loops run once, with
    /// saturation and rate limits, and the dynamics are integrated over
    /// `control_dt` in sub-steps of [`SUBSTEP_S`] with the actuators held.
    /// Returns the distance travelled.
    pub fn step(&mut self, desired_heading: f64, desired_speed: f64) -> f64 {
        let p = self.params;
        let s = &mut self.state;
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
        let steps = ((p.control_dt / SUBSTEP_S).round() as usize).max(1);
        let h = p.control_dt / steps as f64;
        let mut dist = 0.0;
        // the heading's sine and cosine are carried from sub-step to
        // sub-step by the rotation through h·r (its own sine and cosine by
        // their series: |h·r| ≤ 0.02 rad, so the error is below 1e-15), and
        // taken afresh at every control step; the rollouts of the safety
        // filter run this loop tens of thousands of times a tick
        let (mut sin, mut cos) = s.heading.sin_cos();
        // the actuators are held over the sub-steps: their terms, and the
        // divisions, once
        let (thrust, inv_surge) = (p.u_max * s.throttle, 1.0 / p.surge_tau);
        let (turn, inv_yaw) = (p.yaw_gain / p.u_max * s.rudder, 1.0 / p.yaw_tau);
        for _ in 0..steps {
            let du = (thrust - s.speed) * inv_surge;
            let dr = (turn * s.speed - s.yaw_rate) * inv_yaw;
            s.x += h * s.speed * cos;
            s.y += h * s.speed * sin;
            dist += h * s.speed.abs();
            let a = h * s.yaw_rate;
            s.heading = wrap_small(s.heading + a);
            let a2 = a * a;
            let sa = a * (1.0 - a2 / 6.0 * (1.0 - a2 / 20.0));
            let ca = 1.0 - a2 * (0.5 - a2 / 24.0);
            (sin, cos) = (sin * ca + cos * sa, cos * ca - sin * sa);
            s.speed += h * du;
            s.yaw_rate += h * dr;
        }
        dist
    }

    /// True while the rudder is at its limit.
    pub fn rudder_saturated(&self) -> bool {
        self.state.rudder.abs() >= self.params.rudder_max - 1e-9
    }
}

/// An angle a little outside (−π, π] (a heading plus one sub-step's turn)
/// brought back into it; anything else by [`wrap_angle`].
#[inline]
fn wrap_small(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    if a > PI {
        if a - TAU > -PI {
            a - TAU
        } else {
            wrap_angle(a)
        }
    } else if a <= -PI {
        if a + TAU <= PI {
            a + TAU
        } else {
            wrap_angle(a)
        }
    } else {
        a
    }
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

    /// The sub-steps as eqs 3–4 write them, the heading's sine and cosine
    /// taken afresh each time: what the carried rotation must reproduce.
    fn step_reference(v: &mut Vessel, desired_heading: f64, desired_speed: f64) {
        let p = v.params;
        let s = &mut v.state;
        let psi_e = wrap_angle(desired_heading - s.heading);
        let d_cmd =
            (p.heading_kp * psi_e - p.heading_kd * s.yaw_rate).clamp(-p.rudder_max, p.rudder_max);
        s.rudder = (s.rudder + (d_cmd - s.rudder).clamp(-p.rudder_rate, p.rudder_rate))
            .clamp(-p.rudder_max, p.rudder_max);
        let u_d = desired_speed.clamp(0.0, p.u_max);
        let e_cmd = (u_d / p.u_max + p.speed_kp * (u_d - s.speed)).clamp(0.0, p.throttle_max);
        s.throttle = (s.throttle + (e_cmd - s.throttle).clamp(-p.throttle_rate, p.throttle_rate))
            .clamp(0.0, p.throttle_max);
        let steps = ((p.control_dt / SUBSTEP_S).round() as usize).max(1);
        let h = p.control_dt / steps as f64;
        for _ in 0..steps {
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
    fn the_carried_rotation_follows_the_sub_steps_as_written() {
        // full rudder both ways, through ±π many times, for 2 000 steps
        let mut fast = Vessel::new(VesselParams::default(), 0.0, 0.0, 1.0, 0.5);
        let mut slow = fast;
        for k in 0..2000 {
            let turn = if (k / 300) % 2 == 0 { 2.0 } else { -2.0 };
            let (h, u) = (
                fast.state.heading + turn,
                if k % 500 < 450 { 2.0 } else { 0.0 },
            );
            fast.step(h, u);
            step_reference(&mut slow, h, u);
            let (a, b) = (fast.state, slow.state);
            assert!(
                (a.x - b.x).abs() < 1e-9 && (a.y - b.y).abs() < 1e-9,
                "step {k}: {a:?} {b:?}"
            );
            assert!(wrap_angle(a.heading - b.heading).abs() < 1e-9, "step {k}");
            assert!(a.heading > -PI && a.heading <= PI);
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
