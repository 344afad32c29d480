//! Roadside mode for one rotation: what a fixed sensor's learned background adds to the
//! network's detections (`background=learn`).
//!
//! Given the rotation's points in the detector frame with their background labels
//! ([`crate::background::Label`], from [`super::learn`]) and the network's detections,
//! [`combine`]:
//!
//! 1. marks every network detection **static** when nearly all of its points are
//!    background: of the points inside its box that are higher than
//!    [`ClusterConfig::min_height_m`] above the ground and not `unknown`, at least
//!    [`RoadsideConfig::static_min_points`] and at least [`RoadsideConfig::static_fraction`]
//!    of them are background (a sign post the network reads as a car, a car parked for
//!    longer than `absorb_s`);
//! 2. clusters the foreground points ([`crate::cluster::extract`], the ground at the
//!    detector frame's level, [`crate::model::SENSOR_HEIGHT`] below the origin) and keeps
//!    the clusters that no network detection the tracker is given explains
//!    ([`crate::cluster::drop_explained`] on the boxes grown by
//!    [`RoadsideConfig::explain_margin_m`], [`RoadsideConfig::explain_overlap`]);
//! 3. gives the tracker every network detection (down to its low score) and those
//!    clusters, each with its [`Source`] and static flag (a weak box over a cluster it
//!    explains with the cluster's score and source, [`RoadsideConfig::cluster_confirms`]);
//!    a static `Pedestrian` or
//!    `Cyclist` box is dropped as [`RoadsideConfig::static_vru`] says, and with
//!    [`RoadsideConfig::parked_cars`] the car-sized clusters of background points no
//!    detection explains join as static cars; a static network `Car` on structure
//!    (taller than a car, or thin) is dropped when its keys are on ([`structure`]).
//!
//! Everything here is per rotation and pure; the sensor's state (the model, the tracks'
//! flags, the counters) lives in [`super::hub`], which also marks static the tracks that
//! have never moved ([`RoadsideConfig::still_s`]), holds back a foreground cluster's
//! track until it has moved ([`RoadsideConfig::cluster_move_m`]) and keeps a track through
//! the sensor's blind disc ([`RoadsideConfig::blind_coast_s`], [`blind_zone`]).

use crate::background::{BackgroundConfig, Label};
use crate::cluster::{self, ClusterConfig, Source};
use crate::erpn::Detection3d;
use crate::mount::Pose;
use crate::track::BlindZone;
use crate::velodyne::SensorType;

pub mod hold;
mod modes;
pub mod standing;
mod structure;

pub use modes::{BackgroundMode, BadMode, StaticVru};

/// The settings of a sensor with `background=learn` ([`super::SensorSpec::roadside`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadsideConfig {
    /// The background model (`bg_bins`, `bg_learn_rotations`, `bg_absorb_s`,
    /// `bg_release_s`, `bg_margin_m`; the rest at their defaults).
    pub background: BackgroundConfig,
    /// The clustering of foreground points (`cluster_min_points`; the ground level at
    /// `-SENSOR_HEIGHT`, the detector frame's road).
    pub clusters: ClusterConfig,
    /// Fraction of a detection's known points that must be background for it to be
    /// static (`static_fraction`, default 0.9).
    pub static_fraction: f32,
    /// Fewest known points a detection needs to be judged static (5).
    pub static_min_points: usize,
    /// Explaining boxes are grown by this much on every side (m, 0.5): the part of a car
    /// the network's box misses (an occluded end, a mirror) is not an object of its own.
    pub explain_margin_m: f32,
    /// A cluster is explained by a detection of the answer whose box holds its centre or
    /// this fraction of its BEV area (0.3).
    pub explain_overlap: f32,
    /// A track (network or cluster) whose filtered centre has stayed within
    /// [`RoadsideConfig::still_radius_m`] of where it was born for this long is static
    /// (`static_still_s`, seconds, default 2): it has never moved, a sign post or a
    /// flickering façade edge, or a car parked since it was first seen. A car that drove
    /// up and waits at a red light has moved and stays traffic.
    pub still_s: f64,
    /// The radius of [`RoadsideConfig::still_s`] (`static_still_m`, metres, default 1:
    /// a few times the noise of a box's centre, less than a walker's 2 s).
    pub still_radius_m: f32,
    /// Which of the network's `Pedestrian` and `Cyclist` boxes that are static by their
    /// points are dropped (`static_vru=drop|keep|pedestrians`, see [`StaticVru`]). A
    /// static `Car` is a parked car and stays.
    pub static_vru: StaticVru,
    /// A foreground cluster's track is reported once its filtered centre has been this
    /// far from where it was born (`cluster_move_m`, metres, default 0.5; 0 reports it at
    /// once): a cluster is foreground because something moved into view or because a
    /// cell flickers between a thin structure and what lies behind it, and only the
    /// first moves.
    pub cluster_move_m: f32,
    /// Also find parked cars in the background (`parked_cars=on`, the default; `off`): the
    /// background points are clustered too, and a cluster of [`RoadsideConfig::parked_size`]
    /// that no network box explains joins as a static `Car` ([`Source::Cluster`]). A car
    /// parked since the learning began is background, and the network alone finds it or
    /// not.
    pub parked_cars: bool,
    /// The size of a parked car's background cluster: l 3.2–5.5 m, w 1.4–2.4 m, h
    /// 1.2–2.2 m. Seen from a pole a parked car shows its roof, so its cluster has the
    /// car's full width; a wall, a fence or a hedge seen along its length is thin (on the
    /// dev sequences the clusters on cars were 1.6–2.1 m wide, those on structure 0.3–1.2 m).
    pub parked_size: cluster::Limits,
    /// A confirmed track unseen in the sensor's blind disc is kept while its velocity
    /// takes it out of the disc within this long (s) of its last match (`blind_coast_s`,
    /// default 5; 0: not at all): the disc around its foot that its
    /// lowest laser passes over ([`crate::track::BlindZone`], from the sensor type's
    /// lowest laser and the pose's height above the detector frame's road). A car that
    /// drives past a VLP-16 on a 6 m pole is out of sight for 34 m; 5 s is that at
    /// 25 km/h.
    pub blind_coast_s: f64,
    /// The speed rules ([`crate::cluster::SpeedRules`]) refine the reported class of the
    /// network's tracks too, not only the clusters' (`speed_classes=all`, the default;
    /// `cluster`): the network reads a cyclist as a pedestrian often, and a pedestrian
    /// does not move at 5 m/s.
    pub speed_network: bool,
    /// A weak network box (scored below the clusters' [`ClusterConfig::score`], too low
    /// to start a track) over a foreground cluster of at least `cluster_min_points` that it
    /// explains joins with the cluster's score and [`Source::Cluster`]
    /// (`cluster_confirms=on`, the default; `off`): the cluster alone would have started a
    /// track, and the box it is dropped for has the network's class and size. Before, such
    /// a car was a weak box that no track followed, over a cluster dropped as explained.
    pub cluster_confirms: bool,
    /// A cluster left over by its class's tracks may continue a track of another class
    /// (`cluster_association=any`, the default; `class`: its own class's only;
    /// [`crate::track::Tracker::update_any_class`]):
    /// a cluster's class is a guess from its size, and a car seen in part is a
    /// pedestrian-sized cluster in one rotation and a cyclist-sized one in the next.
    pub cluster_any_class: bool,
    /// A static network `Car` box with at least `static_min_points` known points inside
    /// its footprint higher than this above the ground is structure, not a car, and is
    /// dropped (`car_structure_top_m`, metres; 0, the default, is off): a façade the
    /// network reads as a car; a car is at most ~2.2 m tall ([`structure`]).
    pub car_structure_top_m: f32,
    /// A static network `Car` box whose background points span less than this across its
    /// width is structure and is dropped (`car_structure_width_m`, metres; 0, the default,
    /// is off): a wall, a fence or a hedge seen along its length ([`structure`]).
    pub car_structure_width_m: f32,
    /// A confirmed `Car` track that has never moved ([`RoadsideConfig::still_s`]) and that
    /// the network misses is held, reported where it stands, while its box holds at least
    /// `static_min_points` known points above the ground, for up to this long (s) after
    /// its latest match (`static_hold_s`; 0, the default, is off; [`hold`]).
    pub static_hold_s: f64,
}

impl Default for RoadsideConfig {
    fn default() -> Self {
        RoadsideConfig {
            background: BackgroundConfig::default(),
            clusters: ClusterConfig {
                link_per_m: 0.04,
                ..ClusterConfig::default()
            },
            static_fraction: 0.9,
            static_min_points: 5,
            explain_overlap: 0.3,
            explain_margin_m: 0.5,
            still_s: 2.0,
            still_radius_m: 1.0,
            static_vru: StaticVru::Drop,
            cluster_move_m: 0.5,
            parked_cars: true,
            parked_size: cluster::Limits {
                l: [3.2, 5.5],
                w: [1.4, 2.4],
                h: [1.2, 2.2],
            },
            blind_coast_s: 5.0,
            speed_network: true,
            cluster_confirms: true,
            cluster_any_class: true,
            car_structure_top_m: 0.0,
            car_structure_width_m: 0.0,
            static_hold_s: 0.0,
        }
    }
}

impl RoadsideConfig {
    /// Checks the settings; the message names the spec key.
    pub fn validate(&self) -> Result<(), String> {
        // The libraries name their fields; the spec's keys carry a prefix.
        let fields = [
            "bins",
            "learn_rotations",
            "absorb_s",
            "release_s",
            "margin_m",
        ];
        self.background
            .validate()
            .map_err(|e| as_spec_key(e.to_string(), &fields, "bg_"))?;
        if !(self.static_fraction > 0.0 && self.static_fraction <= 1.0) {
            return Err("static_fraction must be in (0, 1]".into());
        }
        if !(self.still_s.is_finite() && self.still_s > 0.0) {
            return Err("static_still_s must be a positive number of seconds".into());
        }
        // Distances and durations that may be 0; the car_structure keys are off at 0.
        for (key, v, unit) in [
            (
                "static_still_m",
                f64::from(self.still_radius_m),
                "a distance of at least 0 m",
            ),
            (
                "cluster_move_m",
                f64::from(self.cluster_move_m),
                "a distance of at least 0 m",
            ),
            (
                "blind_coast_s",
                self.blind_coast_s,
                "a number of seconds of at least 0",
            ),
            (
                "car_structure_top_m",
                f64::from(self.car_structure_top_m),
                "a distance of at least 0 m (0: off)",
            ),
            (
                "car_structure_width_m",
                f64::from(self.car_structure_width_m),
                "a distance of at least 0 m (0: off)",
            ),
            (
                "static_hold_s",
                self.static_hold_s,
                "a number of seconds of at least 0 (0: off)",
            ),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{key} must be {unit}"));
            }
        }
        let fields = ["min_points", "link_per_m"];
        self.clusters
            .validate()
            .map_err(|e| as_spec_key(e.to_string(), &fields, "cluster_"))
    }
}

/// A library's error `text` (`…: FIELD …`) with the first of `fields` it names written
/// as its spec key, `prefix` + field.
fn as_spec_key(text: String, fields: &[&str], prefix: &str) -> String {
    for field in fields {
        let named = format!(": {field} ");
        if text.contains(&named) {
            return text.replace(&named, &format!(": {prefix}{field} "));
        }
    }
    text
}

/// The blind disc ([`BlindZone`]) of a sensor of type `sensor` at `pose` (sensor →
/// detector frame; the road at the detector frame's `-SENSOR_HEIGHT`) with `cfg`: `None`
/// when `cfg.blind_coast_s` is 0 or the sensor is not above the road.
pub fn blind_zone(sensor: SensorType, pose: &Pose, cfg: &RoadsideConfig) -> Option<BlindZone> {
    let [x, y, z] = pose.translation();
    let road_z = -crate::model::SENSOR_HEIGHT;
    let height_m = z as f32 - road_z;
    let lowest = sensor
        .beam_elevations_deg()
        .into_iter()
        .fold(f32::INFINITY, f32::min);
    (cfg.blind_coast_s > 0.0 && height_m > 0.0 && lowest < 0.0).then_some(BlindZone {
        centre: [x as f32, y as f32],
        height_m,
        road_z,
        lowest_elevation_deg: lowest,
        max_s: cfg.blind_coast_s,
    })
}

/// One rotation's points in the detector frame and their background labels, in order.
#[derive(Debug, Clone, Default)]
pub struct LabelledPoints {
    /// `[x, y, z]` after the pose.
    pub xyz: Vec<[f32; 3]>,
    /// One label a point.
    pub labels: Vec<Label>,
}

impl LabelledPoints {
    /// The foreground points.
    pub fn foreground(&self) -> Vec<[f32; 3]> {
        self.labelled(Label::Foreground)
    }

    /// The points labelled `label`.
    pub fn labelled(&self, label: Label) -> Vec<[f32; 3]> {
        self.xyz
            .iter()
            .zip(&self.labels)
            .filter(|(_, l)| **l == label)
            .map(|(p, _)| *p)
            .collect()
    }
}

/// Where a detection came from and whether it is static.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Flags {
    /// The network's or a cluster's.
    pub source: Source,
    /// Its points are nearly all background.
    pub is_static: bool,
}

/// What [`combine`] made of one rotation.
#[derive(Debug, Clone, Default)]
pub struct Combined {
    /// The tracker's input: every network detection given, in order, then the clusters no
    /// explaining detection explains.
    pub detections: Vec<Detection3d>,
    /// One a detection of [`Combined::detections`].
    pub flags: Vec<Flags>,
    /// Foreground points of the rotation.
    pub foreground_points: usize,
    /// The clusters among [`Combined::detections`] (its last ones).
    pub clusters: usize,
}

/// The known (not `unknown`) points inside `b`, between the ground plus
/// [`ClusterConfig::min_height_m`] and its top, and how many of them are background.
pub fn known_points_in(
    b: &crate::geometry::Box3d,
    points: &LabelledPoints,
    cfg: &RoadsideConfig,
) -> (usize, usize) {
    let floor = cfg.clusters.ground.z_at(b.x, b.y) + cfg.clusters.min_height_m;
    let (footprint, top) = (b.bev(), b.z + b.h / 2.0);
    let (mut background, mut known) = (0usize, 0usize);
    for (p, l) in points.xyz.iter().zip(&points.labels) {
        let inside = footprint.contains(p[0], p[1], 0.0) && p[2] >= floor && p[2] <= top;
        if *l == Label::Unknown || !inside {
            continue;
        }
        known += 1;
        if *l == Label::Background {
            background += 1;
        }
    }
    (known, background)
}

/// Whether `d` sits on background (see the module docs).
pub fn is_static(d: &Detection3d, points: &LabelledPoints, cfg: &RoadsideConfig) -> bool {
    let (known, background) = known_points_in(&d.box3d, points, cfg);
    known >= cfg.static_min_points && background as f32 >= cfg.static_fraction * known as f32
}

/// The network's detections and the unexplained clusters of one rotation, flagged (see
/// the module docs). `explains` tells the detections that may explain a cluster (the
/// live path: every one the tracker gets) from the others.
pub fn combine(
    points: &LabelledPoints,
    network: Vec<Detection3d>,
    explains: impl Fn(&Detection3d) -> bool,
    cfg: &RoadsideConfig,
) -> Combined {
    let mut network = network;
    let mut flags: Vec<Flags> = Vec::with_capacity(network.len());
    network.retain(|d| {
        let still = is_static(d, points, cfg);
        let standing = || standing::looks_standing(d, points, &cfg.clusters.ground);
        if still && cfg.static_vru.drops(&d.class, standing) {
            return false;
        }
        if still && d.class == "Car" && structure::on_structure(d, points, cfg) {
            return false;
        }
        flags.push(Flags {
            source: Source::Network,
            is_static: still,
        });
        true
    });
    let foreground = points.foreground();
    let m = cfg.explain_margin_m;
    let grow = |d: &Detection3d| {
        let mut b = d.box3d;
        (b.l, b.w) = (b.l + 2.0 * m, b.w + 2.0 * m);
        Detection3d::from_box3d(d.class.clone(), d.score, &b)
    };
    // The settings were checked with the spec; a failure finds no cluster.
    let clusters = cluster::extract(&foreground, &cfg.clusters).unwrap_or_default();
    if cfg.cluster_confirms {
        let score = cfg.clusters.score;
        for (d, f) in network.iter_mut().zip(flags.iter_mut()) {
            if d.score >= score || f.is_static || !explains(d) {
                continue;
            }
            let g = grow(d);
            if clusters
                .iter()
                .any(|c| cluster::explains(&g, c, cfg.explain_overlap))
            {
                d.score = score;
                f.source = Source::Cluster;
            }
        }
    }
    let answer: Vec<Detection3d> = network.iter().filter(|d| explains(d)).map(grow).collect();
    let clusters = cluster::drop_explained(clusters, &answer, cfg.explain_overlap);
    let parked = if cfg.parked_cars {
        let background = points.labelled(Label::Background);
        let found = cluster::extract(&background, &cfg.clusters).unwrap_or_default();
        let size = &cfg.parked_size;
        let cars = found
            .into_iter()
            .filter(|c| {
                // Its class by size is the size rules'; a parked car's size is stricter.
                let b = &c.detection.box3d;
                c.detection.class == "Car" && size.contains(b.l.max(b.w), b.l.min(b.w), b.h)
            })
            .collect();
        cluster::drop_explained(cars, &answer, cfg.explain_overlap)
    } else {
        Vec::new()
    };
    let n = clusters.len() + parked.len();
    let mut detections = network;
    for (c, is_static) in clusters
        .into_iter()
        .map(|c| (c, false))
        .chain(parked.into_iter().map(|c| (c, true)))
    {
        detections.push(c.detection);
        flags.push(Flags {
            source: Source::Cluster,
            is_static,
        });
    }
    Combined {
        detections,
        flags,
        foreground_points: foreground.len(),
        clusters: n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Box3d;

    /// A block of points 4 × 1.8 × 1.4 m (a car) centred at `(x, y)` on the detector
    /// frame's road, every point labelled `label`.
    fn car(x: f32, y: f32, label: Label, out: &mut LabelledPoints) {
        let ground = -crate::model::SENSOR_HEIGHT;
        for i in 0..20 {
            for j in 0..9 {
                for k in 0..7 {
                    out.xyz.push([
                        x - 2.0 + 0.2 * i as f32,
                        y - 0.9 + 0.2 * j as f32,
                        ground + 0.3 + 0.2 * k as f32,
                    ]);
                    out.labels.push(label);
                }
            }
        }
    }

    fn det(x: f32, y: f32, score: f32) -> Detection3d {
        let b = Box3d {
            x,
            y,
            z: -crate::model::SENSOR_HEIGHT + 0.8,
            l: 4.2,
            w: 2.0,
            h: 1.6,
            yaw: 0.0,
        };
        Detection3d::from_box3d("Car".into(), score, &b)
    }

    #[test]
    fn background_boxes_are_static_and_foreground_ones_are_not() {
        let cfg = RoadsideConfig::default();
        let mut pts = LabelledPoints::default();
        car(10.0, 0.0, Label::Background, &mut pts);
        car(-10.0, 5.0, Label::Foreground, &mut pts);
        car(20.0, -5.0, Label::Unknown, &mut pts);
        assert!(is_static(&det(10.0, 0.0, 0.9), &pts, &cfg));
        assert!(!is_static(&det(-10.0, 5.0, 0.9), &pts, &cfg));
        // Unknown points (cells not learned yet) decide nothing; nor does an empty box.
        assert!(!is_static(&det(20.0, -5.0, 0.9), &pts, &cfg));
        assert!(!is_static(&det(30.0, 30.0, 0.9), &pts, &cfg));
    }

    #[test]
    fn clusters_no_detection_explains_join_with_their_source() {
        let cfg = RoadsideConfig {
            parked_cars: false,
            ..RoadsideConfig::default()
        };
        let mut pts = LabelledPoints::default();
        car(10.0, 0.0, Label::Foreground, &mut pts);
        car(-12.0, 4.0, Label::Foreground, &mut pts);
        car(0.0, 20.0, Label::Background, &mut pts);
        // The network saw the car ahead (and a weak one that explains nothing).
        let network = vec![det(10.0, 0.0, 0.8), det(-12.0, 4.0, 0.25)];
        let out = combine(&pts, network, |d| d.score >= 0.5, &cfg);
        assert_eq!(out.foreground_points, 2 * 20 * 9 * 7);
        assert_eq!(out.clusters, 1, "{:?}", out.detections);
        assert_eq!(out.detections.len(), 3);
        assert_eq!(out.flags.len(), 3);
        assert_eq!(out.flags[0].source, Source::Network);
        assert_eq!(out.flags[2].source, Source::Cluster);
        let c = &out.detections[2];
        assert_eq!(c.class, "Car");
        assert!(
            (c.box3d.x + 12.0).abs() < 0.3 && (c.box3d.y - 4.0).abs() < 0.3,
            "{c:?}"
        );
        assert!((3.5..4.5).contains(&c.box3d.l), "{c:?}");
        assert!(out.flags.iter().all(|f| !f.is_static));
    }

    #[test]
    fn static_pedestrian_boxes_are_dropped_and_static_cars_kept() {
        let mut pts = LabelledPoints::default();
        // A person-sized block of background (0.5–1.7 m above the road) read as a
        // pedestrian, and a parked car.
        for k in 0..40 {
            pts.xyz
                .push([5.0 + 0.02 * (k % 5) as f32, -3.0, -1.2 + 0.03 * k as f32]);
            pts.labels.push(Label::Background);
        }
        car(10.0, 0.0, Label::Background, &mut pts);
        let mut ped = det(5.0, -3.0, 0.7);
        ped.class = "Pedestrian".into();
        (ped.box3d.l, ped.box3d.w) = (0.8, 0.6);
        let network = vec![ped.clone(), det(10.0, 0.0, 0.8)];
        let cfg = RoadsideConfig::default();
        assert!(is_static(&ped, &pts, &cfg));
        let out = combine(&pts, network.clone(), |_| true, &cfg);
        assert_eq!(out.detections.len(), 1, "{:?}", out.detections);
        assert_eq!(out.detections[0].class, "Car");
        assert!(out.flags[0].is_static);
        // `static_vru=keep` keeps it, marked static.
        let keep = RoadsideConfig {
            static_vru: StaticVru::Keep,
            ..cfg
        };
        let out = combine(&pts, network.clone(), |_| true, &keep);
        assert_eq!(out.detections.len(), 2);
        assert!(out.flags.iter().all(|f| f.is_static));
        // `static_vru=pedestrians` keeps the pedestrian (it reaches head height), drops the
        // same box as a cyclist, and drops it over a bollard 1.1 m tall.
        let peds = RoadsideConfig {
            static_vru: StaticVru::Pedestrians,
            ..cfg
        };
        let out = combine(&pts, network.clone(), |_| true, &peds);
        assert_eq!(out.detections.len(), 2);
        assert_eq!(out.detections[0].class, "Pedestrian");
        assert!(out.flags[0].is_static);
        let mut bollard = pts.clone();
        bollard.xyz.iter_mut().take(40).for_each(|p| p[2] -= 0.6);
        let out = combine(&bollard, network.clone(), |_| true, &peds);
        assert_eq!(out.detections.len(), 1, "{:?}", out.detections);
        let mut cyclist = network;
        cyclist[0].class = "Cyclist".into();
        let out = combine(&pts, cyclist, |_| true, &peds);
        assert_eq!(out.detections.len(), 1, "{:?}", out.detections);
        assert_eq!(out.detections[0].class, "Car");
    }

    #[test]
    fn parked_cars_are_found_in_the_background_when_asked() {
        let mut pts = LabelledPoints::default();
        car(10.0, 0.0, Label::Background, &mut pts);
        car(-8.0, 6.0, Label::Background, &mut pts);
        // A garden wall 4 m long, 0.3 m thick, 1.4 m high: car-sized to the size rules,
        // too thin for a parked car seen from above.
        for i in 0..20 {
            for k in 0..7 {
                for j in 0..2 {
                    let ground = -crate::model::SENSOR_HEIGHT;
                    pts.xyz.push([
                        -2.0 + 0.2 * i as f32,
                        -12.0 + 0.2 * j as f32,
                        ground + 0.3 + 0.2 * k as f32,
                    ]);
                    pts.labels.push(Label::Background);
                }
            }
        }
        // The network saw the first.
        let network = vec![det(10.0, 0.0, 0.8)];
        let cfg = RoadsideConfig {
            parked_cars: false,
            ..RoadsideConfig::default()
        };
        let off = combine(&pts, network.clone(), |_| true, &cfg);
        assert_eq!(off.clusters, 0);
        let on = combine(&pts, network, |_| true, &RoadsideConfig::default());
        assert_eq!(on.clusters, 1, "{:?}", on.detections);
        let c = &on.detections[1];
        assert_eq!(c.class, "Car");
        assert!((c.box3d.x + 8.0).abs() < 0.3 && (c.box3d.y - 6.0).abs() < 0.3);
        assert_eq!(
            on.flags[1],
            Flags {
                source: Source::Cluster,
                is_static: true
            }
        );
    }

    #[test]
    fn a_weak_box_over_a_cluster_joins_with_the_clusters_score() {
        let mut pts = LabelledPoints::default();
        car(10.0, 0.0, Label::Foreground, &mut pts);
        car(-12.0, 4.0, Label::Foreground, &mut pts);
        // Weak boxes: one over the first car, one over nothing but background.
        let mut none = LabelledPoints::default();
        car(20.0, 20.0, Label::Background, &mut none);
        pts.xyz.extend(none.xyz);
        pts.labels.extend(none.labels);
        let network = vec![
            det(10.0, 0.0, 0.3),
            det(20.0, 20.0, 0.3),
            det(-12.0, 4.0, 0.9),
        ];
        let cfg = RoadsideConfig {
            parked_cars: false,
            ..RoadsideConfig::default()
        };
        let out = combine(&pts, network.clone(), |_| true, &cfg);
        // Both cars' clusters are explained; the weak box over the first now starts a
        // track (score 0.5) and holds like a cluster until it moves.
        assert_eq!(out.clusters, 0, "{:?}", out.detections);
        assert_eq!(out.detections.len(), 3);
        assert_eq!(out.detections[0].score, 0.5);
        assert_eq!(out.detections[0].class, "Car");
        assert_eq!(out.flags[0].source, Source::Cluster);
        // The one on background stays weak; the strong one as it was.
        assert_eq!(out.detections[1].score, 0.3);
        assert!(out.flags[1].is_static && out.flags[1].source == Source::Network);
        assert_eq!(out.detections[2].score, 0.9);
        assert_eq!(out.flags[2].source, Source::Network);
        // `cluster_confirms=off`: as before, the weak box stays weak.
        let off = RoadsideConfig {
            cluster_confirms: false,
            ..cfg
        };
        let out = combine(&pts, network, |_| true, &off);
        assert_eq!(out.detections[0].score, 0.3);
        assert_eq!(out.flags[0].source, Source::Network);
        assert_eq!(out.clusters, 0);
    }

    #[test]
    fn the_blind_disc_follows_the_sensor_and_its_pose() {
        let cfg = RoadsideConfig::default();
        // A VLP-16 6 m above the road: the pose raises it 6 − 1.73 m in the detector frame.
        let pose = Pose::from_xyz_rpy([1.0, -2.0, 6.0 - 1.73], [0.0, 0.0, 0.0]);
        let b = blind_zone(SensorType::Vlp16, &pose, &cfg).unwrap();
        assert_eq!(b.centre, [1.0, -2.0]);
        assert!((b.height_m - 6.0).abs() < 1e-4 && b.lowest_elevation_deg == -15.0);
        assert!((b.radius_m(1.5) - 16.79).abs() < 0.01);
        assert_eq!(b.max_s, 5.0);
        let h32 = blind_zone(SensorType::Hdl32e, &pose, &cfg).unwrap();
        assert!(h32.radius_m(1.5) < 8.0, "{h32:?}");
        // Off with blind_coast_s=0, and for a sensor below the road.
        let off = RoadsideConfig {
            blind_coast_s: 0.0,
            ..cfg
        };
        assert_eq!(blind_zone(SensorType::Vlp16, &pose, &off), None);
        let low = Pose::from_xyz_rpy([0.0, 0.0, -2.0], [0.0, 0.0, 0.0]);
        assert_eq!(blind_zone(SensorType::Vlp16, &low, &cfg), None);
        let bad = RoadsideConfig {
            blind_coast_s: -1.0,
            ..cfg
        };
        assert!(bad.validate().unwrap_err().contains("blind_coast_s"));
    }

    #[test]
    fn modes_parse_and_name_themselves() {
        assert_eq!("learn".parse::<BackgroundMode>(), Ok(BackgroundMode::Learn));
        assert_eq!(" OFF ".parse::<BackgroundMode>(), Ok(BackgroundMode::Off));
        let e = "on".parse::<BackgroundMode>().unwrap_err().to_string();
        assert!(e.contains("\"on\"") && e.contains("learn or off"), "{e}");
        assert_eq!(BackgroundMode::Learn.to_string(), "learn");
    }
}
