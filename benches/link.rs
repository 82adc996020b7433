//! MAVLink ingress benchmark: frames decoded and applied to the fleet table
//! per second on one core, for a realistic telemetry mix (five simulated
//! boats' streams as ArduPilot sends them: HEARTBEAT, GLOBAL_POSITION_INT and
//! ATTITUDE at 10 Hz, SYS_STATUS, GPS_RAW_INT, VFR_HUD, STATUSTEXT), one
//! frame a datagram. The same bytes are parsed by pymavlink alongside as the
//! reference figure, when the venv of `tests/run` exists.
//!
//! `cargo bench --bench link`

use std::hint::black_box;
use std::time::Instant;

use mavlink::MavHeader;
use usv_gcs::geo::LatLon;
use usv_gcs::link::RxCounters;
use usv_gcs::link::fleet::Fleet;
use usv_gcs::link::frame::{decode, encode_v2, for_each_raw};
use usv_gcs::sim::{Boat, BoatConfig};

fn telemetry() -> Vec<Vec<u8>> {
    let mut boats: Vec<Boat> = (1..=5u8)
        .map(|id| {
            let mut c = BoatConfig::new(id, LatLon::new(22.5, 113.9));
            c.east = id as f64 * 5.0;
            Boat::new(c)
        })
        .collect();
    let mut out = Vec::new();
    let mut seq = [0u8; 6];
    for b in &mut boats {
        use mavlink::dialects::ardupilotmega::{COMMAND_LONG_DATA, MavCmd, MavMessage};
        let sysid = b.cfg.sysid;
        for id in [33u32, 30] {
            let m = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                param1: id as f32,
                param2: 100_000.0,
                target_system: sysid,
                target_component: 1,
                ..Default::default()
            });
            b.handle((255, 190), &m);
        }
        b.drain();
    }
    for _ in 0..600 {
        for b in &mut boats {
            b.step();
            let id = b.cfg.sysid;
            for m in b.drain() {
                let h = MavHeader {
                    system_id: id as u32,
                    component_id: 1,
                    sequence: seq[id as usize],
                };
                seq[id as usize] = seq[id as usize].wrapping_add(1);
                out.push(encode_v2(h, &m));
            }
        }
    }
    out
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let datagrams = telemetry();
    let bytes: usize = datagrams.iter().map(Vec::len).sum();
    let now = Instant::now();
    let addr = "127.0.0.1:14550";
    let mut rates = Vec::new();
    let mut frames = 0;
    for _ in 0..15 {
        let mut fleet = Fleet::default();
        let mut c = RxCounters::default();
        let mut events = Vec::new();
        let start = Instant::now();
        for d in &datagrams {
            for_each_raw(d, &mut c, |raw| {
                if let Some(f) = decode(&raw, &mut RxCounters::default()) {
                    let sys = f.header.system_id as u8;
                    fleet.count_sequence(sys, f.header.component_id, f.header.sequence);
                    fleet.apply(
                        sys,
                        f.header.component_id,
                        &f.message,
                        addr,
                        now,
                        &mut events,
                    );
                }
            });
            events.clear();
        }
        let secs = start.elapsed().as_secs_f64();
        black_box(fleet.snapshot(now));
        frames = c.frames;
        assert_eq!(c.dropped(), 0);
        rates.push(c.frames as f64 / secs);
    }
    let ours = median(rates);
    println!(
        "usv-gcs: {frames} frames ({bytes} bytes, {} datagrams) decoded and applied to fleet state: median {:.2} M frames/s (one core)",
        datagrams.len(),
        ours / 1e6
    );
    // pymavlink on the same bytes
    let py = std::env::var_os("USV_GCS_PYTHON")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/pyenv/bin/python")
        });
    if !py.exists() {
        println!(
            "pymavlink: not measured (no venv at {}; run tests/run first)",
            py.display()
        );
        return;
    }
    let dir = std::env::temp_dir().join(format!("usv-gcs-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("frames.bin");
    std::fs::write(&file, datagrams.concat()).unwrap();
    let script = r#"
import sys, time
from pymavlink.dialects.v20 import ardupilotmega as mav
data = open(sys.argv[1], 'rb').read()
rates = []
for _ in range(3):
    m = mav.MAVLink(None)
    m.robust_parsing = True
    n = 0
    t = time.perf_counter()
    step = 4096
    for i in range(0, len(data), step):
        msgs = m.parse_buffer(data[i:i + step])
        if msgs:
            n += len(msgs)
    rates.append(n / (time.perf_counter() - t))
rates.sort()
import importlib.metadata
print(n, rates[1], importlib.metadata.version('pymavlink'))
"#;
    let out = std::process::Command::new(&py)
        .arg("-c")
        .arg(script)
        .arg(&file)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let mut it = text.split_whitespace();
    let (n, rate): (u64, f64) = (
        it.next().and_then(|s| s.parse().ok()).unwrap_or(0),
        it.next().and_then(|s| s.parse().ok()).unwrap_or(0.0),
    );
    let version = it.next().unwrap_or("?").to_string();
    std::fs::remove_dir_all(&dir).ok();
    if rate > 0.0 {
        println!(
            "pymavlink {version}: {n} frames parsed (parse only, no state): median {:.3} M frames/s; usv-gcs/pymavlink = {:.0}x",
            rate / 1e6,
            ours / rate
        );
    } else {
        println!(
            "pymavlink: failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}
