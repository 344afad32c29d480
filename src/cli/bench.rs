//! `cyolo bench`: one run on one machine that times every stage of the serving path
//! on real frames and sets each figure next to the bare ONNX Runtime inference time
//! measured in the same run.
//!
//! 1. BEV encoding at the model's grid and at the thesis grid (512 × 1024): the scalar
//!    reference, the fast encoder, and a plain `fill(0.0)` of the output tensor (the
//!    memset floor); median over `--repeat` rounds of every frame.
//! 2. Bare inference: [`OnnxModel::run`] of one session at batch 1 (median and p99 over
//!    `--iterations`) and at batch 4 (median run, per frame).
//! 3. Decode + NMS ([`erpn::postprocess`]) on the real outputs of step 2.
//! 4. HTTP end to end: the server `cyolo serve` builds ([`super::serve::build_service`]),
//!    in process on `127.0.0.1:0`; one client posting `--requests` frames one after
//!    another (p50 / p99), then `--clients` concurrent clients sharing `--requests`
//!    frames (frames/s, p50 / p99); the frames/s are compared with the 30 frames/s
//!    real-time target.
//! 5. gRPC: one `DetectStream` of `--requests` frames with `--stream-window` in flight
//!    ([`grpc::bench_stream`]), frames/s and p50 / p99 from hand-over to answer.
//!
//! Everything is bounded by the counts; the server stops when the run ends. Figures go
//! to stdout as a Markdown table, and with `--json` to a file.

mod grpc;

use super::{DEFAULT_MODEL, EngineArgs, serve};
use anyhow::{Context, bail};
use complex_yolo::bev::{self, BevEncoder};
use complex_yolo::engine::{self, HeadOutput, OnnxModel};
use complex_yolo::erpn::{self, DecodeParams};
use complex_yolo::http::{self, HttpConfig};
use complex_yolo::model::{BevSpec, ModelMeta};
use complex_yolo::pipeline::PipelineConfig;
use complex_yolo::pointcloud::{self, Point};
use serde::Serialize;
use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// The real-time target, frames per second.
pub const TARGET_FPS: f64 = 30.0;
/// The frames `--frames` reads by default (the repository's KITTI sample).
pub const DEFAULT_FRAMES: &str = "../shared/data/kitti/training/velodyne";
/// Batch size of the batched inference figure.
const BATCH: usize = 4;
/// Longest wait for the served engine's warm-up.
const WARMUP_WAIT: Duration = Duration::from_secs(300);
/// Per-request client timeout.
const REQUEST_TIMEOUT: Duration = Duration::from_secs(60);

/// Arguments of `cyolo bench`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// ONNX model file with `complex_yolo` metadata.
    #[arg(long, env = "CYOLO_BENCH_MODEL", default_value = DEFAULT_MODEL)]
    pub model: PathBuf,
    /// Directory of KITTI .bin frames (every `*.bin` in it, sorted by name).
    #[arg(long, env = "CYOLO_BENCH_FRAMES", default_value = DEFAULT_FRAMES)]
    pub frames: PathBuf,
    /// Rounds over all frames for the BEV and decode timings (the median is reported).
    #[arg(long, env = "CYOLO_BENCH_REPEAT", default_value_t = 20)]
    pub repeat: usize,
    /// Bare inference runs at batch 1 (batch 4 runs a quarter as many, at least 3).
    #[arg(long, env = "CYOLO_BENCH_ITERATIONS", default_value_t = 50)]
    pub iterations: usize,
    /// HTTP requests of the sequential phase, in all of the concurrent phase, and frames
    /// of the gRPC stream.
    #[arg(long, env = "CYOLO_BENCH_REQUESTS", default_value_t = 200)]
    pub requests: usize,
    /// Concurrent HTTP clients of the second phase.
    #[arg(long, env = "CYOLO_BENCH_CLIENTS", default_value_t = 4)]
    pub clients: usize,
    /// Frames in flight on the gRPC stream.
    #[arg(long, env = "CYOLO_BENCH_STREAM_WINDOW", default_value_t = complex_yolo::grpc::DEFAULT_STREAM_WINDOW)]
    pub stream_window: usize,
    /// Also write the figures here as JSON.
    #[arg(long, env = "CYOLO_BENCH_JSON")]
    pub json: Option<PathBuf>,
    #[command(flatten)]
    pub engine: EngineArgs,
}

/// One benchmark frame.
struct Frame {
    bytes: bytes::Bytes,
    points: Vec<Point>,
}

/// BEV timings at one grid, ms per frame.
#[derive(Debug, Clone, Serialize)]
struct BevFigures {
    grid: &'static str,
    rows: usize,
    cols: usize,
    scalar_ms: f64,
    fast_ms: f64,
    memset_ms: f64,
    /// The fast encoder's tensors equal the scalar reference's, bit for bit.
    identical: bool,
    avx2: bool,
}

/// Bare ONNX Runtime figures, ms.
#[derive(Debug, Clone, Serialize)]
struct InferenceFigures {
    batch1_median_ms: f64,
    batch1_p99_ms: f64,
    batch1_runs: usize,
    batch4_median_ms: f64,
    batch4_per_frame_ms: f64,
    batch4_runs: usize,
}

/// Latencies of one HTTP phase.
#[derive(Debug, Clone, Serialize)]
struct HttpPhase {
    clients: usize,
    requests: usize,
    /// Requests not answered 200 (left out of the latencies).
    failed: usize,
    p50_ms: f64,
    p99_ms: f64,
    mean_ms: f64,
    frames_per_s: f64,
}

/// Everything one run measured.
#[derive(Debug, Clone, Serialize)]
struct Figures {
    model: String,
    model_name: String,
    device: String,
    cpus: usize,
    intra_threads: usize,
    workers: usize,
    max_batch: usize,
    frames: usize,
    mean_points: f64,
    bev: Vec<BevFigures>,
    inference: InferenceFigures,
    decode_ms: f64,
    mean_detections: f64,
    http_sequential: HttpPhase,
    http_concurrent: HttpPhase,
    grpc_stream: HttpPhase,
    stream_window: usize,
    target_fps: f64,
    pipeline_fps: f64,
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// The `q` quantile (nearest rank) of `v`; 0 when empty.
fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let rank = (q * s.len() as f64).ceil() as usize;
    s[rank.clamp(1, s.len()) - 1]
}

fn median(v: &[f64]) -> f64 {
    quantile(v, 0.5)
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Every `*.bin` of `dir`, sorted by name.
fn load_frames(dir: &Path) -> anyhow::Result<Vec<Frame>> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read the frame directory {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "bin"))
        .collect();
    paths.sort();
    if paths.is_empty() {
        bail!("no .bin frames in {}", dir.display());
    }
    paths
        .iter()
        .map(|p| {
            let bytes = std::fs::read(p).with_context(|| format!("cannot read {}", p.display()))?;
            let points = pointcloud::parse(&bytes, usize::MAX)
                .with_context(|| format!("frame {}", p.display()))?
                .points
                .into_owned();
            Ok(Frame {
                bytes: bytes.into(),
                points,
            })
        })
        .collect()
}

/// Times the scalar reference, the fast encoder and the memset floor at `spec`.
fn bench_bev(grid: &'static str, spec: &BevSpec, frames: &[Frame], repeat: usize) -> BevFigures {
    let mut scalar = BevEncoder::new(spec);
    let mut fast = BevEncoder::new(spec);
    let mut reference = vec![0f32; spec.frame_len()];
    let mut buf = vec![0f32; spec.frame_len()];
    let mut identical = true;
    for f in frames {
        scalar.encode_scalar(&f.points, &mut reference);
        fast.encode(&f.points, &mut buf);
        identical &= reference
            .iter()
            .zip(&buf)
            .all(|(a, b)| a.to_bits() == b.to_bits());
    }
    let (mut t_scalar, mut t_fast, mut t_memset) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..repeat {
        for f in frames {
            let t = Instant::now();
            black_box(scalar.encode_scalar(black_box(&f.points), &mut reference));
            t_scalar.push(ms(t.elapsed()));
            let t = Instant::now();
            black_box(fast.encode(black_box(&f.points), &mut buf));
            t_fast.push(ms(t.elapsed()));
            let t = Instant::now();
            reference.fill(0.0);
            black_box(&mut reference);
            t_memset.push(ms(t.elapsed()));
        }
    }
    BevFigures {
        grid,
        rows: spec.rows,
        cols: spec.cols,
        scalar_ms: median(&t_scalar),
        fast_ms: median(&t_fast),
        memset_ms: median(&t_memset),
        identical,
        avx2: fast.uses_avx2(),
    }
}

/// Bare inference at batch 1 and 4; returns the figures and each frame's heads.
fn bench_inference(
    model: &OnnxModel,
    frames: &[Frame],
    iterations: usize,
) -> anyhow::Result<(InferenceFigures, Vec<Vec<HeadOutput>>)> {
    let spec = &model.meta().bev;
    let mut enc = BevEncoder::new(spec);
    let inputs: Vec<Vec<f32>> = frames
        .iter()
        .map(|f| {
            let mut buf = vec![0f32; spec.frame_len()];
            enc.encode(&f.points, &mut buf);
            buf
        })
        .collect();
    let mut batch = Vec::with_capacity(BATCH * spec.frame_len());
    for i in 0..BATCH {
        batch.extend_from_slice(&inputs[i % inputs.len()]);
    }
    // Warm-up (first runs allocate and pick kernels); keeps every frame's heads.
    let heads = inputs
        .iter()
        .map(|x| model.run(x, 1))
        .collect::<Result<Vec<_>, _>>()?;
    model.run(&batch, BATCH)?;
    let mut t1 = Vec::with_capacity(iterations);
    for i in 0..iterations {
        let t = Instant::now();
        black_box(model.run(&inputs[i % inputs.len()], 1)?);
        t1.push(ms(t.elapsed()));
    }
    let runs4 = (iterations / BATCH).max(3);
    let mut t4 = Vec::with_capacity(runs4);
    for _ in 0..runs4 {
        let t = Instant::now();
        black_box(model.run(&batch, BATCH)?);
        t4.push(ms(t.elapsed()));
    }
    let b4 = median(&t4);
    Ok((
        InferenceFigures {
            batch1_median_ms: median(&t1),
            batch1_p99_ms: quantile(&t1, 0.99),
            batch1_runs: iterations,
            batch4_median_ms: b4,
            batch4_per_frame_ms: b4 / BATCH as f64,
            batch4_runs: runs4,
        },
        heads,
    ))
}

/// Decode + NMS + lift with the model's default thresholds; (median ms, mean boxes).
fn bench_decode(meta: &ModelMeta, heads: &[Vec<HeadOutput>], repeat: usize) -> (f64, f64) {
    let params = DecodeParams::from(meta.defaults);
    let mut times = Vec::new();
    let mut boxes = Vec::new();
    for _ in 0..repeat {
        for frame in heads {
            let Some(views) = engine::views(frame, 0) else {
                continue;
            };
            let t = Instant::now();
            let dets = black_box(erpn::postprocess(meta, &views, &params));
            times.push(ms(t.elapsed()));
            boxes.push(dets.len() as f64);
        }
    }
    (median(&times), mean(&boxes))
}

/// Posts one frame; the latency in ms, or `None` when not answered 200.
async fn post(client: &reqwest::Client, url: &str, body: bytes::Bytes) -> Option<f64> {
    let t = Instant::now();
    let r = client
        .post(url)
        .header("content-type", "application/octet-stream")
        .body(body)
        .send()
        .await;
    match r {
        Ok(r) if r.status() == 200 => {
            // Read the whole answer: the latency is until the last byte.
            r.bytes().await.ok()?;
            Some(ms(t.elapsed()))
        }
        Ok(r) => {
            let status = r.status();
            let text = r.text().await.unwrap_or_default();
            tracing::warn!(%status, body = %text, "request refused");
            None
        }
        Err(e) => {
            tracing::warn!(error = %e, "request failed");
            None
        }
    }
}

fn phase(clients: usize, requests: usize, lat: &[f64], wall: Duration) -> HttpPhase {
    HttpPhase {
        clients,
        requests,
        failed: requests - lat.len(),
        p50_ms: median(lat),
        p99_ms: quantile(lat, 0.99),
        mean_ms: mean(lat),
        frames_per_s: lat.len() as f64 / wall.as_secs_f64(),
    }
}

/// The sequential and the concurrent HTTP phases against a server on 127.0.0.1:0.
async fn bench_http(
    state: http::AppState,
    bodies: Vec<bytes::Bytes>,
    requests: usize,
    clients: usize,
) -> anyhow::Result<(HttpPhase, HttpPhase)> {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .context("cannot listen on 127.0.0.1:0")?;
    let addr = listener.local_addr()?;
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(http::serve(listener, state, async {
        let _ = stopped.await;
    }));
    let client = reqwest::Client::builder()
        .timeout(REQUEST_TIMEOUT)
        .build()
        .context("HTTP client")?;
    let url = format!("http://{addr}/v1/detect");
    for b in &bodies {
        if post(&client, &url, b.clone()).await.is_none() {
            bail!("the in-process server does not answer frames (see the log)");
        }
    }

    let mut lat = Vec::with_capacity(requests);
    let t = Instant::now();
    for i in 0..requests {
        lat.extend(post(&client, &url, bodies[i % bodies.len()].clone()).await);
    }
    let sequential = phase(1, requests, &lat, t.elapsed());

    let next = Arc::new(AtomicUsize::new(0));
    let bodies = Arc::new(bodies);
    let t = Instant::now();
    let tasks: Vec<_> = (0..clients)
        .map(|_| {
            let (client, url, next, bodies) =
                (client.clone(), url.clone(), next.clone(), bodies.clone());
            tokio::spawn(async move {
                let mut lat = Vec::new();
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= requests {
                        break lat;
                    }
                    lat.extend(post(&client, &url, bodies[i % bodies.len()].clone()).await);
                }
            })
        })
        .collect();
    let mut lat = Vec::with_capacity(requests);
    for task in tasks {
        lat.extend(task.await.context("client task")?);
    }
    let concurrent = phase(clients, requests, &lat, t.elapsed());

    let _ = stop.send(());
    server.await.context("server task")??;
    Ok((sequential, concurrent))
}

/// Runs `cyolo bench`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.repeat == 0
        || args.iterations == 0
        || args.requests == 0
        || args.clients == 0
        || args.stream_window == 0
    {
        bail!(
            "--repeat, --iterations, --requests, --clients and --stream-window must be at least 1"
        );
    }
    let frames = load_frames(&args.frames)?;
    let mean_points = mean(
        &frames
            .iter()
            .map(|f| f.points.len() as f64)
            .collect::<Vec<_>>(),
    );
    args.engine.init_runtime()?;
    let config = args.engine.config();
    eprintln!("loading {} ...", args.model.display());
    let model = OnnxModel::load(&args.model, &config)?;
    let meta = model.meta().clone();

    eprintln!("BEV: {} frames x {} rounds ...", frames.len(), args.repeat);
    let bev = vec![
        bench_bev("model", &meta.bev, &frames, args.repeat),
        bench_bev("thesis", &bev::thesis_spec(), &frames, args.repeat),
    ];
    eprintln!("bare inference: {} runs ...", args.iterations);
    let (inference, heads) = bench_inference(&model, &frames, args.iterations)?;
    let device = model.device().to_string();
    drop(model);
    eprintln!("decode + NMS ...");
    let (decode_ms, mean_detections) = bench_decode(&meta, &heads, args.repeat);

    eprintln!(
        "HTTP: {} sequential requests, then {} clients ...",
        args.requests, args.clients
    );
    let service = serve::build_service(
        &args.model,
        &args.engine,
        PipelineConfig::default(),
        HttpConfig::default(),
        WARMUP_WAIT,
    )?;
    if !service.engine.is_ready() {
        bail!("the served engine did not warm up within {WARMUP_WAIT:?}");
    }
    let engine = service.engine.clone();
    let (pipeline, metrics) = (
        service.state.pipeline.clone(),
        service.state.metrics.clone(),
    );
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("cyolo-bench")
        .build()?;
    let bodies: Vec<bytes::Bytes> = frames.iter().map(|f| f.bytes.clone()).collect();
    let result = rt.block_on(async {
        let http = bench_http(service.state, bodies.clone(), args.requests, args.clients).await?;
        eprintln!(
            "gRPC: one stream of {} frames, window {} ...",
            args.requests, args.stream_window
        );
        let stream =
            grpc::bench_stream(pipeline, metrics, bodies, args.requests, args.stream_window)
                .await?;
        anyhow::Ok((http, stream))
    });
    engine.shutdown();
    let ((http_sequential, http_concurrent), grpc_stream) = result?;

    let c = engine.config();
    let figures = Figures {
        model: args.model.display().to_string(),
        model_name: format!("{} {}", meta.name, meta.version),
        device,
        cpus: std::thread::available_parallelism().map_or(0, |n| n.get()),
        intra_threads: c.intra_threads,
        workers: c.workers,
        max_batch: c.max_batch,
        frames: frames.len(),
        mean_points,
        bev,
        inference,
        decode_ms,
        mean_detections,
        pipeline_fps: http_concurrent.frames_per_s,
        http_sequential,
        http_concurrent,
        grpc_stream,
        stream_window: args.stream_window,
        target_fps: TARGET_FPS,
    };
    print!("{}", table(&figures));
    if let Some(p) = &args.json {
        let text = serde_json::to_string_pretty(&figures)?;
        std::fs::write(p, text + "\n").with_context(|| format!("cannot write {}", p.display()))?;
        println!("\nwrote {}", p.display());
    }
    Ok(())
}

/// The Markdown report.
fn table(f: &Figures) -> String {
    let inf = f.inference.batch1_median_ms;
    let mut out = String::new();
    let mut line = |s: String| {
        out += &s;
        out.push('\n');
    };
    line(format!(
        "model {} ({}), device {}, {} CPUs, intra-threads {}, served with {} worker(s), max batch {}",
        f.model, f.model_name, f.device, f.cpus, f.intra_threads, f.workers, f.max_batch
    ));
    line(format!(
        "{} real frames, {:.0} points on average\n",
        f.frames, f.mean_points
    ));
    line("| stage | ms/frame | × inference | notes |".into());
    line("|---|---:|---:|---|".into());
    let mut row = |name: String, v: f64, note: String| {
        line(format!("| {name} | {v:.3} | {:.3} | {note} |", v / inf));
    };
    for b in &f.bev {
        let grid = format!("{}×{} ({} grid)", b.rows, b.cols, b.grid);
        let same = if b.identical {
            "identical to the scalar tensors"
        } else {
            "DIFFERS from the scalar tensors"
        };
        row(
            format!("BEV scalar reference, {grid}"),
            b.scalar_ms,
            "median".into(),
        );
        row(
            format!("BEV fast encoder, {grid}"),
            b.fast_ms,
            format!(
                "median, {same}, avx2 {}, {:.1}× faster than scalar",
                b.avx2,
                b.scalar_ms / b.fast_ms
            ),
        );
        row(
            format!("BEV memset floor (`fill(0.0)`), {grid}"),
            b.memset_ms,
            format!("{:.1} MB tensor", (b.rows * b.cols * 3 * 4) as f64 / 1e6),
        );
    }
    let i = &f.inference;
    row(
        "ONNX Runtime inference, batch 1, median".into(),
        i.batch1_median_ms,
        format!("{} runs", i.batch1_runs),
    );
    row(
        "ONNX Runtime inference, batch 1, p99".into(),
        i.batch1_p99_ms,
        format!("{} runs", i.batch1_runs),
    );
    row(
        format!("ONNX Runtime inference, batch {BATCH}, per frame"),
        i.batch4_per_frame_ms,
        format!(
            "median run {:.3} ms over {} runs",
            i.batch4_median_ms, i.batch4_runs
        ),
    );
    row(
        "decode + NMS + 3D lift".into(),
        f.decode_ms,
        format!(
            "median, model thresholds, {:.1} boxes/frame",
            f.mean_detections
        ),
    );
    for (p, what) in [(&f.http_sequential, "1 client"), (&f.http_concurrent, "")] {
        let who = if what.is_empty() {
            format!("{} clients", p.clients)
        } else {
            what.to_string()
        };
        let failed = if p.failed > 0 {
            format!(", {} FAILED", p.failed)
        } else {
            String::new()
        };
        row(
            format!("HTTP /v1/detect end to end, {who}, p50"),
            p.p50_ms,
            format!("{} requests{failed}", p.requests),
        );
        row(
            format!("HTTP /v1/detect end to end, {who}, p99"),
            p.p99_ms,
            format!("{} requests{failed}", p.requests),
        );
        row(
            format!("HTTP /v1/detect end to end, {who}, throughput"),
            1e3 / p.frames_per_s,
            format!("{:.2} frames/s", p.frames_per_s),
        );
    }
    let g = &f.grpc_stream;
    let failed = if g.failed > 0 {
        format!(", {} FAILED", g.failed)
    } else {
        String::new()
    };
    let what = format!("gRPC DetectStream, 1 stream, window {}", f.stream_window);
    let note = format!(
        "{} frames fed back to back (latency counts the frames queued ahead){failed}",
        g.requests
    );
    row(format!("{what}, p50"), g.p50_ms, note.clone());
    row(format!("{what}, p99"), g.p99_ms, note);
    row(
        format!("{what}, throughput"),
        1e3 / g.frames_per_s,
        format!("{:.2} frames/s", g.frames_per_s),
    );
    let verdict = if f.pipeline_fps >= f.target_fps {
        "meets"
    } else {
        "misses"
    };
    line(format!(
        "\nend to end (HTTP, {} clients): {:.2} frames/s against the {:.0} frames/s target: \
         {verdict} it ({:.2}× the target; bare inference alone allows {:.2} frames/s at batch 1, \
         {:.2} at batch {BATCH})",
        f.http_concurrent.clients,
        f.pipeline_fps,
        f.target_fps,
        f.pipeline_fps / f.target_fps,
        1e3 / inf,
        1e3 / f.inference.batch4_per_frame_ms,
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.5), 50.0);
        assert_eq!(quantile(&v, 0.99), 99.0);
        assert_eq!(quantile(&v, 1.0), 100.0);
        assert_eq!(quantile(&[3.0, 1.0, 2.0], 0.5), 2.0);
        assert_eq!(quantile(&[7.0], 0.99), 7.0);
        assert_eq!(quantile(&[], 0.5), 0.0);
    }
}
