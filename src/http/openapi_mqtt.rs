//! The MQTT messages in the OpenAPI document: the four JSON Schemas of
//! `docs/schema/mqtt-*.v1.json` (the same files, compiled in) as components
//! `MqttObjectsV1`, `MqttEventsV1`, `MqttZonesV1` and `MqttStatusV1`, and `SensorFrame`
//! pointing at them (`x-mqtt`), since each `objects` message restates a sensor frame's
//! answer. [`TRACK_TO_OBJECT`] and [`FRAME_TO_OBJECTS`] say which field becomes which;
//! the tests hold the document, the schema files and these tables together.

use serde_json::Value;

/// Component name and schema text of each MQTT message.
const SCHEMAS: [(&str, &str, &str); 4] = [
    (
        "MqttObjectsV1",
        "objects",
        include_str!("../../docs/schema/mqtt-objects.v1.json"),
    ),
    (
        "MqttEventsV1",
        "events",
        include_str!("../../docs/schema/mqtt-events.v1.json"),
    ),
    (
        "MqttZonesV1",
        "zones",
        include_str!("../../docs/schema/mqtt-zones.v1.json"),
    ),
    (
        "MqttStatusV1",
        "status",
        include_str!("../../docs/schema/mqtt-status.v1.json"),
    ),
];

#[cfg(test)]
/// A `TrackedObject` field (the HTTP, WebSocket and gRPC answer) → the `objects[]` field
/// of the MQTT message that carries it.
pub(super) const TRACK_TO_OBJECT: &[(&str, &str)] = &[
    ("track_id", "track_id"),
    ("class", "class"),
    ("score", "score"),
    ("x", "center"),
    ("y", "center"),
    ("z", "center"),
    ("l", "size"),
    ("w", "size"),
    ("h", "size"),
    ("yaw", "yaw"),
    ("velocity", "velocity"),
    ("age", "age"),
    ("hits", "hits"),
    ("source", "source"),
    ("static", "static"),
];

#[cfg(test)]
/// `objects[]` fields computed from others: `speed` (of `velocity`) and `track_uid` (the
/// instance epoch and `track_id`).
pub(super) const DERIVED_OBJECT_FIELDS: &[&str] = &["speed", "track_uid"];

#[cfg(test)]
/// A `SensorFrame` field → the `objects` message field that carries it.
pub(super) const FRAME_TO_OBJECTS: &[(&str, &str)] = &[
    ("sensor", "sensor"),
    ("sequence", "sequence"),
    ("received_unix_ms", "capture_unix_ms"),
    ("tracks", "objects"),
];

/// `v` with every local `#/$defs/…` reference made to point into component `name`, and
/// `$id` / `$schema` left out (the document is the base of its references).
fn rehome(v: &mut Value, name: &str) {
    match v {
        Value::Object(map) => {
            map.remove("$id");
            map.remove("$schema");
            for (k, v) in map.iter_mut() {
                match (k.as_str(), v) {
                    ("$ref", Value::String(r)) if r.starts_with("#/$defs/") => {
                        *r = format!("#/components/schemas/{name}{}", &r[1..]);
                    }
                    (_, v) => rehome(v, name),
                }
            }
        }
        Value::Array(items) => items.iter_mut().for_each(|v| rehome(v, name)),
        _ => {}
    }
}

#[cfg(test)]
/// The schema of MQTT message `kind` as in `docs/schema/` (`objects`, `events`, `zones`,
/// `status`).
pub(super) fn file_schema(kind: &str) -> Option<Value> {
    SCHEMAS
        .iter()
        .find(|(_, k, _)| *k == kind)
        .and_then(|(_, _, text)| serde_json::from_str(text).ok())
}

/// Adds the MQTT message schemas to `doc` and points `SensorFrame` at them.
pub(super) fn add(doc: &mut Value) {
    let Some(schemas) = doc
        .pointer_mut("/components/schemas")
        .and_then(Value::as_object_mut)
    else {
        return;
    };
    for (name, kind, text) in SCHEMAS {
        let Ok(mut schema) = serde_json::from_str::<Value>(text) else {
            continue;
        };
        rehome(&mut schema, name);
        if let Some(map) = schema.as_object_mut() {
            let d = map.get("description").and_then(Value::as_str).unwrap_or("");
            let d = format!("{d} (docs/schema/mqtt-{kind}.v1.json)");
            map.insert("description".into(), d.into());
        }
        schemas.insert(name.to_string(), schema);
    }
    if let Some(frame) = schemas
        .get_mut("SensorFrame")
        .and_then(Value::as_object_mut)
    {
        let r = |name: &str| serde_json::json!({ "$ref": format!("#/components/schemas/{name}") });
        frame.insert(
            "x-mqtt".into(),
            serde_json::json!({
                "objects": r("MqttObjectsV1"),
                "events": r("MqttEventsV1"),
                "zones": r("MqttZonesV1"),
                "status": r("MqttStatusV1"),
            }),
        );
        let d = frame
            .get("description")
            .and_then(Value::as_str)
            .unwrap_or("");
        let d = format!(
            "{d}\n\nWith `cyolo serve --mqtt-url`, each answered frame of a live sensor is also \
             published as an MQTT `objects` message (MqttObjectsV1: `tracks` as `objects`, \
             `received_unix_ms` as `capture_unix_ms`, each track's box as `center`, `size`, \
             `yaw`, plus `speed` and `track_uid`), its `zone_events` as an `events` message \
             (MqttEventsV1); `zones` and `status` (MqttZonesV1, MqttStatusV1) are sent on \
             their own clock. See docs/mqtt.md."
        );
        frame.insert("description".into(), d.into());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    /// Property names of component `name`, through `$ref` and `allOf`.
    fn props(d: &Value, schema: &Value, out: &mut BTreeSet<String>) {
        if let Some(r) = schema["$ref"].as_str() {
            let name = r.trim_start_matches("#/components/schemas/");
            props(d, &d["components"]["schemas"][name], out);
        }
        // A flattened field is an `allOf` part, an inlined one a one-branch `oneOf`.
        for key in ["allOf", "oneOf"] {
            for part in schema[key].as_array().into_iter().flatten() {
                props(d, part, out);
            }
        }
        out.extend(
            schema["properties"]
                .as_object()
                .into_iter()
                .flatten()
                .map(|p| p.0.clone()),
        );
    }

    fn component(d: &Value, name: &str) -> BTreeSet<String> {
        let mut out = BTreeSet::new();
        props(d, &d["components"]["schemas"][name], &mut out);
        assert!(!out.is_empty(), "{name}");
        out
    }

    #[test]
    fn the_document_carries_the_mqtt_schemas_and_the_frame_points_at_them() {
        let d = super::super::openapi::document();
        for (name, kind, _) in SCHEMAS {
            let embedded = &d["components"]["schemas"][name];
            let file = file_schema(kind).unwrap();
            assert_eq!(
                embedded["properties"].as_object().map(|p| p.len()),
                file["properties"].as_object().map(|p| p.len()),
                "{name}"
            );
            assert_eq!(embedded["required"], file["required"], "{name}");
            assert!(embedded.get("$id").is_none(), "{name}");
            let text = embedded.to_string();
            assert!(
                !text.contains("\"#/$defs/"),
                "{name}: a $ref left pointing at the file"
            );
        }
        let mqtt = &d["components"]["schemas"]["SensorFrame"]["x-mqtt"];
        assert_eq!(
            mqtt["objects"]["$ref"],
            "#/components/schemas/MqttObjectsV1"
        );
        assert!(
            d["components"]["schemas"]["SensorFrame"]["description"]
                .as_str()
                .unwrap()
                .contains("MqttObjectsV1")
        );
    }

    /// A field added to a sensor frame's tracks or to the MQTT object, on one side only,
    /// fails here until the tables (and docs/mqtt.md) say how it maps.
    #[test]
    fn a_sensor_frame_and_the_objects_message_agree_field_by_field() {
        let d = super::super::openapi::document();
        let track = component(&d, "TrackedObject");
        let mapped: BTreeSet<String> = TRACK_TO_OBJECT.iter().map(|(t, _)| t.to_string()).collect();
        assert_eq!(track, mapped, "TrackedObject fields vs TRACK_TO_OBJECT");
        let objects = &d["components"]["schemas"]["MqttObjectsV1"];
        let object: BTreeSet<String> = objects["$defs"]["object"]["properties"]
            .as_object()
            .unwrap()
            .keys()
            .cloned()
            .collect();
        let carried: BTreeSet<String> = TRACK_TO_OBJECT
            .iter()
            .map(|(_, o)| o.to_string())
            .chain(DERIVED_OBJECT_FIELDS.iter().map(|s| s.to_string()))
            .collect();
        assert_eq!(object, carried, "MQTT object fields vs the tables");
        let frame = component(&d, "SensorFrame");
        let message = component(&d, "MqttObjectsV1");
        for (f, m) in FRAME_TO_OBJECTS {
            assert!(frame.contains(*f), "SensorFrame.{f}");
            assert!(message.contains(*m), "MqttObjectsV1.{m}");
        }
    }

    /// The example `objects` message of docs/mqtt.md is valid against the schema.
    #[test]
    fn the_documented_example_validates() {
        let doc = include_str!("../../docs/mqtt.md");
        let start = doc.find("```json\n").unwrap() + 8;
        let end = start + doc[start..].find("```").unwrap();
        let example: Value = serde_json::from_str(&doc[start..end]).unwrap();
        let v = jsonschema::validator_for(&file_schema("objects").unwrap()).unwrap();
        let errors: Vec<String> = v.iter_errors(&example).map(|e| e.to_string()).collect();
        assert!(errors.is_empty(), "{errors:?}");
        let mut bad = example.clone();
        bad["objects"][0]["track_uid"] = "17".into();
        assert!(!v.is_valid(&bad), "a track_uid without its epoch");
    }
}
