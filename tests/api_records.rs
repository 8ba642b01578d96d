//! Patients, programmes, trajectories and device profiles over HTTP: create, read, list
//! with filters and pages, replace, delete, and validation that names the field.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{error_of, new_patient, Server};
use serde_json::json;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn patients_programmes_trajectories_and_profiles() {
    let server = Server::start();
    let admin = server.admin().await;
    let therapist = server.user(&admin, "tom", "therapist").await;

    // Patients: create, search, page, replace, conflicts and validation.
    for (id, name) in [
        ("A-1", "Anna Berg"),
        ("A-2", "Bert Ahl"),
        ("B-7", "Cleo Dunn"),
    ] {
        let (status, body) = therapist
            .post(
                "/api/patients",
                json!({"identifier": id, "name": name, "birth_year": 1960, "body_mass_kg": 72.5,
                       "height_m": 1.75, "thigh_m": 0.42, "shank_m": 0.4, "foot_m": 0.25,
                       "diagnosis_notes": "post-stroke hemiparesis"}),
            )
            .await;
        assert_eq!(status, 201, "{body}");
    }
    let (_, found) = therapist.get("/api/patients?q=ber").await;
    let names: Vec<&str> = found["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["Anna Berg", "Bert Ahl"]);
    let (_, page) = therapist.get("/api/patients?limit=2&offset=2").await;
    assert_eq!(
        (
            page["total"].as_i64(),
            page["items"].as_array().unwrap().len()
        ),
        (Some(3), 1)
    );
    let (_, literal) = therapist.get("/api/patients?q=%25").await;
    assert_eq!(literal["total"], 0, "a % is searched for, not a wildcard");
    let (status, body) = therapist
        .post(
            "/api/patients",
            json!({"identifier": "A-1", "name": "Again"}),
        )
        .await;
    assert_eq!((status, error_of(&body).0.as_str()), (409, "identifier"));
    for (patch, field) in [
        (json!({"identifier": " ", "name": "x"}), "identifier"),
        (
            json!({"identifier": "Z", "name": "x", "body_mass_kg": -3}),
            "body_mass_kg",
        ),
        (
            json!({"identifier": "Z", "name": "x", "birth_year": 1800}),
            "birth_year",
        ),
        (
            json!({"identifier": "Z", "name": "x", "colour": "red"}),
            "colour",
        ),
        (json!({"identifier": "Z"}), "name"),
        (
            json!({"identifier": "Z", "name": "x", "limits": {"joint_min_rad": [0, 0], "joint_max_rad": [1, 1, 1],
                   "interaction_force_max_n": 30, "bws_support_force_max_n": 300}}),
            "limits.joint_min_rad",
        ),
    ] {
        let (status, body) = therapist.post("/api/patients", patch).await;
        assert_eq!(status, 422, "{body}");
        assert_eq!(error_of(&body).0, field, "{body}");
    }
    let anna = found["items"][0]["id"].as_i64().unwrap();
    let limits = json!({"joint_min_rad": [-0.5, -1.2, -0.3], "joint_max_rad": [0.6, 0.1, 0.3],
                        "interaction_force_max_n": 25.0, "bws_support_force_max_n": 250.0});
    let (status, body) = therapist
        .put(
            &format!("/api/patients/{anna}"),
            json!({"identifier": "A-1", "name": "Anna Berg", "body_mass_kg": 70.0, "limits": limits}),
        )
        .await;
    assert_eq!(status, 200, "{body}");
    assert_eq!(body["limits"]["joint_max_rad"][0], 0.6);
    assert_eq!(body["body_mass_kg"], 70.0);
    let (status, _) = therapist.get("/api/patients/999").await;
    assert_eq!(status, 404);

    // Programmes.
    let (status, body) = therapist
        .post(
            "/api/programmes",
            json!({"patient_id": anna, "name": "Knee flexion",
                   "settings": {"device": "limb3", "joints": [false, true, false],
                                "controller": {"kind": "pffc", "k1": 0.8}, "repetitions": 5, "speed": 0.8}}),
        )
        .await;
    assert_eq!(status, 201, "{body}");
    let programme = body["id"].as_i64().unwrap();
    assert_eq!(body["settings"]["controller"]["k1"], 0.8);
    for (settings, field) in [
        (
            json!({"device": "limb3", "joints": [false, false, false], "controller": {"kind": "pid"}, "repetitions": 1, "speed": 1.0}),
            "settings.joints",
        ),
        (
            json!({"device": "limb3", "joints": [true, true, true], "controller": {"kind": "pid", "kp": [-1, 1, 1]}, "repetitions": 1, "speed": 1.0}),
            "settings.controller.kp[0]",
        ),
        (
            json!({"device": "limb3", "joints": [true, true, true], "controller": {"kind": "pid"}, "repetitions": 1, "speed": 9.0}),
            "settings.speed",
        ),
        (
            json!({"device": "bws", "support": {"unit": "percent_body_weight", "percent": 90}, "pattern": {"kind": "healthy_gait"}, "controller": "pd_compensated"}),
            "settings.support.percent",
        ),
        (
            json!({"device": "bws", "support": {"unit": "newtons", "force_n": 300}, "pattern": {"kind": "moonwalk"}, "controller": "pd"}),
            "settings",
        ),
    ] {
        let (status, body) = therapist
            .post(
                "/api/programmes",
                json!({"patient_id": anna, "name": "x", "settings": settings}),
            )
            .await;
        assert_eq!(status, 422, "{body}");
        assert!(error_of(&body).0.starts_with(field), "{field}: {body}");
    }
    let (status, body) = therapist
        .post(
            "/api/programmes",
            json!({"patient_id": 12345, "name": "x", "settings": {"device": "bws",
                   "support": {"unit": "newtons", "force_n": 300}, "pattern": {"kind": "hold"}, "controller": "pd"}}),
        )
        .await;
    assert_eq!((status, error_of(&body).0.as_str()), (422, "patient_id"));
    let (_, listed) = therapist
        .get(&format!("/api/programmes?patient_id={anna}&device=limb3"))
        .await;
    assert_eq!(listed["total"], 1);

    // Trajectories: JSON and CSV, validated against Anna's ranges.
    let times: Vec<f64> = (0..=100).map(|k| f64::from(k) * 0.02).collect();
    let angles: Vec<[f64; 3]> = times
        .iter()
        .map(|t| [0.3 * (std::f64::consts::PI * t).sin(), -0.5, 0.1])
        .collect();
    let (status, body) = therapist
        .post(
            "/api/trajectories",
            json!({"patient_id": anna, "programme_id": programme, "name": "Hip swing",
                   "time_s": times, "angles_rad": angles}),
        )
        .await;
    assert_eq!(status, 201, "{body}");
    let traj = body["id"].as_i64().unwrap();
    assert_eq!(body["points"], 101);
    assert!((body["duration_s"].as_f64().unwrap() - 2.0).abs() < 1e-9);
    let mut backwards = times.clone();
    backwards[40] = backwards[39];
    let (status, body) = therapist
        .post(
            "/api/trajectories",
            json!({"patient_id": anna, "name": "bad", "time_s": backwards, "angles_rad": angles}),
        )
        .await;
    assert_eq!(
        (status, error_of(&body).0.as_str()),
        (422, "time_s[40]"),
        "{body}"
    );
    let mut wide = angles.clone();
    wide[7][0] = 1.0; // Anna's hip stops at 0.6 rad.
    let (status, body) = therapist
        .post(
            "/api/trajectories",
            json!({"patient_id": anna, "name": "bad", "time_s": times, "angles_rad": wide}),
        )
        .await;
    assert_eq!(
        (status, error_of(&body).0.as_str()),
        (422, "angles_rad[7][0]"),
        "{body}"
    );
    let (status, csv) = therapist
        .get_text(&format!("/api/trajectories/{traj}?format=csv"))
        .await;
    assert_eq!(status, 200);
    assert!(csv.starts_with("t_s,hip_rad,knee_rad,ankle_rad\n"), "{csv}");
    assert_eq!(csv.lines().count(), 102);
    let (status, body) = therapist
        .post_raw(
            &format!("/api/trajectories/csv?patient_id={anna}&name=Round%20trip"),
            "text/csv",
            &csv,
        )
        .await;
    assert_eq!(status, 201, "{body}");
    let (_, back) = therapist
        .get(&format!("/api/trajectories/{}", body["id"]))
        .await;
    let (_, original) = therapist.get(&format!("/api/trajectories/{traj}")).await;
    assert_eq!(back["angles_rad"], original["angles_rad"]);
    assert_eq!(back["time_s"], original["time_s"]);
    let (status, body) = therapist
        .post_raw(
            &format!("/api/trajectories/csv?patient_id={anna}&name=x"),
            "text/csv",
            "t_s,hip_rad,knee_rad,ankle_rad\n0,0,0,0\n0.1,zero,0,0\n",
        )
        .await;
    assert_eq!(status, 422, "{body}");
    assert_eq!(error_of(&body).0, "csv line 3, hip_rad");
    let (_, listed) = therapist
        .get(&format!("/api/trajectories?patient_id={anna}"))
        .await;
    assert_eq!(listed["total"], 2);

    // Device profiles: admins only, and the running one cannot change under the engine.
    let (status, body) = admin
        .post(
            "/api/device-profiles",
            json!({"name": "Ward 3 board", "connection": {"kind": "serial_limb3",
                   "serial": {"path": "/dev/ttyACM0", "baud": 921600}}}),
        )
        .await;
    assert_eq!(status, 201, "{body}");
    assert_eq!(body["device"], "limb3");
    // Device gains default to the engine's and are validated like a programme's.
    assert_eq!(body["gains"]["hold_kp"][0], 150.0);
    // The BWS unit's board: its speed-mode gains are its own, not Table 2's.
    let (status, body) = admin
        .post(
            "/api/device-profiles",
            json!({"name": "BWS board", "connection": {"kind": "serial_bws",
                   "serial": {"path": "/dev/ttyUSB0", "calibration": {"lvdt_m_per_count": 2e-6}}}}),
        )
        .await;
    assert_eq!(status, 201, "{body}");
    assert_eq!(body["device"], "bws");
    assert_eq!(body["gains"]["bws"]["lambda_p"], 6200.0);
    assert_eq!(body["gains"]["bws_speed"]["lambda_p"], 60.0);
    let calibration = &body["connection"]["serial"]["calibration"];
    assert_eq!(calibration["lvdt_m_per_count"], 2e-6);
    assert_eq!(calibration["motor_counts_per_rev"], 131072.0);
    let (status, body) = admin
        .post(
            "/api/device-profiles",
            json!({"name": "BWS board", "connection": {"kind": "serial_bws",
                   "serial": {"path": " "}}}),
        )
        .await;
    assert_eq!(
        (status, error_of(&body).0.as_str()),
        (422, "connection.serial.path"),
        "{body}"
    );
    let (status, body) = admin
        .post(
            "/api/device-profiles",
            json!({"name": "BWS board", "connection": {"kind": "serial_bws",
                   "serial": {"path": "/dev/ttyUSB0", "calibration": {"motor_counts_per_rev": 0}}}}),
        )
        .await;
    assert_eq!(
        (status, error_of(&body).0.as_str()),
        (422, "connection.serial.calibration.motor_counts_per_rev"),
        "{body}"
    );
    let (status, body) = admin
        .post(
            "/api/device-profiles",
            json!({"name": "bad speed gains", "connection": {"kind": "sim_bws", "sim": {}},
                   "gains": {"bws_speed": {"lambda_a": -30.0}}}),
        )
        .await;
    assert_eq!(
        (status, error_of(&body).0.as_str()),
        (422, "gains.bws_speed.lambda_a"),
        "{body}"
    );
    let (status, body) = admin
        .post(
            "/api/device-profiles",
            json!({"name": "bad gains", "connection": {"kind": "sim_bws", "sim": {}},
                   "gains": {"hold_kp": [-1.0, 60.0, 10.0]}}),
        )
        .await;
    assert_eq!(
        (status, error_of(&body).0.as_str()),
        (422, "gains.hold_kp[0]"),
        "{body}"
    );
    let (status, body) = admin
        .put(
            "/api/device-profiles/1",
            json!({"name": "renamed", "connection": {"kind": "sim_bws", "sim": {}}}),
        )
        .await;
    assert_eq!(status, 409, "{body}");
    let (status, body) = admin
        .post(
            "/api/device-profiles",
            json!({"name": "x", "connection": {"kind": "warp_drive"}}),
        )
        .await;
    assert_eq!(
        (status, error_of(&body).0.as_str()),
        (422, "connection.kind"),
        "{body}"
    );

    // Live Rerun logging: admins point it at a viewer's proxy, or turn it off.
    let (status, body) = admin
        .put(
            "/api/live/rerun",
            json!({"connect": "http://example.invalid"}),
        )
        .await;
    assert_eq!(
        (status, error_of(&body).0.as_str()),
        (422, "connect"),
        "{body}"
    );
    let viewer = "rerun+http://127.0.0.1:9/proxy";
    let (status, _) = therapist
        .put("/api/live/rerun", json!({"connect": viewer}))
        .await;
    assert_eq!(status, 403);
    let (status, _) = admin
        .put("/api/live/rerun", json!({"connect": viewer}))
        .await;
    assert_eq!(status, 200);
    assert_eq!(therapist.get("/api/live/rerun").await.1["connect"], viewer);
    let (status, _) = admin.put("/api/live/rerun", json!({"connect": null})).await;
    assert_eq!(status, 200);
    assert!(therapist.get("/api/live/rerun").await.1["connect"].is_null());

    // Deleting a patient takes their programmes and trajectories with them (admin only).
    let (status, _) = therapist.delete(&format!("/api/patients/{anna}")).await;
    assert_eq!(status, 403);
    let (status, _) = admin.delete(&format!("/api/patients/{anna}")).await;
    assert_eq!(status, 204);
    let (status, _) = therapist.get(&format!("/api/trajectories/{traj}")).await;
    assert_eq!(status, 404);
    let (status, _) = therapist.get(&format!("/api/programmes/{programme}")).await;
    assert_eq!(status, 404);
    let other = new_patient(&therapist, "C-9").await;
    assert!(other > anna);
}
