//! `rehab-console serve`: opens the database, recovers from a crash, makes the first admin,
//! starts the engine on the chosen device profile, the recorder, and the HTTP server.

use std::net::SocketAddr;
use std::path::PathBuf;

use axum::serve::ListenerExt;
use tokio::sync::{broadcast, mpsc};

use crate::api::auth::{hash_password, login_limiter, MIN_PASSWORD_LEN};
use crate::api::device::{start_host, DeviceSlot};
use crate::api::{AppState, Shared};
use crate::device::profile::DeviceProfile;
use crate::device::sim::bws::BwsSimConfig;
use crate::store::profiles::DeviceProfileInput;
use crate::store::recorder::Recorder;
use crate::store::users::Role;
use crate::store::{PageQuery, Store, StoreError};
use crate::telemetry::rerun_log::LiveTarget;

/// Per-connection kernel send buffer: about a third of a second of an all-channel 1 kHz
/// JSON stream.
const SOCKET_SEND_BUFFER: usize = 256 * 1024;

#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    /// Address to listen on (port 0 picks a free one; the address is printed).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub bind: SocketAddr,
    /// Folder for the database (created if missing).
    #[arg(long, default_value = "rehab-data")]
    pub data_dir: PathBuf,
    /// Device profile to start with, by name (default: the first profile).
    #[arg(long)]
    pub profile: Option<String>,
    /// Stream the live channels to a Rerun viewer, e.g.
    /// `rerun+http://127.0.0.1:9876/proxy` (start the viewer first: `rerun`).
    #[arg(long)]
    pub rerun_connect: Option<String>,
    /// Write everything streamed live to this `.rrd` file instead.
    #[arg(long, conflicts_with = "rerun_connect")]
    pub rerun_save: Option<PathBuf>,
}

#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("could not create {path}: {source}")]
    DataDir {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("could not listen on {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("no device profile is named {0:?}")]
    NoSuchProfile(String),
    #[error("the device of profile {name:?} did not start: {reason}")]
    Device { name: String, reason: String },
    #[error("REHAB_ADMIN_PASSWORD must have at least {MIN_PASSWORD_LEN} characters")]
    WeakAdminPassword,
    #[error("{0}")]
    Other(String),
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

pub fn serve(args: ServeArgs) -> Result<(), ServeError> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    runtime.block_on(run(args))
}

async fn run(args: ServeArgs) -> Result<(), ServeError> {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,sqlx=warn,tower_http=info".into()),
        )
        .with_writer(std::io::stderr)
        .try_init();
    std::fs::create_dir_all(&args.data_dir).map_err(|source| ServeError::DataDir {
        path: args.data_dir.clone(),
        source,
    })?;
    let db = args.data_dir.join("rehab.db");
    let store = Store::open(&db).await?;
    let interrupted = store.close_interrupted_sessions().await?;
    if !interrupted.is_empty() {
        tracing::warn!(
            "closed {} session(s) left open by a crash as interrupted: {interrupted:?}",
            interrupted.len()
        );
    }
    let admin_note = first_admin(&store).await?;
    seed_profiles(&store).await?;
    let profiles = store.list_profiles(PageQuery::default()).await?.items;
    let profile = match &args.profile {
        Some(name) => profiles
            .iter()
            .find(|p| &p.name == name)
            .ok_or_else(|| ServeError::NoSuchProfile(name.clone()))?,
        None => profiles
            .first()
            .ok_or_else(|| ServeError::Other("no device profiles".into()))?,
    };

    let (recorder_tx, recorder_rx) = mpsc::channel(1024);
    let (notices, _) = broadcast::channel(64);
    let recorder = tokio::spawn(Recorder::new(store.clone(), notices.clone()).run(recorder_rx));
    let host = start_host(profile, recorder_tx.clone())
        .await
        .map_err(|reason| ServeError::Device {
            name: profile.name.clone(),
            reason,
        })?;
    let dummy_hash = hash_password("not a password of anyone".into())
        .await
        .map_err(|e| ServeError::Other(e.message))?;
    let state = AppState::new(Shared {
        store: store.clone(),
        device: DeviceSlot::new(host, profile.id, profile.name.clone()),
        recorder: recorder_tx,
        notices,
        device_notices: broadcast::channel(64).0,
        live_rerun: crate::api::live::LiveRerun::default(),
        login_limiter: login_limiter(),
        dummy_hash,
    });
    let listener = tokio::net::TcpListener::bind(args.bind)
        .await
        .map_err(|source| ServeError::Bind {
            addr: args.bind,
            source,
        })?;
    let addr = listener.local_addr()?;
    let listener = listener.tap_io(|tcp| {
        // Live frames are small and want out at once; a bounded send buffer keeps a stalled
        // client's backlog (and so its memory) small, so it loses frames, not the server.
        let _ = tcp.set_nodelay(true);
        let _ = socket2::SockRef::from(&*tcp).set_send_buffer_size(SOCKET_SEND_BUFFER);
    });
    println!("rehab-console listening on http://{addr}");
    println!("  database: {}", db.display());
    println!("  device: {} (profile {})", profile.device, profile.name);
    println!("  console: http://{addr}/ (log in in a browser)");
    println!("  API documentation: http://{addr}/api/docs");
    if let Some(note) = admin_note {
        println!("{note}");
    }
    let live_target = match (&args.rerun_connect, &args.rerun_save) {
        (Some(url), _) => Some(LiveTarget::Connect(url.clone())),
        (None, Some(path)) => Some(LiveTarget::Save(path.clone())),
        _ => None,
    };
    if let Some(target) = live_target {
        println!("  live Rerun logging: {target:?}");
        state.live_rerun.start(state.clone(), target).await;
    }
    let app = crate::api::router(state.clone());
    axum::serve(listener, app)
        .with_graceful_shutdown(shutdown_signal())
        .await?;
    tracing::info!("shutting down: stopping the engine and closing the session");
    state.device.shut_down().await;
    drop(state);
    let _ = recorder.await;
    Ok(())
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = terminate => {},
    }
}

/// On a database without users: the admin account, with the password from
/// `REHAB_ADMIN_PASSWORD` or a random one, and what to tell the operator.
async fn first_admin(store: &Store) -> Result<Option<String>, ServeError> {
    if store.user_count().await? > 0 {
        return Ok(None);
    }
    let (password, shown) = match std::env::var("REHAB_ADMIN_PASSWORD") {
        Ok(p) if p.chars().count() >= MIN_PASSWORD_LEN => {
            (p, "(from REHAB_ADMIN_PASSWORD)".to_owned())
        }
        Ok(_) => return Err(ServeError::WeakAdminPassword),
        Err(_) => {
            let p = crate::api::auth::new_secret("")[..20].to_owned();
            (p.clone(), p)
        }
    };
    let hash = hash_password(password)
        .await
        .map_err(|e| ServeError::Other(e.message))?;
    store
        .create_user("admin", "Administrator", Role::Admin, &hash)
        .await?;
    Ok(Some(format!(
        "\nFirst start: created the administrator account.\n  \
         username: admin\n  password: {shown}\n  \
         This is shown only now. Log in, then change it (POST /api/auth/password) and create \
         accounts for the therapists (POST /api/users).\n"
    )))
}

/// On a database without device profiles: the simulated limb (with a simulated therapist
/// for Training) and the simulated BWS unit, with its law's torque or behind a speed-mode
/// drive.
async fn seed_profiles(store: &Store) -> Result<(), ServeError> {
    if store.list_profiles(PageQuery::default()).await?.total > 0 {
        return Ok(());
    }
    for (name, connection) in [
        ("Simulated limb robot", DeviceProfile::default_sim_limb3()),
        (
            "Simulated BWS unit",
            DeviceProfile::SimBws {
                sim: BwsSimConfig::default(),
                speed_servo: None,
            },
        ),
        // The hardware's cascade (law at 1 kHz, drive in speed mode), to try without it.
        (
            "Simulated BWS unit, speed-mode drive",
            DeviceProfile::SimBws {
                sim: BwsSimConfig::default(),
                speed_servo: Some(Default::default()),
            },
        ),
    ] {
        store
            .create_profile(&DeviceProfileInput {
                name: name.into(),
                connection,
                zero_offsets_rad: [0.0; 3],
                gains: Default::default(),
            })
            .await?;
    }
    Ok(())
}
