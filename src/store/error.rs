use thiserror::Error;

#[derive(Debug, Error)]
pub enum StoreError {
    #[error("database error: {0}")]
    Database(#[source] sqlx::Error),
    #[error("database migration failed: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("{what} not found")]
    NotFound { what: &'static str },
    /// A unique value already taken, or a row still referenced.
    #[error("{message}")]
    Conflict {
        field: Option<&'static str>,
        message: String,
    },
    /// A referenced row (patient, programme, ...) does not exist.
    #[error("{message}")]
    MissingReference {
        field: &'static str,
        message: String,
    },
    #[error("stored data is damaged: {0}")]
    Corrupt(String),
}

impl From<sqlx::Error> for StoreError {
    fn from(e: sqlx::Error) -> Self {
        if let Some(db) = e.as_database_error() {
            if db.is_unique_violation() {
                return Self::Conflict {
                    field: None,
                    message: format!("already exists: {}", db.message()),
                };
            }
            if db.is_foreign_key_violation() {
                return Self::Conflict {
                    field: None,
                    message: "a referenced record does not exist, or this record is still in use"
                        .into(),
                };
            }
        }
        Self::Database(e)
    }
}

impl From<serde_json::Error> for StoreError {
    fn from(e: serde_json::Error) -> Self {
        Self::Corrupt(e.to_string())
    }
}

impl StoreError {
    /// A unique violation, named after the field the caller knows it by.
    pub fn on_field(self, field: &'static str) -> Self {
        match self {
            Self::Conflict { message, .. } => Self::Conflict {
                field: Some(field),
                message,
            },
            other => other,
        }
    }
}
