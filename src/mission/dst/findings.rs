//! The findings of the "boats always safe" issue, each as a test on the
//! simulated fleet and paused clock (each failed on the code before it:
//! two loops on one boat, the loser of a double start disengaging the
//! winner's boats, an edit accepted under a start, a fence transfer that
//! hung abort and STOP ALL, a fence not put back and forgotten, a cold
//! start refused at the first "Arm:", a restart that validated before it
//! stopped the boats).

use super::*;
use crate::mission::MissionError;

/// A manager over `kinds` with drafts of `specs`; the store's dir and
/// clock keeper must outlive the test.
struct Rig {
    _dir: tempfile::TempDir,
    _clock: tokio::task::JoinHandle<()>,
    fleet: Arc<SimFleet>,
    store: Store,
    m: Missions,
    ids: Vec<i64>,
}

async fn rig(kinds: &[Kind], specs: &[String]) -> Rig {
    let (dir, store, clock) = open_store().await;
    let fleet = SimFleet::new(kinds);
    let m = manager(&fleet, &store);
    let mut ids = Vec::new();
    for (i, s) in specs.iter().enumerate() {
        ids.push(store.insert_mission(&format!("m{i}"), s).await.unwrap().id);
    }
    Rig {
        _dir: dir,
        _clock: clock,
        fleet,
        store,
        m,
        ids,
    }
}

impl Rig {
    fn mode(&self, s: u8) -> (u32, bool) {
        let b = &lock(&self.fleet.boats)[&s];
        (b.view.mode, b.view.armed)
    }

    fn fence(&self, s: u8) -> FenceOn {
        lock(&self.fleet.boats)[&s].fence
    }

    async fn state(&self, i: usize) -> MissionState {
        self.store
            .mission(self.ids[i])
            .await
            .unwrap()
            .unwrap()
            .state
    }

    async fn until_inactive(&self, id: i64, secs: f64) -> bool {
        let deadline = Instant::now() + Duration::from_secs_f64(secs);
        while self.m.is_active(id) && Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        !self.m.is_active(id)
    }
}

fn now_wait(wait_s: f64) -> StartOptions {
    StartOptions {
        partial: false,
        wait_s,
    }
}

/// 1a: two drafts over the same boats started at the same moment: one
/// runs, the other is refused naming the boat, and no boat is in two loops.
#[test]
fn two_drafts_over_the_same_boats_started_at_once_one_runs() {
    paused(async {
        let s = spec("one", serde_json::json!([1, 2, 3]), None);
        let r = rig(&[Kind::Good; 3], &[s.clone(), s]).await;
        let (a, b) = tokio::join!(
            r.m.start(r.ids[0], now_wait(5.0)),
            r.m.start(r.ids[1], now_wait(5.0))
        );
        assert!(a.is_ok() != b.is_ok(), "exactly one runs: {a:?} {b:?}");
        let lost = a.err().or(b.err()).unwrap();
        assert!(
            lost.to_string().contains("vessel 1 is in"),
            "the loser names the boat: {lost}"
        );
        let active = r.m.active_boats();
        assert_eq!(active.len(), 1, "{active:?}");
        for s in 1..=3 {
            assert_eq!(r.mode(s), (rover::GUIDED, true), "the winner drives {s}");
        }
    });
}

/// 1b: the same draft started twice at once: one 200, one 409 at once —
/// and the loser leaves the winner's boats alone (they were put back to
/// MANUAL/disarmed by the loser's failure path).
#[test]
fn a_double_start_leaves_the_winners_boats_engaged() {
    paused(async {
        let s = spec("one", serde_json::json!([1, 2]), None);
        let r = rig(&[Kind::Good; 2], &[s]).await;
        let id = r.ids[0];
        let (a, b) = tokio::join!(r.m.start(id, now_wait(5.0)), r.m.start(id, now_wait(5.0)));
        assert!(a.is_ok() != b.is_ok(), "{a:?} {b:?}");
        let lost = a.err().or(b.err()).unwrap();
        assert!(matches!(lost, MissionError::Conflict(_)), "{lost}");
        assert!(lost.to_string().contains("is starting"), "{lost}");
        tokio::time::sleep(Duration::from_secs(3)).await;
        assert!(r.m.is_active(id));
        assert_eq!(r.state(0).await, MissionState::Running);
        for s in 1..=2 {
            assert_eq!(r.mode(s), (rover::GUIDED, true), "vessel {s} still driven");
        }
        assert_eq!(r.store.run_count(id).await.unwrap(), 1);
    });
}

/// 1c: a PUT while the start waits for readiness is refused (409), and
/// the start runs the version it checked.
#[test]
fn an_edit_while_a_start_waits_is_refused() {
    paused(async {
        let s = spec("one", serde_json::json!([1]), None);
        let r = rig(&[Kind::Flapper], std::slice::from_ref(&s)).await;
        let id = r.ids[0];
        let m = r.m.clone();
        let start = tokio::spawn(async move { m.start(id, now_wait(50.0)).await });
        tokio::time::sleep(Duration::from_secs(2)).await;
        let other = spec("bigger", serde_json::json!([1]), None).replace("60", "600");
        let e = r.m.edit_draft(id, "bigger", &other).await.unwrap_err();
        assert!(e.to_string().contains("is starting"), "{e}");
        let e = r.m.delete(id, MissionState::Draft).await.unwrap_err();
        assert!(e.to_string().contains("is starting"), "{e}");
        start
            .await
            .unwrap()
            .expect("the start goes through once the EKF settles");
        let row = r.store.mission(id).await.unwrap().unwrap();
        assert_eq!(row.spec, s, "the stored draft is the one that runs");
    });
}

/// 2: a boat that loops the fence transfer holds nothing: the start with
/// it fails within its budget, puts every boat back and never completes
/// later; with a boat that loops only the restore, abort ends the run and
/// STOP ALL answers at once, HOLDing every boat.
#[test]
fn a_fence_looper_holds_no_start_no_abort_and_no_stop() {
    paused(async {
        let fenced = spec("fenced", serde_json::json!([1, 2]), Some(true));
        let r = rig(
            &[Kind::Good, Kind::FenceLooper],
            std::slice::from_ref(&fenced),
        )
        .await;
        let t0 = Instant::now();
        let e = r.m.start(r.ids[0], now_wait(0.0)).await.unwrap_err();
        let took = t0.elapsed().as_secs_f64();
        assert!(took <= crate::mission::START_BUDGET_S, "{took} s: {e}");
        assert!(e.to_string().contains("vessel 2"), "{e}");
        for s in 1..=2 {
            assert_eq!(r.mode(s), (rover::HOLD, false), "vessel {s} put back");
        }
        assert_eq!(r.fence(1), FenceOn::Own, "its own fence back");
        tokio::time::sleep(Duration::from_secs(120)).await;
        assert_eq!(
            r.state(0).await,
            MissionState::Draft,
            "never completes later"
        );
        assert!(r.m.leases().leased().is_empty());

        let r = rig(&[Kind::Good, Kind::RestoreLooper], &[fenced]).await;
        let id = r.ids[0];
        r.m.start(id, now_wait(0.0)).await.unwrap();
        tokio::time::sleep(Duration::from_secs(2)).await;
        r.m.abort(id).await.unwrap();
        // the run's end is stuck putting vessel 2's fence back: STOP ALL
        // does not wait for it
        tokio::time::sleep(Duration::from_secs(1)).await;
        let t0 = Instant::now();
        let out = r.m.stop_all(rover::HOLD, None).await;
        assert!(t0.elapsed().as_secs_f64() < 2.0, "{:?}", t0.elapsed());
        assert_eq!(out.done, vec![1, 2], "{out:?}");
        assert!(
            r.until_inactive(id, 60.0).await,
            "the run ends within its deadlines"
        );
        assert_eq!(r.state(0).await, MissionState::Aborted);
        let open = r.store.open_obligations().await.unwrap();
        assert!(
            open.iter().any(|o| o.sysid == 2 && o.kind == "fence"),
            "vessel 2 is owed its fence: {open:?}"
        );
    });
}

/// 3: a fence not put back is a durable obligation: an event, retried
/// when the boat is heard (kept across a restart), and it blocks deleting
/// the mission until met or waived.
#[test]
fn a_fence_not_put_back_is_owed_until_it_is() {
    paused(async {
        let fenced = spec("fenced", serde_json::json!([1, 2]), Some(true));
        let r = rig(&[Kind::Good, Kind::Good], &[fenced]).await;
        let id = r.ids[0];
        let mut bus = r.m.bus().subscribe();
        r.m.start(id, now_wait(0.0)).await.unwrap();
        assert_eq!(r.fence(2), FenceOn::Ours);
        // vessel 2 goes silent just as the mission ends
        r.fleet.set_link(2, false);
        r.m.abort(id).await.unwrap();
        assert!(r.until_inactive(id, 60.0).await);
        assert_eq!(r.fence(1), FenceOn::Own);
        assert_eq!(r.fence(2), FenceOn::Ours);
        let mut told = false;
        while let Ok(p) = bus.try_recv() {
            told |= p.event.row().0 == "fence_not_restored" && p.sysid == Some(2);
        }
        assert!(told, "the operator is told");
        let e = r.m.delete(id, MissionState::Aborted).await.unwrap_err();
        assert!(
            e.to_string().contains("vessel 2 is owed its own geofence"),
            "{e}"
        );
        // a restart: the promise is in the store, not in memory
        r.m.kill();
        let m2 = manager(&r.fleet, &r.store);
        m2.recover().await.unwrap();
        let keeper = tokio::spawn(m2.clone().keep_promises());
        tokio::time::sleep(Duration::from_secs(5)).await;
        assert_eq!(r.fence(2), FenceOn::Ours, "not heard: nothing to do yet");
        r.fleet.set_link(2, true);
        tokio::time::sleep(Duration::from_secs(5)).await;
        assert_eq!(r.fence(2), FenceOn::Own, "put back once heard");
        assert!(r.store.open_obligations().await.unwrap().is_empty());
        assert!(m2.delete(id, MissionState::Aborted).await.unwrap());
        keeper.abort();

        // a boat that never answers again: waived by an operator
        let fenced = spec("fenced", serde_json::json!([1]), Some(true));
        let r = rig(&[Kind::Vanisher], &[fenced]).await;
        let id = r.ids[0];
        r.m.start(id, now_wait(0.0)).await.unwrap();
        r.m.abort(id).await.unwrap();
        assert!(r.until_inactive(id, 60.0).await);
        let open = r.store.open_obligations().await.unwrap();
        let owed = open.iter().find(|o| o.kind == "fence").expect("owed");
        assert!(r.m.delete(id, MissionState::Aborted).await.is_err());
        r.m.waive(owed.id, "operator").await.unwrap();
        assert!(r.m.delete(id, MissionState::Aborted).await.unwrap());
    });
}

/// 4: a cold start of boats whose EKF is settling (pre-arm flapping,
/// "Arm: AHRS…" refusals for 42 s) goes through within its wait instead
/// of failing at the first refusal.
#[test]
fn a_cold_start_waits_for_the_ekf_to_settle() {
    paused(async {
        let s = spec("cold", serde_json::json!([1, 2]), None);
        let r = rig(&[Kind::Flapper, Kind::Flapper], &[s]).await;
        let t0 = Instant::now();
        r.m.start(r.ids[0], now_wait(45.0))
            .await
            .expect("it goes once the EKF has settled");
        let took = t0.elapsed().as_secs_f64();
        assert!((FLAP_S..45.0 + 1.0).contains(&took), "{took} s");
        assert_eq!(r.mode(1), (rover::GUIDED, true));
    });
}

/// 8: after a restart the interrupted boats are LOITERed first, even when
/// their mission no longer validates (the old code failed it first and so
/// never stopped its boats).
#[test]
fn a_restart_stops_the_boats_before_it_validates() {
    paused(async {
        let s = spec("one", serde_json::json!([1]), None);
        let r = rig(&[Kind::Good], &[s]).await;
        let id = r.ids[0];
        r.m.start(id, now_wait(0.0)).await.unwrap();
        tokio::time::sleep(Duration::from_secs(2)).await;
        r.m.kill();
        // the stored spec no longer validates (an older version wrote it)
        let mut bad: serde_json::Value =
            serde_json::from_str(&r.store.mission(id).await.unwrap().unwrap().spec).unwrap();
        bad["planner"] = serde_json::json!({"dt": 1e-9});
        sqlx::query("UPDATE missions SET spec = ? WHERE id = ?")
            .bind(bad.to_string())
            .bind(id)
            .execute(r.store.pool_for_tests())
            .await
            .unwrap();
        assert_eq!(
            r.mode(1),
            (rover::GUIDED, true),
            "left driving by the crash"
        );
        let m2 = manager(&r.fleet, &r.store);
        m2.recover().await.unwrap();
        tokio::time::sleep(Duration::from_secs(1)).await;
        assert_eq!(r.mode(1).0, rover::LOITER, "stopped first");
        m2.validate_stored().await.unwrap();
        assert_eq!(r.state(0).await, MissionState::Failed);
    });
}

/// 1, STOP first: a start under way when STOP ALL is pressed never drives
/// its boats afterwards.
#[test]
fn stop_all_overtakes_a_start_under_way() {
    paused(async {
        let s = spec("one", serde_json::json!([1, 2]), None);
        let r = rig(&[Kind::Good, Kind::Flapper], &[s]).await;
        let id = r.ids[0];
        let m = r.m.clone();
        let start = tokio::spawn(async move { m.start(id, now_wait(50.0)).await });
        tokio::time::sleep(Duration::from_secs(10)).await;
        let out = r.m.stop_all(rover::HOLD, None).await;
        assert_eq!(out.done, vec![1, 2]);
        let e = start.await.unwrap().unwrap_err();
        assert!(e.to_string().contains("STOP ALL"), "{e}");
        tokio::time::sleep(Duration::from_secs(60)).await;
        assert_eq!(r.mode(1).0, rover::HOLD);
        assert_eq!(r.mode(2).0, rover::HOLD);
        assert_eq!(r.state(0).await, MissionState::Draft);
        assert!(lock(&r.fleet.setpoints).is_empty());
    });
}

mod found;
