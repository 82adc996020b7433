//! Bringing boats into a mission and out of it, with one retry policy for
//! everything: GUIDED and armed for a start, a resume and a rejoin; LOITER
//! for a pause, an end, a restart's recovery and a shutdown; the way back to
//! how a boat was found when a start fails; and the wait for boats to be
//! ready to arm.

use std::time::Duration;

use tokio::time::Instant;

use super::MissionError;
use super::events::{EventBus, MissionEvent, Published, Waiting};
use super::fleet::{Fleet, Reply};
use super::spec::{FleetSpec, MissionSpec, Resolved};
use crate::link::VehicleView;
use crate::link::{CommandError, rover};

/// Rounds of retries for each of GUIDED and arming when boats are engaged.
pub const ENGAGE_ROUNDS: usize = 6;
/// How long a start waits for boats to become armable by default, s.
pub const DEFAULT_START_WAIT_S: f64 = 45.0;
/// The longest wait a start may ask for, s (a request times out at 60 s).
pub const MAX_START_WAIT_S: f64 = 50.0;
/// How long a boat must have been armable without a break before a start
/// counts it ready, s: ArduPilot's pre-arm bit flips on and off while its
/// EKF settles (I7).
pub const READY_HOLD_S: f64 = 3.0;
/// Between tries to arm a boat whose autopilot refused for a reason that
/// clears by itself, s.
const ARM_RETRY_S: f64 = 1.0;

/// How a start goes.
#[derive(Clone, Copy, Debug)]
pub struct StartOptions {
    /// Go with the boats that are ready and answer.
    pub partial: bool,
    /// How long to wait for the boats to become armable, s.
    pub wait_s: f64,
}

impl Default for StartOptions {
    fn default() -> Self {
        StartOptions {
            partial: false,
            wait_s: DEFAULT_START_WAIT_S,
        }
    }
}

/// A boat's (mode, armed) when it was found, to put it back.
pub type Before = (u8, Option<(u32, bool)>);

/// The retry policy: up to `rounds` tries (each the link's own bounded
/// retries), 200 ms apart; a clear refusal or an unknown boat is final
/// (silence may be loss, a "no" is not).
async fn retried(rounds: usize, attempt: impl Fn() -> Reply) -> Result<(), CommandError> {
    let mut last = Ok(());
    for _ in 0..rounds.max(1) {
        last = attempt().await;
        match &last {
            Ok(()) => break,
            Err(CommandError::Denied { .. }) | Err(CommandError::UnknownVehicle(_)) => break,
            Err(_) => tokio::time::sleep(Duration::from_millis(200)).await,
        }
    }
    last
}

/// Puts boats in GUIDED and arms them, all at once. Each step gets up to
/// [`ENGAGE_ROUNDS`] rounds, so a lossy link does not fail a start (40 %
/// loss each way: a round succeeds about one time in three). A boat that
/// fails is put back as it was found (disarmed if it was, its old mode);
/// with `partial` the others go on, otherwise they are put back too and the
/// error names every boat that failed and why. Returns the boats engaged.
///
/// With `until`, an autopilot's refusal to arm (its pre-arm checks, "Arm:
/// AHRS…", an EKF still settling) is tried again every second until then:
/// such reasons clear by themselves (I7).
pub async fn engage(
    fleet: &Fleet,
    sysids: &[u8],
    partial: bool,
    until: Option<Instant>,
) -> Result<Vec<u8>, MissionError> {
    let before = states(fleet, sysids);
    // joined, not spawned: a start cut short by its budget stops them all
    let results = futures_util::future::join_all(sysids.iter().map(|&s| async move {
        retried(ENGAGE_ROUNDS, || fleet.set_mode(s, rover::GUIDED)).await?;
        loop {
            let r = retried(ENGAGE_ROUNDS, || fleet.arm(s, true)).await;
            let again = matches!(r, Err(CommandError::Denied { .. }))
                && until.is_some_and(|u| Instant::now() + Duration::from_secs_f64(ARM_RETRY_S) < u);
            if !again {
                break r;
            }
            tokio::time::sleep(Duration::from_secs_f64(ARM_RETRY_S)).await;
        }
    }))
    .await;
    let mut failed = Vec::new();
    let mut engaged = Vec::new();
    for (&s, r) in sysids.iter().zip(results) {
        match r {
            Ok(()) => engaged.push(s),
            Err(e) => failed.push(format!("vessel {s}: {e}")),
        }
    }
    if failed.is_empty() {
        return Ok(engaged);
    }
    let keep = partial && !engaged.is_empty();
    let back: Vec<Before> = before
        .into_iter()
        .filter(|(s, _)| !keep || !engaged.contains(s))
        .collect();
    restore(fleet, &back).await;
    if keep {
        tracing::warn!(failed = %failed.join("; "), ?engaged, "started with the boats that answered");
        return Ok(engaged);
    }
    let hint = if engaged.is_empty() {
        String::new()
    } else {
        format!(
            "; every boat was put back as it was (start with ?partial=true to go with vessels {engaged:?})"
        )
    };
    Err(MissionError::Vessel(format!("{}{hint}", failed.join("; "))))
}

/// LOITER for `sysids`, all at once (a fleet of 100 must not take 100
/// confirmations in a row), one round each: a stop must not wait on a
/// silent boat, and a restart's recovery asks again as boats are heard.
/// Returns the boats that did not confirm, and why.
pub async fn loiter(fleet: &Fleet, sysids: &[u8]) -> Vec<(u8, CommandError)> {
    park(fleet, sysids, rover::LOITER).await
}

/// [`loiter`] with another stopping mode (HOLD after a STOP ALL).
pub async fn park(fleet: &Fleet, sysids: &[u8], mode: u32) -> Vec<(u8, CommandError)> {
    // joined, not spawned: aborting the caller (a resume ending a
    // recovery) stops every LOITER still being retried
    let results = futures_util::future::join_all(
        sysids
            .iter()
            .map(|&s| async move { (s, retried(1, || fleet.set_mode(s, mode)).await) }),
    )
    .await;
    results
        .into_iter()
        .filter_map(|(s, r)| r.err().map(|e| (s, e)))
        .collect()
}

/// Each boat's (mode, armed) now, to put it back later.
pub fn states(fleet: &Fleet, sysids: &[u8]) -> Vec<Before> {
    sysids
        .iter()
        .map(|&s| (s, fleet.view(s).map(|v| (v.mode, v.armed))))
        .collect()
}

/// Puts boats back as they were: disarmed if they were, then their old
/// mode (a boat not known before is told to LOITER).
pub async fn restore(fleet: &Fleet, boats: &[Before]) -> Vec<(u8, String)> {
    let results = futures_util::future::join_all(
        boats
            .iter()
            .map(|&(s, before)| async move { (s, restore_one(fleet, s, before).await) }),
    )
    .await;
    results
        .into_iter()
        .filter_map(|(s, r)| r.err().map(|e| (s, e)))
        .collect()
}

/// One boat back as it was found (see [`restore`]); why not, if it is not.
pub async fn restore_one(fleet: &Fleet, s: u8, before: Option<(u32, bool)>) -> Result<(), String> {
    let (mode, armed) = before.unwrap_or((rover::LOITER, true));
    let Some(now) = fleet.view(s) else {
        return Err(format!("vessel {s} is not heard"));
    };
    let mut failed = Vec::new();
    if !armed && now.armed {
        if let Err(e) = fleet.arm(s, false).await {
            tracing::warn!(sysid = s, error = %e, "could not disarm a boat after a failed start");
            failed.push(e.to_string());
        }
    }
    if now.mode != mode {
        if let Err(e) = fleet.set_mode(s, mode).await {
            tracing::warn!(sysid = s, error = %e, "could not put a boat back in its mode after a failed start");
            failed.push(e.to_string());
        }
    }
    if failed.is_empty() {
        Ok(())
    } else {
        Err(failed.join("; "))
    }
}

/// Why a boat is not ready to arm, or None when it is (heard, with a
/// position, and its autopilot's pre-arm checks passing — a boat whose
/// autopilot does not say counts as ready).
fn not_ready(fleet: &Fleet, s: u8) -> Option<String> {
    let Some(v) = fleet.view(s) else {
        return Some("not heard".into());
    };
    if !v.link_ok() {
        return Some("link lost".into());
    }
    if v.position.is_none() {
        return Some("no position yet".into());
    }
    if v.armable == Some(false) {
        let why = fleet
            .vehicle(s)
            .map(|v| v.readiness.why_not())
            .unwrap_or_default();
        return Some(if why.is_empty() {
            "pre-arm checks failing".into()
        } else {
            why
        });
    }
    None
}

/// Waits until every boat is ready to arm, up to `opts.wait_s`. Every 2 s
/// it tells viewers who holds the start back and why. At the deadline: with
/// `opts.partial` the ready boats, otherwise an error naming the others.
pub async fn wait_ready(
    fleet: &Fleet,
    bus: &EventBus,
    id: i64,
    sysids: &[u8],
    opts: StartOptions,
) -> Result<Vec<u8>, MissionError> {
    let started = Instant::now();
    let wait = opts.wait_s.clamp(0.0, MAX_START_WAIT_S);
    let deadline = started + Duration::from_secs_f64(wait);
    // armable must hold this long (a start with no wait takes what is now)
    let hold = Duration::from_secs_f64(READY_HOLD_S.min(wait));
    let mut ready_since: Vec<Option<Instant>> = vec![None; sysids.len()];
    let mut next_report = started;
    loop {
        let now = Instant::now();
        let waiting: Vec<Waiting> = sysids
            .iter()
            .zip(ready_since.iter_mut())
            .filter_map(|(&s, since)| {
                let Some(why) = not_ready(fleet, s) else {
                    let at = *since.get_or_insert(now);
                    if now.duration_since(at) >= hold {
                        return None;
                    }
                    return Some(Waiting {
                        sysid: s,
                        why: "armable, waiting for it to stay so".into(),
                    });
                };
                *since = None;
                Some(Waiting { sysid: s, why })
            })
            .collect();
        if waiting.is_empty() {
            return Ok(sysids.to_vec());
        }
        if now >= deadline {
            return at_deadline(id, sysids, &waiting, opts);
        }
        if now >= next_report {
            next_report = now + Duration::from_secs(2);
            bus.publish(Published::mission(
                id,
                MissionEvent::StartWaiting {
                    waiting,
                    elapsed_s: now.duration_since(started).as_secs_f64(),
                    deadline_s: opts.wait_s,
                },
            ));
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

fn at_deadline(
    id: i64,
    sysids: &[u8],
    waiting: &[Waiting],
    opts: StartOptions,
) -> Result<Vec<u8>, MissionError> {
    let ready: Vec<u8> = sysids
        .iter()
        .copied()
        .filter(|s| !waiting.iter().any(|w| w.sysid == *s))
        .collect();
    if opts.partial && !ready.is_empty() {
        tracing::warn!(
            mission = id,
            ?waiting,
            "starting without the boats that are not ready"
        );
        return Ok(ready);
    }
    let list: Vec<String> = waiting
        .iter()
        .map(|w| format!("vessel {}: {}", w.sysid, w.why))
        .collect();
    let hint = if ready.is_empty() {
        String::new()
    } else {
        format!(" (start with ?partial=true to go with vessels {ready:?})")
    };
    Err(MissionError::Vessel(format!(
        "not ready after {:.0} s: {}{hint}; nothing was changed",
        opts.wait_s,
        list.join("; ")
    )))
}

/// The boats a start takes: the listed ones (each connected, with a
/// position, in no other mission), or every such boat.
pub fn fleet_for(
    fleet: &Fleet,
    claimed: &[u8],
    spec: &MissionSpec,
) -> Result<Vec<u8>, MissionError> {
    let views = fleet.all_views();
    let ready = |v: &VehicleView| v.link_ok() && v.position.is_some();
    let sysids: Vec<u8> = match &spec.fleet {
        FleetSpec::All => views
            .iter()
            .filter(|v| ready(v) && !claimed.contains(&v.system_id))
            .map(|v| v.system_id)
            .collect(),
        FleetSpec::Ids(ids) => {
            for s in ids {
                let conflict = match views.iter().find(|v| v.system_id == *s) {
                    None => format!("vessel {s} is not connected"),
                    Some(v) if !ready(v) => {
                        format!("vessel {s} is not ready (link lost or no position)")
                    }
                    _ if claimed.contains(s) => {
                        format!("vessel {s} is in another running mission")
                    }
                    _ => continue,
                };
                return Err(MissionError::Conflict(conflict));
            }
            ids.clone()
        }
    };
    if sysids.is_empty() {
        return Err(MissionError::Conflict(
            "no boat is connected and ready".into(),
        ));
    }
    Ok(sysids)
}

/// The boats within the mission's distance of its area. One farther
/// (a wrong origin, a lake on another continent, a boat on its trailer)
/// refuses the start naming every such boat and how far it is; with
/// `partial` the near ones go on.
pub fn near_enough(
    fleet: &Fleet,
    resolved: &Resolved,
    sysids: Vec<u8>,
    partial: bool,
) -> Result<Vec<u8>, MissionError> {
    let limit = resolved.max_distance_m();
    let mut near = Vec::new();
    let mut far = Vec::new();
    for s in sysids {
        let d = fleet
            .view(s)
            .and_then(|v| v.position)
            .map_or(0.0, |p| resolved.distance_to_area(p));
        if d > limit {
            far.push(format!("vessel {s} is {:.1} km away", d / 1000.0));
        } else {
            near.push(s);
        }
    }
    if far.is_empty() || (partial && !near.is_empty()) {
        if !far.is_empty() {
            tracing::warn!(far = %far.join("; "), "starting without the boats far from the area");
        }
        return Ok(near);
    }
    Err(MissionError::Conflict(format!(
        "too far from the mission area (at most {:.1} km, the mission's max_distance_m): {}; nothing was changed",
        limit / 1000.0,
        far.join("; ")
    )))
}

/// The swath a mission plans with follows from how well its boats know
/// where they are (honest coverage, `planner::claim_radius`): unless the
/// mission sets `plan_accuracy_m`, the median of its boats' reported
/// accuracy (`default_accuracy_m` for a boat that reports none). A fleet
/// too inaccurate for its sensor to claim anything is refused, and so is
/// water the error leaves too little of (`spec::water_left`). The area as
/// planned, built once here, is the run's.
pub(super) fn plan_for_accuracy(
    resolved: &mut Resolved,
    fleet: &Fleet,
    sysids: &[u8],
) -> Result<crate::planner::grid::Area, MissionError> {
    if !resolved.spec.planner.contains_key("plan_accuracy_m") {
        accuracy_of_fleet(resolved, fleet, sysids)?;
    }
    let area = resolved.area();
    resolved
        .check_water_left(&area)
        .map_err(MissionError::Vessel)?;
    Ok(area)
}

/// `plan_accuracy_m` from the boats' reports (see [`plan_for_accuracy`]).
fn accuracy_of_fleet(
    resolved: &mut Resolved,
    fleet: &Fleet,
    sysids: &[u8],
) -> Result<(), MissionError> {
    let cfg = &mut resolved.cfg;
    // the boats that say how accurate they are (one whose GPS_RAW_INT has
    // not come yet, or never fills h_acc, says nothing of the others; its
    // own claims are still shrunk for the default); none: the default
    let heard: Vec<VehicleView> = sysids.iter().filter_map(|&s| fleet.view(s)).collect();
    if heard.is_empty() {
        return Ok(());
    }
    let mut acc: Vec<f64> = heard.iter().filter_map(|v| v.accuracy_m).collect();
    if acc.is_empty() {
        acc.push(cfg.default_accuracy_m);
    }
    acc.sort_by(f64::total_cmp);
    cfg.plan_accuracy_m = acc[acc.len() / 2].min(100.0);
    cfg.validate().map_err(|e| {
        MissionError::Vessel(format!(
            "the boats' positions are too uncertain for this mission: {e}"
        ))
    })
}
