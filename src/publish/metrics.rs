//! The publisher's Prometheus series, registered in the service's registry:
//!
//! | metric | type | labels |
//! |---|---|---|
//! | `cyolo_mqtt_published_total` | counter | `sensor`, `topic_kind` (`objects`, `events`, `zones`, `status`): messages handed to a live connection |
//! | `cyolo_mqtt_dropped_total` | counter | `sensor`, `reason` (`lagged`: rotations the publisher fell behind on; `queue_full`: the oldest queued message made room; `shutdown`: still queued at exit) |
//! | `cyolo_mqtt_connected` | gauge | `sensor`: 1 while connected to the broker |
//! | `cyolo_mqtt_connection_errors_total` | counter | `sensor`, `reason` (`bad_credentials`, `not_authorized`, `refused`, `tls`, `timeout`, `network`, `protocol`) |
//! | `cyolo_mqtt_queue_depth` | gauge | `sensor`: messages waiting in its queue |

use super::config::TopicKind;
use prometheus::{IntCounterVec, IntGaugeVec, Opts, Registry};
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
        };
        registry.register(Box::new(m.published.clone()))?;
        registry.register(Box::new(m.dropped.clone()))?;
        registry.register(Box::new(m.connected.clone()))?;
        registry.register(Box::new(m.errors.clone()))?;
        registry.register(Box::new(m.depth.clone()))?;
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

    /// The queue holds `n` messages.
    pub fn set_depth(&self, sensor: &str, n: usize) {
        self.depth.with_label_values(&[sensor]).set(n as i64);
    }
}
