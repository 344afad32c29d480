//! Simulated LiDAR street scenes written in KITTI format, for tests, training and load
//! tests.
//!
//! A frame is a sampled street scene scanned by a simulated rotating Velodyne:
//!
//! - `scene`: the road (lanes, camber, slope, a vertical curve, bumps) and the labelled
//!   road users (cars, vans, pedestrians, cyclists with KITTI's size statistics, module
//!   `users`: mostly ahead of a roof sensor, all around a pole), placed first; `shapes`
//!   builds a road user's prisms inside its box.
//! - `pole`: where the sensor is mounted ([`Mount`], `cyolo synth --mount
//!   roof|pole[:HEIGHT]`): on a car's roof (labels in the camera's view), or on a
//!   roadside pole at the kerb, HEIGHT up, slightly tilted ([`Tilt`]), road users all
//!   around and labelled all round within [`ALL_ROUND_RANGE`].
//! - `district`: the street around them, per scene a city block, a residential street,
//!   an industrial estate or open country, with a clutter level from open to crowded;
//!   nothing overlaps a labelled box, so labels keep their statistics.
//! - `street`: pavements, kerb stones and dropped kerbs, façades with window recesses
//!   and glass, doorway recesses, entrance steps, arcades on pillars, balconies, shop
//!   fronts and awnings, loading docks; walls, fences (posts, rails, see-through mesh),
//!   ragged hedges.
//! - `furniture`: trees with ragged crowns of many porous blobs, bushes, lamp posts,
//!   signs with retro-reflective faces, bollards, parked bicycles and bike stands, bins,
//!   skips, dumpsters, shipping containers, kiosks, portable toilets, cabinets, benches,
//!   planters, bus shelters. None of it is labelled: a detector trained on these frames
//!   learns that a wall, a doorway, a hedge or a skip is not a car.
//! - the sensors: the HDL-64E (KITTI's: 64 lasers, +2° to −24.9°, the upper block at
//!   1/3°, the lower at ≈ 0.52°), HDL-32E, VLP-32C and VLP-16 with their elevation
//!   tables, azimuth steps at 10 Hz and ranges are the decoder's
//!   ([`SensorType`], `cyolo synth --sensor`).
//! - `spec`: any other spinning LiDAR, described in a YAML file ([`SensorSpec`], `cyolo
//!   synth --sensor-spec`, `docs/sensor-spec.md`): elevations, azimuth offsets, step or
//!   firing rate, rotation rate, range window, range noise, dropouts, intensity.
//! - `lidar`: analytic ray casting of vertical prisms, sensor 1.73 m above the road,
//!   nearest hit wins, porous prisms (foliage, mesh, glass) let some rays through.
//! - `optics`: reflectance by material and incidence angle (Lambertian-like matte
//!   surfaces, bright retro-reflective signs and plates, glass that mostly transmits or
//!   mirrors the pulse away, dark paint lost at grazing incidence), range fall-off,
//!   detection threshold, random dropouts; `lidar` adds 2 cm (σ) range noise.
//!
//! Frames are deterministic: frame `i` of seed `s` draws from a ChaCha8 stream seeded by
//! `s` on stream `i`, so frames can be made in any order, on any number of threads, with
//! identical bytes.
//!
//! [`generate`] writes a KITTI layout (`velodyne/`, `label_2/`, `calib/`, `ImageSets/`,
//! `synth.json`); [`simulate_frame`] makes one frame in memory.
//!
//! `sequence` and `motion`: tracking sequences, one street seen from a roadside pole for
//! many frames while its road users move ([`SimSequence`], [`Actor`]);
//! [`generate_sequences`] writes the KITTI tracking layout (`cyolo synth --sequence`).
//!
//! `capture`: a sequence as a live sensor's capture ([`write_capture`], `cyolo synth
//! --sequence --pcap`): each of a real HDL-32E's, VLP-16's or VLP-32C's firings cast and
//! written as its UDP data packets ([`crate::velodyne::PacketEncoder`]) in a pcap file.
//!
//! `level`: a pole-mounted data set read as the server sees a pole sensor ([`Levelling`]:
//! each frame levelled by its `synth.json` pose and raised to the model's 1.73 m).

mod capture;
mod district;
mod furniture;
pub mod level;
mod lidar;
mod motion;
mod optics;
mod pole;
mod scene;
mod sequence;
mod shapes;
mod spec;
mod street;
mod users;
mod world;
mod writer;

use crate::geometry::Box3d;
use crate::kitti::Calib;
use crate::pointcloud::Point;
use crate::velodyne::SensorType;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

pub use capture::{CaptureReport, START_UNIX_NS, write_capture};
pub use level::{LevelError, Levelling};
pub use lidar::LidarSpec;
pub use motion::{Actor, ActorState, Waypoint};
pub use optics::Intensity;
pub use pole::{ALL_ROUND_RANGE, DEFAULT_POLE_HEIGHT, MAX_TILT_DEG, Mount, MountError, Tilt};
pub use sequence::{
    POLE_FROM_KERB, SCRIPTED_ROAD, SeqFrame, SeqObject, SequenceConfig, SequenceReport,
    SequenceSummary, SimSequence, all_round_tracking_labels, generate_sequences, tracking_labels,
};
pub use spec::{MAX_LASERS, SensorSpec, SpecError};
pub use users::{Spread, Traffic};
pub use writer::{frame_id, split};

/// KITTI's image size (width, height), pixels.
pub const IMAGE_SIZE: (u32, u32) = (1242, 375);

/// A simulated road-user class (KITTI label names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub enum SimClass {
    /// A passenger car.
    Car,
    /// A van (KITTI `Van`, counted as `Car` in the usual 3-class setup).
    Van,
    /// A pedestrian.
    Pedestrian,
    /// A person riding a bicycle.
    Cyclist,
}

impl SimClass {
    /// Every class.
    pub const ALL: [SimClass; 4] = [
        SimClass::Car,
        SimClass::Van,
        SimClass::Pedestrian,
        SimClass::Cyclist,
    ];

    /// The KITTI label name (`Car`, `Van`, `Pedestrian`, `Cyclist`).
    pub fn name(self) -> &'static str {
        match self {
            SimClass::Car => "Car",
            SimClass::Van => "Van",
            SimClass::Pedestrian => "Pedestrian",
            SimClass::Cyclist => "Cyclist",
        }
    }
}

impl std::fmt::Display for SimClass {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Settings of a synthetic data set (serialised to `synth.json`'s `config` as module
/// `spec` says).
#[derive(Debug, Clone, PartialEq)]
pub struct SynthConfig {
    /// Output folder (KITTI layout is written under it).
    pub out: PathBuf,
    /// Number of frames.
    pub frames: usize,
    /// Random seed; frame `i` depends only on (seed, i).
    pub seed: u64,
    /// Worker threads (0: one per available core).
    pub threads: usize,
    /// Fraction of frames listed in `ImageSets/val.txt` (the rest in `train.txt`).
    pub val_fraction: f32,
    /// The simulated sensor (beam layout, default azimuth step and range); not used
    /// when `sensor_spec` is given.
    pub sensor: SensorType,
    /// A sensor described by a spec file (`cyolo synth --sensor-spec`), in place of
    /// `sensor`, `azimuth_step_deg`, `max_range`, `range_noise` and `dropout`.
    pub sensor_spec: Option<SensorSpec>,
    /// Horizontal angle between firings of one laser, degrees (`None`: the sensor's at
    /// 10 Hz, see [`SensorType::azimuth_step_deg`]).
    pub azimuth_step_deg: Option<f32>,
    /// Maximum range, metres (`None`: the sensor's, see [`SensorType::max_range`]).
    pub max_range: Option<f32>,
    /// Sensor height above the road, metres.
    pub sensor_height: f32,
    /// Standard deviation of the range noise, metres.
    pub range_noise: f32,
    /// Probability that a return is lost at random.
    pub dropout: f32,
    /// Objects with fewer LiDAR points are not labelled (written as `DontCare` when
    /// inside the camera image).
    pub min_points: usize,
    /// Which way parked cars and cyclists face ([`Traffic`]); written to `synth.json`
    /// only when it is not [`Traffic::STREET`], so older data sets' files are unchanged.
    pub traffic: Traffic,
    /// Where the sensor is mounted ([`Mount`]); written to `synth.json` only for a pole.
    pub mount: Mount,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            out: PathBuf::from("synth"),
            frames: 100,
            seed: 0,
            threads: 0,
            val_fraction: 0.2,
            sensor: SensorType::Hdl64e,
            sensor_spec: None,
            azimuth_step_deg: None,
            max_range: None,
            sensor_height: crate::model::SENSOR_HEIGHT,
            range_noise: 0.02,
            dropout: 0.07,
            min_points: 10,
            traffic: Traffic::STREET,
            mount: Mount::Roof,
        }
    }
}

/// Azimuth step of the default sensor, degrees: the HDL-64E's horizontal resolution at
/// KITTI's 10 Hz spin rate (≈ 0.17°; the data sheet's 0.08° is for 5 Hz).
pub const DEFAULT_AZIMUTH_STEP_DEG: f32 = SensorType::Hdl64e.azimuth_step_deg();

impl SynthConfig {
    /// The azimuth step in use, degrees (the spec's, else the setting or the sensor's).
    pub fn azimuth_step(&self) -> f32 {
        match &self.sensor_spec {
            Some(spec) => spec.azimuth_step(),
            None => self
                .azimuth_step_deg
                .unwrap_or_else(|| self.sensor.azimuth_step_deg()),
        }
    }

    /// The maximum range in use, metres (the spec's, else the setting or the sensor's).
    pub fn range(&self) -> f32 {
        match &self.sensor_spec {
            Some(spec) => spec.max_range_m,
            None => self.max_range.unwrap_or_else(|| self.sensor.max_range()),
        }
    }

    /// The sensor's short name: the spec's, or the built-in model's (`hdl-64e`, ...).
    pub fn sensor_name(&self) -> &str {
        match &self.sensor_spec {
            Some(spec) => &spec.name,
            None => self.sensor.name(),
        }
    }

    /// What `synth.json` calls the sensor (`simulated Velodyne HDL-64E`, `simulated
    /// sensor spec NAME`).
    pub fn sensor_model(&self) -> String {
        match &self.sensor_spec {
            Some(spec) => format!("simulated sensor spec {}", spec.name),
            None => format!("simulated {}", self.sensor.model()),
        }
    }

    /// The sensor's height above the road: the pole's, or the sensor height setting.
    pub fn height(&self) -> f32 {
        self.mount.pole_height().unwrap_or(self.sensor_height)
    }

    /// The simulated sensor.
    pub fn lidar(&self) -> LidarSpec {
        if let Some(spec) = &self.sensor_spec {
            return spec.lidar();
        }
        LidarSpec::new(
            self.sensor,
            self.azimuth_step(),
            self.range(),
            self.range_noise,
            self.dropout,
        )
    }

    /// Checks that every setting is usable.
    ///
    /// # Errors
    ///
    /// [`SynthError::Config`] naming the first bad setting.
    pub fn validate(&self) -> Result<(), SynthError> {
        let bad = |what: &str| Err(SynthError::Config(what.to_string()));
        if let Some(spec) = &self.sensor_spec {
            spec.validate()
                .map_err(|e| SynthError::Config(e.to_string()))?;
        }
        if self.frames == 0 {
            return bad("frames must be at least 1");
        }
        if !(0.0..=1.0).contains(&self.val_fraction) {
            return bad("val fraction must lie in [0, 1]");
        }
        let step = self.azimuth_step();
        if !(0.01..=10.0).contains(&step) {
            return bad("azimuth step must lie in [0.01, 10] degrees");
        }
        let range = self.range();
        if !(5.0..=1000.0).contains(&range) {
            return bad("max range must lie in [5, 1000] m");
        }
        if !(self.sensor_height > 0.2 && self.sensor_height < 10.0) {
            return bad("sensor height must lie in (0.2, 10) m");
        }
        if let Some(h) = self.mount.pole_height() {
            let (lo, hi) = pole::POLE_HEIGHTS;
            if !(lo..=hi).contains(&h) {
                return bad("pole height must lie in [1, 20] m");
            }
        }
        if !(self.range_noise >= 0.0 && self.range_noise < 1.0) {
            return bad("range noise must lie in [0, 1) m");
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad("dropout must lie in [0, 1)");
        }
        Ok(())
    }
}

/// A labelled road user of a simulated frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SimObject {
    /// Its class.
    pub class: SimClass,
    /// Its box in the LiDAR frame (centre, size, yaw).
    pub box3d: Box3d,
    /// KITTI occlusion level from the fraction of its rays blocked by something nearer:
    /// 0 (< 15 %), 1 (< 50 %), 2 (more).
    pub occlusion: u8,
    /// Fraction of the rays through the object stopped by something nearer.
    pub blocked_fraction: f32,
    /// LiDAR points returned from the object.
    pub points_on: usize,
}

/// One simulated revolution: the points and every road user in the scene (also the
/// ones outside the camera's view or hidden; see [`SimObject::points_on`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SimFrame {
    /// Frame index.
    pub index: usize,
    /// The returned points (LiDAR frame, reflectance in [0, 1]).
    pub points: Vec<Point>,
    /// The road users (boxes in the levelled sensor frame, see module `pole`).
    pub objects: Vec<SimObject>,
    /// The sensor's tilt (zero on a roof): [`Tilt::pose`] levels `points`.
    pub tilt: Tilt,
}

/// What [`generate`] made.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SynthReport {
    /// Frames written.
    pub frames: usize,
    /// Points over all frames.
    pub points: usize,
    /// Labelled objects (not `DontCare`) per class name, in [`SimClass::ALL`] order.
    pub labels: Vec<(String, usize)>,
    /// `DontCare` lines written.
    pub dont_care: usize,
    /// Frames in `train.txt` / `val.txt`.
    pub train: usize,
    /// Frames in `val.txt`.
    pub val: usize,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Frames per second over the whole run (simulation and writing).
    pub frames_per_second: f64,
}

impl SynthReport {
    /// Mean points per frame.
    pub fn mean_points(&self) -> f64 {
        self.points as f64 / self.frames.max(1) as f64
    }
}

/// Why [`generate`] failed.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// A setting is out of range.
    #[error("invalid synth config: {0}")]
    Config(String),
    /// A file or folder could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// `synth.json` could not be serialised.
    #[error("cannot serialise synth.json: {0}")]
    Json(#[from] serde_json::Error),
}

/// The random stream of frame `index`.
fn frame_rng(seed: u64, index: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index as u64);
    rng
}

/// Occlusion level from the blocked fraction of an object's rays.
fn occlusion_level(blocked: f32) -> u8 {
    if blocked < 0.15 {
        0
    } else if blocked < 0.5 {
        1
    } else {
        2
    }
}

/// Samples one scene: the road, its users (facing as `traffic` says), then the street
/// around them.
fn sample_with(rng: &mut ChaCha8Rng, sensor_height: f32, traffic: Traffic) -> scene::Scene {
    let (ground, layout) = scene::sample_ground(rng, sensor_height);
    let mut b = scene::SceneBuilder::new(ground);
    users::road_users(&mut b, rng, &layout, traffic, &Spread::ROOF);
    district::street(&mut b, rng, &layout);
    b.finish()
}

/// Samples one scene seen from a pole `height` above the road: the road moved sideways so
/// the sensor stands on the right pavement [`POLE_FROM_KERB`] from the kerb,
/// nothing within 1.2 m of the pole, road users all around it ([`Spread::POLE`]), then the
/// street around them.
fn sample_pole(rng: &mut ChaCha8Rng, height: f32, traffic: Traffic) -> scene::Scene {
    let (mut ground, mut layout) = scene::sample_ground(rng, height);
    let dv = POLE_FROM_KERB - layout.edges.0;
    scene::shift(&mut ground, &mut layout, dv);
    let mut b = scene::SceneBuilder::bare(ground);
    b.reserve_pole();
    users::road_users(&mut b, rng, &layout, traffic, &Spread::POLE);
    district::street(&mut b, rng, &layout);
    b.finish()
}

/// True when a projected 2D box has some area inside the image.
fn in_image(bbox: &[f32; 4]) -> bool {
    let (w, h) = (IMAGE_SIZE.0 as f32, IMAGE_SIZE.1 as f32);
    let [l, t, r, b] = *bbox;
    r - l >= 1.0 && b - t >= 1.0 && r > 0.0 && l < w && b > 0.0 && t < h
}

/// Simulates frame `index` of `cfg` (settings are used as given; see
/// [`SynthConfig::validate`]). Deterministic in (`cfg`, `index`).
pub fn simulate_frame(cfg: &SynthConfig, index: usize) -> SimFrame {
    let mut rng = frame_rng(cfg.seed, index);
    let (scene, tilt) = match cfg.mount {
        Mount::Roof => (
            sample_with(&mut rng, cfg.sensor_height, cfg.traffic),
            Tilt::default(),
        ),
        Mount::Pole { height } => {
            let tilt = Tilt::sample(&mut rng);
            (sample_pole(&mut rng, height, cfg.traffic), tilt)
        }
    };
    let mut scan = lidar::scan(&cfg.lidar(), &scene.world, &mut rng);
    if !cfg.mount.is_roof() {
        tilt.to_sensor(&mut scan.points);
    }
    let objects = scene
        .objects
        .iter()
        .zip(&scan.objects)
        .map(|(o, r)| SimObject {
            class: o.class,
            box3d: o.box3d,
            occlusion: occlusion_level(r.blocked_fraction()),
            blocked_fraction: r.blocked_fraction(),
            points_on: r.points as usize,
        })
        .collect();
    SimFrame {
        index,
        points: scan.points,
        objects,
        tilt,
    }
}

/// The tilt of frame `index` of a pole-mounted `cfg` (`None` on a roof), without
/// simulating it: the first draws of the frame's stream.
pub fn frame_tilt(cfg: &SynthConfig, index: usize) -> Option<Tilt> {
    cfg.mount
        .pole_height()
        .map(|_| Tilt::sample(&mut frame_rng(cfg.seed, index)))
}

/// Number of worker threads for `cfg`: its setting, or one per available core, and
/// never more than there are frames.
fn worker_threads(cfg: &SynthConfig) -> usize {
    let t = if cfg.threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        cfg.threads
    };
    t.clamp(1, cfg.frames.max(1))
}

/// Simulates every frame of `cfg` on `cfg.threads` threads and writes the KITTI layout
/// under `cfg.out`: `velodyne/%06d.bin`, `label_2/%06d.txt`, `calib/%06d.txt`
/// ([`Calib::typical`]), `ImageSets/{train,val}.txt` ([`split`]) and `synth.json`.
/// The files depend only on the config, not on the thread count.
///
/// # Errors
///
/// [`SynthError::Config`] for bad settings, [`SynthError::Io`] when a file cannot be
/// written.
pub fn generate(cfg: &SynthConfig) -> Result<SynthReport, SynthError> {
    cfg.validate()?;
    let start = Instant::now();
    writer::create_layout(&cfg.out)?;
    let calib = Calib::typical();
    let calib_text = calib.to_kitti_string();
    let next = AtomicUsize::new(0);
    let failed = Mutex::new(None::<SynthError>);
    let totals = Mutex::new(writer::FrameCounts::default());
    std::thread::scope(|s| {
        for _ in 0..worker_threads(cfg) {
            s.spawn(|| {
                let mut local = writer::FrameCounts::default();
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= cfg.frames {
                        break;
                    }
                    let frame = simulate_frame(cfg, i);
                    match writer::write_frame(
                        &cfg.out,
                        &frame,
                        &calib,
                        &calib_text,
                        cfg.min_points,
                        !cfg.mount.is_roof(),
                    ) {
                        Ok(c) => {
                            local.points += c.points;
                            local.dont_care += c.dont_care;
                            for k in 0..4 {
                                local.labels[k] += c.labels[k];
                            }
                        }
                        Err(e) => {
                            // Stop every worker; keep the first error.
                            next.store(cfg.frames, Ordering::Relaxed);
                            let mut f = failed.lock().unwrap_or_else(|p| p.into_inner());
                            f.get_or_insert(e);
                            break;
                        }
                    }
                }
                let mut t = totals.lock().unwrap_or_else(|p| p.into_inner());
                t.points += local.points;
                t.dont_care += local.dont_care;
                for k in 0..4 {
                    t.labels[k] += local.labels[k];
                }
            });
        }
    });
    if let Some(e) = failed.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }
    let totals = totals.into_inner().unwrap_or_else(|p| p.into_inner());
    let (train, val) = split(cfg.frames, cfg.seed, cfg.val_fraction);
    writer::write_split(&cfg.out, &train, &val)?;
    writer::write_manifest(&cfg.out, cfg, train.len(), val.len())?;
    let seconds = start.elapsed().as_secs_f64();
    Ok(SynthReport {
        frames: cfg.frames,
        points: totals.points,
        labels: SimClass::ALL
            .iter()
            .zip(totals.labels)
            .map(|(c, n)| (c.name().to_string(), n))
            .collect(),
        dont_care: totals.dont_care,
        train: train.len(),
        val: val.len(),
        seconds,
        frames_per_second: cfg.frames as f64 / seconds.max(1e-9),
    })
}

#[cfg(test)]
mod pole_tests;
#[cfg(test)]
mod street_tests;
#[cfg(test)]
mod tests;
