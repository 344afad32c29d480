//! The inference worker pool: dedicated std threads, each owning one [`Backend`] (an
//! ONNX Runtime session in the product), fed by one bounded multi-consumer queue, with
//! micro-batching and a warm-up run. No lock is held while a worker waits for jobs.

use super::backend::{Backend, BackendInfo};
use super::{Device, EngineConfig, EngineError, HeadOutput, OnnxModel};
use crate::bev::BevTensor;
use crate::model::ModelMeta;
use crate::onnx::TensorInfo;
use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TrySendError};
use ndarray::{ArrayView4, s};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tokio::sync::oneshot;

/// What one micro-batch looked like, reported to a [`BatchObserver`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchStats {
    /// Frames in the batch (batch items: a multi-frame job counts each of its frames).
    pub size: usize,
    /// Time the batch spent in ONNX Runtime.
    pub inference: Duration,
}

/// Called by a worker after every batch (e.g. to feed a batch-size histogram).
pub type BatchObserver = Arc<dyn Fn(&BatchStats) + Send + Sync>;

/// The answer to one job.
#[derive(Debug)]
pub struct JobOutput {
    /// This job's heads (`[frames, channels, h, w]` each, its frames in its input's order,
    /// heads in metadata order), or why not.
    pub result: Result<Vec<HeadOutput>, EngineError>,
    /// The job's input tensor, handed back for reuse.
    pub input: BevTensor,
    /// Time from submission until its batch started.
    pub queue: Duration,
    /// Time its batch spent in ONNX Runtime.
    pub inference: Duration,
    /// Frames in its batch (its own and those of the jobs it ran with).
    pub batch_size: usize,
}

/// A refused submission, with the input buffer handed back.
#[derive(Debug)]
pub struct Refused {
    /// Why: [`EngineError::QueueFull`] or [`EngineError::Stopped`].
    pub error: EngineError,
    /// The input tensor.
    pub input: BevTensor,
}

struct Job {
    input: BevTensor,
    submitted: Instant,
    reply: oneshot::Sender<JobOutput>,
}

/// A backend a worker thread can own.
pub type WorkerBackend = Box<dyn Backend + Send>;

struct Shared {
    info: BackendInfo,
    config: EngineConfig,
    depth: AtomicUsize,
    warmed: AtomicUsize,
    warm_failed: AtomicBool,
    ready: AtomicBool,
}

/// The inference worker pool. Cheap to share behind an `Arc`; dropping it (or
/// [`Engine::shutdown`]) lets the workers finish the queued jobs and exit.
pub struct Engine {
    shared: Arc<Shared>,
    sender: Mutex<Option<Sender<Job>>>,
    workers: Mutex<Vec<JoinHandle<()>>>,
}

impl std::fmt::Debug for Engine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Engine")
            .field("model", &self.shared.info.path)
            .field("device", &self.shared.info.device)
            .field("config", &self.shared.config)
            .finish_non_exhaustive()
    }
}

impl Engine {
    /// Loads the workers' sessions of the model at `path` ([`super::load_sessions`]) and
    /// starts the workers.
    /// Returns once the sessions exist; warm-up runs in the background (see [`Engine::is_ready`]).
    pub fn start(
        path: &Path,
        config: EngineConfig,
        observer: Option<BatchObserver>,
    ) -> Result<Engine, EngineError> {
        let models = super::load_sessions(path, &config)?;
        Engine::from_models(models, config, observer)
    }

    /// Starts one worker per model (all sessions of the same model file).
    pub fn from_models(
        models: Vec<OnnxModel>,
        config: EngineConfig,
        observer: Option<BatchObserver>,
    ) -> Result<Engine, EngineError> {
        let backends = models
            .into_iter()
            .map(|m| Box::new(m) as WorkerBackend)
            .collect();
        Engine::from_backends(backends, config, observer)
    }

    /// Starts one worker per backend (all serving the same model: the first one's
    /// [`BackendInfo`] is the engine's).
    pub fn from_backends(
        backends: Vec<WorkerBackend>,
        config: EngineConfig,
        observer: Option<BatchObserver>,
    ) -> Result<Engine, EngineError> {
        let first = backends
            .first()
            .ok_or_else(|| EngineError::Device("no worker sessions".into()))?;
        let shared = Arc::new(Shared {
            info: first.info().clone(),
            config: EngineConfig {
                workers: backends.len(),
                queue_size: config.queue_size.max(1),
                max_batch: config.max_batch.max(1),
                ..config
            },
            depth: AtomicUsize::new(0),
            warmed: AtomicUsize::new(0),
            warm_failed: AtomicBool::new(false),
            ready: AtomicBool::new(false),
        });
        let (tx, rx) = crossbeam_channel::bounded::<Job>(shared.config.queue_size);
        let mut workers = Vec::new();
        for (i, backend) in backends.into_iter().enumerate() {
            let (shared, rx, observer) = (shared.clone(), rx.clone(), observer.clone());
            let handle = std::thread::Builder::new()
                .name(format!("cyolo-infer-{i}"))
                .spawn(move || worker(i, backend, shared, rx, observer))
                .map_err(|e| EngineError::Device(format!("cannot spawn worker: {e}")))?;
            workers.push(handle);
        }
        Ok(Engine {
            shared,
            sender: Mutex::new(Some(tx)),
            workers: Mutex::new(workers),
        })
    }

    /// Queues one job: a tensor of one or more frames of the model's grid (the views of
    /// one rotation), answered together and run in one batch. Never blocks: a full queue
    /// is refused at once with [`EngineError::QueueFull`]. An accepted job is always answered.
    pub fn submit(&self, input: BevTensor) -> Result<oneshot::Receiver<JobOutput>, Refused> {
        let bev = &self.shared.info.meta.bev;
        let [frames, channels, rows, cols] = input.shape();
        if frames == 0 || [channels, rows, cols] != [3, bev.rows, bev.cols] {
            let error = EngineError::Input(format!(
                "got a {:?} tensor, expected frames of 3 x {} x {}",
                input.shape(),
                bev.rows,
                bev.cols
            ));
            return Err(Refused { error, input });
        }
        let guard = self.sender.lock().unwrap_or_else(|e| e.into_inner());
        let Some(tx) = guard.as_ref() else {
            return Err(Refused {
                error: EngineError::Stopped,
                input,
            });
        };
        let (reply, rx) = oneshot::channel();
        self.shared.depth.fetch_add(1, Ordering::SeqCst);
        let job = Job {
            input,
            submitted: Instant::now(),
            reply,
        };
        match tx.try_send(job) {
            Ok(()) => Ok(rx),
            Err(e) => {
                self.shared.depth.fetch_sub(1, Ordering::SeqCst);
                let (error, job) = match e {
                    TrySendError::Full(job) => (EngineError::QueueFull, job),
                    TrySendError::Disconnected(job) => (EngineError::Stopped, job),
                };
                Err(Refused {
                    error,
                    input: job.input,
                })
            }
        }
    }

    /// Jobs waiting in the queue (not yet taken by a worker).
    pub fn queue_depth(&self) -> usize {
        self.shared.depth.load(Ordering::SeqCst)
    }

    /// True once every worker has finished its warm-up run.
    pub fn is_ready(&self) -> bool {
        self.shared.ready.load(Ordering::SeqCst)
    }

    /// True when a worker's warm-up run failed: the engine never becomes ready.
    pub fn warm_up_failed(&self) -> bool {
        self.shared.warm_failed.load(Ordering::SeqCst)
    }

    /// Waits up to `timeout` for [`Engine::is_ready`]; returns whether it became ready
    /// (at once `false` when a warm-up run failed or the engine was shut down).
    pub fn wait_ready(&self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        while !self.is_ready() {
            if Instant::now() >= deadline || self.sender_closed() || self.warm_up_failed() {
                return self.is_ready();
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        true
    }

    fn sender_closed(&self) -> bool {
        self.sender
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .is_none()
    }

    /// The model's metadata.
    pub fn meta(&self) -> &ModelMeta {
        &self.shared.info.meta
    }

    /// The device actually used.
    pub fn device(&self) -> Device {
        self.shared.info.device
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.shared.info.path
    }

    /// The model's inputs.
    pub fn inputs(&self) -> &[TensorInfo] {
        &self.shared.info.inputs
    }

    /// The model's outputs.
    pub fn outputs(&self) -> &[TensorInfo] {
        &self.shared.info.outputs
    }

    /// The effective configuration (workers, queue size and batch clamped to at least 1).
    pub fn config(&self) -> &EngineConfig {
        &self.shared.config
    }

    /// Stops accepting jobs, lets the workers answer everything queued, and joins them.
    pub fn shutdown(&self) {
        self.sender.lock().unwrap_or_else(|e| e.into_inner()).take();
        let workers = std::mem::take(&mut *self.workers.lock().unwrap_or_else(|e| e.into_inner()));
        for w in workers {
            let _ = w.join();
        }
    }
}

impl Drop for Engine {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn worker(
    index: usize,
    mut backend: WorkerBackend,
    shared: Arc<Shared>,
    rx: Receiver<Job>,
    observer: Option<BatchObserver>,
) {
    let max_batch = shared.config.max_batch;
    // Warm-up: the first run allocates and plans; do it before serving.
    let started = Instant::now();
    let mut warm_ok = true;
    for b in [1, max_batch] {
        let zeros = BevTensor::new(&shared.info.meta.bev, b);
        let run =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| backend.run(zeros.view())));
        if let Err(e) = run.unwrap_or_else(|_| Err(EngineError::Inference("panicked".into()))) {
            tracing::error!(worker = index, batch = b, error = %e, "warm-up run failed");
            shared.warm_failed.store(true, Ordering::SeqCst);
            warm_ok = false;
            break;
        }
        if max_batch == 1 {
            break;
        }
    }
    if warm_ok {
        tracing::info!(
            worker = index,
            ms = started.elapsed().as_secs_f64() * 1e3,
            "worker warmed up"
        );
        if shared.warmed.fetch_add(1, Ordering::SeqCst) + 1 == shared.config.workers {
            shared.ready.store(true, Ordering::SeqCst);
        }
    }
    let mut batch_buf: Vec<f32> = Vec::new();
    // Each worker waits on the shared receiver on its own: no lock while waiting.
    while let Ok(first) = rx.recv() {
        let mut frames = first.input.frames();
        let mut jobs = vec![first];
        let deadline = Instant::now() + shared.config.batch_wait;
        while frames < max_batch {
            // Take what is already queued, then wait for the rest until the deadline.
            let next = match rx.try_recv() {
                Ok(j) => j,
                Err(_) => {
                    let left = deadline.saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        break;
                    }
                    match rx.recv_timeout(left) {
                        Ok(j) => j,
                        Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => break,
                    }
                }
            };
            frames += next.input.frames();
            jobs.push(next);
        }
        shared.depth.fetch_sub(jobs.len(), Ordering::SeqCst);
        run_batch(&mut backend, jobs, &mut batch_buf, observer.as_ref());
    }
    tracing::debug!(worker = index, "worker stopped");
}

fn run_batch(
    backend: &mut WorkerBackend,
    jobs: Vec<Job>,
    batch_buf: &mut Vec<f32>,
    observer: Option<&BatchObserver>,
) {
    let n: usize = jobs.iter().map(|j| j.input.frames()).sum();
    let start = Instant::now();
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        if jobs.len() == 1 {
            backend.run(jobs[0].input.view())
        } else {
            batch_buf.clear();
            for j in &jobs {
                batch_buf.extend_from_slice(j.input.as_slice());
            }
            let [_, c, h, w] = jobs[0].input.shape();
            let batch = ArrayView4::from_shape((n, c, h, w), batch_buf.as_slice())
                .map_err(|e| EngineError::Input(e.to_string()))?;
            backend.run(batch)
        }
    }))
    .unwrap_or_else(|_| Err(EngineError::Inference("the backend panicked".into())));
    let inference = start.elapsed();
    if let Some(obs) = observer {
        obs(&BatchStats { size: n, inference });
    }
    let mut b = 0;
    for job in jobs {
        let (from, to) = (b, b + job.input.frames());
        b = to;
        let result = match &result {
            Ok(heads) => Ok(heads
                .iter()
                .map(|h| h.slice(s![from..to, .., .., ..]).to_owned())
                .collect()),
            // One error for the whole batch, handed to each of its frames.
            Err(EngineError::Inference(m)) => Err(EngineError::Inference(m.clone())),
            Err(e) => Err(EngineError::Inference(e.to_string())),
        };
        let queue = start.saturating_duration_since(job.submitted);
        // A receiver that went away (client disconnected) is not an error here.
        let _ = job.reply.send(JobOutput {
            result,
            input: job.input,
            queue,
            inference,
            batch_size: n,
        });
    }
}
