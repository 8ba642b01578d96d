//! The live WebSocket against the real server: authentication, subscriptions, frames that
//! carry every tick, envelopes that keep the peaks, a slow client that loses frames while a
//! fast one gets everything, events, and commands with the REST API's role checks.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::time::Duration;

use common::{Client, Server};
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;

type Socket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn token_of(client: &Client) -> String {
    let (status, body) = client
        .post("/api/auth/tokens", json!({"name": "ws test"}))
        .await;
    assert_eq!(status, 201, "{body}");
    body["secret"].as_str().unwrap().to_owned()
}

fn request(
    server: &Server,
    token: Option<&str>,
) -> tokio_tungstenite::tungstenite::handshake::client::Request {
    let url = server.base.replace("http://", "ws://") + "/api/ws";
    let mut request = url.into_client_request().unwrap();
    if let Some(t) = token {
        request
            .headers_mut()
            .insert("authorization", format!("Bearer {t}").parse().unwrap());
    }
    request
}

async fn connect(server: &Server, token: &str) -> Socket {
    let (mut socket, _) = tokio_tungstenite::connect_async(request(server, Some(token)))
        .await
        .unwrap();
    let hello = next_json(&mut socket).await;
    assert_eq!(hello["type"], "hello", "{hello}");
    socket
}

async fn send(socket: &mut Socket, value: Value) {
    socket
        .send(Message::Text(value.to_string().into()))
        .await
        .unwrap();
}

/// The next text message, as JSON.
async fn next_json(socket: &mut Socket) -> Value {
    loop {
        let m = tokio::time::timeout(Duration::from_secs(10), socket.next())
            .await
            .expect("a message within 10 s")
            .expect("the socket is open")
            .unwrap();
        if let Message::Text(t) = m {
            return serde_json::from_str(&t).unwrap();
        }
    }
}

/// The next message of `kind`.
async fn next_of(socket: &mut Socket, kind: &str) -> Value {
    loop {
        let v = next_json(socket).await;
        if v["type"] == kind {
            return v;
        }
    }
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn frames_envelopes_slow_clients_events_and_commands() {
    let server = Server::start();
    let admin = server.admin().await;
    let therapist = server.user(&admin, "tina", "therapist").await;
    let reviewer = server.user(&admin, "rex", "reviewer").await;

    // No credentials, no socket.
    let refused = tokio_tungstenite::connect_async(request(&server, None)).await;
    let Err(tokio_tungstenite::tungstenite::Error::Http(response)) = refused else {
        panic!("expected an HTTP refusal")
    };
    assert_eq!(response.status(), 401);

    let therapist_token = token_of(&therapist).await;
    let reviewer_token = token_of(&reviewer).await;

    // Bad subscriptions are answered with the field at fault.
    let mut fast = connect(&server, &reviewer_token).await;
    send(
        &mut fast,
        json!({"type": "subscribe", "channels": ["limb3/elbow/q"]}),
    )
    .await;
    let e = next_of(&mut fast, "error").await;
    assert_eq!(e["field"], "channels");
    send(&mut fast, json!({"type": "subscribe", "rate_hz": 5000})).await;
    assert_eq!(next_of(&mut fast, "error").await["field"], "rate_hz");

    // A full-rate client and a decimating one, side by side, while the limb trains.
    let patient = common::new_patient(&therapist, "W-1").await;
    therapist.post_empty("/api/device/claim").await;
    let _alive = therapist.keep_alive();
    let (status, _) = therapist
        .post("/api/device/training", json!({"patient_id": patient}))
        .await;
    assert_eq!(status, 201);
    let channels = ["limb3/knee/q", "limb3/knee/cuff_force"];
    send(
        &mut fast,
        json!({"type": "subscribe", "channels": channels, "rate_hz": 60}),
    )
    .await;
    assert_eq!(next_of(&mut fast, "subscribed").await["rate_hz"], 60.0);
    let mut coarse = connect(&server, &reviewer_token).await;
    send(
        &mut coarse,
        json!({"type": "subscribe", "channels": channels, "rate_hz": 4, "max_points": 8}),
    )
    .await;
    next_of(&mut coarse, "subscribed").await;

    // A stalled client: a tiny receive window, subscribed to everything at 240 frames/s,
    // and it reads nothing for a while.
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(2048).unwrap();
    let addr: std::net::SocketAddr = server.base.trim_start_matches("http://").parse().unwrap();
    let stream = socket.connect(addr).await.unwrap();
    let (mut slow, _) =
        tokio_tungstenite::client_async(request(&server, Some(&reviewer_token)), stream)
            .await
            .unwrap();
    slow.send(Message::Text(
        json!({"type": "subscribe", "rate_hz": 240})
            .to_string()
            .into(),
    ))
    .await
    .unwrap();

    // Three seconds of frames on the fast client: every tick, in order, none lost.
    let mut fast_ticks: Vec<(u64, f64, f64)> = Vec::new();
    let mut frames = 0;
    let mut last_tick = None;
    while fast_ticks.len() < 3000 {
        let f = next_of(&mut fast, "frame").await;
        frames += 1;
        let first = f["first_tick"].as_u64().unwrap();
        if let Some(last) = last_tick {
            assert_eq!(
                first,
                last + 1,
                "frames must follow each other tick by tick"
            );
        }
        assert_eq!(f["lost_ticks"], 0);
        assert_eq!(f["dropped_frames"], 0);
        last_tick = Some(f["last_tick"].as_u64().unwrap());
        let q = floats(&f["series"]["limb3/knee/q"]);
        let force = floats(&f["series"]["limb3/knee/cuff_force"]);
        assert_eq!(q.len() as u64, f["count"].as_u64().unwrap());
        for (k, (q, force)) in q.iter().zip(&force).enumerate() {
            fast_ticks.push((first + k as u64, *q, *force));
        }
    }
    assert!(
        (130..=250).contains(&frames),
        "{frames} frames for 3000 ticks at 60 Hz"
    );
    // The limb moves: its angle changes between frames.
    let swing = fast_ticks.iter().map(|t| t.1).fold(f64::MIN, f64::max)
        - fast_ticks.iter().map(|t| t.1).fold(f64::MAX, f64::min);
    assert!(swing > 1e-3, "knee moved {swing} rad");

    // The decimated client's envelopes hold the full-rate extremes of the same ticks.
    let fast_last = fast_ticks.last().unwrap().0;
    let mut checked = 0;
    loop {
        let f = next_of(&mut coarse, "frame").await;
        if f["first_tick"].as_u64().unwrap() > fast_last {
            break;
        }
        if f["count"].as_u64().unwrap() <= 8 {
            // The first frame after subscribing may be short enough to send whole.
            assert_eq!(f["decimated"], false);
            continue;
        }
        assert_eq!(f["decimated"], true);
        let (first, last) = (
            f["first_tick"].as_u64().unwrap(),
            f["last_tick"].as_u64().unwrap(),
        );
        let in_range: Vec<&(u64, f64, f64)> = fast_ticks
            .iter()
            .filter(|t| t.0 >= first && t.0 <= last)
            .collect();
        if in_range.len() as u64 != last - first + 1 {
            continue; // outside what the fast client collected
        }
        assert!(floats(&f["t_s"]).len() <= 8);
        let full_max = in_range.iter().map(|t| t.2 as f32).fold(f32::MIN, f32::max);
        let env_max = floats(&f["max"]["limb3/knee/cuff_force"])
            .into_iter()
            .fold(f64::MIN, f64::max) as f32;
        assert_eq!(full_max, env_max);
        let full_min = in_range.iter().map(|t| t.1 as f32).fold(f32::MAX, f32::min);
        let env_min = floats(&f["min"]["limb3/knee/q"])
            .into_iter()
            .fold(f64::MAX, f64::min) as f32;
        assert_eq!(full_min, env_min);
        checked += 1;
    }
    assert!(checked >= 2, "{checked} decimated frames compared");

    // The slow client now reads: it was told what it lost, or it was cut off for being
    // stuck; the fast one lost nothing meanwhile (checked above, over the same seconds).
    let mut told = false;
    let reading = std::time::Instant::now();
    while let Ok(Some(message)) = tokio::time::timeout(Duration::from_secs(10), slow.next()).await {
        assert!(
            reading.elapsed() < Duration::from_secs(20),
            "the slow client was never told"
        );
        match message {
            Ok(Message::Text(t)) => {
                let v: Value = serde_json::from_str(&t).unwrap();
                if v["type"] == "frame"
                    && (v["dropped_frames"].as_u64().unwrap() > 0
                        || v["lost_ticks"].as_u64().unwrap() > 0)
                {
                    println!(
                        "slow client told: {} frames dropped, {} ticks lost",
                        v["dropped_frames"], v["lost_ticks"]
                    );
                    told = true;
                    break;
                }
            }
            Ok(Message::Close(_)) | Err(_) => {
                told = true;
                break;
            }
            _ => {}
        }
    }
    assert!(
        told,
        "the slow client was neither told of its losses nor disconnected"
    );

    // Commands over the socket: the reviewer may not, the holder may; events follow.
    let mut control = connect(&server, &therapist_token).await;
    send(&mut fast, json!({"type": "command", "command": "stop"})).await;
    let e = next_of(&mut fast, "error").await;
    assert_eq!(e["code"], "forbidden", "{e}");
    send(&mut control, json!({"type": "command", "command": "fly"})).await;
    assert_eq!(next_of(&mut control, "error").await["field"], "command");
    send(&mut control, json!({"type": "command", "command": "estop"})).await;
    let ack = next_of(&mut control, "ack").await;
    assert_eq!(ack["mode"]["mode"], "protective_stop", "{ack}");
    // Every client hears of the stop as it happens, and of the session's end.
    loop {
        let v = next_json(&mut fast).await;
        if v["type"] == "event" && v["event"]["event"] == "protective_stop" {
            assert_eq!(v["event"]["cause"]["kind"], "e_stop");
            break;
        }
    }
    loop {
        let v = next_json(&mut fast).await;
        if v["type"] == "session" {
            assert_eq!(v["notice"]["kind"], "session_ended");
            assert_eq!(v["notice"]["outcome"], "protective_stop");
            break;
        }
    }
    // And of claim changes.
    therapist.post_empty("/api/device/reset").await;
    therapist.post_empty("/api/device/release").await;
    loop {
        let v = next_json(&mut fast).await;
        if v["type"] == "device" {
            assert_eq!(v["notice"]["kind"], "claim_changed");
            assert!(v["notice"]["holder"].is_null());
            break;
        }
    }
}
