//! A prefetching batch loader: worker threads read, augment and encode frames into a
//! bounded channel while the model trains; batches come out in a fixed order (a function
//! of the seed and the epoch only), so a run is reproducible whatever the thread timing.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use super::augment::{AugmentConfig, augment_sample};
use super::mix::Mix;
use super::{Batch, BatchBuilder, DataError, sample_rng};

/// How a [`Loader`] walks a split.
#[derive(Debug, Clone, PartialEq)]
pub struct LoaderConfig {
    /// Frames per batch.
    pub batch_size: usize,
    /// Worker threads (at least 1).
    pub workers: usize,
    /// Finished batches that may wait in the channel.
    pub prefetch: usize,
    /// Shuffle the frame order every epoch (seeded).
    pub shuffle: bool,
    /// Drop a last, incomplete batch.
    pub drop_last: bool,
    /// Augmentation, and ground-truth pasting when the [`Mix`] has it (`None` = neither:
    /// validation).
    pub augment: Option<AugmentConfig>,
    /// Seed of the shuffle and of the augmentation.
    pub seed: u64,
    /// IoU above which non-best anchors are ignored in the no-object term (`None` = never).
    pub ignore_iou: Option<f32>,
}

impl LoaderConfig {
    /// An unshuffled, unaugmented pass over every frame (validation).
    pub fn eval(batch_size: usize, workers: usize) -> Self {
        Self {
            batch_size,
            workers,
            prefetch: 2,
            shuffle: false,
            drop_last: false,
            augment: None,
            seed: 0,
            ignore_iou: None,
        }
    }
}

/// The frame indices of each batch of `epoch`, in delivery order.
pub fn epoch_batches(frames: usize, cfg: &LoaderConfig, epoch: u64) -> Vec<Vec<usize>> {
    let mut order: Vec<usize> = (0..frames).collect();
    if cfg.shuffle {
        let mut rng =
            ChaCha8Rng::seed_from_u64(cfg.seed ^ epoch.wrapping_mul(0x2545_F491_4F6C_DD1D));
        order.shuffle(&mut rng);
    }
    let bs = cfg.batch_size.max(1);
    let mut batches: Vec<Vec<usize>> = order.chunks(bs).map(<[usize]>::to_vec).collect();
    if cfg.drop_last && batches.len() > 1 && batches.last().is_some_and(|b| b.len() < bs) {
        batches.pop();
    }
    batches
}

struct Shared {
    stop: AtomicBool,
    next_job: AtomicUsize,
    /// Index of the batch the consumer waits for; workers stay within a window ahead of it.
    delivered: Mutex<usize>,
    moved: Condvar,
}

/// An iterator over one epoch's batches, built in the background.
pub struct Loader {
    rx: Option<Receiver<(usize, Result<Batch, DataError>)>>,
    pending: BTreeMap<usize, Result<Batch, DataError>>,
    next: usize,
    total: usize,
    shared: Arc<Shared>,
    workers: Vec<JoinHandle<()>>,
}

impl Loader {
    /// Starts the workers for epoch `epoch` of `mix` (e.g. [`Mix::single`]).
    pub fn new(mix: Arc<Mix>, cfg: &LoaderConfig, epoch: u64) -> Self {
        let plan = mix.plan(cfg.seed, epoch);
        let jobs: Vec<Vec<(usize, usize, usize)>> = epoch_batches(plan.len(), cfg, epoch)
            .into_iter()
            .map(|b| b.into_iter().map(|k| (k, plan[k].0, plan[k].1)).collect())
            .collect();
        let jobs = Arc::new(jobs);
        let total = jobs.len();
        let workers_n = cfg.workers.max(1);
        let window = cfg.prefetch.max(1) + workers_n;
        let (tx, rx) = sync_channel(cfg.prefetch.max(1));
        let shared = Arc::new(Shared {
            stop: AtomicBool::new(false),
            next_job: AtomicUsize::new(0),
            delivered: Mutex::new(0),
            moved: Condvar::new(),
        });
        let workers = (0..workers_n)
            .map(|_| {
                let (mix, jobs, shared, tx) =
                    (mix.clone(), jobs.clone(), shared.clone(), tx.clone());
                let cfg = cfg.clone();
                std::thread::spawn(move || worker(&mix, &jobs, &shared, tx, &cfg, epoch, window))
            })
            .collect();
        Self {
            rx: Some(rx),
            pending: BTreeMap::new(),
            next: 0,
            total,
            shared,
            workers,
        }
    }

    /// Batches in the epoch.
    pub fn batches(&self) -> usize {
        self.total
    }
}

/// One batch job: `(epoch position, source, frame index)` per item.
type Job = Vec<(usize, usize, usize)>;

fn worker(
    mix: &Mix,
    jobs: &[Job],
    shared: &Shared,
    tx: SyncSender<(usize, Result<Batch, DataError>)>,
    cfg: &LoaderConfig,
    epoch: u64,
    window: usize,
) {
    let mut builder = BatchBuilder::new(mix.meta(), cfg.ignore_iou);
    loop {
        let k = shared.next_job.fetch_add(1, Ordering::SeqCst);
        if k >= jobs.len() || shared.stop.load(Ordering::SeqCst) {
            return;
        }
        {
            let mut delivered = shared.delivered.lock().unwrap_or_else(|e| e.into_inner());
            while k >= *delivered + window && !shared.stop.load(Ordering::SeqCst) {
                delivered = shared
                    .moved
                    .wait(delivered)
                    .unwrap_or_else(|e| e.into_inner());
            }
        }
        if shared.stop.load(Ordering::SeqCst) {
            return;
        }
        let result = jobs[k]
            .iter()
            .map(|&(k, source, i)| {
                let mut s = mix.load((source, i))?;
                if let Some(aug) = &cfg.augment {
                    // Position k of the epoch (the frame index for a single source).
                    let mut rng = sample_rng(cfg.seed, epoch, k);
                    mix.paste(&mut s, &mut rng);
                    augment_sample(&mut s, aug, &mut rng);
                }
                Ok(s)
            })
            .collect::<Result<Vec<_>, DataError>>()
            .map(|samples| builder.build(&samples));
        if tx.send((k, result)).is_err() {
            return;
        }
    }
}

impl Iterator for Loader {
    type Item = Result<Batch, DataError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.next >= self.total {
            return None;
        }
        let item = loop {
            if let Some(b) = self.pending.remove(&self.next) {
                break b;
            }
            match self.rx.as_ref().map(Receiver::recv) {
                Some(Ok((k, b))) => {
                    self.pending.insert(k, b);
                }
                _ => break Err(DataError::WorkerLost),
            }
        };
        self.next += 1;
        *self
            .shared
            .delivered
            .lock()
            .unwrap_or_else(|e| e.into_inner()) = self.next;
        self.shared.moved.notify_all();
        if item.is_err() {
            // An error ends the epoch.
            self.next = self.total;
        }
        Some(item)
    }
}

impl Drop for Loader {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        self.shared.moved.notify_all();
        self.rx = None;
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn epochs_cover_every_frame_once_and_shuffle_by_seed() {
        let mut cfg = LoaderConfig::eval(3, 1);
        assert_eq!(
            epoch_batches(7, &cfg, 0),
            vec![vec![0, 1, 2], vec![3, 4, 5], vec![6]]
        );
        cfg.shuffle = true;
        cfg.seed = 5;
        let a = epoch_batches(50, &cfg, 0);
        let b = epoch_batches(50, &cfg, 1);
        assert_eq!(a, epoch_batches(50, &cfg, 0));
        assert_ne!(a, b);
        let mut all: Vec<usize> = a.concat();
        all.sort_unstable();
        assert_eq!(all, (0..50).collect::<Vec<_>>());
        cfg.drop_last = true;
        assert_eq!(epoch_batches(50, &cfg, 0).len(), 16);
    }
}
