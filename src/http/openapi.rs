//! The hand-written OpenAPI 3.1 description of the REST API, served at `/openapi.json`.

use crate::pipeline::{ErrorKind, IntoEnumIterator};
use serde_json::{Value, json};

/// The OpenAPI 3.1 document.
pub fn document() -> Value {
    let error = json!({ "$ref": "#/components/responses/Error" });
    // The error kinds come from the one table, so the document cannot miss one.
    let kinds: Vec<&str> = ErrorKind::iter().map(ErrorKind::as_str).collect();
    let ident = |name: &str, desc: &str| {
        json!({ "name": name, "in": "header", "required": false, "description": desc,
                "schema": { "type": "string" } })
    };
    let echoed = |desc: &str| json!({ "description": desc, "schema": { "type": "string" } });
    json!({
      "openapi": "3.1.0",
      "info": {
        "title": "complex-yolo detection service",
        "version": env!("CARGO_PKG_VERSION"),
        "description": "Real-time 3D object detection on LiDAR point clouds (Complex YOLOv1). \
    POST a raw KITTI/Velodyne frame, get oriented 3D boxes in the LiDAR frame \
    (x forward, y left, z up, metres; yaw counter-clockwise from +x, radians)."
      },
      "security": [ {}, { "bearer": [] }, { "apiKeyHeader": [] } ],
      "paths": {
        "/v1/detect": {
          "post": {
            "operationId": "detect",
            "summary": "Detect objects in one raw LiDAR frame (alias: POST /detect)",
            "parameters": [
              { "name": "score", "in": "query", "required": false,
                "description": "Minimum score σ(conf)·p(class); the model default when absent.",
                "schema": { "type": "number", "minimum": 0, "maximum": 1 } },
              { "name": "nms", "in": "query", "required": false,
                "description": "Rotated BEV IoU above which NMS suppresses a box of the same class.",
                "schema": { "type": "number", "minimum": 0, "maximum": 1 } },
              { "name": "format", "in": "query", "required": false,
                "description": "json (default) or kitti: KITTI label lines with scores, in the camera \
    frame of the server's calibration (the typical KITTI calibration unless one is configured).",
                "schema": { "type": "string", "enum": ["json", "kitti"], "default": "json" } },
              ident("x-frame-id", "Frame identifier, echoed back."),
              ident("x-sensor-id", "Sensor identifier, echoed back."),
              ident("x-timestamp", "Capture timestamp (any string), echoed back.")
            ],
            "requestBody": {
              "required": true,
              "description": "Little-endian float32 records x, y, z, reflectance (16 bytes a point). \
    Non-finite points are dropped and counted.",
              "content": { "application/octet-stream": { "schema": { "type": "string", "format": "binary" } } }
            },
            "responses": {
              "200": {
                "description": "Detections.",
                "headers": {
                  "x-frame-id": echoed("Echo of the request header."),
                  "x-sensor-id": echoed("Echo of the request header."),
                  "x-timestamp": echoed("Echo of the request header."),
                  "x-inference-time-ms": echoed("Inference time of the frame's batch, ms."),
                  "x-total-time-ms": echoed("Arrival to answer, ms.")
                },
                "content": {
                  "application/json": { "schema": { "$ref": "#/components/schemas/DetectResponse" } },
                  "text/plain": { "schema": { "type": "string",
                    "description": "KITTI label lines (format=kitti), one detection a line." } }
                }
              },
              "400": error, "413": error, "415": error,
              "500": error,
              "503": { "$ref": "#/components/responses/Busy" },
              "504": error
            }
          }
        },
        "/v1/render": {
          "post": {
            "operationId": "render",
            "summary": "Detect objects in one raw LiDAR frame and answer a PNG of its BEV map with the boxes drawn",
            "description": "The BEV map the network saw (height red, intensity green, density blue; forward up, \
    one pixel a cell: width = the model's grid columns, height = its rows) with each detection's rotated \
    box, heading mark and score in its class colour. Same body, headers and errors as POST /v1/detect.",
            "parameters": [
              { "name": "score", "in": "query", "required": false,
                "description": "Minimum score σ(conf)·p(class); the model default when absent.",
                "schema": { "type": "number", "minimum": 0, "maximum": 1 } },
              { "name": "nms", "in": "query", "required": false,
                "description": "Rotated BEV IoU above which NMS suppresses a box of the same class.",
                "schema": { "type": "number", "minimum": 0, "maximum": 1 } },
              ident("x-frame-id", "Frame identifier, echoed back."),
              ident("x-sensor-id", "Sensor identifier, echoed back."),
              ident("x-timestamp", "Capture timestamp (any string), echoed back.")
            ],
            "requestBody": {
              "required": true,
              "description": "Little-endian float32 records x, y, z, reflectance (16 bytes a point).",
              "content": { "application/octet-stream": { "schema": { "type": "string", "format": "binary" } } }
            },
            "responses": {
              "200": {
                "description": "PNG (8-bit RGB) of the BEV map with the detections.",
                "headers": {
                  "x-frame-id": echoed("Echo of the request header."),
                  "x-sensor-id": echoed("Echo of the request header."),
                  "x-timestamp": echoed("Echo of the request header."),
                  "x-inference-time-ms": echoed("Inference time of the frame's batch, ms."),
                  "x-total-time-ms": echoed("Arrival to detections (before drawing), ms.")
                },
                "content": { "image/png": { "schema": { "type": "string", "format": "binary" } } }
              },
              "400": error, "413": error, "415": error,
              "500": error,
              "503": { "$ref": "#/components/responses/Busy" },
              "504": error
            }
          }
        },
        "/healthz": { "get": { "operationId": "healthz", "summary": "Liveness",
          "responses": { "200": { "description": "Alive.", "content": { "application/json": {
            "schema": { "$ref": "#/components/schemas/Status" } } } } } } },
        "/readyz": { "get": { "operationId": "readyz", "summary": "Readiness: model loaded and warmed up",
          "responses": {
            "200": { "description": "Ready.", "content": { "application/json": {
              "schema": { "$ref": "#/components/schemas/Status" } } } },
            "503": { "description": "Still warming up.", "content": { "application/json": {
              "schema": { "$ref": "#/components/schemas/Status" } } } } } } },
        "/v1/model": { "get": { "operationId": "model",
          "summary": "The served model: metadata, device actually used, inputs and outputs",
          "responses": { "200": { "description": "Model description.", "content": { "application/json": {
            "schema": { "$ref": "#/components/schemas/Model" } } } } } } },
        "/v1/sensors": { "get": { "operationId": "sensors",
          "summary": "Live sensors (cyolo serve --sensor): configuration, packet and frame counters, FPS",
          "responses": { "200": { "description": "Every configured sensor.", "content": { "application/json": {
            "schema": { "type": "object", "properties": { "sensors": { "type": "array",
              "items": { "$ref": "#/components/schemas/SensorStatus" } } } } } } } } } },
        "/v1/sensors/{name}/detections": { "get": { "operationId": "sensorDetections",
          "summary": "The latest answered rotation of one sensor",
          "parameters": [ { "name": "name", "in": "path", "required": true, "schema": { "type": "string" } } ],
          "responses": {
            "200": { "description": "Detections of the sensor's latest answered rotation.", "content": {
              "application/json": { "schema": { "$ref": "#/components/schemas/SensorFrame" } } } },
            "404": error.clone() } } },
        "/v1/sensors/{name}/stream": { "get": { "operationId": "sensorStream",
          "summary": "WebSocket: every answered rotation of one sensor, the latest first, as one JSON text message (SensorFrame plus `skipped`, and `cloud` when asked)",
          "description": "A subscriber that reads too slowly skips the oldest answers (`skipped` counts them) and never slows the sensor; one blocked for 5 s is closed. The stream ends with a close frame (1001) when the sensor stops or the server shuts down.",
          "parameters": [
            { "name": "name", "in": "path", "required": true, "schema": { "type": "string" } },
            { "name": "points", "in": "query", "required": false,
              "description": "Add `cloud`: at most this many of the rotation's points, flat [x, y, z, ...] in metres (0: none; at most 30000).",
              "schema": { "type": "integer", "minimum": 0, "maximum": 30000, "default": 0 } } ],
          "responses": {
            "101": { "description": "Switching to the WebSocket protocol; then messages of schema SensorFrame.", "content": {
              "application/json": { "schema": { "$ref": "#/components/schemas/SensorFrame" } } } },
            "400": error.clone(),
            "404": error.clone() } } },
        "/metrics": { "get": { "operationId": "metrics", "summary": "Prometheus metrics (text exposition 0.0.4)",
          "responses": { "200": { "description": "Metrics.",
            "content": { "text/plain": { "schema": { "type": "string" } } } } } } },
        "/v1/admin/keys": { "get": { "operationId": "adminKeys",
          "summary": "With API keys (admin role): the configured clients' names and roles, never their digests",
          "responses": { "200": { "description": "The clients.", "content": { "application/json": {
            "schema": { "type": "object", "properties": { "enabled": { "type": "boolean" },
              "clients": { "type": "array", "items": { "type": "object", "properties": {
                "name": { "type": "string" }, "role": { "type": "string", "enum": ["detect", "admin"] } } } } } } } } },
            "401": error.clone(), "403": error.clone() } } },
        "/v1/admin/reload": { "post": { "operationId": "adminReload",
          "summary": "Load the model file again (after replacing it), check its metadata against its tensors, run a warm-up frame, then put it in service with no request failing (admin role with API keys; SIGHUP does the same)",
          "responses": { "200": { "description": "The model now in service and the one it replaced.",
            "content": { "application/json": { "schema": { "type": "object", "properties": {
              "name": { "type": "string" }, "version": { "type": "string" },
              "path": { "type": "string" }, "previous_name": { "type": "string" },
              "previous_version": { "type": "string" }, "took_ms": { "type": "number" } } } } } },
            "401": error.clone(), "403": error.clone(),
            "422": { "description": "Refused (kind model_rejected), with the reason; the old model keeps serving.",
              "content": { "application/json": { "schema": { "$ref": "#/components/schemas/Error" } } } } } } },
        "/openapi.json": { "get": { "operationId": "openapi", "summary": "This document",
          "responses": { "200": { "description": "OpenAPI 3.1.", "content": {
            "application/json": { "schema": { "type": "object" } } } } } } }
      },
      "components": {
        "securitySchemes": {
          "bearer": { "type": "http", "scheme": "bearer",
            "description": "Only with `cyolo serve --api-key-file`: every route but /healthz, /readyz, the viewer's files and (unless --protect-metrics) /metrics; 401 (kind unauthorized) without a known key, 403 (kind forbidden) when its role is too low." },
          "apiKeyHeader": { "type": "apiKey", "in": "header", "name": "x-api-key" },
          "apiKeyQuery": { "type": "apiKey", "in": "query", "name": "key",
            "description": "GET /v1/sensors* only (browsers cannot give a WebSocket headers)." }
        },
        "responses": {
          "Error": { "description": "Error.", "content": { "application/json": {
            "schema": { "$ref": "#/components/schemas/Error" } } } },
          "Busy": { "description": "Queue full (kind queue_full) or shutting down; retry after Retry-After seconds.",
            "headers": { "Retry-After": { "schema": { "type": "integer" } } },
            "content": { "application/json": { "schema": { "$ref": "#/components/schemas/Error" } } } }
        },
        "schemas": {
          "Error": { "type": "object", "required": ["error", "kind"], "properties": {
            "error": { "type": "string", "description": "Human-readable message." },
            "kind": { "type": "string", "enum": kinds } } },
          "Status": { "type": "object", "properties": { "status": { "type": "string" } } },
          "Detection": { "type": "object",
            "required": ["class", "score", "x", "y", "z", "l", "w", "h", "yaw"],
            "properties": {
              "class": { "type": "string" }, "score": { "type": "number" },
              "x": { "type": "number", "description": "Centre, metres (LiDAR frame)." },
              "y": { "type": "number" }, "z": { "type": "number" },
              "l": { "type": "number", "description": "Length along the heading, metres." },
              "w": { "type": "number", "description": "Width across the heading, metres." },
              "h": { "type": "number", "description": "Height, metres." },
              "yaw": { "type": "number", "description": "Heading, radians, (-π, π]." } } },
          "DetectResponse": { "type": "object",
            "required": ["model", "counts", "timings_ms", "detections"],
            "properties": {
              "frame_id": { "type": ["string", "null"] },
              "sensor_id": { "type": ["string", "null"] },
              "timestamp": { "type": ["string", "null"] },
              "model": { "type": "object", "properties": {
                "name": { "type": "string" }, "version": { "type": "string" } } },
              "counts": { "type": "object", "properties": {
                "points_in": { "type": "integer" }, "points_dropped": { "type": "integer" },
                "points_in_region": { "type": "integer" } } },
              "timings_ms": { "type": "object", "properties": {
                "parse": { "type": "number" }, "bev": { "type": "number" },
                "queue": { "type": "number" }, "inference": { "type": "number" },
                "decode": { "type": "number" }, "total": { "type": "number" } } },
              "batch_size": { "type": "integer" },
              "detections": { "type": "array", "items": { "$ref": "#/components/schemas/Detection" } } } },
          "Model": { "type": "object", "properties": {
            "name": { "type": "string" }, "version": { "type": "string" }, "path": { "type": "string" },
            "device": { "type": "string", "enum": ["cpu", "cuda"] },
            "requested_device": { "type": "string", "enum": ["cpu", "cuda", "auto"] },
            "ready": { "type": "boolean" },
            "inputs": { "type": "array", "items": { "$ref": "#/components/schemas/Tensor" } },
            "outputs": { "type": "array", "items": { "$ref": "#/components/schemas/Tensor" } },
            "engine": { "type": "object" }, "limits": { "type": "object" },
            "metadata": { "type": "object", "description": "The model file's complex_yolo metadata." } } },
          "SensorStatus": { "type": "object", "properties": {
            "name": { "type": "string" }, "url": { "type": "string", "description": "udp://IP:PORT" },
            "type": { "type": "string", "enum": ["hdl-32e", "vlp-16", "vlp-32c", "hdl-64e"] },
            "pose": { "type": "string", "description": "x,y,z,roll,pitch,yaw (m, degrees): sensor → detector frame." },
            "cut_azimuth": { "type": "number" },
            "packets": { "type": "integer" }, "bad_packets": { "type": "integer" },
            "lost_packets": { "type": "integer", "description": "Estimated from azimuth gaps." },
            "frames": { "type": "integer", "description": "Rotations assembled." },
            "detected": { "type": "integer", "description": "Rotations answered." },
            "superseded": { "type": "integer", "description": "Rotations dropped for a newer one." },
            "refused": { "type": "integer", "description": "Rotations the pipeline refused." },
            "frames_per_second": { "type": "number" },
            "last_sequence": { "type": ["integer", "null"] },
            "last_received_unix_ms": { "type": ["integer", "null"] },
            "last_detections": { "type": ["integer", "null"] },
            "last_tracks": { "type": ["integer", "null"] },
            "subscribers": { "type": "integer", "description": "Open WebSocket and gRPC subscriptions." } } },
          "SensorFrame": { "type": "object", "properties": {
            "version": { "type": "integer", "const": 1, "description": "Schema version: raised when a field changes meaning or goes away; new fields may appear within a version." },
            "sensor": { "type": "string" },
            "sequence": { "type": "integer", "description": "Rotation number; a skipped one was dropped." },
            "received_unix_ms": { "type": "integer" },
            "points": { "type": "integer" }, "points_in_region": { "type": "integer" },
            "packets": { "type": "integer" }, "gaps": { "type": "integer" },
            "detections": { "type": "array", "items": { "$ref": "#/components/schemas/Detection" } },
            "tracks": { "type": "array", "description": "The sensor's confirmed tracks after this rotation, by ID.",
              "items": { "$ref": "#/components/schemas/TrackedObject" } },
            "ended": { "type": "array", "description": "Tracks that ended with this rotation.",
              "items": { "$ref": "#/components/schemas/TrackEnd" } },
            "timings_ms": { "type": "object", "description": "Per stage, as in DetectResponse; total from the last packet." },
            "skipped": { "type": "integer", "description": "WebSocket only: answers this subscriber skipped before this one." },
            "cloud": { "type": "array", "items": { "type": "number" }, "description": "WebSocket with ?points=N only: flat [x, y, z, ...], metres." } } },
          "TrackedObject": { "type": "object", "description": "A Detection (the filtered box) plus the track's identity and motion.",
            "allOf": [ { "$ref": "#/components/schemas/Detection" } ],
            "properties": {
              "track_id": { "type": "integer", "minimum": 1, "description": "Never reused within its sensor." },
              "velocity": { "type": "array", "items": { "type": "number" }, "minItems": 2, "maxItems": 2, "description": "[vx, vy], m/s, LiDAR frame." },
              "age": { "type": "integer", "description": "Frames since birth." },
              "hits": { "type": "integer", "description": "Frames with a matched detection." } } },
          "TrackEnd": { "type": "object", "properties": {
            "track_id": { "type": "integer" }, "class": { "type": "string" },
            "age": { "type": "integer" },
            "reason": { "type": "string", "enum": ["missed", "unconfirmed"] } } },
          "Tensor": { "type": "object", "properties": {
            "name": { "type": "string" },
            "elem_type": { "type": "string", "description": "ONNX element type, e.g. FLOAT." },
            "shape": { "type": "array", "description": "Axes: a size, a named dynamic axis (e.g. \"batch\") or null.", "items": { "type": ["integer", "string", "null"] } } } }
        }
      }
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn document_lists_every_route() {
        let d = super::document();
        assert_eq!(d["openapi"], "3.1.0");
        for p in [
            "/v1/detect",
            "/v1/render",
            "/healthz",
            "/readyz",
            "/v1/model",
            "/v1/sensors",
            "/v1/sensors/{name}/detections",
            "/v1/sensors/{name}/stream",
            "/metrics",
            "/openapi.json",
            "/v1/admin/keys",
            "/v1/admin/reload",
        ] {
            assert!(d["paths"][p].is_object(), "{p}");
        }
    }
}
