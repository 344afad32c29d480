//! The load test end to end over the deterministic fake backend: the served stack on
//! loopback driven by real HTTP and gRPC clients, no model and no ONNX Runtime. What is
//! asserted is what the run did (its runs, counts and causes), never how fast.

use super::*;
use crate::engine::WorkerBackend;
use crate::engine::fake::{self, FakeBackend};
use crate::service::{Service, ServiceConfig};
use bytes::Bytes;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A car-sized block of points centred at `(x, y)`, as frame bytes (the fake sees a car).
fn car_frame(x: f32, y: f32) -> Bytes {
    let mut out = Vec::new();
    for i in 0..40 {
        for j in 0..16 {
            let p = [
                x - 2.0 + i as f32 * 0.1,
                y - 0.75 + j as f32 * 0.1,
                -1.0,
                0.3,
            ];
            out.extend(p.iter().flat_map(|v| v.to_le_bytes()));
        }
    }
    Bytes::from(out)
}

fn settings(profile: Profile, sensors: usize) -> Settings {
    Settings {
        model: PathBuf::from("fake.onnx"),
        profile,
        transport: Transport::Http,
        mode: Mode::Closed,
        sensors,
        rate: 10.0,
        duration_s: 0.3,
        warmup_s: 0.0,
        max_in_flight: 8,
        pcap: PathBuf::from(DEFAULT_PCAP),
        sensor_keys: String::new(),
        find_capacity: false,
        p99_budget_ms: 100.0,
        max_drop_percent: 1.0,
        max_sensors: 4,
        bare_s: 0.05,
        request_timeout_ms: 10_000,
        grpc_stream_window: 4,
    }
}

/// Each run's service over a fresh fake, warmed up; counts the services built.
fn fake_builder(
    built: &mut usize,
) -> impl FnMut(&Path, ServiceConfig) -> Result<Service, BoxError> {
    move |_model, config| {
        *built += 1;
        let backend = FakeBackend::new(fake::meta(64, 128, &[8, 16]));
        let service = Service::from_backends(vec![Box::new(backend) as WorkerBackend], config)?;
        if !service.wait_ready(Duration::from_secs(60)) {
            return Err("the fake did not warm up".into());
        }
        Ok(service)
    }
}

#[test]
fn the_serving_profile_runs_http_and_grpc_closed_loop_over_the_fake() {
    let mut built = 0;
    let mut lines = Vec::new();
    let frames = vec![car_frame(15.0, 2.0), car_frame(25.0, -3.0)];
    let report = {
        let mut build = fake_builder(&mut built);
        run(
            &settings(Profile::Serving, 2),
            frames,
            &mut build,
            &mut |l| lines.push(l.to_string()),
        )
        .expect("the load test runs over the fake")
    };
    assert_eq!(built, 3, "one freshly built service a run");
    let runs: Vec<_> = report
        .runs
        .iter()
        .map(|r| (r.transport, r.mode, r.sensors))
        .collect();
    assert_eq!(
        runs,
        [
            ("http", "closed", 1),
            ("http", "closed", 2),
            ("grpc", "closed", 2)
        ]
    );
    for r in &report.runs {
        // Closed loop: each sensor's first frame goes out inside the window, and the fake
        // answers every frame.
        assert!(r.answered >= r.sensors as u64, "{}: {r:?}", r.transport);
        assert_eq!(r.offered, r.answered, "{}: nothing dropped", r.transport);
        assert_eq!(r.drops.total(), 0);
        assert!(r.rate_hz.is_none() && r.held.is_none());
    }
    assert_eq!(report.model_name, "fake 0.0.1");
    assert_eq!(report.model, "fake.onnx");
    assert!(report.bare.runs >= 3, "{:?}", report.bare);
    assert_eq!((report.max_in_flight, report.stream_window), (8, 4));
    assert!(report.capacity.is_none());
    // What `cyolo loadtest` writes to stderr: each run's start and end, the bare figure
    // measured on the first run's engine before its traffic.
    assert!(
        lines[0].starts_with("http closed loop: 1 sensor(s)"),
        "{lines:?}"
    );
    assert!(lines[1].starts_with("bare inference"), "{lines:?}");
    assert!(
        lines
            .iter()
            .any(|l| l.starts_with("grpc closed loop: 2 sensor(s)"))
    );
    assert_eq!(
        lines.iter().filter(|l| l.starts_with("  answered")).count(),
        3
    );
    let table = table(&report);
    assert!(table.contains("grpc") && table.contains("http"), "{table}");
}

#[test]
fn refused_settings_and_inputs_build_nothing() {
    let mut built = 0;
    {
        let mut build = fake_builder(&mut built);
        let e = run(
            &settings(Profile::Single, 0),
            vec![car_frame(15.0, 2.0)],
            &mut build,
            &mut |_| {},
        )
        .unwrap_err();
        assert!(
            matches!(&e, LoadtestError::Setting(m) if m.contains("--sensors")),
            "{e}"
        );
        let e = run(
            &settings(Profile::Single, 1),
            Vec::new(),
            &mut build,
            &mut |_| {},
        )
        .unwrap_err();
        assert!(matches!(e, LoadtestError::Input(_)), "{e}");
    }
    assert_eq!(built, 0);
}
