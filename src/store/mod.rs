//! The clinic's records in one SQLite file: sqlx repositories over a WAL-mode database with
//! foreign keys on, migrated at open, and the recorder that files the engine's samples.

pub mod audit;
pub mod bench;
pub mod channels;
pub mod error;
pub mod page;
pub mod patients;
pub mod profiles;
pub mod programmes;
pub mod recorder;
pub mod samples;
pub mod sessions;
pub mod timestamp;
pub mod trajectories;
pub mod users;

use std::path::Path;
use std::time::Duration;

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::SqlitePool;

pub use error::StoreError;
pub use page::{Page, PageQuery};
pub use timestamp::Millis;

/// A handle on the database; cheap to clone (it is a connection pool).
#[derive(Clone, Debug)]
pub struct Store {
    pool: SqlitePool,
}

impl Store {
    /// Opens (creating if needed) the database at `path` and brings its schema up to date.
    pub async fn open(path: &Path) -> Result<Self, StoreError> {
        let options = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            // WAL lets the recorder write while the API reads; NORMAL sync keeps every
            // committed transaction through a crash of the process (not of the OS).
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .foreign_keys(true)
            // A checkpointed WAL is cut back to this size rather than kept at its peak.
            .pragma("journal_size_limit", "67108864")
            .busy_timeout(Duration::from_secs(5));
        let pool = SqlitePoolOptions::new()
            .max_connections(8)
            .connect_with(options)
            .await?;
        sqlx::migrate!("./migrations").run(&pool).await?;
        Ok(Self { pool })
    }

    pub fn pool(&self) -> &SqlitePool {
        &self.pool
    }

    /// Deletes the row `id` of `table` (a name from this module, never from a request).
    async fn delete_by_id(
        &self,
        table: &'static str,
        id: i64,
        what: &'static str,
    ) -> Result<(), StoreError> {
        let done = sqlx::query(&format!("DELETE FROM {table} WHERE id = ?"))
            .bind(id)
            .execute(&self.pool)
            .await?;
        if done.rows_affected() == 0 {
            return Err(StoreError::NotFound { what });
        }
        Ok(())
    }
}
