//! Simulated sequences for tracking: one street scanned frame after frame by a static
//! sensor while its road users move, written in the KITTI tracking layout.
//!
//! A sequence is a street of the single-frame simulator (module `scene`'s road, module
//! `district`'s street around it) seen from a roadside pole: the road is moved sideways
//! so the sensor stands on the right pavement, [`POLE_FROM_KERB`] from the kerb, at the
//! simulator's sensor height above the road, looking along it. The road users (module
//! `motion`: traffic in the lanes, parked cars, pedestrians and cyclists on the
//! pavements, a few crossing) follow their paths; each frame puts them where they are at
//! `frame × dt` and casts every ray again, so they enter and leave the view and hide each
//! other and the background as they pass. The background is built once per sequence and
//! kept clear of every road user's path, so it is the same in every frame.
//!
//! Deterministic in (seed, sequence, frame): the street and its road users come from a
//! ChaCha8 stream of (seed, sequence), the scan of frame f from one of (seed, sequence,
//! f), each road user's shape from one of (seed, sequence, its id), so frames can be made
//! in any order, on any number of threads, with identical bytes.
//!
//! [`generate_sequences`] writes the KITTI tracking layout under `out`:
//! `training/velodyne/SSSS/FFFFFF.bin`, `training/label_02/SSSS.txt`,
//! `training/calib/SSSS.txt` (the typical KITTI calibration with the tracking files' key
//! names, [`kitti::tracking_calib_text`]) and `synth.json` (with `dt_s`); module
//! [`kitti::tracking`] reads them back. A label line ([`TrackingLabel`]) is KITTI
//! tracking's `frame track_id type truncated occluded alpha bbox(4) h w l x y z
//! rotation_y` in the rectified camera frame of [`Calib::typical`] with KITTI's image
//! size, as the single-frame writer makes them: an object gets a line with its track id
//! when it lies inside the camera image and has at least `min_points` LiDAR points; one
//! inside the image with fewer points is written as `DontCare` with track id −1 (the
//! devkit's convention for regions to ignore), keeping its 3D box (dimensions, location,
//! rotation_y) so that a bird's-eye evaluation can ignore detections on it; one outside
//! the image is left out. Its identity comes back when it is seen again. `truncated` is
//! the tracking benchmark's integer level: 0 (under 10 % of the 2D box outside the
//! image), 1 (under 50 %), 2 (more).

use super::lidar;
use super::motion::{self, Actor, ActorState};
use super::pole::Tilt;
use super::scene::{self, SceneBuilder};
use super::shapes::shape;
use super::world::{Ground, Owner, Prim, World};
use super::{
    IMAGE_SIZE, SimClass, SimObject, SynthConfig, SynthError, in_image, occlusion_level, writer,
};
use crate::kitti::{
    self, Calib, OCCLUSION_UNSET, TrackingDataset, TrackingLabel, sequence_id, tracking_calib_text,
};
use crate::pointcloud::{self, Point};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// Settings of a set of simulated sequences.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SequenceConfig {
    /// Sensor, noise, label, thread and output settings; `frames` is the number of
    /// frames of each sequence; `val_fraction` is not used.
    pub synth: SynthConfig,
    /// Number of sequences.
    pub sequences: usize,
    /// Seconds between two frames (0.1: KITTI's 10 Hz).
    pub dt_s: f64,
}

impl Default for SequenceConfig {
    fn default() -> Self {
        SequenceConfig {
            synth: SynthConfig::default(),
            sequences: 4,
            dt_s: 0.1,
        }
    }
}

impl SequenceConfig {
    /// Checks that every setting is usable.
    ///
    /// # Errors
    ///
    /// [`SynthError::Config`] naming the first bad setting.
    pub fn validate(&self) -> Result<(), SynthError> {
        self.synth.validate()?;
        let bad = |what: &str| Err(SynthError::Config(what.to_string()));
        if !(1..=10_000).contains(&self.sequences) {
            return bad("sequences must lie in [1, 10000] (four-digit folder names)");
        }
        if self.synth.frames > 1_000_000 {
            return bad("frames per sequence must be at most 1000000 (six-digit file names)");
        }
        if !(self.dt_s > 0.0 && self.dt_s <= 10.0) {
            return bad("dt must lie in (0, 10] s");
        }
        Ok(())
    }

    /// Seconds from the first frame to frame `frame`.
    pub fn time(&self, frame: usize) -> f32 {
        self.timestamp_s(frame) as f32
    }

    /// Timestamp of frame `frame`, seconds (`frame × dt`).
    pub fn timestamp_s(&self, frame: usize) -> f64 {
        frame as f64 * self.dt_s
    }

    /// The times of every frame of a sequence.
    fn times(&self) -> Vec<f32> {
        (0..self.synth.frames).map(|f| self.time(f)).collect()
    }
}

/// Where the sensor's pole stands: this far onto the right pavement from the kerb,
/// metres.
pub const POLE_FROM_KERB: f32 = 0.3;

/// Lateral extent (right, left) of the level road of [`SimSequence::scripted`], metres.
pub const SCRIPTED_ROAD: (f32, f32) = (-3.0, 20.0);

/// Road users farther than the sensor's range plus this are left out of a frame, metres.
const WORLD_MARGIN: f32 = 10.0;

/// Seeds of the street (and scans) and of the road users' shapes.
const SCENE_SALT: u64 = 0x7365_7175_656e_6365;
const SHAPE_SALT: u64 = 0x7368_6170_6573_2121;
/// Seed of a pole-mounted sequence's tilt.
const TILT_SALT: u64 = 0x7469_6c74_2f70_6f6c;

/// The random stream `sub` of sequence `sequence`.
fn stream(seed: u64, salt: u64, sequence: usize, sub: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ salt);
    rng.set_stream(((sequence as u64) << 32) | (sub & 0xffff_ffff));
    rng
}

/// A road user of a scanned frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SeqObject {
    /// Its identity ([`Actor::id`]), the same in every frame.
    pub track_id: u32,
    /// Its box and what the scan saw of it.
    pub object: SimObject,
    /// Its velocity `[vx, vy]`, LiDAR frame, m/s.
    pub velocity: [f32; 2],
}

/// One frame of a sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct SeqFrame {
    /// Sequence index.
    pub sequence: usize,
    /// Frame index within the sequence.
    pub index: usize,
    /// `index × dt`, seconds.
    pub timestamp_s: f64,
    /// The returned points (the sensor's frame, reflectance in [0, 1]).
    pub points: Vec<Point>,
    /// The road users within the sensor's range (also those hidden or outside the
    /// camera's view; see [`SimObject::points_on`]), boxes in the levelled frame.
    pub objects: Vec<SeqObject>,
}

/// One sequence's street and road users.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSequence {
    index: usize,
    ground: Ground,
    /// Pavement height above the road: people off the asphalt stand on it.
    kerb: f32,
    background: Vec<Prim>,
    actors: Vec<Actor>,
    /// The sensor's tilt (zero unless on a pole, module `pole`).
    tilt: Tilt,
}

impl SimSequence {
    /// Samples sequence `index` of `cfg`: a street with its road users, the background
    /// built around their paths. Deterministic in (`cfg.synth.seed`, `index`, the frame
    /// count and dt).
    pub fn sample(cfg: &SequenceConfig, index: usize) -> SimSequence {
        let mut rng = stream(cfg.synth.seed, SCENE_SALT, index, 0);
        let (mut ground, mut lay) = scene::sample_ground(&mut rng, cfg.synth.height());
        let dv = POLE_FROM_KERB - lay.edges.0;
        scene::shift(&mut ground, &mut lay, dv);
        let pole = !cfg.synth.mount.is_roof();
        let actors = motion::plan(&mut rng, &lay, &cfg.times(), pole);
        let tilt = if pole {
            Tilt::sample(&mut stream(cfg.synth.seed, TILT_SALT, index, 0))
        } else {
            Tilt::default()
        };
        let mut b = SceneBuilder::bare(ground.clone());
        // Nothing at the pole, nothing on a road user's path.
        b.reserve_pole();
        motion::keep_clear(&mut b, &actors, lay.kerb);
        super::district::street(&mut b, &mut rng, &lay);
        let background = b.finish().world.prims;
        SimSequence {
            index,
            ground,
            kerb: lay.kerb,
            background,
            actors,
            tilt,
        }
    }

    /// Sequence `index` with the given road users on a bare, level, straight road along
    /// +x (asphalt from v = −3 to +20 m, [`SCRIPTED_ROAD`]; the sensor above v = 0; no
    /// kerb, nothing else): for tests and hand-made scenarios. Actors keep their ids.
    pub fn scripted(cfg: &SequenceConfig, index: usize, actors: Vec<Actor>) -> SimSequence {
        let ground = Ground {
            z0: -cfg.synth.sensor_height,
            gx: 0.0,
            gy: 0.0,
            bump: 0.0,
            phase: [0.0; 2],
            heading: 0.0,
            lines: Vec::new(),
            road: SCRIPTED_ROAD,
            asphalt: 0.3,
            terrain: 0.25,
            camber: 0.0,
            crown: 0.0,
            grade_curve: 0.0,
        };
        SimSequence {
            index,
            ground,
            kerb: 0.0,
            background: Vec::new(),
            actors,
            tilt: Tilt::default(),
        }
    }

    /// The sensor's tilt ([`Tilt::pose`] levels the frames' points; zero unless on a
    /// pole).
    pub fn tilt(&self) -> Tilt {
        self.tilt
    }

    /// Its road surface.
    #[cfg(test)]
    pub(super) fn ground(&self) -> &Ground {
        &self.ground
    }

    /// Its index.
    pub fn index(&self) -> usize {
        self.index
    }

    /// Its road users.
    pub fn actors(&self) -> &[Actor] {
        &self.actors
    }

    /// The road users within the sensor's range (plus a margin) at frame `frame`, with
    /// their boxes and velocities; actors with an empty path or a size that is not
    /// positive and finite are left out.
    pub fn truth(&self, cfg: &SequenceConfig, frame: usize) -> Vec<ActorState> {
        let t = cfg.time(frame);
        let reach = cfg.synth.range() + WORLD_MARGIN;
        self.actors
            .iter()
            .filter_map(|a| a.state(&self.ground, self.kerb, t))
            .filter(|st| st.box3d.x.hypot(st.box3d.y) <= reach)
            .take(u16::MAX as usize)
            .collect()
    }

    /// Scans frame `frame`: the background and the road users where they are at
    /// `frame × dt`. Deterministic in (`cfg`, the sequence, `frame`).
    pub fn frame(&self, cfg: &SequenceConfig, frame: usize) -> SeqFrame {
        let (world, states) = self.world(cfg, frame);
        let mut rng = self.ray_stream(cfg, frame);
        let mut scan = lidar::scan(&cfg.synth.lidar(), &world, &mut rng);
        if !cfg.synth.mount.is_roof() {
            self.tilt.to_sensor(&mut scan.points);
        }
        let objects = states
            .iter()
            .zip(&scan.objects)
            .map(|(st, r)| seq_object(st, r))
            .collect();
        SeqFrame {
            sequence: self.index,
            index: frame,
            timestamp_s: cfg.timestamp_s(frame),
            points: scan.points,
            objects,
        }
    }

    /// The world of frame `frame` (the background and the road users where they are at
    /// `frame × dt`, object `k` the `k`-th of the states) and the road users' states.
    pub(super) fn world(&self, cfg: &SequenceConfig, frame: usize) -> (World, Vec<ActorState>) {
        let states = self.truth(cfg, frame);
        let mut prims = Vec::with_capacity(self.background.len() + 8 * states.len());
        prims.extend_from_slice(&self.background);
        for (k, st) in states.iter().enumerate() {
            let mut rng = stream(cfg.synth.seed, SHAPE_SALT, self.index, st.track_id.into());
            prims.extend(shape(
                &mut rng,
                st.class,
                &st.box3d,
                Owner::Object(k as u16),
            ));
        }
        let world = World {
            ground: self.ground.clone(),
            prims,
            objects: states.len(),
        };
        (world, states)
    }

    /// The random stream of frame `frame`'s rays.
    pub(super) fn ray_stream(&self, cfg: &SequenceConfig, frame: usize) -> ChaCha8Rng {
        stream(cfg.synth.seed, SCENE_SALT, self.index, 1 + frame as u64)
    }
}

/// A road user as scanned: its state and what the rays saw of it.
pub(super) fn seq_object(st: &ActorState, r: &lidar::ObjectRays) -> SeqObject {
    SeqObject {
        track_id: st.track_id,
        object: SimObject {
            class: st.class,
            box3d: st.box3d,
            occlusion: occlusion_level(r.blocked_fraction()),
            blocked_fraction: r.blocked_fraction(),
            points_on: r.points as usize,
        },
        velocity: st.velocity,
    }
}

/// The tracking benchmark's truncation level of a truncated fraction.
fn truncation_level(fraction: f32) -> u8 {
    match fraction {
        f if f < 0.1 => 0,
        f if f < 0.5 => 1,
        _ => 2,
    }
}

/// The label lines of a frame seen from a pole (a pole mount, module `pole`): every
/// road user within 40 m whatever its direction (see `cyolo synth --mount`), by
/// track id, then the `DontCare` ones (track id −1, 3D box kept).
pub fn all_round_tracking_labels(
    frame: &SeqFrame,
    calib: &Calib,
    min_points: usize,
) -> Vec<TrackingLabel> {
    let mut out: Vec<TrackingLabel> = frame
        .objects
        .iter()
        .filter_map(|o| {
            let (label, seen) = super::pole::all_round_label(&o.object, calib, min_points)?;
            let track_id = if seen { i64::from(o.track_id) } else { -1 };
            Some(TrackingLabel {
                frame: frame.index,
                track_id,
                label,
            })
        })
        .collect();
    // Stable: the DontCare lines keep their order.
    out.sort_by_key(|l| (l.track_id < 0, l.track_id.max(0)));
    out
}

/// The label lines of a frame (see the module docs for which objects get one): the
/// labelled objects by track id, then the `DontCare` ones.
pub fn tracking_labels(frame: &SeqFrame, calib: &Calib, min_points: usize) -> Vec<TrackingLabel> {
    let mut out = Vec::new();
    for o in &frame.objects {
        let b = &o.object.box3d;
        let cam = calib.velo_to_rect([b.x, b.y, b.z].map(f64::from));
        if cam[2] < 1.0 {
            continue;
        }
        let mut label = kitti::box_to_label(b, o.object.class.name(), None, calib, IMAGE_SIZE);
        if !in_image(&label.bbox) || label.truncated >= 0.95 {
            continue;
        }
        let seen = o.object.points_on >= min_points;
        if seen {
            label.truncated = f32::from(truncation_level(label.truncated));
            label.occluded = o.object.occlusion;
        } else {
            label.kind = "DontCare".to_string();
            (label.truncated, label.occluded, label.alpha) = (-1.0, OCCLUSION_UNSET, -10.0);
        }
        let track_id = if seen { i64::from(o.track_id) } else { -1 };
        out.push(TrackingLabel {
            frame: frame.index,
            track_id,
            label,
        });
    }
    // Stable: the DontCare lines keep their order.
    out.sort_by_key(|l| (l.track_id < 0, l.track_id.max(0)));
    out
}

/// What one sequence of [`generate_sequences`] holds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SequenceSummary {
    /// Folder name (`0000`).
    pub sequence: String,
    /// Frames.
    pub frames: usize,
    /// Road users on its street (labelled or not).
    pub actors: usize,
    /// Distinct labelled track ids per class, in [`SimClass::ALL`] order.
    pub tracks: Vec<(String, usize)>,
    /// Labelled boxes (not `DontCare`) per class, in [`SimClass::ALL`] order.
    pub labels: Vec<(String, usize)>,
    /// `DontCare` lines.
    pub dont_care: usize,
}

/// What [`generate_sequences`] made.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SequenceReport {
    /// Per sequence.
    pub sequences: Vec<SequenceSummary>,
    /// Frames over all sequences.
    pub frames: usize,
    /// Points over all frames.
    pub points: usize,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Frames per second over the whole run (simulation and writing).
    pub frames_per_second: f64,
}

/// Simulates frame `frame` of `seq`, writes its `.bin` under `velodyne` and returns its
/// label lines and point count.
fn simulate_and_write(
    cfg: &SequenceConfig,
    seq: &SimSequence,
    frame: usize,
    velodyne: &Path,
) -> Result<(Vec<TrackingLabel>, usize), SynthError> {
    let f = seq.frame(cfg, frame);
    let path = velodyne.join(format!("{}.bin", writer::frame_id(frame)));
    writer::write(&path, &pointcloud::to_bytes(&f.points))?;
    let labels = if cfg.synth.mount.is_roof() {
        tracking_labels(&f, &Calib::typical(), cfg.synth.min_points)
    } else {
        all_round_tracking_labels(&f, &Calib::typical(), cfg.synth.min_points)
    };
    Ok((labels, f.points.len()))
}

/// Label counts of a sequence: its label file's text and its summary.
fn summarise(
    seq: &SimSequence,
    frames: &[(Vec<TrackingLabel>, usize)],
) -> (String, SequenceSummary) {
    let mut text = String::new();
    let (mut labels, mut tracks, mut dont_care) = ([0usize; 4], [0usize; 4], 0);
    let mut ids = std::collections::BTreeMap::new();
    for l in frames.iter().flat_map(|f| &f.0) {
        text.push_str(&l.to_line());
        text.push('\n');
        match SimClass::ALL.iter().position(|c| c.name() == l.label.kind) {
            Some(k) if l.track_id >= 0 => {
                labels[k] += 1;
                ids.insert(l.track_id, k);
            }
            _ => dont_care += 1,
        }
    }
    for k in ids.into_values() {
        tracks[k] += 1;
    }
    let per_class = |n: [usize; 4]| {
        let names = SimClass::ALL.iter().map(|c| c.name().to_string());
        names.zip(n).collect::<Vec<_>>()
    };
    let summary = SequenceSummary {
        sequence: sequence_id(seq.index),
        frames: frames.len(),
        actors: seq.actors.len(),
        tracks: per_class(tracks),
        labels: per_class(labels),
        dont_care,
    };
    (text, summary)
}

/// Simulates every sequence of `cfg` on `cfg.synth.threads` threads and writes the
/// KITTI tracking layout under `cfg.synth.out` (see the module docs). The files depend
/// only on the config, not on the thread count.
///
/// # Errors
///
/// [`SynthError::Config`] for bad settings, [`SynthError::Io`] when a file cannot be
/// written.
pub fn generate_sequences(cfg: &SequenceConfig) -> Result<SequenceReport, SynthError> {
    cfg.validate()?;
    let start = Instant::now();
    let layout = TrackingDataset::at(cfg.synth.out.join("training"));
    let velodyne: Vec<_> = (0..cfg.sequences)
        .map(|s| layout.velodyne_dir(&sequence_id(s)))
        .collect();
    let label_dir = layout.root().join("label_02");
    let calib_dir = layout.root().join("calib");
    for dir in velodyne.iter().chain([&label_dir, &calib_dir]) {
        std::fs::create_dir_all(dir).map_err(|source| SynthError::Io {
            path: dir.clone(),
            source,
        })?;
    }
    let seqs: Vec<SimSequence> = (0..cfg.sequences)
        .map(|s| SimSequence::sample(cfg, s))
        .collect();
    let frames = cfg.synth.frames;
    let jobs = cfg.sequences * frames;
    let next = AtomicUsize::new(0);
    let done = Mutex::new(vec![None; jobs]);
    let failed = Mutex::new(None::<SynthError>);
    let threads = match cfg.synth.threads {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        t => t,
    };
    std::thread::scope(|s| {
        for _ in 0..threads.clamp(1, jobs.max(1)) {
            s.spawn(|| {
                loop {
                    let j = next.fetch_add(1, Ordering::Relaxed);
                    if j >= jobs {
                        break;
                    }
                    let (q, f) = (j / frames, j % frames);
                    match simulate_and_write(cfg, &seqs[q], f, &velodyne[q]) {
                        Ok(w) => done.lock().unwrap_or_else(|p| p.into_inner())[j] = Some(w),
                        Err(e) => {
                            // Stop every worker; keep the first error.
                            next.store(jobs, Ordering::Relaxed);
                            let mut slot = failed.lock().unwrap_or_else(|p| p.into_inner());
                            slot.get_or_insert(e);
                            break;
                        }
                    }
                }
            });
        }
    });
    if let Some(e) = failed.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }
    let done: Vec<_> = done
        .into_inner()
        .unwrap_or_else(|p| p.into_inner())
        .into_iter()
        .flatten()
        .collect();
    let calib_text = tracking_calib_text(&Calib::typical());
    let mut summaries = Vec::with_capacity(cfg.sequences);
    for (seq, chunk) in seqs.iter().zip(done.chunks(frames.max(1))) {
        let (text, summary) = summarise(seq, chunk);
        let id = &summary.sequence;
        writer::write(&layout.label_path(id), text.as_bytes())?;
        writer::write(&layout.calib_path(id), calib_text.as_bytes())?;
        summaries.push(summary);
    }
    write_manifest(&cfg.synth.out, cfg, &seqs, &summaries)?;
    let seconds = start.elapsed().as_secs_f64();
    Ok(SequenceReport {
        sequences: summaries,
        frames: jobs,
        points: done.iter().map(|d| d.1).sum(),
        seconds,
        frames_per_second: jobs as f64 / seconds.max(1e-9),
    })
}

/// The sensor part of `synth.json`.
#[derive(Serialize)]
struct LidarManifest<'a> {
    model: String,
    sensor: &'a str,
    beams: usize,
    azimuth_step_deg: f32,
    max_range: f32,
    height_m: f32,
    mount: &'a str,
}

const LEGACY_MOUNT: &str = "static, on a pole on the right pavement 0.3 m from the kerb, \
                            looking along the road";
const POLE_MOUNT: &str = "static, on a pole on the right pavement 0.3 m from the kerb, \
                          looking along the road, tilted by a small roll and pitch \
                          (level_poses), road users all around";

/// `synth.json` of a tracking data set (typed fields, so `f32`s print as written).
#[derive(Serialize)]
struct Manifest<'a> {
    generator: &'a str,
    version: &'a str,
    layout: &'a str,
    dt_s: f64,
    frames_per_sequence: usize,
    config: &'a SequenceConfig,
    lidar: LidarManifest<'a>,
    image_size: [u32; 2],
    calib: &'a str,
    labels: &'a str,
    sequences: &'a [SequenceSummary],
    /// Pole mounts only, so the legacy sequences' files are unchanged.
    #[serde(skip_serializing_if = "Option::is_none", flatten)]
    roadside: Option<writer::Roadside>,
}

fn write_manifest(
    out: &Path,
    cfg: &SequenceConfig,
    seqs: &[SimSequence],
    sequences: &[SequenceSummary],
) -> Result<(), SynthError> {
    let lidar = cfg.synth.lidar();
    let pole = !cfg.synth.mount.is_roof();
    let tilts: Vec<Tilt> = seqs.iter().map(|s| s.tilt).collect();
    let manifest = Manifest {
        generator: "complex-yolo synth --sequence",
        version: env!("CARGO_PKG_VERSION"),
        layout: "KITTI tracking: training/velodyne/SSSS/FFFFFF.bin, \
                 training/label_02/SSSS.txt, training/calib/SSSS.txt",
        dt_s: cfg.dt_s,
        frames_per_sequence: cfg.synth.frames,
        config: cfg,
        lidar: LidarManifest {
            model: cfg.synth.sensor_model(),
            sensor: cfg.synth.sensor_name(),
            beams: lidar.elevations_deg.len(),
            azimuth_step_deg: lidar.azimuth_step_deg,
            max_range: lidar.max_range,
            height_m: cfg.synth.height(),
            mount: if pole { POLE_MOUNT } else { LEGACY_MOUNT },
        },
        image_size: [IMAGE_SIZE.0, IMAGE_SIZE.1],
        calib: "typical KITTI values (Calib::typical), tracking key names",
        labels: if pole {
            "all-round"
        } else {
            "inside the camera image with at least min_points LiDAR points: class and \
             track id; fewer points: DontCare, track id -1, 3D box kept; truncated as \
             the tracking benchmark's level 0/1/2"
        },
        sequences,
        roadside: cfg
            .synth
            .mount
            .pole_height()
            .map(|h| writer::Roadside::new(h, &tilts)),
    };
    let path = out.join("synth.json");
    writer::write(&path, serde_json::to_string_pretty(&manifest)?.as_bytes())
}
