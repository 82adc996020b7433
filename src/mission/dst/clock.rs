//! The simulation's clock: tokio's paused clock, held still while SQLite
//! answers on its own threads.

use std::time::Duration;

use crate::store::Store;

/// A store for one simulation (in memory where the machine has it:
/// SQLite's answers come sooner), with the keeper of its clock.
pub(super) async fn open_store() -> (tempfile::TempDir, Store, tokio::task::JoinHandle<()>) {
    let shm = std::path::Path::new("/dev/shm");
    let dir = if shm.is_dir() {
        tempfile::tempdir_in(shm)
    } else {
        tempfile::tempdir()
    }
    .expect("a temporary directory");
    let day = Duration::from_secs(86_400);
    // while it opens, the clock only steps (there is no pool to ask yet)
    let stepping = tokio::spawn(async {
        loop {
            tokio::time::sleep(Duration::from_millis(CLOCK_STEP_MS)).await;
        }
    });
    let store = Store::open_with(&dir.path().join("dst.db"), day)
        .await
        .expect("a store");
    stepping.abort();
    let clock = hold_clock(store.clone());
    (dir, store, clock)
}

/// `f` on a paused clock of its own.
pub(super) fn paused<F: Future>(f: F) -> F::Output {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .expect("a runtime")
        .block_on(f)
}

/// The longest jump of the simulated clock, ms.
const CLOCK_STEP_MS: u64 = 2;

/// The clock's keeper for `store` (see [`simulate`]).
fn hold_clock(store: Store) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        loop {
            if store.busy() {
                tokio::task::yield_now().await;
            } else {
                tokio::time::sleep(Duration::from_millis(CLOCK_STEP_MS)).await;
            }
        }
    })
}
