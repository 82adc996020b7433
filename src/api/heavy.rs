//! CPU-heavy work of requests (rendering coverage, exporting tracks,
//! validating an upload, resolving a large area) runs here: on tokio's
//! blocking threads, never on the async workers that serve every other
//! request, under a limit of [`PERMITS`] at once, with results cached
//! where they cannot change (a mission that is not running changes only by
//! a state change or an edit, both of which move its `updated_ms`).

use std::any::Any;
use std::collections::VecDeque;
use std::future::Future;
use std::sync::{Arc, Mutex};

use axum::http::StatusCode;
use tokio::sync::Semaphore;

use super::ApiError;

/// Heavy jobs at once: one core's worth on the 2-core machines we target;
/// the other is the control loop's and the link's.
pub const PERMITS: usize = 1;
/// Results kept.
pub const CACHE_ENTRIES: usize = 16;

/// What a cached result is of: the kind of work, the mission, its version
/// (`updated_ms`) and an argument (a PNG's scale).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Key {
    pub what: &'static str,
    pub mission: i64,
    pub version: i64,
    pub arg: u32,
}

impl Key {
    /// `what` of this version of the mission `row`, with `arg`.
    pub fn of(what: &'static str, row: &crate::store::MissionRow, arg: u32) -> Key {
        Key {
            what,
            mission: row.id,
            version: row.updated_ms,
            arg,
        }
    }
}

type Entry = (Key, Arc<dyn Any + Send + Sync>);

pub struct Heavy {
    permits: Semaphore,
    cache: Mutex<VecDeque<Entry>>,
    /// The (kind, mission) jobs under way that a mission may have one of.
    sole: Arc<Mutex<std::collections::HashSet<(&'static str, i64)>>>,
}

/// A mission's one job of its kind, while it runs (see [`Heavy::sole`]).
pub struct Sole {
    key: (&'static str, i64),
    set: Arc<Mutex<std::collections::HashSet<(&'static str, i64)>>>,
}

impl Drop for Sole {
    fn drop(&mut self) {
        self.set
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .remove(&self.key);
    }
}

impl Default for Heavy {
    fn default() -> Self {
        Heavy {
            permits: Semaphore::new(PERMITS),
            cache: Mutex::new(VecDeque::new()),
            sole: Arc::default(),
        }
    }
}

impl Heavy {
    /// The mission's one `what` job (a rehearsal): refused (409) while
    /// another runs; held until the returned guard is dropped (the request
    /// done or gone).
    pub fn sole(&self, what: &'static str, mission: i64) -> Result<Sole, ApiError> {
        let mut set = self.sole.lock().unwrap_or_else(|p| p.into_inner());
        if !set.insert((what, mission)) {
            return Err(ApiError::conflict(format!(
                "mission {mission} has a {what} under way: wait for its answer"
            )));
        }
        Ok(Sole {
            key: (what, mission),
            set: self.sole.clone(),
        })
    }

    fn cached<T: Send + Sync + 'static>(&self, key: &Key) -> Option<Arc<T>> {
        let c = self.cache.lock().unwrap_or_else(|p| p.into_inner());
        c.iter()
            .find(|(k, _)| k == key)
            .and_then(|(_, v)| v.clone().downcast::<T>().ok())
    }

    fn keep<T: Send + Sync + 'static>(&self, key: Key, v: Arc<T>) {
        let mut c = self.cache.lock().unwrap_or_else(|p| p.into_inner());
        c.retain(|(k, _)| k != &key);
        c.push_front((key, v));
        c.truncate(CACHE_ENTRIES);
    }

    /// Runs `prep` (async: reading what the work needs from the store) and
    /// then `work` on a blocking thread, one job at a time; with a `key`,
    /// a result already cached is returned at once (also to requests that
    /// waited for the same result while it was being made).
    pub async fn run<X, T, P, F>(
        &self,
        key: Option<Key>,
        prep: P,
        work: F,
    ) -> Result<Arc<T>, ApiError>
    where
        X: Send + 'static,
        T: Send + Sync + 'static,
        P: Future<Output = Result<X, ApiError>>,
        F: FnOnce(X) -> Result<T, ApiError> + Send + 'static,
    {
        if let Some(v) = key.as_ref().and_then(|k| self.cached(k)) {
            return Ok(v);
        }
        let _permit = self.permits.acquire().await.map_err(|_| {
            ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                "shutting_down",
                "the server is stopping",
            )
        })?;
        if let Some(v) = key.as_ref().and_then(|k| self.cached(k)) {
            return Ok(v);
        }
        let input = prep.await?;
        let out = tokio::task::spawn_blocking(move || work(input))
            .await
            .map_err(|e| match e.try_into_panic() {
                Ok(payload) => ApiError::from_panic(payload.as_ref()),
                Err(e) => ApiError::failed_inside(&e.to_string()),
            })??;
        let out = Arc::new(out);
        if let Some(k) = key {
            self.keep(k, out.clone());
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn one_at_a_time_and_computed_once() {
        let h = Arc::new(Heavy::default());
        let runs = Arc::new(AtomicUsize::new(0));
        let busy = Arc::new(AtomicUsize::new(0));
        let key = Key {
            what: "t",
            mission: 1,
            version: 7,
            arg: 0,
        };
        let mut tasks = Vec::new();
        for k in 0..12 {
            let (h, runs, busy, key) = (h.clone(), runs.clone(), busy.clone(), key.clone());
            tasks.push(tokio::spawn(async move {
                // half share a key, half are uncached
                let key = (k % 2 == 0).then_some(key);
                h.run(key, async { Ok(()) }, move |_| {
                    assert_eq!(busy.fetch_add(1, Ordering::SeqCst), 0, "two at once");
                    runs.fetch_add(1, Ordering::SeqCst);
                    std::thread::sleep(std::time::Duration::from_millis(5));
                    busy.fetch_sub(1, Ordering::SeqCst);
                    Ok(42u32)
                })
                .await
                .map(|v| *v)
            }));
        }
        for t in tasks {
            assert_eq!(t.await.unwrap().unwrap(), 42);
        }
        // 6 uncached runs + the keyed one once
        assert_eq!(runs.load(Ordering::SeqCst), 7);
    }

    /// Issue 32: an upload whose work panicked answered 500 with the
    /// panic's text ("index out of bounds … upload.rs"): it says only that
    /// the server failed, and the slot is free again.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn work_that_panics_is_a_500_without_its_text() {
        let h = Heavy::default();
        let e = h
            .run(None, async { Ok(()) }, |_| -> Result<(), ApiError> {
                let v: Vec<u8> = Vec::new();
                let _ = v[std::hint::black_box(3)];
                Ok(())
            })
            .await
            .unwrap_err();
        assert_eq!(e.status, StatusCode::INTERNAL_SERVER_ERROR);
        let body = serde_json::to_string(&e.body()).unwrap();
        assert!(
            !body.contains("index out of bounds") && !body.contains("panic"),
            "{body}"
        );
        let ok = h.run(None, async { Ok(()) }, |_| Ok(1)).await.unwrap();
        assert_eq!(*ok, 1);
    }
}
