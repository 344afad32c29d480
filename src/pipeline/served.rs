//! The model in service and its replacement without a failed frame.
//!
//! Each frame takes the model in service once, when it starts ([`Served`], behind an
//! `Arc`), and keeps it to the end: its BEV is encoded for that model's grid, queued on
//! that model's engine and decoded with that model's metadata, whatever a reload does
//! meanwhile. A reload puts a new [`Served`] in place; the old one is handed back as a
//! [`Retired`] model that waits for the last frame holding it, then stops its workers.

use crate::bev::{BevEncoder, BevTensor};
use crate::engine::{Device, Engine, EngineConfig};
use crate::model::ModelMeta;
use crate::onnx::TensorInfo;
use crate::pointcloud::Point;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A pooled BEV encoder with the buffer of turned points a `surround` frame's second view
/// is encoded from.
pub(super) struct Encoders {
    pub(super) encoder: BevEncoder,
    pub(super) turned: Vec<Point>,
}

/// Pooled [`Encoders`] and an output tensor (which remembers what it holds, so the next
/// encode into it clears sparsely; one frame a view).
pub(super) struct BevSlot {
    pub(super) encoders: Encoders,
    pub(super) buf: BevTensor,
}

/// One model in service: its engine and the BEV buffers sized for its grid.
pub(super) struct Served {
    pub(super) engine: Arc<Engine>,
    pool: Mutex<Vec<BevSlot>>,
    pool_cap: usize,
}

impl Served {
    pub(super) fn new(engine: Arc<Engine>) -> Arc<Served> {
        let c = engine.config();
        let pool_cap = (c.queue_size + c.workers * c.max_batch + 2).max(4);
        Arc::new(Served {
            engine,
            pool: Mutex::new(Vec::new()),
            pool_cap,
        })
    }

    pub(super) fn meta(&self) -> &ModelMeta {
        self.engine.meta()
    }

    /// A pooled encoder and buffer, or new ones for this model's grid.
    pub(super) fn take_slot(&self) -> BevSlot {
        let slot = self.pool.lock().unwrap_or_else(|e| e.into_inner()).pop();
        slot.unwrap_or_else(|| {
            let spec = &self.meta().bev;
            BevSlot {
                encoders: Encoders {
                    encoder: BevEncoder::new(spec),
                    turned: Vec::new(),
                },
                buf: BevTensor::new(spec, 1),
            }
        })
    }

    /// Returns encoders and a tensor (of any number of frames) of this model's grid
    /// (dropped when the pool is full).
    pub(super) fn put_slot(&self, encoders: Encoders, buf: BevTensor) {
        let bev = &self.meta().bev;
        let [frames, channels, rows, cols] = buf.shape();
        if frames == 0 || [channels, rows, cols] != [3, bev.rows, bev.cols] {
            return;
        }
        let mut pool = self.pool.lock().unwrap_or_else(|e| e.into_inner());
        if pool.len() < self.pool_cap {
            pool.push(BevSlot { encoders, buf });
        }
    }
}

/// The model in service when it was taken, read as its metadata.
pub struct ModelRef(pub(super) Arc<Engine>);

impl ModelRef {
    /// The engine serving that model.
    pub fn engine(&self) -> &Arc<Engine> {
        &self.0
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        self.0.path()
    }

    /// The device inference runs on (`Cpu` or `Cuda`).
    pub fn device(&self) -> Device {
        self.0.device()
    }

    /// The engine's settings (the device asked for among them).
    pub fn engine_config(&self) -> &EngineConfig {
        self.0.config()
    }

    /// The model's inputs.
    pub fn inputs(&self) -> &[TensorInfo] {
        self.0.inputs()
    }

    /// The model's outputs.
    pub fn outputs(&self) -> &[TensorInfo] {
        self.0.outputs()
    }
}

impl std::ops::Deref for ModelRef {
    type Target = ModelMeta;

    fn deref(&self) -> &ModelMeta {
        self.0.meta()
    }
}

/// A model that a reload took out of service.
pub struct Retired(pub(super) Arc<Served>);

impl std::fmt::Debug for Retired {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple("Retired").field(&self.0.engine).finish()
    }
}

impl Retired {
    /// Its engine.
    pub fn engine(&self) -> &Arc<Engine> {
        &self.0.engine
    }

    /// Blocks until no frame holds the old model any more (at most `timeout`), then
    /// shuts its workers down after they answer what is queued. Returns whether every
    /// frame had let go in time (if not, the stragglers are still answered: the workers
    /// finish the queue; a frame that had not queued yet gets `unavailable`).
    pub fn drain(self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        let mut idle = Arc::strong_count(&self.0) == 1;
        while !idle && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
            idle = Arc::strong_count(&self.0) == 1;
        }
        self.0.engine.shutdown();
        idle
    }
}
