//! Patients: identity, body data and the per-patient limits the safety supervisor narrows
//! its own limits to.

use serde::{Deserialize, Serialize};
use sqlx::types::Json;
use sqlx::FromRow;
use utoipa::{IntoParams, ToSchema};

use super::{Millis, Page, PageQuery, Store, StoreError};

/// What a patient's body allows; joint order hip, knee, ankle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PatientLimits {
    pub joint_min_rad: [f64; 3],
    pub joint_max_rad: [f64; 3],
    /// Largest force at any cuff.
    pub interaction_force_max_n: f64,
    /// Largest body-weight support force.
    pub bws_support_force_max_n: f64,
}

impl Default for PatientLimits {
    fn default() -> Self {
        let device = crate::engine::supervisor::SafetyLimits::default();
        Self {
            joint_min_rad: device.joint_min_rad,
            joint_max_rad: device.joint_max_rad,
            interaction_force_max_n: device.interaction_force_max_n,
            bws_support_force_max_n: device.bws_support_force_max_n,
        }
    }
}

impl PatientLimits {
    /// The device's limits narrowed to this patient's.
    pub fn applied_to(
        &self,
        device: &crate::engine::supervisor::SafetyLimits,
    ) -> crate::engine::supervisor::SafetyLimits {
        let mut patient = *device;
        patient.joint_min_rad = self.joint_min_rad;
        patient.joint_max_rad = self.joint_max_rad;
        patient.interaction_force_max_n = self.interaction_force_max_n;
        patient.bws_support_force_max_n = self.bws_support_force_max_n;
        device.narrowed_by(&patient)
    }
}

/// A patient as created or replaced.
#[derive(Clone, Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PatientInput {
    /// The clinic's identifier (record number), unique.
    pub identifier: String,
    pub name: String,
    pub birth_year: Option<i32>,
    pub body_mass_kg: Option<f64>,
    pub height_m: Option<f64>,
    pub thigh_m: Option<f64>,
    pub shank_m: Option<f64>,
    pub foot_m: Option<f64>,
    #[serde(default)]
    pub diagnosis_notes: String,
    /// Defaults to the device's own limits.
    pub limits: Option<PatientLimits>,
}

#[derive(Clone, Debug, Serialize, ToSchema, FromRow)]
pub struct Patient {
    pub id: i64,
    pub identifier: String,
    pub name: String,
    pub birth_year: Option<i32>,
    pub body_mass_kg: Option<f64>,
    pub height_m: Option<f64>,
    pub thigh_m: Option<f64>,
    pub shank_m: Option<f64>,
    pub foot_m: Option<f64>,
    pub diagnosis_notes: String,
    #[schema(value_type = PatientLimits)]
    pub limits: Json<PatientLimits>,
    #[schema(value_type = String, format = DateTime)]
    pub created_at: Millis,
    #[schema(value_type = String, format = DateTime)]
    pub updated_at: Millis,
}

#[derive(Clone, Debug, Default, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct PatientFilter {
    /// Matches part of the identifier or the name, ignoring case.
    pub q: Option<String>,
}

const COLUMNS: &str = "id, identifier, name, birth_year, body_mass_kg, height_m, thigh_m, \
                       shank_m, foot_m, diagnosis_notes, limits, created_at, updated_at";

impl Store {
    pub async fn create_patient(&self, p: &PatientInput) -> Result<Patient, StoreError> {
        let now = Millis::now();
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO patients (identifier, name, birth_year, body_mass_kg, height_m, thigh_m,
                 shank_m, foot_m, diagnosis_notes, limits, created_at, updated_at)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(&p.identifier)
        .bind(&p.name)
        .bind(p.birth_year)
        .bind(p.body_mass_kg)
        .bind(p.height_m)
        .bind(p.thigh_m)
        .bind(p.shank_m)
        .bind(p.foot_m)
        .bind(&p.diagnosis_notes)
        .bind(Json(p.limits.unwrap_or_default()))
        .bind(now)
        .bind(now)
        .fetch_one(self.pool())
        .await
        .map_err(|e| StoreError::from(e).on_field("identifier"))?;
        self.patient(id).await
    }

    pub async fn patient(&self, id: i64) -> Result<Patient, StoreError> {
        sqlx::query_as(&format!("SELECT {COLUMNS} FROM patients WHERE id = ?"))
            .bind(id)
            .fetch_optional(self.pool())
            .await?
            .ok_or(StoreError::NotFound { what: "patient" })
    }

    pub async fn list_patients(
        &self,
        filter: &PatientFilter,
        page: PageQuery,
    ) -> Result<Page<Patient>, StoreError> {
        let (limit, offset) = page.bounds();
        let pattern = format!(
            "%{}%",
            filter
                .q
                .as_deref()
                .unwrap_or("")
                .replace('\\', "\\\\")
                .replace('%', "\\%")
                .replace('_', "\\_")
        );
        let condition = "(identifier LIKE ?1 ESCAPE '\\' OR name LIKE ?1 ESCAPE '\\')";
        let items = sqlx::query_as(&format!(
            "SELECT {COLUMNS} FROM patients WHERE {condition} ORDER BY name, id LIMIT ?2 OFFSET ?3"
        ))
        .bind(&pattern)
        .bind(limit)
        .bind(offset)
        .fetch_all(self.pool())
        .await?;
        let total = sqlx::query_scalar(&format!("SELECT COUNT(*) FROM patients WHERE {condition}"))
            .bind(&pattern)
            .fetch_one(self.pool())
            .await?;
        Ok(Page {
            items,
            total,
            limit,
            offset,
        })
    }

    pub async fn replace_patient(&self, id: i64, p: &PatientInput) -> Result<Patient, StoreError> {
        let current = self.patient(id).await?;
        let done = sqlx::query(
            "UPDATE patients SET identifier = ?, name = ?, birth_year = ?, body_mass_kg = ?,
                 height_m = ?, thigh_m = ?, shank_m = ?, foot_m = ?, diagnosis_notes = ?,
                 limits = ?, updated_at = ?
             WHERE id = ?",
        )
        .bind(&p.identifier)
        .bind(&p.name)
        .bind(p.birth_year)
        .bind(p.body_mass_kg)
        .bind(p.height_m)
        .bind(p.thigh_m)
        .bind(p.shank_m)
        .bind(p.foot_m)
        .bind(&p.diagnosis_notes)
        .bind(Json(p.limits.unwrap_or(current.limits.0)))
        .bind(Millis::now())
        .bind(id)
        .execute(self.pool())
        .await
        .map_err(|e| StoreError::from(e).on_field("identifier"))?;
        if done.rows_affected() == 0 {
            return Err(StoreError::NotFound { what: "patient" });
        }
        self.patient(id).await
    }

    pub async fn delete_patient(&self, id: i64) -> Result<(), StoreError> {
        self.delete_by_id("patients", id, "patient").await
    }
}
