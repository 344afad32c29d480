//! The zones in force, shared by every sensor, and their hot reload: the file is checked
//! every few seconds ([`ZoneConfig::watch`]) and re-read when its modification time or
//! size changed. A file that does not parse or check is refused with an error log and a
//! counted failure; the zones in force stay as they were.

use super::{Zone, ZoneError, read_file};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::time::{Duration, SystemTime};
use tokio::sync::watch;

/// How often [`ZoneConfig::watch`] looks at the file.
pub const RELOAD_INTERVAL: Duration = Duration::from_secs(2);

/// The zones in force: a generation number (raised by each successful reload) and the
/// zones.
#[derive(Debug)]
pub struct ZoneConfig {
    path: Option<PathBuf>,
    current: RwLock<(u64, Arc<[Zone]>)>,
    stamp: Mutex<Option<(SystemTime, u64)>>,
    reloads: AtomicU64,
    failures: AtomicU64,
}

impl Default for ZoneConfig {
    fn default() -> Self {
        ZoneConfig {
            path: None,
            current: RwLock::new((0, Arc::from(Vec::new()))),
            stamp: Mutex::new(None),
            reloads: AtomicU64::new(0),
            failures: AtomicU64::new(0),
        }
    }
}

fn stamp(path: &Path) -> Option<(SystemTime, u64)> {
    let m = std::fs::metadata(path).ok()?;
    Some((m.modified().ok()?, m.len()))
}

impl ZoneConfig {
    /// The zones of `path` (which must read and check: a bad file at start-up is an
    /// error), reloaded later by [`reload_if_changed`](Self::reload_if_changed).
    pub fn load(path: &Path) -> Result<Self, ZoneError> {
        let before = stamp(path);
        let zones = read_file(path)?;
        Ok(ZoneConfig {
            path: Some(path.to_path_buf()),
            current: RwLock::new((0, zones.into())),
            stamp: Mutex::new(before),
            ..ZoneConfig::default()
        })
    }

    /// The file, if any.
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    /// The generation and zones in force.
    pub fn current(&self) -> (u64, Arc<[Zone]>) {
        let g = self.current.read().unwrap_or_else(|e| e.into_inner());
        (g.0, g.1.clone())
    }

    /// Successful reloads since start.
    pub fn reloads(&self) -> u64 {
        self.reloads.load(Ordering::Relaxed)
    }

    /// Refused reloads since start.
    pub fn failures(&self) -> u64 {
        self.failures.load(Ordering::Relaxed)
    }

    /// Re-reads the file if its modification time or size changed: `Ok(true)` when new
    /// zones are in force, `Ok(false)` when nothing changed, the error when the new file
    /// was refused (the old zones stay; the same file is not retried until it changes).
    pub fn reload_if_changed(&self) -> Result<bool, ZoneError> {
        let Some(path) = &self.path else {
            return Ok(false);
        };
        let now = stamp(path);
        {
            let mut last = self.stamp.lock().unwrap_or_else(|e| e.into_inner());
            if *last == now {
                return Ok(false);
            }
            *last = now;
        }
        match read_file(path) {
            Ok(zones) => {
                let mut g = self.current.write().unwrap_or_else(|e| e.into_inner());
                *g = (g.0 + 1, zones.into());
                self.reloads.fetch_add(1, Ordering::Relaxed);
                Ok(true)
            }
            Err(e) => {
                self.failures.fetch_add(1, Ordering::Relaxed);
                Err(e)
            }
        }
    }

    /// Checks the file every `interval` until `stop` turns true, logging each reload.
    pub async fn watch(self: Arc<Self>, interval: Duration, mut stop: watch::Receiver<bool>) {
        if self.path.is_none() {
            return;
        }
        let mut tick = tokio::time::interval(interval);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tokio::select! {
                _ = tick.tick() => {}
                _ = stop.wait_for(|s| *s) => return,
            }
            let this = self.clone();
            match tokio::task::spawn_blocking(move || this.reload_if_changed()).await {
                Ok(Ok(true)) => {
                    let (generation, zones) = self.current();
                    tracing::info!(generation, zones = zones.len(), "zones reloaded");
                }
                Ok(Ok(false)) => {}
                Ok(Err(e)) => {
                    tracing::error!(error = %e, "zone file refused; the zones in force stay")
                }
                Err(e) => tracing::error!(error = %e, "zone reload task failed"),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_changed_file_is_reloaded_and_a_broken_one_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("zones.yaml");
        std::fs::write(&path, "zones:\n  - name: a\n    line: [[0, 0], [1, 0]]\n").unwrap();
        let z = ZoneConfig::load(&path).unwrap();
        assert_eq!(z.current().0, 0);
        assert!(!z.reload_if_changed().unwrap(), "unchanged");
        // Another size is a change whatever the clock's resolution.
        std::fs::write(&path, "zones:\n  - name: a\n    line: [[0, 0], [1, 0]]\n  - name: bb\n    line: [[0, 1], [1, 1]]\n").unwrap();
        assert!(z.reload_if_changed().unwrap());
        let (g, zones) = z.current();
        assert_eq!((g, zones.len()), (1, 2));
        std::fs::write(&path, "zones:\n  - name: a\n    line: [[0, 0]]\n").unwrap();
        assert!(z.reload_if_changed().is_err());
        assert_eq!(z.current().1.len(), 2, "the zones in force stay");
        assert_eq!((z.reloads(), z.failures()), (1, 1));
        // A file that vanishes is refused the same way.
        std::fs::remove_file(&path).unwrap();
        assert!(z.reload_if_changed().is_err());
        assert_eq!(z.current().1.len(), 2);
        // A broken file at start-up is an error.
        std::fs::write(&path, "zones: [").unwrap();
        assert!(ZoneConfig::load(&path).is_err());
    }
}
