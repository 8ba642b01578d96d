//! Rerun recordings: a session's `.rrd` from the API and the live file of a running
//! server, read back by rerun-sdk (an independent reader of the format) and compared value
//! for value with the stored samples.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::os::unix::process::CommandExt;
use std::process::Command;
use std::time::Duration;

use common::{new_patient, tool_available, Server};
use serde_json::json;

const CHECKER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/check_rrd.py");

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn session_and_live_recordings_read_back_equal_to_the_stored_samples() {
    if !tool_available(
        Command::new("python3").args(["-c", "import rerun, numpy"]),
        "rerun-sdk for Python: pip install rerun-sdk==0.24.1",
    ) {
        return;
    }
    let live = tempfile::tempdir().unwrap();
    let live_rrd = live.path().join("live.rrd");
    let mut server = Server::start_with(&["--rerun-save", live_rrd.to_str().unwrap()]);
    let admin = server.admin().await;
    let patient = new_patient(&admin, "RR-1").await;
    admin.post_empty("/api/device/claim").await;
    let alive = admin.keep_alive();
    let (status, body) = admin
        .post("/api/device/training", json!({"patient_id": patient}))
        .await;
    assert_eq!(status, 201, "{body}");
    let id = body["session_id"].as_i64().unwrap();
    let session = admin.record_then_stop(id, 1500).await;
    drop(alive);

    let response = admin
        .http
        .get(server.url(&format!("/api/sessions/{id}/recording.rrd")))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 200);
    let rrd = response.bytes().await.unwrap();
    let (status, samples) = admin.get(&format!("/api/sessions/{id}/samples")).await;
    assert_eq!(status, 200);
    assert_eq!(
        samples["t_s"].as_array().unwrap().len() as i64,
        session["sample_count"].as_i64().unwrap()
    );
    let dir = tempfile::tempdir().unwrap();
    let rrd_path = dir.path().join("session.rrd");
    let samples_path = dir.path().join("samples.json");
    std::fs::write(&rrd_path, &rrd).unwrap();
    std::fs::write(&samples_path, samples.to_string()).unwrap();
    let check = Command::new("python3")
        .arg(CHECKER)
        .arg("session")
        .arg(&rrd_path)
        .arg(&samples_path)
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&check.stdout).to_string()
        + &String::from_utf8_lossy(&check.stderr);
    assert!(check.status.success(), "{said}");
    println!("{said}");

    // The live file: everything the server streamed while it ran.
    server.stop();
    assert_live_recording(&live_rrd);
}

/// Live logging over gRPC to Rerun's own receiver (`rerun --save`, the viewer's server
/// without its window), read back from what it received.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_logging_reaches_a_rerun_grpc_server() {
    if !tool_available(
        Command::new("rerun").arg("--version"),
        "the rerun command of rerun-sdk: pip install rerun-sdk==0.24.1",
    ) {
        return;
    }
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let dir = tempfile::tempdir().unwrap();
    let received = dir.path().join("received.rrd");
    // Its own process group: `rerun` is a launcher for the real binary, and both must go.
    let mut receiver = Command::new("rerun")
        .process_group(0)
        .args(["--port", &port.to_string(), "--save"])
        .arg(&received)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // The receiver is up once its port takes connections.
    let start = std::time::Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "rerun did not start"
        );
        std::thread::yield_now();
    }
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let mut server = Server::start_with(&["--rerun-connect", &url]);
    let admin = server.admin().await;
    admin
        .wait_for("/api/device", Duration::from_secs(20), |s| {
            s["engine"]["tick"].as_u64().unwrap() >= 3000
        })
        .await;
    server.stop();
    // Ctrl-C is how rerun is told to finish its file. A receiver started from a shell
    // without job control inherits SIGINT ignored and would never exit: it writes as it
    // receives, so after a bounded wait it is killed and its file read all the same.
    let group = format!("-{}", receiver.id());
    let _ = Command::new("kill").args(["-INT", "--", &group]).status();
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    while receiver.try_wait().unwrap().is_none() {
        if std::time::Instant::now() > deadline {
            let _ = Command::new("kill").args(["-KILL", "--", &group]).status();
            let _ = receiver.wait();
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_live_recording(&received);
}

/// A live recording holds at least 1500 values of the knee's angle, ticks increasing
/// (`check_rrd.py live`).
fn assert_live_recording(path: &std::path::Path) {
    let check = Command::new("python3")
        .arg(CHECKER)
        .args(["live", path.to_str().unwrap(), "limb3/knee/q", "1500"])
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&check.stdout).to_string()
        + &String::from_utf8_lossy(&check.stderr);
    assert!(check.status.success(), "{said}");
    println!("{said}");
}
