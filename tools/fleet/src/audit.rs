//! The supervisor's audit trail (issue #23 item 3): every operator action (when, who — the
//! login identity —, what, for which vehicle) with its outcome, and every release of any
//! vehicle with its reason, in SQLite (WAL, `synchronous = FULL`: a row committed is on disk).
//!
//! Append-only: an action is written, and committed, before anything is sent for it; its
//! outcome is a later row that names the action's id (`ref_id`). Nothing is ever rewritten, so
//! a supervisor killed at any instant leaves every action it had reported as sent.

use rusqlite::{Connection, OptionalExtension, params};
use std::path::{Path, PathBuf};

/// Longest text kept in a field, characters (longer text is cut, and says so with `…`).
pub const MAX_FIELD_CHARS: usize = 200;
/// Most rows one history request returns.
pub const MAX_HISTORY_ROWS: usize = 1000;

/// What the audit store could not do.
#[derive(Debug, thiserror::Error)]
pub enum AuditError {
    /// The database could not be opened or set up.
    #[error("audit database {path}: {source}")]
    Open {
        /// The file.
        path: PathBuf,
        /// SQLite's error.
        source: rusqlite::Error,
    },
    /// The database is not ours (another schema, or not SQLite at all).
    #[error("audit database {path}: not an audit trail ({what})")]
    NotAnAuditTrail {
        /// The file.
        path: PathBuf,
        /// What was found.
        what: String,
    },
    /// A row could not be written: the action must not go ahead.
    #[error("audit database: writing a row: {0}")]
    Write(rusqlite::Error),
    /// Rows could not be read.
    #[error("audit database: reading rows: {0}")]
    Read(rusqlite::Error),
    /// The export could not be written.
    #[error("audit export: {0}")]
    Export(#[from] std::io::Error),
}

/// Who or what a row is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// An operator's request from the page (STOP, STOP ALL, …).
    Action,
    /// The outcome of an action, for one vehicle (`ref_id` names the action).
    Outcome,
    /// A vehicle's gate released (from its telemetry), with the reason it gave.
    Release,
}

impl Kind {
    fn as_str(self) -> &'static str {
        match self {
            Self::Action => "action",
            Self::Outcome => "outcome",
            Self::Release => "release",
        }
    }
}

/// One row of the trail.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct AuditRow {
    /// Row number, from 1, in the order written.
    pub id: i64,
    /// Supervisor's wall clock when written, Unix s.
    pub t_unix: f64,
    /// `action`, `outcome` or `release`.
    pub kind: String,
    /// The login identity (actions), or the vehicle (releases).
    pub who: String,
    /// What: `STOP`, `STOP ALL`, `release`.
    pub what: String,
    /// The vehicle (`fleet/vehicle`) or `all`.
    pub vehicle: String,
    /// The outcome in words.
    pub outcome: String,
    /// The action an outcome belongs to.
    pub ref_id: Option<i64>,
}

/// Cut `s` to [`MAX_FIELD_CHARS`] characters; control characters become spaces.
#[must_use]
pub fn clip(s: &str) -> String {
    let mut out: String = s
        .chars()
        .take(MAX_FIELD_CHARS)
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect();
    if s.chars().count() > MAX_FIELD_CHARS {
        out.push('…');
    }
    out
}

/// One row to write.
#[derive(Debug, Clone, Copy)]
pub struct Entry<'a> {
    /// Supervisor's wall clock, Unix s (a non-finite one is stored as 0).
    pub t_unix: f64,
    /// What kind of row.
    pub kind: Kind,
    /// The login identity (actions, outcomes) or the vehicle (releases).
    pub who: &'a str,
    /// What: `STOP`, `STOP ALL`, `release`.
    pub what: &'a str,
    /// The vehicle (`fleet/vehicle`) or `all`.
    pub vehicle: &'a str,
    /// The outcome in words.
    pub outcome: &'a str,
    /// The action an outcome belongs to.
    pub ref_id: Option<i64>,
}

/// The audit trail in one SQLite file.
#[derive(Debug)]
pub struct AuditStore {
    conn: Connection,
}

const SCHEMA: &str = "CREATE TABLE IF NOT EXISTS audit (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    t_unix REAL NOT NULL,
    kind TEXT NOT NULL,
    who TEXT NOT NULL,
    what TEXT NOT NULL,
    vehicle TEXT NOT NULL,
    outcome TEXT NOT NULL,
    ref_id INTEGER
)";

impl AuditStore {
    /// Open (or create) the trail at `path`: WAL journal, every commit synced.
    pub fn open(path: &Path) -> Result<Self, AuditError> {
        let open_err = |source| AuditError::Open {
            path: path.to_path_buf(),
            source,
        };
        // A device, FIFO or directory is refused before SQLite opens it (/dev/zero would read
        // as an empty database and swallow every row).
        if let Ok(meta) = std::fs::metadata(path)
            && !meta.is_file()
        {
            return Err(AuditError::NotAnAuditTrail {
                path: path.to_path_buf(),
                what: format!("not a regular file ({})", file_type(&meta)),
            });
        }
        let conn = Connection::open(path).map_err(open_err)?;
        // A file that is not SQLite fails here, on its first read.
        let mode: String = conn
            .query_row("PRAGMA journal_mode=WAL", [], |r| r.get(0))
            .map_err(|e| AuditError::NotAnAuditTrail {
                path: path.to_path_buf(),
                what: e.to_string(),
            })?;
        if !mode.eq_ignore_ascii_case("wal") {
            return Err(AuditError::NotAnAuditTrail {
                path: path.to_path_buf(),
                what: format!("journal mode {mode}, WAL refused"),
            });
        }
        conn.execute_batch("PRAGMA synchronous=FULL")
            .map_err(open_err)?;
        conn.execute_batch(SCHEMA).map_err(open_err)?;
        // Another program's table named `audit` would not have our columns.
        conn.prepare(
            "SELECT id, t_unix, kind, who, what, vehicle, outcome, ref_id FROM audit LIMIT 0",
        )
        .map_err(|e| AuditError::NotAnAuditTrail {
            path: path.to_path_buf(),
            what: e.to_string(),
        })?;
        Ok(Self { conn })
    }

    /// Write one row and commit it (synced to disk before this returns); its id.
    pub fn append(&mut self, e: &Entry<'_>) -> Result<i64, AuditError> {
        let t = if e.t_unix.is_finite() { e.t_unix } else { 0.0 };
        self.conn
            .execute(
                "INSERT INTO audit (t_unix, kind, who, what, vehicle, outcome, ref_id)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
                params![
                    t,
                    e.kind.as_str(),
                    clip(e.who),
                    clip(e.what),
                    clip(e.vehicle),
                    clip(e.outcome),
                    e.ref_id
                ],
            )
            .map_err(AuditError::Write)?;
        Ok(self.conn.last_insert_rowid())
    }

    /// The newest `limit` rows (at most [`MAX_HISTORY_ROWS`]) in the order written, only
    /// those about `vehicle` when given (a release, an action for it or for `all`, and the
    /// outcomes for it).
    pub fn history(
        &self,
        vehicle: Option<&str>,
        limit: usize,
    ) -> Result<Vec<AuditRow>, AuditError> {
        let limit = i64::try_from(limit.min(MAX_HISTORY_ROWS)).unwrap_or(0);
        let mut stmt = self
            .conn
            .prepare(
                "SELECT id, t_unix, kind, who, what, vehicle, outcome, ref_id FROM audit
                 WHERE ?1 IS NULL OR vehicle = ?1 OR (kind = 'action' AND vehicle = 'all')
                 ORDER BY id DESC LIMIT ?2",
            )
            .map_err(AuditError::Read)?;
        let rows = stmt
            .query_map(params![vehicle, limit], row)
            .map_err(AuditError::Read)?;
        let mut out = rows
            .collect::<Result<Vec<_>, _>>()
            .map_err(AuditError::Read)?;
        out.reverse();
        Ok(out)
    }

    /// Number of rows.
    pub fn len(&self) -> Result<u64, AuditError> {
        let n: Option<i64> = self
            .conn
            .query_row("SELECT COUNT(*) FROM audit", [], |r| r.get(0))
            .optional()
            .map_err(AuditError::Read)?;
        Ok(n.and_then(|n| u64::try_from(n).ok()).unwrap_or(0))
    }

    /// Whether the trail is empty.
    pub fn is_empty(&self) -> Result<bool, AuditError> {
        Ok(self.len()? == 0)
    }

    /// Every row as CSV (RFC 4180: a header line, fields quoted where needed), in the order
    /// written; the number of rows.
    pub fn export_csv(&self, out: &mut impl std::io::Write) -> Result<u64, AuditError> {
        writeln!(out, "id,t_unix,kind,who,what,vehicle,outcome,ref_id")?;
        let mut stmt = self
            .conn
            .prepare("SELECT id, t_unix, kind, who, what, vehicle, outcome, ref_id FROM audit ORDER BY id")
            .map_err(AuditError::Read)?;
        let rows = stmt.query_map([], row).map_err(AuditError::Read)?;
        let mut n = 0;
        for r in rows {
            let r = r.map_err(AuditError::Read)?;
            writeln!(
                out,
                "{},{:.3},{},{},{},{},{},{}",
                r.id,
                r.t_unix,
                csv_field(&r.kind),
                csv_field(&r.who),
                csv_field(&r.what),
                csv_field(&r.vehicle),
                csv_field(&r.outcome),
                r.ref_id.map(|i| i.to_string()).unwrap_or_default()
            )?;
            n += 1;
        }
        Ok(n)
    }
}

fn file_type(meta: &std::fs::Metadata) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    let t = meta.file_type();
    if t.is_dir() {
        "a directory"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_fifo() {
        "a FIFO"
    } else if t.is_socket() {
        "a socket"
    } else {
        "not a file"
    }
}

fn row(r: &rusqlite::Row<'_>) -> rusqlite::Result<AuditRow> {
    Ok(AuditRow {
        id: r.get(0)?,
        t_unix: r.get(1)?,
        kind: r.get(2)?,
        who: r.get(3)?,
        what: r.get(4)?,
        vehicle: r.get(5)?,
        outcome: r.get(6)?,
        ref_id: r.get(7)?,
    })
}

/// One CSV field (RFC 4180): quoted when it holds a comma, a quote or a line break, quotes
/// doubled.
#[must_use]
pub fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[allow(clippy::too_many_arguments)]
    fn put(
        a: &mut AuditStore,
        t_unix: f64,
        kind: Kind,
        who: &str,
        what: &str,
        vehicle: &str,
        outcome: &str,
        ref_id: Option<i64>,
    ) -> i64 {
        a.append(&Entry {
            t_unix,
            kind,
            who,
            what,
            vehicle,
            outcome,
            ref_id,
        })
        .unwrap()
    }

    fn temp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("audit-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d.join("audit.db")
    }

    #[test]
    fn rows_survive_a_reopen_in_order_with_their_outcomes() {
        let p = temp("reopen");
        {
            let mut a = AuditStore::open(&p).unwrap();
            let id = put(
                &mut a,
                10.0,
                Kind::Action,
                "token:ab12",
                "STOP",
                "f/slave1",
                "sent to 1 vehicle",
                None,
            );
            put(
                &mut a,
                10.2,
                Kind::Outcome,
                "token:ab12",
                "STOP",
                "f/slave1",
                "confirmed in 12.0 ms",
                Some(id),
            );
            put(
                &mut a,
                11.0,
                Kind::Release,
                "f/slave2",
                "release",
                "f/slave2",
                "master link timed out",
                None,
            );
        }
        let a = AuditStore::open(&p).unwrap();
        let all = a.history(None, 100).unwrap();
        assert_eq!(all.len(), 3);
        assert_eq!(all.iter().map(|r| r.id).collect::<Vec<_>>(), [1, 2, 3]);
        assert_eq!(all[1].ref_id, Some(1));
        assert_eq!(all[2].kind, "release");
        let s1 = a.history(Some("f/slave1"), 100).unwrap();
        assert_eq!(s1.len(), 2);
        assert!(s1.iter().all(|r| r.vehicle == "f/slave1"));
        // The newest `limit`, still in the order written.
        let last = a.history(None, 2).unwrap();
        assert_eq!(last.iter().map(|r| r.id).collect::<Vec<_>>(), [2, 3]);
        // WAL on disk.
        let mode: String = a
            .conn
            .query_row("PRAGMA journal_mode", [], |r| r.get(0))
            .unwrap();
        assert_eq!(mode, "wal");
    }

    #[test]
    fn an_action_for_all_is_in_every_vehicle_s_history() {
        let p = temp("all");
        let mut a = AuditStore::open(&p).unwrap();
        put(
            &mut a,
            1.0,
            Kind::Action,
            "op",
            "STOP ALL",
            "all",
            "sent to 2 vehicles",
            None,
        );
        put(
            &mut a,
            2.0,
            Kind::Release,
            "f/s2",
            "release",
            "f/s2",
            "STOP",
            None,
        );
        assert_eq!(a.history(Some("f/s1"), 10).unwrap().len(), 1);
        assert_eq!(a.history(Some("f/s2"), 10).unwrap().len(), 2);
    }

    #[test]
    fn csv_export_quotes_what_needs_it() {
        let p = temp("csv");
        let mut a = AuditStore::open(&p).unwrap();
        put(
            &mut a,
            1.5,
            Kind::Outcome,
            "op",
            "STOP",
            "f/s1",
            "not confirmed, \"timeout\"",
            Some(7),
        );
        let mut out = Vec::new();
        assert_eq!(a.export_csv(&mut out).unwrap(), 1);
        let text = String::from_utf8(out).unwrap();
        assert_eq!(
            text,
            "id,t_unix,kind,who,what,vehicle,outcome,ref_id\n1,1.500,outcome,op,STOP,f/s1,\"not confirmed, \"\"timeout\"\"\",7\n"
        );
        for (field, quoted) in [
            ("a", "a"),
            ("a,b", "\"a,b\""),
            ("a\"b", "\"a\"\"b\""),
            ("a\nb", "\"a\nb\""),
        ] {
            assert_eq!(csv_field(field), quoted);
        }
    }

    #[test]
    fn long_and_control_text_is_clipped_not_refused() {
        let long = "x".repeat(MAX_FIELD_CHARS + 50);
        let c = clip(&long);
        assert_eq!(c.chars().count(), MAX_FIELD_CHARS + 1);
        assert!(c.ends_with('…'));
        assert_eq!(clip("a\nb\u{7}c"), "a b c");
        assert_eq!(clip("short"), "short");
    }

    #[test]
    fn a_file_that_is_not_an_audit_trail_is_refused_by_name() {
        let p = temp("garbage");
        std::fs::write(&p, vec![0x5a_u8; 4096]).unwrap();
        let e = AuditStore::open(&p).unwrap_err();
        assert!(matches!(e, AuditError::NotAnAuditTrail { .. }), "{e}");
        assert!(e.to_string().contains("not an audit trail"), "{e}");
        // Another schema under the same table name.
        let q = temp("other-schema");
        {
            let c = Connection::open(&q).unwrap();
            c.execute_batch("CREATE TABLE audit (x INTEGER)").unwrap();
        }
        let e = AuditStore::open(&q).unwrap_err();
        assert!(matches!(e, AuditError::NotAnAuditTrail { .. }), "{e}");
        for (dev, what) in [
            ("/dev/zero", "not a regular file (a character device)"),
            ("/tmp", "not a regular file (a directory)"),
        ] {
            let e = AuditStore::open(Path::new(dev)).unwrap_err();
            assert!(e.to_string().contains(what), "{dev}: {e}");
        }
    }

    #[test]
    fn a_non_finite_time_is_stored_as_zero() {
        let p = temp("nan");
        let mut a = AuditStore::open(&p).unwrap();
        put(
            &mut a,
            f64::NAN,
            Kind::Action,
            "op",
            "STOP",
            "all",
            "sent",
            None,
        );
        assert_eq!(a.history(None, 1).unwrap()[0].t_unix, 0.0);
    }
}
