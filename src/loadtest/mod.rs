//! The load test behind `cyolo loadtest`: the served stack in process on loopback ports,
//! driven by N simulated sensors for D seconds over HTTP, gRPC or UDP, open or closed
//! loop; latency percentiles from an HDR histogram, drops by cause, the server's own stage
//! timings, and the bare inference rate measured back to back in the same process before
//! the run. A [`Profile`] names a set of runs: one as the settings say, or `serving` (HTTP
//! with one client, HTTP with N, gRPC with N streams, all closed loop): every end-to-end
//! figure of the project comes from here, with one client per transport and one recorder.
//!
//! * [`settings`]: what a load test is asked to do, and the bounds it is checked against;
//! * `runner`: the runs, each on a freshly built service ([`run`]);
//! * `schedule`: the open-loop schedule, the recorded window, the capacity search;
//! * [`stats`]: per-sensor records (histogram, drops by cause, stage sums), also the
//!   recorder of `cyolo bench`;
//! * `drive`: open and closed loop over any transport;
//! * `http`, `grpc`, `udp`: the transports (reqwest, the generated tonic client, live
//!   sensors fed by a replayed capture);
//! * [`report`]: the figures, as a Markdown table and (serialised) as JSON;
//! * [`error`]: why a load test stopped;
//! * `tests`: the load test end to end over the fake backend (real clients, no model).
//!
//! Bounded: at most [`MAX_DURATION_S`] s a run, [`MAX_SENSORS`] sensors, and a capacity
//! search of at most [`MAX_SEARCH_S`] s in all; traffic goes to 127.0.0.1 only. The caller
//! builds each run's service ([`BuildService`]), so the load test runs exactly what
//! `cyolo serve` would.

mod drive;
pub mod error;
mod grpc;
mod http;
pub mod report;
mod runner;
mod schedule;
pub mod settings;
pub mod stats;
mod udp;

pub use error::{BoxError, LoadtestError};
pub use report::{Report, table};
pub use runner::{BuildService, run};
pub use settings::{
    DEFAULT_PCAP, MAX_DURATION_S, MAX_SEARCH_S, MAX_SENSORS, Mode, Plan, Profile, Settings,
    Transport, WARMUP_WAIT,
};
pub use stats::Recorder;

#[cfg(test)]
mod tests;
