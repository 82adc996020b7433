//! What the simulation found that the issue did not list, each as a test
//! that failed on the code before its fix (the seed that found it in
//! brackets; seeds name schedules of the generator as it was then).

use super::*;
use crate::link::CommandError;
use crate::store::Fault;

/// A rig with one mission over `boats` running for 2 s.
async fn running(kinds: &[Kind], boats: serde_json::Value, fence: Option<bool>) -> Rig {
    let r = rig(kinds, &[spec("one", boats, fence)]).await;
    r.m.start(r.ids[0], now_wait(0.0)).await.unwrap();
    tokio::time::sleep(Duration::from_secs(2)).await;
    r
}

fn released(r: &Rig, id: i64, s: u8) -> Option<String> {
    let st = r.m.status(id)?;
    st.vessels.iter().find(|v| v.sysid == s)?.released.clone()
}

/// A go-to to a boat whose link is down failed after the boat was taken
/// out of its mission: nobody drove it, and the mission's end did not
/// park it (seed 1394). A failed operator command changes nothing: the
/// boat is back in its mission, and the end LOITERs it.
#[test]
fn a_go_to_that_fails_leaves_the_boat_in_its_mission() {
    paused(async {
        let r = running(&[Kind::Good, Kind::Good], serde_json::json!([1, 2]), None).await;
        let id = r.ids[0];
        r.fleet.set_link(2, false);
        let fleet: Fleet = Arc::new(r.fleet.clone());
        let go = fleet.set_mode(2, rover::GUIDED);
        let (left, out) = r.m.outside(2, "operator: go-to", go).await.unwrap();
        assert!(out.is_err(), "the link is down");
        assert!(left.is_some_and(|l| l.now));
        tokio::time::sleep(Duration::from_millis(200)).await;
        assert_eq!(released(&r, id, 2), None, "back in its mission");
        r.fleet.set_link(2, true);
        r.m.abort(id).await.unwrap();
        assert!(r.until_inactive(id, 30.0).await);
        assert_eq!(r.mode(2).0, rover::LOITER, "parked by the mission's end");
    });
}

/// A rejoin into a mission whose loop was ending engaged the boat (GUIDED,
/// armed), then found the loop gone: the boat was left driving on nothing
/// (seed 1919). Now the loop refuses at once and the boat is parked.
#[test]
fn a_rejoin_into_an_ending_mission_parks_the_boat() {
    paused(async {
        let r = running(
            &[Kind::RestoreLooper, Kind::Good],
            serde_json::json!([1, 2]),
            Some(true),
        )
        .await;
        let id = r.ids[0];
        let fleet: Fleet = Arc::new(r.fleet.clone());
        let hold = fleet.set_mode(2, rover::HOLD);
        let (_, out) = r.m.outside(2, "operator: HOLD", hold).await.unwrap();
        out.unwrap();
        // the looper's fence restore keeps the loop's end busy for seconds
        r.m.abort(id).await.unwrap();
        tokio::time::sleep(Duration::from_secs(1)).await;
        assert!(r.m.is_active(id), "still ending");
        assert!(r.m.rejoin(id, 2).await.is_err());
        tokio::time::sleep(Duration::from_millis(500)).await;
        assert_eq!(r.mode(2).0, rover::LOITER, "parked, not left GUIDED");
    });
}

/// A crash between a go-to's take-out and its command stored the boat as
/// the operator's: the restart left it GUIDED on the mission's setpoint
/// (seed 3901). The take-out is stored only once the command went through.
#[test]
fn a_crash_inside_a_go_to_leaves_the_boat_its_missions() {
    paused(async {
        let r = running(&[Kind::Good, Kind::Good], serde_json::json!([1, 2]), None).await;
        let m = r.m.clone();
        let go = tokio::spawn(async move {
            let never = std::future::pending::<Result<(), CommandError>>();
            m.outside(2, "operator: go-to", never).await
        });
        tokio::time::sleep(Duration::from_millis(300)).await;
        go.abort();
        r.m.kill();
        r.store.flush().await.unwrap();
        let m2 = manager(&r.fleet, &r.store);
        m2.recover().await.unwrap();
        tokio::time::sleep(Duration::from_secs(1)).await;
        assert_eq!(r.mode(1).0, rover::LOITER);
        assert_eq!(r.mode(2).0, rover::LOITER, "still its mission's boat");
    });
}

/// After a restart a boat's LOITER failed when its link dropped before
/// the answer, and was never tried again (seed 5092).
#[test]
fn a_restart_tries_a_boats_loiter_again_when_it_is_heard() {
    paused(async {
        let r = running(&[Kind::Good], serde_json::json!([1]), None).await;
        r.m.kill();
        let m2 = manager(&r.fleet, &r.store);
        m2.recover().await.unwrap();
        // the link goes inside the LOITER's round trip
        tokio::time::sleep(Duration::from_millis(20)).await;
        r.fleet.set_link(1, false);
        tokio::time::sleep(Duration::from_secs(2)).await;
        assert_eq!(r.mode(1).0, rover::GUIDED, "not reached");
        r.fleet.set_link(1, true);
        tokio::time::sleep(Duration::from_secs(1)).await;
        assert_eq!(r.mode(1).0, rover::LOITER);
    });
}

/// STOP ALL gave up on a boat whose link dropped inside the command and
/// came back within its window (seed 5674): it is tried again.
#[test]
fn stop_all_tries_again_a_boat_whose_link_blinks() {
    paused(async {
        let r = running(&[Kind::Good], serde_json::json!([1]), None).await;
        let fleet = r.fleet.clone();
        tokio::spawn(async move {
            tokio::time::sleep(Duration::from_millis(20)).await;
            fleet.set_link(1, false);
            tokio::time::sleep(Duration::from_millis(400)).await;
            fleet.set_link(1, true);
        });
        let out = r.m.stop_all(rover::HOLD, None).await;
        assert_eq!(out.done, vec![1], "{:?}", out.failed);
        assert_eq!(r.mode(1).0, rover::HOLD);
    });
}

/// STOP ALL after a restart ended the restart's LOITER-as-heard: a boat
/// out of reach then was left GUIDED when it came back (seed 478). It
/// gets the STOP's mode when it is heard.
#[test]
fn stop_all_after_a_restart_stops_a_boat_heard_later() {
    paused(async {
        let r = running(&[Kind::Good, Kind::Good], serde_json::json!([1, 2]), None).await;
        r.m.kill();
        r.fleet.set_link(2, false);
        let m2 = manager(&r.fleet, &r.store);
        m2.recover().await.unwrap();
        tokio::time::sleep(Duration::from_secs(1)).await;
        let out = m2.stop_all(rover::HOLD, None).await;
        assert_eq!(out.done, vec![1]);
        assert_eq!(r.mode(2).0, rover::GUIDED, "out of reach");
        r.fleet.set_link(2, true);
        tokio::time::sleep(Duration::from_secs(1)).await;
        assert_eq!(r.mode(2).0, rover::HOLD, "stopped as soon as heard");
    });
}

/// A run that ended while the disk was full lost its end: the mission
/// stayed `running` with no loop (no abort, no resume), and the fences it
/// put back stayed owed for good (seed 37). The end is written as soon as
/// the disk takes it, and the boats stay leased until then.
#[test]
fn a_run_that_ends_on_a_full_disk_is_recorded_when_it_has_room() {
    paused(async {
        let r = running(
            &[Kind::Good, Kind::Good],
            serde_json::json!([1, 2]),
            Some(true),
        )
        .await;
        let id = r.ids[0];
        r.store.set_fault(Fault::read_only()).await.unwrap();
        r.m.abort(id).await.unwrap();
        tokio::time::sleep(Duration::from_secs(8)).await;
        assert!(r.m.is_active(id), "its end waits for the disk");
        assert_eq!(r.m.leases().owner(1), Some(id), "its boats stay leased");
        r.store.set_fault(Fault::default()).await.unwrap();
        assert!(r.until_inactive(id, 30.0).await);
        assert_eq!(r.state(0).await, MissionState::Aborted);
        let open = r.store.open_obligations().await.unwrap();
        assert!(open.is_empty(), "{open:?}");
        assert_eq!(r.fence(1), FenceOn::Own);
    });
}

/// A restart on a full disk waited for good on the writer (the flush of
/// what the crash left queued), and a write that failed for one mission
/// kept the next mission's boats from their LOITER (seed 124); an abort
/// before the late mark was refused (seed 1954).
#[test]
fn a_restart_on_a_full_disk_parks_every_boat_and_marks_later() {
    paused(async {
        let one = spec("one", serde_json::json!([1, 2]), None);
        let two = spec("two", serde_json::json!([3, 4]), None);
        let r = rig(&[Kind::Good; 4], &[one, two]).await;
        r.m.start(r.ids[0], now_wait(0.0)).await.unwrap();
        r.m.start(r.ids[1], now_wait(0.0)).await.unwrap();
        tokio::time::sleep(Duration::from_secs(2)).await;
        // the disk fills while the missions run: their rows wait in the
        // writer when the crash comes
        r.store.set_fault(Fault::read_only()).await.unwrap();
        tokio::time::sleep(Duration::from_secs(1)).await;
        r.m.kill();
        let m2 = manager(&r.fleet, &r.store);
        let recovered = tokio::time::timeout(Duration::from_secs(10), m2.recover()).await;
        assert!(matches!(recovered, Ok(Ok(_))), "{recovered:?}");
        tokio::time::sleep(Duration::from_secs(1)).await;
        for s in 1..=4 {
            assert_eq!(r.mode(s).0, rover::LOITER, "vessel {s}");
        }
        assert_eq!(r.state(0).await, MissionState::Running, "not writable yet");
        r.store.set_fault(Fault::default()).await.unwrap();
        // an abort before the mark (seed 1954: "mission 1 is running, not
        // running", and the mark then made it interrupted for good)
        m2.abort(r.ids[0]).await.unwrap();
        tokio::time::sleep(Duration::from_secs(5)).await;
        assert_eq!(r.state(0).await, MissionState::Aborted);
        assert_eq!(r.state(1).await, MissionState::Interrupted);
    });
}
