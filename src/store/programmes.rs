//! Programmes: what an exercise does on which device, reusable across sessions.

use serde::{Deserialize, Serialize};
use sqlx::types::Json;
use sqlx::FromRow;
use utoipa::{IntoParams, ToSchema};

use super::{Millis, Page, PageQuery, Store, StoreError};
use crate::control::bws::BwsControllerKind;
use crate::control::limb3::Limb3ControllerConfig;
use crate::control::trajectory::PassivePattern;
use crate::engine::mode::DeviceKind;

/// How much of the patient's weight the BWS unit carries.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case", tag = "unit")]
pub enum BwsSupport {
    Newtons {
        force_n: f64,
    },
    /// A share of the patient's body weight (needs the patient's body mass).
    PercentBodyWeight {
        percent: f64,
    },
}

/// An exercise, per device.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case", tag = "device")]
pub enum ProgrammeSettings {
    Limb3 {
        /// Hip, knee, ankle: which joints the exercise moves.
        joints: [bool; 3],
        /// `{"kind": "pffc" | "pid" | "pd_gravity", ...gains}`; omitted gains take their
        /// defaults.
        #[schema(value_type = Object)]
        controller: Limb3ControllerConfig,
        repetitions: u32,
        /// Trajectory time per real second.
        speed: f64,
    },
    Bws {
        support: BwsSupport,
        /// `{"kind": "healthy_gait" | "patient_gait" | "hold" | "sinusoid", ...}`.
        #[schema(value_type = Object)]
        pattern: PassivePattern,
        #[schema(value_type = String)]
        controller: BwsControllerKind,
    },
}

impl ProgrammeSettings {
    pub fn device(&self) -> DeviceKind {
        match self {
            Self::Limb3 { .. } => DeviceKind::Limb3,
            Self::Bws { .. } => DeviceKind::Bws,
        }
    }
}

#[derive(Clone, Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ProgrammeInput {
    /// The patient it is for; none for a clinic-wide template.
    pub patient_id: Option<i64>,
    pub name: String,
    pub settings: ProgrammeSettings,
}

#[derive(Clone, Debug, Serialize, ToSchema, FromRow)]
pub struct Programme {
    pub id: i64,
    pub patient_id: Option<i64>,
    pub name: String,
    #[schema(value_type = ProgrammeSettings)]
    pub settings: Json<ProgrammeSettings>,
    #[schema(value_type = String, format = DateTime)]
    pub created_at: Millis,
    #[schema(value_type = String, format = DateTime)]
    pub updated_at: Millis,
}

#[derive(Clone, Debug, Default, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ProgrammeFilter {
    pub patient_id: Option<i64>,
    pub device: Option<DeviceKind>,
}

const COLUMNS: &str = "id, patient_id, name, settings, created_at, updated_at";

impl Store {
    pub async fn create_programme(&self, p: &ProgrammeInput) -> Result<Programme, StoreError> {
        let now = Millis::now();
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO programmes (patient_id, name, device, settings, created_at, updated_at)
             VALUES (?, ?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(p.patient_id)
        .bind(&p.name)
        .bind(p.settings.device().as_str())
        .bind(Json(p.settings))
        .bind(now)
        .bind(now)
        .fetch_one(self.pool())
        .await
        .map_err(|e| StoreError::from(e).on_field("patient_id"))?;
        self.programme(id).await
    }

    pub async fn programme(&self, id: i64) -> Result<Programme, StoreError> {
        sqlx::query_as(&format!("SELECT {COLUMNS} FROM programmes WHERE id = ?"))
            .bind(id)
            .fetch_optional(self.pool())
            .await?
            .ok_or(StoreError::NotFound { what: "programme" })
    }

    pub async fn list_programmes(
        &self,
        filter: &ProgrammeFilter,
        page: PageQuery,
    ) -> Result<Page<Programme>, StoreError> {
        let (limit, offset) = page.bounds();
        let condition = "(?1 IS NULL OR patient_id = ?1) AND (?2 IS NULL OR device = ?2)";
        let device = filter.device.map(|d| d.as_str());
        let items = sqlx::query_as(&format!(
            "SELECT {COLUMNS} FROM programmes WHERE {condition} ORDER BY id LIMIT ?3 OFFSET ?4"
        ))
        .bind(filter.patient_id)
        .bind(device)
        .bind(limit)
        .bind(offset)
        .fetch_all(self.pool())
        .await?;
        let total = sqlx::query_scalar(&format!(
            "SELECT COUNT(*) FROM programmes WHERE {condition}"
        ))
        .bind(filter.patient_id)
        .bind(device)
        .fetch_one(self.pool())
        .await?;
        Ok(Page {
            items,
            total,
            limit,
            offset,
        })
    }

    pub async fn replace_programme(
        &self,
        id: i64,
        p: &ProgrammeInput,
    ) -> Result<Programme, StoreError> {
        let done = sqlx::query(
            "UPDATE programmes SET patient_id = ?, name = ?, device = ?, settings = ?, updated_at = ?
             WHERE id = ?",
        )
        .bind(p.patient_id)
        .bind(&p.name)
        .bind(p.settings.device().as_str())
        .bind(Json(p.settings))
        .bind(Millis::now())
        .bind(id)
        .execute(self.pool())
        .await
        .map_err(|e| StoreError::from(e).on_field("patient_id"))?;
        if done.rows_affected() == 0 {
            return Err(StoreError::NotFound { what: "programme" });
        }
        self.programme(id).await
    }

    pub async fn delete_programme(&self, id: i64) -> Result<(), StoreError> {
        self.delete_by_id("programmes", id, "programme").await
    }
}
