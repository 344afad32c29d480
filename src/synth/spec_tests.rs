//! Tests of sensor specs: the files in `configs/sensors/` for the built-in models give
//! their frames byte for byte, a custom spec's points lie on its lasers, azimuth offsets
//! shift a laser's columns, and bad files are refused naming the field.

use super::*;
use crate::pointcloud::Point;
use crate::synth::{Mount, SequenceConfig, SynthConfig, simulate_frame, write_capture};

fn file(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("configs/sensors")
        .join(format!("{name}.yaml"))
}

fn load(name: &str) -> SensorSpec {
    SensorSpec::load(&file(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn frame_bytes(cfg: &SynthConfig, i: usize) -> (Vec<u8>, String) {
    let f = simulate_frame(cfg, i);
    let objects = format!("{:?} {:?}", f.objects, f.tilt);
    (bytemuck::cast_slice(&f.points).to_vec(), objects)
}

#[test]
fn builtin_files_hold_the_builtin_numbers() {
    for sensor in SensorType::ALL {
        let spec = load(sensor.name());
        assert_eq!(spec.name, sensor.name());
        let builtin = SynthConfig {
            sensor,
            ..SynthConfig::default()
        };
        // The same f32s, so the same rays (the file lists lasers by id, the built-in
        // table top to bottom).
        assert_eq!(spec.lidar(), builtin.lidar(), "{sensor}");
        assert_eq!(
            SensorSpec::builtin(sensor).lidar(),
            builtin.lidar(),
            "{sensor}"
        );
        assert_eq!(spec.lasers(), sensor.num_lasers());
    }
}

#[test]
fn builtin_files_give_the_builtin_frames_byte_for_byte() {
    for (sensor, mount) in [
        (SensorType::Hdl64e, Mount::Roof),
        (SensorType::Hdl32e, Mount::Roof),
        (SensorType::Vlp32c, Mount::Pole { height: 5.0 }),
        (SensorType::Vlp16, Mount::Pole { height: 4.0 }),
    ] {
        let builtin = SynthConfig {
            sensor,
            seed: 11,
            mount,
            ..SynthConfig::default()
        };
        let from_file = SynthConfig {
            sensor_spec: Some(load(sensor.name())),
            ..builtin.clone()
        };
        let a = frame_bytes(&builtin, 1);
        assert!(a.0.len() > 16 * 1000, "{sensor}: {} bytes", a.0.len());
        assert!(a == frame_bytes(&from_file, 1), "{sensor}: frames differ");
    }
    // One number changed is another frame.
    let base = SynthConfig {
        sensor: SensorType::Vlp16,
        seed: 11,
        ..SynthConfig::default()
    };
    let mut spec = load("vlp-16");
    spec.dropout = 0.08;
    let changed = SynthConfig {
        sensor_spec: Some(spec),
        ..base.clone()
    };
    assert_ne!(frame_bytes(&base, 0).0, frame_bytes(&changed, 0).0);
}

/// Elevation of a point seen from the sensor, degrees.
fn elevation(p: &Point) -> f32 {
    p.z.atan2(p.x.hypot(p.y)).to_degrees()
}

#[test]
fn a_custom_spec_fires_its_own_lasers() {
    let spec = load("example-40");
    assert_eq!(spec.lasers(), 40);
    assert!((spec.azimuth_step() - 0.2).abs() < 1e-6);
    let cfg = SynthConfig {
        sensor_spec: Some(spec.clone()),
        seed: 3,
        ..SynthConfig::default()
    };
    cfg.validate().unwrap();
    assert_eq!(cfg.lidar().columns(), 1800);
    let mut hit = [0usize; 40];
    let mut points = 0;
    for i in 0..2 {
        let f = simulate_frame(&cfg, i);
        assert!(f.points.len() <= 40 * 1800);
        points += f.points.len();
        for p in &f.points {
            let el = elevation(p);
            // The noise is along the ray, so a point keeps its laser's elevation.
            let (k, d) = spec
                .elevations_deg
                .iter()
                .map(|e| (e - el).abs())
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            assert!(d < 0.01, "{p:?} at {el}° is on no laser");
            hit[k] += 1;
            let r = (p.x * p.x + p.y * p.y + p.z * p.z).sqrt();
            assert!((0.45..=150.5).contains(&r), "{p:?} at {r} m");
        }
    }
    assert!(points > 20_000, "{points} points in 2 frames");
    let seen = hit.iter().filter(|n| **n > 0).count();
    // Every laser down to −20° returns (the road, façades, trees, cars); the lowest
    // ones mostly meet the recording car's own roof.
    assert!(seen >= 36, "{seen} of 40 lasers returned: {hit:?}");
    assert!(hit[..36].iter().all(|n| *n > 100), "{hit:?}");
}

#[test]
fn azimuth_offsets_shift_a_lasers_columns() {
    let text = |offsets: &str| {
        format!(
            "name: offset\nelevations_deg: [-10, -12]\n{offsets}rotation_hz: 10\n\
             azimuth_step_deg: 1\nmin_range_m: 1\nmax_range_m: 50\ndropout: 0\n"
        )
    };
    // Where in its 1° column a point lies: 0.5 at the column's centre.
    let phase = |p: &Point| {
        let az = p.y.atan2(p.x).to_degrees();
        (az + 180.0).rem_euclid(1.0)
    };
    let plain = SensorSpec::from_yaml(&text(""), "plain").unwrap();
    let shifted =
        SensorSpec::from_yaml(&text("azimuth_offsets_deg: [0, 0.3]\n"), "shifted").unwrap();
    for (spec, upper, lower) in [(plain, 0.5, 0.5), (shifted, 0.5, 0.8)] {
        let cfg = SynthConfig {
            sensor_spec: Some(spec),
            seed: 5,
            ..SynthConfig::default()
        };
        let f = simulate_frame(&cfg, 0);
        assert!(f.points.len() > 300, "{}", f.points.len());
        for p in &f.points {
            let want = if elevation(p) > -11.0 { upper } else { lower };
            assert!(
                (phase(p) - want).abs() < 0.01,
                "{p:?}: {} not {want}",
                phase(p)
            );
        }
    }
}

/// A valid spec with `line` replacing the line that starts as it does (or appended).
fn with(line: &str) -> String {
    let base = "name: t\nelevations_deg: [2, -1, -15]\nrotation_hz: 10\n\
                azimuth_step_deg: 0.2\nmin_range_m: 1\nmax_range_m: 100\n";
    let key = line.split(':').next().unwrap();
    let mut out: Vec<String> = base
        .lines()
        .filter(|l| !l.starts_with(&format!("{key}:")))
        .map(str::to_string)
        .collect();
    out.push(line.to_string());
    out.join("\n")
}

#[test]
fn bad_specs_are_refused_naming_the_field() {
    assert!(SensorSpec::from_yaml(&with("dropout: 0.1"), "ok").is_ok());
    for (line, field) in [
        ("colour: red", "colour"),
        ("intensity: {brightness: 2}", "brightness"),
        ("elevations_deg: []", "`elevations_deg`"),
        ("elevations_deg: [2, .nan]", "`elevations_deg[1]`"),
        ("elevations_deg: [95, 0]", "`elevations_deg[0]`"),
        ("elevations_deg: [0, -90]", "`elevations_deg[1]`"),
        ("elevations_deg: [a, b]", "elevations_deg"),
        ("min_range_m: -1", "`min_range_m`"),
        ("max_range_m: -100", "`max_range_m`"),
        ("max_range_m: .inf", "`max_range_m`"),
        ("min_range_m: 100", "`min_range_m`"),
        ("rotation_hz: 0", "`rotation_hz`"),
        ("firing_rate_hz: 18000", "`azimuth_step_deg`"),
        ("azimuth_step_deg: 0", "`azimuth_step_deg`"),
        ("azimuth_offsets_deg: [1, 2]", "`azimuth_offsets_deg`"),
        ("range_noise_m: -0.1", "`range_noise_m`"),
        ("dropout: 1.5", "`dropout`"),
        ("intensity: {gain: .nan}", "`intensity.gain`"),
        ("intensity: {zero_below: 2}", "`intensity.zero_below`"),
        ("name: ''", "`name`"),
    ] {
        let text = with(line);
        let err = SensorSpec::from_yaml(&text, "t.yaml")
            .unwrap_err()
            .to_string();
        assert!(err.contains(field), "{line}: {err}");
    }
    // A missing field is named too, and a firing rate alone gives the step.
    let text = with("max_range_m: 100").replace("max_range_m: 100", "");
    let err = SensorSpec::from_yaml(&text, "t.yaml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("max_range_m"), "{err}");
    let text = with("firing_rate_hz: 9000").replace("azimuth_step_deg: 0.2\n", "");
    let spec = SensorSpec::from_yaml(&text, "t.yaml").unwrap();
    assert!((spec.azimuth_step() - 0.4).abs() < 1e-6);
    let err = SensorSpec::load(&file("no-such-sensor")).unwrap_err();
    assert!(matches!(err, SpecError::Io { .. }), "{err}");
}

#[test]
fn a_spec_has_no_capture_and_synth_json_records_it() {
    let spec = load("example-40");
    let cfg = SequenceConfig {
        sequences: 1,
        synth: SynthConfig {
            sensor_spec: Some(spec.clone()),
            frames: 1,
            ..SynthConfig::default()
        },
        ..SequenceConfig::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let err = write_capture(&cfg, 0, &dir.path().join("x.pcap")).unwrap_err();
    assert!(err.to_string().contains("no packet format"), "{err}");
    assert!(!dir.path().join("x.pcap").exists());
    // `config` holds the whole spec in place of the settings it replaces.
    let json = serde_json::to_value(&cfg.synth).unwrap();
    assert_eq!(json["sensor_spec"]["name"], "example-40");
    assert_eq!(
        json["sensor_spec"]["elevations_deg"]
            .as_array()
            .unwrap()
            .len(),
        40
    );
    assert_eq!(json["sensor_spec"]["intensity"]["gamma"], 0.8f32 as f64);
    for gone in ["sensor", "range_noise", "dropout", "max_range"] {
        assert!(json.get(gone).is_none(), "{gone} in {json}");
    }
    let back: SensorSpec = serde_json::from_value(json["sensor_spec"].clone()).unwrap();
    assert_eq!(back, spec);
    let plain = serde_json::to_value(SynthConfig::default()).unwrap();
    assert_eq!(plain["sensor"], "hdl-64e");
    assert!(plain.get("sensor_spec").is_none());
}
