//! The router and the OpenAPI document, built together from the handlers' annotations so
//! the document cannot drift from the routes.

use axum::extract::DefaultBodyLimit;
use axum::Router;
use tower_http::trace::TraceLayer;
use utoipa::openapi::security::{ApiKey, ApiKeyValue, HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::{Modify, OpenApi};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;
use utoipa_swagger_ui::SwaggerUi;

use super::AppState;
use super::{audit, auth, device, patients, profiles, programmes, sessions, trajectories, users};

/// Request bodies above this are refused (a 10-minute trajectory as JSON fits).
pub const BODY_LIMIT_BYTES: usize = 32 * 1024 * 1024;

#[derive(OpenApi)]
#[openapi(
    info(
        title = "rehab-console",
        description = "Therapists, patients, programmes, trajectories, recorded sessions and \
                       live control of a rehabilitation robot. Errors are always \
                       `{\"error\": {\"code\", \"message\", \"field\"?}}`.",
    ),
    modifiers(&Security),
    security(("cookie" = []), ("bearer" = [])),
    tags(
        (name = "auth", description = "Log-in, log-out, API tokens"),
        (name = "users"), (name = "patients"), (name = "programmes"),
        (name = "trajectories"), (name = "sessions"), (name = "device"), (name = "audit"),
        (name = "live", description = "The WebSocket of live frames and events"),
    )
)]
struct ApiDoc;

struct Security;

impl Modify for Security {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "cookie",
            SecurityScheme::ApiKey(ApiKey::Cookie(ApiKeyValue::new(auth::SESSION_COOKIE))),
        );
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
        );
    }
}

fn api_routes() -> OpenApiRouter<AppState> {
    OpenApiRouter::with_openapi(ApiDoc::openapi())
        .routes(routes!(auth::login))
        .routes(routes!(auth::logout))
        .routes(routes!(auth::me))
        .routes(routes!(auth::change_password))
        .routes(routes!(auth::list_tokens, auth::create_token))
        .routes(routes!(auth::revoke_token))
        .routes(routes!(users::list, users::create))
        .routes(routes!(users::get, users::update))
        .routes(routes!(patients::list, patients::create))
        .routes(routes!(patients::get, patients::replace, patients::delete))
        .routes(routes!(programmes::list, programmes::create))
        .routes(routes!(
            programmes::get,
            programmes::replace,
            programmes::delete
        ))
        .routes(routes!(profiles::list, profiles::create))
        .routes(routes!(profiles::get, profiles::replace, profiles::delete))
        .routes(routes!(trajectories::list, trajectories::upload_json))
        .routes(routes!(trajectories::upload_csv))
        .routes(routes!(
            trajectories::get,
            trajectories::update,
            trajectories::delete
        ))
        .routes(routes!(trajectories::reference))
        .routes(routes!(sessions::list))
        .routes(routes!(sessions::get))
        .routes(routes!(sessions::set_notes))
        .routes(routes!(sessions::samples))
        .routes(routes!(sessions::export_csv))
        .routes(routes!(sessions::recording))
        .routes(routes!(audit::list))
        .routes(routes!(device::status))
        .routes(routes!(device::claim))
        .routes(routes!(device::release))
        .routes(routes!(device::choose_profile))
        .routes(routes!(device::calibrate))
        .routes(routes!(device::jog))
        .routes(routes!(device::zero))
        .routes(routes!(device::start_training))
        .routes(routes!(device::start_run))
        .routes(routes!(device::start_bws))
        .routes(routes!(device::pause))
        .routes(routes!(device::resume))
        .routes(routes!(device::stop))
        .routes(routes!(device::estop))
        .routes(routes!(device::reset))
        .routes(routes!(device::heartbeat))
        .routes(routes!(crate::telemetry::ws::ws))
        .routes(routes!(super::live::get_rerun, super::live::set_rerun))
}

/// The OpenAPI document alone (for tests and tools).
pub fn openapi() -> utoipa::openapi::OpenApi {
    api_routes().split_for_parts().1
}

/// Everything the server serves.
pub fn router(state: AppState) -> Router {
    let (api, doc) = api_routes().split_for_parts();
    let api = api.fallback(|| async { super::error::ApiError::not_found("route") });
    Router::new()
        .merge(super::console::router())
        .merge(api)
        .merge(SwaggerUi::new("/api/docs").url("/api/openapi.json", doc))
        .layer(DefaultBodyLimit::max(BODY_LIMIT_BYTES))
        .layer(TraceLayer::new_for_http())
        .with_state(state)
}
