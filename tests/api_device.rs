//! The device over HTTP beyond the clinic flow: a patient's own joint range stops a
//! Training that leaves it, and body-weight support on the simulated BWS unit after a
//! profile switch, at a share of the patient's weight.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::time::Duration;

use common::{error_of, Server};
use serde_json::json;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_patients_joint_range_is_enforced_by_the_supervisor() {
    let server = Server::start();
    let admin = server.admin().await;
    // The simulated therapist's gait bends the knee to about -0.6 rad; this patient's knee
    // may not go past -0.15 rad.
    let (status, body) = admin
        .post(
            "/api/patients",
            json!({"identifier": "K-1", "name": "Stiff Knee",
                   "limits": {"joint_min_rad": [-1.4, -0.15, -1.0], "joint_max_rad": [1.4, 0.3, 1.0],
                              "interaction_force_max_n": 40.0, "bws_support_force_max_n": 300.0}}),
        )
        .await;
    assert_eq!(status, 201, "{body}");
    let patient = body["id"].as_i64().unwrap();
    admin.post_empty("/api/device/claim").await;
    let _alive = admin.keep_alive();
    let (status, body) = admin
        .post("/api/device/training", json!({"patient_id": patient}))
        .await;
    assert_eq!(status, 201, "{body}");
    let id = body["session_id"].as_i64().unwrap();
    let session = admin
        .wait_for(
            &format!("/api/sessions/{id}"),
            Duration::from_secs(20),
            |s| !s["outcome"].is_null(),
        )
        .await;
    assert_eq!(session["outcome"], "protective_stop", "{session}");
    let cause = session["stop_cause"].as_str().unwrap();
    assert!(
        cause.contains("joint_limit") && cause.contains("\"joint\":1"),
        "{cause}"
    );
    let (_, device) = admin.get("/api/device").await;
    assert_eq!(device["mode"]["mode"], "protective_stop");
    assert_eq!(device["mode"]["cause"]["kind"], "joint_limit");
    // Starting again needs the reset first.
    let (status, body) = admin
        .post("/api/device/training", json!({"patient_id": patient}))
        .await;
    assert_eq!(status, 409, "{body}");
    let (status, _) = admin.post_empty("/api/device/reset").await;
    assert_eq!(status, 200);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn body_weight_support_at_a_share_of_the_patients_weight() {
    let server = Server::start();
    let admin = server.admin().await;
    let (_, body) = admin
        .post(
            "/api/patients",
            json!({"identifier": "B-1", "name": "Bea", "body_mass_kg": 70.0}),
        )
        .await;
    let patient = body["id"].as_i64().unwrap();
    let (_, nobody) = admin
        .post(
            "/api/patients",
            json!({"identifier": "B-2", "name": "No Mass"}),
        )
        .await;
    admin.post_empty("/api/device/claim").await;
    // The limb robot cannot give body-weight support.
    let (status, _) = admin
        .post(
            "/api/device/bws",
            json!({"patient_id": patient, "support": {"unit": "newtons", "force_n": 200}}),
        )
        .await;
    assert_eq!(status, 409);
    let (status, body) = admin
        .post("/api/device/profile", json!({"profile_id": 2}))
        .await;
    assert_eq!(status, 200, "{body}");
    assert_eq!(body["device"], "bws");
    let (status, body) = admin
        .post(
            "/api/device/bws",
            json!({"patient_id": nobody["id"], "support": {"unit": "percent_body_weight", "percent": 30}}),
        )
        .await;
    assert_eq!(
        (status, error_of(&body).0.as_str()),
        (422, "support.percent")
    );

    let _alive = admin.keep_alive();
    let (status, body) = admin
        .post(
            "/api/device/bws",
            json!({"patient_id": patient, "support": {"unit": "percent_body_weight", "percent": 30},
                   "pattern": {"kind": "healthy_gait"}}),
        )
        .await;
    assert_eq!(status, 201, "{body}");
    let id = body["session_id"].as_i64().unwrap();
    // The support ramps up at 200 N/s and the pattern fades in over 2 s: 5 s in all.
    admin
        .wait_for(
            &format!("/api/sessions/{id}"),
            Duration::from_secs(20),
            |s| s["sample_count"].as_i64().unwrap() >= 5000,
        )
        .await;
    admin.post_empty("/api/device/stop").await;
    let session = admin
        .wait_for(
            &format!("/api/sessions/{id}"),
            Duration::from_secs(5),
            |s| !s["outcome"].is_null(),
        )
        .await;
    assert_eq!(session["outcome"], "completed", "{session}");
    // g = 9.81 m/s^2 throughout, as in the seeds.
    let target = 30.0 / 100.0 * 70.0 * 9.81;
    let support = session["settings"]["support_force_n"].as_f64().unwrap();
    assert!((support - target).abs() < 1e-6, "{support} N vs {target} N");
    let m = &session["metrics"];
    assert_eq!(m["device"], "bws");
    // The last second's support, from the stored samples, sits on the target.
    let t_end = session["sample_count"].as_f64().unwrap() / 1000.0;
    let (_, window) = admin
        .get(&format!(
            "/api/sessions/{id}/samples?channels=bws/support_force,bws/e_p&from_s={}&to_s={}",
            t_end - 1.5,
            t_end - 0.5
        ))
        .await;
    let force: Vec<f64> = window["series"][0]["values"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(force.len() >= 990, "{}", force.len());
    let mean = force.iter().sum::<f64>() / force.len() as f64;
    assert!(
        (mean - target).abs() < 0.02 * target,
        "mean support {mean} N vs {target} N"
    );
    // Passive tracking in micrometres, as in the experiments.
    let peak_e: f64 = window["series"][1]["values"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap().abs())
        .fold(0.0, f64::max);
    assert!(peak_e < 1e-4, "passive error {peak_e} m");
}
