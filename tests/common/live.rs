//! Helpers for the live-sensor tests: the shared real HDL-32E capture, the served stack
//! with one sensor `pole` on a free loopback port, and waiting for its rotations.

use super::{Server, Setup};
use complex_yolo::sensor::SensorState;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

/// The real capture the tests replay.
pub const CAPTURE: &str = "hdl32_example.pcap";

/// The capture's path (`VELODYNE_DATA_DIR` or `../shared/data/velodyne`); `None` when it
/// is not there, which fails under CI ([`super::input::missing`]).
pub fn capture() -> Option<PathBuf> {
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let dir = std::env::var_os("VELODYNE_DATA_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| manifest.join("../shared/data/velodyne"));
    let path = dir.join(CAPTURE);
    if !path.is_file() {
        super::input::missing(
            &format!("the Velodyne capture {}", path.display()),
            "set VELODYNE_DATA_DIR to the shared captures (../shared/data/velodyne)",
        );
        return None;
    }
    Some(path)
}

/// The served stack (real engine, shipped model) with sensor `pole` (HDL-32E, loopback, a
/// free port) and `zones`; its state and bound address.
pub async fn server_with_sensor(zones: Option<PathBuf>) -> (Server, Arc<SensorState>, SocketAddr) {
    sensor_server(Setup::default(), zones).await
}

/// [`server_with_sensor`] over `base` (e.g. [`Setup::fake`]); `base.sensors`, when it names
/// one, replaces the default sensor (it must be called `pole` and listen on port 0).
pub async fn sensor_server(
    base: Setup,
    zones: Option<PathBuf>,
) -> (Server, Arc<SensorState>, SocketAddr) {
    let sensors = if base.sensors.is_empty() {
        vec!["pole=udp://127.0.0.1:0,type=hdl-32e".parse().unwrap()]
    } else {
        base.sensors.clone()
    };
    let setup = Setup {
        sensors,
        zones,
        ..base
    };
    let server = Server::start(setup).await;
    let sensor = server.sensors.get("pole").expect("configured").clone();
    for _ in 0..200 {
        if let Some(a) = sensor.bound() {
            return (server, sensor, a);
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    panic!("the sensor socket is never bound");
}

/// Waits until every assembled rotation is accounted for (answered, superseded, refused).
pub async fn settle(sensor: &SensorState) {
    let c = &sensor.counters;
    for _ in 0..500 {
        let frames = c.frames.load(Ordering::Relaxed);
        let done = c.detected.load(Ordering::Relaxed)
            + c.superseded.load(Ordering::Relaxed)
            + c.refused.load(Ordering::Relaxed);
        if frames > 0 && done == frames {
            return;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    panic!("rotations still in flight: {:?}", sensor.status());
}
