use super::*;
use crate::vocab::MissionState;

fn event(mission_id: Option<i64>, kind: &str) -> Write {
    Write::Event {
        mission_id,
        run_id: None,
        mission_time: None,
        sysid: None,
        kind: kind.into(),
        detail: serde_json::json!({}),
    }
}

async fn count(store: &Store, table: &str) -> i64 {
    store
        .counts()
        .await
        .unwrap()
        .into_iter()
        .find(|(t, _)| t == table)
        .unwrap()
        .1
}

fn track(run_id: i64, k: usize) -> Write {
    Write::Track {
        run_id,
        sysid: 1,
        mission_time: k as f64,
        lat: 22.5,
        lon: 113.9,
        heading_deg: None,
        speed_mps: None,
    }
}

fn queue_tracks(store: &Store, run: i64, n: usize) {
    for k in 0..n {
        store.queue(track(run, k));
    }
}

async fn flush_in_time(store: &Store) {
    tokio::time::timeout(Duration::from_secs(10), store.flush())
        .await
        .expect("the writer went on")
        .unwrap();
}

/// A row that breaks its foreign key (an event of a mission deleted
/// before the event was written) is dropped and counted; the rows after
/// it are written.
#[tokio::test]
async fn a_row_that_can_never_be_written_does_not_stop_the_others() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(&dir.path().join("t.db")).await.unwrap();
    let m = store.insert_mission("m", "{}").await.unwrap();
    store.queue(event(Some(m.id + 1000), "orphan"));
    store.queue(event(Some(m.id), "good"));
    store.queue(event(None, "also good"));
    flush_in_time(&store).await;
    // created (in the insert's transaction) + the two good ones
    assert_eq!(count(&store, "events").await, 3);
    let h = store.health();
    assert!(h.ok, "{h:?}");
    assert_eq!(h.dropped_rows, 1);
    assert!(h.last_dropped.unwrap().contains("orphan"));
    // the race of the issue: create and delete at once, then a mission
    // whose rows must all be written
    for _ in 0..20 {
        let d = store.insert_mission("gone", "{}").await.unwrap();
        assert!(store.delete_draft(d.id).await.unwrap());
    }
    let run = store.insert_run(m.id, "[1]").await.unwrap();
    queue_tracks(&store, run, 100);
    flush_in_time(&store).await;
    assert_eq!(count(&store, "track_points").await, 100);
    assert_eq!(store.health().dropped_rows, 1);
}

/// A real SQLITE_FULL (the database may not grow): creates fail and
/// are not half-committed, queued rows wait; when room comes back the
/// writer resumes by itself and writes the backlog.
#[tokio::test]
async fn a_full_database_recovers_by_itself_and_loses_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(&dir.path().join("t.db")).await.unwrap();
    let m = store.insert_mission("m", "{}").await.unwrap();
    let run = store.insert_run(m.id, "[1]").await.unwrap();
    let pages = store.page_count().await.unwrap();
    store.set_fault(Fault::full(pages)).await.unwrap();
    // larger than a page: a create needs new pages
    let big = "x".repeat(20_000);
    queue_tracks(&store, run, 2000);
    store.queue(Write::Event {
        mission_id: Some(m.id),
        run_id: Some(run),
        mission_time: None,
        sysid: None,
        kind: "big".into(),
        detail: serde_json::json!({ "pad": big }),
    });
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    while store.health().ok {
        assert!(std::time::Instant::now() < deadline, "never full");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(store.health().last_error.unwrap().contains("full"));
    for _ in 0..5 {
        assert!(store.insert_mission(&big, &big).await.is_err());
    }
    assert_eq!(
        store.missions().await.unwrap().len(),
        1,
        "nothing half-committed"
    );
    store.set_fault(Fault::default()).await.unwrap();
    flush_in_time(&store).await;
    let h = store.health();
    assert!(
        h.ok && h.backlog == 0 && h.dropped_rows == 0 && h.shed_rows == 0,
        "{h:?}"
    );
    assert_eq!(count(&store, "track_points").await, 2000);
    let again = store.insert_mission("after", "{}").await.unwrap();
    assert_eq!(
        store.mission(again.id).await.unwrap().unwrap().name,
        "after"
    );
    // and read-only, the same way
    store.set_fault(Fault::read_only()).await.unwrap();
    store.queue(event(Some(m.id), "while read-only"));
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    while store.health().ok {
        assert!(std::time::Instant::now() < deadline, "never refused");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(store.insert_mission("no", "{}").await.is_err());
    store.set_fault(Fault::default()).await.unwrap();
    flush_in_time(&store).await;
    assert!(store.health().ok);
}

#[tokio::test]
async fn prune_bounds_link_events_and_applies_the_retention() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(&dir.path().join("t.db")).await.unwrap();
    let done = store.insert_mission("done", "{}").await.unwrap();
    let live = store.insert_mission("live", "{}").await.unwrap();
    let run = store.insert_run(done.id, "[1]").await.unwrap();
    store.queue(track(run, 0));
    store.queue(event(Some(live.id), "kept: mission not over"));
    store.queue(event(None, "link"));
    flush_in_time(&store).await;
    store
        .end_run(run, MissionState::Completed, "{}")
        .await
        .unwrap();
    store
        .transition(
            done.id,
            &[MissionState::Draft],
            MissionState::Completed,
            None,
        )
        .await
        .unwrap();
    // nothing is old enough yet
    assert_eq!(
        store.prune(Some(Duration::from_secs(3600))).await.unwrap(),
        0
    );
    tokio::time::sleep(Duration::from_millis(20)).await;
    let n = store.prune(Some(Duration::from_millis(1))).await.unwrap();
    // the track point, the link event, the finished mission's created event
    assert_eq!(n, 3);
    assert_eq!(count(&store, "track_points").await, 0);
    let left: Vec<String> = store
        .events(None, 0, 100)
        .await
        .unwrap()
        .into_iter()
        .map(|e| e.kind)
        .collect();
    assert_eq!(left, vec!["created", "kept: mission not over"]);
}

#[cfg(unix)]
#[tokio::test]
async fn database_files_are_private() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.db");
    std::fs::write(&path, b"").unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
    let store = Store::open(&path).await.unwrap();
    store.insert_mission("m", "{}").await.unwrap();
    for suffix in ["", "-wal", "-shm"] {
        let p = dir.path().join(format!("t.db{suffix}"));
        let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600, "{}", p.display());
    }
}

/// Two fault changes at once (a drill's own timer and its end, in the
/// control-plane simulation's seed 5614) both end: each held part of the
/// pool while it waited for the rest, and each waited for the other until
/// the pool's acquire timeout — with a day's timeout, for good.
#[tokio::test]
async fn two_fault_changes_at_once_both_end() {
    let dir = tempfile::tempdir().unwrap();
    let day = Duration::from_secs(86_400);
    let store = Store::open_with(&dir.path().join("t.db"), day)
        .await
        .unwrap();
    for round in 0..20 {
        let (a, b) = (store.clone(), store.clone());
        let both = async move {
            tokio::join!(
                a.set_fault(Fault::read_only()),
                b.set_fault(Fault::default())
            )
        };
        let (x, y) = tokio::time::timeout(Duration::from_secs(20), both)
            .await
            .unwrap_or_else(|_| panic!("round {round}: the two changes wait for each other"));
        x.unwrap();
        y.unwrap();
    }
    store.set_fault(Fault::default()).await.unwrap();
    assert!(store.insert_mission("after", "{}").await.is_ok());
}

/// Issue 32: another program's SQLite file given as `--db` got our
/// migrations table (8 KB → 16 KB) and its mode changed before "table
/// missions already exists". It is refused, naming its tables, and left
/// byte for byte and mode as it was; our own database still opens.
#[cfg(unix)]
#[tokio::test]
async fn a_foreign_database_is_refused_untouched() {
    use sqlx::Connection;
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("their.db");
    {
        let opts = SqliteConnectOptions::new()
            .filename(&path)
            .create_if_missing(true);
        let mut c = sqlx::SqliteConnection::connect_with(&opts).await.unwrap();
        for q in [
            "CREATE TABLE missions (id INTEGER PRIMARY KEY, what TEXT)",
            "CREATE TABLE cats (name TEXT)",
            "INSERT INTO missions (what) VALUES ('theirs')",
        ] {
            sqlx::query(q).execute(&mut c).await.unwrap();
        }
        c.close().await.unwrap();
    }
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
    let before = std::fs::read(&path).unwrap();
    let e = Store::open(&path).await.err().expect("refused").to_string();
    assert!(
        e.contains("another program's database") && e.contains("\"cats\""),
        "{e}"
    );
    assert_eq!(std::fs::read(&path).unwrap(), before);
    let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o644);
    // not SQLite at all: refused, untouched
    let junk = dir.path().join("junk.db");
    std::fs::write(&junk, b"this is not a database, it is a shopping list\n").unwrap();
    let before = std::fs::read(&junk).unwrap();
    assert!(Store::open(&junk).await.is_err());
    assert_eq!(std::fs::read(&junk).unwrap(), before);
    // ours, closed and opened again
    let ours = dir.path().join("ours.db");
    let s = Store::open(&ours).await.unwrap();
    s.insert_mission("m", "{}").await.unwrap();
    s.flush().await.unwrap();
    drop(s);
    Store::open(&ours).await.unwrap();
}
