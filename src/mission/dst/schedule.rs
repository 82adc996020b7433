//! One seed's schedule: the fleet's kinds and the operations, with the
//! delays between them, all drawn from the seed.

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{RngCore, SeedableRng};

use super::fleet::{Kind, ORIGIN};

#[derive(Clone, Debug)]
pub(super) enum Op {
    Start {
        m: usize,
        partial: bool,
        wait: f64,
    },
    DoubleStart {
        m: usize,
    },
    Pause {
        m: usize,
    },
    Resume {
        m: usize,
    },
    Abort {
        m: usize,
    },
    Edit {
        m: usize,
    },
    Delete {
        m: usize,
    },
    GoTo {
        boat: u8,
    },
    Rejoin {
        m: usize,
        boat: u8,
    },
    StopAll,
    RtlAll,
    LinkDrop {
        boat: u8,
        secs: f64,
    },
    /// For `secs` the database may not grow (a real SQLITE_FULL: it
    /// bites a write that needs a new page), or, if `every_write`, every
    /// write fails (SQLITE_READONLY: a disk with no room for the WAL).
    DiskFull {
        secs: f64,
        every_write: bool,
    },
    Restart,
}

/// One seed's world: its fleet, its schedule.
pub(super) struct Schedule {
    pub(super) kinds: Vec<Kind>,
    pub(super) steps: Vec<(f64, Op)>,
}

fn pick(rng: &mut ChaCha8Rng, n: u32) -> u32 {
    rng.next_u32() % n
}

impl Schedule {
    pub(super) fn of(seed: u64) -> Schedule {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut kinds = vec![Kind::Good; 5];
        // one or two hostile boats, anywhere
        for _ in 0..1 + pick(&mut rng, 2) {
            let k = match pick(&mut rng, 5) {
                0 => Kind::FenceLooper,
                1 => Kind::Silent,
                2 => Kind::Vanisher,
                3 => Kind::RestoreLooper,
                _ => Kind::Flapper,
            };
            kinds[pick(&mut rng, 5) as usize] = k;
        }
        let n = 10 + pick(&mut rng, 10) as usize;
        let steps = (0..n)
            .map(|_| {
                let delay = (pick(&mut rng, 4000) as f64) / 1000.0;
                let m = pick(&mut rng, 3) as usize;
                let boat = 1 + pick(&mut rng, 5) as u8;
                let op = match pick(&mut rng, 100) {
                    0..=21 => Op::Start {
                        m,
                        partial: pick(&mut rng, 2) == 0,
                        wait: [0.0, 5.0, 45.0][pick(&mut rng, 3) as usize],
                    },
                    22..=31 => Op::DoubleStart { m },
                    32..=39 => Op::Pause { m },
                    40..=49 => Op::Resume { m },
                    50..=57 => Op::Abort { m },
                    58..=63 => Op::Edit { m },
                    64..=67 => Op::Delete { m },
                    68..=72 => Op::GoTo { boat },
                    73..=76 => Op::Rejoin { m, boat },
                    77..=83 => Op::StopAll,
                    84..=86 => Op::RtlAll,
                    87..=92 => Op::LinkDrop {
                        boat,
                        secs: 1.0 + pick(&mut rng, 60) as f64 / 10.0,
                    },
                    93..=95 => Op::DiskFull {
                        secs: 1.0 + pick(&mut rng, 100) as f64 / 10.0,
                        every_write: pick(&mut rng, 2) == 0,
                    },
                    _ => Op::Restart,
                };
                (delay, op)
            })
            .collect();
        Schedule { kinds, steps }
    }
}

impl std::fmt::Display for Schedule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "fleet: {:?}", self.kinds)?;
        for (i, (d, op)) in self.steps.iter().enumerate() {
            writeln!(f, "  {i:2}. after {d:.3} s: {op:?}")?;
        }
        Ok(())
    }
}

pub(super) fn spec(name: &str, fleet: serde_json::Value, fence: Option<bool>) -> String {
    let mut v = serde_json::json!({
        "name": name,
        "origin": {"lat": ORIGIN.lat, "lon": ORIGIN.lon},
        "area": {"type": "rectangle", "initial": 60, "final": 60, "growth": 0},
        "fleet": fleet,
    });
    if let Some(f) = fence {
        v["fence"] = serde_json::json!(f);
    }
    let spec: crate::mission::spec::MissionSpec = serde_json::from_value(v).expect("a valid spec");
    serde_json::to_string(&spec).expect("a spec as text")
}
