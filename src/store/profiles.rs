//! Device profiles: which device the engine drives (simulated or a board on a serial port)
//! and its calibration.

use serde::{Deserialize, Serialize};
use sqlx::types::Json;
use sqlx::FromRow;
use utoipa::ToSchema;

use super::{Millis, Page, PageQuery, Store, StoreError};
use crate::device::profile::DeviceProfile;
use crate::engine::mode::DeviceKind;

#[derive(Clone, Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DeviceProfileInput {
    pub name: String,
    /// `{"kind": "sim_limb3" | "sim_bws" | "serial_limb3" | "serial_bws", ...}`.
    #[schema(value_type = Object)]
    pub connection: DeviceProfile,
    /// Encoder zero offsets from the last calibration, rad.
    #[serde(default)]
    pub zero_offsets_rad: [f64; 3],
    /// Omitted gains take the engine's defaults.
    #[serde(default)]
    pub gains: DeviceGains,
}

/// The gains that belong to a device rather than to an exercise.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct DeviceGains {
    /// Joint hold and jog: gravity-compensated PD, N m/rad.
    pub hold_kp: [f64; 3],
    /// N m s/rad.
    pub hold_kd: [f64; 3],
    /// The BWS law's Table 2 gains: `{"lambda_a", "lambda_p", "k_a", "k_p"}`.
    #[schema(value_type = Object)]
    pub bws: crate::control::bws::BwsGains,
    /// The same for a unit whose drive runs in speed mode (a serial BWS board).
    #[schema(value_type = Object)]
    pub bws_speed: crate::control::bws::BwsGains,
}

impl Default for DeviceGains {
    fn default() -> Self {
        let e = crate::engine::core::EngineConfig::default();
        Self {
            hold_kp: e.hold_kp,
            hold_kd: e.hold_kd,
            bws: e.bws_gains,
            bws_speed: e.bws_speed_gains,
        }
    }
}

impl DeviceGains {
    /// The engine's configuration with these gains.
    pub fn applied_to(
        &self,
        mut config: crate::engine::core::EngineConfig,
    ) -> crate::engine::core::EngineConfig {
        config.hold_kp = self.hold_kp;
        config.hold_kd = self.hold_kd;
        config.bws_gains = self.bws;
        config.bws_speed_gains = self.bws_speed;
        config
    }
}

#[derive(Clone, Debug, Serialize, ToSchema, FromRow)]
pub struct DeviceProfileRecord {
    pub id: i64,
    pub name: String,
    #[schema(value_type = DeviceKind)]
    pub device: String,
    #[schema(value_type = Object)]
    pub connection: Json<DeviceProfile>,
    #[schema(value_type = [f64; 3])]
    #[sqlx(rename = "zero_offsets")]
    pub zero_offsets_rad: Json<[f64; 3]>,
    #[schema(value_type = DeviceGains)]
    pub gains: Json<DeviceGains>,
    #[schema(value_type = String, format = DateTime)]
    pub created_at: Millis,
    #[schema(value_type = String, format = DateTime)]
    pub updated_at: Millis,
}

pub fn profile_device(p: &DeviceProfile) -> DeviceKind {
    match p {
        DeviceProfile::SimLimb3 { .. } | DeviceProfile::SerialLimb3 { .. } => DeviceKind::Limb3,
        DeviceProfile::SimBws { .. } | DeviceProfile::SerialBws { .. } => DeviceKind::Bws,
    }
}

const COLUMNS: &str = "id, name, device, connection, zero_offsets, gains, created_at, updated_at";

impl Store {
    pub async fn create_profile(
        &self,
        p: &DeviceProfileInput,
    ) -> Result<DeviceProfileRecord, StoreError> {
        let now = Millis::now();
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO device_profiles (name, device, connection, zero_offsets, gains, created_at, updated_at)
             VALUES (?, ?, ?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(&p.name)
        .bind(profile_device(&p.connection).as_str())
        .bind(Json(&p.connection))
        .bind(Json(p.zero_offsets_rad))
        .bind(Json(p.gains))
        .bind(now)
        .bind(now)
        .fetch_one(self.pool())
        .await
        .map_err(|e| StoreError::from(e).on_field("name"))?;
        self.profile(id).await
    }

    pub async fn profile(&self, id: i64) -> Result<DeviceProfileRecord, StoreError> {
        sqlx::query_as(&format!(
            "SELECT {COLUMNS} FROM device_profiles WHERE id = ?"
        ))
        .bind(id)
        .fetch_optional(self.pool())
        .await?
        .ok_or(StoreError::NotFound {
            what: "device profile",
        })
    }

    pub async fn list_profiles(
        &self,
        page: PageQuery,
    ) -> Result<Page<DeviceProfileRecord>, StoreError> {
        let (limit, offset) = page.bounds();
        let items = sqlx::query_as(&format!(
            "SELECT {COLUMNS} FROM device_profiles ORDER BY id LIMIT ? OFFSET ?"
        ))
        .bind(limit)
        .bind(offset)
        .fetch_all(self.pool())
        .await?;
        let total = sqlx::query_scalar("SELECT COUNT(*) FROM device_profiles")
            .fetch_one(self.pool())
            .await?;
        Ok(Page {
            items,
            total,
            limit,
            offset,
        })
    }

    pub async fn replace_profile(
        &self,
        id: i64,
        p: &DeviceProfileInput,
    ) -> Result<DeviceProfileRecord, StoreError> {
        let done = sqlx::query(
            "UPDATE device_profiles SET name = ?, device = ?, connection = ?, zero_offsets = ?,
                 gains = ?, updated_at = ? WHERE id = ?",
        )
        .bind(&p.name)
        .bind(profile_device(&p.connection).as_str())
        .bind(Json(&p.connection))
        .bind(Json(p.zero_offsets_rad))
        .bind(Json(p.gains))
        .bind(Millis::now())
        .bind(id)
        .execute(self.pool())
        .await
        .map_err(|e| StoreError::from(e).on_field("name"))?;
        if done.rows_affected() == 0 {
            return Err(StoreError::NotFound {
                what: "device profile",
            });
        }
        self.profile(id).await
    }

    /// A calibration's result: the new encoder zeros.
    pub async fn set_profile_offsets(&self, id: i64, offsets: [f64; 3]) -> Result<(), StoreError> {
        sqlx::query("UPDATE device_profiles SET zero_offsets = ?, updated_at = ? WHERE id = ?")
            .bind(Json(offsets))
            .bind(Millis::now())
            .bind(id)
            .execute(self.pool())
            .await?;
        Ok(())
    }

    pub async fn delete_profile(&self, id: i64) -> Result<(), StoreError> {
        self.delete_by_id("device_profiles", id, "device profile")
            .await
    }
}
