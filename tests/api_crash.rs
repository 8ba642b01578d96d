//! A crash while a session records: the server is killed (SIGKILL), restarted on the same
//! database, and the session is closed as interrupted with all but at most the last second
//! of its samples.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::time::{Duration, SystemTime, UNIX_EPOCH};

use common::{new_patient, Server};
use serde_json::json;

fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_millis() as i64
}

fn parse_ms(rfc3339: &str) -> i64 {
    let t = time::OffsetDateTime::parse(rfc3339, &time::format_description::well_known::Rfc3339)
        .unwrap();
    (t.unix_timestamp_nanos() / 1_000_000) as i64
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_server_leaves_an_interrupted_session_missing_at_most_a_second() {
    let mut server = Server::start();
    let admin = server.admin().await;
    let patient = new_patient(&admin, "P-CRASH").await;
    admin.post_empty("/api/device/claim").await;
    let alive = admin.keep_alive();
    let (status, body) = admin
        .post("/api/device/training", json!({"patient_id": patient}))
        .await;
    assert_eq!(status, 201, "{body}");
    let id = body["session_id"].as_i64().unwrap();
    let path = format!("/api/sessions/{id}");
    let session = admin
        .wait_for(&path, Duration::from_secs(20), |s| {
            s["sample_count"].as_i64().unwrap() >= 3000
        })
        .await;
    let started = parse_ms(session["started_at"].as_str().unwrap());
    drop(alive);
    server.kill();
    let killed_at = now_ms();
    server.restart();

    let admin = server.admin().await;
    let (status, session) = admin.get(&path).await;
    assert_eq!(status, 200);
    assert_eq!(session["outcome"], "interrupted", "{session}");
    let stored_s = session["sample_count"].as_f64().unwrap() / 1000.0;
    let ran_s = (killed_at - started) as f64 / 1000.0;
    // The session row is written a few ms before the engine starts Training; allow that.
    let missing = ran_s - stored_s;
    println!("ran {ran_s:.3} s before the kill, {stored_s:.3} s stored: {missing:.3} s lost");
    assert!(
        missing <= 1.0 + 0.05,
        "ran {ran_s:.3} s, stored {stored_s:.3} s: {missing:.3} s lost"
    );
    assert!(missing >= 0.0, "stored more than ran: {missing}");
    // What was saved reads back whole.
    let (status, window) = admin
        .get(&format!("{path}/samples?channels=limb3/hip/q"))
        .await;
    assert_eq!(status, 200, "{window}");
    assert_eq!(
        window["t_s"].as_array().unwrap().len() as i64,
        session["sample_count"].as_i64().unwrap()
    );
    // The device is usable again.
    let (_, device) = admin.get("/api/device").await;
    assert_eq!(device["mode"]["mode"], "idle");
    assert!(device["session_id"].is_null());
}
