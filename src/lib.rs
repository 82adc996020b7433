//! usv-gcs: a MAVLink ground-control mission service that drives a fleet of
//! unmanned surface vehicles over a (growing) polluted water area until it is
//! fully monitored.
//!
//! The heart is [`planner`], the coordinate-coverage method of Zhang et al.
//! (per-vessel binary coverage maps merged between boats within
//! communication range, an anti-flocking field, and virtual targets chosen by
//! a revenue function), run in *centralized-mirror* form on the ground
//! station. [`vessel`] is the USV model with throttle and rudder limits that
//! the simulated boats and the headless [`simulate`] runs share. The planner
//! and the vessel model are pure: no I/O, no clock, no global state.

pub mod api;
pub mod app;
pub mod config;
pub mod geo;
pub mod gnss;
pub mod kinematics;
pub mod link;
pub mod load;
pub mod logging;
pub mod mission;
pub mod planner;
pub mod sim;
pub mod simulate;
pub mod store;
pub mod suite;
pub mod vessel;
pub mod vocab;
