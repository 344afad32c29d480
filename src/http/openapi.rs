//! The OpenAPI 3.1 document of the REST API, served at `/openapi.json`, and the one list of
//! the API's routes.
//!
//! Each handler carries a `#[utoipa::path]` (method, path, parameters, body, responses,
//! security) and each body type derives [`utoipa::ToSchema`]. One list, `endpoints`, names
//! the handlers: [`super::router`] serves each one at the method and path of its annotation
//! and [`document`] describes that same list, so that routes and document cannot drift apart
//! (a route cannot be added without an annotation, and its path is written once).

use super::AppState;
use super::auth::KEY_QUERY_PARAM;
use super::error::{BusyResponse, ErrorBody, ErrorResponse};
use super::{auth, frames, probes, sensors, stream, viewer, wire};
use crate::auth::API_KEY_HEADER;
use axum::Json;
use axum::handler::Handler;
use axum::response::{IntoResponse, Response};
use axum::routing::{MethodFilter, MethodRouter, on};
use serde_json::Value;
use std::sync::OnceLock;
use utoipa::openapi::Ref;
use utoipa::openapi::Required;
use utoipa::openapi::path::{HttpMethod, Operation};
use utoipa::openapi::security::{ApiKey, ApiKeyValue, HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::{OpenApi, ToResponse};

/// One route of the API: a handler with the methods, path and operation of its
/// `#[utoipa::path]`.
#[derive(Clone)]
pub(super) struct Endpoint {
    /// The path, in the syntax of axum and OpenAPI alike (`/v1/sensors/{name}/stream`).
    pub path: String,
    /// The methods it answers.
    pub methods: Vec<HttpMethod>,
    /// What the document says of it.
    pub operation: Operation,
    /// The handler, on those methods.
    pub handler: MethodRouter<AppState>,
    /// It reads a frame body: the body limit and read timeout apply.
    pub reads_frame: bool,
}

/// The endpoint of a handler and its annotation (`P` is the `__path_` type that
/// `#[utoipa::path]` generates next to the handler).
fn endpoint<P: utoipa::Path, T: 'static>(handler: impl Handler<T, AppState>) -> Endpoint {
    let methods = P::methods();
    let filter = methods.iter().map(method_filter).reduce(MethodFilter::or);
    Endpoint {
        path: P::path(),
        operation: P::operation(),
        // `#[utoipa::path]` does not compile without a method.
        handler: on(filter.unwrap_or(MethodFilter::GET), handler),
        methods,
        reads_frame: false,
    }
}

fn method_filter(method: &HttpMethod) -> MethodFilter {
    match method {
        HttpMethod::Get => MethodFilter::GET,
        HttpMethod::Post => MethodFilter::POST,
        HttpMethod::Put => MethodFilter::PUT,
        HttpMethod::Delete => MethodFilter::DELETE,
        HttpMethod::Options => MethodFilter::OPTIONS,
        HttpMethod::Head => MethodFilter::HEAD,
        HttpMethod::Patch => MethodFilter::PATCH,
        HttpMethod::Trace => MethodFilter::TRACE,
    }
}

impl Endpoint {
    /// The same endpoint, reading a frame body.
    fn reads_frame(mut self) -> Self {
        self.reads_frame = true;
        self
    }

    /// The same endpoint served at `path` too, documented as an alias (operation `id`).
    fn alias(&self, path: &str, id: &str) -> Endpoint {
        let mut alias = self.clone();
        alias.operation.summary = Some(format!("Alias of {}", self.path));
        alias.operation.operation_id = Some(id.into());
        alias.path = path.into();
        alias
    }
}

/// Every route of the router but its fallbacks, in the order of the document.
pub(super) fn endpoints() -> Vec<Endpoint> {
    let detect = endpoint::<frames::__path_detect, _>(frames::detect).reads_frame();
    vec![
        detect.alias("/detect", "detectAlias"),
        detect,
        endpoint::<frames::__path_render, _>(frames::render).reads_frame(),
        endpoint::<probes::__path_healthz, _>(probes::healthz),
        endpoint::<probes::__path_readyz, _>(probes::readyz),
        endpoint::<probes::__path_model, _>(probes::model),
        endpoint::<sensors::__path_list, _>(sensors::list),
        endpoint::<sensors::__path_latest, _>(sensors::latest),
        endpoint::<stream::__path_subscribe, _>(stream::subscribe),
        endpoint::<probes::__path_metrics, _>(probes::metrics),
        endpoint::<__path_openapi, _>(openapi),
        endpoint::<auth::__path_keys, _>(auth::keys),
        endpoint::<probes::__path_reload, _>(probes::reload),
        endpoint::<viewer::__path_index, _>(viewer::index),
        endpoint::<viewer::__path_script, _>(viewer::script),
        endpoint::<viewer::__path_style, _>(viewer::style),
    ]
}

/// This document
#[utoipa::path(get, path = "/openapi.json",
    responses((status = 200, description = "OpenAPI 3.1.", body = Object)),
    security((), ("bearer" = ["detect"]), ("apiKeyHeader" = ["detect"])),
)]
pub(super) async fn openapi() -> Response {
    Json(document()).into_response()
}

/// Everything of the document but its paths (added from [`endpoints`]).
#[derive(OpenApi)]
#[openapi(
    info(
        title = "complex-yolo detection service",
        version = env!("CARGO_PKG_VERSION"),
        description = "Real-time 3D object detection on LiDAR point clouds (Complex YOLOv1). \
            POST a raw KITTI/Velodyne frame, get oriented 3D boxes in the LiDAR frame \
            (x forward, y left, z up, metres; yaw counter-clockwise from +x, radians)."
    ),
    components(
        schemas(
            ErrorBody,
            wire::Status,
            wire::DetectResponse,
            wire::ModelResponse,
            crate::reload::ReloadReport,
            sensors::SensorList,
            crate::sensor::SensorFrame,
            stream::Push,
            auth::ClientList
        ),
        responses(ErrorResponse, BusyResponse)
    ),
    modifiers(&SecuritySchemes)
)]
struct ApiDoc;

/// Adds the API key schemes (`cyolo serve --api-key-file`); an operation's scopes name the
/// role it needs.
struct SecuritySchemes;

impl utoipa::Modify for SecuritySchemes {
    fn modify(&self, doc: &mut utoipa::openapi::OpenApi) {
        let bearer = HttpBuilder::new()
            .scheme(HttpAuthScheme::Bearer)
            .description(Some(
                "Only with `cyolo serve --api-key-file`: every route but /healthz, /readyz, the \
                 viewer's files and (unless --protect-metrics) /metrics; 401 (kind unauthorized) \
                 without a known key, 403 (kind forbidden) when its role is too low. The \
                 operation's scopes name the role it needs (detect or admin).",
            ))
            .build();
        let header = ApiKeyValue::new(API_KEY_HEADER);
        let query = ApiKeyValue::with_description(
            KEY_QUERY_PARAM,
            "GET /v1/sensors* only (browsers cannot give a WebSocket headers).",
        );
        let components = doc.components.get_or_insert_with(Default::default);
        components.add_security_scheme("bearer", SecurityScheme::Http(bearer));
        components.add_security_scheme(
            "apiKeyHeader",
            SecurityScheme::ApiKey(ApiKey::Header(header)),
        );
        components.add_security_scheme("apiKeyQuery", SecurityScheme::ApiKey(ApiKey::Query(query)));
    }
}

/// The document: [`ApiDoc`] with the operation of every endpoint; a frame body is required,
/// and an operation that takes a key also answers 401 and 403.
fn build() -> utoipa::openapi::OpenApi {
    let mut doc = ApiDoc::openapi();
    let error = ErrorResponse::response().0;
    for Endpoint {
        path,
        methods,
        mut operation,
        reads_frame,
        ..
    } in endpoints()
    {
        if let Some(body) = operation.request_body.as_mut().filter(|_| reads_frame) {
            body.required = Some(Required::True);
        }
        if operation.security.as_ref().is_some_and(|s| !s.is_empty()) {
            for status in ["401", "403"] {
                let responses = &mut operation.responses.responses;
                let refused = Ref::from_response_name(error).into();
                responses.entry(status.into()).or_insert(refused);
            }
        }
        doc.paths.add_path_operation(path, methods, operation);
    }
    doc
}

/// The OpenAPI 3.1 document of the REST API.
pub fn document() -> Value {
    static DOCUMENT: OnceLock<Value> = OnceLock::new();
    let doc = DOCUMENT.get_or_init(|| {
        let mut doc = serde_json::to_value(build()).unwrap_or_default();
        super::openapi_mqtt::add(&mut doc);
        doc
    });
    doc.clone()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::{ErrorKind, IntoEnumIterator};
    use std::collections::BTreeSet;

    /// Every operation of the document: path, method (lower case) and operation.
    fn operations(d: &Value) -> Vec<(String, String, Value)> {
        let mut ops = Vec::new();
        for (path, item) in d["paths"].as_object().unwrap() {
            for (method, op) in item.as_object().unwrap() {
                ops.push((path.clone(), method.clone(), op.clone()));
            }
        }
        ops
    }

    #[test]
    fn document_lists_every_route() {
        let d = super::document();
        assert_eq!(d["openapi"], "3.1.0");
        for p in [
            "/v1/detect",
            "/detect",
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
            "/",
        ] {
            assert!(d["paths"][p].is_object(), "{p}");
        }
    }

    #[test]
    fn the_document_describes_the_endpoints_the_router_serves_and_only_those() {
        let d = document();
        let served: BTreeSet<(String, String)> = endpoints()
            .into_iter()
            .flat_map(|e| {
                let path = e.path.clone();
                e.methods.into_iter().map(move |m| {
                    let m = serde_json::to_value(m).unwrap();
                    (path.clone(), m.as_str().unwrap().to_string())
                })
            })
            .collect();
        let documented: BTreeSet<(String, String)> =
            operations(&d).into_iter().map(|(p, m, _)| (p, m)).collect();
        assert_eq!(served, documented);
        assert_eq!(served.len(), endpoints().len(), "one method an endpoint");
        let ids: BTreeSet<String> = operations(&d)
            .iter()
            .map(|(p, m, op)| {
                let id = op["operationId"].as_str();
                id.unwrap_or_else(|| panic!("{m} {p}: no operationId"))
                    .into()
            })
            .collect();
        assert_eq!(ids.len(), served.len(), "operation ids are unique");
    }

    /// Every `$ref` under `v`.
    fn refs<'a>(v: &'a Value, out: &mut Vec<&'a str>) {
        match v {
            Value::Object(map) => {
                for (k, v) in map {
                    match (k.as_str(), v) {
                        ("$ref", Value::String(r)) => out.push(r),
                        _ => refs(v, out),
                    }
                }
            }
            Value::Array(items) => items.iter().for_each(|v| refs(v, out)),
            _ => {}
        }
    }

    #[test]
    fn the_document_is_openapi_3_1_json_and_every_ref_resolves() {
        let text = serde_json::to_string(&document()).unwrap();
        let d: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(d["openapi"], "3.1.0");
        assert_eq!(d["info"]["title"], "complex-yolo detection service");
        assert_eq!(d["info"]["version"], env!("CARGO_PKG_VERSION"));
        let mut all = Vec::new();
        refs(&d, &mut all);
        assert!(all.len() > 20, "{all:?}");
        for r in all {
            let target = r
                .strip_prefix('#')
                .filter(|t| t.starts_with("/components/"));
            let target = target.unwrap_or_else(|| panic!("{r} is not a local component"));
            assert!(d.pointer(target).is_some_and(Value::is_object), "{r}");
        }
        let schemes = d["components"]["securitySchemes"].as_object().unwrap();
        assert_eq!(schemes["apiKeyHeader"]["name"], API_KEY_HEADER);
        assert_eq!(schemes["apiKeyQuery"]["name"], KEY_QUERY_PARAM);
        for (path, method, op) in operations(&d) {
            for requirement in op["security"].as_array().into_iter().flatten() {
                for name in requirement.as_object().unwrap().keys() {
                    assert!(schemes.contains_key(name), "{method} {path}: {name}");
                }
            }
        }
    }

    /// The live-sensor states a client must tell apart are in the document: a frame's
    /// `status` (`waiting` before the first rotation), a sensor's `reception` (`silent`),
    /// the sensors in `/readyz`.
    #[test]
    fn sensor_states_are_documented() {
        let d: Value = serde_json::to_value(document()).unwrap();
        let schemas = &d["components"]["schemas"];
        let values = |name: &str| -> Vec<String> {
            let text = schemas[name].to_string();
            ["answered", "waiting", "receiving", "silent"]
                .into_iter()
                .filter(|v| text.contains(&format!("\"{v}\"")))
                .map(String::from)
                .collect()
        };
        assert_eq!(values("FrameStatus"), ["answered", "waiting"]);
        assert_eq!(values("Reception"), ["waiting", "receiving", "silent"]);
        let frame = &schemas["SensorFrame"]["properties"];
        assert!(
            frame["status"].to_string().contains("FrameStatus"),
            "{frame}"
        );
        let status = &schemas["SensorStatus"]["properties"];
        for field in ["reception", "since_last_packet_s", "silent_after_s"] {
            assert!(status[field].is_object(), "SensorStatus.{field}");
        }
        assert!(schemas["Status"]["properties"]["sensors"].is_object());
        // background=learn: the background's state, and each detection's source.
        assert!(
            status["background"]
                .to_string()
                .contains("BackgroundStatus")
        );
        let background = &schemas["BackgroundStatus"]["properties"];
        for field in [
            "state",
            "learned_fraction",
            "rotations",
            "foreground_fraction",
        ] {
            assert!(background[field].is_object(), "BackgroundStatus.{field}");
        }
        let states = schemas["BackgroundState"].to_string();
        assert!(
            states.contains("\"learning\"") && states.contains("\"ready\""),
            "{states}"
        );
        let detection = schemas["FrameDetection"].to_string();
        assert!(
            detection.contains("\"source\"") && detection.contains("\"static\""),
            "{detection}"
        );
        let detections = d["paths"]["/v1/sensors/{name}/detections"]["get"].to_string();
        assert!(detections.contains("waiting"), "{detections}");
    }

    #[test]
    fn error_kinds_come_from_the_table() {
        let d = document();
        let error = &d["components"]["schemas"]["Error"];
        let kinds: Vec<&str> = ErrorKind::iter().map(ErrorKind::as_str).collect();
        assert_eq!(
            error["properties"]["kind"]["enum"],
            serde_json::json!(kinds)
        );
        assert_eq!(error["required"], serde_json::json!(["error", "kind"]));
        let busy = &d["components"]["responses"]["Busy"];
        assert!(busy["headers"]["Retry-After"].is_object(), "{busy}");
    }

    #[test]
    fn security_names_the_role_the_guard_asks_for() {
        for (path, method, op) in operations(&document()) {
            let concrete = path.replace("{name}", "lidar");
            // With --protect-metrics: every route that can ask for a key.
            let role = auth::needed_role(&concrete, true);
            let what = format!("{method} {path}");
            let Some(role) = role else {
                assert!(op.get("security").is_none(), "{what} is open");
                continue;
            };
            let security = op["security"].as_array().unwrap();
            // Keys are optional (only with --api-key-file): the first requirement is empty.
            assert_eq!(security[0], serde_json::json!({}), "{what}");
            for requirement in &security[1..] {
                for scopes in requirement.as_object().unwrap().values() {
                    assert_eq!(scopes, &serde_json::json!([role.as_str()]), "{what}");
                }
            }
            let r = &op["responses"]["401"]["$ref"];
            assert_eq!(r, "#/components/responses/Error", "{what} 401");
            // The admin routes say why they answer 403 (off, or on the admin listener).
            let forbidden = &op["responses"]["403"];
            match role {
                crate::auth::Role::Admin => {
                    let schema = &forbidden["content"]["application/json"]["schema"]["$ref"];
                    assert_eq!(schema, "#/components/schemas/Error", "{what} 403");
                    let text = forbidden["description"].as_str().unwrap_or_default();
                    assert!(text.contains("admin listener"), "{what} 403: {text}");
                }
                _ => assert_eq!(
                    forbidden["$ref"], "#/components/responses/Error",
                    "{what} 403"
                ),
            }
        }
    }

    /// The property names of component schema `name` (through `allOf` and `$ref`).
    fn properties(d: &Value, name: &str, out: &mut BTreeSet<String>) {
        fn walk(d: &Value, schema: &Value, out: &mut BTreeSet<String>) {
            if let Some(r) = schema["$ref"].as_str() {
                let name = r.trim_start_matches("#/components/schemas/");
                walk(d, &d["components"]["schemas"][name], out);
            }
            for part in schema["allOf"].as_array().into_iter().flatten() {
                walk(d, part, out);
            }
            for key in schema["properties"]
                .as_object()
                .into_iter()
                .flatten()
                .map(|p| p.0)
            {
                out.insert(key.clone());
            }
        }
        let schema = &d["components"]["schemas"][name];
        assert!(schema.is_object(), "no schema {name}");
        walk(d, schema, out);
    }

    /// The README names the JSON fields as the server writes them: every field of the
    /// answers it describes is in a code span of it (`answered` for `detected` would fail).
    #[test]
    fn the_readme_names_every_field_of_the_answers() {
        let readme = include_str!("../../README.md");
        let words: BTreeSet<&str> = readme
            .split('`')
            .skip(1)
            .step_by(2)
            .flat_map(|span| span.split(|c: char| !(c.is_ascii_alphanumeric() || c == '_')))
            .collect();
        let d = document();
        for schema in [
            "DetectResponse",
            "Counts",
            "TimingsMs",
            "SensorList",
            "SensorEntry",
            "SensorFrame",
            "TrackedObject",
            "TrackEnd",
            "ZoneStatus",
            "ZoneCounts",
            "ZoneEvent",
            "ReloadReport",
            "ClientList",
            "Status",
        ] {
            let mut fields = BTreeSet::new();
            properties(&d, schema, &mut fields);
            assert!(!fields.is_empty(), "{schema} has no properties");
            for field in fields {
                assert!(
                    words.contains(field.as_str()),
                    "README does not name {schema}.{field}"
                );
            }
        }
    }

    #[test]
    fn frame_routes_document_their_media_types_headers_and_limits() {
        let d = document();
        for path in ["/v1/detect", "/detect", "/v1/render"] {
            let op = &d["paths"][path]["post"];
            let body = op["requestBody"]["content"].as_object().unwrap();
            let media: Vec<&String> = body.keys().collect();
            assert_eq!(media, [wire::FRAME_MEDIA_TYPE], "{path}");
            let headers = &op["responses"]["200"]["headers"];
            for name in wire::IDENTITY_HEADERS {
                let param = op["parameters"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .find(|p| p["name"] == name);
                assert_eq!(
                    param.map(|p| &p["in"]),
                    Some(&Value::from("header")),
                    "{path} {name}"
                );
                assert!(headers[name].is_object(), "{path} answers {name}");
            }
        }
        // A live sensor's frame: `x-capture-time` on `/v1/detect`, its refusals 404, 409, 421.
        for path in ["/v1/detect", "/detect"] {
            let op = &d["paths"][path]["post"];
            let params = op["parameters"].as_array().unwrap();
            let capture = params
                .iter()
                .find(|p| p["name"] == wire::CAPTURE_TIME_HEADER);
            assert_eq!(
                capture.map(|p| &p["in"]),
                Some(&Value::from("header")),
                "{path}"
            );
            let says = capture.unwrap()["description"].as_str().unwrap();
            assert!(
                says.contains("unknown_sensor")
                    && says.contains("served_elsewhere")
                    && says.contains("stale_frame"),
                "{says}"
            );
            for status in ["404", "409", "421"] {
                assert!(op["responses"][status].is_object(), "{path} {status}");
            }
        }
        let render = &d["paths"]["/v1/render"]["post"];
        assert!(
            render["responses"]["409"].is_null(),
            "/v1/render tracks nothing"
        );
        let png = &d["paths"]["/v1/render"]["post"]["responses"]["200"]["content"];
        assert!(png[wire::PNG_MEDIA_TYPE].is_object(), "{png}");
        let stream = &d["paths"]["/v1/sensors/{name}/stream"]["get"]["parameters"];
        let points = stream
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == "points");
        let max = points.map(|p| &p["schema"]["maximum"]);
        assert_eq!(
            max,
            Some(&Value::from(stream::MAX_CLOUD_POINTS)),
            "{stream}"
        );
    }

    #[test]
    fn the_documented_query_is_the_one_parsed() {
        let d = document();
        for (path, allow_format, want) in [
            ("/v1/detect", true, &["score", "nms", "cover", "format"][..]),
            ("/v1/render", false, &["score", "nms", "cover"][..]),
        ] {
            let params = d["paths"][path]["post"]["parameters"].as_array().unwrap();
            let query: Vec<_> = params.iter().filter(|p| p["in"] == "query").collect();
            let names: Vec<&str> = query.iter().filter_map(|p| p["name"].as_str()).collect();
            assert_eq!(names, want, "{path}");
            for p in query {
                let name = p["name"].as_str().unwrap();
                let values: Vec<String> = match p["schema"]["enum"].as_array() {
                    Some(values) => values.iter().map(|v| v.as_str().unwrap().into()).collect(),
                    None => vec!["0".into(), "0.5".into(), "1".into()],
                };
                for v in values {
                    let parsed =
                        frames::parse_query(&[(name.to_string(), v.clone())], allow_format);
                    assert!(parsed.is_ok(), "{path}: {name}={v}: {parsed:?}");
                }
            }
        }
    }
}
