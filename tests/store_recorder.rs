//! The recorder and the store without HTTP: synthetic engine samples in, sessions with
//! outcomes, metrics checked against closed forms, and samples read back bit for bit.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::f64::consts::PI;
use std::sync::Arc;

use rehab_console::engine::core::{EngineEvent, EngineSample, ModeTag};
use rehab_console::engine::mode::DeviceKind;
use rehab_console::engine::supervisor::StopCause;
use rehab_console::store::channels;
use rehab_console::store::recorder::{Recorder, RecorderInput, RecorderNotice, SessionStart};
use rehab_console::store::samples::WindowQuery;
use rehab_console::store::sessions::{NewSession, Outcome, SessionMetrics, SessionMode};
use rehab_console::store::users::Role;
use rehab_console::store::Store;
use tokio::sync::{broadcast, mpsc};

struct Rig {
    store: Store,
    input: mpsc::Sender<RecorderInput>,
    notices: broadcast::Receiver<RecorderNotice>,
    _dir: tempfile::TempDir,
}

async fn rig() -> Rig {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(&dir.path().join("t.db")).await.unwrap();
    store
        .create_user("u", "U", Role::Therapist, "not-a-hash")
        .await
        .unwrap();
    let (input, rx) = mpsc::channel(64);
    let (tx, notices) = broadcast::channel(16);
    tokio::spawn(Recorder::new(store.clone(), tx).run(rx));
    Rig {
        store,
        input,
        notices,
        _dir: dir,
    }
}

async fn begin(rig: &Rig, mode: SessionMode) -> i64 {
    let settings = serde_json::json!({});
    let id = rig
        .store
        .create_session(NewSession {
            user_id: 1,
            patient_id: None,
            programme_id: None,
            trajectory_id: None,
            device: DeviceKind::Limb3,
            mode,
            settings: &settings,
            tick_hz: 1000.0,
            channels: channels::names(DeviceKind::Limb3),
        })
        .await
        .unwrap();
    rig.input
        .send(RecorderInput::Begin(Box::new(SessionStart {
            session_id: id,
            mode,
            device: DeviceKind::Limb3,
            patient_id: None,
            programme_id: None,
            tick_hz: 1000.0,
            reference_for_trajectory: None,
            tracks_reference: false,
        })))
        .await
        .unwrap();
    id
}

fn run_sample(tick: u64, amplitude: f64) -> EngineSample {
    let t = tick as f64 * 1e-3;
    let mut s = EngineSample {
        tick,
        t_s: t,
        mode: ModeTag::Run,
        traj_t_s: Some(t),
        ..Default::default()
    };
    s.limb.e[1] = amplitude * (2.0 * PI * t).sin();
    s.limb.q[1] = 0.5 + s.limb.e[1];
    s
}

async fn ended(rig: &mut Rig) -> (i64, Outcome) {
    loop {
        if let RecorderNotice::SessionEnded {
            session_id,
            outcome,
            ..
        } = rig.notices.recv().await.unwrap()
        {
            return (session_id, outcome);
        }
    }
}

#[tokio::test]
async fn a_finished_run_is_filed_whole_with_its_metrics() {
    let mut rig = rig().await;
    let id = begin(&rig, SessionMode::Run).await;
    // Idle ticks from before the start took effect are not part of the session.
    let idle = EngineSample {
        tick: 99,
        ..Default::default()
    };
    let amplitude = 0.01;
    let mut batch = vec![idle];
    batch.extend((100..2100).map(|k| run_sample(k, amplitude)));
    // 30 samples the engine could not hand over, then the rest of the run.
    let mut after_gap: Vec<EngineSample> = (2130..3100).map(|k| run_sample(k, amplitude)).collect();
    after_gap[0].dropped_before = 30;
    rig.input
        .send(RecorderInput::Samples(Arc::from(batch)))
        .await
        .unwrap();
    rig.input
        .send(RecorderInput::Samples(Arc::from(after_gap)))
        .await
        .unwrap();
    rig.input
        .send(RecorderInput::Event(EngineEvent::RunFinished {
            tick: 3099,
            repetitions: 1,
        }))
        .await
        .unwrap();
    let end = EngineSample {
        tick: 3100,
        mode: ModeTag::Idle,
        ..Default::default()
    };
    rig.input
        .send(RecorderInput::Samples(Arc::from(vec![end])))
        .await
        .unwrap();
    assert_eq!(ended(&mut rig).await, (id, Outcome::Completed));

    let session = rig.store.session(id).await.unwrap();
    assert_eq!(session.sample_count, 2000 + 970 + 1);
    assert_eq!(session.dropped_samples, 30);
    assert_eq!(session.first_tick, Some(100));
    let Some(SessionMetrics::Limb3(m)) = session.metrics.map(|j| j.0) else {
        panic!("limb metrics")
    };
    // ISE is the rectangle-rule integral at the tick period over the ticks received (the
    // gap contributes nothing), computed here independently.
    let expected_ise: f64 = (100..2100)
        .chain(2130..3100)
        .map(|k| {
            let e = amplitude * (2.0 * PI * k as f64 * 1e-3).sin();
            e * e * 1e-3
        })
        .sum();
    assert!((m.ise_rad2_s[1] - expected_ise).abs() < 1e-15 + 1e-12 * expected_ise);
    assert!((m.peak_error_rad[1] - amplitude).abs() < 1e-6);
    assert!((m.rms_error_rad[1] - amplitude / 2f64.sqrt()).abs() < 2e-4);
    assert_eq!(m.ise_rad2_s[0], 0.0);

    // The stored knee angle reads back as the f32 of what went in, gap included.
    let knee_q = channels::names(DeviceKind::Limb3)
        .iter()
        .position(|n| n == "limb3/knee/q")
        .unwrap();
    let channels_owned = [(knee_q, "limb3/knee/q".to_owned())];
    let q = WindowQuery {
        session_id: id,
        channels: &channels_owned,
        first_tick: 100,
        tick_hz: 1000.0,
        from_tick: 100,
        to_tick: 3101,
        max_points: None,
    };
    let w = rig.store.sample_window(&q).await.unwrap();
    assert_eq!(w.samples, 2971);
    assert_eq!(w.t_s[0], 0.0);
    assert_eq!(w.t_s[2000], 2.03, "the gap shows in the times");
    let values = w.series[0].values.as_ref().unwrap();
    assert_eq!(values[5], run_sample(105, amplitude).limb.q[1] as f32);
    assert_eq!(values[2000], run_sample(2130, amplitude).limb.q[1] as f32);
}

#[tokio::test]
async fn a_protective_stop_names_its_cause_and_a_stopped_run_is_not_complete() {
    let mut rig = rig().await;
    let id = begin(&rig, SessionMode::Run).await;
    let mut samples: Vec<EngineSample> = (0..500).map(|k| run_sample(k, 0.01)).collect();
    rig.input
        .send(RecorderInput::Event(EngineEvent::ProtectiveStop {
            tick: 500,
            cause: StopCause::InteractionForce {
                cuff: 1,
                force_n: 41.5,
            },
        }))
        .await
        .unwrap();
    samples.push(EngineSample {
        tick: 500,
        mode: ModeTag::ProtectiveStop,
        stop_latched: true,
        ..Default::default()
    });
    rig.input
        .send(RecorderInput::Samples(Arc::from(samples)))
        .await
        .unwrap();
    assert_eq!(ended(&mut rig).await, (id, Outcome::ProtectiveStop));
    let session = rig.store.session(id).await.unwrap();
    let cause = session.stop_cause.unwrap();
    assert!(
        cause.contains("force limit") && cause.contains("41.5"),
        "{cause}"
    );

    let id = begin(&rig, SessionMode::Run).await;
    let mut samples: Vec<EngineSample> = (1000..1300).map(|k| run_sample(k, 0.01)).collect();
    samples.push(EngineSample {
        tick: 1300,
        mode: ModeTag::Idle,
        ..Default::default()
    });
    rig.input
        .send(RecorderInput::Samples(Arc::from(samples)))
        .await
        .unwrap();
    assert_eq!(ended(&mut rig).await, (id, Outcome::Stopped));
}

#[tokio::test]
async fn the_audit_log_refuses_edits() {
    let rig = rig().await;
    rig.store
        .audit(rehab_console::store::audit::AuditRecord {
            action: "patient.create",
            ..Default::default()
        })
        .await
        .unwrap();
    let update = sqlx::query("UPDATE audit_log SET action = 'nothing'")
        .execute(rig.store.pool())
        .await;
    assert!(update.unwrap_err().to_string().contains("append-only"));
    let delete = sqlx::query("DELETE FROM audit_log")
        .execute(rig.store.pool())
        .await;
    assert!(delete.is_err());
    let count: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM audit_log")
        .fetch_one(rig.store.pool())
        .await
        .unwrap();
    assert_eq!(count, 1);
}
