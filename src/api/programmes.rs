//! Programmes (exercises).

use axum::extract::State;
use axum::http::StatusCode;
use axum::Json;

use super::auth::Auth;
use super::error::{ApiError, ApiResult, ErrorBody};
use super::extract::{ApiJson, ApiPath, ApiQuery};
use super::{validate, AppState};
use crate::control::trajectory::PassivePattern;
use crate::store::programmes::{
    BwsSupport, Programme, ProgrammeFilter, ProgrammeInput, ProgrammeSettings,
};
use crate::store::users::Role;
use crate::store::{Page, PageQuery};

/// Every gain a non-negative number.
pub fn check_gains(field: &str, gains: &serde_json::Value) -> ApiResult<()> {
    match gains {
        serde_json::Value::Number(n) => {
            if n.as_f64().is_some_and(|v| v >= 0.0 && v.is_finite()) {
                Ok(())
            } else {
                Err(ApiError::invalid(
                    field,
                    "gains must be non-negative numbers",
                ))
            }
        }
        serde_json::Value::Array(items) => items
            .iter()
            .enumerate()
            .try_for_each(|(i, v)| check_gains(&format!("{field}[{i}]"), v)),
        serde_json::Value::Object(map) => map
            .iter()
            .try_for_each(|(k, v)| check_gains(&format!("{field}.{k}"), v)),
        _ => Ok(()),
    }
}

pub fn check_pattern(field: &str, pattern: &PassivePattern) -> ApiResult<()> {
    match pattern {
        PassivePattern::Sinusoid {
            amplitude_m,
            frequency_hz,
        } => {
            validate::within(&format!("{field}.amplitude_m"), *amplitude_m, 0.0, 0.05)?;
            validate::within(&format!("{field}.frequency_hz"), *frequency_hz, 0.0, 3.0)
        }
        PassivePattern::Recorded => Err(ApiError::invalid(
            format!("{field}.kind"),
            "a recorded pattern cannot be stored in a programme",
        )),
        _ => Ok(()),
    }
}

pub fn check_settings(s: &ProgrammeSettings) -> ApiResult<()> {
    match s {
        ProgrammeSettings::Limb3 {
            joints,
            controller,
            repetitions,
            speed,
        } => {
            if !joints.iter().any(|j| *j) {
                return Err(ApiError::invalid(
                    "settings.joints",
                    "choose at least one joint",
                ));
            }
            if !(1..=100).contains(repetitions) {
                return Err(ApiError::invalid("settings.repetitions", "from 1 to 100"));
            }
            validate::within("settings.speed", *speed, 0.1, 2.0)?;
            let gains =
                serde_json::to_value(controller).map_err(|e| ApiError::internal(e.to_string()))?;
            check_gains("settings.controller", &gains)
        }
        ProgrammeSettings::Bws {
            support, pattern, ..
        } => {
            match support {
                BwsSupport::Newtons { force_n } => {
                    validate::within("settings.support.force_n", *force_n, 0.0, 1000.0)?
                }
                BwsSupport::PercentBodyWeight { percent } => {
                    validate::within("settings.support.percent", *percent, 0.0, 60.0)?
                }
            }
            check_pattern("settings.pattern", pattern)
        }
    }
}

pub async fn check_patient(state: &AppState, field: &str, id: Option<i64>) -> ApiResult<()> {
    if let Some(id) = id {
        validate::referenced(state.store.patient(id).await, field, "patient", id)?;
    }
    Ok(())
}

async fn check(state: &AppState, p: &ProgrammeInput) -> ApiResult<ProgrammeInput> {
    let mut p = p.clone();
    p.name = validate::name("name", &p.name)?.to_owned();
    check_settings(&p.settings)?;
    check_patient(state, "patient_id", p.patient_id).await?;
    Ok(p)
}

#[utoipa::path(get, path = "/api/programmes", tag = "programmes",
    params(ProgrammeFilter, PageQuery),
    responses((status = 200, body = Page<Programme>), (status = 401, body = ErrorBody)))]
pub async fn list(
    State(state): State<AppState>,
    _auth: Auth,
    ApiQuery(filter): ApiQuery<ProgrammeFilter>,
    ApiQuery(page): ApiQuery<PageQuery>,
) -> ApiResult<Json<Page<Programme>>> {
    Ok(Json(state.store.list_programmes(&filter, page).await?))
}

#[utoipa::path(post, path = "/api/programmes", tag = "programmes", request_body = ProgrammeInput,
    responses((status = 201, body = Programme), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub async fn create(
    State(state): State<AppState>,
    auth: Auth,
    ApiJson(req): ApiJson<ProgrammeInput>,
) -> ApiResult<(StatusCode, Json<Programme>)> {
    auth.require(Role::Therapist)?;
    let p = check(&state, &req).await?;
    let programme = state.store.create_programme(&p).await?;
    state
        .audit_user(
            &auth.user,
            "programme.create",
            Some("programme"),
            Some(programme.id),
            p.patient_id,
        )
        .await;
    Ok((StatusCode::CREATED, Json(programme)))
}

#[utoipa::path(get, path = "/api/programmes/{id}", tag = "programmes", params(("id" = i64, Path)),
    responses((status = 200, body = Programme), (status = 401, body = ErrorBody),
              (status = 404, body = ErrorBody)))]
pub async fn get(
    State(state): State<AppState>,
    _auth: Auth,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<Programme>> {
    Ok(Json(state.store.programme(id).await?))
}

#[utoipa::path(put, path = "/api/programmes/{id}", tag = "programmes", params(("id" = i64, Path)),
    request_body = ProgrammeInput,
    responses((status = 200, body = Programme), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 404, body = ErrorBody),
              (status = 422, body = ErrorBody)))]
pub async fn replace(
    State(state): State<AppState>,
    auth: Auth,
    ApiPath(id): ApiPath<i64>,
    ApiJson(req): ApiJson<ProgrammeInput>,
) -> ApiResult<Json<Programme>> {
    auth.require(Role::Therapist)?;
    let p = check(&state, &req).await?;
    let programme = state.store.replace_programme(id, &p).await?;
    state
        .audit_user(
            &auth.user,
            "programme.update",
            Some("programme"),
            Some(id),
            p.patient_id,
        )
        .await;
    Ok(Json(programme))
}

#[utoipa::path(delete, path = "/api/programmes/{id}", tag = "programmes", params(("id" = i64, Path)),
    responses((status = 204), (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
              (status = 404, body = ErrorBody)))]
pub async fn delete(
    State(state): State<AppState>,
    auth: Auth,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<StatusCode> {
    auth.require(Role::Therapist)?;
    state.store.delete_programme(id).await?;
    state
        .audit_user(
            &auth.user,
            "programme.delete",
            Some("programme"),
            Some(id),
            None,
        )
        .await;
    Ok(StatusCode::NO_CONTENT)
}
