//! The therapist console in a real headless Chromium against `rehab-console serve` (random
//! port, temporary database, simulated limb): log in, create a patient (with a refused field
//! shown beside it), calibrate, train, run, watch the live plots change, stop with the key,
//! e-stop and reset with confirmation, review, zoom, compare, export, log out. Screenshots
//! of the main pages land in `target/screenshots/` (the README's come from there).

#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "common/browser.rs"]
mod browser;
mod common;

use std::time::Duration;

use browser::Browser;
use common::{Server, ADMIN_PASSWORD};
use fantoccini::actions::{InputSource, MouseActions, PointerAction, MOUSE_BUTTON_LEFT};
use fantoccini::key::Key;
use fantoccini::Locator;
use serde_json::Value;

const SECONDS_5: Duration = Duration::from_secs(5);
const SECONDS_30: Duration = Duration::from_secs(30);

fn number(text: &str) -> f64 {
    text.trim_end_matches(['°', 'N', ' '])
        .trim()
        .parse()
        .unwrap_or_else(|_| panic!("a number: {text:?}"))
}

/// Types the credentials into the login form and submits it.
async fn submit_login(b: &Browser, username: &str, password: &str) {
    b.fill("input[name=username]", username).await;
    b.fill("input[name=password]", password).await;
    b.click("form.login button[type=submit]").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_therapist_runs_the_whole_workflow_in_the_browser() {
    if !browser::available() {
        return;
    }
    let server = Server::start();
    let api = server.admin().await;
    let b = Browser::start(1400, 1000).await;

    // Log in: a wrong password is answered on the form, not as raw JSON.
    b.goto(&server.url("/")).await;
    submit_login(&b, "admin", "not-the-password").await;
    let error = b
        .wait_text("form.login .form-error", SECONDS_5, |t| !t.is_empty())
        .await;
    assert_eq!(error, "Wrong username or password.");
    b.screenshot("login").await;
    b.fill("input[name=password]", ADMIN_PASSWORD).await;
    b.click("form.login button[type=submit]").await;
    b.wait_text("#who .user", SECONDS_5, |t| t == "Administrator")
        .await;
    assert_eq!(b.text("#who .role").await.to_lowercase(), "admin");

    // A new patient: the refused body mass is reported beside its field.
    b.click("a[href='#/patients/new']").await;
    b.fill("input[name=identifier]", "P-204").await;
    b.fill("input[name=name]", "Anna Nowak").await;
    b.fill("input[name=body_mass_kg]", "900").await;
    b.click("form.form button[type=submit]").await;
    let beside = b
        .wait_text("input[name=body_mass_kg] ~ .field-error", SECONDS_5, |t| {
            !t.is_empty()
        })
        .await;
    assert!(
        beside.contains("400"),
        "the field's own message: {beside:?}"
    );
    assert_eq!(
        b.attr("input[name=body_mass_kg]", "aria-invalid")
            .await
            .as_deref(),
        Some("true")
    );
    b.screenshot("patient-form-error").await;
    b.fill("input[name=body_mass_kg]", "68").await;
    b.fill("input[name=height_m]", "1.71").await;
    b.click("form.form button[type=submit]").await;
    let title = b
        .wait_text("main h1", SECONDS_5, |t| t.contains("P-204"))
        .await;
    assert!(title.contains("Anna Nowak"));
    let url = b.client.current_url().await.unwrap();
    let patient_id: i64 = url
        .fragment()
        .unwrap()
        .rsplit('/')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    let (_, stored) = api.get(&format!("/api/patients/{patient_id}")).await;
    assert_eq!(stored["body_mass_kg"], 68.0);

    // The list searches as one types.
    b.click("a[data-nav=patients]").await;
    b.fill("input[name=q]", "nowak").await;
    b.wait_text("main .list", SECONDS_5, |t| t.contains("P-204"))
        .await;
    b.fill("input[name=q]", "zzz").await;
    b.wait_text("main .list", SECONDS_5, |t| {
        t.contains("No patient matches")
    })
    .await;

    // The device, from the patient's page: claim, calibrate, jog the knee, set zero.
    b.goto(&server.url(&format!("/#/patients/{patient_id}")))
        .await;
    b.click("a.button.primary[href^='#/device']").await;
    b.click("#claim").await;
    b.wait_text("#device-chip", SECONDS_5, |t| t.contains("held by admin"))
        .await;
    b.click("#calibrate").await;
    b.wait_mode("calibrate", SECONDS_5).await;
    let jog = b.find("#jog-knee-minus").await;
    let hold = MouseActions::new("mouse".into())
        .then(PointerAction::MoveToElement {
            element: jog,
            duration: None,
            x: 0.0,
            y: 0.0,
        })
        .then(PointerAction::Down {
            button: MOUSE_BUTTON_LEFT,
        })
        .then(PointerAction::Pause {
            duration: Duration::from_millis(800),
        })
        .then(PointerAction::Up {
            button: MOUSE_BUTTON_LEFT,
        });
    b.client.perform_actions(hold).await.unwrap();
    b.click("#set-zero").await;
    b.wait_text("#zero-result", SECONDS_5, |t| t.starts_with("Zero set"))
        .await;
    let (_, profile) = api.get("/api/device-profiles/1").await;
    let knee_zero = profile["zero_offsets_rad"][1].as_f64().unwrap();
    assert!(
        knee_zero < -0.02,
        "the jogged knee's zero was saved: {knee_zero}"
    );

    // Training: the patient is preselected; the live plots and readouts move.
    assert_eq!(
        b.find("#training-form select[name=patient_id]")
            .await
            .prop("value")
            .await
            .unwrap()
            .as_deref(),
        Some(patient_id.to_string().as_str())
    );
    b.click("#start-training").await;
    b.wait_mode("training", SECONDS_5).await;
    let first = number(&b.text("#readout-angle-knee").await);
    let draws_before: u64 = b
        .attr(".plots", "data-draws")
        .await
        .unwrap_or_default()
        .parse()
        .unwrap_or(0);
    let moved = b
        .wait_for("the knee readout to change", SECONDS_30, || async {
            let now = number(&b.text("#readout-angle-knee").await);
            ((now - first).abs() > 2.0).then_some(now)
        })
        .await;
    // The plots redraw only when new data arrived: their draw count keeps rising.
    b.wait_for(
        "the live plots to redraw with new data",
        SECONDS_30,
        || async {
            let draws: u64 = b.attr(".plots", "data-draws").await?.parse().ok()?;
            (draws > draws_before + 30).then_some(())
        },
    )
    .await;
    eprintln!(
        "knee readout {first:.1} -> {moved:.1} deg; plots at {:?} frames/s",
        b.attr(".plots", "data-fps").await
    );
    let (_, status) = api.get("/api/device").await;
    let training = status["session_id"].as_i64().unwrap();
    api.wait_for(&format!("/api/sessions/{training}"), SECONDS_30, |s| {
        s["sample_count"].as_i64().unwrap() >= 4200
    })
    .await;
    b.scroll_to("main").await;
    b.screenshot("device-training").await;

    // Stop and name the trajectory it recorded.
    b.click("#stop-activity").await;
    b.fill("#name-trajectory input[name=name]", "Gait, left leg")
        .await;
    b.click("#name-trajectory button[type=submit]").await;
    b.wait_for("the trajectory's name", SECONDS_5, || async {
        let (_, list) = api
            .get(&format!("/api/trajectories?source_session_id={training}"))
            .await;
        (list["items"][0]["name"] == "Gait, left leg").then_some(())
    })
    .await;

    // Run it: the first Run records the reference torque and ends on its own.
    b.wait_mode("idle", SECONDS_5).await;
    b.find("#run-form select[name=trajectory_id] option").await;
    b.click("#start-run").await;
    b.wait_mode("run", SECONDS_5).await;
    b.screenshot("device-run").await;
    b.wait_mode("idle", SECONDS_30).await;
    let (_, runs) = api
        .get(&format!("/api/sessions?patient_id={patient_id}&mode=run"))
        .await;
    let reference_run = runs["items"][0].clone();
    assert_eq!(reference_run["outcome"], "completed", "{reference_run}");
    assert_eq!(reference_run["settings"]["record_reference"], true);

    // A second Run, stopped with Esc from the keyboard half-way through.
    b.click("#start-run").await;
    b.wait_mode("run", SECONDS_5).await;
    let (_, status) = api.get("/api/device").await;
    let second_run = status["session_id"].as_i64().unwrap();
    api.wait_for(&format!("/api/sessions/{second_run}"), SECONDS_30, |s| {
        s["sample_count"].as_i64().unwrap() >= 2000
    })
    .await;
    b.find("body")
        .await
        .send_keys(&char::from(Key::Escape).to_string())
        .await
        .unwrap();
    b.wait_mode("idle", SECONDS_5).await;
    let stopped = api
        .wait_for(&format!("/api/sessions/{second_run}"), SECONDS_5, |s| {
            !s["outcome"].is_null()
        })
        .await;
    assert_eq!(stopped["outcome"], "stopped", "{stopped}");

    // E-stop: the banner names the cause; reset asks first (cancel keeps the stop).
    b.click("#estop").await;
    let banner = b
        .wait_text("#alarm", SECONDS_5, |t| t.contains("Protective stop"))
        .await;
    assert!(banner.contains("emergency stop pressed"), "{banner}");
    b.screenshot("protective-stop").await;
    b.click("#reset-stop").await;
    b.click("dialog.confirm button.secondary").await;
    let (_, status) = api.get("/api/device").await;
    assert_eq!(status["mode"]["mode"], "protective_stop");
    b.click("#reset-stop").await;
    b.click("dialog.confirm button.danger").await;
    b.wait_mode("idle", SECONDS_5).await;
    assert!(!b.find("#alarm").await.is_displayed().await.unwrap());

    // Review of the reference Run: metrics, plots over the whole length, zoom, exports.
    let run_id = reference_run["id"].as_i64().unwrap();
    b.goto(&server.url(&format!("/#/sessions/{run_id}"))).await;
    let metrics = b.text("#metrics").await;
    let rms_knee = reference_run["metrics"]["rms_error_rad"][1]
        .as_f64()
        .unwrap()
        .to_degrees();
    assert!(metrics.contains("RMS error (°)"), "{metrics}");
    assert!(
        metrics.contains(
            &format!("{}", (rms_knee * 1000.0).round() / 1000.0)
                .chars()
                .take(4)
                .collect::<String>()
        ),
        "the knee's RMS error ({rms_knee:.3} deg) is in the table: {metrics}"
    );
    let whole = b
        .wait_text("#zoom-note", SECONDS_5, |t| t.starts_with("Whole session"))
        .await;
    assert!(whole.contains("samples"), "{whole}");
    let charts = b
        .client
        .find_all(Locator::Css("#review-plots .chart"))
        .await
        .unwrap();
    assert!(charts.len() >= 4, "{} plots", charts.len());
    let overlay = b.find("#review-plots .chart .u-over").await;
    let (_, _, width, _) = overlay.rectangle().await.unwrap();
    let drag = MouseActions::new("mouse".into())
        .then(PointerAction::MoveToElement {
            element: overlay.clone(),
            duration: None,
            x: -width / 4.0,
            y: 0.0,
        })
        .then(PointerAction::Down {
            button: MOUSE_BUTTON_LEFT,
        })
        .then(PointerAction::MoveToElement {
            element: overlay,
            duration: Some(Duration::from_millis(200)),
            x: 0.0,
            y: 0.0,
        })
        .then(PointerAction::Up {
            button: MOUSE_BUTTON_LEFT,
        });
    b.client.perform_actions(drag).await.unwrap();
    let zoomed = b
        .wait_text("#zoom-note", SECONDS_5, |t| t.contains(" s to "))
        .await;
    let span: Vec<f64> = zoomed
        .split(" s")
        .take(2)
        .map(|p| p.trim_start_matches(" to ").trim().parse().unwrap())
        .collect();
    let duration = reference_run["sample_count"].as_f64().unwrap() / 1000.0;
    assert!(
        span[0] > 0.0 && span[1] < duration && span[1] - span[0] < duration / 2.0,
        "zoomed to a quarter of {duration} s: {zoomed}"
    );
    b.scroll_to("#review-plots").await;
    b.screenshot("review").await;
    let csv_href = b.attr("#export-csv", "href").await.unwrap();
    assert_eq!(csv_href, format!("/api/sessions/{run_id}/samples.csv"));
    let (status, csv) = api.get_text(&csv_href).await;
    assert_eq!(status, 200);
    assert!(
        csv.lines().next().unwrap().contains("limb3/knee/q"),
        "CSV header"
    );
    let rrd_href = b.attr("#export-rrd", "href").await.unwrap();
    let (status, _) = api.get_text(&rrd_href).await;
    assert_eq!(status, 200);

    // The patient's page: the trend over Runs, and two Runs compared.
    b.goto(&server.url(&format!("/#/patients/{patient_id}")))
        .await;
    b.find("#progress .chart").await;
    b.scroll_to("#progress").await;
    b.screenshot("patient-progress").await;
    b.click(&format!("input[data-session='{run_id}']")).await;
    b.click(&format!("input[data-session='{}']", stopped["id"]))
        .await;
    b.click("#compare-picked").await;
    let heading = b
        .wait_text("main h1", SECONDS_5, |t| t.contains("against"))
        .await;
    assert!(heading.contains(&run_id.to_string()), "{heading}");
    let compared = b.text("#metrics").await;
    assert!(
        compared.contains(&format!("Session {run_id}"))
            && compared.contains(&format!("Session {}", stopped["id"]))
    );
    b.scroll_to("#compare-plots").await;
    b.screenshot("compare").await;

    // A session list filtered by outcome.
    b.goto(&server.url("/#/sessions")).await;
    b.find("select[name=outcome]")
        .await
        .select_by_value("stopped")
        .await
        .unwrap();
    b.wait_for("only stopped sessions", SECONDS_5, || async {
        let rows = b
            .client
            .find_all(Locator::Css("table.sessions tbody tr"))
            .await
            .ok()?;
        let text = b.text("table.sessions tbody").await;
        (rows.len() == 1 && text.contains("stopped by the therapist")).then_some(())
    })
    .await;

    // Log out: back to the login form, and the API forgets the cookie.
    b.click("#who button").await;
    b.find("form.login").await;
    let status: Value = b
        .client
        .execute("return fetch('/api/auth/me').then(r => r.status)", vec![])
        .await
        .unwrap();
    assert_eq!(status, 401);
    b.close().await;
}

/// The BWS unit from the console: switch the device's profile, start support at a share of
/// the patient's body weight, see the support force live, pause and resume, stop; and a
/// reviewer sees the device but cannot command it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn body_weight_support_from_the_console() {
    if !browser::available() {
        return;
    }
    let server = Server::start();
    let api = server.admin().await;
    let patient = common::new_patient(&api, "P-BWS").await;
    let (status, body) = api
        .put(
            &format!("/api/patients/{patient}"),
            serde_json::json!({"identifier": "P-BWS", "name": "Bo Weight", "body_mass_kg": 70.0}),
        )
        .await;
    assert_eq!(status, 200, "{body}");
    server.user(&api, "rita", "reviewer").await;
    let b = Browser::start(1400, 1000).await;
    b.goto(&server.url("/")).await;
    submit_login(&b, "admin", ADMIN_PASSWORD).await;
    b.find("#who .user").await;

    b.goto(&server.url(&format!("/#/device?patient={patient}")))
        .await;
    b.click("#claim").await;
    b.find("#profile-choice")
        .await
        .select_by_value("2")
        .await
        .unwrap();
    b.wait_text("#device-chip", SECONDS_5, |t| t.contains("BWS unit"))
        .await;
    // 30 % of 70 kg: 206 N.
    b.fill("#bws-form input[name='support.value']", "30").await;
    b.find("#bws-form select[name='pattern.kind']")
        .await
        .select_by_value("healthy_gait")
        .await
        .unwrap();
    b.click("#start-bws").await;
    b.wait_mode("bws", SECONDS_5).await;
    let expected = 0.30 * 70.0 * 9.81;
    let force = b
        .wait_for(
            "the support force to settle near 30 % body weight",
            SECONDS_30,
            || async {
                let text = b.text("#readout-support-force").await;
                let f = number(&text);
                ((f - expected).abs() < 0.1 * expected).then_some(f)
            },
        )
        .await;
    eprintln!("support force shown {force} N, set {expected:.0} N");
    b.scroll_to("main").await;
    b.screenshot("device-bws").await;
    b.click("#pause").await;
    b.wait_mode("paused", SECONDS_5).await;
    b.click("#resume").await;
    b.wait_mode("bws", SECONDS_5).await;
    b.click("#stop-activity").await;
    b.wait_mode("idle", SECONDS_5).await;
    let (_, sessions) = api
        .get(&format!("/api/sessions?patient_id={patient}&mode=bws"))
        .await;
    let session = &sessions["items"][0];
    let session = api
        .wait_for(
            &format!("/api/sessions/{}", session["id"]),
            SECONDS_5,
            |s| !s["outcome"].is_null(),
        )
        .await;
    assert_eq!(session["outcome"], "completed", "{session}");
    // The share of body weight was resolved to newtons when the session started.
    let set = session["settings"]["support_force_n"].as_f64().unwrap();
    assert!((set - expected).abs() < 1e-9, "{session}");
    let peak = session["metrics"]["peak_support_force_n"].as_f64().unwrap();
    assert!(
        peak > 0.95 * expected && peak < 1.2 * expected,
        "peak support {peak} N"
    );

    // The same unit behind a speed-mode drive, as the hardware is: the panel says so and
    // plots the drum's set and actual speed where the torque was.
    b.find("#profile-choice")
        .await
        .select_by_value("3")
        .await
        .unwrap();
    b.wait_text("#bws-drive", SECONDS_5, |t| t.contains("speed mode"))
        .await;
    b.wait_text(".plots", SECONDS_5, |t| {
        t.contains("Drum speed") && !t.contains("Motor torque")
    })
    .await;
    b.fill("#bws-form input[name='support.value']", "30").await;
    b.click("#start-bws").await;
    b.wait_mode("bws", SECONDS_5).await;
    b.wait_for(
        "the speed-mode unit's support force to settle near 30 % body weight",
        SECONDS_30,
        || async {
            let f = number(&b.text("#readout-support-force").await);
            ((f - expected).abs() < 0.03 * expected).then_some(f)
        },
    )
    .await;
    b.scroll_to(".plots > :nth-child(2)").await;
    b.screenshot("device-bws-speed-mode").await;
    b.scroll_to("main").await;
    b.click("#stop-activity").await;
    b.wait_mode("idle", SECONDS_5).await;

    // A reviewer: the live view, no commands, the stop button disabled.
    b.click("#who button").await;
    submit_login(&b, "rita", "rita-password").await;
    b.wait_text("#who .role", SECONDS_5, |t| {
        t.eq_ignore_ascii_case("reviewer")
    })
    .await;
    b.goto(&server.url("/#/device")).await;
    b.wait_text(".controls", SECONDS_5, |t| t.contains("Reviewers watch"))
        .await;
    assert!(!b.find("#stop").await.is_enabled().await.unwrap());
    assert!(b.client.find(Locator::Css("#claim")).await.is_err());
    b.close().await;
}
