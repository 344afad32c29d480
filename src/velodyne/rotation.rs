//! Assembly of decoded packets into one frame per sensor rotation.
//!
//! Frames are made of whole packets. A frame ends with the packet whose last firing column
//! first passes the cut azimuth, so a frame spans one turn from cut to cut and may reach up
//! to one packet (about 1–2°, depending on the model and spin rate) past the cut. This is the
//! same rule as the ROS velodyne driver and the `velodyne-decoder` reference, whose frames the
//! oracle test matches point for point.
//!
//! The default cut azimuth is **180°, straight behind the sensor**, as in the KITTI
//! recordings: objects ahead of the vehicle are then never split between two frames, and the
//! rolling-shutter seam (points from the start and the end of a rotation meeting, ~0.1 s
//! apart) lies behind the car.
//!
//! A lost packet gives a frame with a gap (counted in [`RotationStats::gaps`] when the azimuth
//! advance between two consecutive packets is more than 1.5 times the expected one), never a
//! stall: a frame is also closed when it has lasted longer than
//! [`RotationConfig::max_frame_duration_us`] (sensor time), e.g. when many packets around the
//! cut are lost or the sensor stops spinning.
//!
//! A packet whose timestamp lies *before* the previous one's (by more than a packet, modulo
//! the hour) is not a gap but a **restart** of the stream: a replayed capture looping back to
//! its start, or a sensor that rebooted. Its azimuth jump says nothing about lost packets, so
//! none are counted ([`RotationStats::restarts`] instead); the frame in progress is closed
//! (incomplete) and the packet starts the next one.

use super::SensorPoint;
use super::decode::DecodedPacket;

const FULL_CIRCLE: i32 = 36_000;
const HOUR_US: u32 = 3_600_000_000;

/// Settings of a [`RotationAssembler`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RotationConfig {
    /// Azimuth (degrees, clockwise from forward) at which one frame ends and the next begins.
    pub cut_azimuth_deg: f32,
    /// A frame is closed when its packets span more than this (µs of sensor time).
    pub max_frame_duration_us: u32,
    /// A packet-to-packet azimuth advance larger than this factor times the expected one
    /// counts as a gap (lost packets).
    pub gap_factor: f32,
}

impl Default for RotationConfig {
    fn default() -> Self {
        Self {
            cut_azimuth_deg: 180.0,
            max_frame_duration_us: 300_000,
            gap_factor: 1.5,
        }
    }
}

/// One rotation's worth of points.
#[derive(Debug, Clone, PartialEq)]
pub struct Rotation {
    /// The points, in firing order.
    pub points: Vec<SensorPoint>,
    /// Packets that went into the frame.
    pub packets: usize,
    /// Gaps (lost packets) detected inside the frame, including one just before its first
    /// packet.
    pub gaps: usize,
    /// Timestamp of the first packet (µs past the hour).
    pub start_time_us: u32,
    /// Timestamp of the last packet (µs past the hour).
    pub end_time_us: u32,
    /// True when the frame began right after one cut and ended at the next, i.e. covers a
    /// full rotation; false for the first frame of a stream, the one returned by
    /// [`RotationAssembler::finish`] and frames closed by the duration limit.
    pub complete: bool,
}

/// Running counters, for metrics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct RotationStats {
    /// Packets pushed.
    pub packets: u64,
    /// Points pushed.
    pub points: u64,
    /// Frames emitted.
    pub frames: u64,
    /// Gaps detected (azimuth jumps larger than expected between consecutive packets).
    pub gaps: u64,
    /// Packets missing in those gaps, estimated from each jump over the expected advance.
    pub lost_packets: u64,
    /// Frames closed by the duration limit instead of the cut azimuth.
    pub timeouts: u64,
    /// Times the stream started again (a packet's timestamp before the previous one's):
    /// not counted as gaps.
    pub restarts: u64,
}

/// What the assembler remembers of the previous packet.
#[derive(Debug, Clone, Copy)]
struct PrevPacket {
    first_azimuth: u16,
    advance: f32,
    timestamp_us: u32,
}

/// How a packet follows the previous one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Step {
    /// As expected (or the first packet).
    Next,
    /// After lost packets.
    Gap,
    /// Earlier than the previous packet: the stream started again.
    Restart,
}

/// A timestamp this far (µs) before the previous packet's is a restart, not jitter.
const RESTART_SLACK_US: u32 = 2_000;

/// Groups decoded packets (pushed in arrival order) into frames, one per rotation.
#[derive(Debug, Clone)]
pub struct RotationAssembler {
    config: RotationConfig,
    cut: i32,
    points: Vec<SensorPoint>,
    packets: usize,
    gaps: usize,
    start_time_us: u32,
    end_time_us: u32,
    started_at_cut: bool,
    coverage: i32,
    prev: Option<PrevPacket>,
    stats: RotationStats,
}

impl RotationAssembler {
    /// A new assembler; the cut azimuth is taken modulo 360° (a non-finite one means 180°).
    pub fn new(config: RotationConfig) -> Self {
        let deg = if config.cut_azimuth_deg.is_finite() {
            config.cut_azimuth_deg
        } else {
            180.0
        };
        let cut = ((f64::from(deg) * 100.0).round() as i64).rem_euclid(i64::from(FULL_CIRCLE));
        Self {
            config,
            cut: cut as i32,
            points: Vec::new(),
            packets: 0,
            gaps: 0,
            start_time_us: 0,
            end_time_us: 0,
            started_at_cut: false,
            coverage: 0,
            prev: None,
            stats: RotationStats::default(),
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> RotationStats {
        self.stats
    }

    /// Adds one decoded packet; returns a frame when this packet completes one (the frame
    /// then includes the packet) or when the duration limit closed the previous frame (the
    /// packet then starts the next one).
    pub fn push(&mut self, packet: DecodedPacket) -> Option<Rotation> {
        self.stats.packets += 1;
        self.stats.points += packet.points.len() as u64;

        let step = self.step(&packet);
        let mut out = None;
        if step == Step::Restart {
            self.stats.restarts += 1;
            if self.packets > 0 {
                out = Some(self.take_frame(false));
            }
        } else if self.packets > 0 {
            let elapsed = packet
                .timestamp_us
                .wrapping_sub(self.start_time_us)
                .wrapping_add(HOUR_US)
                % HOUR_US;
            if elapsed > self.config.max_frame_duration_us {
                self.stats.timeouts += 1;
                out = Some(self.take_frame(false));
            }
        }
        if step == Step::Gap {
            self.gaps += 1;
        }
        if self.packets == 0 {
            self.start_time_us = packet.timestamp_us;
        }
        self.end_time_us = packet.timestamp_us;
        self.packets += 1;
        self.points.extend_from_slice(&packet.points);

        let new_coverage = (i32::from(packet.last_azimuth) - self.cut).rem_euclid(FULL_CIRCLE);
        // Passing the cut moving forward: coverage wraps from near 360° back to near 0°.
        let crossed =
            new_coverage < self.coverage && self.coverage - new_coverage > FULL_CIRCLE / 2;
        self.coverage = new_coverage;
        if crossed {
            let frame = self.take_frame(true);
            self.started_at_cut = true;
            // At most one frame per push: a timeout emptied the frame, so no crossing follows.
            return Some(out.unwrap_or(frame));
        }
        out
    }

    /// Returns the frame in progress, if it has any packet (at the end of a stream).
    pub fn finish(&mut self) -> Option<Rotation> {
        if self.packets == 0 {
            return None;
        }
        Some(self.take_frame(false))
    }

    /// How `packet` follows the previous one; counts gaps and lost packets.
    fn step(&mut self, packet: &DecodedPacket) -> Step {
        let advance = packet.column_step * packet.columns as f32;
        let prev = self.prev.replace(PrevPacket {
            first_azimuth: packet.first_azimuth,
            advance,
            timestamp_us: packet.timestamp_us,
        });
        let Some(prev) = prev else {
            return Step::Next;
        };
        // Time back from this packet to the previous one, modulo the hour: small when the
        // previous packet came first, as it should.
        let back = prev
            .timestamp_us
            .wrapping_sub(packet.timestamp_us)
            .wrapping_add(HOUR_US)
            % HOUR_US;
        if back > RESTART_SLACK_US && back < HOUR_US / 2 {
            return Step::Restart;
        }
        if prev.advance <= 0.0 {
            return Step::Next;
        }
        // A gap's size in packets: the jump over one packet's advance, less the one expected.
        let step = (i32::from(packet.first_azimuth) - i32::from(prev.first_azimuth))
            .rem_euclid(FULL_CIRCLE) as f32;
        if step <= prev.advance * self.config.gap_factor + 1.0 {
            return Step::Next;
        }
        let lost = ((step / prev.advance).round() as u64)
            .saturating_sub(1)
            .max(1);
        self.stats.gaps += 1;
        self.stats.lost_packets += lost;
        Step::Gap
    }

    fn take_frame(&mut self, closed_at_cut: bool) -> Rotation {
        let frame = Rotation {
            points: std::mem::take(&mut self.points),
            packets: self.packets,
            gaps: self.gaps,
            start_time_us: self.start_time_us,
            end_time_us: self.end_time_us,
            complete: closed_at_cut && self.started_at_cut,
        };
        self.packets = 0;
        self.gaps = 0;
        self.coverage = 0;
        self.started_at_cut = false;
        self.stats.frames += 1;
        frame
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic packet starting at `first` (0.01°) with 12 columns 20 apart and `n` points.
    fn packet(first: i32, time_us: u32, n: usize) -> DecodedPacket {
        let p = SensorPoint {
            x: 1.0,
            y: 0.0,
            z: 0.0,
            intensity: 0.0,
            laser: 0,
            azimuth_deg: 0.0,
            time_us: f64::from(time_us),
            return_kind: crate::velodyne::ReturnKind::Strongest,
        };
        DecodedPacket {
            timestamp_us: time_us,
            first_azimuth: first.rem_euclid(FULL_CIRCLE) as u16,
            last_azimuth: (first + 220).rem_euclid(FULL_CIRCLE) as u16,
            column_step: 20.0,
            columns: 12,
            points: vec![p; n],
        }
    }

    fn run(skip: &[usize], total: usize) -> (Vec<Rotation>, RotationStats) {
        let mut a = RotationAssembler::new(RotationConfig::default());
        let mut frames = Vec::new();
        for i in 0..total {
            if skip.contains(&i) {
                continue;
            }
            let az = 10_000 + 240 * i as i32;
            if let Some(f) = a.push(packet(az, 552 * i as u32, 10)) {
                frames.push(f);
            }
        }
        frames.extend(a.finish());
        (frames, a.stats())
    }

    #[test]
    fn one_frame_per_rotation() {
        // 150 packets per turn; 400 packets start at 100 deg: cuts at 180 deg.
        let (frames, stats) = run(&[], 400);
        assert_eq!(frames.len(), 4);
        assert!(!frames[0].complete);
        assert!(frames[1].complete && frames[2].complete);
        assert_eq!(frames[1].packets, 150);
        assert_eq!(stats.gaps, 0);
        assert_eq!(stats.packets, 400);
        assert_eq!(stats.points, 4000);
    }

    #[test]
    fn lost_packets_make_a_gap_not_a_stall() {
        let (frames, stats) = run(&[200, 201, 202], 400);
        assert_eq!(frames.len(), 4);
        assert_eq!(frames[2].packets, 147);
        assert_eq!(frames[2].gaps, 1);
        assert_eq!(stats.gaps, 1);
        assert_eq!(stats.lost_packets, 3);
        // Losing the packets right at the cut still cuts.
        let (frames, _) = run(&[182, 183], 400);
        assert_eq!(frames.len(), 4);
    }

    #[test]
    fn a_stream_that_starts_again_is_not_a_gap() {
        // A capture of 2.5 turns replayed twice (`cyolo replay --loop`): the second pass
        // starts at the first packet's azimuth and time again.
        let mut a = RotationAssembler::new(RotationConfig::default());
        let mut frames = Vec::new();
        for pass in 0..2 {
            for i in 0..375u32 {
                let az = 10_000 + 240 * i as i32;
                frames.extend(a.push(packet(az, 1_000_000 + 552 * i, 10)));
            }
            assert_eq!(a.stats().restarts, pass);
        }
        frames.extend(a.finish());
        let s = a.stats();
        assert_eq!((s.gaps, s.lost_packets, s.timeouts), (0, 0, 0), "{s:?}");
        assert_eq!(s.restarts, 1);
        // Per pass: the part before the first cut, two turns, the part after the last cut;
        // the restart closed the second one, which is not a full turn.
        let full: Vec<bool> = frames.iter().map(|f| f.complete).collect();
        assert_eq!(full, [false, true, true, false, false, true, true, false]);
        assert!(frames.iter().all(|f| f.gaps == 0));
        // A packet lost right at the restart is a restart too; real losses still count.
        let mut a = RotationAssembler::new(RotationConfig::default());
        for (az, t) in [(0, 5_000_000), (240, 5_000_552), (960, 5_002_208), (0, 10)] {
            a.push(packet(az, t, 1));
        }
        assert_eq!((a.stats().gaps, a.stats().lost_packets), (1, 2));
        assert_eq!(a.stats().restarts, 1);
        // Across the hour the timestamp wraps forward, which is no restart.
        let mut a = RotationAssembler::new(RotationConfig::default());
        a.push(packet(0, HOUR_US - 300, 1));
        a.push(packet(240, 252, 1));
        assert_eq!(
            a.stats(),
            RotationStats {
                packets: 2,
                points: 2,
                ..Default::default()
            }
        );
    }

    #[test]
    fn timeout_closes_a_stalled_frame() {
        let mut a = RotationAssembler::new(RotationConfig::default());
        // A sensor that stopped spinning: same azimuth for 0.4 s.
        let mut frames = 0;
        for i in 0..800u32 {
            if a.push(packet(5000, i * 552, 1)).is_some() {
                frames += 1;
            }
        }
        assert!(frames >= 1);
        assert!(a.stats().timeouts >= 1);
    }
}
