//! `http_detect`: `POST /v1/detect` and `/v1/render` through the router over the fake
//! backend.

use super::served::served;

/// The REST API over the fake backend: the input is a `/v1/detect` body (octets). An
/// input starting with `?` carries a query string in its first line; one starting with
/// `!` does the same for `/v1/render`. The answer is 200 or a 4xx with a JSON `kind`,
/// never a 5xx.
pub fn http_detect(data: &[u8]) {
    use axum::body::Body;
    use axum::http::{Request, header};
    use tower::ServiceExt;

    let (path, query, body) = match data.first() {
        Some(&c @ (b'?' | b'!')) => {
            let end = data.iter().position(|&b| b == b'\n').unwrap_or(data.len());
            let query = String::from_utf8_lossy(&data[1..end]).into_owned();
            let path = if c == b'?' {
                "/v1/detect"
            } else {
                "/v1/render"
            };
            (path, Some(query), data.get(end + 1..).unwrap_or(&[]))
        }
        _ => ("/v1/detect", None, data),
    };
    let uri = match &query {
        Some(q) => format!("{path}?{q}"),
        None => path.to_string(),
    };
    let Ok(req) = Request::post(uri)
        .header(header::CONTENT_TYPE, "application/octet-stream")
        .body(Body::from(body.to_vec()))
    else {
        return; // not a valid URI: nothing to send
    };
    let h = served();
    let (status, content_type, bytes) = h.runtime.block_on(async {
        let resp = h
            .service
            .router()
            .oneshot(req)
            .await
            .expect("the router is infallible");
        let status = resp.status();
        let ct = resp
            .headers()
            .get(header::CONTENT_TYPE)
            .map(|v| String::from_utf8_lossy(v.as_bytes()).into_owned())
            .unwrap_or_default();
        let bytes = axum::body::to_bytes(resp.into_body(), 64 << 20)
            .await
            .expect("response body");
        (status, ct, bytes)
    });
    assert!(
        !status.is_server_error(),
        "{status} for a {}-byte body, query {query:?}: {}",
        body.len(),
        String::from_utf8_lossy(&bytes)
    );
    if status.is_success() {
        assert_eq!(status.as_u16(), 200);
        if content_type.starts_with("application/json") {
            let v: serde_json::Value =
                serde_json::from_slice(&bytes).expect("a 200 JSON answer parses");
            for d in v["detections"].as_array().into_iter().flatten() {
                let score = d["score"].as_f64().expect("score");
                assert!((0.0..=1.0).contains(&score), "score {score}");
                for k in ["x", "y", "z", "l", "w", "h", "yaw"] {
                    assert!(d[k].as_f64().is_some_and(f64::is_finite), "{k} in {d}");
                }
            }
        }
    } else {
        assert!(status.is_client_error(), "status {status}");
        let v: serde_json::Value = serde_json::from_slice(&bytes)
            .unwrap_or_else(|e| panic!("{status} body is not JSON ({e}): {bytes:?}"));
        assert!(v["kind"].is_string(), "{status} without a `kind`: {v}");
    }
}
