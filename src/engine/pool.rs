//! The inference worker pool: dedicated std threads, each owning one [`Backend`] (an
//! ONNX Runtime session in the product), fed by one bounded queue, with micro-batching
//! and a warm-up run. No lock is held while a worker waits for jobs.
//!
//! A job that finds workers idle wakes the one that went idle last: at low load one
//! session runs every frame with its memory warm, where waking them in turn would find
//! each one's cold (two workers at one 10 Hz sensor ran each rotation 1.15× slower than
//! one worker did).

use super::backend::{Backend, BackendInfo};
use super::{Device, EngineConfig, EngineError, HeadOutput, OnnxModel};
use crate::bev::BevTensor;
use crate::model::ModelMeta;
use crate::onnx::TensorInfo;
use ndarray::{ArrayView4, s};
use std::collections::VecDeque;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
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
    warmed: AtomicUsize,
    warm_failed: AtomicBool,
    ready: AtomicBool,
    queue: Mutex<Queue>,
    /// One a worker: where it waits while idle.
    wake: Vec<Condvar>,
}

/// The jobs not yet taken and the workers waiting for one.
#[derive(Default)]
struct Queue {
    jobs: VecDeque<Job>,
    /// Idle workers, the one that went idle last on top.
    idle: Vec<usize>,
    /// No more jobs are accepted; the workers exit once `jobs` is empty.
    closed: bool,
}

impl Shared {
    fn queue(&self) -> MutexGuard<'_, Queue> {
        self.queue.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The inference worker pool. Cheap to share behind an `Arc`; dropping it (or
/// [`Engine::shutdown`]) lets the workers finish the queued jobs and exit.
pub struct Engine {
    shared: Arc<Shared>,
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
            warmed: AtomicUsize::new(0),
            warm_failed: AtomicBool::new(false),
            ready: AtomicBool::new(false),
            queue: Mutex::default(),
            wake: (0..backends.len()).map(|_| Condvar::new()).collect(),
        });
        let mut workers = Vec::new();
        for (i, backend) in backends.into_iter().enumerate() {
            let (own, observer) = (shared.clone(), observer.clone());
            let spawned = std::thread::Builder::new()
                .name(format!("cyolo-infer-{i}"))
                .spawn(move || worker(i, backend, own, observer));
            match spawned {
                Ok(handle) => workers.push(handle),
                Err(e) => {
                    // The ones started exit at once: nothing was queued.
                    let engine = Engine {
                        shared,
                        workers: Mutex::new(workers),
                    };
                    engine.shutdown();
                    return Err(EngineError::Device(format!("cannot spawn worker: {e}")));
                }
            }
        }
        Ok(Engine {
            shared,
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
        let mut queue = self.shared.queue();
        if queue.closed {
            return Err(Refused {
                error: EngineError::Stopped,
                input,
            });
        }
        if queue.jobs.len() >= self.shared.config.queue_size {
            return Err(Refused {
                error: EngineError::QueueFull,
                input,
            });
        }
        let (reply, rx) = oneshot::channel();
        queue.jobs.push_back(Job {
            input,
            submitted: Instant::now(),
            reply,
        });
        // The worker that went idle last: its session is the warm one.
        if let Some(&w) = queue.idle.last() {
            self.shared.wake[w].notify_one();
        }
        Ok(rx)
    }

    /// Jobs waiting in the queue (not yet taken by a worker).
    pub fn queue_depth(&self) -> usize {
        self.shared.queue().jobs.len()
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
        self.shared.queue().closed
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
        self.shared.queue().closed = true;
        for w in &self.shared.wake {
            w.notify_all();
        }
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

/// Waits, as idle worker `index`, until `queue` holds a job, it is closed, or (with a
/// deadline) the deadline passes; the worker is off the idle list again on return.
fn wait_for_job<'a>(
    shared: &'a Shared,
    index: usize,
    mut queue: MutexGuard<'a, Queue>,
    deadline: Option<Instant>,
) -> MutexGuard<'a, Queue> {
    queue.idle.push(index);
    while queue.jobs.is_empty() && !queue.closed {
        let cv = &shared.wake[index];
        match deadline {
            None => queue = cv.wait(queue).unwrap_or_else(|e| e.into_inner()),
            Some(d) => {
                let left = d.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    break;
                }
                queue = cv
                    .wait_timeout(queue, left)
                    .unwrap_or_else(|e| e.into_inner())
                    .0;
            }
        }
    }
    queue.idle.retain(|&w| w != index);
    // More jobs than the one it takes now: the next idle worker takes the next.
    if queue.jobs.len() > 1
        && let Some(&w) = queue.idle.last()
    {
        shared.wake[w].notify_one();
    }
    queue
}

fn worker(
    index: usize,
    mut backend: WorkerBackend,
    shared: Arc<Shared>,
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
    loop {
        let mut queue = shared.queue();
        if queue.jobs.is_empty() {
            queue = wait_for_job(&shared, index, queue, None);
        }
        // Closed and drained: every accepted job has been answered.
        let Some(first) = queue.jobs.pop_front() else {
            break;
        };
        let mut frames = first.input.frames();
        let mut jobs = vec![first];
        let deadline = Instant::now() + shared.config.batch_wait;
        while frames < max_batch {
            // Take what is already queued, then wait for the rest until the deadline.
            if queue.jobs.is_empty() {
                if queue.closed || Instant::now() >= deadline {
                    break;
                }
                queue = wait_for_job(&shared, index, queue, Some(deadline));
            }
            let Some(next) = queue.jobs.pop_front() else {
                break;
            };
            frames += next.input.frames();
            jobs.push(next);
        }
        drop(queue);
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
