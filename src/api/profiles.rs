//! Device profiles (admin edits them; everyone reads them).

use axum::extract::State;
use axum::http::StatusCode;
use axum::Json;

use super::auth::Auth;
use super::error::{ApiError, ApiResult, ErrorBody};
use super::extract::{ApiJson, ApiPath, ApiQuery};
use super::{validate, AppState};
use crate::device::profile::DeviceProfile;
use crate::store::profiles::{DeviceProfileInput, DeviceProfileRecord};
use crate::store::users::Role;
use crate::store::{Page, PageQuery};

const CAL: &str = "connection.serial.calibration";

fn check_link<C>(serial: &crate::device::serial::LinkConfig<C>) -> ApiResult<()> {
    if serial.path.trim().is_empty() {
        return Err(ApiError::invalid(
            "connection.serial.path",
            "name the serial port",
        ));
    }
    if serial.baud == 0 {
        return Err(ApiError::invalid(
            "connection.serial.baud",
            "must be positive",
        ));
    }
    if serial.silent_after_ticks == 0 {
        return Err(ApiError::invalid(
            "connection.serial.silent_after_ticks",
            "must be at least 1 (a board sends a frame a tick)",
        ));
    }
    Ok(())
}

fn positive(field: &str, value: f64) -> ApiResult<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ApiError::invalid(field, "must be a positive number"))
    }
}

/// A scale factor: finite and not zero (a negative one flips a sensor mounted the other way).
fn nonzero(field: &str, value: f64) -> ApiResult<()> {
    if value.is_finite() && value != 0.0 {
        Ok(())
    } else {
        Err(ApiError::invalid(
            field,
            "must be a finite number other than zero",
        ))
    }
}

fn check(p: &DeviceProfileInput) -> ApiResult<DeviceProfileInput> {
    let mut p = p.clone();
    p.name = validate::name("name", &p.name)?.to_owned();
    validate::all_finite("zero_offsets_rad", &p.zero_offsets_rad)?;
    let gains = serde_json::to_value(p.gains).map_err(|e| ApiError::internal(e.to_string()))?;
    super::programmes::check_gains("gains", &gains)?;
    match &p.connection {
        DeviceProfile::SerialLimb3 { serial } => {
            check_link(serial)?;
            let c = &serial.calibration;
            for (j, counts) in c.counts_per_rev.iter().enumerate() {
                positive(&format!("{CAL}.counts_per_rev[{j}]"), *counts)?;
            }
            for (j, cell) in c.load_cell_n_per_count.iter().enumerate() {
                for (axis, gain) in cell.iter().enumerate() {
                    nonzero(&format!("{CAL}.load_cell_n_per_count[{j}][{axis}]"), *gain)?;
                }
            }
        }
        DeviceProfile::SerialBws { serial } => {
            check_link(serial)?;
            let c = &serial.calibration;
            positive(
                &format!("{CAL}.motor_counts_per_rev"),
                c.motor_counts_per_rev,
            )?;
            nonzero(&format!("{CAL}.lvdt_m_per_count"), c.lvdt_m_per_count)?;
            nonzero(
                &format!("{CAL}.load_cell_n_per_count"),
                c.load_cell_n_per_count,
            )?;
            // The chair speed is differentiated from 1 kHz samples: a corner above Nyquist
            // would pass its quantisation straight into the set speed.
            validate::within(
                &format!("{CAL}.chair_speed_cutoff_hz"),
                c.chair_speed_cutoff_hz,
                1.0,
                500.0,
            )?;
            validate::within(
                &format!("{CAL}.max_speed_rad_per_s"),
                c.max_speed_rad_per_s,
                1.0,
                2000.0,
            )?;
        }
        DeviceProfile::SimLimb3 { .. } | DeviceProfile::SimBws { .. } => {}
    }
    Ok(p)
}

#[utoipa::path(get, path = "/api/device-profiles", tag = "device", params(PageQuery),
    responses((status = 200, body = Page<DeviceProfileRecord>), (status = 401, body = ErrorBody)))]
pub async fn list(
    State(state): State<AppState>,
    _auth: Auth,
    ApiQuery(page): ApiQuery<PageQuery>,
) -> ApiResult<Json<Page<DeviceProfileRecord>>> {
    Ok(Json(state.store.list_profiles(page).await?))
}

#[utoipa::path(post, path = "/api/device-profiles", tag = "device", request_body = DeviceProfileInput,
    responses((status = 201, body = DeviceProfileRecord), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 409, body = ErrorBody),
              (status = 422, body = ErrorBody)))]
pub async fn create(
    State(state): State<AppState>,
    auth: Auth,
    ApiJson(req): ApiJson<DeviceProfileInput>,
) -> ApiResult<(StatusCode, Json<DeviceProfileRecord>)> {
    auth.require(Role::Admin)?;
    let p = check(&req)?;
    let profile = state.store.create_profile(&p).await?;
    state
        .audit_user(
            &auth.user,
            "device_profile.create",
            Some("device_profile"),
            Some(profile.id),
            None,
        )
        .await;
    Ok((StatusCode::CREATED, Json(profile)))
}

#[utoipa::path(get, path = "/api/device-profiles/{id}", tag = "device", params(("id" = i64, Path)),
    responses((status = 200, body = DeviceProfileRecord), (status = 401, body = ErrorBody),
              (status = 404, body = ErrorBody)))]
pub async fn get(
    State(state): State<AppState>,
    _auth: Auth,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<DeviceProfileRecord>> {
    Ok(Json(state.store.profile(id).await?))
}

#[utoipa::path(put, path = "/api/device-profiles/{id}", tag = "device", params(("id" = i64, Path)),
    request_body = DeviceProfileInput,
    responses((status = 200, body = DeviceProfileRecord), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 404, body = ErrorBody),
              (status = 409, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub async fn replace(
    State(state): State<AppState>,
    auth: Auth,
    ApiPath(id): ApiPath<i64>,
    ApiJson(req): ApiJson<DeviceProfileInput>,
) -> ApiResult<Json<DeviceProfileRecord>> {
    auth.require(Role::Admin)?;
    let p = check(&req)?;
    if state.device.active_profile().await == Some(id) {
        return Err(ApiError::conflict(
            "the engine is driving this profile; switch to another profile first",
        ));
    }
    let profile = state.store.replace_profile(id, &p).await?;
    state
        .audit_user(
            &auth.user,
            "device_profile.update",
            Some("device_profile"),
            Some(id),
            None,
        )
        .await;
    Ok(Json(profile))
}

#[utoipa::path(delete, path = "/api/device-profiles/{id}", tag = "device", params(("id" = i64, Path)),
    responses((status = 204), (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
              (status = 404, body = ErrorBody), (status = 409, body = ErrorBody)))]
pub async fn delete(
    State(state): State<AppState>,
    auth: Auth,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<StatusCode> {
    auth.require(Role::Admin)?;
    if state.device.active_profile().await == Some(id) {
        return Err(ApiError::conflict("the engine is driving this profile"));
    }
    state.store.delete_profile(id).await?;
    state
        .audit_user(
            &auth.user,
            "device_profile.delete",
            Some("device_profile"),
            Some(id),
            None,
        )
        .await;
    Ok(StatusCode::NO_CONTENT)
}
