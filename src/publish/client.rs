//! One sensor's MQTT link: a feeder that turns the sensor's answers into messages in its
//! [`Outbox`], a drainer that hands them to the connection while it is up, and the
//! connection task that drives the client's event loop, reconnects with backoff and
//! keeps what was in flight across a reconnect. Each sensor has its own connection, so
//! its `status` topic has its own last will.

use super::config::{MqttConfig, TopicKind, Topics};
use super::message::{ModelInfo, Source, State};
use super::metrics::{ConnectionErrorKind, DropReason, PublishMetrics};
use super::outbox::{Message, Outbox};
use crate::sensor::Next;
use crate::sensor::SensorState;
use rumqttc::{
    AsyncClient, ConnectReturnCode, ConnectionError, Event, EventLoop, Incoming, LastWill,
    MqttOptions, Outgoing, Publish, QoS, Request, StateError, TlsConfiguration, Transport,
};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::watch;
use tokio::task::JoinHandle;

/// The first wait before a reconnect; it doubles up to [`MAX_BACKOFF`].
pub const MIN_BACKOFF: Duration = Duration::from_millis(250);
/// The longest wait between two connection attempts.
pub const MAX_BACKOFF: Duration = Duration::from_secs(5);
/// How long a stopping link may take to send what is queued.
pub const FLUSH_TIMEOUT: Duration = Duration::from_secs(3);
/// Requests between the drainer and the event loop (the queue proper is the outbox).
const CLIENT_CHANNEL: usize = 16;
/// Unacknowledged QoS 1 messages on the wire.
const INFLIGHT: u16 = 32;
/// Largest MQTT packet either way (a busy rotation's objects are tens of kB).
const MAX_PACKET: usize = 1 << 20;

/// The model in service, read at each connection (the model may be reloaded).
pub type ModelFn = Arc<dyn Fn() -> ModelInfo + Send + Sync>;

/// What the publisher knows of one link, for `/readyz`.
#[derive(Debug, Default)]
pub struct LinkHealth {
    connected: AtomicBool,
    last_error: Mutex<Option<String>>,
}

impl LinkHealth {
    /// Whether the link is connected now.
    pub fn connected(&self) -> bool {
        self.connected.load(Ordering::Relaxed)
    }

    /// The last connection error, if any (kept after a reconnect).
    pub fn last_error(&self) -> Option<String> {
        self.last_error
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    fn set_error(&self, e: String) {
        *self.last_error.lock().unwrap_or_else(|e| e.into_inner()) = Some(e);
    }
}

/// A running link's tasks.
#[derive(Debug)]
pub struct Link {
    /// The sensor.
    pub sensor: String,
    /// Its state for `/readyz`.
    pub health: Arc<LinkHealth>,
    tasks: Vec<JoinHandle<()>>,
}

impl Link {
    /// Waits for its tasks (after the publisher's stop signal).
    pub async fn join(self) {
        for t in self.tasks {
            let _ = t.await;
        }
    }
}

/// What the three tasks share.
struct Shared {
    sensor: String,
    topics: Topics,
    source: Source,
    outbox: Outbox,
    metrics: PublishMetrics,
    health: Arc<LinkHealth>,
}

impl Shared {
    fn push(&self, kind: TopicKind, payload: Vec<u8>, captured_unix_ms: Option<u64>) {
        let (qos, retain) = match kind {
            TopicKind::Objects => (QoS::AtMostOnce, false),
            TopicKind::Events => (QoS::AtLeastOnce, false),
            TopicKind::Zones | TopicKind::Status => (QoS::AtLeastOnce, true),
        };
        let topic = match kind {
            TopicKind::Objects => &self.topics.objects,
            TopicKind::Events => &self.topics.events,
            TopicKind::Zones => &self.topics.zones,
            TopicKind::Status => &self.topics.status,
        };
        let m = Message {
            kind,
            topic: topic.clone(),
            payload,
            qos,
            retain,
            captured_unix_ms,
        };
        if self.outbox.push(m).is_some() {
            self.metrics.dropped(&self.sensor, DropReason::QueueFull, 1);
        }
        self.metrics.set_depth(&self.sensor, self.outbox.len());
    }
}

fn json<T: serde::Serialize>(v: &T) -> Vec<u8> {
    // Our message types always serialise (no maps with non-string keys, no NaN keys).
    serde_json::to_vec(v).unwrap_or_default()
}

/// A random-enough suffix for the client ID (two instances never take over each other's
/// connection).
fn client_suffix() -> String {
    format!("{:08x}", rand::random::<u32>())
}

/// Starts the link of `sensor`: its tasks run until `stop` turns true and what is queued
/// is sent (at most [`FLUSH_TIMEOUT`]).
pub fn spawn(
    config: &MqttConfig,
    sensor: Arc<SensorState>,
    model: ModelFn,
    metrics: PublishMetrics,
    stop: watch::Receiver<bool>,
) -> Link {
    let name = sensor.name().to_string();
    let source = Source {
        site: config.site.clone(),
        sensor: name.clone(),
        pose: (&sensor.spec().pose).into(),
        epoch: crate::sensor::shard::instance_epoch(),
    };
    let client_id = format!("cyolo-{}-{}-{}", config.site, name, client_suffix());
    let health = Arc::new(LinkHealth::default());
    let shared = Arc::new(Shared {
        sensor: name.clone(),
        topics: config.topics(&name),
        source,
        outbox: Outbox::new(config.queue),
        metrics,
        health: health.clone(),
    });
    let will = json(&shared.source.status(
        State::Offline,
        Some("connection_lost"),
        None,
        &client_id,
    ));
    let mut options = MqttOptions::new(&client_id, &config.url.host, config.url.port);
    options
        .set_keep_alive(Duration::from_secs(15))
        .set_clean_session(true)
        .set_inflight(INFLIGHT)
        .set_max_packet_size(MAX_PACKET, MAX_PACKET)
        .set_last_will(LastWill::new(
            &shared.topics.status,
            will,
            QoS::AtLeastOnce,
            true,
        ));
    if let Some(c) = &config.credentials {
        options.set_credentials(&c.username, c.password.clone().unwrap_or_default());
    }
    if let Some(tls) = &config.tls {
        options.set_transport(Transport::tls_with_config(TlsConfiguration::Rustls(
            tls.clone(),
        )));
    }
    let (client, mut eventloop) = AsyncClient::new(options, CLIENT_CHANNEL);
    let mut net = eventloop.network_options();
    net.set_connection_timeout(5);
    // Nagle's algorithm would hold a message written while the previous one is not yet
    // acknowledged (an `events` message right after its `objects`) until the broker's
    // delayed ACK, up to ~40 ms; the event loop writes what is queued in one go, so no
    // flood of small segments comes of setting TCP_NODELAY.
    net.set_tcp_nodelay(!config.nagle);
    eventloop.set_network_options(net);
    let (up_tx, up_rx) = watch::channel(false);
    let (done_tx, done_rx) = watch::channel(false);
    let broker = config.url.to_string();
    let tasks = vec![
        tokio::spawn(feed(
            shared.clone(),
            sensor,
            config.zones_interval,
            stop.clone(),
        )),
        tokio::spawn(drain(
            shared.clone(),
            client.clone(),
            up_rx,
            stop.clone(),
            done_tx,
            client_id.clone(),
        )),
        tokio::spawn(connect(
            shared,
            (client, eventloop),
            broker,
            client_id,
            model,
            up_tx,
            done_rx,
            stop,
        )),
    ];
    Link {
        sensor: name,
        health,
        tasks,
    }
}

/// The sensor's answers and the zones timer → the outbox, until the sensor stops or the
/// stop signal (what the broadcast still holds is read first).
async fn feed(
    shared: Arc<Shared>,
    sensor: Arc<SensorState>,
    zones_every: Duration,
    mut stop: watch::Receiver<bool>,
) {
    let mut sub = sensor.subscription();
    let mut zones = tokio::time::interval(zones_every);
    zones.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut last_sequence = None;
    loop {
        tokio::select! {
            next = sub.next(&mut stop) => match next {
                Next::Frame(frame, skipped) => {
                    shared.metrics.dropped(&shared.sensor, DropReason::Lagged, skipped);
                    last_sequence = Some(frame.sequence);
                    let objects = json(&shared.source.objects(&frame));
                    shared.push(TopicKind::Objects, objects, Some(frame.received_unix_ms));
                    if let Some(events) = shared.source.events(&frame) {
                        shared.push(TopicKind::Events, json(&events), None);
                    }
                }
                Next::SensorStopped | Next::Stopped => break,
            },
            _ = zones.tick() => {
                let msg = shared.source.zones(last_sequence, &sensor.zone_statuses());
                shared.push(TopicKind::Zones, json(&msg), None);
            }
        }
    }
    // The final counts, so that the retained message is the last word.
    let msg = shared.source.zones(last_sequence, &sensor.zone_statuses());
    shared.push(TopicKind::Zones, json(&msg), None);
    shared.outbox.close();
}

/// Resolves [`FLUSH_TIMEOUT`] after `stop` turns true.
async fn flush_deadline(mut stop: watch::Receiver<bool>) {
    let _ = stop.wait_for(|s| *s).await;
    tokio::time::sleep(FLUSH_TIMEOUT).await;
}

/// The outbox → the connection, while it is up; at the end the `offline` status and a
/// clean disconnect.
async fn drain(
    shared: Arc<Shared>,
    client: AsyncClient,
    mut up: watch::Receiver<bool>,
    stop: watch::Receiver<bool>,
    done: watch::Sender<bool>,
    client_id: String,
) {
    let deadline = flush_deadline(stop);
    tokio::pin!(deadline);
    let mut held = None;
    loop {
        let m = match held.take() {
            Some(m) => m,
            None => tokio::select! {
                m = shared.outbox.pop() => match m {
                    Some(m) => m,
                    None => break,
                },
                _ = &mut deadline => break,
            },
        };
        shared
            .metrics
            .set_depth(&shared.sensor, shared.outbox.len());
        let ready = tokio::select! {
            r = up.wait_for(|u| *u) => r.is_ok(),
            _ = &mut deadline => false,
        };
        if !ready {
            held = Some(m);
            break;
        }
        let kind = m.kind;
        let sent = tokio::select! {
            r = client.publish(m.topic.clone(), m.qos, m.retain, m.payload.clone()) => r.is_ok(),
            _ = &mut deadline => false,
        };
        if !sent {
            held = Some(m);
            break;
        }
        shared.metrics.published(&shared.sensor, kind);
        if let Some(t) = m.captured_unix_ms {
            shared.metrics.objects_delay(t);
        }
    }
    let left = shared.outbox.clear() + usize::from(held.is_some());
    shared
        .metrics
        .dropped(&shared.sensor, DropReason::Shutdown, left as u64);
    shared.metrics.set_depth(&shared.sensor, 0);
    if left > 0 {
        tracing::warn!(
            sensor = %shared.sensor,
            left,
            "MQTT: stopping with messages not sent (broker unreachable)"
        );
    }
    if *up.borrow() {
        let offline = shared
            .source
            .status(State::Offline, Some("shutdown"), None, &client_id);
        let t = Duration::from_secs(1);
        let status = client.publish(
            shared.topics.status.clone(),
            QoS::AtLeastOnce,
            true,
            json(&offline),
        );
        if matches!(tokio::time::timeout(t, status).await, Ok(Ok(()))) {
            shared.metrics.published(&shared.sensor, TopicKind::Status);
        }
        let _ = tokio::time::timeout(t, client.disconnect()).await;
    }
    let _ = done.send(true);
}

/// What kind of failure `e` is, and a sentence for the log.
fn classify(e: &ConnectionError, user: Option<&str>) -> (ConnectionErrorKind, String) {
    use ConnectionErrorKind as K;
    let tls_inside = |io: &std::io::Error| {
        io.get_ref()
            .is_some_and(|inner| inner.downcast_ref::<rustls::Error>().is_some())
    };
    match e {
        ConnectionError::ConnectionRefused(code) => match code {
            ConnectReturnCode::BadUserNamePassword => (
                K::BadCredentials,
                format!(
                    "the broker refused the user name or password (user {user:?}; check \
                     --mqtt-username and --mqtt-password-file)"
                ),
            ),
            ConnectReturnCode::NotAuthorized => (
                K::NotAuthorized,
                format!(
                    "the broker refused the connection as not authorised (user {user:?}: \
                     wrong password, or no access; check --mqtt-username and \
                     --mqtt-password-file)"
                ),
            ),
            other => (
                K::Refused,
                format!("the broker refused the connection: {other:?}"),
            ),
        },
        ConnectionError::Tls(t) => (
            K::Tls,
            format!("TLS: {t} (check --mqtt-ca-file and the host name in --mqtt-url)"),
        ),
        ConnectionError::Io(io) if tls_inside(io) => (
            K::Tls,
            format!("TLS: {io} (check --mqtt-ca-file and the host name in --mqtt-url)"),
        ),
        ConnectionError::NetworkTimeout | ConnectionError::FlushTimeout => {
            (K::Timeout, e.to_string())
        }
        ConnectionError::Io(_)
        | ConnectionError::MqttState(StateError::Io(_) | StateError::ConnectionAborted) => {
            (K::Network, e.to_string())
        }
        _ => (K::Protocol, e.to_string()),
    }
}

/// Writes out what the drainer queued last (`offline`, the disconnect) and reads until the
/// broker closes the connection, at most a second. Closing first would lose the
/// disconnect: our socket would reset on the broker's late PUBACK, the broker would drop
/// what it had not read yet and send the last will (`connection_lost`) instead.
async fn until_closed(eventloop: &mut EventLoop) {
    let closed = async { while eventloop.poll().await.is_ok() {} };
    let _ = tokio::time::timeout(Duration::from_secs(1), closed).await;
}

/// Drives the event loop: connects, reconnects with backoff, sends `online` first on
/// every connection and resends what a lost connection had in flight.
#[allow(clippy::too_many_arguments)]
async fn connect(
    shared: Arc<Shared>,
    // A handle kept here: the requests channel stays open until the connection is closed
    // (else the event loop would end on `RequestsDone` before the broker's last answers).
    (_client, mut eventloop): (AsyncClient, EventLoop),
    broker: String,
    client_id: String,
    model: ModelFn,
    up: watch::Sender<bool>,
    mut done: watch::Receiver<bool>,
    mut stop: watch::Receiver<bool>,
) {
    let sensor = shared.sensor.clone();
    let user = eventloop.mqtt_options.credentials().map(|l| l.username);
    let mut saved: VecDeque<Publish> = VecDeque::new();
    let mut backoff = MIN_BACKOFF;
    let mut last_logged: Option<String> = None;
    let mut down_since: Option<Instant> = None;
    let set_up = |on: bool| {
        shared.health.connected.store(on, Ordering::Relaxed);
        shared.metrics.set_connected(&sensor, on);
        up.send_replace(on);
    };
    loop {
        let event = tokio::select! {
            biased;
            _ = done.wait_for(|d| *d) => None,
            e = eventloop.poll() => Some(e),
        };
        let Some(event) = event else {
            // The drainer is done and, if connected, queued `offline` and a disconnect.
            if *up.borrow() {
                until_closed(&mut eventloop).await;
            }
            break;
        };
        match event {
            Ok(Event::Incoming(Incoming::ConnAck(_))) => {
                backoff = MIN_BACKOFF;
                last_logged = None;
                let online = shared
                    .source
                    .status(State::Online, None, Some(model()), &client_id);
                let mut status =
                    Publish::new(&shared.topics.status, QoS::AtLeastOnce, json(&online));
                status.retain = true;
                eventloop.pending.push_front(Request::Publish(status));
                shared.metrics.published(&sensor, TopicKind::Status);
                let resent = saved.len();
                eventloop
                    .pending
                    .extend(saved.drain(..).map(Request::Publish));
                let after_s = down_since.take().map(|t| t.elapsed().as_secs_f64());
                tracing::info!(%sensor, %broker, %client_id, resent, down_s = after_s, "MQTT connected");
                set_up(true);
            }
            Ok(Event::Outgoing(Outgoing::Disconnect)) => {
                until_closed(&mut eventloop).await;
                break;
            }
            Ok(_) => {}
            Err(ConnectionError::RequestsDone) => break,
            Err(e) => {
                let was_up = *up.borrow();
                set_up(false);
                down_since.get_or_insert_with(Instant::now);
                let (kind, text) = classify(&e, user.as_deref());
                shared.metrics.connection_error(&sensor, kind);
                shared.health.set_error(text.clone());
                if was_up || last_logged.as_deref() != Some(text.as_str()) {
                    let what = if was_up {
                        "MQTT connection lost"
                    } else {
                        "MQTT connection failed"
                    };
                    let reason: &'static str = kind.into();
                    tracing::warn!(%sensor, %broker, reason, error = %text, retry_s = backoff.as_secs_f64(), "{what}");
                    last_logged = Some(text);
                }
                // What the lost connection had in flight or queued, to send again.
                for r in eventloop.pending.drain(..) {
                    if let Request::Publish(mut p) = r {
                        p.pkid = 0;
                        p.dup = false;
                        saved.push_back(p);
                    }
                }
                while saved.len() > shared.outbox_bound() {
                    saved.pop_front();
                    shared.metrics.dropped(&sensor, DropReason::QueueFull, 1);
                }
                if *stop.borrow() {
                    break;
                }
                tokio::select! {
                    _ = tokio::time::sleep(backoff) => {}
                    _ = stop.wait_for(|s| *s) => {}
                }
                backoff = (backoff * 2).min(MAX_BACKOFF);
            }
        }
    }
    set_up(false);
    let lost = saved.len() + eventloop.pending.len();
    shared
        .metrics
        .dropped(&sensor, DropReason::Shutdown, lost as u64);
}

impl Shared {
    fn outbox_bound(&self) -> usize {
        self.outbox.bound()
    }
}
