//! `rehab-console bench store`: sustained ingest through the recorder (as a multiple of the
//! live 1 kHz rate) and the review queries on a 10-minute session, on a fresh database in
//! the system's temporary folder.

use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::Serialize;
use tokio::sync::{broadcast, mpsc};

use super::recorder::{Recorder, RecorderInput, RecorderNotice, SessionStart};
use super::samples::WindowQuery;
use super::sessions::{NewSession, SessionMode};
use super::users::Role;
use super::{channels, Store, StoreError};
use crate::engine::core::{EngineSample, ModeTag};
use crate::engine::mode::DeviceKind;

#[derive(Debug, Serialize)]
pub struct StoreBench {
    pub session_s: f64,
    pub channels: usize,
    pub ingest_s: f64,
    /// Session seconds filed per wall-clock second.
    pub ingest_times_live: f64,
    /// The database file after a checkpoint.
    pub database_mb: f64,
    /// Median of 5: 4 channels over the whole session, decimated to 2000 min/max buckets.
    pub review_decimated_ms: f64,
    /// Median of 5: one channel, every sample of the session.
    pub review_full_channel_ms: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum StoreBenchError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("{0}")]
    Other(String),
}

fn synthetic(tick: u64) -> EngineSample {
    let t = tick as f64 * 1e-3;
    let mut s = EngineSample {
        tick,
        t_s: t,
        mode: ModeTag::Run,
        traj_t_s: Some(t % 4.0),
        ..Default::default()
    };
    for j in 0..3 {
        let phase = j as f64;
        s.limb.q_set[j] = 0.4 * (1.5 * t + phase).sin();
        s.limb.q[j] = s.limb.q_set[j] - 0.001 * (9.0 * t).cos();
        s.limb.e[j] = s.limb.q_set[j] - s.limb.q[j];
        s.limb.tau[j] = 3.0 * (1.5 * t + phase).cos();
        s.limb.tau_h[j] = 0.2 * (3.0 * t).sin();
        s.qd[j] = 0.6 * (1.5 * t + phase).cos();
    }
    s
}

pub async fn run(session_s: f64) -> Result<StoreBench, StoreBenchError> {
    let dir = std::env::temp_dir().join(format!("rehab-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| StoreBenchError::Other(e.to_string()))?;
    let db = dir.join("bench.db");
    let result = measure(&db, session_s).await;
    let _ = std::fs::remove_dir_all(&dir);
    result
}

async fn measure(db: &std::path::Path, session_s: f64) -> Result<StoreBench, StoreBenchError> {
    let store = Store::open(db).await?;
    store
        .create_user("bench", "Bench", Role::Therapist, "-")
        .await?;
    let names = channels::names(DeviceKind::Limb3);
    let settings = serde_json::json!({});
    let session_id = store
        .create_session(NewSession {
            user_id: 1,
            patient_id: None,
            programme_id: None,
            trajectory_id: None,
            device: DeviceKind::Limb3,
            mode: SessionMode::Run,
            settings: &settings,
            tick_hz: 1000.0,
            channels: names.clone(),
        })
        .await?;
    let (input, rx) = mpsc::channel(64);
    let (notices_tx, mut notices) = broadcast::channel(4);
    let recorder = tokio::spawn(Recorder::new(store.clone(), notices_tx).run(rx));
    let ticks = (session_s * 1000.0) as u64;
    let start = Instant::now();
    let send = |m| {
        let input = input.clone();
        async move {
            input
                .send(m)
                .await
                .map_err(|_| StoreBenchError::Other("the recorder stopped".into()))
        }
    };
    send(RecorderInput::Begin(Box::new(SessionStart {
        session_id,
        mode: SessionMode::Run,
        device: DeviceKind::Limb3,
        patient_id: None,
        programme_id: None,
        tick_hz: 1000.0,
        reference_for_trajectory: None,
        tracks_reference: false,
    })))
    .await?;
    // Batches of 10 ticks, as the pump hands them over at 1 kHz.
    let mut tick = 0;
    while tick < ticks {
        let batch: Vec<EngineSample> = (tick..(tick + 10).min(ticks)).map(synthetic).collect();
        tick += batch.len() as u64;
        send(RecorderInput::Samples(Arc::from(batch))).await?;
    }
    let end = EngineSample {
        tick: ticks,
        mode: ModeTag::Idle,
        ..Default::default()
    };
    send(RecorderInput::Samples(Arc::from(vec![end]))).await?;
    match notices.recv().await {
        Ok(RecorderNotice::SessionEnded { .. }) => {}
        Ok(RecorderNotice::WriteFailed { error, .. }) => return Err(StoreBenchError::Other(error)),
        Err(e) => return Err(StoreBenchError::Other(e.to_string())),
    }
    let ingest = start.elapsed();
    drop(input);
    let _ = recorder.await;

    let session = store.session(session_id).await?;
    let first = session.first_tick_u64();
    let end_tick = first + session.sample_count as u64;
    let pick = |wanted: &[&str]| -> Vec<(usize, String)> {
        wanted
            .iter()
            .filter_map(|w| {
                names
                    .iter()
                    .position(|n| n == w)
                    .map(|i| (i, (*w).to_owned()))
            })
            .collect()
    };
    let four = pick(&[
        "limb3/hip/q_set",
        "limb3/hip/q",
        "limb3/knee/q",
        "limb3/knee/e",
    ]);
    let one = pick(&["limb3/knee/q"]);
    let time_query = |chosen: Vec<(usize, String)>, max_points: Option<usize>| {
        let store = store.clone();
        async move {
            let mut times = Vec::new();
            for _ in 0..5 {
                let t0 = Instant::now();
                let w = store
                    .sample_window(&WindowQuery {
                        session_id,
                        channels: &chosen,
                        first_tick: first,
                        tick_hz: 1000.0,
                        from_tick: first,
                        to_tick: end_tick,
                        max_points,
                    })
                    .await?;
                std::hint::black_box(w);
                times.push(t0.elapsed());
            }
            times.sort();
            Ok::<Duration, StoreError>(times[2])
        }
    };
    let decimated = time_query(four, Some(2000)).await?;
    let full = time_query(one, None).await?;
    sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)")
        .execute(store.pool())
        .await
        .map_err(StoreError::from)?;
    let size = std::fs::metadata(db).map(|m| m.len()).unwrap_or(0);
    Ok(StoreBench {
        session_s,
        channels: names.len(),
        ingest_s: ingest.as_secs_f64(),
        ingest_times_live: session_s / ingest.as_secs_f64(),
        database_mb: size as f64 / 1e6,
        review_decimated_ms: decimated.as_secs_f64() * 1e3,
        review_full_channel_ms: full.as_secs_f64() * 1e3,
    })
}
