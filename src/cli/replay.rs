//! `cyolo replay`: send a pcap capture's UDP payloads to a socket at their recorded pace, as
//! the sensor did: to feed `cyolo serve --sensor …` without a sensor, or to load-test it.
//!
//! Pacing follows the capture's timestamps divided by `--speed` against an absolute clock
//! (see [`complex_yolo::sensor::replay`]); `--loop` replays again from the start, each pass
//! with its own clock, until Ctrl-C or `--max-packets`.

use anyhow::{Context, bail};
use complex_yolo::sensor::replay::{Replay, ReplayStats};
use std::net::SocketAddr;
use std::path::PathBuf;

/// Arguments of `cyolo replay`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Classic libpcap capture (Ethernet, IPv4 UDP) to replay.
    pub capture: PathBuf,
    /// Where to send the datagrams.
    #[arg(long, env = "CYOLO_REPLAY_TO", default_value = "127.0.0.1:2368")]
    pub to: SocketAddr,
    /// Pace factor: 1 the recorded pace, 2 twice as fast, 0 as fast as possible.
    #[arg(long, env = "CYOLO_REPLAY_SPEED", default_value_t = 1.0)]
    pub speed: f64,
    /// Replay the capture again and again (until Ctrl-C or --max-packets).
    #[arg(long = "loop", env = "CYOLO_REPLAY_LOOP")]
    pub repeat: bool,
    /// Only datagrams to this UDP destination port in the capture (0: all of them).
    #[arg(long, env = "CYOLO_REPLAY_PORT", default_value_t = 2368)]
    pub port: u16,
    /// Local address to send from.
    #[arg(long, env = "CYOLO_REPLAY_BIND", default_value = "0.0.0.0:0")]
    pub bind: SocketAddr,
    /// Stop after this many datagrams in all (across passes with --loop).
    #[arg(long, env = "CYOLO_REPLAY_MAX_PACKETS")]
    pub max_packets: Option<u64>,
}

/// Runs `cyolo replay`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if !(args.speed.is_finite() && args.speed >= 0.0) {
        bail!("--speed must be a finite number >= 0 (0: as fast as possible)");
    }
    let mut replay = Replay::from_pcap(&args.capture, args.port)
        .with_context(|| format!("loading {}", args.capture.display()))?;
    outln!(
        "{}: {} datagrams over {:.3} s",
        args.capture.display(),
        replay.len(),
        replay.span().as_secs_f64()
    )?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(async move {
        let socket = tokio::net::UdpSocket::bind(args.bind)
            .await
            .with_context(|| format!("binding {}", args.bind))?;
        let mut total = ReplayStats::default();
        let mut left = args.max_packets;
        let mut passes = 0usize;
        let mut interrupted = false;
        loop {
            if let Some(n) = left {
                if n == 0 {
                    break;
                }
                if n < replay.len() as u64 {
                    replay.truncate(n as usize);
                }
            }
            let pass = tokio::select! {
                r = replay.send(&socket, args.to, args.speed, |_| false) => r?,
                _ = tokio::signal::ctrl_c() => {
                    interrupted = true;
                    break;
                }
            };
            passes += 1;
            if args.repeat {
                outln!("pass {passes}: {}", summary(&pass))?;
            }
            total.add(&pass);
            left = left.map(|n| n.saturating_sub(pass.sent));
            if !args.repeat {
                break;
            }
        }
        outln!(
            "sent to {}{}: {}{}",
            args.to,
            if passes == 1 {
                String::new()
            } else {
                format!(" in {passes} passes")
            },
            summary(&total),
            if interrupted {
                " (interrupted; the last pass is not counted)"
            } else {
                ""
            }
        )?;
        Ok(())
    })
}

fn summary(s: &ReplayStats) -> String {
    format!(
        "{} datagrams ({:.2} MB) in {:.3} s: {:.0} datagrams/s, {:.1} Mbit/s \
         (capture span {:.3} s; worst lag {:.1} ms)",
        s.sent,
        s.bytes as f64 / 1e6,
        s.elapsed.as_secs_f64(),
        s.packets_per_s(),
        s.mbit_per_s(),
        s.capture_span.as_secs_f64(),
        s.max_lag.as_secs_f64() * 1e3
    )
}
