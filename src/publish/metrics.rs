//! The publisher's Prometheus series, registered in the service's registry:
//!
//! | metric | type | labels |
//! |---|---|---|
//! | `cyolo_mqtt_published_total` | counter | `sensor`, `topic_kind` (`objects`, `events`, `zones`, `status`): messages handed to a live connection |
//! | `cyolo_mqtt_dropped_total` | counter | `sensor`, `reason` (`lagged`: rotations the publisher fell behind on; `queue_full`: the oldest queued message made room; `shutdown`: still queued at exit) |
//! | `cyolo_mqtt_connected` | gauge | `sensor`: 1 while connected to the broker |
//! | `cyolo_mqtt_connection_errors_total` | counter | `sensor`, `reason` (`bad_credentials`, `not_authorized`, `refused`, `tls`, `timeout`, `network`, `protocol`) |
//! | `cyolo_mqtt_queue_depth` | gauge | `sensor`: messages waiting in its queue |
//! | `cyolo_mqtt_objects_delay_seconds` | histogram | from a rotation's capture time (its last packet) to its `objects` message handed to the broker connection |

use super::config::TopicKind;
use prometheus::{Histogram, HistogramOpts, IntCounterVec, IntGaugeVec, Opts, Registry};
use strum::IntoEnumIterator;

/// Why a message was not published.
#[derive(Debug, Clone, Copy, PartialEq, Eq, strum::EnumIter, strum::IntoStaticStr)]
#[strum(serialize_all = "snake_case")]
pub enum DropReason {
    /// The publisher read the sensor's answers too slowly and skipped some.
    Lagged,
    /// The queue was full (broker down or slow): the oldest message made room.
    QueueFull,
    /// Still queued when the service stopped.
    Shutdown,
}

/// Why a connection attempt or a connection failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, strum::EnumIter, strum::IntoStaticStr)]
#[strum(serialize_all = "snake_case")]
pub enum ConnectionErrorKind {
    /// The broker refused the user name or password.
    BadCredentials,
    /// The broker refused this client.
    NotAuthorized,
    /// Another refusal (protocol version, client ID, server unavailable).
    Refused,
    /// The TLS handshake failed (certificate not trusted, wrong name, …).
    Tls,
    /// Connecting or a flush took too long.
    Timeout,
    /// The TCP connection failed or was lost.
    Network,
    /// The broker broke the protocol.
    Protocol,
}

/// The publisher's series.
#[derive(Debug, Clone)]
pub struct PublishMetrics {
    published: IntCounterVec,
    dropped: IntCounterVec,
    connected: IntGaugeVec,
    errors: IntCounterVec,
    depth: IntGaugeVec,
    delay: Histogram,
}

impl PublishMetrics {
    /// Creates the series in `registry`, each sensor of `sensors` at 0 for every label.
    pub fn register<'a>(
        registry: &Registry,
        sensors: impl IntoIterator<Item = &'a str>,
    ) -> Result<Self, prometheus::Error> {
        let counter = |n: &str, help: &str, label: &str| {
            IntCounterVec::new(
                Opts::new(format!("cyolo_mqtt_{n}"), help),
                &["sensor", label],
            )
        };
        let gauge = |n: &str, help: &str| {
            IntGaugeVec::new(Opts::new(format!("cyolo_mqtt_{n}"), help), &["sensor"])
        };
        let m = PublishMetrics {
            published: counter(
                "published_total",
                "MQTT messages handed to a live broker connection, by topic kind.",
                "topic_kind",
            )?,
            dropped: counter(
                "dropped_total",
                "MQTT messages not published, by reason.",
                "reason",
            )?,
            connected: gauge("connected", "1 while connected to the MQTT broker.")?,
            errors: counter(
                "connection_errors_total",
                "Failed MQTT connection attempts and lost connections, by reason.",
                "reason",
            )?,
            depth: gauge(
                "queue_depth",
                "MQTT messages waiting in the sensor's queue.",
            )?,
            delay: Histogram::with_opts(
                HistogramOpts::new(
                    "cyolo_mqtt_objects_delay_seconds",
                    "From a rotation's capture time (its last packet; a pushed frame's own \
                     capture time) to its objects message handed to the broker connection \
                     (wall clock, ms resolution).",
                )
                .buckets(crate::metrics::DURATION_BUCKETS.to_vec()),
            )?,
        };
        registry.register(Box::new(m.published.clone()))?;
        registry.register(Box::new(m.dropped.clone()))?;
        registry.register(Box::new(m.connected.clone()))?;
        registry.register(Box::new(m.errors.clone()))?;
        registry.register(Box::new(m.depth.clone()))?;
        registry.register(Box::new(m.delay.clone()))?;
        for s in sensors {
            for k in TopicKind::iter() {
                m.published.with_label_values(&[s, k.into()]);
            }
            for r in DropReason::iter() {
                m.dropped.with_label_values(&[s, r.into()]);
            }
            for r in ConnectionErrorKind::iter() {
                m.errors.with_label_values(&[s, r.into()]);
            }
            m.connected.with_label_values(&[s]).set(0);
            m.depth.with_label_values(&[s]).set(0);
        }
        Ok(m)
    }

    /// One message of `kind` handed to the connection.
    pub fn published(&self, sensor: &str, kind: TopicKind) {
        self.published
            .with_label_values(&[sensor, kind.into()])
            .inc();
    }

    /// `n` messages dropped for `reason`.
    pub fn dropped(&self, sensor: &str, reason: DropReason, n: u64) {
        if n > 0 {
            self.dropped
                .with_label_values(&[sensor, reason.into()])
                .inc_by(n);
        }
    }

    /// The connection went up or down.
    pub fn set_connected(&self, sensor: &str, up: bool) {
        self.connected
            .with_label_values(&[sensor])
            .set(i64::from(up));
    }

    /// A connection attempt or a connection failed.
    pub fn connection_error(&self, sensor: &str, kind: ConnectionErrorKind) {
        self.errors.with_label_values(&[sensor, kind.into()]).inc();
    }

    /// An `objects` message captured at `captured_unix_ms` was handed to the connection now.
    pub fn objects_delay(&self, captured_unix_ms: u64) {
        let now_ms = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64() * 1000.0);
        // A pushed frame's capture time may lie ahead of this clock: no negative delay.
        self.delay
            .observe((now_ms - captured_unix_ms as f64).max(0.0) / 1000.0);
    }

    /// The queue holds `n` messages.
    pub fn set_depth(&self, sensor: &str, n: usize) {
        self.depth.with_label_values(&[sensor]).set(n as i64);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prometheus::Encoder;

    fn now_ms() -> u64 {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_millis() as u64
    }

    #[test]
    fn the_objects_delay_runs_from_the_capture_time_and_is_never_negative() {
        let registry = Registry::new();
        let m = PublishMetrics::register(&registry, ["a"]).unwrap();
        m.objects_delay(now_ms() - 5_000);
        // A pushed frame captured ahead of this clock counts as no delay.
        m.objects_delay(now_ms() + 10_000);
        let mut buf = Vec::new();
        let families = registry.gather();
        prometheus::TextEncoder::new()
            .encode(&families, &mut buf)
            .unwrap();
        let text = String::from_utf8(buf).unwrap();
        assert!(
            text.contains("cyolo_mqtt_objects_delay_seconds_count 2"),
            "{text}"
        );
        assert!(
            text.contains("cyolo_mqtt_objects_delay_seconds_bucket{le=\"0.0001\"} 1"),
            "{text}"
        );
        assert!(
            text.contains("cyolo_mqtt_objects_delay_seconds_bucket{le=\"2\"} 1"),
            "{text}"
        );
        let sum: f64 = text
            .lines()
            .find_map(|l| l.strip_prefix("cyolo_mqtt_objects_delay_seconds_sum "))
            .unwrap()
            .parse()
            .unwrap();
        assert!((5.0..6.0).contains(&sum), "{sum}");
    }
}
