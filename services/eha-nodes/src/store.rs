//! The prognostics node's durable health history: every health report it publishes, and per unit the last check id
//! it started and an opaque trend text (the unit's degradation state, JSON).
//!
//! One SQLite file, `<dir>/health.sqlite`, in WAL mode with `synchronous=FULL`: a write is on disk when its commit
//! returns, so a report acknowledged by [`Store::append`] survives the process being killed (`kill -9`) at any
//! moment after. The node publishes a report only after `append` returned `Ok`, and sends a check request only
//! after [`Store::record_check_started`] returned `Ok`, so after a restart no published report is missing and no
//! check id is reused.
//!
//! Writes go through one writer thread that owns the write connection and group-commits: it takes every write
//! already queued, runs them all in one transaction (one savepoint each, so one write's SQL error does not fail the
//! others), commits once (one fsync for the batch), then answers each caller. Reads ([`Store::history`],
//! [`Store::resume`], [`Store::units`]) run on a separate read connection and see the last committed state; WAL lets
//! them run while the writer commits.
//!
//! Schema, version 2 (`meta.schema_version`; a version-1 file is upgraded in place on open by adding the
//! `maintenance` table):
//!
//! - `meta(key TEXT PRIMARY KEY, value TEXT NOT NULL)`;
//! - `reports(unit, check_id, cycle, time, complete, json)`, primary key `(unit, check_id)`, without rowid: the
//!   report's indexed fields and its JSON ([`eha_proto::to_json`]);
//! - `units(unit TEXT PRIMARY KEY, last_check INTEGER NOT NULL, trend TEXT)`;
//! - `maintenance(unit, life, after_check, json)`, primary key `(unit, life)`, without rowid: each recorded
//!   maintenance ([`eha_proto::MaintenanceRecord`], its JSON), which starts the unit's life `life`.
//!
//! Check ids and cycles are stored as SQLite integers (i64): larger values are refused.

use eha_proto::{HealthReport, HistoryQuery, MaintenanceRecord};
use rusqlite::{params, Connection, OptionalExtension};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{mpsc, Arc, Mutex};
use std::time::Duration;
use tokio::sync::oneshot;

/// The schema version this code reads and writes (`meta.schema_version`).
const SCHEMA_VERSION: u32 = 2;

/// The file name of the store inside its directory.
const FILE_NAME: &str = "health.sqlite";

/// How long a connection waits for a lock held by another connection before failing with "database is locked".
const BUSY_TIMEOUT: Duration = Duration::from_secs(10);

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
    /// A stored row is unreadable: its JSON does not parse, or disagrees with the row's indexed columns.
    #[error("stored report {check} of unit `{unit}` is corrupt: {reason}")]
    Corrupt {
        /// The row's unit.
        unit: String,
        /// The row's check id.
        check: u64,
        /// What is wrong.
        reason: String,
    },
    /// The writer thread is gone (it stopped or panicked): the write was not acknowledged and may not be stored.
    #[error("the store writer thread is gone")]
    Closed,
}

/// What the store knows of one unit at start.
#[derive(Debug, Clone, PartialEq)]
pub struct UnitResume {
    /// Unit id.
    pub unit: String,
    /// Highest check id started ([`Store::record_check_started`]) or reported ([`Store::append`]); 0 if none.
    pub last_check: u64,
    /// Every stored report of the unit, oldest (lowest check id) first.
    pub reports: Vec<HealthReport>,
    /// The last trend text saved with [`Store::append`] (None if none was ever saved).
    pub trend: Option<String>,
    /// Every recorded maintenance of the unit ([`Store::record_maintenance`]), oldest (lowest life) first.
    pub maintenance: Vec<MaintenanceRecord>,
}

impl UnitResume {
    /// A unit known only from a table other than `units` so far.
    fn empty(unit: String) -> Self {
        UnitResume { unit, last_check: 0, reports: Vec::new(), trend: None, maintenance: Vec::new() }
    }
}

/// The durable health history (see the [module documentation](self)).
///
/// Cheap to clone (an `Arc` inside); every clone uses the same file, writer thread and read connection. The writer
/// thread stops when the last clone is dropped (every acknowledged write is already committed by then).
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
    /// `mpsc::Sender` is `Sync`: every clone of the store sends through it directly.
    jobs: mpsc::Sender<Job>,
    /// The read connection (a connection is not `Sync`).
    read: Mutex<Connection>,
}

/// One write, validated and encoded by the caller.
#[derive(Debug)]
enum Op {
    CheckStarted { unit: String, check: i64 },
    Append { unit: String, check: i64, cycle: i64, time: String, complete: bool, json: String, trend: Option<String> },
    Maintenance { unit: String, life: i64, after_check: i64, json: String },
}

struct Job {
    op: Op,
    reply: oneshot::Sender<Result<(), StoreError>>,
}

fn to_i64(field: &'static str, value: u64) -> Result<i64, StoreError> {
    i64::try_from(value).map_err(|_| StoreError::OutOfRange { field, value })
}

impl Store {
    /// Opens the store in `dir`, creating the directory and the file `<dir>/health.sqlite` if needed.
    ///
    /// Sets `journal_mode=WAL` (an error if SQLite reports another mode), `synchronous=FULL` and a busy timeout
    /// (10 s), creates the schema if absent, refuses a file of another schema version
    /// ([`StoreError::SchemaVersion`]), opens the read connection and starts the writer thread. Blocking (file I/O):
    /// call it at start, before serving.
    pub fn open(dir: &Path) -> Result<Store, StoreError> {
        std::fs::create_dir_all(dir).map_err(|source| StoreError::Io { path: dir.to_path_buf(), source })?;
        let path = dir.join(FILE_NAME);
        let write = open_write_connection(&path)?;
        let read = open_read_connection(&path)?;
        let (jobs, queue) = mpsc::channel();
        std::thread::Builder::new()
            .name("eha-store-writer".into())
            .spawn(move || writer_loop(write, queue))
            .map_err(StoreError::Spawn)?;
        tracing::debug!(path = %path.display(), "store opened");
        Ok(Store { inner: Arc::new(Inner { path, jobs, read: Mutex::new(read) }) })
    }

    /// The database file, `<dir>/health.sqlite`.
    pub fn path(&self) -> &Path {
        &self.inner.path
    }

    /// Every unit's resume state (for the node's start), sorted by unit id, read in one consistent snapshot.
    ///
    /// Loads every stored report: meant for the start of the node, not for serving. Blocking.
    pub fn resume(&self) -> Result<Vec<UnitResume>, StoreError> {
        let mut conn = self.read_connection();
        let tx = conn.transaction()?;
        let mut units: BTreeMap<String, UnitResume> = BTreeMap::new();
        {
            let mut stmt = tx.prepare("SELECT unit, last_check, trend FROM units")?;
            let mut rows = stmt.query([])?;
            while let Some(row) = rows.next()? {
                let unit: String = row.get(0)?;
                let last: i64 = row.get(1)?;
                let last_check = u64::try_from(last).map_err(|_| StoreError::Corrupt {
                    unit: unit.clone(),
                    check: 0,
                    reason: format!("negative last_check {last}"),
                })?;
                let trend: Option<String> = row.get(2)?;
                units.insert(
                    unit.clone(),
                    UnitResume { unit, last_check, reports: Vec::new(), trend, maintenance: Vec::new() },
                );
            }
        }
        {
            let mut stmt =
                tx.prepare("SELECT unit, check_id, cycle, time, complete, json FROM reports ORDER BY unit, check_id")?;
            let mut rows = stmt.query([])?;
            while let Some(row) = rows.next()? {
                let unit: String = row.get(0)?;
                let report = decode_row(&unit, row, 1)?;
                let entry = units.entry(unit.clone()).or_insert_with(|| UnitResume::empty(unit));
                entry.last_check = entry.last_check.max(report.check);
                entry.reports.push(report);
            }
        }
        {
            let mut stmt = tx.prepare("SELECT unit, life, json FROM maintenance ORDER BY unit, life")?;
            let mut rows = stmt.query([])?;
            while let Some(row) = rows.next()? {
                let unit: String = row.get(0)?;
                let record = decode_maintenance(&unit, row)?;
                let entry = units.entry(unit.clone()).or_insert_with(|| UnitResume::empty(unit));
                entry.last_check = entry.last_check.max(record.after_check);
                entry.maintenance.push(record);
            }
        }
        tx.commit()?;
        Ok(units.into_values().collect())
    }

    /// Durably records that check `check` of `unit` was started: `last_check` of the unit becomes at least `check`
    /// (it never decreases). Returns once committed (the caller may then send the check request).
    ///
    /// Errors: [`StoreError::OutOfRange`] if `check` exceeds `i64::MAX`; [`StoreError::Closed`] if the writer thread
    /// is gone; SQL and commit errors. If the future is dropped before it completes, the write may or may not be
    /// committed.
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
    /// report's JSON does not parse back (a non-finite number); [`StoreError::Closed`] if the writer thread is gone;
    /// SQL and commit errors. If the future is dropped before it completes, the write may or may not be committed.
    pub async fn append(&self, report: &HealthReport, trend: Option<String>) -> Result<(), StoreError> {
        let check = to_i64("check", report.check)?;
        let cycle = to_i64("cycle", report.cycle)?;
        let unencodable =
            |reason: String| StoreError::Unencodable { unit: report.unit.clone(), check: report.check, reason };
        let json = String::from_utf8(eha_proto::to_json(report)).map_err(|e| unencodable(e.to_string()))?;
        eha_proto::from_json::<HealthReport>(json.as_bytes()).map_err(|e| unencodable(e.to_string()))?;
        self.submit(Op::Append {
            unit: report.unit.clone(),
            check,
            cycle,
            time: report.time.clone(),
            complete: report.complete,
            json,
            trend,
        })
        .await
    }

    /// Durably records a maintenance of `record.unit` (the start of its life `record.life`); `last_check` of the
    /// unit becomes at least `record.after_check`. Returns once committed (the caller may then acknowledge it).
    ///
    /// Errors: [`StoreError::OutOfRange`] if `after_check` exceeds `i64::MAX`; SQL errors, among them a constraint
    /// error if that life of the unit is already recorded; [`StoreError::Closed`] if the writer thread is gone.
    pub async fn record_maintenance(&self, record: &MaintenanceRecord) -> Result<(), StoreError> {
        let after_check = to_i64("after_check", record.after_check)?;
        let json = String::from_utf8(eha_proto::to_json(record)).expect("JSON is UTF-8");
        self.submit(Op::Maintenance { unit: record.unit.clone(), life: i64::from(record.life), after_check, json })
            .await
    }

    /// The recorded maintenance of `unit`, oldest (lowest life) first. Blocking.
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
    pub fn history(&self, unit: &str, q: &HistoryQuery) -> Result<Vec<HealthReport>, StoreError> {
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
        match q.last {
            Some(last) => {
                sql.push_str(" ORDER BY check_id DESC LIMIT ?");
                args.push(Value::Integer(i64::try_from(last).unwrap_or(i64::MAX)));
            }
            None => sql.push_str(" ORDER BY check_id ASC"),
        }
        let conn = self.read_connection();
        let mut stmt = conn.prepare_cached(&sql)?;
        let mut rows = stmt.query(rusqlite::params_from_iter(args))?;
        let mut out = Vec::new();
        while let Some(row) = rows.next()? {
            out.push(decode_row(unit, row, 0)?);
        }
        if q.last.is_some() {
            out.reverse();
        }
        Ok(out)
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

    /// Queues a write and waits for its commit.
    async fn submit(&self, op: Op) -> Result<(), StoreError> {
        let (reply, answer) = oneshot::channel();
        self.inner.jobs.send(Job { op, reply }).map_err(|_| StoreError::Closed)?;
        answer.await.map_err(|_| StoreError::Closed)?
    }
}

/// Decodes a maintenance row (`unit, life, json`), checking the JSON against the columns.
fn decode_maintenance(unit: &str, row: &rusqlite::Row<'_>) -> Result<MaintenanceRecord, StoreError> {
    let life: i64 = row.get(1)?;
    let corrupt = |reason: String| StoreError::Corrupt { unit: unit.to_owned(), check: 0, reason };
    let json = row.get_ref(2)?.as_bytes().map_err(|e| corrupt(format!("maintenance json column: {e}")))?;
    let record: MaintenanceRecord =
        eha_proto::from_json(json).map_err(|e| corrupt(format!("maintenance of life {life}: {e}")))?;
    if record.unit != unit || i64::from(record.life) != life {
        return Err(corrupt(format!(
            "maintenance row of life {life}: the JSON is of {} life {}",
            record.unit, record.life
        )));
    }
    Ok(record)
}

/// Decodes a report row whose columns from `first` are `check_id, cycle, time, complete, json`, checking the JSON
/// against the columns.
fn decode_row(unit: &str, row: &rusqlite::Row<'_>, first: usize) -> Result<HealthReport, StoreError> {
    let check_id: i64 = row.get(first)?;
    let corrupt = |reason: String| StoreError::Corrupt {
        unit: unit.to_owned(),
        check: u64::try_from(check_id).unwrap_or(0),
        reason,
    };
    let check = u64::try_from(check_id).map_err(|_| corrupt(format!("negative check_id {check_id}")))?;
    let cycle: i64 = row.get(first + 1)?;
    let time: String = row.get(first + 2)?;
    let complete: bool = row.get(first + 3)?;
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
            // Version 1 lacks only the maintenance table, which SCHEMA below creates.
            Some(v) if v.trim() == "1" => {
                conn.execute(
                    "UPDATE meta SET value = ?1 WHERE key = 'schema_version'",
                    params![SCHEMA_VERSION.to_string()],
                )
                .map_err(open)?;
                tracing::info!(path = %path.display(), "store upgraded from schema version 1 to 2");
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

/// The writer thread: blocks for one job, takes every job already queued, runs them in one transaction, answers.
/// Ends when every sender (every `Store` clone) is dropped.
fn writer_loop(conn: Connection, queue: mpsc::Receiver<Job>) {
    while let Ok(first) = queue.recv() {
        let mut batch = vec![first];
        batch.extend(queue.try_iter());
        process_batch(&conn, batch);
    }
    tracing::debug!("store writer: every store handle dropped, stopping");
}

/// Runs a batch and answers each job: its own result if the batch committed, the batch error otherwise.
fn process_batch(conn: &Connection, batch: Vec<Job>) {
    let (ops, replies): (Vec<Op>, Vec<_>) = batch.into_iter().map(|j| (j.op, j.reply)).unzip();
    let started = std::time::Instant::now();
    match run_batch(conn, &ops) {
        Ok(results) => {
            let failed = results.iter().filter(|r| r.is_err()).count();
            tracing::debug!(jobs = ops.len(), failed, elapsed = ?started.elapsed(), "store batch committed");
            for ((reply, result), op) in replies.into_iter().zip(results).zip(&ops) {
                if let Err(e) = &result {
                    tracing::warn!(error = %e, op = ?op_summary(op), "store write failed");
                }
                // A caller that stopped waiting gets no answer; its write is committed all the same.
                let _ = reply.send(result.map_err(StoreError::Sql));
            }
        }
        Err(e) => {
            tracing::warn!(jobs = ops.len(), error = %e, "store batch failed, none of its writes is stored");
            let source = Arc::new(e);
            for reply in replies {
                let _ = reply.send(Err(StoreError::Batch { jobs: ops.len(), source: Arc::clone(&source) }));
            }
        }
    }
}

/// Unit and check of a write, for logs (the JSON and trend are left out).
fn op_summary(op: &Op) -> (&str, &str, i64) {
    match op {
        Op::CheckStarted { unit, check } => ("check started", unit, *check),
        Op::Append { unit, check, .. } => ("append", unit, *check),
        Op::Maintenance { unit, after_check, .. } => ("maintenance", unit, *after_check),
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
                Err(e) if conn.is_autocommit() => {
                    // SQLite rolled the whole transaction back (I/O error, disk full...): the earlier ops are lost
                    // too.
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
        Op::Append { unit, check, cycle, time, complete, json, trend } => {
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
        Op::Maintenance { unit, life, after_check, json } => {
            conn.prepare_cached("INSERT INTO maintenance (unit, life, after_check, json) VALUES (?1, ?2, ?3, ?4)")?
                .execute(params![unit, life, after_check, json])?;
            conn.prepare_cached(
                "INSERT INTO units (unit, last_check, trend) VALUES (?1, ?2, NULL)
                 ON CONFLICT (unit) DO UPDATE SET last_check = max(last_check, excluded.last_check)",
            )?
            .execute(params![unit, after_check])?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use eha_proto::{FaultEstimate, Rul, FAULT_NAMES};

    /// A complete report of `unit`, check `check`, at second `sec` of a day, with values that depend on the check.
    fn report(unit: &str, check: u64, sec: u32) -> HealthReport {
        let level = check as f64 / 1000.0 + 0.1 / 3.0;
        let faults: BTreeMap<String, FaultEstimate> = FAULT_NAMES
            .iter()
            .map(|&n| (n.to_owned(), FaultEstimate { level, low: level * 0.9, high: level * 1.1 }))
            .collect();
        let alerts = FAULT_NAMES.iter().map(|&n| (n.to_owned(), "nominal".to_owned())).collect();
        let rul = (check % 2 == 0).then(|| Rul {
            cycles: 1234.5 + check as f64,
            low: 1000.25,
            high: if check % 4 == 0 { None } else { Some(2000.0) },
            fault: "spool_friction".into(),
            faults: BTreeMap::new(),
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
            alert: "nominal".into(),
            rul_reason: rul.is_none().then(|| "not enough history".into()),
            rul,
            precursors: [("p1".to_owned(), 0.125), ("p2".to_owned(), -3.5e-7)].into_iter().collect(),
            reference: if check % 3 == 0 { "baseline" } else { "population" }.into(),
            baseline_check: (check % 3 == 0).then_some(1),
            life: 0,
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
        again.alert = "caution".into();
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
                    maintenance: vec![]
                },
                UnitResume {
                    unit: "eha-b".into(),
                    last_check: 18,
                    reports: b,
                    trend: Some("{\"b\":2}".into()),
                    maintenance: vec![]
                },
            ]
        );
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
            HistoryQuery { from_check: from, to_check: to, since: since.map(time), until: until.map(time), last }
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
                    },
                    UnitResume {
                        unit: "eha-2".into(),
                        last_check: 7,
                        reports: vec![],
                        trend: None,
                        maintenance: vec![]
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
        assert_eq!(v, "2");
    }

    #[test]
    fn another_schema_version_or_an_uncreatable_directory_is_refused() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = Store::open(dir.path()).expect("open").path().to_path_buf();
        let raw = Connection::open(&path).expect("raw");
        raw.execute("UPDATE meta SET value = '42' WHERE key = 'schema_version'", []).expect("update");
        drop(raw);
        let err = Store::open(dir.path()).expect_err("version 42 must be refused");
        assert!(matches!(&err, StoreError::SchemaVersion { found, expected: 2, .. } if found == "42"), "{err:?}");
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
        assert!(matches!(store.resume(), Err(StoreError::Corrupt { check: 2, .. })));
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
            };
            let (reply, answer) = oneshot::channel();
            (Job { op, reply }, answer)
        };
        let (jobs, answers): (Vec<_>, Vec<_>) = [job("good", 1), job("bad", 2), job("good", 3)].into_iter().unzip();
        process_batch(&conn, jobs);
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
        let (jobs, queue) = mpsc::channel();
        drop(queue);
        let read = Mutex::new(open_read_connection(&path).expect("read"));
        let store = Store { inner: Arc::new(Inner { path, jobs, read }) };
        assert!(matches!(store.record_check_started("u", 1).await, Err(StoreError::Closed)));
        assert!(matches!(store.append(&report("u", 1, 1), None).await, Err(StoreError::Closed)));
    }
}
