//! The manager against a fake fleet and a real (temporary) store.

use std::collections::BTreeMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use tokio::sync::broadcast;

use super::*;
use crate::geo::LatLon;
use crate::link::{CommandError, LinkEvent, LinkStatus, Setpoint, VehicleState, VehicleView};
use crate::mission::fleet::{FleetPort, Reply};

/// Boats that do what they are told at once (or refuse GUIDED, if listed).
struct FakeFleet {
    boats: Mutex<BTreeMap<u8, VehicleView>>,
    refuse_guided: Vec<u8>,
    setpoints: Mutex<Vec<u8>>,
    events: broadcast::Sender<LinkEvent>,
}

impl FakeFleet {
    fn new(sysids: &[u8], refuse_guided: Vec<u8>) -> Arc<FakeFleet> {
        let boats = sysids
            .iter()
            .map(|&s| {
                let v = VehicleView {
                    system_id: s,
                    link: LinkStatus::Ok,
                    mode: rover::HOLD,
                    armed: false,
                    position: Some(LatLon::new(22.5, 113.9 + s as f64 * 1e-5)),
                    velocity_north_mps: 0.0,
                    velocity_east_mps: 0.0,
                    heading_deg: Some(0.0),
                    position_age_s: 0.1,
                    heartbeat_age_s: 0.1,
                    armable: Some(true),
                    accuracy_m: None,
                };
                (s, v)
            })
            .collect();
        Arc::new(FakeFleet {
            boats: Mutex::new(boats),
            refuse_guided,
            setpoints: Mutex::new(Vec::new()),
            events: broadcast::channel(16).0,
        })
    }

    fn mode(&self, s: u8) -> (u32, bool) {
        let b = lock(&self.boats)[&s];
        (b.mode, b.armed)
    }

    fn change(&self, s: u8, f: impl FnOnce(&mut VehicleView)) -> Reply {
        let r = match lock(&self.boats).get_mut(&s) {
            Some(v) => {
                f(v);
                Ok(())
            }
            None => Err(CommandError::UnknownVehicle(s)),
        };
        Box::pin(async move { r })
    }
}

impl FleetPort for FakeFleet {
    fn views(&self, sysids: &[u8], out: &mut Vec<Option<VehicleView>>) {
        let boats = lock(&self.boats);
        out.clear();
        out.extend(sysids.iter().map(|s| boats.get(s).copied()));
    }
    fn all_views(&self) -> Vec<VehicleView> {
        lock(&self.boats).values().copied().collect()
    }
    fn vehicle(&self, _: u8) -> Option<VehicleState> {
        None
    }
    fn set_mode(&self, s: u8, mode: u32) -> Reply {
        if mode == rover::GUIDED && self.refuse_guided.contains(&s) {
            let e = CommandError::Denied {
                sysid: s,
                command: "DO_SET_MODE".into(),
                result: "DENIED".into(),
                reason: None,
            };
            return Box::pin(async move { Err(e) });
        }
        self.change(s, |v| v.mode = mode)
    }
    fn arm(&self, s: u8, arm: bool) -> Reply {
        self.change(s, |v| v.armed = arm)
    }
    fn send_setpoint(&self, s: u8, _: Setpoint) {
        lock(&self.setpoints).push(s);
    }
    fn send_guided_speed(&self, _: u8, _: f32) {}
    fn events(&self) -> broadcast::Receiver<LinkEvent> {
        self.events.subscribe()
    }
    fn open_run_log(&self, _: i64, _: &std::path::Path, _: &[u8]) -> std::io::Result<()> {
        Ok(())
    }
    fn close_run_log(&self, _: i64) {}
}

fn spec(vessels: &[u8]) -> String {
    serde_json::json!({
        "name": "fake", "origin": {"lat": 22.5, "lon": 113.9},
        "area": {"type": "rectangle", "initial": 200, "final": 200, "growth": 0},
        "fleet": vessels,
    })
    .to_string()
}

async fn setup(
    boats: &[u8],
    refuse: Vec<u8>,
) -> (tempfile::TempDir, Arc<FakeFleet>, Store, Missions, i64) {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(&dir.path().join("m.db")).await.unwrap();
    let fake = FakeFleet::new(boats, refuse);
    let fleet: Fleet = fake.clone();
    let m = Missions::on(
        fleet,
        store.clone(),
        5.0,
        tokio::runtime::Handle::current(),
        None,
    );
    let spec: MissionSpec = serde_json::from_str(&spec(boats)).unwrap();
    let text = serde_json::to_string(&spec).unwrap();
    let row = store.insert_mission("fake", &text).await.unwrap();
    (dir, fake, store, m, row.id)
}

async fn state(store: &Store, id: i64) -> MissionState {
    store.mission(id).await.unwrap().unwrap().state
}

fn no_wait() -> StartOptions {
    StartOptions {
        partial: false,
        wait_s: 0.0,
    }
}

/// start → pause → resume → abort: the boats, the stored states, the
/// events on the bus, and the loop gone from the registry at the end.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_mission_through_its_lifecycle() {
    let (_dir, fake, store, m, id) = setup(&[1, 2], vec![]).await;
    let mut bus = m.bus().subscribe();
    m.act(id, Lifecycle::Start, no_wait()).await.unwrap();
    assert!(m.is_active(id));
    assert_eq!(state(&store, id).await, MissionState::Running);
    assert_eq!(fake.mode(1), (rover::GUIDED, true));
    assert_eq!(fake.mode(2), (rover::GUIDED, true));
    let again = m.act(id, Lifecycle::Start, no_wait()).await.unwrap_err();
    assert!(matches!(again, MissionError::Conflict(_)), "{again}");
    // the loop drives the boats
    let deadline = Instant::now() + Duration::from_secs(10);
    while lock(&fake.setpoints).len() < 4 && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert!(lock(&fake.setpoints).len() >= 4);

    m.act(id, Lifecycle::Pause, no_wait()).await.unwrap();
    assert_eq!(fake.mode(1).0, rover::LOITER);
    assert_eq!(state(&store, id).await, MissionState::Paused);
    assert_eq!(m.status(id).unwrap().state, MissionState::Paused);
    let twice = m.act(id, Lifecycle::Pause, no_wait()).await.unwrap_err();
    assert!(twice.to_string().contains("already paused"), "{twice}");

    m.act(id, Lifecycle::Resume, no_wait()).await.unwrap();
    assert_eq!(fake.mode(2), (rover::GUIDED, true));
    assert_eq!(state(&store, id).await, MissionState::Running);

    m.act(id, Lifecycle::Abort, no_wait()).await.unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    while m.is_active(id) && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert!(!m.is_active(id), "the ended loop left the registry");
    assert_eq!(state(&store, id).await, MissionState::Aborted);
    assert_eq!(fake.mode(1).0, rover::LOITER);
    let run = store.latest_run(id).await.unwrap().unwrap();
    assert_eq!(run.state, MissionState::Aborted);
    let report: serde_json::Value = serde_json::from_str(&run.report.unwrap()).unwrap();
    assert_eq!(report["state"], "aborted");
    assert_eq!(report["vessels"], serde_json::json!([1, 2]));

    let mut kinds = Vec::new();
    while let Ok(p) = bus.try_recv() {
        kinds.push(p.event.row().0);
    }
    for k in ["started", "paused", "resumed", "aborted"] {
        assert!(kinds.iter().any(|x| x == k), "{k} missing from {kinds:?}");
    }
    let after = m.act(id, Lifecycle::Resume, no_wait()).await.unwrap_err();
    assert!(after.to_string().contains("aborted"), "{after}");
}

/// One boat refuses GUIDED: the start fails naming it, the other boat is
/// put back as it was, the mission stays a draft and no loop runs.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_refused_start_changes_nothing() {
    let (_dir, fake, store, m, id) = setup(&[1, 2], vec![2]).await;
    let e = m.start(id, no_wait()).await.unwrap_err();
    assert!(e.to_string().contains("vessel 2"), "{e}");
    assert_eq!(fake.mode(1), (rover::HOLD, false));
    assert_eq!(fake.mode(2), (rover::HOLD, false));
    assert_eq!(state(&store, id).await, MissionState::Draft);
    assert!(!m.is_active(id));
    assert!(store.latest_run(id).await.unwrap().is_none());
    // with partial, it goes with the boat that answered
    let opts = StartOptions {
        partial: true,
        wait_s: 0.0,
    };
    m.start(id, opts).await.unwrap();
    assert_eq!(fake.mode(1), (rover::GUIDED, true));
    assert_eq!(fake.mode(2), (rover::HOLD, false));
    m.shutdown().await;
    assert_eq!(state(&store, id).await, MissionState::Interrupted);
    assert_eq!(
        fake.mode(1).0,
        rover::LOITER,
        "a shutdown LOITERs the boats"
    );
}

/// Issue 31: boats whose receivers err by 3 m on a 14 m channel kept their
/// targets 9 m from each bank (no water left) and sat there; the start is
/// refused by name and changes nothing. With 0.5 m receivers it starts.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_start_the_receivers_leave_no_water_for_is_refused() {
    let (_dir, fake, store, m, _) = setup(&[1, 2], vec![]).await;
    let (lat, lon): (f64, f64) = (22.5, 113.9);
    let (dn, de) = (7.0 / 111_320.0, 40.0 / (111_320.0 * lat.to_radians().cos()));
    let ring = [
        [lon - de, lat - dn],
        [lon + de, lat - dn],
        [lon + de, lat + dn],
        [lon - de, lat + dn],
    ];
    let text = serde_json::json!({"name": "channel", "origin": {"lat": lat, "lon": lon},
        "area": {"type": "polygon", "coordinates": ring}, "fleet": [1, 2]})
    .to_string();
    let spec: MissionSpec = serde_json::from_str(&text).unwrap();
    let row = store
        .insert_mission("channel", &serde_json::to_string(&spec).unwrap())
        .await
        .unwrap();
    for s in [1, 2] {
        drop(fake.change(s, |v| v.accuracy_m = Some(3.0)));
    }
    let e = m.start(row.id, no_wait()).await.unwrap_err();
    assert!(
        e.to_string().contains("position error (σ 3.0 m)")
            && e.to_string().contains("no navigable water"),
        "{e}"
    );
    assert_eq!(fake.mode(1), (rover::HOLD, false));
    assert_eq!(state(&store, row.id).await, MissionState::Draft);
    assert!(store.latest_run(row.id).await.unwrap().is_none());
    for s in [1, 2] {
        drop(fake.change(s, |v| v.accuracy_m = Some(0.5)));
    }
    m.start(row.id, no_wait()).await.unwrap();
    assert_eq!(fake.mode(1), (rover::GUIDED, true));
    m.shutdown().await;
}

/// After a restart the interrupted mission resumes from its snapshot, and
/// a boat found in another mode stays out of it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn recovery_and_resume() {
    let (_dir, fake, store, m, id) = setup(&[1, 2], vec![]).await;
    m.start(id, no_wait()).await.unwrap();
    tokio::time::sleep(Duration::from_millis(600)).await;
    m.kill();
    let fleet: Fleet = fake.clone();
    let m2 = Missions::on(
        fleet,
        store.clone(),
        5.0,
        tokio::runtime::Handle::current(),
        None,
    );
    assert_eq!(m2.recover().await.unwrap(), vec![id]);
    assert_eq!(state(&store, id).await, MissionState::Interrupted);
    let deadline = Instant::now() + Duration::from_secs(10);
    while fake.mode(2).0 != rover::LOITER && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert_eq!(fake.mode(2).0, rover::LOITER, "recovery LOITERs the boats");
    // someone takes boat 2 meanwhile
    let _ = fake.set_mode(2, rover::MANUAL).await;
    m2.resume(id).await.unwrap();
    assert_eq!(state(&store, id).await, MissionState::Running);
    let st = m2.status(id).unwrap();
    assert!(st.vessels[1].released.is_some(), "{:?}", st.vessels);
    assert_eq!(fake.mode(2).0, rover::MANUAL, "not engaged again");
    assert_eq!(fake.mode(1), (rover::GUIDED, true));
    m2.shutdown().await;
}
