//! Publishing to an MQTT broker (`cyolo serve --mqtt-url`): one more subscriber of each
//! live sensor's answers, like the WebSocket and gRPC `Subscribe`. Per sensor and
//! answered rotation, `<prefix>/<sensor>/objects` (QoS 0) and, when zones saw something,
//! `…/events` (QoS 1); every few seconds the retained `…/zones` (QoS 1); on each
//! connection the retained `…/status` `online`, with `offline` as the last will. The
//! messages are JSON, versioned, documented in `docs/mqtt.md` with JSON Schemas in
//! `docs/schema/`.
//!
//! A broker that is down or slow never slows the detector: each sensor's link reads the
//! sensor's broadcast on its own (falling behind skips rotations, counted), queues into a
//! bounded [`outbox::Outbox`] that drops its oldest message when full (counted), and
//! reconnects with backoff, resending what a lost connection held.
//!
//! * [`config`]: the flags checked: broker URL, credentials, TLS, topic layout, bounds;
//! * [`message`]: the messages (serde types);
//! * [`outbox`]: the bounded queue;
//! * [`client`]: one sensor's link (feeder, drainer, connection);
//! * [`metrics`]: the `cyolo_mqtt_*` series.

pub mod client;
pub mod config;
pub mod message;
pub mod metrics;
pub mod outbox;

pub use client::{Link, LinkHealth, ModelFn};
pub use config::{ConfigError, MqttConfig, MqttSettings, TopicKind, Topics};
pub use metrics::PublishMetrics;

use crate::pipeline::Pipeline;
use crate::sensor::SensorHub;
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::Arc;
use tokio::sync::watch;

/// The publisher's state for `/readyz` (never a reason for 503).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PublisherStatus {
    /// The broker, `mqtt://HOST:PORT` or `mqtts://…`.
    pub broker: String,
    /// Whether every sensor's connection is up.
    pub connected: bool,
    /// Each sensor's connection.
    pub sensors: BTreeMap<String, LinkStatus>,
}

/// One sensor's connection.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LinkStatus {
    /// Whether it is up.
    pub connected: bool,
    /// The last connection error (kept after a reconnect), if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub last_error: Option<String>,
}

/// Why the publisher could not start.
#[derive(Debug, thiserror::Error)]
pub enum PublishError {
    /// Its series could not be registered.
    #[error("MQTT metrics: {0}")]
    Metrics(#[from] prometheus::Error),
}

/// What reads the links' health, shared with `/readyz`.
#[derive(Debug, Clone)]
pub struct PublisherHealth {
    broker: String,
    links: Vec<(String, Arc<LinkHealth>)>,
}

impl PublisherHealth {
    /// The status now.
    pub fn status(&self) -> PublisherStatus {
        let sensors: BTreeMap<_, _> = self
            .links
            .iter()
            .map(|(name, h)| {
                let s = LinkStatus {
                    connected: h.connected(),
                    last_error: h.last_error(),
                };
                (name.clone(), s)
            })
            .collect();
        PublisherStatus {
            broker: self.broker.clone(),
            connected: sensors.values().all(|s| s.connected),
            sensors,
        }
    }
}

/// The running publisher: one link per sensor of the hub.
#[derive(Debug)]
pub struct Publisher {
    stop: watch::Sender<bool>,
    links: Vec<Link>,
    health: PublisherHealth,
}

/// The model in service of `pipeline`, as the `status` message names it.
pub fn model_of(pipeline: &Arc<Pipeline>) -> ModelFn {
    let pipeline = pipeline.clone();
    Arc::new(move || {
        let meta = pipeline.meta();
        message::ModelInfo {
            name: meta.name.clone(),
            version: meta.version.clone(),
        }
    })
}

impl Publisher {
    /// The series of `hub`'s sensors in `registry` (call once, before [`start`](Self::start)).
    pub fn metrics(
        registry: &prometheus::Registry,
        hub: &SensorHub,
    ) -> Result<PublishMetrics, PublishError> {
        Ok(PublishMetrics::register(
            registry,
            hub.sensors().iter().map(|s| s.name()),
        )?)
    }

    /// Starts a link for every sensor of `hub` on the current tokio runtime; they connect
    /// in the background (a broker that is not there yet is retried with backoff).
    pub fn start(
        config: &MqttConfig,
        hub: &SensorHub,
        model: ModelFn,
        metrics: PublishMetrics,
    ) -> Publisher {
        let (stop, stop_rx) = watch::channel(false);
        let links: Vec<Link> = hub
            .sensors()
            .iter()
            .map(|s| {
                client::spawn(
                    config,
                    s.clone(),
                    model.clone(),
                    metrics.clone(),
                    stop_rx.clone(),
                )
            })
            .collect();
        tracing::info!(
            broker = %config.url,
            prefix = %config.prefix,
            sensors = links.len(),
            queue = config.queue,
            "MQTT publishing"
        );
        let health = PublisherHealth {
            broker: config.url.to_string(),
            links: links
                .iter()
                .map(|l| (l.sensor.clone(), l.health.clone()))
                .collect(),
        };
        Publisher {
            stop,
            links,
            health,
        }
    }

    /// Its health, for `/readyz`.
    pub fn health(&self) -> PublisherHealth {
        self.health.clone()
    }

    /// Stops: what the sensors answered is queued, sent within
    /// [`client::FLUSH_TIMEOUT`] if the broker is there, then `offline` and a clean
    /// disconnect.
    pub async fn stop(self) {
        self.stop.send_replace(true);
        for l in self.links {
            l.join().await;
        }
    }
}
