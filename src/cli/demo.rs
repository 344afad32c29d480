//! `cyolo demo`: the live-sensor demo in one command. Writes a simulated HDL-32E capture of
//! street traffic seen from a pole (`cyolo synth --sequence --sequences 1 --seed 7 --pcap`)
//! and the zones that count on it (`configs/zones-demo.yaml`, embedded) into a folder, and
//! prints the commands that serve, replay and watch it.

use anyhow::Context;
use complex_yolo::synth::{self, SequenceConfig};
use complex_yolo::velodyne::SensorType;
use std::path::PathBuf;

/// The zones of the demo street (the shipped `configs/zones-demo.yaml`).
const ZONES: &str = include_str!("../../configs/zones-demo.yaml");

/// The seed of the demo street: cars in four lanes, parked cars, a pedestrian and a
/// cyclist on the sensor's pavement.
const SEED: u64 = 7;

/// Arguments of `cyolo demo`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Folder to write `demo.pcap` and `zones.yaml` into (created).
    #[arg(long, env = "CYOLO_DEMO_OUT", default_value = "demo")]
    pub out: PathBuf,
    /// Rotations (frames, 10 a second) of traffic in the capture.
    #[arg(long, env = "CYOLO_DEMO_FRAMES", default_value_t = 300)]
    pub frames: usize,
    /// Simulated sensor: hdl-32e, vlp-16 or vlp-32c.
    #[arg(long, env = "CYOLO_DEMO_SENSOR", default_value_t = SensorType::Hdl32e)]
    pub sensor: SensorType,
    /// Worker threads (0: one per core).
    #[arg(long, env = "CYOLO_DEMO_THREADS", default_value_t = 0)]
    pub threads: usize,
}

/// Runs `cyolo demo`.
pub fn run(args: Args) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let (pcap, zones) = (args.out.join("demo.pcap"), args.out.join("zones.yaml"));
    std::fs::write(&zones, ZONES).with_context(|| format!("writing {}", zones.display()))?;
    let defaults = SequenceConfig::default();
    let cfg = SequenceConfig {
        sequences: 1,
        synth: synth::SynthConfig {
            seed: SEED,
            sensor: args.sensor,
            frames: args.frames,
            threads: args.threads,
            ..defaults.synth
        },
        ..defaults
    };
    let r = synth::write_capture(&cfg, 0, &pcap)
        .with_context(|| format!("writing the demo capture {}", pcap.display()))?;
    let seen: Vec<String> = r.seen.iter().map(|(c, n)| format!("{c} {n}")).collect();
    outln!(
        "wrote {} ({} {} packets, {:.1} s of traffic; road users seen: {}) and {}",
        pcap.display(),
        r.packets,
        args.sensor,
        r.span_s,
        seen.join(", "),
        zones.display()
    )?;
    outln!(
        "\nserve it (one shell):\n  cyolo serve --sensor demo=udp://127.0.0.1:2368,type={} --zones {}\n\
         replay it (another):\n  cyolo replay {} --to 127.0.0.1:2368 --loop\n\
         watch it:\n  http://localhost:8080/?sensor=demo (the viewer)\n  \
         curl -s localhost:8080/v1/sensors/demo/detections | jq '.tracks, .zones'\n  \
         curl -s localhost:8080/metrics | grep cyolo_zone_",
        args.sensor,
        zones.display(),
        pcap.display()
    )?;
    Ok(())
}
