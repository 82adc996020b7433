//! Position error as a receiver and its navigation filter produce it.
//!
//! A boat's reported position is the autopilot's estimate (ArduPilot's
//! GLOBAL_POSITION_INT is its EKF's output): smooth, with an error that
//! wanders slowly — metres over a minute for a plain receiver, centimetres
//! for RTK — not fresh white noise in every report. The model here is that:
//! a first-order Gauss–Markov process (correlation time `tau_s`) smoothed by
//! a second first-order lag of the same time constant, per axis, so the
//! error is continuous with a continuous rate (a navigation filter's output
//! has no corners) and its stationary standard deviation is `sigma_m` per
//! axis. The raw receiver (GPS_RAW_INT) adds a small white jitter on top.

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{RngCore, SeedableRng};

use crate::kinematics::Vec2;

/// How a receiver errs: the per-axis standard deviation of the position
/// error and its correlation time.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Gnss {
    /// Per-axis standard deviation of the position error, m (what the
    /// receiver reports as its horizontal accuracy).
    pub sigma_m: f64,
    /// Correlation time of the error, s.
    pub tau_s: f64,
}

impl Gnss {
    /// No error at all (a simulation's truth).
    pub const NONE: Gnss = Gnss {
        sigma_m: 0.0,
        tau_s: 60.0,
    };
    /// RTK fixed: centimetres, slowly wandering.
    pub const RTK: Gnss = Gnss {
        sigma_m: 0.02,
        tau_s: 60.0,
    };
    /// A plain GNSS receiver through the EKF, open sky.
    pub const STANDARD: Gnss = Gnss {
        sigma_m: 1.0,
        tau_s: 60.0,
    };
    /// Degraded: multipath under a shore's trees, few satellites.
    pub const DEGRADED: Gnss = Gnss {
        sigma_m: 3.0,
        tau_s: 20.0,
    };
    /// Correlation time when only a standard deviation is given, s.
    pub const DEFAULT_TAU_S: f64 = 60.0;
    /// The raw receiver's white jitter, as a share of `sigma_m`.
    pub const RAW_JITTER: f64 = 0.2;

    /// `none`, `rtk`, `standard`, `degraded`, a standard deviation in
    /// metres (`0.5`) or one with its correlation time (`0.5:30`).
    pub fn parse(s: &str) -> Result<Gnss, String> {
        let named = match s.trim() {
            "none" => Some(Gnss::NONE),
            "rtk" => Some(Gnss::RTK),
            "standard" => Some(Gnss::STANDARD),
            "degraded" => Some(Gnss::DEGRADED),
            _ => None,
        };
        if let Some(g) = named {
            return Ok(g);
        }
        let (sigma, tau) = match s.split_once(':') {
            Some((a, b)) => (a, Some(b)),
            None => (s, None),
        };
        let num = |t: &str, what: &str| {
            t.trim()
                .parse::<f64>()
                .map_err(|_| format!("{s:?}: {what} is not a number"))
        };
        let g = Gnss {
            sigma_m: num(sigma, "the standard deviation")?,
            tau_s: match tau {
                Some(t) => num(t, "the correlation time")?,
                None => Gnss::DEFAULT_TAU_S,
            },
        };
        g.validate().map(|()| g)
    }

    /// σ in [0, 100] m, τ in [1, 3600] s.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.sigma_m.is_finite() && (0.0..=100.0).contains(&self.sigma_m)) {
            return Err(format!(
                "GNSS error {} m: must be in [0, 100] m",
                self.sigma_m
            ));
        }
        if !(self.tau_s.is_finite() && (1.0..=3600.0).contains(&self.tau_s)) {
            return Err(format!(
                "GNSS correlation time {} s: must be in [1, 3600] s",
                self.tau_s
            ));
        }
        Ok(())
    }
}

impl std::fmt::Display for Gnss {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}", self.sigma_m, self.tau_s)
    }
}

/// One receiver's error over time (see the module's comment).
#[derive(Clone, Debug)]
pub struct GnssError {
    model: Gnss,
    /// The Gauss–Markov stage and the smoothed error, per axis, m.
    driver: Vec2,
    error: Vec2,
    rng: ChaCha8Rng,
}

impl GnssError {
    /// A receiver that has been running a while (its error drawn from the
    /// stationary process, not starting at zero).
    pub fn new(model: Gnss, seed: u64) -> Self {
        let mut e = GnssError {
            model,
            driver: Vec2::zeros(),
            error: Vec2::zeros(),
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x6e55_0000_0000_0000),
        };
        if model.sigma_m > 0.0 {
            let dt = model.tau_s / 20.0;
            for _ in 0..200 {
                e.step(dt);
            }
        }
        e
    }

    pub fn model(&self) -> Gnss {
        self.model
    }

    /// Advances the error by `dt` s.
    pub fn step(&mut self, dt: f64) {
        let Gnss { sigma_m, tau_s } = self.model;
        if sigma_m <= 0.0 {
            return;
        }
        // the driver's stationary deviation is σ·√2: the lag halves its
        // variance (∫ 2s²τ/(1+ω²τ²)² dω/2π = s²/2)
        let phi = (-dt / tau_s).exp();
        let kick = sigma_m * std::f64::consts::SQRT_2 * (1.0 - phi * phi).sqrt();
        let g = Vec2::new(self.gauss(), self.gauss());
        self.driver = self.driver * phi + g * kick;
        let a = 1.0 - (-dt / tau_s).exp();
        self.error += (self.driver - self.error) * a;
    }

    /// The position error now (estimate − truth), m east and north.
    pub fn offset(&self) -> Vec2 {
        self.error
    }

    /// The error's rate, m/s (the estimate's velocity − the true one).
    pub fn rate(&self) -> Vec2 {
        (self.driver - self.error) / self.model.tau_s
    }

    /// A raw receiver's white jitter for one report, m.
    pub fn jitter(&mut self) -> Vec2 {
        let s = self.model.sigma_m * Gnss::RAW_JITTER;
        Vec2::new(self.gauss(), self.gauss()) * s
    }

    fn gauss(&mut self) -> f64 {
        gauss(&mut self.rng)
    }
}

/// A standard normal draw (Box–Muller).
pub fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    let u1 = ((rng.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64;
    let u2 = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The error's spread is the model's σ, it wanders over τ (not from
    /// report to report), and it is smooth: over 100 s at 10 Hz a 2 m
    /// error with τ = 30 s travels about 8 m (its rate's deviation is σ/τ
    /// an axis), where white noise of the same σ would add 3.5 km.
    #[test]
    fn the_error_wanders_slowly_with_the_models_spread() {
        let g = Gnss {
            sigma_m: 2.0,
            tau_s: 30.0,
        };
        let (mut sum2, mut n) = (0.0, 0usize);
        let mut lag1 = 0.0;
        let mut travelled = 0.0;
        for seed in 0..40 {
            let mut e = GnssError::new(g, seed);
            let mut prev = e.offset();
            for k in 0..3000 {
                e.step(0.1);
                let o = e.offset();
                sum2 += o.norm_squared() / 2.0;
                lag1 += o.dot(&prev) / 2.0;
                n += 1;
                if seed == 0 && k < 1000 {
                    travelled += (o - prev).norm();
                }
                prev = o;
            }
        }
        let sigma = (sum2 / n as f64).sqrt();
        assert!((sigma - 2.0).abs() < 0.3, "σ = {sigma:.2}");
        // a step apart the error is nearly the same
        assert!(lag1 / sum2 > 0.999, "correlation {:.4}", lag1 / sum2);
        assert!(travelled < 25.0, "the error ran {travelled:.1} m in 100 s");
    }

    #[test]
    fn presets_and_numbers_parse_and_bad_ones_are_refused() {
        assert_eq!(Gnss::parse("rtk").unwrap(), Gnss::RTK);
        assert_eq!(Gnss::parse("0.5").unwrap().sigma_m, 0.5);
        assert_eq!(Gnss::parse("2:30").unwrap().tau_s, 30.0);
        for bad in ["-1", "nan", "1:0", "fast", "2:x", "1e9"] {
            assert!(Gnss::parse(bad).is_err(), "{bad}");
        }
    }
}
