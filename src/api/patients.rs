//! Patients.

use axum::extract::State;
use axum::http::StatusCode;
use axum::Json;

use super::auth::Auth;
use super::error::{ApiError, ApiResult, ErrorBody};
use super::extract::{ApiJson, ApiPath, ApiQuery};
use super::{validate, AppState};
use crate::store::patients::{Patient, PatientFilter, PatientInput, PatientLimits};
use crate::store::users::Role;
use crate::store::{Page, PageQuery};

fn check(p: &PatientInput) -> ApiResult<PatientInput> {
    let mut p = p.clone();
    p.identifier = validate::name("identifier", &p.identifier)?.to_owned();
    p.name = validate::name("name", &p.name)?.to_owned();
    if let Some(y) = p.birth_year {
        if !(1900..=2100).contains(&y) {
            return Err(ApiError::invalid("birth_year", "a year from 1900 to 2100"));
        }
    }
    validate::optional_within("body_mass_kg", p.body_mass_kg, 1.0, 400.0)?;
    validate::optional_within("height_m", p.height_m, 0.3, 2.5)?;
    validate::optional_within("thigh_m", p.thigh_m, 0.05, 1.0)?;
    validate::optional_within("shank_m", p.shank_m, 0.05, 1.0)?;
    validate::optional_within("foot_m", p.foot_m, 0.02, 0.5)?;
    validate::text("diagnosis_notes", &p.diagnosis_notes, 20_000)?;
    if let Some(limits) = &p.limits {
        check_limits(limits)?;
    }
    Ok(p)
}

fn check_limits(l: &PatientLimits) -> ApiResult<()> {
    use std::f64::consts::PI;
    for j in 0..3 {
        validate::within(
            &format!("limits.joint_min_rad[{j}]"),
            l.joint_min_rad[j],
            -PI,
            PI,
        )?;
        validate::within(
            &format!("limits.joint_max_rad[{j}]"),
            l.joint_max_rad[j],
            -PI,
            PI,
        )?;
        if l.joint_min_rad[j] >= l.joint_max_rad[j] {
            return Err(ApiError::invalid(
                format!("limits.joint_max_rad[{j}]"),
                "must be above the joint's minimum",
            ));
        }
    }
    validate::within(
        "limits.interaction_force_max_n",
        l.interaction_force_max_n,
        1.0,
        500.0,
    )?;
    validate::within(
        "limits.bws_support_force_max_n",
        l.bws_support_force_max_n,
        0.0,
        2000.0,
    )
}

/// Patients, searchable by identifier or name.
#[utoipa::path(get, path = "/api/patients", tag = "patients", params(PatientFilter, PageQuery),
    responses((status = 200, body = Page<Patient>), (status = 401, body = ErrorBody)))]
pub async fn list(
    State(state): State<AppState>,
    _auth: Auth,
    ApiQuery(filter): ApiQuery<PatientFilter>,
    ApiQuery(page): ApiQuery<PageQuery>,
) -> ApiResult<Json<Page<Patient>>> {
    Ok(Json(state.store.list_patients(&filter, page).await?))
}

/// Register a patient.
#[utoipa::path(post, path = "/api/patients", tag = "patients", request_body = PatientInput,
    responses((status = 201, body = Patient), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 409, body = ErrorBody),
              (status = 422, body = ErrorBody)))]
pub async fn create(
    State(state): State<AppState>,
    auth: Auth,
    ApiJson(req): ApiJson<PatientInput>,
) -> ApiResult<(StatusCode, Json<Patient>)> {
    auth.require(Role::Therapist)?;
    let p = check(&req)?;
    let patient = state.store.create_patient(&p).await?;
    state
        .audit_user(
            &auth.user,
            "patient.create",
            Some("patient"),
            Some(patient.id),
            Some(patient.id),
        )
        .await;
    Ok((StatusCode::CREATED, Json(patient)))
}

#[utoipa::path(get, path = "/api/patients/{id}", tag = "patients", params(("id" = i64, Path)),
    responses((status = 200, body = Patient), (status = 401, body = ErrorBody),
              (status = 404, body = ErrorBody)))]
pub async fn get(
    State(state): State<AppState>,
    _auth: Auth,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<Patient>> {
    Ok(Json(state.store.patient(id).await?))
}

/// Replace a patient's record (limits stay as they were when omitted).
#[utoipa::path(put, path = "/api/patients/{id}", tag = "patients", params(("id" = i64, Path)),
    request_body = PatientInput,
    responses((status = 200, body = Patient), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 404, body = ErrorBody),
              (status = 409, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub async fn replace(
    State(state): State<AppState>,
    auth: Auth,
    ApiPath(id): ApiPath<i64>,
    ApiJson(req): ApiJson<PatientInput>,
) -> ApiResult<Json<Patient>> {
    auth.require(Role::Therapist)?;
    let p = check(&req)?;
    let patient = state.store.replace_patient(id, &p).await?;
    state
        .audit_user(
            &auth.user,
            "patient.update",
            Some("patient"),
            Some(id),
            Some(id),
        )
        .await;
    Ok(Json(patient))
}

/// Delete a patient and their programmes and trajectories; their sessions stay, unlinked
/// (admin).
#[utoipa::path(delete, path = "/api/patients/{id}", tag = "patients", params(("id" = i64, Path)),
    responses((status = 204), (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
              (status = 404, body = ErrorBody)))]
pub async fn delete(
    State(state): State<AppState>,
    auth: Auth,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<StatusCode> {
    auth.require(Role::Admin)?;
    state.store.delete_patient(id).await?;
    state
        .audit_user(
            &auth.user,
            "patient.delete",
            Some("patient"),
            Some(id),
            Some(id),
        )
        .await;
    Ok(StatusCode::NO_CONTENT)
}
