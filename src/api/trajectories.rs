//! Trajectories: trained on the device or uploaded (JSON or CSV), validated against the
//! patient's joint ranges, downloadable in both forms.

use axum::body::Bytes;
use axum::extract::State;
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Deserialize;
use utoipa::{IntoParams, ToSchema};

use super::auth::Auth;
use super::error::{ApiError, ApiResult, ErrorBody};
use super::extract::{ApiJson, ApiPath, ApiQuery};
use super::{validate, AppState};
use crate::control::trajectory::TrajectoryTable;
use crate::scenario::limb3::ReferenceTorque;
use crate::store::trajectories::{NewTrajectory, Trajectory, TrajectoryFilter, TrajectorySummary};
use crate::store::users::Role;
use crate::store::{Page, PageQuery};

/// Most points one trajectory may have (10 minutes at 1 kHz).
const MAX_POINTS: usize = 600_000;
const CSV_HEADER: [&str; 4] = ["t_s", "hip_rad", "knee_rad", "ankle_rad"];

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryUpload {
    pub patient_id: i64,
    pub programme_id: Option<i64>,
    pub name: String,
    /// Strictly increasing, from 0 or later, s.
    pub time_s: Vec<f64>,
    /// Hip, knee, ankle, rad, one row per time, within the patient's joint ranges.
    pub angles_rad: Vec<[f64; 3]>,
}

#[derive(Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct CsvUploadQuery {
    pub patient_id: i64,
    pub programme_id: Option<i64>,
    pub name: String,
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryChange {
    pub name: String,
    pub programme_id: Option<i64>,
}

#[derive(Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct FormatQuery {
    /// `json` (default) or `csv`.
    pub format: Option<String>,
}

/// Checks a table: lengths, finite numbers, monotone time, the patient's ranges.
fn check_table(table: &TrajectoryTable, joint_min: [f64; 3], joint_max: [f64; 3]) -> ApiResult<()> {
    let n = table.time_s.len();
    if n < 2 {
        return Err(ApiError::invalid(
            "time_s",
            "a trajectory needs at least two points",
        ));
    }
    if n > MAX_POINTS {
        return Err(ApiError::invalid(
            "time_s",
            format!("at most {MAX_POINTS} points"),
        ));
    }
    if table.angles_rad.len() != n {
        return Err(ApiError::invalid(
            "angles_rad",
            format!("{} rows for {n} times", table.angles_rad.len()),
        ));
    }
    validate::all_finite("time_s", &table.time_s)?;
    if table.time_s[0] < 0.0 {
        return Err(ApiError::invalid("time_s[0]", "times start at 0 or later"));
    }
    if let Some(i) = table.time_s.windows(2).position(|w| w[1] <= w[0]) {
        return Err(ApiError::invalid(
            format!("time_s[{}]", i + 1),
            "times must increase strictly",
        ));
    }
    const JOINTS: [&str; 3] = ["hip", "knee", "ankle"];
    for (i, row) in table.angles_rad.iter().enumerate() {
        for j in 0..3 {
            let field = format!("angles_rad[{i}][{j}]");
            if !row[j].is_finite() {
                return Err(ApiError::invalid(field, "must be a finite number"));
            }
            if row[j] < joint_min[j] || row[j] > joint_max[j] {
                return Err(ApiError::invalid(
                    field,
                    format!(
                        "{} angle {:.3} rad is outside the patient's range {:.3} to {:.3} rad",
                        JOINTS[j], row[j], joint_min[j], joint_max[j]
                    ),
                ));
            }
        }
    }
    Ok(())
}

async fn store_upload(
    state: &AppState,
    auth: &Auth,
    patient_id: i64,
    programme_id: Option<i64>,
    name: &str,
    table: &TrajectoryTable,
) -> ApiResult<(StatusCode, Json<TrajectorySummary>)> {
    auth.require(Role::Therapist)?;
    let name = validate::name("name", name)?;
    let patient = validate::referenced(
        state.store.patient(patient_id).await,
        "patient_id",
        "patient",
        patient_id,
    )?;
    if let Some(id) = programme_id {
        validate::referenced(
            state.store.programme(id).await,
            "programme_id",
            "programme",
            id,
        )?;
    }
    check_table(
        table,
        patient.limits.joint_min_rad,
        patient.limits.joint_max_rad,
    )?;
    let id = state
        .store
        .create_trajectory(NewTrajectory {
            patient_id,
            programme_id,
            name,
            source_session_id: None,
            table,
        })
        .await?;
    state
        .audit_user(
            &auth.user,
            "trajectory.upload",
            Some("trajectory"),
            Some(id),
            Some(patient_id),
        )
        .await;
    Ok((
        StatusCode::CREATED,
        Json(state.store.trajectory_summary(id).await?),
    ))
}

#[utoipa::path(get, path = "/api/trajectories", tag = "trajectories",
    params(TrajectoryFilter, PageQuery),
    responses((status = 200, body = Page<TrajectorySummary>), (status = 401, body = ErrorBody)))]
pub async fn list(
    State(state): State<AppState>,
    _auth: Auth,
    ApiQuery(filter): ApiQuery<TrajectoryFilter>,
    ApiQuery(page): ApiQuery<PageQuery>,
) -> ApiResult<Json<Page<TrajectorySummary>>> {
    Ok(Json(state.store.list_trajectories(&filter, page).await?))
}

/// Upload a trajectory as JSON.
#[utoipa::path(post, path = "/api/trajectories", tag = "trajectories",
    request_body = TrajectoryUpload,
    responses((status = 201, body = TrajectorySummary), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub async fn upload_json(
    State(state): State<AppState>,
    auth: Auth,
    ApiJson(req): ApiJson<TrajectoryUpload>,
) -> ApiResult<(StatusCode, Json<TrajectorySummary>)> {
    let table = TrajectoryTable {
        time_s: req.time_s,
        angles_rad: req.angles_rad,
    };
    store_upload(
        &state,
        &auth,
        req.patient_id,
        req.programme_id,
        &req.name,
        &table,
    )
    .await
}

/// Upload a trajectory as CSV: a header `t_s,hip_rad,knee_rad,ankle_rad`, then one row per
/// time.
#[utoipa::path(post, path = "/api/trajectories/csv", tag = "trajectories",
    params(CsvUploadQuery),
    request_body(content = String, content_type = "text/csv"),
    responses((status = 201, body = TrajectorySummary), (status = 400, body = ErrorBody),
              (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
              (status = 422, body = ErrorBody)))]
pub async fn upload_csv(
    State(state): State<AppState>,
    auth: Auth,
    ApiQuery(q): ApiQuery<CsvUploadQuery>,
    body: Bytes,
) -> ApiResult<(StatusCode, Json<TrajectorySummary>)> {
    let table = parse_csv(&body)?;
    store_upload(&state, &auth, q.patient_id, q.programme_id, &q.name, &table).await
}

fn parse_csv(body: &[u8]) -> ApiResult<TrajectoryTable> {
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(body);
    let header = reader
        .headers()
        .map_err(|e| ApiError::invalid("csv", format!("unreadable header: {e}")))?;
    if header.iter().collect::<Vec<_>>() != CSV_HEADER {
        return Err(ApiError::invalid(
            "csv",
            format!("the header must be `{}`", CSV_HEADER.join(",")),
        ));
    }
    let mut table = TrajectoryTable {
        time_s: Vec::new(),
        angles_rad: Vec::new(),
    };
    for (i, record) in reader.records().enumerate() {
        let line = i + 2;
        let record =
            record.map_err(|e| ApiError::invalid(format!("csv line {line}"), e.to_string()))?;
        let mut values = [0.0; 4];
        if record.len() != 4 {
            return Err(ApiError::invalid(
                format!("csv line {line}"),
                "needs 4 values",
            ));
        }
        for (k, v) in record.iter().enumerate() {
            values[k] = v.parse().map_err(|_| {
                ApiError::invalid(
                    format!("csv line {line}, {}", CSV_HEADER[k]),
                    format!("{v:?} is not a number"),
                )
            })?;
        }
        table.time_s.push(values[0]);
        table.angles_rad.push([values[1], values[2], values[3]]);
    }
    Ok(table)
}

fn csv_response(filename: &str, body: Vec<u8>) -> Response {
    (
        [
            (header::CONTENT_TYPE, "text/csv; charset=utf-8".to_owned()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"{filename}\""),
            ),
        ],
        body,
    )
        .into_response()
}

fn table_csv(table: &TrajectoryTable) -> ApiResult<Vec<u8>> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let fail = |e: csv::Error| ApiError::internal(e.to_string());
    w.write_record(CSV_HEADER).map_err(fail)?;
    for (t, q) in table.time_s.iter().zip(&table.angles_rad) {
        w.write_record([
            t.to_string(),
            q[0].to_string(),
            q[1].to_string(),
            q[2].to_string(),
        ])
        .map_err(fail)?;
    }
    w.into_inner()
        .map_err(|e| ApiError::internal(e.to_string()))
}

/// A trajectory with its points, as JSON or (`?format=csv` or `Accept: text/csv`) CSV.
#[utoipa::path(get, path = "/api/trajectories/{id}", tag = "trajectories",
    params(("id" = i64, Path), FormatQuery),
    responses((status = 200, body = Trajectory, content_type = "application/json"),
              (status = 200, body = String, content_type = "text/csv"),
              (status = 400, body = ErrorBody), (status = 401, body = ErrorBody),
              (status = 404, body = ErrorBody)))]
pub async fn get(
    State(state): State<AppState>,
    _auth: Auth,
    headers: HeaderMap,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(format): ApiQuery<FormatQuery>,
) -> ApiResult<Response> {
    let trajectory = state.store.trajectory(id).await?;
    if wants_csv(&headers, format.format.as_deref())? {
        let body = table_csv(&trajectory.table())?;
        return Ok(csv_response(&format!("trajectory-{id}.csv"), body));
    }
    Ok(Json(trajectory).into_response())
}

pub fn wants_csv(headers: &HeaderMap, format: Option<&str>) -> ApiResult<bool> {
    match format {
        Some("csv") => Ok(true),
        Some("json") => Ok(false),
        Some(other) => Err(ApiError::new(
            StatusCode::BAD_REQUEST,
            "invalid_query",
            format!("format {other:?}: use json or csv"),
        )
        .with_field("format")),
        None => Ok(headers
            .get(header::ACCEPT)
            .and_then(|v| v.to_str().ok())
            .is_some_and(|v| v.contains("text/csv"))),
    }
}

/// Rename a trajectory or link it to a programme.
#[utoipa::path(patch, path = "/api/trajectories/{id}", tag = "trajectories",
    params(("id" = i64, Path)), request_body = TrajectoryChange,
    responses((status = 200, body = TrajectorySummary), (status = 401, body = ErrorBody),
              (status = 403, body = ErrorBody), (status = 404, body = ErrorBody),
              (status = 422, body = ErrorBody)))]
pub async fn update(
    State(state): State<AppState>,
    auth: Auth,
    ApiPath(id): ApiPath<i64>,
    ApiJson(req): ApiJson<TrajectoryChange>,
) -> ApiResult<Json<TrajectorySummary>> {
    auth.require(Role::Therapist)?;
    let name = validate::name("name", &req.name)?;
    if let Some(pid) = req.programme_id {
        validate::referenced(
            state.store.programme(pid).await,
            "programme_id",
            "programme",
            pid,
        )?;
    }
    let t = state
        .store
        .rename_trajectory(id, name, req.programme_id)
        .await?;
    state
        .audit_user(
            &auth.user,
            "trajectory.update",
            Some("trajectory"),
            Some(id),
            Some(t.patient_id),
        )
        .await;
    Ok(Json(t))
}

#[utoipa::path(delete, path = "/api/trajectories/{id}", tag = "trajectories",
    params(("id" = i64, Path)),
    responses((status = 204), (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
              (status = 404, body = ErrorBody)))]
pub async fn delete(
    State(state): State<AppState>,
    auth: Auth,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<StatusCode> {
    auth.require(Role::Therapist)?;
    let t = state.store.trajectory_summary(id).await?;
    state.store.delete_trajectory(id).await?;
    state
        .audit_user(
            &auth.user,
            "trajectory.delete",
            Some("trajectory"),
            Some(id),
            Some(t.patient_id),
        )
        .await;
    Ok(StatusCode::NO_CONTENT)
}

#[derive(serde::Serialize, ToSchema)]
pub struct ReferenceBody {
    pub time_s: Vec<f64>,
    /// Reference interaction torque `tau_R` per joint, N m.
    pub tau_r_nm: Vec<[f64; 3]>,
    /// Drive plus interaction torque per joint, N m.
    pub tau_joint_nm: Vec<[f64; 3]>,
}

/// The trajectory's reference torque (from its first unloaded Run).
#[utoipa::path(get, path = "/api/trajectories/{id}/reference", tag = "trajectories",
    params(("id" = i64, Path)),
    responses((status = 200, body = ReferenceBody), (status = 401, body = ErrorBody),
              (status = 404, body = ErrorBody)))]
pub async fn reference(
    State(state): State<AppState>,
    _auth: Auth,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<ReferenceBody>> {
    state.store.trajectory_summary(id).await?;
    let r: ReferenceTorque = state.store.reference(id).await?.ok_or_else(|| {
        ApiError::not_found("reference torque (run the trajectory unloaded first)")
    })?;
    Ok(Json(ReferenceBody {
        time_s: r.time_s,
        tau_r_nm: r.tau_r_nm,
        tau_joint_nm: r.tau_joint_nm,
    }))
}
