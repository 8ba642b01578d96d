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
    let session = five_seconds_of_support(&admin, id).await;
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

/// Lets the session `id` record 5 s (the support ramps up at 200 N/s and the pattern fades
/// in over 2 s), stops it, and returns it, completed.
async fn five_seconds_of_support(admin: &common::Client, id: i64) -> serde_json::Value {
    let session = admin.record_then_stop(id, 5000).await;
    assert_eq!(session["outcome"], "completed", "{session}");
    session
}

/// The BWS unit's board through the server: a profile naming a missing port is refused and
/// the device stays on the profile it had; on the emulated board (speed-mode drive behind a
/// pseudo-terminal) a support session records the seed's speeds and tracks its pattern.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn body_weight_support_over_the_emulated_bws_board() {
    let server = Server::start();
    let admin = server.admin().await;
    let patient = common::new_patient(&admin, "B-2").await;
    admin.post_empty("/api/device/claim").await;
    let board = |path: &str| {
        // Two processes without real-time priority on a shared VM: the board or the link
        // thread is sometimes descheduled for over 10 ms (a real board's default is 3).
        json!({"name": format!("BWS board at {path}"), "connection": {"kind": "serial_bws",
               "serial": {"path": path, "silent_after_ticks": 40}}})
    };
    let (status, missing) = admin
        .post("/api/device-profiles", board("/dev/no-such-bws-board"))
        .await;
    assert_eq!(status, 201, "{missing}");
    let (status, body) = admin
        .post("/api/device/profile", json!({"profile_id": missing["id"]}))
        .await;
    assert_eq!(
        (status, error_of(&body).0.as_str()),
        (409, "profile_id"),
        "{body}"
    );
    let message = body["error"]["message"].as_str().unwrap_or_default();
    assert!(message.contains("still on Simulated limb robot"), "{body}");
    let (_, device) = admin.get("/api/device").await;
    assert_eq!(
        (device["device"].as_str(), device["profile_id"].as_i64()),
        (Some("limb3"), Some(1)),
        "{device}"
    );

    let dir = tempfile::tempdir().unwrap();
    let port = dir.path().join("bws");
    let mut emulator = std::process::Command::new(env!("CARGO_BIN_EXE_rehab-console"))
        .args([
            "emulate-board",
            "--device",
            "bws",
            "--load-n",
            "150",
            "--seconds",
            "60",
        ])
        .arg("--port")
        .arg(&port)
        .stdin(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // The link appears once the emulator runs (polling a file is the only signal there is).
    let began = std::time::Instant::now();
    while !port.exists() && began.elapsed() < Duration::from_secs(5) {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    // The patient has hung in the braked harness for a while: Table 1's lightly damped
    // spring (zeta 0.06) has stopped bouncing, as it has long before a session in a clinic.
    // (A chair still bouncing at the first tick is a following-error stop, by design.)
    tokio::time::sleep(Duration::from_secs(3)).await;
    let (status, profile) = admin
        .post("/api/device-profiles", board(port.to_str().unwrap()))
        .await;
    assert_eq!(status, 201, "{profile}");
    let (status, body) = admin
        .post("/api/device/profile", json!({"profile_id": profile["id"]}))
        .await;
    assert_eq!(status, 200, "{body}");
    assert_eq!(
        (body["device"].as_str(), body["bws_drive"].as_str()),
        (Some("bws"), Some("speed"))
    );

    let _alive = admin.keep_alive();
    let (status, body) = admin
        .post(
            "/api/device/bws",
            json!({"patient_id": patient, "support": {"unit": "newtons", "force_n": 150},
                   "pattern": {"kind": "healthy_gait"}}),
        )
        .await;
    if status != 201 {
        let (_, device) = admin.get("/api/device").await;
        panic!("{body}; device {}", device["stop_reason"]);
    }
    let id = body["session_id"].as_i64().unwrap();
    let session = five_seconds_of_support(&admin, id).await;
    let t_end = session["sample_count"].as_f64().unwrap() / 1000.0;
    let (status, window) = admin
        .get(&format!(
            "/api/sessions/{id}/samples?channels=bws/support_force,bws/e_p,bws/phi_d_dot,bws/phi_dot,bws/m_z&from_s={}&to_s={}",
            t_end - 1.5,
            t_end - 0.5
        ))
        .await;
    assert_eq!(status, 200, "{window}");
    let column = |i: usize| -> Vec<f64> {
        window["series"][i]["values"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    };
    let (force, error, set_speed, speed, torque) =
        (column(0), column(1), column(2), column(3), column(4));
    assert!(force.len() >= 900, "{}", force.len());
    // The emulated patient's 150 N on the rope, the chair on its pattern to a fraction of a
    // millimetre, the drum following its set speed, and no torque from the PC.
    let mean = force.iter().sum::<f64>() / force.len() as f64;
    assert!((mean - 150.0).abs() < 5.0, "mean rope force {mean} N");
    let peak_e = error.iter().fold(0.0f64, |m, e| m.max(e.abs()));
    assert!(peak_e < 5e-4, "passive error {peak_e} m");
    let peak_speed = set_speed.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(
        peak_speed > 10.0,
        "the drum barely moved: {peak_speed} rad/s"
    );
    // The drive measures its speed a tick or two after the set speed left the PC, and the
    // set speed carries the LVDT's differentiated noise: compare in the mean square.
    let speed_gap = (set_speed
        .iter()
        .zip(&speed)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>()
        / speed.len() as f64)
        .sqrt();
    eprintln!("peak set speed {peak_speed} rad/s, rms gap {speed_gap} rad/s, peak passive error {peak_e} m");
    assert!(
        speed_gap < 0.1 * peak_speed,
        "drum speed off its set speed by {speed_gap} rad/s rms"
    );
    assert!(torque.iter().all(|t| *t == 0.0));
    let _ = emulator.kill();
    let _ = emulator.wait();
}
