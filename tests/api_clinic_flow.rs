//! The whole clinic over HTTP only, on the simulated limb: a patient, calibration,
//! Training, an unloaded Run that becomes the reference, a second Run tracking it, the
//! sessions read back with their metrics and samples, and a CSV export.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::time::Duration;

use common::{error_of, new_patient, Server};
use serde_json::{json, Value};

fn mode(status: &Value) -> &str {
    status["mode"]["mode"].as_str().unwrap_or("")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn train_run_review_and_export_over_http() {
    let server = Server::start();
    let admin = server.admin().await;
    let therapist = server.user(&admin, "tess", "therapist").await;
    let other = server.user(&admin, "otto", "therapist").await;
    let reviewer = server.user(&admin, "rita", "reviewer").await;
    let patient = new_patient(&therapist, "P-100").await;

    // Claim: one holder at a time; others may not command, but may e-stop.
    let (status, body) = therapist.post_empty("/api/device/claim").await;
    assert_eq!(status, 200, "{body}");
    assert_eq!(body["holder"]["username"], "tess");
    let (status, _) = other.post_empty("/api/device/claim").await;
    assert_eq!(status, 409);
    let (status, body) = other.post_empty("/api/device/calibrate").await;
    assert_eq!(status, 403, "{body}");
    let (status, _) = reviewer.post_empty("/api/device/calibrate").await;
    assert_eq!(status, 403);

    // Calibrate: jog the knee a little, set zero, leave calibration.
    let (status, body) = therapist.post_empty("/api/device/calibrate").await;
    assert_eq!(status, 200, "{body}");
    assert_eq!(mode(&body), "calibrate");
    let (status, body) = therapist
        .post(
            "/api/device/jog",
            json!({"joint": 5, "speed_rad_per_s": 0.1}),
        )
        .await;
    assert_eq!((status, error_of(&body).0.as_str()), (422, "joint"));
    let (status, _) = therapist
        .post(
            "/api/device/jog",
            json!({"joint": 1, "speed_rad_per_s": -0.2}),
        )
        .await;
    assert_eq!(status, 204);
    let before = therapist.get("/api/device").await.1["engine"]["tick"]
        .as_u64()
        .unwrap();
    therapist
        .wait_for("/api/device", Duration::from_secs(5), |s| {
            s["engine"]["tick"].as_u64().unwrap() > before + 500
        })
        .await;
    therapist
        .post(
            "/api/device/jog",
            json!({"joint": 1, "speed_rad_per_s": 0.0}),
        )
        .await;
    let (status, body) = therapist.post_empty("/api/device/zero").await;
    assert_eq!(status, 200, "{body}");
    let knee_offset = body["offsets_rad"][1].as_f64().unwrap();
    assert!(knee_offset < -0.02, "jogged knee zero {knee_offset}");
    let (_, profile) = therapist.get("/api/device-profiles/1").await;
    assert_eq!(
        profile["zero_offsets_rad"][1].as_f64().unwrap(),
        knee_offset
    );

    // Training, straight from calibration: the simulated therapist guides the limb.
    let alive = therapist.keep_alive();
    let (status, body) = therapist
        .post("/api/device/training", json!({"patient_id": patient}))
        .await;
    assert_eq!(status, 201, "{body}");
    let training = body["session_id"].as_i64().unwrap();
    // 4 s of training: the gait's period.
    let session = therapist.record_then_stop(training, 4000).await;
    assert_eq!(session["outcome"], "completed");
    assert_eq!(session["mode"], "training");
    let (_, trajectories) = therapist
        .get(&format!("/api/trajectories?source_session_id={training}"))
        .await;
    assert_eq!(trajectories["total"], 1, "{trajectories}");
    let trajectory = &trajectories["items"][0];
    let trajectory_id = trajectory["id"].as_i64().unwrap();
    assert!(!trajectory["has_reference"].as_bool().unwrap());
    let duration = trajectory["duration_s"].as_f64().unwrap();
    assert!((3.9..6.0).contains(&duration), "{duration}");
    // The hand moved the knee through a real swing.
    let (_, full) = therapist
        .get(&format!("/api/trajectories/{trajectory_id}"))
        .await;
    let knee: Vec<f64> = full["angles_rad"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r[1].as_f64().unwrap())
        .collect();
    let swing = knee.iter().cloned().fold(f64::MIN, f64::max)
        - knee.iter().cloned().fold(f64::MAX, f64::min);
    assert!(swing > 0.2, "knee swing {swing} rad");
    let (_, name) = therapist
        .patch(
            &format!("/api/trajectories/{trajectory_id}"),
            json!({"name": "Gait, knee and hip"}),
        )
        .await;
    assert_eq!(name["name"], "Gait, knee and hip");

    // First Run, unloaded: it becomes the reference torque.
    let (status, body) = therapist
        .post(
            "/api/device/run",
            json!({"patient_id": patient, "trajectory_id": trajectory_id}),
        )
        .await;
    assert_eq!(status, 201, "{body}");
    let first_run = body["session_id"].as_i64().unwrap();
    let (status, _) = reviewer.get(&format!("/api/sessions/{first_run}")).await;
    assert_eq!(status, 200);
    let run = therapist
        .wait_for(
            &format!("/api/sessions/{first_run}"),
            Duration::from_secs(30),
            |s| !s["outcome"].is_null(),
        )
        .await;
    assert_eq!(run["outcome"], "completed", "{run}");
    assert_eq!(run["settings"]["record_reference"], true);
    let metrics = &run["metrics"];
    assert_eq!(metrics["device"], "limb3");
    for j in 0..3 {
        let ise = metrics["ise_rad2_s"][j].as_f64().unwrap();
        // Well below the error of standing still at the trajectory's start.
        assert!(ise.is_finite() && ise < 5e-3, "joint {j} ISE {ise}");
    }
    let (status, reference) = therapist
        .get(&format!("/api/trajectories/{trajectory_id}/reference"))
        .await;
    assert_eq!(status, 200, "{reference}");
    let ref_t = reference["time_s"].as_array().unwrap();
    assert!((ref_t.last().unwrap().as_f64().unwrap() - duration).abs() < 0.05);

    // Second Run tracks the reference with PFFC: the torque error is reported.
    let (status, body) = therapist
        .post(
            "/api/device/run",
            json!({"patient_id": patient, "trajectory_id": trajectory_id,
                   "controller": {"kind": "pffc"}, "repetitions": 1}),
        )
        .await;
    assert_eq!(status, 201, "{body}");
    let second_run = body["session_id"].as_i64().unwrap();
    // A start while running is refused with the reason.
    let (status, body) = therapist
        .post("/api/device/training", json!({"patient_id": patient}))
        .await;
    assert_eq!(status, 409, "{body}");
    let run2 = therapist
        .wait_for(
            &format!("/api/sessions/{second_run}"),
            Duration::from_secs(30),
            |s| !s["outcome"].is_null(),
        )
        .await;
    drop(alive);
    assert_eq!(run2["outcome"], "completed");
    assert_eq!(run2["settings"]["tracks_reference"], true);
    let torque_error = run2["metrics"]["peak_torque_error_nm"].as_array().unwrap();
    assert_eq!(torque_error.len(), 3);

    // Samples: the full window and a decimated one agree on the peaks.
    let channels = "limb3/knee/q,limb3/knee/e";
    let (status, full) = reviewer
        .get(&format!(
            "/api/sessions/{first_run}/samples?channels={channels}"
        ))
        .await;
    assert_eq!(status, 200, "{full}");
    let n = full["t_s"].as_array().unwrap().len();
    assert_eq!(n as i64, run["sample_count"].as_i64().unwrap());
    assert_eq!(full["decimated"], false);
    let (_, coarse) = reviewer
        .get(&format!(
            "/api/sessions/{first_run}/samples?channels={channels}&max_points=100"
        ))
        .await;
    assert_eq!(coarse["decimated"], true);
    assert!(coarse["t_s"].as_array().unwrap().len() <= 100);
    for (k, name) in ["limb3/knee/q", "limb3/knee/e"].iter().enumerate() {
        assert_eq!(full["series"][k]["name"], *name);
        let values: Vec<f64> = full["series"][k]["values"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let max_full = values.iter().cloned().fold(f64::MIN, f64::max);
        let min_full = values.iter().cloned().fold(f64::MAX, f64::min);
        let max_env = coarse["series"][k]["max"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .fold(f64::MIN, f64::max);
        let min_env = coarse["series"][k]["min"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .fold(f64::MAX, f64::min);
        assert_eq!(max_full, max_env, "{name}");
        assert_eq!(min_full, min_env, "{name}");
    }
    let (status, body) = reviewer
        .get(&format!("/api/sessions/{first_run}/samples?channels=nope"))
        .await;
    assert_eq!((status, error_of(&body).0.as_str()), (400, "channels"));

    // CSV export: a header of every channel and one row per sample.
    let (status, csv) = reviewer
        .get_text(&format!("/api/sessions/{first_run}/samples.csv"))
        .await;
    assert_eq!(status, 200);
    let mut rows = csv.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    assert_eq!(header[0], "t_s");
    let q_col = header.iter().position(|h| *h == "limb3/knee/q").unwrap();
    let rows: Vec<&str> = rows.collect();
    assert_eq!(rows.len(), n);
    let csv_max = rows
        .iter()
        .map(|r| r.split(',').nth(q_col).unwrap().parse::<f64>().unwrap())
        .fold(f64::MIN, f64::max);
    let json_max = full["series"][0]["values"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .fold(f64::MIN, f64::max);
    assert_eq!(csv_max, json_max);

    // Notes: therapists write, reviewers read.
    let (status, _) = reviewer
        .put(
            &format!("/api/sessions/{first_run}/notes"),
            json!({"notes": "x"}),
        )
        .await;
    assert_eq!(status, 403);
    let (status, body) = therapist
        .put(
            &format!("/api/sessions/{first_run}/notes"),
            json!({"notes": "Unloaded reference run; patient relaxed."}),
        )
        .await;
    assert_eq!(status, 200, "{body}");

    // The patient's sessions, newest first.
    let (_, list) = reviewer
        .get(&format!("/api/sessions?patient_id={patient}"))
        .await;
    let ids: Vec<i64> = list["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["id"].as_i64().unwrap())
        .collect();
    assert_eq!(ids, [second_run, first_run, training]);

    // E-stop by another therapist latches; only the holder resets it.
    let (status, body) = other.post_empty("/api/device/estop").await;
    assert_eq!(status, 200, "{body}");
    assert_eq!(mode(&body), "protective_stop");
    let (status, _) = other.post_empty("/api/device/reset").await;
    assert_eq!(status, 403);
    let (status, body) = therapist.post_empty("/api/device/reset").await;
    assert_eq!(status, 200, "{body}");
    assert_eq!(mode(&body), "idle");

    // The audit log saw it all.
    let (_, audit) = admin.get("/api/audit?action=device.&limit=100").await;
    let actions: Vec<&str> = audit["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["action"].as_str().unwrap())
        .collect();
    for expected in [
        "device.claim",
        "device.calibrate",
        "device.zero",
        "device.start_training",
        "device.stop",
        "device.start_run",
        "device.estop",
        "device.reset_stop",
    ] {
        assert!(
            actions.contains(&expected),
            "{expected} missing from {actions:?}"
        );
    }
    let (status, _) = therapist.post_empty("/api/device/release").await;
    assert_eq!(status, 200);
}
