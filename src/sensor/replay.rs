//! Replaying a pcap capture's UDP payloads to a socket at their recorded pace, as a live
//! sensor would send them: for `cyolo replay`, the loopback tests and load tests.
//!
//! The capture is read into memory once ([`Replay::from_pcap`]); [`Replay::send`] then sends
//! each payload from a tokio [`UdpSocket`] when its time comes. Pacing uses an **absolute
//! clock**: packet `i` is sent at `start + (tᵢ − t₀) / speed`, so a late packet (a slow
//! scheduler, a busy machine) is sent at once and does not delay the ones after it. The tokio
//! timer has millisecond resolution: packets due within the same millisecond go out together
//! (a Velodyne sends one every ~0.55 ms, so the rate holds but the spacing is bursty at
//! sub-millisecond scale). Speed 0 sends everything as fast as the socket takes it.

use crate::velodyne::{PcapError, PcapReader};
use std::net::SocketAddr;
use std::path::Path;
use std::time::Duration;
use tokio::net::UdpSocket;
use tokio::time::Instant;

/// Why a replay could not be loaded or sent.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The capture could not be read.
    #[error("reading the capture: {0}")]
    Pcap(#[from] PcapError),
    /// The capture holds no UDP datagram to the chosen port.
    #[error("the capture has no UDP packets {}", match .port { 0 => "at all".to_string(), p => format!("to port {p}") })]
    NoPackets {
        /// The port filter (0: any port).
        port: u16,
    },
    /// A negative or non-finite speed.
    #[error("replay speed must be finite and >= 0 (0: as fast as possible), got {0}")]
    Speed(f64),
    /// Sending a datagram failed.
    #[error("sending packet {index} to {to}: {source}")]
    Send {
        /// 0-based index of the packet in the replay.
        index: usize,
        /// The destination.
        to: SocketAddr,
        /// The socket error.
        source: std::io::Error,
    },
}

/// What one [`Replay::send`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct ReplayStats {
    /// Datagrams sent.
    pub sent: u64,
    /// Datagrams left out by the `skip` predicate.
    pub skipped: u64,
    /// Payload bytes sent.
    pub bytes: u64,
    /// Wall-clock time from the start to the last datagram sent.
    pub elapsed: Duration,
    /// The capture's span between its first and last packet (before the speed factor).
    pub capture_span: Duration,
    /// How far behind its due time a datagram was sent, at worst (timer resolution
    /// included; 0 at speed 0).
    pub max_lag: Duration,
}

impl ReplayStats {
    /// Datagrams per second achieved (0 when nothing or only one instant was timed).
    pub fn packets_per_s(&self) -> f64 {
        let s = self.elapsed.as_secs_f64();
        if s > 0.0 { self.sent as f64 / s } else { 0.0 }
    }

    /// Payload megabits per second achieved.
    pub fn mbit_per_s(&self) -> f64 {
        let s = self.elapsed.as_secs_f64();
        if s > 0.0 {
            self.bytes as f64 * 8.0 / s / 1e6
        } else {
            0.0
        }
    }

    /// Adds another run's counters (times add up; the worst lag is kept).
    pub fn add(&mut self, other: &ReplayStats) {
        self.sent += other.sent;
        self.skipped += other.skipped;
        self.bytes += other.bytes;
        self.elapsed += other.elapsed;
        self.capture_span += other.capture_span;
        self.max_lag = self.max_lag.max(other.max_lag);
    }
}

/// UDP payloads with their time offsets, ready to be sent at the recorded pace.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Replay {
    /// (nanoseconds since the first packet, payload), in capture order.
    packets: Vec<(u64, Vec<u8>)>,
}

impl Replay {
    /// Reads every IPv4 UDP payload sent to `port` (0: to any port) from a classic pcap
    /// capture, with its capture time relative to the first one kept. Fails when none is
    /// found. The whole capture is held in memory.
    pub fn from_pcap(path: impl AsRef<Path>, port: u16) -> Result<Self, ReplayError> {
        let mut packets = Vec::new();
        let mut first = None;
        for udp in PcapReader::open(path)? {
            let udp = udp?;
            if port != 0 && udp.dst_port != port {
                continue;
            }
            let t0 = *first.get_or_insert(udp.timestamp_ns);
            // A capture's clock may step back; such a packet is simply due at once.
            packets.push((udp.timestamp_ns.saturating_sub(t0), udp.payload));
        }
        if packets.is_empty() {
            return Err(ReplayError::NoPackets { port });
        }
        Ok(Self { packets })
    }

    /// A replay of the given (offset in ns, payload) pairs, in sending order.
    pub fn from_packets(packets: Vec<(u64, Vec<u8>)>) -> Self {
        Self { packets }
    }

    /// The (offset in ns, payload) pairs.
    pub fn packets(&self) -> &[(u64, Vec<u8>)] {
        &self.packets
    }

    /// Number of datagrams.
    pub fn len(&self) -> usize {
        self.packets.len()
    }

    /// True when there is nothing to send.
    pub fn is_empty(&self) -> bool {
        self.packets.is_empty()
    }

    /// Keeps only the first `n` datagrams.
    pub fn truncate(&mut self, n: usize) {
        self.packets.truncate(n);
    }

    /// Time from the first to the last datagram, as captured.
    pub fn span(&self) -> Duration {
        Duration::from_nanos(self.packets.iter().map(|(t, _)| *t).max().unwrap_or(0))
    }

    /// Sends every datagram `i` for which `skip(i)` is false from `socket` to `to`, datagram
    /// `i` at `start + offsetᵢ / speed` (speed 1: the recorded pace; 2: twice as fast; 0: no
    /// waiting). Skipped datagrams are not waited for. Each call starts its own clock, so
    /// calling it again replays the capture again from the start.
    ///
    /// Stops at the first socket error.
    pub async fn send(
        &self,
        socket: &UdpSocket,
        to: SocketAddr,
        speed: f64,
        skip: impl Fn(usize) -> bool,
    ) -> Result<ReplayStats, ReplayError> {
        if !(speed.is_finite() && speed >= 0.0) {
            return Err(ReplayError::Speed(speed));
        }
        let mut stats = ReplayStats {
            capture_span: self.span(),
            ..ReplayStats::default()
        };
        let start = Instant::now();
        for (index, (offset_ns, payload)) in self.packets.iter().enumerate() {
            if skip(index) {
                stats.skipped += 1;
                continue;
            }
            if speed > 0.0 {
                let due = start + Duration::from_secs_f64(*offset_ns as f64 / 1e9 / speed);
                if due > Instant::now() {
                    tokio::time::sleep_until(due).await;
                }
                let lag = Instant::now().saturating_duration_since(due);
                stats.max_lag = stats.max_lag.max(lag);
            }
            socket
                .send_to(payload, to)
                .await
                .map_err(|source| ReplayError::Send { index, to, source })?;
            stats.sent += 1;
            stats.bytes += payload.len() as u64;
            stats.elapsed = start.elapsed();
        }
        Ok(stats)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    async fn pair() -> (UdpSocket, UdpSocket, SocketAddr) {
        let rx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let to = rx.local_addr().unwrap();
        (tx, rx, to)
    }

    #[tokio::test]
    async fn paces_against_an_absolute_clock() {
        let replay = Replay::from_packets(
            (0..5u8)
                .map(|i| (u64::from(i) * 40_000_000, vec![i; 10]))
                .collect(),
        );
        assert_eq!(replay.span(), Duration::from_millis(160));
        let (tx, rx, to) = pair().await;
        let stats = replay.send(&tx, to, 2.0, |_| false).await.unwrap();
        assert_eq!((stats.sent, stats.skipped, stats.bytes), (5, 0, 50));
        assert!(stats.elapsed >= Duration::from_millis(80), "{stats:?}");
        assert!(stats.elapsed < Duration::from_millis(1000), "{stats:?}");
        let mut buf = [0u8; 64];
        for i in 0..5u8 {
            let (n, _) = rx.recv_from(&mut buf).await.unwrap();
            assert_eq!(&buf[..n], &[i; 10]);
        }
        // Skipped packets are neither sent nor waited for; speed 0 does not wait.
        let stats = replay.send(&tx, to, 1.0, |i| i >= 2).await.unwrap();
        assert_eq!((stats.sent, stats.skipped), (2, 3));
        assert!(stats.elapsed < Duration::from_millis(140), "{stats:?}");
        let stats = replay.send(&tx, to, 0.0, |_| false).await.unwrap();
        assert_eq!(stats.sent, 5);
        assert!(stats.elapsed < Duration::from_millis(100), "{stats:?}");
    }

    #[tokio::test]
    async fn rejects_bad_speeds() {
        let replay = Replay::from_packets(vec![(0, vec![1])]);
        let (tx, _rx, to) = pair().await;
        for speed in [-1.0, f64::NAN, f64::INFINITY] {
            let err = replay.send(&tx, to, speed, |_| false).await.unwrap_err();
            assert!(matches!(err, ReplayError::Speed(_)), "{err}");
        }
    }

    #[test]
    fn missing_capture_is_an_error() {
        let err = Replay::from_pcap("/nonexistent/capture.pcap", 2368).unwrap_err();
        assert!(matches!(err, ReplayError::Pcap(_)), "{err}");
        assert_eq!(
            ReplayError::NoPackets { port: 2368 }.to_string(),
            "the capture has no UDP packets to port 2368"
        );
        assert_eq!(
            ReplayError::NoPackets { port: 0 }.to_string(),
            "the capture has no UDP packets at all"
        );
    }
}
