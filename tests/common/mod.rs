//! A real `rehab-console serve` on a random port with a temporary database, and HTTP
//! clients logged in to it.

#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use serde_json::{json, Value};

pub const ADMIN_PASSWORD: &str = "admin-password-1";

/// Each server runs a 1 kHz engine that spins half a core: on a 2-core machine, one at a
/// time.
static ONE_SERVER: Mutex<()> = Mutex::new(());

pub struct Server {
    child: Option<Child>,
    pub base: String,
    pub dir: tempfile::TempDir,
    _turn: MutexGuard<'static, ()>,
}

impl Server {
    pub fn start() -> Self {
        Self::start_with(&[])
    }

    /// A server with extra `serve` arguments.
    pub fn start_with(extra: &[&str]) -> Self {
        let turn = ONE_SERVER.lock().unwrap_or_else(|e| e.into_inner());
        let dir = tempfile::tempdir().unwrap();
        let (child, base) = spawn(dir.path(), extra);
        Self {
            child: Some(child),
            base,
            dir,
            _turn: turn,
        }
    }

    /// Kills the process without warning (SIGKILL), as a crash or a power cut would.
    pub fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// Stops the server as an operator would (SIGTERM) and waits for it to exit.
    pub fn stop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = Command::new("kill")
                .args(["-TERM", &c.id().to_string()])
                .status();
            let _ = c.wait();
        }
    }

    /// Starts the server again on the same database.
    pub fn restart(&mut self) {
        self.kill();
        let (child, base) = spawn(self.dir.path(), &[]);
        self.child = Some(child);
        self.base = base;
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{}", self.base, path)
    }

    pub fn anonymous(&self) -> Client {
        Client {
            http: reqwest::Client::builder()
                .cookie_store(true)
                .build()
                .unwrap(),
            base: self.base.clone(),
            token: None,
        }
    }

    /// A browser-like client logged in with a cookie.
    pub async fn login(&self, username: &str, password: &str) -> Client {
        let c = self.anonymous();
        let (status, body) = c
            .post(
                "/api/auth/login",
                json!({"username": username, "password": password}),
            )
            .await;
        assert_eq!(status, 200, "login {username}: {body}");
        c
    }

    pub async fn admin(&self) -> Client {
        self.login("admin", ADMIN_PASSWORD).await
    }

    /// Creates a user with `role` and returns a client logged in as them.
    pub async fn user(&self, admin: &Client, username: &str, role: &str) -> Client {
        let password = format!("{username}-password");
        let (status, body) = admin
            .post(
                "/api/users",
                json!({"username": username, "display_name": username, "role": role, "password": password}),
            )
            .await;
        assert_eq!(status, 201, "{body}");
        self.login(username, &password).await
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.kill();
    }
}

fn spawn(dir: &Path, extra: &[&str]) -> (Child, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_rehab-console"))
        .args(["serve", "--bind", "127.0.0.1:0", "--data-dir"])
        .arg(dir)
        .args(extra)
        .env("REHAB_ADMIN_PASSWORD", ADMIN_PASSWORD)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let mut lines = BufReader::new(stdout).lines();
    let base = loop {
        let line = lines
            .next()
            .expect("the server exited before listening")
            .unwrap();
        if let Some(rest) = line.split("listening on ").nth(1) {
            break rest.trim().to_owned();
        }
    };
    // Keep the pipe drained so the server never blocks on a full stdout.
    std::thread::spawn(move || for _ in lines {});
    (child, base)
}

#[derive(Clone)]
pub struct Client {
    pub http: reqwest::Client,
    pub base: String,
    pub token: Option<String>,
}

impl Client {
    pub fn with_token(&self, token: &str) -> Client {
        Client {
            http: reqwest::Client::new(),
            base: self.base.clone(),
            token: Some(token.to_owned()),
        }
    }

    fn req(&self, method: reqwest::Method, path: &str) -> reqwest::RequestBuilder {
        let r = self.http.request(method, format!("{}{}", self.base, path));
        match &self.token {
            Some(t) => r.bearer_auth(t),
            None => r,
        }
    }

    pub async fn send(&self, r: reqwest::RequestBuilder) -> (u16, Value) {
        let response = r.send().await.unwrap();
        let status = response.status().as_u16();
        let text = response.text().await.unwrap();
        let body = if text.is_empty() {
            Value::Null
        } else {
            serde_json::from_str(&text).unwrap_or(Value::String(text))
        };
        (status, body)
    }

    pub async fn get(&self, path: &str) -> (u16, Value) {
        self.send(self.req(reqwest::Method::GET, path)).await
    }

    pub async fn get_text(&self, path: &str) -> (u16, String) {
        let response = self.req(reqwest::Method::GET, path).send().await.unwrap();
        (response.status().as_u16(), response.text().await.unwrap())
    }

    pub async fn post(&self, path: &str, body: Value) -> (u16, Value) {
        self.send(self.req(reqwest::Method::POST, path).json(&body))
            .await
    }

    pub async fn post_empty(&self, path: &str) -> (u16, Value) {
        self.send(self.req(reqwest::Method::POST, path)).await
    }

    pub async fn put(&self, path: &str, body: Value) -> (u16, Value) {
        self.send(self.req(reqwest::Method::PUT, path).json(&body))
            .await
    }

    pub async fn patch(&self, path: &str, body: Value) -> (u16, Value) {
        self.send(self.req(reqwest::Method::PATCH, path).json(&body))
            .await
    }

    pub async fn delete(&self, path: &str) -> (u16, Value) {
        self.send(self.req(reqwest::Method::DELETE, path)).await
    }

    pub async fn post_raw(&self, path: &str, content_type: &str, body: &str) -> (u16, Value) {
        self.send(
            self.req(reqwest::Method::POST, path)
                .header("content-type", content_type)
                .body(body.to_owned()),
        )
        .await
    }

    /// Polls `path` until `done` holds for its body, or panics after `timeout`.
    pub async fn wait_for(
        &self,
        path: &str,
        timeout: Duration,
        done: impl Fn(&Value) -> bool,
    ) -> Value {
        let start = Instant::now();
        let mut interval = tokio::time::interval(Duration::from_millis(50));
        loop {
            interval.tick().await;
            let (status, body) = self.get(path).await;
            if status == 200 && done(&body) {
                return body;
            }
            assert!(
                start.elapsed() < timeout,
                "{path} did not reach the expected state within {timeout:?}: {body}"
            );
        }
    }

    /// Lets session `id` record `samples` ticks, stops the device (asserting the stop was
    /// taken), and returns the session once it has its outcome.
    pub async fn record_then_stop(&self, id: i64, samples: i64) -> Value {
        let path = format!("/api/sessions/{id}");
        self.wait_for(&path, Duration::from_secs(20), |s| {
            s["sample_count"].as_i64().is_some_and(|n| n >= samples)
        })
        .await;
        let (status, body) = self.post_empty("/api/device/stop").await;
        assert_eq!(status, 200, "{body}");
        self.wait_for(&path, Duration::from_secs(5), |s| !s["outcome"].is_null())
            .await
    }

    /// Sends the holder's heartbeat every 100 ms until the returned guard is dropped.
    pub fn keep_alive(&self) -> KeepAlive {
        let client = self.clone();
        let task = tokio::spawn(async move {
            let mut interval = tokio::time::interval(Duration::from_millis(100));
            loop {
                interval.tick().await;
                let _ = client.post_empty("/api/device/heartbeat").await;
            }
        });
        KeepAlive(task)
    }
}

pub struct KeepAlive(tokio::task::JoinHandle<()>);

impl Drop for KeepAlive {
    fn drop(&mut self) {
        self.0.abort();
    }
}

/// The error body's `field` and `code`.
pub fn error_of(body: &Value) -> (String, String) {
    (
        body["error"]["field"].as_str().unwrap_or("").to_owned(),
        body["error"]["code"].as_str().unwrap_or("").to_owned(),
    )
}

pub async fn new_patient(client: &Client, identifier: &str) -> i64 {
    let (status, body) = client
        .post(
            "/api/patients",
            json!({"identifier": identifier, "name": format!("Patient {identifier}"), "body_mass_kg": 70.0}),
        )
        .await;
    assert_eq!(status, 201, "{body}");
    body["id"].as_i64().unwrap()
}

/// Whether an external tool a test needs is here. Without it the test is skipped with a
/// notice, unless `REHAB_REQUIRE_ALL_TOOLS` is set (as `.ci/run` does), where it fails.
pub fn tool_available(check: &mut Command, install_hint: &str) -> bool {
    let ok = check
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        assert!(
            std::env::var_os("REHAB_REQUIRE_ALL_TOOLS").is_none(),
            "missing tool: {install_hint}"
        );
        eprintln!("SKIPPED: this test needs {install_hint}");
    }
    ok
}
