//! A sensor's two halves: a receive thread (UDP datagrams → packets → rotations → the
//! detector's frame → the sensor's one-frame slot) and a detect task (the newest rotation
//! → [`super::answer`]: the pipeline, `transport="udp"`, the sensor's tracker → latest
//! detections and subscribers).
//!
//! The receive side never waits for the detector: a rotation that arrives while the
//! previous one still waits is put in its place (a stale LiDAR frame is worthless) and
//! the drop is counted. A lost packet gives a rotation with a gap, never a stall. A
//! rotation arrives when the kernel received its last packet ([`super::stamp`]).
//!
//! With `background=learn` the receive thread also learns the background from every
//! rotation and labels its points ([`super::learn`]), and the detect task adds what the
//! labels show to the network's detections ([`super::roadside`]) before tracking.

use super::answer::{self, SensorInput};
use super::hub::{PendingFrame, SensorState};
use super::learn::Learner;
use super::silence::Silence;
use super::spec::SensorSpec;
use super::stamp;
use crate::pipeline::{Pipeline, Transport};
use crate::pointcloud::Point;
use crate::velodyne::{
    CalibError, Calibration, DecodeError, Decoder, DecoderConfig, PACKET_SIZE, Packet,
    RotationAssembler, SensorPoint,
};
use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime};

/// Why a sensor could not start.
#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    /// Its UDP address could not be bound.
    #[error("sensor {name}: cannot listen on udp://{addr}: {source}")]
    Bind {
        /// The sensor.
        name: String,
        /// The address.
        addr: std::net::SocketAddr,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Its calibration file could not be read.
    #[error("sensor {name}: calibration: {source}")]
    Calibration {
        /// The sensor.
        name: String,
        /// The underlying error.
        #[source]
        source: CalibError,
    },
    /// Its decoder could not be built (calibration and model disagree).
    #[error("sensor {name}: {source}")]
    Decoder {
        /// The sensor.
        name: String,
        /// The underlying error.
        #[source]
        source: DecodeError,
    },
    /// Its background model could not be set up.
    #[error("sensor {name}: {source}")]
    Background {
        /// The sensor.
        name: String,
        /// The underlying error.
        #[source]
        source: crate::background::BackgroundError,
    },
}

/// Socket receive buffer asked for: a few rotations of an HDL-32E (~1.8k packets/s).
const RECV_BUFFER_BYTES: usize = 8 << 20;

/// How often the receive thread looks at the stop flag when no packet comes.
const POLL: Duration = Duration::from_millis(100);

/// A bound, ready sensor (its socket open, its decoder built), not yet running.
pub struct BoundSensor {
    state: Arc<SensorState>,
    socket: UdpSocket,
    decoder: Decoder,
    learner: Option<Learner>,
}

impl std::fmt::Debug for BoundSensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BoundSensor")
            .field("sensor", &self.state.name())
            .field("socket", &self.socket)
            .finish_non_exhaustive()
    }
}

impl BoundSensor {
    /// Builds the decoder, sets up the background model (`background=learn`: loaded from
    /// its state file when there is one that fits) and binds the sensor's UDP address.
    pub fn bind(state: Arc<SensorState>) -> Result<BoundSensor, IngestError> {
        let spec = state.spec();
        let decoder = decoder_for(spec)?;
        let learner = match state.roadside() {
            Some(cfg) => {
                let l = Learner::start(
                    &spec.name,
                    spec.sensor_type,
                    cfg.background,
                    state.state_file(),
                )
                .map_err(|source| IngestError::Background {
                    name: spec.name.clone(),
                    source,
                })?;
                state.set_model_figures(l.figures());
                Some(l)
            }
            None => None,
        };
        let socket = bind_udp(spec.url).map_err(|source| IngestError::Bind {
            name: spec.name.clone(),
            addr: spec.url,
            source,
        })?;
        Ok(BoundSensor {
            state,
            socket,
            decoder,
            learner,
        })
    }

    /// The sensor's name.
    pub fn name(&self) -> &str {
        self.state.name()
    }

    /// Its shared state.
    pub fn state(&self) -> &Arc<SensorState> {
        &self.state
    }

    /// The address actually bound (port 0 resolved).
    pub fn local_addr(&self) -> std::io::Result<std::net::SocketAddr> {
        self.socket.local_addr()
    }

    /// Starts the receive thread and the detect task (on the current tokio runtime);
    /// both stop when `stop` is set. The returned handle joins them.
    pub fn run(self, pipeline: Arc<Pipeline>, stop: Arc<AtomicBool>) -> SensorTasks {
        let BoundSensor {
            state,
            socket,
            decoder,
            mut learner,
        } = self;
        let recv = {
            let state = state.clone();
            let stop = stop.clone();
            std::thread::Builder::new()
                .name(format!("sensor-{}", state.name()))
                .spawn(move || {
                    receive(&state, &socket, &decoder, learner.as_mut(), &stop);
                    if let Some(l) = &mut learner {
                        l.save();
                    }
                })
                .expect("spawning a sensor thread")
        };
        let detect = tokio::spawn(detect_loop(state, pipeline));
        SensorTasks { recv, detect }
    }
}

/// The running halves of one sensor.
#[derive(Debug)]
pub struct SensorTasks {
    recv: std::thread::JoinHandle<()>,
    detect: tokio::task::JoinHandle<()>,
}

impl SensorTasks {
    /// Waits for both halves to end (after the stop flag was set): the receive thread
    /// within its poll interval, the detect task after answering what was pending.
    pub async fn join(self) {
        let _ = tokio::task::spawn_blocking(move || self.recv.join()).await;
        let _ = self.detect.await;
    }
}

fn decoder_for(spec: &SensorSpec) -> Result<Decoder, IngestError> {
    let config = DecoderConfig::default();
    let built = match &spec.calibration {
        Some(path) => {
            let calib =
                Calibration::from_yaml_file(path).map_err(|source| IngestError::Calibration {
                    name: spec.name.clone(),
                    source,
                })?;
            Decoder::with_calibration(spec.sensor_type, calib, config)
        }
        None => Decoder::new(spec.sensor_type, config),
    };
    built.map_err(|source| IngestError::Decoder {
        name: spec.name.clone(),
        source,
    })
}

fn bind_udp(addr: std::net::SocketAddr) -> std::io::Result<UdpSocket> {
    let domain = socket2::Domain::for_address(addr);
    let socket = socket2::Socket::new(domain, socket2::Type::DGRAM, Some(socket2::Protocol::UDP))?;
    // The kernel may grant less (net.core.rmem_max); a small buffer only costs packets.
    let _ = socket.set_recv_buffer_size(RECV_BUFFER_BYTES);
    socket.bind(&addr.into())?;
    let socket: UdpSocket = socket.into();
    socket.set_read_timeout(Some(POLL))?;
    if !stamp::enable(&socket) {
        tracing::debug!(%addr, "no kernel receive timestamps: rotations arrive when read");
    }
    Ok(socket)
}

/// A decoded return as a detector point (the sensor's frame; reflectance in `[0, 1]`).
pub fn to_point(p: &SensorPoint) -> Point {
    Point {
        x: p.x,
        y: p.y,
        z: p.z,
        r: p.intensity,
    }
}

/// The receive thread: runs until `stop`, then wakes the detect task; with a `learner`,
/// every rotation is learned from and labelled.
fn receive(
    state: &SensorState,
    socket: &UdpSocket,
    decoder: &Decoder,
    mut learner: Option<&mut Learner>,
    stop: &AtomicBool,
) {
    let spec = state.spec();
    let mut assembler = RotationAssembler::new(spec.rotation());
    let mut buf = vec![0u8; 2048];
    let mut told_mismatch = false;
    let mut lost_seen = 0u64;
    let c = &state.counters;
    let silence = state.silence();
    while !stop.load(Ordering::Relaxed) {
        let (n, kernel) = match stamp::recv(socket, &mut buf) {
            Ok(got) => got,
            Err(e) => {
                if !matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) {
                    tracing::warn!(sensor = spec.name, error = %e, "UDP receive failed");
                    std::thread::sleep(POLL);
                }
                if let Some(change) = silence.poll(Instant::now()) {
                    Silence::log(&spec.name, change);
                }
                continue;
            }
        };
        c.packets.fetch_add(1, Ordering::Relaxed);
        if let Some(change) = silence.packet(Instant::now()) {
            Silence::log(&spec.name, change);
        }
        let packet = match (n == PACKET_SIZE)
            .then(|| Packet::parse(&buf[..n]))
            .and_then(Result::ok)
        {
            Some(p) => p,
            None => {
                c.bad_packets.fetch_add(1, Ordering::Relaxed);
                continue;
            }
        };
        if !told_mismatch
            && let Some(product) = packet.product()
            && product != spec.sensor_type
        {
            tracing::warn!(
                sensor = spec.name,
                configured = %spec.sensor_type,
                packets_say = %product,
                "the packets' product byte names another model; decoding as configured"
            );
            told_mismatch = true;
        }
        let decoded = match decoder.decode(&packet) {
            Ok(d) => d,
            Err(_) => {
                c.bad_packets.fetch_add(1, Ordering::Relaxed);
                continue;
            }
        };
        let rotation = assembler.push(decoded);
        let lost = assembler.stats().lost_packets;
        c.lost_packets
            .fetch_add(lost - lost_seen, Ordering::Relaxed);
        lost_seen = lost;
        let Some(rotation) = rotation else { continue };
        // The kernel's time of the rotation's last packet: the time it sat in the socket
        // buffer (the thread waiting for a core) counts in every latency.
        let (arrived, socket_wait) = stamp::arrival(kernel, Instant::now(), SystemTime::now());
        let labels = learner.as_mut().map(|l| {
            let labels = l.observe(&rotation.points, arrived);
            state.set_model_figures(l.figures());
            l.save_if_due(arrived);
            labels
        });
        let mut points: Vec<Point> = rotation.points.iter().map(to_point).collect();
        spec.pose.transform_points(&mut points);
        state.offer(PendingFrame {
            sequence: state.next_sequence(),
            arrived,
            socket_wait,
            points,
            packets: rotation.packets,
            gaps: rotation.gaps,
            labels,
        });
    }
    // The detect task answers what is pending, then ends.
    state.close();
}

/// The detect task: the newest rotation, one at a time, through the pipeline and the
/// sensor's tracker ([`super::answer`]); subscribers are told when it ends.
async fn detect_loop(state: Arc<SensorState>, pipeline: Arc<Pipeline>) {
    while let Some(frame) = state.next_frame().await {
        let PendingFrame {
            sequence,
            arrived,
            socket_wait,
            points,
            packets,
            gaps,
            labels,
        } = frame;
        let input = SensorInput {
            sequence,
            arrived,
            socket_wait: Some(socket_wait),
            captured_unix_s: state.unix_s(arrived),
            points: points.into(),
            packets,
            gaps,
            labels,
        };
        // A refusal was logged and counted (pipeline, sensor) under transport="udp".
        let _ = answer::answer(&state, &pipeline, input, None, Transport::Udp).await;
    }
    state.finish();
}
