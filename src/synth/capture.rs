//! A simulated sequence as a live sensor's capture (`cyolo synth --sequence --pcap`): the
//! street of module `sequence` scanned by a real sensor's firings and written as the UDP
//! data packets it would send, in a classic pcap file that `cyolo replay` plays to
//! `cyolo serve --sensor`.
//!
//! The sensor stands still where the sequence puts it (on its pole, the sequence's sensor
//! height above the road, level, looking along the road; the pose that brings its frame to
//! the detector's is [`CaptureReport::pose`]) and spins once a frame (`1 / dt`, 5–20 Hz),
//! clockwise, each rotation starting behind it (180°, the decoder's default cut), so the
//! decoder's rotation `f` is the sequence's frame `f`. Every packet of the model
//! ([`PacketEncoder`]: HDL-32E, VLP-16 or VLP-32C; 12 blocks, the model's firing timing,
//! laser azimuth offsets and distance unit) is cast against the world of the frame its
//! first firing falls in: each laser's ray at its own firing azimuth, so the decoded
//! returns are the simulated ones to the format's quantisation (the decoder adds each
//! laser's vertical beam offset, under 2 cm, to their heights). Records carry the time
//! each packet leaves the sensor (the model's packet rate), packets their sensor
//! timestamps (µs past the hour), both from [`START_UNIX_NS`].
//!
//! Deterministic in the sequence config: the rays of frame `f` draw from the same stream
//! as the sequence's frame `f` (module `sequence`), frames are cast on several threads and
//! written in order.

use super::lidar::{self, ObjectRays, RayHit};
use super::motion::ActorState;
use super::sequence::{SequenceConfig, SimSequence, seq_object};
use super::{SimClass, SynthError};
use crate::velodyne::{Echo, FIRINGS_PER_PACKET, Firing, PacketEncoder, PcapWriter, UdpEndpoints};
use std::collections::HashSet;
use std::io::BufWriter;
use std::path::Path;
use std::time::Instant;

/// Sensor time of a capture's first firing: 2026-01-01T00:00:00Z, ns since the epoch
/// (the top of an hour, so packet timestamps count from 0).
pub const START_UNIX_NS: u64 = 1_767_225_600_000_000_000;

/// Azimuth of a capture's first firing, degrees: behind the sensor, the default cut.
const START_AZIMUTH_DEG: f64 = 180.0;

/// What [`write_capture`] wrote.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CaptureReport {
    /// Data packets.
    pub packets: u64,
    /// Frames (rotations) of the sequence they cover.
    pub frames: usize,
    /// Returns written (non-empty channels).
    pub returns: u64,
    /// Seconds of sensor time from the first packet to the last.
    pub span_s: f64,
    /// Road users seen with at least `min_points` returns in some frame, per class in
    /// [`SimClass::ALL`] order.
    pub seen: Vec<(String, usize)>,
    /// The `pose=` (x, y, z, roll, pitch, yaw) that takes the sensor's frame into the
    /// detector's: its height above the road made the model's.
    pub pose: [f32; 6],
    /// Wall-clock seconds.
    pub seconds: f64,
}

/// One frame's packets and the road users the rays saw.
struct FramePackets {
    packets: Vec<(u64, [u8; crate::velodyne::PACKET_SIZE])>,
    returns: u64,
    seen: Vec<(SimClass, u32)>,
}

/// What the firings of some packets of a frame hit.
struct FrameRays {
    /// What each firing's ray hit, packet by packet ([`PacketEncoder::firings`]).
    hits: Vec<Option<RayHit>>,
    /// The road users in the frame's world.
    states: Vec<ActorState>,
    /// Their ray counts.
    objects: Vec<ObjectRays>,
}

/// What the rays of the firings of packets `packets` of `enc` hit in frame `frame`'s world,
/// and the road users' ray counts.
fn cast_firings(
    cfg: &SequenceConfig,
    seq: &SimSequence,
    enc: &PacketEncoder,
    frame: usize,
    packets: std::ops::Range<u64>,
) -> FrameRays {
    let (world, states) = seq.world(cfg, frame);
    let firings: Vec<Firing> = packets.flat_map(|k| enc.firings(k)).collect();
    // The simulator's azimuth is counter-clockwise, the sensor's clockwise.
    // A tilted sensor's (module `pole`) rays are turned into the levelled world.
    let tilted = !cfg.synth.mount.is_roof();
    let rays: Vec<(f32, f32)> = firings
        .iter()
        .map(|f| (-f.azimuth_deg as f32, f.elevation_deg))
        .map(|r| {
            if tilted {
                seq.tilt().ray_to_level(r)
            } else {
                r
            }
        })
        .collect();
    let mut rng = seq.ray_stream(cfg, frame);
    let (hits, objects) = lidar::cast(&cfg.synth.lidar(), &world, &rays, &mut rng);
    FrameRays {
        hits,
        states,
        objects,
    }
}

/// The echo a ray hit gives: its range and reflectance as the intensity byte.
fn echo(hit: &RayHit) -> Echo {
    Echo {
        range_m: hit.range,
        intensity: (hit.point.r.clamp(0.0, 1.0) * 255.0).round() as u8,
    }
}

/// Casts frame `frame`'s packets `packets` (indices) of `enc` through its world.
fn cast_frame(
    cfg: &SequenceConfig,
    seq: &SimSequence,
    enc: &PacketEncoder,
    frame: usize,
    packets: std::ops::Range<u64>,
) -> Result<FramePackets, SynthError> {
    let FrameRays {
        hits,
        states,
        objects: rays_of,
        ..
    } = cast_firings(cfg, seq, enc, frame, packets.clone());
    let mut out = FramePackets {
        packets: Vec::with_capacity(hits.len() / FIRINGS_PER_PACKET),
        returns: 0,
        seen: Vec::new(),
    };
    for (k, chunk) in packets.zip(hits.chunks(FIRINGS_PER_PACKET)) {
        let echoes: Vec<Option<Echo>> = chunk.iter().map(|h| h.as_ref().map(echo)).collect();
        out.returns += echoes.iter().flatten().count() as u64;
        let bytes = enc
            .encode(k, &echoes)
            .map_err(|e| SynthError::Config(e.to_string()))?;
        out.packets.push((enc.send_time_unix_ns(k), bytes));
    }
    for (st, r) in states.iter().zip(&rays_of) {
        let o = seq_object(st, r);
        if o.object.points_on >= cfg.synth.min_points {
            out.seen.push((o.object.class, o.track_id));
        }
    }
    Ok(out)
}

/// Writes sequence `sequence` of `cfg` as a capture of its sensor (see the module docs)
/// to `path`.
///
/// # Errors
///
/// [`SynthError::Config`] for bad settings, a model that cannot be written (the HDL-64E,
/// a sensor spec) or a frame interval outside 0.05–0.2 s; [`SynthError::Io`] when the file cannot be
/// written.
pub fn write_capture(
    cfg: &SequenceConfig,
    sequence: usize,
    path: &Path,
) -> Result<CaptureReport, SynthError> {
    cfg.validate()?;
    if let Some(spec) = &cfg.synth.sensor_spec {
        return Err(SynthError::Config(format!(
            "sensor spec {:?} has no packet format: a capture is written only for the \
             built-in Velodyne models (--sensor hdl-32e, vlp-16 or vlp-32c)",
            spec.name
        )));
    }
    let start = Instant::now();
    let spin_hz = 1.0 / cfg.dt_s;
    let enc = PacketEncoder::new(cfg.synth.sensor, spin_hz, START_AZIMUTH_DEG, START_UNIX_NS)
        .map_err(|e| {
            SynthError::Config(format!(
                "{e} (a capture turns once a frame: --dt {} s is {spin_hz:.2} Hz)",
                cfg.dt_s
            ))
        })?;
    let seq = SimSequence::sample(cfg, sequence);
    let frames = cfg.synth.frames;
    let dt_ns = (cfg.dt_s * 1e9).round() as u64;
    // Packet k belongs to the frame its first firing falls in.
    let first_packet = |f: usize| (f as u64 * dt_ns).div_ceil(enc.packet_period_ns());
    let io = |source| SynthError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::create(path).map_err(io)?;
    let mut writer = PcapWriter::new(BufWriter::new(file), UdpEndpoints::VELODYNE)
        .map_err(|e| pcap_error(path, e))?;
    let threads = match cfg.synth.threads {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        t => t,
    }
    .clamp(1, frames);
    let (mut packets, mut returns) = (0u64, 0u64);
    let mut seen = HashSet::new();
    // A batch of frames at a time, one thread a frame, written in order.
    for batch in (0..frames).collect::<Vec<_>>().chunks(threads) {
        let done: Vec<Result<FramePackets, SynthError>> = std::thread::scope(|s| {
            let handles: Vec<_> = batch
                .iter()
                .map(|&f| {
                    let (seq, enc) = (&seq, &enc);
                    s.spawn(move || {
                        cast_frame(cfg, seq, enc, f, first_packet(f)..first_packet(f + 1))
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("a capture thread panicked"))
                .collect()
        });
        for frame in done {
            let frame = frame?;
            for (t, bytes) in &frame.packets {
                writer
                    .write_udp(*t, bytes)
                    .map_err(|e| pcap_error(path, e))?;
            }
            packets += frame.packets.len() as u64;
            returns += frame.returns;
            seen.extend(frame.seen);
        }
    }
    writer.finish().map_err(|e| pcap_error(path, e))?;
    let per_class = SimClass::ALL
        .iter()
        .map(|c| {
            let n = seen.iter().filter(|(k, _)| k == c).count();
            (c.name().to_string(), n)
        })
        .collect();
    Ok(CaptureReport {
        packets,
        frames,
        returns,
        span_s: packets.saturating_sub(1) as f64 * enc.packet_period_ns() as f64 / 1e9,
        seen: per_class,
        pose: [
            0.0,
            0.0,
            cfg.synth.height() - crate::model::SENSOR_HEIGHT,
            seq.tilt().roll_deg,
            seq.tilt().pitch_deg,
            0.0,
        ],
        seconds: start.elapsed().as_secs_f64(),
    })
}

fn pcap_error(path: &Path, e: crate::velodyne::PcapWriteError) -> SynthError {
    let source = match e {
        crate::velodyne::PcapWriteError::Io(e) => e,
        other => std::io::Error::other(other.to_string()),
    };
    SynthError::Io {
        path: path.to_path_buf(),
        source,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::velodyne::{Calibration, Decoder, DecoderConfig, Packet, SensorType};

    /// The simulated returns of a frame's packets, written and decoded back: the same
    /// laser, azimuth (0.01°), range (half the distance unit) and intensity, firing by
    /// firing; and the ray's point lies where the decoder puts it, less the laser's
    /// vertical beam offset.
    #[test]
    fn decoded_packets_are_the_simulated_returns() {
        for sensor in [SensorType::Hdl32e, SensorType::Vlp16, SensorType::Vlp32c] {
            let cfg = demo_config(sensor, 2);
            let seq = SimSequence::sample(&cfg, 0);
            let enc = PacketEncoder::new(sensor, 10.0, START_AZIMUTH_DEG, START_UNIX_NS).unwrap();
            // Packets ahead of the sensor (half a turn after the start, behind it).
            let per_turn = 100_000_000 / enc.packet_period_ns();
            let packets = per_turn / 2 - 10..per_turn / 2 + 10;
            let FrameRays { hits, .. } = cast_firings(&cfg, &seq, &enc, 0, packets.clone());
            let firings: Vec<_> = packets.clone().flat_map(|k| enc.firings(k)).collect();
            let decoder = Decoder::new(sensor, DecoderConfig::default()).unwrap();
            let cal = Calibration::for_sensor(sensor).unwrap();
            let res = f64::from(sensor.distance_resolution_m());
            let mut checked = 0;
            for (i, k) in packets.enumerate() {
                let span = i * FIRINGS_PER_PACKET..(i + 1) * FIRINGS_PER_PACKET;
                let echoes: Vec<_> = hits[span.clone()]
                    .iter()
                    .map(|h| h.as_ref().map(echo))
                    .collect();
                let bytes = enc.encode(k, &echoes).unwrap();
                let points = decoder
                    .decode(&Packet::parse(&bytes).unwrap())
                    .unwrap()
                    .points;
                let sim: Vec<_> = firings[span.clone()]
                    .iter()
                    .zip(&hits[span])
                    .filter_map(|(f, h)| h.map(|h| (f, h)))
                    .collect();
                assert_eq!(points.len(), sim.len(), "{sensor} packet {k}");
                for (p, (f, h)) in points.iter().zip(&sim) {
                    assert_eq!(p.laser, f.laser);
                    let daz = (f64::from(p.azimuth_deg) - f.azimuth_deg + 540.0) % 360.0 - 180.0;
                    assert!(daz.abs() <= 0.01, "{sensor}: azimuth off by {daz}");
                    let vo = cal.lasers[p.laser as usize].vert_offset_correction as f32;
                    let (x, y, z) = (p.x, p.y, p.z - vo);
                    let range = f64::from((x * x + y * y + z * z).sqrt());
                    assert!(
                        (range - f64::from(h.range)).abs() <= res / 2.0 + 1e-4,
                        "{sensor}"
                    );
                    assert_eq!(p.intensity, f32::from(echo(h).intensity) / 255.0);
                    // The same point: the decoder's direction is the ray's.
                    let d = ((x - h.point.x).powi(2)
                        + (y - h.point.y).powi(2)
                        + (z - h.point.z).powi(2))
                    .sqrt();
                    assert!(
                        d < 0.01 + h.range * 0.01f32.to_radians(),
                        "{sensor}: {p:?} vs {h:?}"
                    );
                    checked += 1;
                }
            }
            assert!(checked > 2000, "{sensor}: {checked} returns");
        }
    }

    fn demo_config(sensor: SensorType, frames: usize) -> SequenceConfig {
        let d = SequenceConfig::default();
        SequenceConfig {
            sequences: 1,
            synth: crate::synth::SynthConfig {
                sensor,
                frames,
                seed: 7,
                ..d.synth
            },
            ..d
        }
    }

    #[test]
    fn refuses_what_a_capture_cannot_hold() {
        let mut cfg = demo_config(SensorType::Hdl64e, 1);
        let path = std::env::temp_dir().join("cyolo-capture-refused.pcap");
        let err = write_capture(&cfg, 0, &path).unwrap_err().to_string();
        assert!(err.contains("hdl-64e"), "{err}");
        cfg.synth.sensor = SensorType::Vlp16;
        cfg.dt_s = 0.5;
        let err = write_capture(&cfg, 0, &path).unwrap_err().to_string();
        assert!(err.contains("2.00 Hz"), "{err}");
    }
}
