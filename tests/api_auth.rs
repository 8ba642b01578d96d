//! Authentication and roles against the real server: log-in cookies, API tokens, rate
//! limiting, role checks and user administration.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{error_of, Server, ADMIN_PASSWORD};
use serde_json::json;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cookies_tokens_roles_and_rate_limits() {
    let server = Server::start();
    let anonymous = server.anonymous();

    // Nothing without credentials, in the API's error shape.
    let (status, body) = anonymous.get("/api/patients").await;
    assert_eq!(status, 401);
    assert_eq!(error_of(&body).1, "unauthenticated");
    let (status, _) = anonymous
        .with_token("rc_not-a-token")
        .get("/api/auth/me")
        .await;
    assert_eq!(status, 401);

    // Wrong password: 401, then rate limited after five attempts.
    for _ in 0..5 {
        let (status, body) = anonymous
            .post(
                "/api/auth/login",
                json!({"username": "admin", "password": "wrong-password"}),
            )
            .await;
        assert_eq!(status, 401, "{body}");
        assert_eq!(error_of(&body).1, "wrong_login");
    }
    let response = anonymous
        .http
        .post(server.url("/api/auth/login"))
        .json(&json!({"username": "admin", "password": ADMIN_PASSWORD}))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 429);
    assert!(response.headers().get("retry-after").is_some());
    // Other usernames are not locked out by it.
    let (status, _) = anonymous
        .post(
            "/api/auth/login",
            json!({"username": "nobody", "password": "whatever-123"}),
        )
        .await;
    assert_eq!(status, 401);
    // Missing fields name the field.
    let (status, body) = anonymous
        .post("/api/auth/login", json!({"username": "admin"}))
        .await;
    assert_eq!((status, error_of(&body).0.as_str()), (422, "password"));
    let (status, body) = anonymous
        .post_raw("/api/auth/login", "application/json", "{not json")
        .await;
    assert_eq!((status, error_of(&body).1.as_str()), (400, "bad_json"));
    let (status, _) = anonymous
        .post_raw("/api/auth/login", "text/plain", "{}")
        .await;
    assert_eq!(status, 415);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn users_roles_tokens_and_logout() {
    let server = Server::start();
    let anonymous = server.anonymous();
    let response = anonymous
        .http
        .post(server.url("/api/auth/login"))
        .json(&json!({"username": "admin", "password": ADMIN_PASSWORD}))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 200);
    let cookie = response
        .headers()
        .get("set-cookie")
        .unwrap()
        .to_str()
        .unwrap()
        .to_owned();
    assert!(cookie.contains("HttpOnly"), "{cookie}");
    assert!(cookie.contains("SameSite=Strict"), "{cookie}");
    let admin = anonymous;
    let (_, me) = admin.get("/api/auth/me").await;
    assert_eq!(me["user"]["role"], "admin");
    assert_eq!(me["via"], "cookie");

    // User administration: validation names the field, duplicates conflict.
    let (status, body) = admin
        .post(
            "/api/users",
            json!({"username": "t1", "display_name": "T", "role": "therapist", "password": "short"}),
        )
        .await;
    assert_eq!((status, error_of(&body).0.as_str()), (422, "password"));
    let (status, body) = admin
        .post(
            "/api/users",
            json!({"username": "t 1", "display_name": "T", "role": "therapist", "password": "long-enough-1"}),
        )
        .await;
    assert_eq!((status, error_of(&body).0.as_str()), (422, "username"));
    let (status, body) = admin
        .post(
            "/api/users",
            json!({"username": "t1", "display_name": "T", "role": "surgeon", "password": "long-enough-1"}),
        )
        .await;
    assert_eq!((status, error_of(&body).0.as_str()), (422, "role"));
    let therapist = server.user(&admin, "t1", "therapist").await;
    let (status, body) = admin
        .post(
            "/api/users",
            json!({"username": "T1", "display_name": "T", "role": "therapist", "password": "long-enough-1"}),
        )
        .await;
    assert_eq!((status, error_of(&body).0.as_str()), (409, "username"));
    let reviewer = server.user(&admin, "r1", "reviewer").await;

    // Roles: reviewers read, therapists write records, only admins manage users.
    let (status, _) = reviewer.get("/api/patients").await;
    assert_eq!(status, 200);
    let (status, body) = reviewer
        .post("/api/patients", json!({"identifier": "X", "name": "X"}))
        .await;
    assert_eq!((status, error_of(&body).1.as_str()), (403, "forbidden"));
    let (status, _) = therapist.get("/api/users").await;
    assert_eq!(status, 403);
    let (status, _) = reviewer.get("/api/audit").await;
    assert_eq!(status, 403);
    let (status, _) = therapist
        .post(
            "/api/device-profiles",
            json!({"name": "x", "connection": {"kind": "sim_bws", "sim": {}}}),
        )
        .await;
    assert_eq!(status, 403);

    // API tokens: made once, used as Bearer, revoked.
    let (status, created) = therapist
        .post("/api/auth/tokens", json!({"name": "nightly export"}))
        .await;
    assert_eq!(status, 201, "{created}");
    let secret = created["secret"].as_str().unwrap().to_owned();
    let token_id = created["id"].as_i64().unwrap();
    let script = therapist.with_token(&secret);
    let (status, me) = script.get("/api/auth/me").await;
    assert_eq!(status, 200);
    assert_eq!(
        (me["user"]["username"].as_str(), me["via"].as_str()),
        (Some("t1"), Some("token"))
    );
    let (status, _) = script.delete(&format!("/api/auth/tokens/{token_id}")).await;
    assert_eq!(status, 409, "a token cannot revoke itself");
    let (status, tokens) = therapist.get("/api/auth/tokens").await;
    assert_eq!(status, 200);
    assert!(tokens[0]["last_used_at"].is_string(), "{tokens}");
    assert!(tokens[0].get("secret").is_none());
    let (status, _) = therapist
        .delete(&format!("/api/auth/tokens/{token_id}"))
        .await;
    assert_eq!(status, 200);
    let (status, _) = script.get("/api/auth/me").await;
    assert_eq!(status, 401);

    // The last admin cannot be demoted; disabling a user ends their log-ins.
    let (status, body) = admin
        .patch("/api/users/1", json!({"role": "therapist"}))
        .await;
    assert_eq!(status, 409, "{body}");
    let (status, _) = admin.patch("/api/users/3", json!({"disabled": true})).await;
    assert_eq!(status, 200);
    let (status, _) = reviewer.get("/api/patients").await;
    assert_eq!(status, 401);

    // Changing one's password checks the current one.
    let (status, body) = therapist
        .post(
            "/api/auth/password",
            json!({"current_password": "wrong", "new_password": "new-password-1"}),
        )
        .await;
    assert_eq!(
        (status, error_of(&body).0.as_str()),
        (422, "current_password")
    );
    let (status, _) = therapist
        .post(
            "/api/auth/password",
            json!({"current_password": "t1-password", "new_password": "new-password-1"}),
        )
        .await;
    assert_eq!(status, 204);
    // That ended the old log-in.
    let (status, _) = therapist.get("/api/auth/me").await;
    assert_eq!(status, 401);
    let therapist = server.login("t1", "new-password-1").await;

    // Log-out ends the cookie.
    let (status, _) = admin.post_empty("/api/auth/logout").await;
    assert_eq!(status, 204);
    let (status, _) = admin.get("/api/auth/me").await;
    assert_eq!(status, 401);

    // Unknown routes and ids answer in the error shape too.
    let (status, body) = therapist.get("/api/nothing-here").await;
    assert_eq!((status, error_of(&body).1.as_str()), (404, "not_found"));
    let (status, body) = therapist.get("/api/patients/abc").await;
    assert_eq!((status, error_of(&body).1.as_str()), (404, "not_found"));
}
