//! The low-battery alarm: every boat heard is watched; one at or under the
//! alarm level is an event (in its mission's log if it is in one) once per
//! crossing, re-armed when it is 5 points above again (a charged or swapped
//! battery). With `rtl` the boat is also taken out of its mission (the
//! planner gives its work to the rest) and sent home.

use std::collections::HashSet;
use std::time::Duration;

use tokio_util::sync::CancellationToken;

use super::events::{MissionEvent, Published};
use super::manager::Missions;
use crate::link::{Link, LinkStatus, rover};

/// When a battery is low, and what is done then.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BatteryPolicy {
    /// Remaining charge at or under which the alarm is raised, percent
    /// (0: never).
    pub low_pct: f64,
    /// Take the boat out of its mission and RTL it.
    pub rtl: bool,
}

impl Default for BatteryPolicy {
    fn default() -> Self {
        BatteryPolicy {
            low_pct: 25.0,
            rtl: false,
        }
    }
}

/// Points above the alarm level at which a boat's alarm is re-armed.
const REARM_PCT: f64 = 5.0;

/// Which boats the alarm is raised for now: `alarmed` is kept between
/// calls; the boats newly under the level are returned.
pub fn crossings(
    policy: &BatteryPolicy,
    levels: impl IntoIterator<Item = (u8, i8)>,
    alarmed: &mut HashSet<u8>,
) -> Vec<(u8, i8)> {
    let mut new = Vec::new();
    if policy.low_pct <= 0.0 {
        return new;
    }
    for (id, pct) in levels {
        // MAVLink's -1: the autopilot does not know
        if pct < 0 {
            continue;
        }
        let p = f64::from(pct);
        if p <= policy.low_pct {
            if alarmed.insert(id) {
                new.push((id, pct));
            }
        } else if p >= policy.low_pct + REARM_PCT {
            alarmed.remove(&id);
        }
    }
    new
}

/// Watches every boat's battery once a second until `stop`.
pub async fn watch(link: Link, missions: Missions, policy: BatteryPolicy, stop: CancellationToken) {
    let mut alarmed = HashSet::new();
    let mut every = tokio::time::interval(Duration::from_secs(1));
    every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            _ = every.tick() => {}
            _ = stop.cancelled() => return,
        }
        let levels = link
            .vehicles()
            .into_iter()
            .filter(|v| v.link != LinkStatus::Lost)
            .filter_map(|v| Some((v.system_id, v.battery_remaining_pct?)));
        for (id, pct) in crossings(&policy, levels.collect::<Vec<_>>(), &mut alarmed) {
            tracing::warn!(sysid = id, remaining_pct = pct, "battery low");
            let mut sent_home = false;
            if policy.rtl {
                let why = format!("battery low: {pct} %");
                let home = link.set_mode(id, rover::RTL);
                sent_home = matches!(missions.outside(id, &why, home).await, Ok((_, Ok(()))));
            }
            let event = MissionEvent::BatteryLow {
                remaining_pct: pct,
                threshold_pct: policy.low_pct,
                sent_home,
            };
            let p = match missions.mission_of(id) {
                Some(m) => Published::mission(m, event),
                None => Published::global(None, event),
            };
            missions.bus().publish(p.boat(Some(id)));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_alarm_is_raised_once_per_crossing() {
        let p = BatteryPolicy::default();
        let mut on = HashSet::new();
        assert!(crossings(&p, [(1, 80), (2, -1)], &mut on).is_empty());
        assert_eq!(crossings(&p, [(1, 25)], &mut on), vec![(1, 25)]);
        // still low, and a flicker above: no second alarm
        assert!(crossings(&p, [(1, 24), (1, 27), (1, 20)], &mut on).is_empty());
        // re-armed 5 points above, then low again
        assert!(crossings(&p, [(1, 30)], &mut on).is_empty());
        assert_eq!(crossings(&p, [(1, 10)], &mut on), vec![(1, 10)]);
        let off = BatteryPolicy {
            low_pct: 0.0,
            rtl: false,
        };
        assert!(crossings(&off, [(1, 0)], &mut HashSet::new()).is_empty());
    }
}
