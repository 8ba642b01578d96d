//! Checks on request values, each naming its field.

use super::error::{ApiError, ApiResult};
use crate::store::StoreError;

/// A record a request names by id: a missing one is the request's error (422 on its field),
/// not a 404 of the route.
pub fn referenced<T>(
    found: Result<T, StoreError>,
    field: &str,
    what: &str,
    id: i64,
) -> ApiResult<T> {
    match found {
        Ok(v) => Ok(v),
        Err(StoreError::NotFound { .. }) => {
            Err(ApiError::invalid(field, format!("there is no {what} {id}")))
        }
        Err(e) => Err(e.into()),
    }
}

/// A non-empty name of at most 200 characters, trimmed.
pub fn name<'a>(field: &str, value: &'a str) -> ApiResult<&'a str> {
    let trimmed = value.trim();
    if trimmed.is_empty() {
        return Err(ApiError::invalid(field, "must not be empty"));
    }
    if trimmed.chars().count() > 200 {
        return Err(ApiError::invalid(field, "at most 200 characters"));
    }
    Ok(trimmed)
}

pub fn text(field: &str, value: &str, max_chars: usize) -> ApiResult<()> {
    if value.chars().count() > max_chars {
        return Err(ApiError::invalid(
            field,
            format!("at most {max_chars} characters"),
        ));
    }
    Ok(())
}

/// A finite number within `[min, max]`.
pub fn within(field: &str, value: f64, min: f64, max: f64) -> ApiResult<()> {
    if !value.is_finite() || value < min || value > max {
        return Err(ApiError::invalid(
            field,
            format!("must be a number from {min} to {max}"),
        ));
    }
    Ok(())
}

pub fn optional_within(field: &str, value: Option<f64>, min: f64, max: f64) -> ApiResult<()> {
    value.map_or(Ok(()), |v| within(field, v, min, max))
}

/// Every number finite; `what` names the array.
pub fn all_finite(field: &str, values: &[f64]) -> ApiResult<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(ApiError::invalid(
            format!("{field}[{i}]"),
            "must be a finite number",
        )),
        None => Ok(()),
    }
}
