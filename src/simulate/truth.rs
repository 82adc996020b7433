//! The truth of a run with position error (issue 16): what the planner
//! is told of each boat (the truth and its receiver's error), and what the
//! sensors really saw along the true tracks, beside what was claimed.

use serde::Serialize;

use super::RunSpec;
use crate::planner::{FastMaps, MapEngine, Observation, Planner, PlannerConfig, Vec2};
use crate::vessel::Vessel;

/// Claimed against true coverage (issue 16): the claims are the planner's
/// map, built from reported positions with the footprint shrunk for their
/// accuracy; the truth is the sensor's full footprint along the true track.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Honesty {
    /// The receivers' error, per-axis σ, m.
    pub sigma_m: f64,
    /// True coverage of the final area when completion was declared, and
    /// what was claimed then.
    pub true_at_t99: Option<f64>,
    pub claimed_at_t99: Option<f64>,
    /// True coverage of the final area at the end.
    pub true_final: f64,
    /// When the true coverage reached the completion threshold, s.
    pub true_t99: Option<f64>,
    /// The fleet's path length from the filtered reported tracks, m (the
    /// true one is `path_length_total`).
    pub reported_path_m: f64,
}

/// The truth of a run with position error: each boat's receiver error,
/// the filtered reported tracks, and a map of what the sensors really saw.
pub(super) struct Truth {
    errors: Vec<crate::gnss::GnssError>,
    filters: Vec<crate::mission::metrics::TrackFilter>,
    reported_path: f64,
    /// One map for the fleet, sensed along the true track (None without
    /// error: the truth is the claim).
    seen: Option<FastMaps>,
    at_t99: Option<f64>,
    claimed_at_t99: Option<f64>,
    true_t99: Option<f64>,
    points: Vec<Option<Vec2>>,
    radius: Vec<f64>,
    added: Vec<usize>,
}

impl Truth {
    pub(super) fn new(spec: &RunSpec, planner: &Planner<FastMaps>, n: usize) -> Self {
        let noisy = spec.gnss.sigma_m > 0.0;
        Truth {
            errors: (0..n)
                .map(|i| crate::gnss::GnssError::new(spec.gnss, spec.seed * 1000 + i as u64))
                .collect(),
            filters: vec![Default::default(); n],
            reported_path: 0.0,
            seen: noisy.then(|| FastMaps::new(planner.area().geom, n, true)),
            at_t99: None,
            claimed_at_t99: None,
            true_t99: None,
            points: vec![None; n],
            radius: vec![spec.cfg.d_s; n],
            added: vec![0; n],
        }
    }

    /// What the planner is told of each boat: the truth and its receiver's
    /// error (the truth itself without one).
    pub(super) fn observe(
        &mut self,
        t: f64,
        boats: &[Vessel],
        obs: &mut [Option<Observation>],
        dt: f64,
    ) {
        for ((o, b), i) in obs.iter_mut().zip(boats).zip(0..) {
            let mut ob = b.observation();
            if self.seen.is_some() {
                let e = &mut self.errors[i];
                e.step(dt);
                ob.position += e.offset();
                ob.velocity += e.rate();
                ob.accuracy_m = e.model().sigma_m;
            }
            let (_, moved) = self.filters[i].update(
                t,
                [ob.position.x, ob.position.y],
                [ob.velocity.x, ob.velocity.y],
            );
            self.reported_path += moved;
            *o = Some(ob);
        }
    }

    /// The true footprint this tick; when completion is declared, how much
    /// was really seen.
    pub(super) fn note(
        &mut self,
        t: f64,
        boats: &[Vessel],
        planner: &Planner<FastMaps>,
        cfg: &PlannerConfig,
        complete: bool,
    ) {
        if complete && self.claimed_at_t99.is_none() {
            self.claimed_at_t99 = Some(planner.coverage().of_final);
        }
        let Some(seen) = self.seen.as_mut() else {
            if complete && self.at_t99.is_none() {
                self.at_t99 = Some(planner.coverage().of_final);
                self.true_t99 = Some(t);
            }
            return;
        };
        for (p, b) in self.points.iter_mut().zip(boats) {
            *p = Some(Vec2::new(b.state.x, b.state.y));
        }
        seen.sense(planner.area(), &self.points, &self.radius, &mut self.added);
        let fin = planner.area().final_count().max(1) as f64;
        let now = seen.union_count() as f64 / fin;
        if complete && self.at_t99.is_none() {
            self.at_t99 = Some(now);
        }
        if self.true_t99.is_none() && planner.area().is_final() && now >= cfg.completion {
            self.true_t99 = Some(t);
        }
    }

    pub(super) fn result(&self, planner: &Planner<FastMaps>) -> Honesty {
        let fin = planner.area().final_count().max(1) as f64;
        Honesty {
            sigma_m: self.errors.first().map_or(0.0, |e| e.model().sigma_m),
            true_at_t99: self.at_t99,
            claimed_at_t99: self.claimed_at_t99,
            true_final: self.seen.as_ref().map_or(planner.coverage().of_final, |s| {
                s.union_count() as f64 / fin
            }),
            true_t99: self.true_t99,
            reported_path_m: self.reported_path,
        }
    }
}
