//! The prognostics node's durable health history: every health report it publishes, and per unit the last check id
//! it started and an opaque trend text (the unit's degradation state, JSON).
//!
//! One SQLite file, `<dir>/health.sqlite`, in WAL mode with `synchronous=FULL`: a write is on disk when its commit
//! returns, so a report acknowledged by [`Store::append`] survives the process being killed (`kill -9`) at any
//! moment after. The node publishes a report only after `append` returned `Ok`, and sends a check request only
//! after [`Store::record_check_started`] returned `Ok`, so after a restart no published report is missing and no
//! check id is reused.
//!
//! One store per directory: [`Store::open`] takes an exclusive advisory lock on `<dir>/health.lock` and writes the
//! holder's identity into it (pid, host, since when). A second open, from this process or another, fails at once
//! with [`StoreError::Locked`] naming that holder: two nodes writing one history would hand out the same check ids.
//! The lock is held until the last clone of the [`Store`] is dropped; that drop waits for the writer thread to
//! commit what is still queued, so the lock is released only after the last commit. The operating system releases
//! it when the process dies, so a killed node leaves no stale lock.
//!
//! Writes go through one writer thread that owns the write connection and group-commits: it takes every write
//! already queued (at most the queue's capacity), runs them all in one transaction (one savepoint each, so one
//! write's SQL error does not fail the others), commits once (one fsync for the batch), then answers each caller.
//! The queue is bounded ([`StoreOptions::queue_capacity`]): when it is full, a writer's future waits for room
//! (back-pressure) instead of the queue growing without bound while the disk is slow. Reads ([`Store::history`],
//! [`Store::resume`], [`Store::units`]) run on a separate read connection and see the last committed state; WAL lets
//! them run while the writer commits.
//!
//! The history's disk use can be bounded ([`StoreOptions::max_bytes`], changed at run time with
//! [`Store::set_max_bytes`]): SQLite's `max_page_count` on the write connection. A batch that does not fit, or that
//! meets a full disk, is rolled back whole and each of its callers gets [`StoreError::Full`]; reads still work and
//! later writes are still attempted, so writing resumes once there is room again. [`Store::health`] tells whether
//! the last batch committed, the last batch error and how many writes were lost to failed batches.
//!
//! A damaged row does not stop the node: [`Store::resume`] skips an unreadable report, maintenance or units row and
//! names it in the unit's [`UnitResume::damaged`]; only a file SQLite cannot read fails it. [`Store::history`] and
//! [`Store::maintenance`] still fail on an unreadable row they would return, naming it.
//!
//! Schema, version 3 (`meta.schema_version`; a version-1 or -2 file is upgraded in place on open by adding the
//! tables it lacks):
//!
//! - `meta(key TEXT PRIMARY KEY, value TEXT NOT NULL)`;
//! - `reports(unit, check_id, cycle, time, complete, json)`, primary key `(unit, check_id)`, without rowid: the
//!   report's indexed fields and its JSON ([`eha_proto::to_json`]);
//! - `units(unit TEXT PRIMARY KEY, last_check INTEGER NOT NULL, trend TEXT)`;
//! - `maintenance(unit, life, after_check, json)`, primary key `(unit, life)`, without rowid: each recorded
//!   maintenance ([`eha_proto::MaintenanceRecord`], its JSON), which starts the unit's life `life`;
//! - `alert_events(unit, check_id, alert, json)`, primary key `(unit, check_id)`, without rowid: the alert event
//!   ([`eha_proto::AlertEvent`], its JSON) a report caused, committed in the report's transaction;
//! - `alert_actions(unit, alert, seq, json)`, primary key `(unit, alert, seq)`, without rowid: each operator action
//!   on an alert ([`crate::alerts::StoredAction`], its JSON), numbered from 1: the audit trail.
//!
//! Check ids and cycles are stored as SQLite integers (i64): larger values are refused.

use crate::alerts::StoredAction;
use eha_proto::{AlertEvent, HealthReport, HistoryQuery, MaintenanceRecord};
use rusqlite::types::ValueRef;
use rusqlite::{params, Connection, OptionalExtension};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{mpsc, oneshot};

/// The schema version this code reads and writes (`meta.schema_version`).
const SCHEMA_VERSION: u32 = 3;

/// The file name of the store inside its directory.
const FILE_NAME: &str = "health.sqlite";

/// The file name of the lock file inside the store's directory.
const LOCK_FILE_NAME: &str = "health.lock";

/// How long a connection waits for a lock held by another connection before failing with "database is locked".
const BUSY_TIMEOUT: Duration = Duration::from_secs(10);

/// The smallest [`StoreOptions::max_bytes`]: room for the schema and some reports.
pub const MIN_MAX_BYTES: u64 = 64 * 1024;

/// The largest [`StoreOptions::queue_capacity`] (tokio's bounded channel refuses more).
pub const MAX_QUEUE_CAPACITY: usize = usize::MAX >> 3;

/// SQLite's largest `max_page_count` (its default): no quota.
const UNLIMITED_PAGES: u64 = 0xffff_fffe;

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS reports (
    unit TEXT NOT NULL,
    check_id INTEGER NOT NULL,
    cycle INTEGER NOT NULL,
    time TEXT NOT NULL,
    complete INTEGER NOT NULL,
    json TEXT NOT NULL,
    PRIMARY KEY (unit, check_id)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS units (
    unit TEXT PRIMARY KEY,
    last_check INTEGER NOT NULL,
    trend TEXT
);
CREATE TABLE IF NOT EXISTS maintenance (
    unit TEXT NOT NULL,
    life INTEGER NOT NULL,
    after_check INTEGER NOT NULL,
    json TEXT NOT NULL,
    PRIMARY KEY (unit, life)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS alert_events (
    unit TEXT NOT NULL,
    check_id INTEGER NOT NULL,
    alert INTEGER NOT NULL,
    json TEXT NOT NULL,
    PRIMARY KEY (unit, check_id)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS alert_actions (
    unit TEXT NOT NULL,
    alert INTEGER NOT NULL,
    seq INTEGER NOT NULL,
    json TEXT NOT NULL,
    PRIMARY KEY (unit, alert, seq)
) WITHOUT ROWID;
";

/// Why a store operation failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StoreError {
    /// The store directory could not be created.
    #[error("creating the store directory {}: {source}", path.display())]
    Io {
        /// The directory.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The lock file could not be created, opened or locked (not because another holder has it: that is
    /// [`StoreError::Locked`]).
    #[error("locking the store with {}: {source}", path.display())]
    Lock {
        /// The lock file, `<dir>/health.lock`.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Another store holds the directory's lock: another node (or another `Store` of this process) uses the file.
    #[error("the store {} is in use by another prognostics node ({holder})", path.display())]
    Locked {
        /// The database file, `<dir>/health.sqlite`.
        path: PathBuf,
        /// Who holds the lock, as it wrote into the lock file (pid, host, since when).
        holder: String,
    },
    /// A [`StoreOptions`] value is out of its range.
    #[error("store option `{field}`: {reason}")]
    Options {
        /// The option's field name.
        field: &'static str,
        /// Why it is refused.
        reason: String,
    },
    /// The database file could not be opened, set up (journal mode, synchronous, schema) or read at open.
    #[error("opening the store {}: {source}", path.display())]
    Open {
        /// The database file.
        path: PathBuf,
        /// The cause.
        source: rusqlite::Error,
    },
    /// SQLite refused WAL mode (e.g. a file system without shared memory): durability and concurrent reads would
    /// not hold.
    #[error("the store {} runs in journal mode `{mode}`, not `wal`", path.display())]
    JournalMode {
        /// The database file.
        path: PathBuf,
        /// The mode SQLite reported.
        mode: String,
    },
    /// The file was written by another version of the schema.
    #[error("the store {} has schema version `{found}`, this program uses version {expected}", path.display())]
    SchemaVersion {
        /// The database file.
        path: PathBuf,
        /// The version found in `meta.schema_version`.
        found: String,
        /// The version this program uses.
        expected: u32,
    },
    /// The writer thread could not be started.
    #[error("starting the store writer thread: {0}")]
    Spawn(#[source] std::io::Error),
    /// A statement of one operation failed (nothing of that operation was written).
    #[error("store: {0}")]
    Sql(#[from] rusqlite::Error),
    /// The batch this write belonged to could not be committed: none of its writes is stored.
    #[error("committing a batch of {jobs} store writes: {source}")]
    Batch {
        /// Number of writes in the batch.
        jobs: usize,
        /// The cause (shared by every write of the batch).
        source: Arc<rusqlite::Error>,
    },
    /// The batch this write belonged to did not fit: the disk is full or the database reached its
    /// [`StoreOptions::max_bytes`] quota. None of the batch's writes is stored; later writes are still attempted.
    #[error("the store {} is full (disk or `max_bytes` quota): nothing written", path.display())]
    Full {
        /// The database file.
        path: PathBuf,
    },
    /// A value does not fit the store's integer columns (i64).
    #[error("`{field}` = {value} exceeds the largest storable value {}", i64::MAX)]
    OutOfRange {
        /// The field (`check` or `cycle`).
        field: &'static str,
        /// The value.
        value: u64,
    },
    /// The report does not encode to JSON that parses back (e.g. a NaN or infinite number, which JSON has not):
    /// it would be unreadable once stored, so it is refused.
    #[error("report {check} of unit `{unit}` cannot be stored: {reason}")]
    Unencodable {
        /// The report's unit.
        unit: String,
        /// The report's check id.
        check: u64,
        /// Why.
        reason: String,
    },
    /// A stored report row is unreadable: a column of the wrong type, JSON that does not parse, or JSON that
    /// disagrees with the row's indexed columns.
    #[error("stored report {check} of unit `{unit}` is corrupt: {reason}")]
    Corrupt {
        /// The row's unit.
        unit: String,
        /// The row's check id (0 if that column itself is unreadable).
        check: u64,
        /// What is wrong.
        reason: String,
    },
    /// A stored maintenance row is unreadable: a column of the wrong type, JSON that does not parse, or JSON that
    /// disagrees with the row's unit and life.
    #[error("stored maintenance of life {life} of unit `{unit}` is corrupt: {reason}")]
    CorruptMaintenance {
        /// The row's unit.
        unit: String,
        /// The row's life (0 if that column itself is unreadable).
        life: i64,
        /// What is wrong.
        reason: String,
    },
    /// The writer thread is gone (it stopped or panicked): the write was not acknowledged and may not be stored.
    #[error("the store writer thread is gone")]
    Closed,
}

/// How a store is opened ([`Store::open_with`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoreOptions {
    /// How many writes may wait for the writer thread; a write beyond waits for room. Also the largest batch of
    /// one commit. At least 1, at most [`MAX_QUEUE_CAPACITY`].
    pub queue_capacity: usize,
    /// The largest size of the database file in bytes (SQLite's `max_page_count`, rounded down to whole pages;
    /// the WAL file comes on top until the next checkpoint folds it in). `None`: no quota beyond the disk. At least
    /// [`MIN_MAX_BYTES`]. A quota below the file's current size holds it at that size.
    pub max_bytes: Option<u64>,
}

impl Default for StoreOptions {
    /// A queue of 1024 writes, no size quota.
    fn default() -> Self {
        StoreOptions { queue_capacity: 1024, max_bytes: None }
    }
}

impl StoreOptions {
    /// Checks every field's range ([`StoreError::Options`] naming the first field out of it).
    pub fn validate(&self) -> Result<(), StoreError> {
        if self.queue_capacity == 0 {
            return Err(StoreError::Options { field: "queue_capacity", reason: "must be at least 1".into() });
        }
        if self.queue_capacity > MAX_QUEUE_CAPACITY {
            return Err(StoreError::Options {
                field: "queue_capacity",
                reason: format!("{} exceeds the largest, {MAX_QUEUE_CAPACITY}", self.queue_capacity),
            });
        }
        validate_max_bytes(self.max_bytes)
    }
}

fn validate_max_bytes(max_bytes: Option<u64>) -> Result<(), StoreError> {
    match max_bytes {
        Some(b) if b < MIN_MAX_BYTES => Err(StoreError::Options {
            field: "max_bytes",
            reason: format!("{b} bytes is below the smallest quota, {MIN_MAX_BYTES} bytes"),
        }),
        _ => Ok(()),
    }
}

/// The store's write state ([`Store::health`]), updated by the writer thread after every batch.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct StoreHealth {
    /// Whether the last batch committed (true before the first). False after a failed batch (e.g. the disk or the
    /// quota is full, [`StoreError::Full`]), true again after the next committed one; false once the writer thread
    /// is gone.
    pub writable: bool,
    /// The error of the last failed batch, as its callers got it; kept after writing resumed. None if no batch
    /// failed.
    pub last_error: Option<String>,
    /// How many writes were not stored because their batch failed, since open. Writes refused for their own
    /// content (e.g. a maintenance life recorded twice) are not counted: the store was writable.
    pub failed_writes: u64,
}

impl StoreHealth {
    fn new() -> Self {
        StoreHealth { writable: true, last_error: None, failed_writes: 0 }
    }
}

/// One page of a history query ([`Store::history_page`]).
#[derive(Debug, Clone, PartialEq)]
pub struct HistoryPage {
    /// The page's reports, oldest first.
    pub reports: Vec<HealthReport>,
    /// The query of the next page, when matches were left out.
    pub next: Option<HistoryQuery>,
}

/// What the store knows of one unit at start.
#[derive(Debug, Clone, PartialEq)]
pub struct UnitResume {
    /// Unit id.
    pub unit: String,
    /// Highest check id started ([`Store::record_check_started`]) or reported ([`Store::append`]); 0 if none. A
    /// damaged report or maintenance row still counts when its own check id column is readable (the id was used).
    pub last_check: u64,
    /// Every readable stored report of the unit, oldest (lowest check id) first.
    pub reports: Vec<HealthReport>,
    /// The last trend text saved with [`Store::append`] (None if none was ever saved, or it is unreadable).
    pub trend: Option<String>,
    /// Every readable recorded maintenance of the unit ([`Store::record_maintenance`]), oldest (lowest life) first.
    pub maintenance: Vec<MaintenanceRecord>,
    /// The unit's unreadable rows, skipped: one message each, naming the check or life and what is wrong (the
    /// text of [`StoreError::Corrupt`] or [`StoreError::CorruptMaintenance`]; for the unit's own row, which
    /// column). Empty for an intact unit.
    pub damaged: Vec<String>,
}

impl UnitResume {
    /// A unit known only from a table other than `units` so far.
    fn empty(unit: String) -> Self {
        UnitResume {
            unit,
            last_check: 0,
            reports: Vec::new(),
            trend: None,
            maintenance: Vec::new(),
            damaged: Vec::new(),
        }
    }

    /// Raises `last_check` to a damaged row's check id column, if that is a readable non-negative integer.
    fn count_damaged_id(&mut self, id: Result<i64, rusqlite::Error>) {
        if let Some(id) = id.ok().and_then(|id| u64::try_from(id).ok()) {
            self.last_check = self.last_check.max(id);
        }
    }
}

/// The durable health history (see the [module documentation](self)).
///
/// Cheap to clone (an `Arc` inside); every clone uses the same file, lock, writer thread and read connection. The
/// writer thread stops when the last clone is dropped: that drop waits for it to commit the writes still queued
/// (callers that stopped waiting), then releases the directory's lock.
#[derive(Clone)]
pub struct Store {
    inner: Arc<Inner>,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Store").field("path", &self.inner.path).finish_non_exhaustive()
    }
}

struct Inner {
    path: PathBuf,
    /// The queue to the writer thread (`Sender` is `Sync`: every clone of the store sends through it directly).
    /// Taken by `drop` to stop the writer.
    jobs: Option<mpsc::Sender<Job>>,
    /// The read connection (a connection is not `Sync`).
    read: Mutex<Connection>,
    /// Written by the writer thread after every batch.
    health: Arc<Mutex<StoreHealth>>,
    /// Joined by `drop`, before the lock is released.
    writer: Option<std::thread::JoinHandle<()>>,
    /// `<dir>/health.lock`, locked exclusively: closing it (the last field dropped) releases the lock.
    _lock: File,
}

impl Drop for Inner {
    fn drop(&mut self) {
        // The writer drains the queue, commits and ends once the sender is gone; the lock goes after it.
        drop(self.jobs.take());
        if let Some(writer) = self.writer.take() {
            if writer.join().is_err() {
                tracing::error!(path = %self.path.display(), "the store writer thread panicked");
            }
        }
    }
}

/// One write, validated and encoded by the caller, or a change of the write connection's settings.
#[derive(Debug)]
enum Op {
    CheckStarted {
        unit: String,
        check: i64,
    },
    Append {
        unit: String,
        check: i64,
        cycle: i64,
        time: String,
        complete: bool,
        json: String,
        trend: Option<String>,
        /// The alert event the report caused: its alert id and JSON.
        event: Option<(i64, String)>,
    },
    AlertAction {
        unit: String,
        alert: i64,
        json: String,
    },
    Maintenance {
        unit: String,
        life: i64,
        after_check: i64,
        json: String,
    },
    /// Run on its own, between batches (a setting is not part of a transaction).
    SetMaxBytes {
        max_bytes: Option<u64>,
    },
}

struct Job {
    op: Op,
    reply: oneshot::Sender<Result<(), StoreError>>,
}

fn to_i64(field: &'static str, value: u64) -> Result<i64, StoreError> {
    i64::try_from(value).map_err(|_| StoreError::OutOfRange { field, value })
}

impl Store {
    /// Opens the store in `dir` with the default [`StoreOptions`] (see [`Store::open_with`]).
    pub fn open(dir: &Path) -> Result<Store, StoreError> {
        Store::open_with(dir, &StoreOptions::default())
    }

    /// Opens the store in `dir`, creating the directory and the file `<dir>/health.sqlite` if needed.
    ///
    /// Checks `options` ([`StoreError::Options`]); takes the directory's lock, `<dir>/health.lock`
    /// ([`StoreError::Locked`] at once if another store holds it); sets `journal_mode=WAL` (an error if SQLite
    /// reports another mode), `synchronous=FULL`, a busy timeout (10 s) and the size quota; creates the schema if
    /// absent, refuses a file of another schema version ([`StoreError::SchemaVersion`]), opens the read connection
    /// and starts the writer thread. Blocking (file I/O): call it at start, before serving.
    pub fn open_with(dir: &Path, options: &StoreOptions) -> Result<Store, StoreError> {
        options.validate()?;
        std::fs::create_dir_all(dir).map_err(|source| StoreError::Io { path: dir.to_path_buf(), source })?;
        let path = dir.join(FILE_NAME);
        let lock = lock_dir(dir, &path)?;
        let write = open_write_connection(&path)?;
        set_max_page_count(&write, options.max_bytes)
            .map_err(|source| StoreError::Open { path: path.clone(), source })?;
        let read = open_read_connection(&path)?;
        let (jobs, queue) = mpsc::channel(options.queue_capacity);
        let health = Arc::new(Mutex::new(StoreHealth::new()));
        let writer = Writer { conn: write, path: path.clone(), health: Arc::clone(&health) };
        let capacity = options.queue_capacity;
        let writer = std::thread::Builder::new()
            .name("eha-store-writer".into())
            .spawn(move || writer.run(queue, capacity))
            .map_err(StoreError::Spawn)?;
        tracing::debug!(path = %path.display(), "store opened");
        Ok(Store {
            inner: Arc::new(Inner {
                path,
                jobs: Some(jobs),
                read: Mutex::new(read),
                health,
                writer: Some(writer),
                _lock: lock,
            }),
        })
    }

    /// The database file, `<dir>/health.sqlite`.
    pub fn path(&self) -> &Path {
        &self.inner.path
    }

    /// The store's write state: whether the last batch committed, the last batch error, how many writes failed
    /// batches lost. Cheap (no I/O).
    pub fn health(&self) -> StoreHealth {
        let mut health = self.inner.health.lock().unwrap_or_else(|poisoned| poisoned.into_inner()).clone();
        if self.inner.jobs.as_ref().is_none_or(|jobs| jobs.is_closed()) {
            health.writable = false;
        }
        health
    }

    /// Changes the size quota ([`StoreOptions::max_bytes`]) of the open store, e.g. to let a full store write
    /// again (another open of the directory is refused while this one holds it). Queued behind the writes already
    /// waiting; later writes see the new quota.
    ///
    /// Errors: [`StoreError::Options`] if `max_bytes` is below [`MIN_MAX_BYTES`]; [`StoreError::Closed`] if the
    /// writer thread is gone; SQL errors.
    pub async fn set_max_bytes(&self, max_bytes: Option<u64>) -> Result<(), StoreError> {
        validate_max_bytes(max_bytes)?;
        self.submit(Op::SetMaxBytes { max_bytes }).await
    }

    /// Every unit's resume state (for the node's start), sorted by unit id, read in one consistent snapshot.
    ///
    /// An unreadable row is skipped and named in its unit's [`UnitResume::damaged`] (a unit whose `units` row is
    /// unreadable keeps the last check of its readable rows), so that a damaged row does not stop the node. Errors
    /// only if SQLite cannot read the file (SQL errors). Loads every stored report: meant for the start of the node,
    /// not for serving. Blocking.
    pub fn resume(&self) -> Result<Vec<UnitResume>, StoreError> {
        let mut conn = self.read_connection();
        let tx = conn.transaction()?;
        let mut units: BTreeMap<String, UnitResume> = BTreeMap::new();
        {
            let mut stmt = tx.prepare("SELECT unit, last_check, trend FROM units")?;
            let mut rows = stmt.query([])?;
            while let Some(row) = rows.next()? {
                let Some(unit) = unit_of(row, "units")? else { continue };
                let u = resume_entry(&mut units, &unit);
                let damaged = |what: String| format!("the units row of unit `{unit}` is corrupt: {what}");
                match row.get::<_, i64>(1) {
                    Ok(last) => match u64::try_from(last) {
                        Ok(last) => u.last_check = u.last_check.max(last),
                        Err(_) => u.damaged.push(damaged(format!(
                            "negative last_check {last}; the last check is taken from the unit's other rows"
                        ))),
                    },
                    Err(e) => u.damaged.push(damaged(format!(
                        "last_check column: {e}; the last check is taken from the unit's other rows"
                    ))),
                }
                match row.get::<_, Option<String>>(2) {
                    Ok(trend) => u.trend = trend,
                    Err(e) => u.damaged.push(damaged(format!("trend column: {e}; the trend is dropped"))),
                }
            }
        }
        {
            let mut stmt =
                tx.prepare("SELECT unit, check_id, cycle, time, complete, json FROM reports ORDER BY unit, check_id")?;
            let mut rows = stmt.query([])?;
            while let Some(row) = rows.next()? {
                let Some(unit) = unit_of(row, "reports")? else { continue };
                let u = resume_entry(&mut units, &unit);
                match decode_row(&unit, row, 1) {
                    Ok(report) => {
                        u.last_check = u.last_check.max(report.check);
                        u.reports.push(report);
                    }
                    Err(e) => {
                        u.count_damaged_id(row.get(1));
                        u.damaged.push(e.to_string());
                    }
                }
            }
        }
        {
            let mut stmt = tx.prepare("SELECT unit, life, json, after_check FROM maintenance ORDER BY unit, life")?;
            let mut rows = stmt.query([])?;
            while let Some(row) = rows.next()? {
                let Some(unit) = unit_of(row, "maintenance")? else { continue };
                let u = resume_entry(&mut units, &unit);
                match decode_maintenance(&unit, row) {
                    Ok(record) => {
                        u.last_check = u.last_check.max(record.after_check);
                        u.maintenance.push(record);
                    }
                    Err(e) => {
                        u.count_damaged_id(row.get(3));
                        u.damaged.push(e.to_string());
                    }
                }
            }
        }
        tx.commit()?;
        for u in units.values().filter(|u| !u.damaged.is_empty()) {
            tracing::warn!(
                unit = %u.unit,
                damaged = u.damaged.len(),
                first = %u.damaged[0],
                "store: unreadable rows skipped on resume"
            );
        }
        Ok(units.into_values().collect())
    }

    /// Durably records that check `check` of `unit` was started: `last_check` of the unit becomes at least `check`
    /// (it never decreases). Returns once committed (the caller may then send the check request).
    ///
    /// Errors: [`StoreError::OutOfRange`] if `check` exceeds `i64::MAX`; [`StoreError::Full`] if the disk or the
    /// quota is full; [`StoreError::Closed`] if the writer thread is gone; SQL and commit errors. Waits while the
    /// write queue is full. If the future is dropped before it completes, the write may or may not be committed.
    pub async fn record_check_started(&self, unit: &str, check: u64) -> Result<(), StoreError> {
        let check = to_i64("check", check)?;
        self.submit(Op::CheckStarted { unit: unit.to_owned(), check }).await
    }

    /// Durably appends `report`, and when `trend` is `Some` saves it as the unit's trend, in one transaction;
    /// `last_check` of the unit becomes at least the report's check. Returns once committed (the caller may then
    /// publish the report).
    ///
    /// The key is `(unit, check)`: a second append of the same pair replaces the stored report. Errors:
    /// [`StoreError::OutOfRange`] if `check` or `cycle` exceeds `i64::MAX`; [`StoreError::Unencodable`] if the
    /// report's JSON does not parse back (a non-finite number); [`StoreError::Full`] if the disk or the quota is
    /// full; [`StoreError::Closed`] if the writer thread is gone; SQL and commit errors. Waits while the write queue
    /// is full. If the future is dropped before it completes, the write may or may not be committed.
    pub async fn append(&self, report: &HealthReport, trend: Option<String>) -> Result<(), StoreError> {
        self.append_with_event(report, trend, None).await
    }

    /// [`Store::append`], with the alert event the report caused committed in the same transaction: both or
    /// neither are stored. The event's `check` must be the report's.
    pub async fn append_with_event(
        &self,
        report: &HealthReport,
        trend: Option<String>,
        event: Option<&AlertEvent>,
    ) -> Result<(), StoreError> {
        let check = to_i64("check", report.check)?;
        let cycle = to_i64("cycle", report.cycle)?;
        let unencodable =
            |reason: String| StoreError::Unencodable { unit: report.unit.clone(), check: report.check, reason };
        let json = String::from_utf8(eha_proto::to_json(report)).map_err(|e| unencodable(e.to_string()))?;
        eha_proto::from_json::<HealthReport>(json.as_bytes()).map_err(|e| unencodable(e.to_string()))?;
        let event = match event {
            Some(e) => {
                let alert = to_i64("alert", e.alert)?;
                let json = String::from_utf8(eha_proto::to_json(e)).map_err(|e| unencodable(e.to_string()))?;
                eha_proto::from_json::<AlertEvent>(json.as_bytes()).map_err(|e| unencodable(e.to_string()))?;
                Some((alert, json))
            }
            None => None,
        };
        self.submit(Op::Append {
            unit: report.unit.clone(),
            check,
            cycle,
            time: report.time.clone(),
            complete: report.complete,
            json,
            trend,
            event,
        })
        .await
    }

    /// Durably records an operator's action on alert `alert` of `unit` (numbered after the alert's earlier
    /// actions). Returns once committed. Errors as [`Store::record_maintenance`].
    pub async fn record_alert_action(&self, unit: &str, alert: u64, action: &StoredAction) -> Result<(), StoreError> {
        let alert = to_i64("alert", alert)?;
        let json = serde_json::to_string(action).expect("an action is plain data");
        self.submit(Op::AlertAction { unit: unit.to_owned(), alert, json }).await
    }

    /// The alert events of `unit`'s latest `max_alerts` alerts (and the events of no alert among them), oldest
    /// first. Blocking.
    ///
    /// Errors: [`StoreError::Corrupt`] naming the check if a row is unreadable; SQL errors.
    pub fn alert_events(&self, unit: &str, max_alerts: usize) -> Result<Vec<AlertEvent>, StoreError> {
        let conn = self.read_connection();
        let mut stmt = conn.prepare_cached(
            "SELECT check_id, json FROM alert_events WHERE unit = ?1 AND check_id >= coalesce((
                 SELECT min(alert) FROM (SELECT DISTINCT alert FROM alert_events
                                         WHERE unit = ?1 AND alert > 0 ORDER BY alert DESC LIMIT ?2)), 0)
             ORDER BY check_id",
        )?;
        let limit = i64::try_from(max_alerts).unwrap_or(i64::MAX);
        let mut rows = stmt.query(params![unit, limit])?;
        let mut out = Vec::new();
        while let Some(row) = rows.next()? {
            let check: i64 = row.get(0)?;
            let corrupt = |reason: String| StoreError::Corrupt {
                unit: unit.to_owned(),
                check: u64::try_from(check).unwrap_or(0),
                reason: format!("alert event: {reason}"),
            };
            let json = row.get_ref(1)?.as_bytes().map_err(|e| corrupt(e.to_string()))?;
            out.push(eha_proto::from_json::<AlertEvent>(json).map_err(|e| corrupt(e.to_string()))?);
        }
        Ok(out)
    }

    /// The operators' actions on `unit`'s alerts from alert id `from_alert` on, per alert in the order recorded.
    /// Blocking.
    pub fn alert_actions(&self, unit: &str, from_alert: u64) -> Result<Vec<(u64, StoredAction)>, StoreError> {
        let conn = self.read_connection();
        let mut stmt = conn.prepare_cached(
            "SELECT alert, json FROM alert_actions WHERE unit = ?1 AND alert >= ?2 ORDER BY alert, seq",
        )?;
        let mut rows = stmt.query(params![unit, i64::try_from(from_alert).unwrap_or(i64::MAX)])?;
        let mut out = Vec::new();
        while let Some(row) = rows.next()? {
            let alert: i64 = row.get(0)?;
            let alert = u64::try_from(alert).unwrap_or(0);
            let corrupt = |reason: String| StoreError::Corrupt {
                unit: unit.to_owned(),
                check: alert,
                reason: format!("action on alert {alert}: {reason}"),
            };
            let json = row.get_ref(1)?.as_bytes().map_err(|e| corrupt(e.to_string()))?;
            out.push((alert, serde_json::from_slice(json).map_err(|e| corrupt(e.to_string()))?));
        }
        Ok(out)
    }

    /// The latest alert event of `unit`, if any (what its next event follows). Blocking.
    pub fn last_alert_event(&self, unit: &str) -> Result<Option<AlertEvent>, StoreError> {
        let conn = self.read_connection();
        let json: Option<String> = conn
            .prepare_cached("SELECT json FROM alert_events WHERE unit = ? ORDER BY check_id DESC LIMIT 1")?
            .query_row(params![unit], |r| r.get(0))
            .optional()?;
        json.map(|j| {
            eha_proto::from_json::<AlertEvent>(j.as_bytes()).map_err(|e| StoreError::Corrupt {
                unit: unit.to_owned(),
                check: 0,
                reason: format!("latest alert event: {e}"),
            })
        })
        .transpose()
    }

    /// Durably records a maintenance of `record.unit` (the start of its life `record.life`); `last_check` of the
    /// unit becomes at least `record.after_check`. Returns once committed (the caller may then acknowledge it).
    ///
    /// Errors: [`StoreError::OutOfRange`] if `after_check` exceeds `i64::MAX`; SQL errors, among them a constraint
    /// error if that life of the unit is already recorded; [`StoreError::Full`] if the disk or the quota is full;
    /// [`StoreError::Closed`] if the writer thread is gone. Waits while the write queue is full.
    pub async fn record_maintenance(&self, record: &MaintenanceRecord) -> Result<(), StoreError> {
        let after_check = to_i64("after_check", record.after_check)?;
        let json = String::from_utf8(eha_proto::to_json(record)).expect("JSON is UTF-8");
        self.submit(Op::Maintenance { unit: record.unit.clone(), life: i64::from(record.life), after_check, json })
            .await
    }

    /// The recorded maintenance of `unit`, oldest (lowest life) first. Blocking.
    ///
    /// Errors: [`StoreError::CorruptMaintenance`] naming unit and life if a row is unreadable; SQL errors.
    pub fn maintenance(&self, unit: &str) -> Result<Vec<MaintenanceRecord>, StoreError> {
        let conn = self.read_connection();
        let mut stmt = conn.prepare_cached("SELECT unit, life, json FROM maintenance WHERE unit = ? ORDER BY life")?;
        let mut rows = stmt.query(params![unit])?;
        let mut out = Vec::new();
        while let Some(row) = rows.next()? {
            out.push(decode_maintenance(unit, row)?);
        }
        Ok(out)
    }

    /// The reports of `unit` that match `q`, oldest (lowest check id) first.
    ///
    /// The check bounds (inclusive) and time bounds (inclusive, compared as text with the report's `time`, as
    /// [`HistoryQuery::matches`]) are applied in SQL; `last = K` keeps the K most recent (highest check ids) of the
    /// matches, still returned oldest first. Runs on the read connection, concurrently with writes, and sees every
    /// write acknowledged before the call. Blocking (a few milliseconds for a few thousand reports).
    ///
    /// Errors: [`StoreError::Corrupt`] naming unit and check if a matching row is unreadable; SQL errors.
    /// Every match, however many (for the node's own reads of a few reports; serve [`Store::history_page`]).
    pub fn history(&self, unit: &str, q: &HistoryQuery) -> Result<Vec<HealthReport>, StoreError> {
        self.select(unit, q, None)
    }

    fn select(&self, unit: &str, q: &HistoryQuery, limit: Option<usize>) -> Result<Vec<HealthReport>, StoreError> {
        use rusqlite::types::Value;
        let mut sql = String::from("SELECT check_id, cycle, time, complete, json FROM reports WHERE unit = ?");
        let mut args: Vec<Value> = vec![Value::Text(unit.to_owned())];
        if let Some(from) = q.from_check {
            // No stored check id exceeds i64::MAX: a larger lower bound matches nothing.
            let Ok(from) = i64::try_from(from) else { return Ok(Vec::new()) };
            sql.push_str(" AND check_id >= ?");
            args.push(Value::Integer(from));
        }
        if let Some(to) = q.to_check {
            // A bound above i64::MAX excludes nothing.
            if let Ok(to) = i64::try_from(to) {
                sql.push_str(" AND check_id <= ?");
                args.push(Value::Integer(to));
            }
        }
        if let Some(since) = &q.since {
            sql.push_str(" AND time >= ?");
            args.push(Value::Text(since.clone()));
        }
        if let Some(until) = &q.until {
            sql.push_str(" AND time <= ?");
            args.push(Value::Text(until.clone()));
        }
        if let Some(last) = q.last {
            // The K most recent, then oldest first.
            sql = format!("SELECT * FROM ({sql} ORDER BY check_id DESC LIMIT ?)");
            args.push(Value::Integer(i64::try_from(last).unwrap_or(i64::MAX)));
        }
        sql.push_str(" ORDER BY check_id ASC");
        if let Some(limit) = limit {
            sql.push_str(" LIMIT ?");
            args.push(Value::Integer(i64::try_from(limit).unwrap_or(i64::MAX)));
        }
        let conn = self.read_connection();
        let mut stmt = conn.prepare_cached(&sql)?;
        let mut rows = stmt.query(rusqlite::params_from_iter(args))?;
        let mut out = Vec::new();
        while let Some(row) = rows.next()? {
            out.push(decode_row(unit, row, 0)?);
        }
        Ok(out)
    }

    /// One page of [`Store::history`]: at most `q.page_size()` of the matches, oldest first, and the query of the
    /// next page when matches were left out ([`HistoryQuery::next_page`]). Reads at most one report more than the
    /// page, whatever the history's size. Blocking.
    ///
    /// Errors: as [`Store::history`].
    pub fn history_page(&self, unit: &str, q: &HistoryQuery) -> Result<HistoryPage, StoreError> {
        let size = q.page_size();
        let mut reports = self.select(unit, q, Some(size + 1))?;
        let next = if reports.len() > size {
            reports.truncate(size);
            reports.last().and_then(|r| q.next_page(r.check))
        } else {
            None
        };
        Ok(HistoryPage { reports, next })
    }

    /// Every unit that has a stored report or a started check, sorted (byte order of the UTF-8 ids). Blocking.
    pub fn units(&self) -> Result<Vec<String>, StoreError> {
        let conn = self.read_connection();
        let mut stmt = conn.prepare_cached("SELECT unit FROM units UNION SELECT unit FROM reports ORDER BY unit")?;
        let units = stmt.query_map([], |row| row.get::<_, String>(0))?.collect::<Result<Vec<_>, _>>()?;
        Ok(units)
    }

    /// The read connection. A panic while it was held leaves it usable (SQLite rolls back an unfinished read), so
    /// poisoning is ignored.
    fn read_connection(&self) -> std::sync::MutexGuard<'_, Connection> {
        self.inner.read.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// Queues a job, waiting for room in the bounded queue (without blocking the runtime thread), and waits for its
    /// answer.
    async fn submit(&self, op: Op) -> Result<(), StoreError> {
        let jobs = self.inner.jobs.as_ref().ok_or(StoreError::Closed)?;
        let (reply, answer) = oneshot::channel();
        jobs.send(Job { op, reply }).await.map_err(|_| StoreError::Closed)?;
        answer.await.map_err(|_| StoreError::Closed)?
    }
}

/// The resume state of `unit`, created empty on first sight.
fn resume_entry<'a>(units: &'a mut BTreeMap<String, UnitResume>, unit: &str) -> &'a mut UnitResume {
    units.entry(unit.to_owned()).or_insert_with(|| UnitResume::empty(unit.to_owned()))
}

/// The unit id of a row (its column 0) for [`Store::resume`]: its text (a damaged one lossily decoded, so that the
/// damage is named under the unit it most likely belongs to); None for a row without a unit, which is skipped.
fn unit_of(row: &rusqlite::Row<'_>, table: &'static str) -> Result<Option<String>, StoreError> {
    Ok(Some(match row.get_ref(0)? {
        ValueRef::Text(t) | ValueRef::Blob(t) => String::from_utf8_lossy(t).into_owned(),
        ValueRef::Integer(i) => i.to_string(),
        ValueRef::Real(f) => f.to_string(),
        ValueRef::Null => {
            tracing::warn!(table, "store: a row without a unit is skipped on resume");
            return Ok(None);
        }
    }))
}

/// Decodes a maintenance row (`unit, life, json`), checking the JSON against the columns.
fn decode_maintenance(unit: &str, row: &rusqlite::Row<'_>) -> Result<MaintenanceRecord, StoreError> {
    let corrupt = |life: i64, reason: String| StoreError::CorruptMaintenance { unit: unit.to_owned(), life, reason };
    let life: i64 = row.get(1).map_err(|e| corrupt(0, format!("life column: {e}")))?;
    let json = row.get_ref(2)?.as_bytes().map_err(|e| corrupt(life, format!("json column: {e}")))?;
    let record: MaintenanceRecord = eha_proto::from_json(json).map_err(|e| corrupt(life, e.to_string()))?;
    if record.unit != unit || i64::from(record.life) != life {
        return Err(corrupt(life, format!("the JSON is of {} life {}", record.unit, record.life)));
    }
    Ok(record)
}

/// Decodes a report row whose columns from `first` are `check_id, cycle, time, complete, json`, checking the JSON
/// against the columns.
fn decode_row(unit: &str, row: &rusqlite::Row<'_>, first: usize) -> Result<HealthReport, StoreError> {
    let check_id: i64 = row.get(first).map_err(|e| StoreError::Corrupt {
        unit: unit.to_owned(),
        check: 0,
        reason: format!("check_id column: {e}"),
    })?;
    let corrupt = |reason: String| StoreError::Corrupt {
        unit: unit.to_owned(),
        check: u64::try_from(check_id).unwrap_or(0),
        reason,
    };
    let check = u64::try_from(check_id).map_err(|_| corrupt(format!("negative check_id {check_id}")))?;
    let cycle: i64 = row.get(first + 1).map_err(|e| corrupt(format!("cycle column: {e}")))?;
    let time: String = row.get(first + 2).map_err(|e| corrupt(format!("time column: {e}")))?;
    let complete: bool = row.get(first + 3).map_err(|e| corrupt(format!("complete column: {e}")))?;
    // TEXT as written by `append`; a BLOB of the same bytes is accepted.
    let json = row.get_ref(first + 4)?.as_bytes().map_err(|e| corrupt(format!("json column: {e}")))?;
    let report: HealthReport = eha_proto::from_json(json).map_err(|e| corrupt(e.to_string()))?;
    if report.unit != unit {
        return Err(corrupt(format!("the JSON is of unit `{}`", report.unit)));
    }
    if report.check != check {
        return Err(corrupt(format!("the JSON is of check {}", report.check)));
    }
    if i64::try_from(report.cycle).ok() != Some(cycle) {
        return Err(corrupt(format!("the JSON has cycle {}, the row {cycle}", report.cycle)));
    }
    if report.time != time {
        return Err(corrupt(format!("the JSON has time `{}`, the row `{time}`", report.time)));
    }
    if report.complete != complete {
        return Err(corrupt(format!("the JSON has complete {}, the row {complete}", report.complete)));
    }
    Ok(report)
}

/// Takes the exclusive lock on `<dir>/health.lock` (without waiting) and writes the holder's identity into it.
/// `db` is the database file, named by [`StoreError::Locked`].
fn lock_dir(dir: &Path, db: &Path) -> Result<File, StoreError> {
    let path = dir.join(LOCK_FILE_NAME);
    // Not truncated at open: the holder's identity must stay readable until this open holds the lock.
    let file = crate::try_lock_file(&path)
        .map_err(|source| StoreError::Lock { path: path.clone(), source })?
        .ok_or_else(|| StoreError::Locked { path: db.to_path_buf(), holder: read_holder(&path) })?;
    let identity = holder_identity();
    let written = file.set_len(0).and_then(|()| (&file).write_all(identity.as_bytes()));
    if let Err(e) = written {
        // The lock is what protects the file; the identity only explains a refusal.
        tracing::warn!(path = %path.display(), error = %e, "store: locked, but the holder's identity is not written");
    }
    Ok(file)
}

/// Who holds the lock, as read from the lock file (its first 4 KiB, trimmed).
fn read_holder(path: &Path) -> String {
    let mut bytes = Vec::new();
    match File::open(path).and_then(|f| f.take(4096).read_to_end(&mut bytes)) {
        Ok(_) => match String::from_utf8_lossy(&bytes).trim() {
            "" => format!("holder unknown: {} is empty", path.display()),
            holder => holder.to_owned(),
        },
        Err(e) => format!("holder unknown: reading {}: {e}", path.display()),
    }
}

/// This process's identity for the lock file: pid, host and the time the lock was taken (RFC 3339).
fn holder_identity() -> String {
    let since = humantime::format_rfc3339_seconds(std::time::SystemTime::now());
    format!("pid {} on host {} since {since}", std::process::id(), hostname())
}

/// The host name, from the kernel, `/etc/hostname` or `HOSTNAME`; `unknown` if none is readable.
fn hostname() -> String {
    ["/proc/sys/kernel/hostname", "/etc/hostname"]
        .iter()
        .filter_map(|p| std::fs::read_to_string(p).ok())
        .chain(std::env::var("HOSTNAME").ok())
        .map(|h| h.trim().to_owned())
        .find(|h| !h.is_empty())
        .unwrap_or_else(|| "unknown".to_owned())
}

/// Sets the write connection's size quota: `max_page_count` = `max_bytes` / page size (None: SQLite's largest).
/// Returns the page count SQLite set, which is never below the file's current size.
fn set_max_page_count(conn: &Connection, max_bytes: Option<u64>) -> Result<u64, rusqlite::Error> {
    let pages = match max_bytes {
        None => UNLIMITED_PAGES,
        Some(bytes) => {
            let page_size: i64 = conn.query_row("PRAGMA page_size", [], |r| r.get(0))?;
            let page_size = u64::try_from(page_size).unwrap_or(1).max(1);
            (bytes / page_size).clamp(1, UNLIMITED_PAGES)
        }
    };
    // A pragma takes no bound parameter; `pages` is an integer.
    let set: i64 = conn.query_row(&format!("PRAGMA max_page_count = {pages}"), [], |r| r.get(0))?;
    tracing::debug!(?max_bytes, pages = set, "store: max_page_count set");
    Ok(u64::try_from(set).unwrap_or(0))
}

/// Whether `e` says the disk or the database's quota is full: SQLITE_FULL (which SQLite's VFS also reports for a
/// write that met ENOSPC), or an I/O error of kind `StorageFull` (ENOSPC) anywhere in its sources.
fn is_full(e: &rusqlite::Error) -> bool {
    if let rusqlite::Error::SqliteFailure(f, _) = e {
        if f.code == rusqlite::ErrorCode::DiskFull {
            return true;
        }
    }
    let mut source = std::error::Error::source(e);
    while let Some(s) = source {
        if s.downcast_ref::<std::io::Error>().is_some_and(|io| io.kind() == std::io::ErrorKind::StorageFull) {
            return true;
        }
        source = s.source();
    }
    false
}

/// Opens the write connection: WAL, synchronous FULL, busy timeout, schema created or checked.
fn open_write_connection(path: &Path) -> Result<Connection, StoreError> {
    let open = |source| StoreError::Open { path: path.to_path_buf(), source };
    let conn = Connection::open(path).map_err(open)?;
    conn.busy_timeout(BUSY_TIMEOUT).map_err(open)?;
    let mode: String = conn.query_row("PRAGMA journal_mode=WAL", [], |r| r.get(0)).map_err(open)?;
    if !mode.eq_ignore_ascii_case("wal") {
        return Err(StoreError::JournalMode { path: path.to_path_buf(), mode });
    }
    conn.pragma_update(None, "synchronous", "FULL").map_err(open)?;
    let synchronous: i64 = conn.query_row("PRAGMA synchronous", [], |r| r.get(0)).map_err(open)?;
    if synchronous != 2 {
        // 2 = FULL; anything else would weaken the durability promise.
        return Err(open(rusqlite::Error::InvalidParameterName(format!("synchronous is {synchronous}, not FULL (2)"))));
    }
    init_schema(&conn, path)?;
    Ok(conn)
}

/// Creates the schema of a new file, or checks the version of an existing one, in one immediate transaction (two
/// processes opening a new file at once cannot both create it).
fn init_schema(conn: &Connection, path: &Path) -> Result<(), StoreError> {
    let open = |source| StoreError::Open { path: path.to_path_buf(), source };
    conn.execute_batch("BEGIN IMMEDIATE").map_err(open)?;
    let result = (|| {
        conn.execute_batch("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
            .map_err(open)?;
        let found: Option<String> = conn
            .query_row("SELECT value FROM meta WHERE key = 'schema_version'", [], |r| r.get(0))
            .optional()
            .map_err(open)?;
        match found {
            None => {
                conn.execute(
                    "INSERT INTO meta (key, value) VALUES ('schema_version', ?1)",
                    params![SCHEMA_VERSION.to_string()],
                )
                .map_err(open)?;
            }
            Some(v) if v.trim() == SCHEMA_VERSION.to_string() => {}
            // Versions 1 and 2 lack only tables (maintenance; the alert tables), which SCHEMA below creates.
            Some(v) if v.trim() == "1" || v.trim() == "2" => {
                conn.execute(
                    "UPDATE meta SET value = ?1 WHERE key = 'schema_version'",
                    params![SCHEMA_VERSION.to_string()],
                )
                .map_err(open)?;
                tracing::info!(path = %path.display(), from = v.trim(), "store upgraded to schema version 3");
            }
            Some(found) => {
                return Err(StoreError::SchemaVersion { path: path.to_path_buf(), found, expected: SCHEMA_VERSION })
            }
        }
        conn.execute_batch(SCHEMA).map_err(open)?;
        conn.execute_batch("COMMIT").map_err(open)
    })();
    if result.is_err() && !conn.is_autocommit() {
        if let Err(e) = conn.execute_batch("ROLLBACK") {
            tracing::warn!(path = %path.display(), error = %e, "store: rolling back the schema set-up failed");
        }
    }
    result
}

/// Opens the read connection (query-only: a bug cannot write through it).
fn open_read_connection(path: &Path) -> Result<Connection, StoreError> {
    let open = |source| StoreError::Open { path: path.to_path_buf(), source };
    let conn = Connection::open(path).map_err(open)?;
    conn.busy_timeout(BUSY_TIMEOUT).map_err(open)?;
    conn.pragma_update(None, "query_only", true).map_err(open)?;
    Ok(conn)
}

/// The writer thread's state: the write connection, and where it reports each batch's outcome.
struct Writer {
    conn: Connection,
    path: PathBuf,
    health: Arc<Mutex<StoreHealth>>,
}

/// What became of a batch of writes.
#[derive(Debug)]
enum BatchOutcome {
    /// Committed (each write's own result was sent to its caller).
    Committed,
    /// Not committed: none of its `jobs` writes is stored; every caller got `error` (its text).
    Failed { jobs: usize, error: String },
}

impl Writer {
    /// Blocks for one job, takes the jobs already queued (at most `capacity` in all) and runs them in queue order:
    /// the writes in one transaction ([`process_batch`]), a quota change on its own between them. Ends when every
    /// sender (every `Store` clone) is dropped and the queue is drained.
    fn run(self, mut queue: mpsc::Receiver<Job>, capacity: usize) {
        let mut jobs = Vec::new();
        while queue.blocking_recv_many(&mut jobs, capacity) > 0 {
            let mut writes = Vec::new();
            for job in jobs.drain(..) {
                match job.op {
                    Op::SetMaxBytes { max_bytes } => {
                        self.commit(std::mem::take(&mut writes));
                        let result = set_max_page_count(&self.conn, max_bytes).map(drop).map_err(StoreError::Sql);
                        if let Err(e) = &result {
                            tracing::warn!(path = %self.path.display(), error = %e, "store: changing the quota failed");
                        }
                        let _ = job.reply.send(result);
                    }
                    _ => writes.push(job),
                }
            }
            self.commit(writes);
        }
        tracing::debug!(path = %self.path.display(), "store writer: every store handle dropped, stopping");
    }

    /// Runs `writes` as one batch and records its outcome in the store's health.
    fn commit(&self, writes: Vec<Job>) {
        if writes.is_empty() {
            return;
        }
        process_batch(&self.conn, &self.path, writes, |outcome| self.record(outcome));
    }

    /// Updates the health after a batch; logs only a change of state (one warning when writes start failing, one
    /// notice when they commit again), not every failed write.
    fn record(&self, outcome: &BatchOutcome) {
        let mut health = self.health.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        let was_writable = health.writable;
        match outcome {
            BatchOutcome::Committed => {
                health.writable = true;
                let failed_writes = health.failed_writes;
                drop(health);
                if !was_writable {
                    tracing::info!(path = %self.path.display(), failed_writes, "store writable again");
                }
            }
            BatchOutcome::Failed { jobs, error } => {
                health.writable = false;
                health.failed_writes += *jobs as u64;
                health.last_error = Some(error.clone());
                drop(health);
                if was_writable {
                    tracing::warn!(
                        path = %self.path.display(),
                        %error,
                        "store not writable: writes fail (and are still attempted) until a batch commits again"
                    );
                }
            }
        }
    }
}

/// Runs a batch and answers each job: its own result if the batch committed; if not, [`StoreError::Full`] when the
/// disk or the quota is full, the batch error otherwise. Calls `record` with the outcome before answering any job,
/// so that a caller that got its answer sees the store's health after its batch.
fn process_batch(conn: &Connection, path: &Path, batch: Vec<Job>, record: impl FnOnce(&BatchOutcome)) {
    let (ops, replies): (Vec<Op>, Vec<_>) = batch.into_iter().map(|j| (j.op, j.reply)).unzip();
    let started = std::time::Instant::now();
    match run_batch(conn, &ops) {
        Ok(results) => {
            let failed = results.iter().filter(|r| r.is_err()).count();
            tracing::debug!(jobs = ops.len(), failed, elapsed = ?started.elapsed(), "store batch committed");
            record(&BatchOutcome::Committed);
            for ((reply, result), op) in replies.into_iter().zip(results).zip(&ops) {
                if let Err(e) = &result {
                    tracing::warn!(error = %e, op = ?op_summary(op), "store write failed");
                }
                // A caller that stopped waiting gets no answer; its write is committed all the same.
                let _ = reply.send(result.map_err(StoreError::Sql));
            }
        }
        Err(e) => {
            let jobs = ops.len();
            let full = is_full(&e);
            let source = Arc::new(e);
            let error = || {
                if full {
                    StoreError::Full { path: path.to_path_buf() }
                } else {
                    StoreError::Batch { jobs, source: Arc::clone(&source) }
                }
            };
            let outcome = BatchOutcome::Failed { jobs, error: error().to_string() };
            record(&outcome);
            for reply in replies {
                let _ = reply.send(Err(error()));
            }
        }
    }
}

/// Unit and check of a write, for logs (the JSON and trend are left out).
fn op_summary(op: &Op) -> (&str, &str, i64) {
    match op {
        Op::CheckStarted { unit, check } => ("check started", unit, *check),
        Op::Append { unit, check, .. } => ("append", unit, *check),
        Op::AlertAction { unit, alert, .. } => ("alert action", unit, *alert),
        Op::Maintenance { unit, after_check, .. } => ("maintenance", unit, *after_check),
        Op::SetMaxBytes { max_bytes } => {
            ("set max_bytes", "", max_bytes.map_or(-1, |b| i64::try_from(b).unwrap_or(-1)))
        }
    }
}

/// Runs every op in one transaction, each in its own savepoint. `Ok` holds each op's result once the transaction
/// committed; `Err` means nothing of the batch is stored.
fn run_batch(conn: &Connection, ops: &[Op]) -> Result<Vec<Result<(), rusqlite::Error>>, rusqlite::Error> {
    if !conn.is_autocommit() {
        // A transaction left open by an earlier failure (should not happen: every failure rolls back).
        conn.execute_batch("ROLLBACK")?;
    }
    conn.execute_batch("BEGIN IMMEDIATE")?;
    let result = (|| {
        let mut results = Vec::with_capacity(ops.len());
        for op in ops {
            conn.execute_batch("SAVEPOINT job")?;
            match apply(conn, op) {
                Ok(()) => {
                    conn.execute_batch("RELEASE job")?;
                    results.push(Ok(()));
                }
                Err(e) if conn.is_autocommit() || is_full(&e) => {
                    // SQLite rolled the whole transaction back (I/O error, disk full...): the earlier ops are lost
                    // too. A full database fails the whole batch even when SQLite rolled back only the statement:
                    // the batch's writes get the same answer, and nothing of it is stored.
                    return Err(e);
                }
                Err(e) => {
                    conn.execute_batch("ROLLBACK TO job; RELEASE job")?;
                    results.push(Err(e));
                }
            }
        }
        conn.execute_batch("COMMIT")?;
        Ok(results)
    })();
    if result.is_err() && !conn.is_autocommit() {
        if let Err(e) = conn.execute_batch("ROLLBACK") {
            tracing::warn!(error = %e, "store: rolling back a failed batch failed");
        }
    }
    result
}

/// One op's statements.
fn apply(conn: &Connection, op: &Op) -> Result<(), rusqlite::Error> {
    match op {
        Op::CheckStarted { unit, check } => {
            conn.prepare_cached(
                "INSERT INTO units (unit, last_check, trend) VALUES (?1, ?2, NULL)
                 ON CONFLICT (unit) DO UPDATE SET last_check = max(last_check, excluded.last_check)",
            )?
            .execute(params![unit, check])?;
        }
        Op::Append { unit, check, cycle, time, complete, json, trend, event } => {
            if let Some((alert, event)) = event {
                conn.prepare_cached(
                    "INSERT OR REPLACE INTO alert_events (unit, check_id, alert, json) VALUES (?1, ?2, ?3, ?4)",
                )?
                .execute(params![unit, check, alert, event])?;
            }
            conn.prepare_cached(
                "INSERT OR REPLACE INTO reports (unit, check_id, cycle, time, complete, json)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            )?
            .execute(params![unit, check, cycle, time, complete, json])?;
            conn.prepare_cached(
                "INSERT INTO units (unit, last_check, trend) VALUES (?1, ?2, ?3)
                 ON CONFLICT (unit) DO UPDATE SET last_check = max(last_check, excluded.last_check),
                                                  trend = coalesce(excluded.trend, trend)",
            )?
            .execute(params![unit, check, trend])?;
        }
        Op::AlertAction { unit, alert, json } => {
            conn.prepare_cached(
                "INSERT INTO alert_actions (unit, alert, seq, json)
                 SELECT ?1, ?2, coalesce(max(seq), 0) + 1, ?3 FROM alert_actions WHERE unit = ?1 AND alert = ?2",
            )?
            .execute(params![unit, alert, json])?;
        }
        Op::Maintenance { unit, life, after_check, json } => {
            conn.prepare_cached("INSERT INTO maintenance (unit, life, after_check, json) VALUES (?1, ?2, ?3, ?4)")?
                .execute(params![unit, life, after_check, json])?;
            conn.prepare_cached(
                "INSERT INTO units (unit, last_check, trend) VALUES (?1, ?2, NULL)
                 ON CONFLICT (unit) DO UPDATE SET last_check = max(last_check, excluded.last_check)",
            )?
            .execute(params![unit, after_check])?;
        }
        // The writer runs it between batches (a setting is not rolled back with a transaction).
        Op::SetMaxBytes { max_bytes } => {
            set_max_page_count(conn, *max_bytes)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use eha_proto::{AlertLevel, FaultEstimate, FaultName, Rul};

    /// A complete report of `unit`, check `check`, at second `sec` of a day, with values that depend on the check.
    fn report(unit: &str, check: u64, sec: u32) -> HealthReport {
        let level = check as f64 / 1000.0 + 0.1 / 3.0;
        let faults: BTreeMap<FaultName, FaultEstimate> =
            FaultName::ALL.iter().map(|&n| (n, FaultEstimate { level, low: level * 0.9, high: level * 1.1 })).collect();
        let alerts = FaultName::ALL.iter().map(|&n| (n, AlertLevel::Nominal)).collect();
        let rul = check.is_multiple_of(2).then(|| Rul {
            cycles: 1234.5 + check as f64,
            low: 1000.25,
            high: if check.is_multiple_of(4) { None } else { Some(2000.0) },
            fault: FaultName::SpoolFriction,
            faults: BTreeMap::new(),
            at_limit: Vec::new(),
        });
        HealthReport {
            unit: unit.into(),
            check,
            cycle: check % 1_000_000 * 10,
            time: time(sec),
            complete: check % 5 != 3,
            reason: (check % 5 == 3).then(|| "no monitor telemetry".into()),
            faults,
            alerts,
            health_index: 1.0 - level,
            alert: AlertLevel::Nominal,
            rul_reason: rul.is_none().then(|| "not enough history".into()),
            rul,
            precursors: [("p1".to_owned(), 0.125), ("p2".to_owned(), -3.5e-7)].into_iter().collect(),
            reference: if check.is_multiple_of(3) {
                eha_proto::Reference::Baseline
            } else {
                eha_proto::Reference::Population
            },
            baseline_check: check.is_multiple_of(3).then_some(1),
            baseline_refused: None,
            level_breaks: Vec::new(),
            life: 0,
            freshness: match check % 5 == 3 {
                true => eha_proto::Freshness {
                    status: eha_proto::UnitStatus::Stale,
                    since: Some(time(0)),
                    missing: vec!["monitor".into()],
                },
                false => eha_proto::Freshness::default(),
            },
        }
    }

    /// RFC 3339 UTC with milliseconds, `sec` seconds after 2024-05-01T10:00:00Z (sec < 3600).
    fn time(sec: u32) -> String {
        format!("2024-05-01T10:{:02}:{:02}.000Z", sec / 60, sec % 60)
    }

    fn checks(reports: &[HealthReport]) -> Vec<u64> {
        reports.iter().map(|r| r.check).collect()
    }

    fn all() -> HistoryQuery {
        HistoryQuery::default()
    }

    #[tokio::test]
    async fn appends_read_back_oldest_first_per_unit_with_resume_state() {
        let dir = tempfile::tempdir().expect("tempdir");
        let store = Store::open(dir.path()).expect("open");
        assert_eq!(store.path(), dir.path().join("health.sqlite"));
        let mut a = Vec::new();
        let mut b = Vec::new();
        for (i, &check) in [5u64, 1, 9, 3, 7].iter().enumerate() {
            let r = report("eha-a", check, check as u32);
            store.append(&r, Some(format!("{{\"a\":{i}}}"))).await.expect("append a");
            a.push(r);
            let r = report("eha-b", check * 2, check as u32);
            // Only some appends carry a trend: the last one saved must stay.
            let trend = (i < 3).then(|| format!("{{\"b\":{i}}}"));
            store.append(&r, trend).await.expect("append b");
            b.push(r);
        }
        a.sort_by_key(|r| r.check);
        b.sort_by_key(|r| r.check);
        assert_eq!(store.history("eha-a", &all()).expect("history a"), a);
        assert_eq!(store.history("eha-b", &all()).expect("history b"), b);
        assert!(store.history("eha-c", &all()).expect("history c").is_empty());
        assert_eq!(store.units().expect("units"), ["eha-a", "eha-b"]);

        // A second append of the same (unit, check) replaces the first.
        let mut again = report("eha-a", 3, 3);
        again.health_index = 0.25;
        again.alert = AlertLevel::Caution;
        store.append(&again, None).await.expect("replace");
        a[1] = again;
        assert_eq!(store.history("eha-a", &all()).expect("history a"), a);

        let resume = store.resume().expect("resume");
        assert_eq!(
            resume,
            [
                UnitResume {
                    unit: "eha-a".into(),
                    last_check: 9,
                    reports: a,
                    trend: Some("{\"a\":4}".into()),
                    maintenance: vec![],
                    damaged: vec![],
                },
                UnitResume {
                    unit: "eha-b".into(),
                    last_check: 18,
                    reports: b,
                    trend: Some("{\"b\":2}".into()),
                    maintenance: vec![],
                    damaged: vec![],
                },
            ]
        );
    }

    #[tokio::test]
    async fn history_pages_read_a_page_at_a_time_and_name_the_next() {
        let dir = tempfile::tempdir().expect("tempdir");
        let store = Store::open(dir.path()).expect("open");
        for check in 1..=5 {
            store.append(&report("u", check, check as u32), None).await.expect("append");
        }
        let pages = |q: HistoryQuery| {
            let mut out = Vec::new();
            let mut q = Some(q);
            while let Some(query) = q {
                let page = store.history_page("u", &query).expect("page");
                out.push(checks(&page.reports));
                q = page.next;
            }
            out
        };
        let q = |p: &str| HistoryQuery::from_parameters(p).expect("query");
        assert_eq!(pages(q("limit=2")), vec![vec![1, 2], vec![3, 4], vec![5]]);
        assert_eq!(pages(q("limit=5")), vec![vec![1, 2, 3, 4, 5]]);
        assert_eq!(pages(q("last=3;limit=2")), vec![vec![3, 4], vec![5]], "the 3 most recent, paged");
        assert_eq!(pages(q("to_check=3;limit=3")), vec![vec![1, 2, 3]]);
        assert_eq!(pages(HistoryQuery::default()), vec![vec![1, 2, 3, 4, 5]]);
    }

    #[tokio::test]
    async fn every_history_filter_selects_exactly_the_expected_checks() {
        let dir = tempfile::tempdir().expect("tempdir");
        let store = Store::open(dir.path()).expect("open");
        // Checks 1..=10 at seconds 10, 20, ... 100; another unit's reports must never show up.
        for check in (1..=10u64).rev() {
            store.append(&report("u", check, check as u32 * 10), None).await.expect("append");
            store.append(&report("other", check, check as u32 * 10), None).await.expect("append other");
        }
        let q = |from: Option<u64>, to: Option<u64>, since: Option<u32>, until: Option<u32>, last: Option<usize>| {
            HistoryQuery {
                from_check: from,
                to_check: to,
                since: since.map(time),
                until: until.map(time),
                last,
                ..all()
            }
        };
        let cases: Vec<(HistoryQuery, Vec<u64>)> = vec![
            (q(None, None, None, None, None), (1..=10).collect()),
            (q(Some(4), None, None, None, None), (4..=10).collect()),
            (q(None, Some(4), None, None, None), (1..=4).collect()),
            (q(Some(3), Some(6), None, None, None), (3..=6).collect()),
            (q(Some(6), Some(6), None, None, None), vec![6]),
            (q(Some(11), None, None, None, None), vec![]),
            (q(Some(u64::MAX), None, None, None, None), vec![]),
            (q(None, Some(u64::MAX), None, None, None), (1..=10).collect()),
            // Inclusive time bounds, and times between reports.
            (q(None, None, Some(30), None, None), (3..=10).collect()),
            (q(None, None, Some(31), None, None), (4..=10).collect()),
            (q(None, None, None, Some(70), None), (1..=7).collect()),
            (q(None, None, None, Some(69), None), (1..=6).collect()),
            (q(None, None, Some(25), Some(55), None), vec![3, 4, 5]),
            (q(None, None, Some(101), None, None), vec![]),
            // `last` keeps the most recent of the matches, returned oldest first.
            (q(None, None, None, None, Some(3)), vec![8, 9, 10]),
            (q(None, None, None, None, Some(0)), vec![]),
            (q(None, None, None, None, Some(50)), (1..=10).collect()),
            (q(None, None, None, None, Some(usize::MAX)), (1..=10).collect()),
            (q(Some(2), Some(8), Some(30), Some(70), Some(2)), vec![6, 7]),
            (q(None, Some(5), None, None, Some(2)), vec![4, 5]),
        ];
        for (query, expected) in cases {
            let got = store.history("u", &query).expect("history");
            assert_eq!(checks(&got), expected, "{query:?}");
            assert!(got.iter().all(|r| r.unit == "u" && query.matches(r.check, &r.time)), "{query:?}");
        }
    }

    #[tokio::test]
    async fn everything_survives_reopening_and_last_check_never_decreases() {
        let dir = tempfile::tempdir().expect("tempdir");
        let written: Vec<HealthReport> = (1..=4).map(|c| report("eha-1", c, c as u32)).collect();
        {
            let store = Store::open(dir.path()).expect("open");
            for r in &written {
                store.append(r, Some(format!("trend {}", r.check))).await.expect("append");
            }
            store.record_check_started("eha-2", 7).await.expect("record");
        }
        {
            let store = Store::open(dir.path()).expect("reopen");
            assert_eq!(store.history("eha-1", &all()).expect("history"), written);
            assert_eq!(store.units().expect("units"), ["eha-1", "eha-2"]);
            let resume = store.resume().expect("resume");
            assert_eq!(
                resume,
                [
                    UnitResume {
                        unit: "eha-1".into(),
                        last_check: 4,
                        reports: written.clone(),
                        trend: Some("trend 4".into()),
                        maintenance: vec![],
                        damaged: vec![],
                    },
                    UnitResume {
                        unit: "eha-2".into(),
                        last_check: 7,
                        reports: vec![],
                        trend: None,
                        maintenance: vec![],
                        damaged: vec![],
                    },
                ]
            );
            // Lower ids keep the max; a started check above the reports raises it.
            store.record_check_started("eha-2", 5).await.expect("record 5");
            store.record_check_started("eha-1", 2).await.expect("record 2");
            store.record_check_started("eha-1", 6).await.expect("record 6");
            // An older report appended late does not lower it either.
            store.append(&report("eha-2", 3, 3), None).await.expect("append old");
        }
        let store = Store::open(dir.path()).expect("reopen again");
        let last: Vec<(String, u64)> =
            store.resume().expect("resume").into_iter().map(|u| (u.unit, u.last_check)).collect();
        assert_eq!(last, [("eha-1".to_owned(), 6), ("eha-2".to_owned(), 7)]);
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 4)]
    async fn concurrent_appends_all_land() {
        let dir = tempfile::tempdir().expect("tempdir");
        let store = Store::open(dir.path()).expect("open");
        let tasks: Vec<_> = (0..200u64)
            .map(|i| {
                let store = store.clone();
                tokio::spawn(async move {
                    let unit = format!("eha-{}", i % 4);
                    store.record_check_started(&unit, i + 1).await?;
                    store.append(&report(&unit, i + 1, (i % 3600) as u32), Some(i.to_string())).await
                })
            })
            .collect();
        for t in tasks {
            t.await.expect("task").expect("append");
        }
        let resume = store.resume().expect("resume");
        assert_eq!(resume.iter().map(|u| u.reports.len()).sum::<usize>(), 200);
        let mut total = 0;
        for unit in store.units().expect("units") {
            let got = store.history(&unit, &all()).expect("history");
            assert!(got.windows(2).all(|w| w[0].check < w[1].check));
            total += got.len();
        }
        assert_eq!(total, 200);
    }

    fn maintenance(unit: &str, life: u32, after_check: u64) -> MaintenanceRecord {
        MaintenanceRecord {
            unit: unit.into(),
            life,
            action: if life % 2 == 1 {
                eha_proto::MaintenanceAction::Repair
            } else {
                eha_proto::MaintenanceAction::Replace
            },
            note: (life == 1).then(|| "WO 4711".to_owned()),
            after_check,
            time: format!("2026-12-15T10:00:0{life}.000Z"),
        }
    }

    #[tokio::test]
    async fn maintenance_records_survive_a_reopen_and_a_life_is_recorded_once() {
        let dir = tempfile::tempdir().expect("tempdir");
        let store = Store::open(dir.path()).expect("open");
        store.append(&report("u1", 1, 1), None).await.expect("append");
        store.record_maintenance(&maintenance("u1", 1, 3)).await.expect("first");
        store.record_maintenance(&maintenance("u1", 2, 9)).await.expect("second");
        store.record_maintenance(&maintenance("u2", 1, 0)).await.expect("other unit");
        let again = store.record_maintenance(&maintenance("u1", 2, 12)).await;
        assert!(matches!(again, Err(StoreError::Sql(_))), "{again:?}");
        drop(store);
        let store = Store::open(dir.path()).expect("reopen");
        assert_eq!(store.maintenance("u1").expect("read"), vec![maintenance("u1", 1, 3), maintenance("u1", 2, 9)]);
        let resumed = store.resume().expect("resume");
        let u1 = resumed.iter().find(|u| u.unit == "u1").expect("u1");
        assert_eq!(u1.maintenance, vec![maintenance("u1", 1, 3), maintenance("u1", 2, 9)]);
        // The maintenance's check counts as started: ids after a restart stay above it.
        assert_eq!(u1.last_check, 9);
        let u2 = resumed.iter().find(|u| u.unit == "u2").expect("a unit with only a maintenance record");
        assert_eq!((u2.reports.len(), u2.maintenance.len()), (0, 1));
    }

    #[tokio::test]
    async fn a_version_1_file_is_upgraded_in_place_and_keeps_its_reports() {
        let dir = tempfile::tempdir().expect("tempdir");
        let store = Store::open(dir.path()).expect("open");
        store.append(&report("u1", 1, 1), None).await.expect("append");
        let path = store.path().to_path_buf();
        drop(store);
        // What version 1 wrote: no maintenance table.
        let raw = Connection::open(&path).expect("raw");
        raw.execute_batch("DROP TABLE maintenance; UPDATE meta SET value = '1' WHERE key = 'schema_version'")
            .expect("downgrade");
        drop(raw);
        let store = Store::open(dir.path()).expect("a version-1 file opens");
        assert_eq!(store.history("u1", &HistoryQuery::default()).expect("history").len(), 1);
        store.record_maintenance(&maintenance("u1", 1, 1)).await.expect("the new table is there");
        let raw = Connection::open(&path).expect("raw");
        let v: String = raw.query_row("SELECT value FROM meta WHERE key = 'schema_version'", [], |r| r.get(0)).unwrap();
        assert_eq!(v, "3");
    }

    #[tokio::test]
    async fn a_version_2_file_gets_the_alert_tables_and_an_event_is_stored_with_its_report() {
        use eha_proto::{AlertChange, AlertEvent, AlertLevel};
        let dir = tempfile::tempdir().expect("tempdir");
        let store = Store::open(dir.path()).expect("open");
        store.append(&report("u1", 1, 1), None).await.expect("append");
        let path = store.path().to_path_buf();
        drop(store);
        let raw = Connection::open(&path).expect("raw");
        raw.execute_batch(
            "DROP TABLE alert_events; DROP TABLE alert_actions; UPDATE meta SET value = '2' WHERE key = 'schema_version'",
        )
        .expect("downgrade");
        drop(raw);
        let store = Store::open(dir.path()).expect("a version-2 file opens");
        let r = report("u1", 2, 2);
        let what = eha_proto::AlertEventSummary {
            change: AlertChange::Raised,
            from: AlertLevel::Nominal,
            to: AlertLevel::Caution,
            status: eha_proto::UnitStatus::Fresh,
            check: 2,
            time: r.time.clone(),
        };
        let event = AlertEvent { unit: "u1".into(), alert: 2, what, report: r.clone() };
        store.append_with_event(&r, None, Some(&event)).await.expect("report and event");
        let action = StoredAction {
            action: eha_proto::AlertAction {
                action: eha_proto::AlertActionKind::Acknowledge,
                by: "j.doe".into(),
                note: Some("wo 7".into()),
                time: "t".into(),
            },
            after_check: 2,
        };
        store.record_alert_action("u1", 2, &action).await.expect("first action");
        store.record_alert_action("u1", 2, &action).await.expect("second action");
        drop(store);
        let store = Store::open(dir.path()).expect("reopen");
        assert_eq!(store.alert_events("u1", 10).expect("events"), vec![event.clone()]);
        assert_eq!(store.last_alert_event("u1").expect("last"), Some(event));
        assert_eq!(store.alert_actions("u1", 0).expect("actions"), vec![(2, action.clone()), (2, action)]);
        assert_eq!(store.alert_events("u2", 10).expect("another unit's"), vec![]);
    }

    #[test]
    fn another_schema_version_or_an_uncreatable_directory_is_refused() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = Store::open(dir.path()).expect("open").path().to_path_buf();
        let raw = Connection::open(&path).expect("raw");
        raw.execute("UPDATE meta SET value = '42' WHERE key = 'schema_version'", []).expect("update");
        drop(raw);
        let err = Store::open(dir.path()).expect_err("version 42 must be refused");
        assert!(matches!(&err, StoreError::SchemaVersion { found, expected: 3, .. } if found == "42"), "{err:?}");
        assert!(err.to_string().contains("42"), "{err}");

        // A regular file where a directory is needed.
        let file = dir.path().join("plain-file");
        std::fs::write(&file, b"x").expect("write");
        let bad = file.join("store");
        let err = Store::open(&bad).expect_err("a directory under a file cannot be created");
        assert!(matches!(&err, StoreError::Io { path, .. } if *path == bad), "{err:?}");
        assert!(err.to_string().contains(&bad.display().to_string()), "{err}");

        // A file that is not a database.
        let junk = dir.path().join("junk");
        std::fs::create_dir(&junk).expect("mkdir");
        std::fs::write(junk.join("health.sqlite"), vec![0x5a; 8192]).expect("write");
        let err = Store::open(&junk).expect_err("junk is not a database");
        assert!(matches!(&err, StoreError::Open { .. }), "{err:?}");
        assert!(err.to_string().contains(&junk.join("health.sqlite").display().to_string()), "{err}");
    }

    #[tokio::test]
    async fn corrupt_rows_are_reported_with_unit_and_check() {
        let dir = tempfile::tempdir().expect("tempdir");
        let store = Store::open(dir.path()).expect("open");
        store.append(&report("eha-1", 1, 1), None).await.expect("append");
        let raw = Connection::open(store.path()).expect("raw");
        raw.execute(
            "INSERT INTO reports (unit, check_id, cycle, time, complete, json) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params!["eha-1", 2, 20, time(2), true, "{\"unit\": \"eha-1\", \"check\": 2, trunc"],
        )
        .expect("insert bad json");
        let err = store.history("eha-1", &all()).expect_err("bad JSON");
        assert!(matches!(&err, StoreError::Corrupt { unit, check: 2, .. } if unit == "eha-1"), "{err:?}");
        assert!(err.to_string().contains("eha-1") && err.to_string().contains(" 2 "), "{err}");
        // resume() skips the row and names it instead of failing.
        let resumed = store.resume().expect("resume with a corrupt row");
        assert_eq!(resumed[0].damaged.len(), 1, "{resumed:?}");
        assert!(resumed[0].damaged[0].contains("stored report 2 of unit `eha-1`"), "{resumed:?}");
        // Rows outside the query are not read.
        let one = HistoryQuery { to_check: Some(1), ..all() };
        assert_eq!(checks(&store.history("eha-1", &one).expect("history to 1")), [1]);

        // Valid JSON of another check under check 3.
        let json = String::from_utf8(eha_proto::to_json(&report("eha-1", 4, 3))).expect("utf-8");
        raw.execute(
            "INSERT INTO reports (unit, check_id, cycle, time, complete, json) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params!["eha-1", 3, 40, time(3), true, json],
        )
        .expect("insert mismatched json");
        let q = HistoryQuery { from_check: Some(3), ..all() };
        let err = store.history("eha-1", &q).expect_err("mismatch");
        assert!(matches!(&err, StoreError::Corrupt { unit, check: 3, .. } if unit == "eha-1"), "{err:?}");
    }

    #[test]
    fn the_journal_mode_is_wal() {
        let dir = tempfile::tempdir().expect("tempdir");
        let store = Store::open(dir.path()).expect("open");
        let raw = Connection::open(store.path()).expect("raw");
        let mode: String = raw.query_row("PRAGMA journal_mode", [], |r| r.get(0)).expect("pragma");
        assert_eq!(mode, "wal");
    }

    #[tokio::test]
    async fn ids_beyond_i64_are_refused_naming_the_field() {
        let dir = tempfile::tempdir().expect("tempdir");
        let store = Store::open(dir.path()).expect("open");
        let big = i64::MAX as u64 + 1;
        let err = store.record_check_started("u", big).await.expect_err("check too large");
        assert!(matches!(err, StoreError::OutOfRange { field: "check", value } if value == big), "{err:?}");
        let err = store.append(&report("u", big, 1), None).await.expect_err("check too large");
        assert!(err.to_string().contains("`check`"), "{err}");
        let mut r = report("u", 1, 1);
        r.cycle = u64::MAX;
        let err = store.append(&r, None).await.expect_err("cycle too large");
        assert!(matches!(err, StoreError::OutOfRange { field: "cycle", .. }), "{err:?}");
        // The largest id is stored and read back.
        store.append(&report("u", i64::MAX as u64, 1), None).await.expect("max id");
        let q = HistoryQuery { from_check: Some(i64::MAX as u64), ..all() };
        assert_eq!(checks(&store.history("u", &q).expect("history")), [i64::MAX as u64]);
        assert!(store.units().expect("units") == ["u"]);
    }

    #[tokio::test]
    async fn a_report_with_a_non_finite_number_is_refused() {
        let dir = tempfile::tempdir().expect("tempdir");
        let store = Store::open(dir.path()).expect("open");
        let mut r = report("u", 1, 1);
        r.health_index = f64::NAN;
        let err = store.append(&r, None).await.expect_err("NaN is not JSON");
        assert!(matches!(&err, StoreError::Unencodable { unit, check: 1, .. } if unit == "u"), "{err:?}");
        assert!(store.units().expect("units").is_empty());
    }

    #[test]
    fn one_failing_write_does_not_fail_the_others_of_its_batch() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join(FILE_NAME);
        let conn = open_write_connection(&path).expect("open");
        conn.execute_batch(
            "CREATE TRIGGER refuse_bad BEFORE INSERT ON reports WHEN NEW.unit = 'bad'
             BEGIN SELECT RAISE(ABORT, 'refused by test trigger'); END;",
        )
        .expect("trigger");
        let job = |unit: &str, check: u64| {
            let r = report(unit, check, 1);
            let op = Op::Append {
                unit: r.unit.clone(),
                check: check as i64,
                cycle: r.cycle as i64,
                time: r.time.clone(),
                complete: r.complete,
                json: String::from_utf8(eha_proto::to_json(&r)).expect("utf-8"),
                trend: Some(format!("t{check}")),
                event: None,
            };
            let (reply, answer) = oneshot::channel();
            (Job { op, reply }, answer)
        };
        let (jobs, answers): (Vec<_>, Vec<_>) = [job("good", 1), job("bad", 2), job("good", 3)].into_iter().unzip();
        process_batch(&conn, &path, jobs, |_| {});
        let results: Vec<_> = answers.into_iter().map(|a| a.blocking_recv().expect("answered")).collect();
        assert!(results[0].is_ok() && results[2].is_ok(), "{results:?}");
        assert!(matches!(&results[1], Err(StoreError::Sql(e)) if e.to_string().contains("refused")), "{results:?}");
        let rows: Vec<(String, i64)> = conn
            .prepare("SELECT unit, check_id FROM reports ORDER BY unit, check_id")
            .expect("prepare")
            .query_map([], |r| Ok((r.get(0)?, r.get(1)?)))
            .expect("query")
            .collect::<Result<_, _>>()
            .expect("rows");
        assert_eq!(rows, [("good".to_owned(), 1), ("good".to_owned(), 3)]);
        // The failed write's units row was rolled back with it.
        let bad: i64 = conn.query_row("SELECT count(*) FROM units WHERE unit = 'bad'", [], |r| r.get(0)).expect("n");
        assert_eq!(bad, 0);
    }

    #[tokio::test]
    async fn a_gone_writer_is_reported_as_closed() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join(FILE_NAME);
        drop(open_write_connection(&path).expect("open"));
        let (jobs, queue) = mpsc::channel(1);
        drop(queue);
        let read = Mutex::new(open_read_connection(&path).expect("read"));
        let health = Arc::new(Mutex::new(StoreHealth::new()));
        let _lock = lock_dir(dir.path(), &path).expect("lock");
        let inner = Inner { path, jobs: Some(jobs), read, health, writer: None, _lock };
        let store = Store { inner: Arc::new(inner) };
        assert!(matches!(store.record_check_started("u", 1).await, Err(StoreError::Closed)));
        assert!(matches!(store.append(&report("u", 1, 1), None).await, Err(StoreError::Closed)));
        assert!(matches!(store.set_max_bytes(None).await, Err(StoreError::Closed)));
        assert!(!store.health().writable, "{:?}", store.health());
    }

    #[tokio::test]
    async fn a_second_open_is_refused_naming_the_holder_until_the_last_clone_is_gone() {
        let dir = tempfile::tempdir().expect("tempdir");
        let first = Store::open(dir.path()).expect("open");
        let lock_file = dir.path().join("health.lock");
        let identity = std::fs::read_to_string(&lock_file).expect("the lock file names its holder");
        let pid = format!("pid {} on host ", std::process::id());
        assert!(identity.starts_with(&pid) && identity.contains(" since 20"), "{identity}");

        let err = Store::open(dir.path()).expect_err("the directory is locked");
        match &err {
            StoreError::Locked { path, holder } => {
                assert_eq!(path, first.path());
                assert_eq!(holder, identity.trim());
            }
            other => panic!("{other:?}"),
        }
        let message = err.to_string();
        assert!(message.contains(&first.path().display().to_string()), "{message}");
        assert!(message.contains("in use by another prognostics node (pid "), "{message}");
        // A refused open leaves the holder's identity in place.
        assert_eq!(std::fs::read_to_string(&lock_file).expect("read"), identity);

        // A clone holds the lock as well.
        let second = first.clone();
        drop(first);
        let err = Store::open_with(dir.path(), &StoreOptions::default()).expect_err("a clone is still alive");
        assert!(matches!(err, StoreError::Locked { .. }), "{err:?}");

        // A write whose caller stopped waiting, still queued when the last clone goes: dropping the store commits
        // it before the lock is released.
        let queued = report("u", 1, 1);
        let _ = tokio::time::timeout(Duration::ZERO, second.append(&queued, None)).await;
        drop(second);
        let third = Store::open(dir.path()).expect("the lock is free once the last clone is dropped");
        assert_eq!(third.history("u", &all()).expect("history"), [queued]);
        let identity = std::fs::read_to_string(&lock_file).expect("read");
        assert!(identity.starts_with(&pid), "the new holder wrote its identity: {identity}");
    }

    #[tokio::test]
    async fn options_out_of_range_are_refused_naming_the_field() {
        let dir = tempfile::tempdir().expect("tempdir");
        let not_created = dir.path().join("never");
        let err = Store::open_with(&not_created, &StoreOptions { queue_capacity: 0, max_bytes: None })
            .expect_err("an empty queue");
        assert!(matches!(err, StoreError::Options { field: "queue_capacity", .. }), "{err:?}");
        assert!(err.to_string().contains("`queue_capacity`"), "{err}");
        let err = Store::open_with(&not_created, &StoreOptions { queue_capacity: usize::MAX, max_bytes: None })
            .expect_err("a queue beyond tokio's largest");
        assert!(matches!(err, StoreError::Options { field: "queue_capacity", .. }), "{err:?}");
        let small = StoreOptions { max_bytes: Some(MIN_MAX_BYTES - 1), ..StoreOptions::default() };
        let err = Store::open_with(&not_created, &small).expect_err("a quota below 64 KiB");
        assert!(matches!(err, StoreError::Options { field: "max_bytes", .. }), "{err:?}");
        assert!(err.to_string().contains("`max_bytes`"), "{err}");
        assert!(!not_created.exists(), "options are checked before anything is created");
        assert_eq!(StoreOptions::default(), StoreOptions { queue_capacity: 1024, max_bytes: None });

        let store = Store::open_with(dir.path(), &StoreOptions { queue_capacity: 1, max_bytes: Some(MIN_MAX_BYTES) })
            .expect("the smallest values are valid");
        let err = store.set_max_bytes(Some(1000)).await.expect_err("a quota below 64 KiB");
        assert!(matches!(err, StoreError::Options { field: "max_bytes", .. }), "{err:?}");
        store.append(&report("u", 1, 1), None).await.expect("append within the smallest quota");
        assert_eq!(store.health(), StoreHealth { writable: true, last_error: None, failed_writes: 0 });
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 4)]
    async fn with_a_queue_of_one_200_concurrent_appends_all_land() {
        let dir = tempfile::tempdir().expect("tempdir");
        let store = Store::open_with(dir.path(), &StoreOptions { queue_capacity: 1, max_bytes: None }).expect("open");
        let tasks: Vec<_> = (0..200u64)
            .map(|i| {
                let store = store.clone();
                tokio::spawn(async move {
                    let r = report(&format!("eha-{}", i % 4), i + 1, (i % 3600) as u32);
                    store.append(&r, Some(i.to_string())).await.map(|()| r)
                })
            })
            .collect();
        let mut written = Vec::new();
        for t in tasks {
            written.push(t.await.expect("task").expect("append"));
        }
        let mut read = Vec::new();
        for unit in store.units().expect("units") {
            read.extend(store.history(&unit, &all()).expect("history"));
        }
        written.sort_by(|a, b| (&a.unit, a.check).cmp(&(&b.unit, b.check)));
        assert_eq!(read, written);
        assert_eq!(store.resume().expect("resume").iter().map(|u| u.reports.len()).sum::<usize>(), 200);
        assert_eq!(store.health(), StoreHealth { writable: true, last_error: None, failed_writes: 0 });
    }

    #[tokio::test]
    async fn a_full_quota_fails_whole_writes_keeps_reads_and_writing_resumes_when_it_is_raised() {
        const QUOTA: u64 = 1024 * 1024;
        let dir = tempfile::tempdir().expect("tempdir");
        let options = StoreOptions { max_bytes: Some(QUOTA), ..StoreOptions::default() };
        let store = Store::open_with(dir.path(), &options).expect("open");
        // Reports with a sizable reason: a few hundred exceed the quota.
        let big = |check: u64| {
            let mut r = report("u", check, (check % 3600) as u32);
            r.reason = Some(format!("{check} {}", "x".repeat(1500)));
            r
        };
        let mut stored = Vec::new();
        let mut refused = None;
        for check in 1..=5000u64 {
            match store.append(&big(check), Some(format!("trend {check}"))).await {
                Ok(()) => stored.push(big(check)),
                Err(StoreError::Full { path }) => {
                    assert_eq!(path, store.path());
                    refused = Some(check);
                    break;
                }
                Err(e) => panic!("append {check}: {e}"),
            }
        }
        let refused = refused.expect("the quota is reached");
        assert!(stored.len() >= 100, "only {} reports fit", stored.len());
        let health = store.health();
        assert!(!health.writable && health.failed_writes == 1, "{health:?}");
        let last_error = health.last_error.expect("the failure is recorded");
        assert!(last_error.contains("is full (disk or `max_bytes` quota): nothing written"), "{last_error}");
        assert!(last_error.contains(&store.path().display().to_string()), "{last_error}");
        // The database stays within the quota.
        let raw = Connection::open(store.path()).expect("raw");
        let size: i64 = raw
            .query_row("SELECT page_count * page_size FROM pragma_page_count, pragma_page_size", [], |r| r.get(0))
            .expect("size");
        assert!(size as u64 <= QUOTA, "{size} bytes");

        // Reads still work, and see every acknowledged report and nothing of the refused one.
        assert_eq!(store.history("u", &all()).expect("history"), stored);
        let resumed = store.resume().expect("resume");
        assert_eq!(resumed[0].last_check, refused - 1);
        assert_eq!(resumed[0].trend, Some(format!("trend {}", refused - 1)));

        // Later writes are still attempted, and fail as long as there is no room.
        let (r0, r1, r2) = (big(refused), big(refused + 1), big(refused + 2));
        let again = tokio::join!(store.append(&r0, None), store.append(&r1, None), store.append(&r2, None));
        for result in [again.0, again.1, again.2] {
            assert!(matches!(result, Err(StoreError::Full { .. })), "{result:?}");
        }
        assert_eq!(store.health().failed_writes, 4);
        // The quota cannot be raised by opening the store again: the lock refuses it.
        let err = Store::open(dir.path()).expect_err("locked");
        assert!(matches!(err, StoreError::Locked { .. }), "{err:?}");

        store.set_max_bytes(None).await.expect("quota lifted");
        store.append(&big(refused), Some("after".into())).await.expect("there is room again");
        stored.push(big(refused));
        let health = store.health();
        assert!(health.writable && health.failed_writes == 4, "{health:?}");
        assert_eq!(health.last_error.as_deref(), Some(last_error.as_str()), "the last error is kept");
        assert_eq!(store.history("u", &all()).expect("history"), stored);
        drop(store);
        let store = Store::open(dir.path()).expect("reopen");
        assert_eq!(store.history("u", &all()).expect("history after reopening"), stored);
    }

    #[test]
    fn full_disk_errors_are_recognised() {
        let sqlite = |code| rusqlite::Error::SqliteFailure(rusqlite::ffi::Error::new(code), None);
        assert!(is_full(&sqlite(rusqlite::ffi::SQLITE_FULL)));
        assert!(!is_full(&sqlite(rusqlite::ffi::SQLITE_CONSTRAINT)));
        assert!(!is_full(&sqlite(rusqlite::ffi::SQLITE_IOERR)));
        let enospc = std::io::Error::from(std::io::ErrorKind::StorageFull);
        assert!(is_full(&rusqlite::Error::ToSqlConversionFailure(Box::new(enospc))));
        let other = std::io::Error::from(std::io::ErrorKind::PermissionDenied);
        assert!(!is_full(&rusqlite::Error::ToSqlConversionFailure(Box::new(other))));
    }

    #[tokio::test]
    async fn resume_skips_damaged_rows_naming_them_and_keeps_the_rest() {
        let dir = tempfile::tempdir().expect("tempdir");
        let store = Store::open(dir.path()).expect("open");
        let mut written: BTreeMap<&str, Vec<HealthReport>> = BTreeMap::new();
        for unit in ["eha-a", "eha-b", "eha-c"] {
            for check in [1u64, 2, 3, 4] {
                let r = report(unit, check, check as u32);
                store.append(&r, Some(format!("{unit} {check}"))).await.expect("append");
                written.entry(unit).or_default().push(r);
            }
            store.record_maintenance(&maintenance(unit, 1, 2)).await.expect("maintenance 1");
            store.record_maintenance(&maintenance(unit, 2, 3)).await.expect("maintenance 2");
        }
        store.append(&report("eha-c", 5, 5), None).await.expect("append");
        let raw = Connection::open(store.path()).expect("raw");
        raw.execute_batch(
            "UPDATE reports SET json = '{\"unit\": \"eha-a\", trunc' WHERE unit = 'eha-a' AND check_id = 2;
             UPDATE maintenance SET json = 'not json' WHERE unit = 'eha-a' AND life = 1;
             UPDATE units SET last_check = -3 WHERE unit = 'eha-c';
             UPDATE reports SET complete = 'yes' WHERE unit = 'eha-c' AND check_id = 5;",
        )
        .expect("damage");

        let resumed = store.resume().expect("a damaged row does not fail resume");
        assert_eq!(resumed.iter().map(|u| u.unit.as_str()).collect::<Vec<_>>(), ["eha-a", "eha-b", "eha-c"]);

        // Unit A: every other report and maintenance, and the damaged rows named as history and maintenance name
        // them.
        let a = &resumed[0];
        let mut a_reports = written["eha-a"].clone();
        a_reports.remove(1);
        assert_eq!(a.reports, a_reports);
        assert_eq!(a.maintenance, [maintenance("eha-a", 2, 3)]);
        assert_eq!((a.last_check, a.trend.as_deref()), (4, Some("eha-a 4")));
        let two = HistoryQuery { from_check: Some(2), to_check: Some(2), ..all() };
        let history_error = store.history("eha-a", &two).expect_err("history still refuses the corrupt row");
        assert!(matches!(&history_error, StoreError::Corrupt { unit, check: 2, .. } if unit == "eha-a"));
        let maintenance_error = store.maintenance("eha-a").expect_err("maintenance refuses the corrupt row");
        assert!(
            matches!(&maintenance_error, StoreError::CorruptMaintenance { unit, life: 1, .. } if unit == "eha-a"),
            "{maintenance_error:?}"
        );
        assert_eq!(a.damaged, [history_error.to_string(), maintenance_error.to_string()]);
        assert!(a.damaged[0].contains("stored report 2 of unit `eha-a` is corrupt"), "{:?}", a.damaged);
        assert!(a.damaged[1].contains("maintenance of life 1 of unit `eha-a` is corrupt"), "{:?}", a.damaged);

        // Unit B is intact.
        assert_eq!(
            resumed[1],
            UnitResume {
                unit: "eha-b".into(),
                last_check: 4,
                reports: written["eha-b"].clone(),
                trend: Some("eha-b 4".into()),
                maintenance: vec![maintenance("eha-b", 1, 2), maintenance("eha-b", 2, 3)],
                damaged: vec![],
            }
        );

        // Unit C: its units row is unreadable, so its last check comes from its reports, the damaged one included
        // (its check id was used).
        let c = &resumed[2];
        assert_eq!(c.reports, written["eha-c"]);
        assert_eq!(c.last_check, 5);
        assert_eq!(c.damaged.len(), 2, "{:?}", c.damaged);
        assert!(c.damaged[0].contains("units row of unit `eha-c`") && c.damaged[0].contains("negative last_check -3"));
        assert!(
            c.damaged[1].contains("stored report 5 of unit `eha-c` is corrupt: complete column"),
            "{:?}",
            c.damaged
        );
    }
}
