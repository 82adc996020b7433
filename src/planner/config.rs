//! Every parameter of PLANNER.md §1, with its default, in one serde struct.
//!
//! The field names are the ones `usv-gcs simulate --set NAME=VALUE` and a
//! mission's `planner` object use. Validation names the offending field.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The largest grid a planner will allocate (cells of the final area).
pub const MAX_CELLS: f64 = 50.0e6;
/// Shortest control period, s (50 Hz: faster than any autopilot takes
/// guidance over a telemetry radio).
pub const MIN_DT: f64 = 0.02;
/// Fastest surface vessel the planner plans for, m/s (about 49 kn).
pub const MAX_SPEED_MPS: f64 = 25.0;
/// Largest side of the rectangle, m (the local tangent plane's limit).
pub const MAX_SIDE_M: f64 = 20_000.0;
/// Fastest growth of a rectangle's side, m/s.
pub const MAX_GROWTH_MPS: f64 = 20.0;
/// Most control steps the safety filter rolls a candidate out over.
pub const MAX_ROLLOUT_STEPS: usize = 600;

/// Which form of the action function φ_α (PLANNER.md §2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Action {
    /// `ρ_{h_φ}(z/d_α)·(σ₁(z − d_α) − 1)`: purely repulsive, range [−2, 0].
    #[default]
    Beta,
    /// Ganganath et al.'s sine form; much weaker on σ-norm values.
    Ganganath,
}

/// A rectangle's side lengths in metres. Written as one number for a square
/// or as `[width, height]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Extent {
    /// east–west side, m
    pub w: f64,
    /// north–south side, m
    pub h: f64,
}

impl Extent {
    pub const fn square(side: f64) -> Self {
        Extent { w: side, h: side }
    }
}

#[derive(Serialize, Deserialize)]
#[serde(untagged)]
enum ExtentRepr {
    Square(f64),
    Rect([f64; 2]),
}

impl Serialize for Extent {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        if self.w == self.h {
            ExtentRepr::Square(self.w).serialize(s)
        } else {
            ExtentRepr::Rect([self.w, self.h]).serialize(s)
        }
    }
}

impl<'de> Deserialize<'de> for Extent {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        match ExtentRepr::deserialize(d).map_err(|_| {
            serde::de::Error::custom("expected a side length in metres or [width, height]")
        })? {
            ExtentRepr::Square(s) => Ok(Extent::square(s)),
            ExtentRepr::Rect([w, h]) => Ok(Extent { w, h }),
        }
    }
}

/// The planner's parameters (PLANNER.md §1). Units: metres, seconds, degrees
/// where the name says `_deg`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerConfig {
    /// Grid resolution, m.
    pub cell: f64,
    /// Planner/control period, s.
    pub dt: f64,
    /// Communication range d_c = r_c (neighbours, map merge), m.
    pub d_c: f64,
    /// Sensing radius d_s = r_s, m.
    pub d_s: f64,
    /// Safe (repulsion) distance d_a, m.
    pub d_a: f64,
    /// σ-norm parameter ε.
    pub epsilon: f64,
    /// Bump parameter of the adjacency a_ij.
    pub h_a: f64,
    /// Bump parameter of the action function φ_α.
    pub h_phi: f64,
    /// Range r of a_ij, m; `None` means d_a.
    pub r: Option<f64>,
    pub c1_alpha: f64,
    pub c2_alpha: f64,
    pub c1_gamma: f64,
    pub c2_gamma: f64,
    /// Revenue weight of the distance to the vessel (eq 19).
    pub k1: f64,
    /// Revenue weight of the distance to the current target (eq 19).
    pub k2: f64,
    /// Revenue floor ρ_γ (eq 18).
    pub rho_gamma: f64,
    /// Maximum surge speed, m/s.
    pub u_max: f64,
    /// Throttle limit ε_max.
    pub throttle_max: f64,
    /// Largest throttle change per control step Δε.
    pub throttle_rate: f64,
    /// Rudder limit δ_max, degrees.
    pub rudder_max_deg: f64,
    /// Largest rudder change per control step Δδ, degrees.
    pub rudder_rate_deg: f64,
    /// A target not reached within this many seconds is re-selected and banned.
    pub target_timeout: f64,
    /// Floor of the turn slow-down factor; 1 = no slow-down.
    pub s_min: f64,
    /// Form of the action function.
    pub action: Action,
    /// Initial side length(s) of the centred rectangle, m.
    pub area_initial: Extent,
    /// Final side length(s), m. The grid spans this.
    pub area_final: Extent,
    /// Growth of each side length per second Δd, m/s (0 = static).
    pub growth: f64,
    /// Coverage threshold for completion, fraction.
    pub completion: f64,
    /// The safety filter (BEYOND.md §S): `null` = the method's default (on
    /// for `cells` and `central`, off for `paper`, `shared` and `lawnmower`
    /// so the paper's figures reproduce; live missions turn it on).
    pub safety: Option<bool>,
    /// Separation the safety filter keeps, m.
    pub safe_distance: f64,
    /// Extra distance the filter aims for beyond `safe_distance`, m.
    pub safety_margin: f64,
    /// How far ahead the filter predicts, s.
    pub safety_horizon: f64,
    /// Honest coverage: a boat claims cells within d_s less this many of
    /// its position's standard deviations (see `planner::claim_radius`).
    pub coverage_k: f64,
    /// The position accuracy (per-axis 1σ, m) the methods plan their swath
    /// for: a live mission takes the fleet's reported accuracy at its
    /// start, `simulate` its error model's.
    pub plan_accuracy_m: f64,
    /// The accuracy assumed of a boat that reports none (GPS_RAW_INT
    /// without h_acc), m: a plain receiver's, on the safe side.
    pub default_accuracy_m: f64,
    /// The safety filter keeps `safe_distance` plus this many of a pair's
    /// relative position standard deviation, √(σ_i² + σ_j²).
    pub separation_k: f64,
    /// The safety filter keeps the shore its keep plus this many of the
    /// boat's reported position standard deviation (the distance to a
    /// straight shore errs by one axis' σ).
    pub shore_k: f64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            cell: 0.5,
            dt: 0.1,
            d_c: 20.0,
            d_s: 5.0,
            d_a: 9.5,
            epsilon: 0.1,
            h_a: 0.2,
            h_phi: 0.9,
            r: None,
            c1_alpha: 60.0,
            c2_alpha: 16.0,
            c1_gamma: 30.0,
            c2_gamma: 12.0,
            k1: 0.04,
            k2: 0.01,
            rho_gamma: 0.2,
            u_max: 2.0,
            throttle_max: 1.0,
            throttle_rate: 0.05,
            rudder_max_deg: 30.0,
            rudder_rate_deg: 3.0,
            target_timeout: 10.0,
            s_min: 1.0,
            action: Action::Beta,
            area_initial: Extent::square(30.0),
            area_final: Extent::square(50.0),
            growth: 1.0,
            completion: 0.99,
            safety: None,
            safe_distance: 3.0,
            safety_margin: 1.5,
            safety_horizon: 6.0,
            coverage_k: 1.5,
            plan_accuracy_m: 0.0,
            default_accuracy_m: 2.0,
            separation_k: 1.0,
            shore_k: 2.0,
        }
    }
}

/// A parameter that is out of range or cannot be parsed; names the field.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("planner parameter `{field}`: {message}")]
pub struct ConfigError {
    pub field: String,
    pub message: String,
}

impl ConfigError {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        ConfigError {
            field: field.into(),
            message: message.into(),
        }
    }
}

fn check(field: &str, value: f64, ok: bool, range: &str) -> Result<(), ConfigError> {
    if value.is_finite() && ok {
        Ok(())
    } else {
        Err(ConfigError::new(
            field,
            format!("{value} is out of range: must be {range}"),
        ))
    }
}

impl PlannerConfig {
    /// The radius a boat may claim around it at the accuracy the swath is
    /// planned for, never under a cell, m — of a configuration as given
    /// (`d_s` the sensor's; a planner's own has it already in `d_s`).
    pub fn planned_claim_radius(&self) -> f64 {
        crate::planner::claim_radius(self.d_s, self.coverage_k, self.plan_accuracy_m).max(self.cell)
    }

    /// The vessel model's limits from these settings.
    pub fn vessel_params(&self) -> crate::vessel::VesselParams {
        crate::vessel::VesselParams {
            u_max: self.u_max,
            throttle_max: self.throttle_max,
            throttle_rate: self.throttle_rate,
            rudder_max: self.rudder_max_rad(),
            rudder_rate: self.rudder_rate_rad(),
            control_dt: self.dt,
            ..crate::vessel::VesselParams::default()
        }
    }

    /// The range r of a_ij.
    pub fn adjacency_range(&self) -> f64 {
        self.r.unwrap_or(self.d_a)
    }

    pub fn rudder_max_rad(&self) -> f64 {
        self.rudder_max_deg.to_radians()
    }

    pub fn rudder_rate_rad(&self) -> f64 {
        self.rudder_rate_deg.to_radians()
    }

    /// Names of every parameter, in declaration order.
    pub fn field_names() -> Vec<String> {
        match serde_json::to_value(PlannerConfig::default()) {
            Ok(serde_json::Value::Object(m)) => m.keys().cloned().collect(),
            _ => Vec::new(),
        }
    }

    /// Checks every parameter against the range a real USV and its sensor
    /// can have; the error names the first bad one. These bounds also cap
    /// everything the planner allocates from a parameter (grids by
    /// [`MAX_CELLS`], the safety filter's rollouts by [`MAX_ROLLOUT_STEPS`]).
    // Long on purpose: one physical range check per parameter, in the order of the struct.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let within = |f: &str, v: f64, lo: f64, hi: f64, unit: &str| {
            check(f, v, v >= lo && v <= hi, &format!("in [{lo}, {hi}]{unit}"))
        };
        let above = |f: &str, v: f64, hi: f64, unit: &str| {
            check(f, v, v > 0.0 && v <= hi, &format!("in (0, {hi}]{unit}"))
        };
        let open01 = |f: &str, v: f64| check(f, v, v > 0.0 && v < 1.0, "in (0, 1)");
        within("cell", self.cell, 0.05, 10.0, " m")?;
        within("dt", self.dt, MIN_DT, 1.0, " s")?;
        above("d_c", self.d_c, 10_000.0, " m")?;
        within("d_s", self.d_s, self.cell, 500.0, " m (at least one cell)")?;
        above("d_a", self.d_a, 1_000.0, " m")?;
        above("epsilon", self.epsilon, 10.0, "")?;
        open01("h_a", self.h_a)?;
        open01("h_phi", self.h_phi)?;
        if let Some(r) = self.r {
            above("r", r, 1_000.0, " m")?;
        }
        within("c1_alpha", self.c1_alpha, 0.0, 1e4, "")?;
        within("c2_alpha", self.c2_alpha, 0.0, 1e4, "")?;
        within("c1_gamma", self.c1_gamma, 0.0, 1e4, "")?;
        within("c2_gamma", self.c2_gamma, 0.0, 1e4, "")?;
        above("k1", self.k1, 100.0, "")?;
        within("k2", self.k2, 0.0, 100.0, "")?;
        check(
            "rho_gamma",
            self.rho_gamma,
            (0.0..1.0).contains(&self.rho_gamma),
            "in [0, 1)",
        )?;
        above("u_max", self.u_max, MAX_SPEED_MPS, " m/s")?;
        above("throttle_max", self.throttle_max, 1.0, "")?;
        above("throttle_rate", self.throttle_rate, 1.0, " per step")?;
        check(
            "rudder_max_deg",
            self.rudder_max_deg,
            self.rudder_max_deg > 0.0 && self.rudder_max_deg < 90.0,
            "in (0, 90) degrees",
        )?;
        above(
            "rudder_rate_deg",
            self.rudder_rate_deg,
            90.0,
            " degrees per step",
        )?;
        above("target_timeout", self.target_timeout, 3_600.0, " s")?;
        check(
            "s_min",
            self.s_min,
            (0.0..=1.0).contains(&self.s_min),
            "in [0, 1]",
        )?;
        for (name, e) in [
            ("area_initial", self.area_initial),
            ("area_final", self.area_final),
        ] {
            check(
                name,
                e.w,
                e.w > 0.0 && e.w <= MAX_SIDE_M,
                &format!("in (0, {MAX_SIDE_M}] m (width)"),
            )?;
            check(
                name,
                e.h,
                e.h > 0.0 && e.h <= MAX_SIDE_M,
                &format!("in (0, {MAX_SIDE_M}] m (height)"),
            )?;
        }
        if self.area_initial.w > self.area_final.w || self.area_initial.h > self.area_final.h {
            return Err(ConfigError::new(
                "area_initial",
                format!(
                    "{}×{} m is larger than area_final {}×{} m",
                    self.area_initial.w, self.area_initial.h, self.area_final.w, self.area_final.h
                ),
            ));
        }
        within("growth", self.growth, 0.0, MAX_GROWTH_MPS, " m/s")?;
        check(
            "completion",
            self.completion,
            self.completion > 0.0 && self.completion <= 1.0,
            "in (0, 1]",
        )?;
        within("safe_distance", self.safe_distance, 0.0, 100.0, " m")?;
        within("coverage_k", self.coverage_k, 0.0, 5.0, "")?;
        within("plan_accuracy_m", self.plan_accuracy_m, 0.0, 100.0, " m")?;
        within(
            "default_accuracy_m",
            self.default_accuracy_m,
            0.0,
            100.0,
            " m",
        )?;
        within("separation_k", self.separation_k, 0.0, 5.0, "")?;
        within("shore_k", self.shore_k, 0.0, 5.0, "")?;
        if crate::planner::claim_radius(self.d_s, self.coverage_k, self.plan_accuracy_m) < self.cell
        {
            return Err(ConfigError::new(
                "plan_accuracy_m",
                format!(
                    "{} m: with d_s {} m and coverage_k {} no cell could be claimed as seen (the accuracy must be better than {:.2} m)",
                    self.plan_accuracy_m,
                    self.d_s,
                    self.coverage_k,
                    (self.d_s - self.cell) / self.coverage_k.max(1e-9)
                ),
            ));
        }
        within("safety_margin", self.safety_margin, 0.0, 100.0, " m")?;
        check(
            "safety_horizon",
            self.safety_horizon,
            self.safety_horizon >= self.dt && self.safety_horizon <= 30.0,
            "in [dt, 30] s",
        )?;
        let steps = (self.safety_horizon / self.dt).round();
        if steps > MAX_ROLLOUT_STEPS as f64 {
            return Err(ConfigError::new(
                "safety_horizon",
                format!(
                    "{} s at dt {} s is {steps} control steps; at most {MAX_ROLLOUT_STEPS} (shorten the horizon or lengthen dt)",
                    self.safety_horizon, self.dt
                ),
            ));
        }
        self.check_cells(self.area_final.w, self.area_final.h)
    }

    /// Rejects a cell size that would make a grid over `w`×`h` m larger than
    /// [`MAX_CELLS`].
    pub fn check_cells(&self, w: f64, h: f64) -> Result<(), ConfigError> {
        let cells = (w / self.cell).ceil() * (h / self.cell).ceil();
        if !cells.is_finite() || cells > MAX_CELLS {
            return Err(ConfigError::new(
                "cell",
                format!(
                    "{} m cells over {w}×{h} m make {cells:.3e} cells; at most {MAX_CELLS:.0e} are allowed",
                    self.cell
                ),
            ));
        }
        Ok(())
    }

    /// Sets one parameter from text, as `--set name=value` does. The value is
    /// read as JSON (numbers, `[w, h]`, `null`), or else as a string
    /// (`action=ganganath`). The result is validated.
    pub fn set(&mut self, name: &str, value: &str) -> Result<(), ConfigError> {
        let mut obj = match serde_json::to_value(&*self) {
            Ok(serde_json::Value::Object(m)) => m,
            _ => return Err(ConfigError::new(name, "internal: config is not an object")),
        };
        if !obj.contains_key(name) {
            return Err(ConfigError::new(
                name,
                format!(
                    "unknown parameter; known: {}",
                    PlannerConfig::field_names().join(", ")
                ),
            ));
        }
        let v = serde_json::from_str::<serde_json::Value>(value)
            .unwrap_or_else(|_| serde_json::Value::String(value.to_string()));
        obj.insert(name.to_string(), v);
        let next: PlannerConfig = serde_json::from_value(serde_json::Value::Object(obj))
            .map_err(|e| ConfigError::new(name, format!("cannot use {value:?}: {e}")))?;
        next.validate()?;
        *self = next;
        Ok(())
    }

    /// Reads a TOML document of parameters (unknown keys are errors).
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let cfg: PlannerConfig = toml::from_str(text).map_err(|e| {
            let msg = e.message().to_string();
            let field = msg
                .split('`')
                .nth(1)
                .map(str::to_string)
                .unwrap_or_else(|| "<file>".to_string());
            ConfigError::new(field, msg)
        })?;
        cfg.validate()?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_round_trip() {
        let cfg = PlannerConfig::default();
        cfg.validate().unwrap();
        let json = serde_json::to_string(&cfg).unwrap();
        let back: PlannerConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(cfg, back);
        // partial documents take defaults for the rest
        let part: PlannerConfig = serde_json::from_str(r#"{"k1": 0.05}"#).unwrap();
        assert_eq!(part.k1, 0.05);
        assert_eq!(part.k2, 0.01);
    }

    #[test]
    fn validation_names_the_field() {
        let mut cfg = PlannerConfig::default();
        let e = cfg.set("h_a", "1.5").unwrap_err();
        assert_eq!(e.field, "h_a");
        assert!(e.to_string().contains("(0, 1)"), "{e}");
        assert_eq!(
            cfg,
            PlannerConfig::default(),
            "a rejected value changes nothing"
        );
        assert_eq!(cfg.set("d_s", "0").unwrap_err().field, "d_s");
        assert_eq!(cfg.set("d_s", "-1").unwrap_err().field, "d_s");
        assert_eq!(cfg.set("cell", "0.0001").unwrap_err().field, "cell");
        assert_eq!(cfg.set("nope", "1").unwrap_err().field, "nope");
        assert_eq!(cfg.set("k1", "abc").unwrap_err().field, "k1");
        assert_eq!(
            cfg.set("area_initial", "60").unwrap_err().field,
            "area_initial"
        );
        cfg.set("k1", "0.05").unwrap();
        assert_eq!(cfg.k1, 0.05);
        cfg.set("action", "ganganath").unwrap();
        assert_eq!(cfg.action, Action::Ganganath);
        cfg.set("area_final", "[60, 40]").unwrap();
        assert_eq!(cfg.area_final, Extent { w: 60.0, h: 40.0 });
        cfg.set("r", "12").unwrap();
        assert_eq!(cfg.adjacency_range(), 12.0);
    }

    #[test]
    fn toml_file() {
        let cfg =
            PlannerConfig::from_toml("k1 = 0.05\nd_s = 4.0\naction = \"ganganath\"\n").unwrap();
        assert_eq!(
            (cfg.k1, cfg.d_s, cfg.action),
            (0.05, 4.0, Action::Ganganath)
        );
        let e = PlannerConfig::from_toml("bogus = 1\n").unwrap_err();
        assert!(e.to_string().contains("bogus"), "{e}");
        let e = PlannerConfig::from_toml("h_phi = 2.0\n").unwrap_err();
        assert_eq!(e.field, "h_phi");
    }
}
