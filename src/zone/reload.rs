//! The zones in force, shared by every sensor, and their hot reload: the file is checked
//! every few seconds ([`ZoneConfig::watch`]) and re-read when its modification time or
//! size changed. A file that does not parse or check (its own rules, then the served
//! model's classes and the configured sensors, [`super::check`]) is refused with an error
//! log and a counted failure; the zones in force stay as they were. The zones put in
//! force are logged one line each, at start and on every reload.

use super::check::{ZoneContext, check};
use super::{Zone, ZoneError, read_file};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::time::{Duration, SystemTime};
use tokio::sync::watch;

/// How often [`ZoneConfig::watch`] looks at the file.
pub const RELOAD_INTERVAL: Duration = Duration::from_secs(2);

/// What a zone file is checked against, asked again at each reload (the model may have
/// been reloaded in between).
pub type ContextFn = Arc<dyn Fn() -> ZoneContext + Send + Sync>;

/// The zones in force.
#[derive(Debug, Clone, Default)]
pub struct ZoneSet {
    /// Raised by each successful reload (0 at start).
    pub generation: u64,
    /// The zones.
    pub zones: Arc<[Zone]>,
    /// The model's classes when they were checked: what a zone without a class filter
    /// counts, each with its series from the start.
    pub classes: Arc<[String]>,
}

impl ZoneSet {
    /// The classes `zone` counts, each with its series from the start: those it names,
    /// or every model class.
    pub fn counted<'a>(&'a self, zone: &'a Zone) -> &'a [String] {
        zone.classes.as_deref().unwrap_or(&self.classes)
    }
}

/// The zones in force and where they come from.
pub struct ZoneConfig {
    path: Option<PathBuf>,
    context: Option<ContextFn>,
    current: RwLock<ZoneSet>,
    stamp: Mutex<Option<(SystemTime, u64)>>,
    reloads: AtomicU64,
    failures: AtomicU64,
}

impl std::fmt::Debug for ZoneConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZoneConfig")
            .field("path", &self.path)
            .field("current", &self.current)
            .finish_non_exhaustive()
    }
}

impl Default for ZoneConfig {
    fn default() -> Self {
        ZoneConfig {
            path: None,
            context: None,
            current: RwLock::new(ZoneSet::default()),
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

/// Reads `path` and checks it against `context`: the zone set of `generation`, its
/// coverage warnings logged and each zone logged as in force.
fn accept(path: &Path, context: &ContextFn, generation: u64) -> Result<ZoneSet, ZoneError> {
    let zones = read_file(path)?;
    let context = context();
    for warning in check(&zones, &context)? {
        tracing::warn!(file = %path.display(), "{warning}");
    }
    let set = ZoneSet {
        generation,
        zones: zones.into(),
        classes: context.classes.into(),
    };
    for z in set.zones.iter() {
        let classes = match &z.classes {
            Some(c) => c.join(","),
            None => format!("every class ({})", set.classes.join(",")),
        };
        tracing::info!(
            zone = z.name,
            kind = z.shape.kind(),
            classes,
            sensor = z.sensor.as_deref().unwrap_or("every sensor"),
            generation,
            "zone in force"
        );
    }
    if set.zones.is_empty() {
        tracing::info!(file = %path.display(), generation, "no zones in force");
    }
    Ok(set)
}

impl ZoneConfig {
    /// The zones of `path`, which must read and check against `context` (a bad file at
    /// start-up is an error), reloaded later by
    /// [`reload_if_changed`](Self::reload_if_changed) against `context` again.
    pub fn load(path: &Path, context: ContextFn) -> Result<Self, ZoneError> {
        let before = stamp(path);
        let set = accept(path, &context, 0)?;
        Ok(ZoneConfig {
            path: Some(path.to_path_buf()),
            context: Some(context),
            current: RwLock::new(set),
            stamp: Mutex::new(before),
            ..ZoneConfig::default()
        })
    }

    /// The file, if any.
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    /// The zones in force.
    pub fn current(&self) -> ZoneSet {
        self.current
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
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
        let (Some(path), Some(context)) = (&self.path, &self.context) else {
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
        let next = self.current().generation + 1;
        match accept(path, context, next) {
            Ok(set) => {
                *self.current.write().unwrap_or_else(|e| e.into_inner()) = set;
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
                    let set = self.current();
                    let (generation, zones) = (set.generation, set.zones.len());
                    tracing::info!(generation, zones, "zones reloaded");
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
    use super::super::check::{Coverage, SensorCoverage};
    use super::*;

    /// The model's three classes and sensor `pole` seeing x 0..40, y -40..40.
    pub(crate) fn context() -> ContextFn {
        Arc::new(|| ZoneContext {
            classes: vec!["Car".into(), "Pedestrian".into(), "Cyclist".into()],
            sensors: vec![SensorCoverage {
                name: "pole".into(),
                regions: vec![Coverage {
                    label: "x 0..40 m, y -40..40 m".into(),
                    polygon: vec![[0.0, -40.0], [40.0, -40.0], [40.0, 40.0], [0.0, 40.0]],
                }],
            }],
        })
    }

    #[test]
    fn a_changed_file_is_reloaded_and_a_broken_one_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("zones.yaml");
        std::fs::write(&path, "zones:\n  - name: a\n    line: [[0, 0], [1, 0]]\n").unwrap();
        let z = ZoneConfig::load(&path, context()).unwrap();
        assert_eq!(z.current().generation, 0);
        assert_eq!(&*z.current().classes, ["Car", "Pedestrian", "Cyclist"]);
        assert!(!z.reload_if_changed().unwrap(), "unchanged");
        // Another size is a change whatever the clock's resolution.
        std::fs::write(&path, "zones:\n  - name: a\n    line: [[0, 0], [1, 0]]\n  - name: bb\n    line: [[0, 1], [1, 1]]\n").unwrap();
        assert!(z.reload_if_changed().unwrap());
        let set = z.current();
        assert_eq!((set.generation, set.zones.len()), (1, 2));
        std::fs::write(&path, "zones:\n  - name: a\n    line: [[0, 0]]\n").unwrap();
        assert!(z.reload_if_changed().is_err());
        assert_eq!(z.current().zones.len(), 2, "the zones in force stay");
        assert_eq!((z.reloads(), z.failures()), (1, 1));
        // A file naming a class the model does not have, or a sensor not configured, is
        // refused the same way, by the zone's name.
        for (yaml, what) in [
            (
                "zones:\n  - name: walk\n    line: [[0, 0], [1, 0]]\n    classes: [Pedestrain]\n",
                "zone \"walk\": unknown class \"Pedestrain\"",
            ),
            (
                "zones:\n  - name: gate\n    sensor: north\n    line: [[0, 0], [1, 0]]\n",
                "zone \"gate\": sensor \"north\" is not configured",
            ),
        ] {
            std::fs::write(&path, yaml).unwrap();
            let e = z.reload_if_changed().unwrap_err().to_string();
            assert!(e.contains(what), "{e}");
            assert_eq!(z.current().zones.len(), 2, "the zones in force stay");
        }
        assert_eq!(z.failures(), 3);
        // A zone outside the coverage is only warned about: it is in force.
        std::fs::write(
            &path,
            "zones:\n  - name: behind\n    line: [[-10, 0], [-5, 0]]\n",
        )
        .unwrap();
        assert!(z.reload_if_changed().unwrap());
        assert_eq!(z.current().zones[0].name, "behind");
        // A file that vanishes is refused the same way.
        std::fs::remove_file(&path).unwrap();
        assert!(z.reload_if_changed().is_err());
        assert_eq!(z.current().zones.len(), 1);
        // A broken file at start-up is an error, and so is an unknown class.
        std::fs::write(&path, "zones: [").unwrap();
        assert!(ZoneConfig::load(&path, context()).is_err());
        std::fs::write(
            &path,
            "zones:\n  - name: a\n    line: [[0, 0], [1, 0]]\n    classes: [car]\n",
        )
        .unwrap();
        let e = ZoneConfig::load(&path, context()).unwrap_err().to_string();
        assert!(e.contains("did you mean \"Car\"?"), "{e}");
    }
}
