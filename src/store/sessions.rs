//! Sessions: one Training, Run or BWS activity from start to end, with its outcome, summary
//! metrics and notes. Their samples live in `sample_chunks`.

use serde::{Deserialize, Serialize};
use sqlx::types::Json;
use sqlx::FromRow;
use utoipa::{IntoParams, ToSchema};

use super::samples::{write_chunks, Chunk};
use super::{Millis, Page, PageQuery, Store, StoreError};
use crate::control::metrics::Limb3Metrics;
use crate::engine::mode::DeviceKind;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema, sqlx::Type)]
#[serde(rename_all = "snake_case")]
#[sqlx(rename_all = "snake_case")]
pub enum SessionMode {
    Training,
    Run,
    Bws,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema, sqlx::Type)]
#[serde(rename_all = "snake_case")]
#[sqlx(rename_all = "snake_case")]
pub enum Outcome {
    /// Ran to its end (a Run's last repetition), or ended normally (Training, BWS).
    Completed,
    /// The therapist stopped a Run before its end.
    Stopped,
    /// The safety supervisor stopped it; `stop_cause` says why.
    ProtectiveStop,
    /// The server ended without closing it (a crash or a power cut); its samples are kept
    /// up to the last commit.
    Interrupted,
}

/// BWS tracking summary: the passive part (chair position, eq. 20/21) and the active part
/// (spring angle), and the support force held.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct BwsMetrics {
    pub duration_s: f64,
    pub passive_ise_m2_s: f64,
    pub passive_rms_error_m: f64,
    pub passive_peak_error_m: f64,
    pub active_rms_error_rad: f64,
    pub mean_support_force_n: f64,
    pub peak_support_force_n: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case", tag = "device")]
pub enum SessionMetrics {
    /// Over the Run (or Training) ticks: ISE in rad^2 s, RMS and peak error in rad, peak
    /// cuff force in N, peak torques and peak |tau_h - tau_R| in N m.
    Limb3(Limb3Metrics),
    Bws(BwsMetrics),
}

#[derive(Clone, Debug, Serialize, ToSchema, FromRow)]
pub struct Session {
    pub id: i64,
    pub user_id: i64,
    pub patient_id: Option<i64>,
    pub programme_id: Option<i64>,
    pub trajectory_id: Option<i64>,
    #[schema(value_type = DeviceKind)]
    pub device: String,
    pub mode: SessionMode,
    /// What the session was started with (controller, gains, support, ...).
    #[schema(value_type = Object)]
    pub settings: Json<serde_json::Value>,
    #[schema(value_type = String, format = DateTime)]
    pub started_at: Millis,
    #[schema(value_type = Option<String>, format = DateTime)]
    pub ended_at: Option<Millis>,
    /// None while the session records.
    pub outcome: Option<Outcome>,
    pub stop_cause: Option<String>,
    /// Engine tick of the first sample; sample times count from it.
    pub first_tick: Option<i64>,
    pub tick_hz: f64,
    pub sample_count: i64,
    pub dropped_samples: i64,
    #[schema(value_type = Vec<String>)]
    pub channels: Json<Vec<String>>,
    #[schema(value_type = Option<SessionMetrics>)]
    pub metrics: Option<Json<SessionMetrics>>,
    pub notes: String,
}

impl Session {
    /// The engine tick of the session's first sample (0 before it has one).
    pub fn first_tick_u64(&self) -> u64 {
        self.first_tick.unwrap_or(0).max(0) as u64
    }

    /// One past the last tick the session covers (stored samples and counted gaps).
    pub fn end_tick(&self) -> u64 {
        self.first_tick_u64() + self.sample_count.max(0) as u64 + self.dropped_samples.max(0) as u64
    }
}

#[derive(Clone, Debug, Default, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct SessionFilter {
    pub patient_id: Option<i64>,
    pub user_id: Option<i64>,
    pub mode: Option<SessionMode>,
    pub outcome: Option<Outcome>,
}

/// A session about to start.
pub struct NewSession<'a> {
    pub user_id: i64,
    pub patient_id: Option<i64>,
    pub programme_id: Option<i64>,
    pub trajectory_id: Option<i64>,
    pub device: DeviceKind,
    pub mode: SessionMode,
    pub settings: &'a serde_json::Value,
    pub tick_hz: f64,
    pub channels: Vec<String>,
}

/// How a session ended.
pub struct SessionEnd {
    pub outcome: Outcome,
    pub stop_cause: Option<String>,
    pub metrics: Option<SessionMetrics>,
}

const COLUMNS: &str = "id, user_id, patient_id, programme_id, trajectory_id, device, mode, \
    settings, started_at, ended_at, outcome, stop_cause, first_tick, tick_hz, sample_count, \
    dropped_samples, channels, metrics, notes";

impl Store {
    pub async fn create_session(&self, s: NewSession<'_>) -> Result<i64, StoreError> {
        Ok(sqlx::query_scalar(
            "INSERT INTO sessions (user_id, patient_id, programme_id, trajectory_id, device, mode,
                 settings, started_at, tick_hz, channels)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(s.user_id)
        .bind(s.patient_id)
        .bind(s.programme_id)
        .bind(s.trajectory_id)
        .bind(s.device.as_str())
        .bind(s.mode)
        .bind(Json(s.settings))
        .bind(Millis::now())
        .bind(s.tick_hz)
        .bind(Json(&s.channels))
        .fetch_one(self.pool())
        .await?)
    }

    /// A session that never ran (the engine refused to start it).
    pub async fn discard_session(&self, id: i64) -> Result<(), StoreError> {
        sqlx::query("DELETE FROM sessions WHERE id = ? AND sample_count = 0")
            .bind(id)
            .execute(self.pool())
            .await?;
        Ok(())
    }

    /// Files chunks and counts them in one transaction: after a crash the session's count
    /// matches what is stored.
    pub async fn append_samples(
        &self,
        session_id: i64,
        first_tick: u64,
        chunks: &[Chunk],
        dropped: u64,
    ) -> Result<(), StoreError> {
        let mut tx = self.pool().begin().await?;
        write_chunks(&mut tx, session_id, chunks).await?;
        let added: usize = chunks.iter().map(Chunk::len).sum();
        sqlx::query(
            "UPDATE sessions SET sample_count = sample_count + ?,
                 dropped_samples = dropped_samples + ?, first_tick = COALESCE(first_tick, ?)
             WHERE id = ?",
        )
        .bind(added as i64)
        .bind(dropped as i64)
        .bind(first_tick as i64)
        .bind(session_id)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(())
    }

    pub async fn end_session(&self, id: i64, end: &SessionEnd) -> Result<(), StoreError> {
        sqlx::query(
            "UPDATE sessions SET ended_at = ?, outcome = ?, stop_cause = ?, metrics = ?
             WHERE id = ?",
        )
        .bind(Millis::now())
        .bind(end.outcome)
        .bind(&end.stop_cause)
        .bind(end.metrics.map(Json))
        .bind(id)
        .execute(self.pool())
        .await?;
        Ok(())
    }

    /// Closes the sessions a crash left open as interrupted, ending them where their stored
    /// samples end. Returns their ids.
    pub async fn close_interrupted_sessions(&self) -> Result<Vec<i64>, StoreError> {
        Ok(sqlx::query_scalar(
            "UPDATE sessions SET outcome = 'interrupted',
                 ended_at = started_at + CAST(sample_count * 1000.0 / tick_hz AS INTEGER)
             WHERE outcome IS NULL RETURNING id",
        )
        .fetch_all(self.pool())
        .await?)
    }

    /// The session recording now, if any.
    pub async fn open_session_id(&self) -> Result<Option<i64>, StoreError> {
        Ok(sqlx::query_scalar(
            "SELECT id FROM sessions WHERE outcome IS NULL ORDER BY id DESC LIMIT 1",
        )
        .fetch_optional(self.pool())
        .await?)
    }

    pub async fn session(&self, id: i64) -> Result<Session, StoreError> {
        sqlx::query_as(&format!("SELECT {COLUMNS} FROM sessions WHERE id = ?"))
            .bind(id)
            .fetch_optional(self.pool())
            .await?
            .ok_or(StoreError::NotFound { what: "session" })
    }

    pub async fn list_sessions(
        &self,
        filter: &SessionFilter,
        page: PageQuery,
    ) -> Result<Page<Session>, StoreError> {
        let (limit, offset) = page.bounds();
        let condition = "(?1 IS NULL OR patient_id = ?1) AND (?2 IS NULL OR user_id = ?2)
                         AND (?3 IS NULL OR mode = ?3) AND (?4 IS NULL OR outcome = ?4)";
        let items = sqlx::query_as(&format!(
            "SELECT {COLUMNS} FROM sessions WHERE {condition}
             ORDER BY started_at DESC, id DESC LIMIT ?5 OFFSET ?6"
        ))
        .bind(filter.patient_id)
        .bind(filter.user_id)
        .bind(filter.mode)
        .bind(filter.outcome)
        .bind(limit)
        .bind(offset)
        .fetch_all(self.pool())
        .await?;
        let total = sqlx::query_scalar(&format!("SELECT COUNT(*) FROM sessions WHERE {condition}"))
            .bind(filter.patient_id)
            .bind(filter.user_id)
            .bind(filter.mode)
            .bind(filter.outcome)
            .fetch_one(self.pool())
            .await?;
        Ok(Page {
            items,
            total,
            limit,
            offset,
        })
    }

    pub async fn set_session_notes(&self, id: i64, notes: &str) -> Result<Session, StoreError> {
        let done = sqlx::query("UPDATE sessions SET notes = ? WHERE id = ?")
            .bind(notes)
            .bind(id)
            .execute(self.pool())
            .await?;
        if done.rows_affected() == 0 {
            return Err(StoreError::NotFound { what: "session" });
        }
        self.session(id).await
    }
}
