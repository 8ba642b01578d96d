//! Debian's Chromium, headless, driven through chromedriver (WebDriver) with fantoccini.

#![allow(dead_code)]

use std::net::{TcpListener, TcpStream};
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fantoccini::elements::Element;
use fantoccini::{Client, ClientBuilder, Locator};
use serde_json::json;

pub const CHROMIUM: &str = "/usr/bin/chromium";
pub const CHROMEDRIVER: &str = "/usr/bin/chromedriver";

/// Whether chromium and chromedriver are installed (`apt-get install chromium
/// chromium-driver`); see `tool_available` for what happens when they are not.
pub fn available() -> bool {
    crate::common::tool_available(
        Command::new(CHROMIUM).arg("--version"),
        "chromium (apt-get install chromium)",
    ) && crate::common::tool_available(
        Command::new(CHROMEDRIVER).arg("--version"),
        "chromedriver (apt-get install chromium-driver)",
    )
}

pub struct Browser {
    pub client: Client,
    driver: Child,
    _profile: tempfile::TempDir,
}

impl Browser {
    /// A fresh browser (its own profile directory) with a laptop-sized window.
    pub async fn start(width: u32, height: u32) -> Self {
        let port = free_port();
        // Its own process group: chromium is chromedriver's child, and a test that panics
        // must not leave browsers running (see Drop).
        let driver = Command::new(CHROMEDRIVER)
            .process_group(0)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("chromedriver starts");
        wait_until_listening(port, Duration::from_secs(20));
        let profile = tempfile::tempdir().unwrap();
        let args = [
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--disable-dev-shm-usage",
        ]
        .iter()
        .map(|a| a.to_string())
        .chain([
            format!("--user-data-dir={}", profile.path().display()),
            format!("--window-size={width},{height}"),
        ])
        .collect::<Vec<_>>();
        let mut caps = serde_json::Map::new();
        caps.insert(
            "goog:chromeOptions".into(),
            json!({"binary": CHROMIUM, "args": args}),
        );
        let client = ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
            .capabilities(caps)
            .connect(&format!("http://127.0.0.1:{port}"))
            .await
            .expect("a WebDriver session with chromium");
        Self {
            client,
            driver,
            _profile: profile,
        }
    }

    pub async fn goto(&self, url: &str) {
        self.client.goto(url).await.unwrap();
    }

    /// The element, once it exists (the console renders after its API calls return).
    pub async fn find(&self, css: &str) -> Element {
        match self
            .client
            .wait()
            .at_most(Duration::from_secs(15))
            .for_element(Locator::Css(css))
            .await
        {
            Ok(el) => el,
            Err(e) => {
                let shot = self.screenshot("failure").await;
                let page = self.client.find(Locator::Css("main")).await.ok();
                let text = match page {
                    Some(main) => main.text().await.unwrap_or_default(),
                    None => String::new(),
                };
                panic!("no element {css}: {e}; page ({}): {text}", shot.display())
            }
        }
    }

    pub async fn click(&self, css: &str) {
        self.find(css)
            .await
            .click()
            .await
            .unwrap_or_else(|e| panic!("click {css}: {e}"));
    }

    pub async fn text(&self, css: &str) -> String {
        self.find(css).await.text().await.unwrap()
    }

    pub async fn attr(&self, css: &str, name: &str) -> Option<String> {
        self.find(css).await.attr(name).await.unwrap()
    }

    pub async fn fill(&self, css: &str, value: &str) {
        let input = self.find(css).await;
        input.clear().await.unwrap();
        input.send_keys(value).await.unwrap();
    }

    /// Polls `probe` (every 100 ms) until it returns `Some`, or panics with `what`.
    pub async fn wait_for<T, F, Fut>(&self, what: &str, timeout: Duration, mut probe: F) -> T
    where
        F: FnMut() -> Fut,
        Fut: std::future::Future<Output = Option<T>>,
    {
        let start = Instant::now();
        let mut interval = tokio::time::interval(Duration::from_millis(100));
        loop {
            interval.tick().await;
            if let Some(v) = probe().await {
                return v;
            }
            assert!(start.elapsed() < timeout, "{what} within {timeout:?}");
        }
    }

    /// Waits until the element's text satisfies `done`; returns the text.
    pub async fn wait_text(
        &self,
        css: &str,
        timeout: Duration,
        done: impl Fn(&str) -> bool,
    ) -> String {
        let client = self.client.clone();
        let mut last = String::new();
        let start = Instant::now();
        let mut interval = tokio::time::interval(Duration::from_millis(100));
        loop {
            interval.tick().await;
            if let Ok(el) = client.find(Locator::Css(css)).await {
                if let Ok(t) = el.text().await {
                    if done(&t) {
                        return t;
                    }
                    last = t;
                }
            }
            assert!(
                start.elapsed() < timeout,
                "{css} never showed the expected text within {timeout:?}; last: {last:?}"
            );
        }
    }

    /// Waits until the device page shows `mode`.
    pub async fn wait_mode(&self, mode: &str, timeout: Duration) {
        let client = self.client.clone();
        let start = Instant::now();
        let mut interval = tokio::time::interval(Duration::from_millis(100));
        let mut last = None;
        loop {
            interval.tick().await;
            if let Ok(el) = client.find(Locator::Css("#device-mode")).await {
                last = el.attr("data-mode").await.ok().flatten();
                if last.as_deref() == Some(mode) {
                    return;
                }
            }
            if start.elapsed() > timeout {
                let shot = self.screenshot("failure").await;
                let notices = match client.find(Locator::Css("#notices")).await {
                    Ok(n) => n.text().await.unwrap_or_default(),
                    Err(_) => String::new(),
                };
                panic!(
                    "the device page never showed mode {mode} within {timeout:?}; last {last:?}; \
                     notices: {notices:?} ({})",
                    shot.display()
                );
            }
        }
    }

    /// Scrolls the element to the top of the window (below the sticky header), for a
    /// screenshot of that part of the page.
    pub async fn scroll_to(&self, css: &str) {
        self.find(css).await;
        self.client
            .execute(
                "const top = arguments[0] === 'top' ? 0 : document.querySelector(arguments[0]).getBoundingClientRect().top + scrollY - 90; scrollTo(0, top);",
                vec![serde_json::Value::String(css.to_owned())],
            )
            .await
            .unwrap();
    }

    /// Saves a PNG of the viewport to `target/screenshots/NAME.png` (or under
    /// `REHAB_SCREENSHOTS`), and returns its path.
    pub async fn screenshot(&self, name: &str) -> PathBuf {
        let dir = std::env::var_os("REHAB_SCREENSHOTS")
            .map(PathBuf::from)
            .unwrap_or_else(|| {
                PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/screenshots")
            });
        std::fs::create_dir_all(&dir).unwrap();
        let png = self.client.screenshot().await.unwrap();
        assert!(png.starts_with(b"\x89PNG"), "a PNG screenshot");
        let path = dir.join(format!("{name}.png"));
        std::fs::write(&path, png).unwrap();
        path
    }

    pub async fn close(self) {
        let _ = self.client.clone().close().await;
    }
}

impl Drop for Browser {
    /// Kills chromedriver with every browser it started (the whole process group).
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .args(["-KILL", "--", &format!("-{}", self.driver.id())])
            .status();
        let _ = self.driver.wait();
    }
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn wait_until_listening(port: u16, timeout: Duration) {
    let start = Instant::now();
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            start.elapsed() < timeout,
            "chromedriver did not listen on {port}"
        );
        std::thread::yield_now();
    }
}
