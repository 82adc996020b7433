//! Tests against real, independently written MAVLink peers: pymavlink
//! scripts (a boat and a ground station) and MAVProxy. They need the Python
//! venv that `tests/run` creates under `target/pyenv`; under plain
//! `cargo test` without it they are skipped with a message, and under
//! `tests/run` (USV_GCS_REQUIRE_PEERS=1) a missing venv is a failure.

mod common;

use std::path::PathBuf;
use std::process::Stdio;
use std::time::{Duration, Instant};

use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::process::{Child, Command};
use usv_gcs::geo::{LatLon, LocalFrame};
use usv_gcs::link::{
    EndpointConfig, Link, LinkConfig, LinkStatus, Setpoint, SigningConfig, SigningKey, rover,
};
use usv_gcs::sim::{SimConfig, SimFleet};

use common::python;

fn script(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/peers")
        .join(name)
}

fn spawn(py: &PathBuf, args: &[String]) -> Child {
    Command::new(py)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .expect("start python")
}

async fn wait_for(what: &str, secs: f64, mut ok: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs_f64(secs);
    while !ok() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

async fn output_of(child: Child, secs: u64) -> (bool, String, String) {
    let out = tokio::time::timeout(Duration::from_secs(secs), child.wait_with_output())
        .await
        .expect("peer script did not finish in time")
        .expect("peer script output");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).to_string(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

/// MAVProxy, headless, listening on a free UDP port, with its console on
/// a pipe and its output collected.
struct MavProxy {
    _child: Child,
    stdin: tokio::process::ChildStdin,
    log: std::sync::Arc<std::sync::Mutex<String>>,
    port: u16,
    dir: tempfile::TempDir,
}

impl MavProxy {
    fn start(py: &std::path::Path) -> MavProxy {
        let mavproxy = py.parent().unwrap().join("mavproxy.py");
        assert!(mavproxy.exists(), "MAVProxy missing in the venv");
        let dir = tempfile::tempdir().unwrap();
        // MAVProxy cannot report a port it chose: take a free one from the OS
        let port = std::net::UdpSocket::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let mut child = Command::new(py)
            .arg(&mavproxy)
            .arg(format!("--master=udpin:127.0.0.1:{port}"))
            .arg(format!("--state-basedir={}", dir.path().display()))
            .current_dir(dir.path())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .kill_on_drop(true)
            .spawn()
            .unwrap();
        let stdin = child.stdin.take().unwrap();
        let out = child.stdout.take().unwrap();
        let log = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
        let log2 = log.clone();
        tokio::spawn(async move {
            let mut r = BufReader::new(out);
            let mut line = String::new();
            while r.read_line(&mut line).await.unwrap_or(0) > 0 {
                log2.lock().unwrap().push_str(&line);
                line.clear();
            }
        });
        MavProxy {
            _child: child,
            stdin,
            log,
            port,
            dir,
        }
    }

    fn seen(&self, s: &str) -> bool {
        self.log.lock().unwrap().contains(s)
    }

    fn log(&self) -> String {
        self.log.lock().unwrap().clone()
    }

    /// One console command.
    async fn say(&mut self, line: &str) {
        self.stdin
            .write_all(format!("{line}\n").as_bytes())
            .await
            .unwrap();
    }
}

async fn link() -> Link {
    Link::start(LinkConfig {
        endpoints: vec![EndpointConfig::UdpIn("127.0.0.1:0".parse().unwrap())],
        ..Default::default()
    })
    .await
    .unwrap()
}

/// A pymavlink boat and five simulated boats on one port: all tracked; the
/// pymavlink boat is put in GUIDED, armed, gets setpoints, and is lost when
/// it goes silent while the others stay.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pymavlink_vehicle_is_discovered_commanded_and_lost() {
    let Some(py) = python() else { return };
    let link = link().await;
    let port = link.local_addrs()[0].unwrap().port();
    let _sim = SimFleet::spawn({
        let mut c = SimConfig::new(5, link.local_addrs()[0].unwrap());
        c.speedup = 2.0;
        c
    })
    .await
    .unwrap();
    let child = spawn(
        &py,
        &[
            script("pymav_vehicle.py").display().to_string(),
            port.to_string(),
            "42".into(),
            "10".into(),
            "40".into(),
        ],
    );
    wait_for("6 vehicles on one port", 20.0, || {
        link.vehicles().len() == 6
    })
    .await;
    let v = link.vehicle(42).unwrap();
    assert_eq!((v.vehicle_type, v.autopilot), (11, 3));
    link.set_mode(42, rover::GUIDED).await.unwrap();
    link.arm(42, true).await.unwrap();
    let frame = LocalFrame::new(LatLon::new(22.51, 113.91));
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut child = child;
    while child.try_wait().unwrap().is_none() && Instant::now() < deadline {
        link.send_setpoint(42, Setpoint::Position(frame.to_global(10.0, 5.0)))
            .unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let (ok, stdout, stderr) = output_of(child, 10).await;
    assert!(ok, "vehicle script failed: {stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(stdout.lines().last().unwrap_or("{}")).unwrap();
    assert!(summary["setpoints"].as_u64().unwrap() >= 10, "{summary}");
    assert_eq!(summary["mode"], 15);
    assert_eq!(summary["armed"], true);
    wait_for("the pymavlink boat lost", 6.0, || {
        link.vehicle(42).is_some_and(|v| v.link == LinkStatus::Lost)
    })
    .await;
    for id in 1..=5 {
        assert_eq!(
            link.vehicle(id).unwrap().link,
            LinkStatus::Ok,
            "sim boat {id} still heard"
        );
    }
}

const KEY_HEX: &str = "0f1e2d3c4b5a69788796a5b4c3d2e1f000112233445566778899aabbccddeeff";

/// MAVLink 2 signing against pymavlink's: on a signed link a pymavlink boat
/// with the same key is discovered and obeys our (signed) commands, which
/// pymavlink checks and would refuse if they were wrong; the same boat
/// without the key is dropped and counted, never discovered.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn signing_interoperates_with_pymavlink() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let mut sc = SigningConfig::new(SigningKey::from_hex(KEY_HEX).unwrap());
    sc.state_file = Some(dir.path().join("signing.state"));
    let link = Link::start(LinkConfig {
        endpoints: vec![EndpointConfig::UdpIn("127.0.0.1:0".parse().unwrap())],
        signing: vec![Some(sc)],
        ..Default::default()
    })
    .await
    .unwrap();
    let port = link.local_addrs()[0].unwrap().port();
    let vehicle = |sysid: &str, key: Option<&str>| {
        let mut args = vec![
            script("pymav_vehicle.py").display().to_string(),
            port.to_string(),
            sysid.into(),
            "10".into(),
            "30".into(),
        ];
        args.extend(key.map(String::from));
        spawn(&py, &args)
    };
    let signed = vehicle("42", Some(KEY_HEX));
    let stranger = vehicle("43", None);
    wait_for("the signed pymavlink boat", 20.0, || {
        link.vehicle(42).is_some()
    })
    .await;
    link.set_mode(42, rover::GUIDED).await.unwrap();
    link.arm(42, true).await.unwrap();
    let frame = LocalFrame::new(LatLon::new(22.51, 113.91));
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut signed = signed;
    while signed.try_wait().unwrap().is_none() && Instant::now() < deadline {
        link.send_setpoint(42, Setpoint::Position(frame.to_global(10.0, 5.0)))
            .unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let (ok, stdout, stderr) = output_of(signed, 10).await;
    assert!(ok, "vehicle script failed: {stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(stdout.lines().last().unwrap_or("{}")).unwrap();
    assert!(summary["setpoints"].as_u64().unwrap() >= 10, "{summary}");
    assert_eq!(
        (summary["mode"].as_u64(), summary["armed"].as_bool()),
        (Some(15), Some(true))
    );
    assert!(summary["goodsig"].as_u64().unwrap() >= 10, "{summary}");
    assert_eq!(summary["badsig"], 0, "{summary}");
    // the unsigned boat talked all along and was never let in
    assert!(link.vehicle(43).is_none());
    let st = link.stats();
    assert!(st.signing.unsigned_dropped >= 5, "{:?}", st.signing);
    assert!(st.signing.accepted >= 10, "{:?}", st.signing);
    assert_eq!(st.signing.bad_signature, 0);
    drop(stranger);
    link.shutdown();
    assert!(
        dir.path().join("signing.state").exists(),
        "timestamps persisted"
    );
}

/// A pymavlink ground station drives five of our simulated boats.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pymavlink_gcs_drives_the_simulated_boats() {
    let Some(py) = python() else { return };
    let mut child = spawn(
        &py,
        &[
            script("pymav_gcs.py").display().to_string(),
            "5".into(),
            "90".into(),
        ],
    );
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut first = String::new();
    tokio::time::timeout(Duration::from_secs(20), stdout.read_line(&mut first))
        .await
        .unwrap()
        .unwrap();
    let port: u16 = first.trim().parse().expect("the script prints its port");
    let mut cfg = SimConfig::new(5, format!("127.0.0.1:{port}").parse().unwrap());
    cfg.speedup = 2.0;
    let _sim = SimFleet::spawn(cfg).await.unwrap();
    let mut rest = String::new();
    let status = tokio::time::timeout(Duration::from_secs(100), async {
        let mut line = String::new();
        while stdout.read_line(&mut line).await.unwrap() > 0 {
            rest.push_str(&line);
            line.clear();
        }
        child.wait().await.unwrap()
    })
    .await
    .expect("pymavlink GCS finished");
    assert!(status.success(), "pymavlink GCS: {rest}");
    let v: serde_json::Value = serde_json::from_str(rest.lines().last().unwrap()).unwrap();
    assert_eq!(v["ok"], true, "{v}");
    assert_eq!(v["boats"].as_object().unwrap().len(), 5);
    assert_eq!(v["boats"]["1"]["mode_before"], "MANUAL");
}

/// MAVProxy, headless, with commands piped into its console, drives a boat
/// that signs: `signing key PASSPHRASE` first (MAVProxy derives the key as
/// SHA-256 of the passphrase, as we do); the boat drops MAVProxy's unsigned
/// frames from before that, then obeys its signed commands.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mavproxy_drives_a_simulated_boat() {
    let Some(py) = python() else { return };
    let mut mp = MavProxy::start(&py);
    let port = mp.port;
    let mut cfg = SimConfig::new(1, format!("127.0.0.1:{port}").parse().unwrap());
    cfg.speedup = 2.0;
    cfg.signing = Some(SigningKey::from_passphrase("harbour-master"));
    let sim = SimFleet::spawn(cfg).await.unwrap();
    let boat = &sim.boats[0];
    wait_for("MAVProxy to see the boat", 30.0, || {
        mp.seen("online system 1") && boat.with(|b| b.mode == rover::MANUAL && b.t > 2.5)
    })
    .await;
    mp.say("signing key harbour-master").await;
    wait_for("MAVProxy's signing set up", 15.0, || {
        mp.seen("Setup signing key")
    })
    .await;
    mp.say("mode GUIDED").await;
    wait_for("GUIDED", 15.0, || boat.mode() == rover::GUIDED).await;
    mp.say("arm throttle").await;
    wait_for("armed", 15.0, || boat.armed()).await;
    let (x, y) = boat.local();
    let goal = (x + 20.0, y - 15.0);
    let target = LocalFrame::new(LatLon::new(22.5, 113.9)).to_global(goal.0, goal.1);
    mp.say(&format!("guided {:.7} {:.7} 0", target.lat, target.lon))
        .await;
    let log_now = || mp.log();
    wait_for("the boat at MAVProxy's guided point", 40.0, || {
        let (bx, by) = boat.local();
        (bx - goal.0).hypot(by - goal.1) < 4.0
    })
    .await;
    assert!(log_now().contains("ACCEPTED"), "{}", log_now());
    let sig = boat.signing().unwrap();
    assert!(sig.accepted > 0, "{sig:?}");
    assert_eq!(sig.bad_signature, 0, "{sig:?}");
    // and an unsigned command to the boat is dropped, not obeyed
    use mavlink::dialects::ardupilotmega::{COMMAND_LONG_DATA, MavCmd, MavMessage};
    let cmd = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        target_system: 1,
        target_component: 1,
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        param1: 1.0,
        param2: rover::HOLD as f32,
        ..Default::default()
    });
    let frame = usv_gcs::link::frame::encode_v2(
        mavlink::MavHeader {
            system_id: 250,
            component_id: 190,
            sequence: 0,
        },
        &cmd,
    );
    let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    sock.send_to(&frame, boat.local_addr).await.unwrap();
    let before = sig.unsigned_dropped;
    wait_for("the unsigned command dropped", 10.0, || {
        boat.signing().unwrap().unsigned_dropped > before
    })
    .await;
    assert_eq!(boat.mode(), rover::GUIDED, "an unsigned command was obeyed");
}

/// A .tlog written by the link is read by pymavlink, message for message.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pymavlink_reads_our_tlog() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.tlog");
    let link = Link::start(LinkConfig {
        endpoints: vec![EndpointConfig::UdpIn("127.0.0.1:0".parse().unwrap())],
        tlog: Some(path.clone()),
        ..Default::default()
    })
    .await
    .unwrap();
    let mut cfg = SimConfig::new(2, link.local_addrs()[0].unwrap());
    cfg.speedup = 4.0;
    let sim = SimFleet::spawn(cfg).await.unwrap();
    wait_for("traffic both ways", 10.0, || {
        link.stats().rx.frames > 240 && link.stats().tx_frames > 4
    })
    .await;
    drop(sim);
    link.shutdown();
    let ours = usv_gcs::link::tlog::read_tlog(&path).unwrap().len();
    let child = spawn(
        &py,
        &[
            script("read_tlog.py").display().to_string(),
            path.display().to_string(),
        ],
    );
    let (ok, stdout, stderr) = output_of(child, 30).await;
    assert!(ok, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["messages"].as_u64().unwrap() as usize, ours, "{v}");
    assert_eq!(v["bad"], 0);
    assert_eq!(v["ordered"], true);
    assert!(v["types"]["HEARTBEAT"].as_u64().unwrap() > 2);
}

/// The fence we upload to a simulated boat (an inclusion polygon, an
/// island, a keep-out circle) is what MAVProxy's `fence save` downloads
/// from it, item for item; enabled, it turns a boat driven onto the island
/// back (FENCE_ACTION RTL), as ArduPilot Rover does.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mavproxy_reads_back_the_fence_we_upload() {
    use usv_gcs::link::fence::{self, FenceItem};
    let Some(py) = python() else { return };
    let mut mp = MavProxy::start(&py);
    let origin = LatLon::new(22.5, 113.9);
    let mut cfg = SimConfig::new(1, format!("127.0.0.1:{}", mp.port).parse().unwrap());
    cfg.speedup = 2.0;
    cfg.origin = origin;
    let sim = SimFleet::spawn(cfg).await.unwrap();
    let boat = &sim.boats[0];
    wait_for("MAVProxy to see the boat", 30.0, || {
        mp.seen("online system 1")
    })
    .await;
    // our link reaches the same boat as a second ground station (its own
    // system id: the boat's replies to it are not MAVProxy's)
    let link = Link::start(LinkConfig {
        endpoints: vec![EndpointConfig::UdpOut(boat.local_addr.into())],
        system_id: 200,
        ..Default::default()
    })
    .await
    .unwrap();
    wait_for("the boat on our link", 20.0, || {
        link.vehicle(1).is_some_and(|v| v.mode == rover::MANUAL)
    })
    .await;
    let f = LocalFrame::new(origin);
    let ring = |pts: &[(f64, f64)]| pts.iter().map(|&(e, n)| f.to_global(e, n)).collect();
    let fence = vec![
        FenceItem::Inclusion {
            vertices: ring(&[
                (-60.0, -40.0),
                (70.0, -45.0),
                (80.0, 50.0),
                (10.0, 65.0),
                (-55.0, 45.0),
            ]),
        },
        FenceItem::Exclusion {
            vertices: ring(&[(20.0, -5.0), (32.0, -4.0), (30.0, 8.0), (19.0, 6.0)]),
        },
        FenceItem::ExclusionCircle {
            center: f.to_global(-30.0, 20.0),
            radius_m: 7.5,
        },
    ];
    link.set_fence(1, &fence).await.unwrap();
    assert!(boat.with(|b| b.param("FENCE_ENABLE")) == Some(1.0));
    // MAVProxy downloads it and saves it as a QGC WPL file
    let path = mp.dir.path().join("fence.txt");
    // MAVProxy also hears the boat's answers to our link (one radio, two
    // stations) and may be fetching on its own after our upload ("Mission
    // is stale"): a download it cannot match it saves empty — ask again
    let saves = |log: &str| log.matches("Saved ").count();
    let mut saved = false;
    for _ in 0..4 {
        let before = saves(&mp.log());
        mp.say(&format!("fence save {}", path.display())).await;
        let done = tokio::time::timeout(Duration::from_secs(30), async {
            while saves(&mp.log()) == before {
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        })
        .await;
        if done.is_ok()
            && mp
                .log()
                .rsplit("Saved ")
                .next()
                .is_some_and(|l| l.starts_with("10 "))
        {
            saved = true;
            break;
        }
        tokio::time::sleep(Duration::from_secs(1)).await;
    }
    assert!(saved, "MAVProxy did not save the fence:\n{}", mp.log());
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines = text.lines();
    assert!(lines.next().unwrap().starts_with("QGC WPL 110"), "{text}");
    let sent = fence::encode(&fence, (1, 1));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split_whitespace().map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), sent.len(), "{text}");
    for (row, it) in rows.iter().zip(&sent) {
        // seq current frame command p1 p2 p3 p4 x y z autocontinue
        assert_eq!(row[0] as u16, it.seq, "{text}");
        assert_eq!(row[3] as u32, it.command as u32, "{text}");
        assert_eq!(row[4] as f32, it.param1, "{text}");
        // the file has 6 decimals: within half of 1e-6°
        assert!((row[8] * 1e7 - it.x as f64).abs() <= 5.0 + 1e-6, "{text}");
        assert!((row[9] * 1e7 - it.y as f64).abs() <= 5.0 + 1e-6, "{text}");
    }
    // enforced: driven onto the island, the boat breaches and returns
    link.set_mode(1, rover::GUIDED).await.unwrap();
    link.arm(1, true).await.unwrap();
    link.reposition(1, f.to_global(25.0, 1.0), 0.0)
        .await
        .unwrap();
    wait_for("the breach and RTL", 60.0, || {
        boat.mode() == rover::RTL && mp.seen("Fence Breached")
    })
    .await;
    // and cleared, the boat has no fence
    link.clear_fence(1).await.unwrap();
    assert!(link.download_fence(1).await.unwrap().is_empty());
}
