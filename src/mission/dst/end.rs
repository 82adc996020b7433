//! The end of a schedule: every mission aborted and wound down, and the
//! verdict on what must hold then (I4, I5, I6).

use std::time::Duration;

use tokio::time::Instant;

use super::fleet::{FenceOn, Kind, lock};
use super::{OP_BOUND_S, Sim};

impl Sim {
    /// The end: every mission aborted, every loop gone in time (I4), then
    /// the keeper's turn with every boat that can answer heard.
    pub(super) async fn wind_down(&self) {
        let m = self.m();
        // a disk-full fault a crash cut short is cleared: the end is judged
        // with a store that can write
        if let Err(e) = self.full(None).await {
            self.violate(format!("the disk-full fault could not be cleared: {e}"));
        }
        for i in 0..3 {
            let _ = m.abort(self.mission(i)).await;
        }
        let deadline = Instant::now() + Duration::from_secs_f64(OP_BOUND_S);
        while !m.active_boats().is_empty() && Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        if !m.active_boats().is_empty() {
            self.violate(format!(
                "I4: loops still running {OP_BOUND_S} s after their abort: {:?}",
                m.active_boats()
            ));
        }
        for b in lock(&self.fleet.boats).values_mut() {
            if b.kind != Kind::Vanisher {
                b.linked = true;
            }
        }
        tokio::time::sleep(Duration::from_secs(90)).await;
        self.check();
    }

    /// I5 and I6 at the end.
    pub(super) async fn verdict(&self) {
        let open = self.store.open_obligations().await.unwrap_or_default();
        let mut found = Vec::new();
        for (s, b) in lock(&self.fleet.boats).iter() {
            let owed = open.iter().any(|o| o.sysid == *s);
            if b.fence == FenceOn::Ours && !owed {
                found.push(format!(
                    "I5: vessel {s} keeps our fence and nothing says it is owed its own"
                ));
            }
            let answers = b.linked && matches!(b.kind, Kind::Good | Kind::Flapper);
            if answers && owed {
                found.push(format!(
                    "I5: vessel {s} answers, and what it is owed is still not done"
                ));
            }
        }
        // I6: the runs stored are the starts that answered Ok
        let (ok_runs, crashed) = {
            let w = lock(&self.world);
            (w.ok_runs.clone(), w.crashed.clone())
        };
        let ids = lock(&self.ids).clone();
        for id in ids {
            let runs = self.store.run_count(id).await.unwrap_or_default();
            let ok = ok_runs.get(&id).copied().unwrap_or_default();
            let cut = crashed.get(&id).copied().unwrap_or_default();
            if runs < ok || runs > ok + cut {
                found.push(format!(
                    "I6: mission {id} has {runs} run(s) stored, {ok} start(s) answered Ok ({cut} cut off by a crash)"
                ));
            }
        }
        for f in found {
            self.violate(f);
        }
    }

    /// Every command the boats took, the missions and the obligations.
    pub(super) async fn trace(&self) {
        for l in lock(&self.fleet.trace).iter() {
            eprintln!("{l}");
        }
        for r in self.store.missions().await.unwrap_or_default() {
            eprintln!("mission {} {}: {:?}", r.id, r.state, r.error);
        }
        for id in 1..100 {
            if let Ok(Some(o)) = self.store.obligation(id).await {
                eprintln!("obligation: {o:?}");
            }
        }
    }
}
