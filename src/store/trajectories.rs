//! Trained trajectories and their reference torques.

use serde::{Deserialize, Serialize};
use sqlx::types::Json;
use sqlx::FromRow;
use utoipa::{IntoParams, ToSchema};

use super::{Millis, Page, PageQuery, Store, StoreError};
use crate::control::trajectory::TrajectoryTable;
use crate::scenario::limb3::ReferenceTorque;

/// A trajectory without its samples, for lists.
#[derive(Clone, Debug, Serialize, ToSchema, FromRow)]
pub struct TrajectorySummary {
    pub id: i64,
    pub patient_id: i64,
    pub programme_id: Option<i64>,
    pub name: String,
    pub source_session_id: Option<i64>,
    pub duration_s: f64,
    pub points: i64,
    pub has_reference: bool,
    #[schema(value_type = String, format = DateTime)]
    pub created_at: Millis,
}

#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct Trajectory {
    #[serde(flatten)]
    pub summary: TrajectorySummary,
    pub time_s: Vec<f64>,
    /// Hip, knee, ankle, rad, one row per time.
    pub angles_rad: Vec<[f64; 3]>,
}

impl Trajectory {
    pub fn table(&self) -> TrajectoryTable {
        TrajectoryTable {
            time_s: self.time_s.clone(),
            angles_rad: self.angles_rad.clone(),
        }
    }
}

#[derive(Clone, Debug, Default, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct TrajectoryFilter {
    pub patient_id: Option<i64>,
    pub programme_id: Option<i64>,
    /// The Training session that recorded it.
    pub source_session_id: Option<i64>,
}

/// A trajectory to store.
pub struct NewTrajectory<'a> {
    pub patient_id: i64,
    pub programme_id: Option<i64>,
    pub name: &'a str,
    pub source_session_id: Option<i64>,
    pub table: &'a TrajectoryTable,
}

const SUMMARY: &str = "SELECT t.id, t.patient_id, t.programme_id, t.name, t.source_session_id,
        COALESCE(json_extract(t.time_s, '$[#-1]') - json_extract(t.time_s, '$[0]'), 0.0) AS duration_s,
        json_array_length(t.time_s) AS points,
        EXISTS (SELECT 1 FROM reference_torques r WHERE r.trajectory_id = t.id) AS has_reference,
        t.created_at
    FROM trajectories t";

impl Store {
    pub async fn create_trajectory(&self, t: NewTrajectory<'_>) -> Result<i64, StoreError> {
        sqlx::query_scalar(
            "INSERT INTO trajectories (patient_id, programme_id, name, source_session_id, time_s,
                 angles_rad, created_at)
             VALUES (?, ?, ?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(t.patient_id)
        .bind(t.programme_id)
        .bind(t.name)
        .bind(t.source_session_id)
        .bind(Json(&t.table.time_s))
        .bind(Json(&t.table.angles_rad))
        .bind(Millis::now())
        .fetch_one(self.pool())
        .await
        .map_err(|e| StoreError::from(e).on_field("patient_id"))
    }

    pub async fn trajectory_summary(&self, id: i64) -> Result<TrajectorySummary, StoreError> {
        sqlx::query_as(&format!("{SUMMARY} WHERE t.id = ?"))
            .bind(id)
            .fetch_optional(self.pool())
            .await?
            .ok_or(StoreError::NotFound { what: "trajectory" })
    }

    pub async fn trajectory(&self, id: i64) -> Result<Trajectory, StoreError> {
        let summary = self.trajectory_summary(id).await?;
        let (time_s, angles_rad): (Json<Vec<f64>>, Json<Vec<[f64; 3]>>) =
            sqlx::query_as("SELECT time_s, angles_rad FROM trajectories WHERE id = ?")
                .bind(id)
                .fetch_one(self.pool())
                .await?;
        Ok(Trajectory {
            summary,
            time_s: time_s.0,
            angles_rad: angles_rad.0,
        })
    }

    pub async fn list_trajectories(
        &self,
        filter: &TrajectoryFilter,
        page: PageQuery,
    ) -> Result<Page<TrajectorySummary>, StoreError> {
        let (limit, offset) = page.bounds();
        let condition = "(?1 IS NULL OR t.patient_id = ?1) AND (?2 IS NULL OR t.programme_id = ?2)
                         AND (?3 IS NULL OR t.source_session_id = ?3)";
        let items = sqlx::query_as(&format!(
            "{SUMMARY} WHERE {condition} ORDER BY t.id LIMIT ?4 OFFSET ?5"
        ))
        .bind(filter.patient_id)
        .bind(filter.programme_id)
        .bind(filter.source_session_id)
        .bind(limit)
        .bind(offset)
        .fetch_all(self.pool())
        .await?;
        let total = sqlx::query_scalar(&format!(
            "SELECT COUNT(*) FROM trajectories t WHERE {condition}"
        ))
        .bind(filter.patient_id)
        .bind(filter.programme_id)
        .bind(filter.source_session_id)
        .fetch_one(self.pool())
        .await?;
        Ok(Page {
            items,
            total,
            limit,
            offset,
        })
    }

    pub async fn rename_trajectory(
        &self,
        id: i64,
        name: &str,
        programme_id: Option<i64>,
    ) -> Result<TrajectorySummary, StoreError> {
        let done = sqlx::query(
            "UPDATE trajectories SET name = ?, programme_id = COALESCE(?, programme_id) WHERE id = ?",
        )
        .bind(name)
        .bind(programme_id)
        .bind(id)
        .execute(self.pool())
        .await
        .map_err(|e| StoreError::from(e).on_field("programme_id"))?;
        if done.rows_affected() == 0 {
            return Err(StoreError::NotFound { what: "trajectory" });
        }
        self.trajectory_summary(id).await
    }

    pub async fn delete_trajectory(&self, id: i64) -> Result<(), StoreError> {
        self.delete_by_id("trajectories", id, "trajectory").await
    }

    pub async fn save_reference(
        &self,
        trajectory_id: i64,
        session_id: i64,
        reference: &ReferenceTorque,
    ) -> Result<(), StoreError> {
        sqlx::query(
            "INSERT OR REPLACE INTO reference_torques
                 (trajectory_id, session_id, time_s, tau_r_nm, tau_joint_nm, created_at)
             VALUES (?, ?, ?, ?, ?, ?)",
        )
        .bind(trajectory_id)
        .bind(session_id)
        .bind(Json(&reference.time_s))
        .bind(Json(&reference.tau_r_nm))
        .bind(Json(&reference.tau_joint_nm))
        .bind(Millis::now())
        .execute(self.pool())
        .await?;
        Ok(())
    }

    pub async fn reference(
        &self,
        trajectory_id: i64,
    ) -> Result<Option<ReferenceTorque>, StoreError> {
        type Row = (Json<Vec<f64>>, Json<Vec<[f64; 3]>>, Json<Vec<[f64; 3]>>);
        let row: Option<Row> = sqlx::query_as(
            "SELECT time_s, tau_r_nm, tau_joint_nm FROM reference_torques WHERE trajectory_id = ?",
        )
        .bind(trajectory_id)
        .fetch_optional(self.pool())
        .await?;
        Ok(row.map(|(t, r, j)| ReferenceTorque {
            time_s: t.0,
            tau_r_nm: r.0,
            tau_joint_nm: j.0,
        }))
    }
}
