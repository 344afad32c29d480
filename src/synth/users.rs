//! The labelled road users of a single-frame scene: moving traffic in the lanes, parked
//! cars along the kerb, pedestrians on the pavements (a few crossing) and cyclists at the
//! road edge, spread along the road as a [`Spread`] says (mostly ahead of a roof sensor,
//! all around a pole) and facing as a [`Traffic`] says.

use super::SimClass;
use super::scene::{Layout, SceneBuilder, gauss, sample_size, to_xy};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::f32::consts::PI;

/// Where along the road (u, metres from the sensor) road users are placed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spread {
    /// First car in the sensor's own lane starts in this range.
    pub ego_lane: (f32, f32),
    /// First car in the other lanes starts in this range.
    pub lanes: (f32, f32),
    /// Lane traffic stops here.
    pub lanes_end: f32,
    /// First parked car starts in this range.
    pub parked: (f32, f32),
    /// Parked cars stop here.
    pub parked_end: f32,
    /// Up to this many pedestrians (exclusive).
    pub pedestrians: i32,
    /// Pedestrians on the pavements, u range.
    pub walking: (f32, f32),
    /// Pedestrians crossing the road, u range.
    pub crossing: (f32, f32),
    /// Up to this many cyclists (exclusive).
    pub cyclists: i32,
    /// Cyclists, u range.
    pub cycling: (f32, f32),
}

impl Spread {
    /// A car-roof sensor's street since the first release: mostly ahead, in the camera's
    /// view (the sensor's own lane is clear for 6 m ahead, where the recording car is).
    pub const ROOF: Spread = Spread {
        ego_lane: (6.0, 20.0),
        lanes: (-35.0, 5.0),
        lanes_end: 75.0,
        parked: (-30.0, 0.0),
        parked_end: 70.0,
        pedestrians: 10,
        walking: (-15.0, 55.0),
        crossing: (5.0, 40.0),
        cyclists: 6,
        cycling: (-5.0, 50.0),
    };
    /// A pole at the kerb: ahead and behind alike, out to the labels' 40 m and a little
    /// beyond, with more people about.
    pub const POLE: Spread = Spread {
        ego_lane: (-50.0, -36.0),
        lanes: (-50.0, -36.0),
        lanes_end: 50.0,
        parked: (-46.0, -40.0),
        parked_end: 46.0,
        pedestrians: 14,
        walking: (-42.0, 42.0),
        crossing: (-30.0, 30.0),
        cyclists: 8,
        cycling: (-42.0, 42.0),
    };
}

/// Which way the road users that may face either way face: the chance that a parked car
/// or a cyclist points the sensor's way (the road heading) rather than towards it. Moving
/// cars follow their lane's direction whatever this says.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Traffic {
    /// A parked car faces the road heading with this probability.
    pub parked_with_us: f64,
    /// A cyclist rides the road heading with this probability.
    pub cyclists_with_us: f64,
}

impl Traffic {
    /// The street data's mix since the first release: four in five parked cars and three
    /// in five cyclists point the sensor's way (20 % of the cars ahead are oncoming).
    pub const STREET: Traffic = Traffic {
        parked_with_us: 0.8,
        cyclists_with_us: 0.6,
    };
    /// Either way with equal chance (about 40 % of the cars ahead oncoming).
    pub const BALANCED: Traffic = Traffic {
        parked_with_us: 0.5,
        cyclists_with_us: 0.5,
    };
}

impl Traffic {
    /// Whether this is [`Traffic::STREET`].
    pub fn is_street(&self) -> bool {
        *self == Traffic::STREET
    }
}

/// Places the road users of a scene in road coordinates spread as `s` says (u along the
/// road from the sensor), facing as `traffic` says.
pub fn road_users(
    b: &mut SceneBuilder,
    rng: &mut ChaCha8Rng,
    lay: &Layout,
    traffic: Traffic,
    s: &Spread,
) {
    let g = b.ground().clone();
    let heading = g.heading;
    let vehicle = |rng: &mut ChaCha8Rng| {
        if rng.random_bool(0.09) {
            SimClass::Van
        } else {
            SimClass::Car
        }
    };
    let (edge_r, edge_l) = lay.edges;
    let place =
        |b: &mut SceneBuilder, rng: &mut ChaCha8Rng, class, u: f32, v: f32, yaw: f32, margin| {
            let (x, y) = to_xy(&g, u, v);
            let size = sample_size(rng, class);
            // Off the asphalt, people stand on the pavement.
            let lift = if v < edge_r || v > edge_l {
                lay.kerb
            } else {
                0.0
            };
            b.try_add_object(rng, class, (x, y, yaw), size, margin, lift)
        };
    // Moving traffic in the lanes.
    for &(v, with_us) in &lay.lanes {
        let mut u = if v == 0.0 {
            rng.random_range(s.ego_lane.0..s.ego_lane.1)
        } else {
            rng.random_range(s.lanes.0..s.lanes.1)
        };
        while u < s.lanes_end {
            let class = vehicle(rng);
            let yaw = if with_us { heading } else { heading + PI } + gauss(rng, 0.0, 0.04, -1.0);
            let dv = gauss(rng, 0.0, 0.25, -1.0).clamp(-0.4 * lay.lane_w, 0.4 * lay.lane_w);
            if rng.random_bool(0.75) {
                place(b, rng, class, u, v + dv, yaw, 0.8);
            }
            u += rng.random_range(9.0..40.0);
        }
    }
    // Parked cars along the kerb.
    for &v in &lay.parking {
        let mut u = rng.random_range(s.parked.0..s.parked.1);
        let density = rng.random_range(0.4..0.9);
        while u < s.parked_end {
            let class = vehicle(rng);
            let yaw = if rng.random_bool(traffic.parked_with_us) {
                heading
            } else {
                heading + PI
            } + gauss(rng, 0.0, 0.06, -1.0);
            if rng.random_bool(density) {
                let dv = gauss(rng, 0.0, 0.12, -1.0);
                place(b, rng, class, u, v + dv, yaw, 0.25);
            }
            u += rng.random_range(4.8..8.0);
        }
    }
    // Pedestrians on the pavements (a few crossing), cyclists at the road edge.
    let sides = [
        (lay.edges.0, -1.0, lay.pavement.0),
        (lay.edges.1, 1.0, lay.pavement.1),
    ];
    for _ in 0..rng.random_range(0..s.pedestrians) {
        let (edge, side, pave) = sides[rng.random_range(0..2)];
        let (u, v) = if rng.random_bool(0.85) {
            (
                rng.random_range(s.walking.0..s.walking.1),
                // Inside the pavement, clear of the frontage beyond it.
                edge + side * rng.random_range(0.4..(pave - 0.7).max(0.5)),
            )
        } else {
            (
                rng.random_range(s.crossing.0..s.crossing.1),
                rng.random_range(lay.edges.0..lay.edges.1),
            )
        };
        let yaw = rng.random_range(-PI..PI);
        place(b, rng, SimClass::Pedestrian, u, v, yaw, 0.15);
    }
    for _ in 0..rng.random_range(0..s.cyclists) {
        let (edge, side, _) = sides[rng.random_range(0..2)];
        let u = rng.random_range(s.cycling.0..s.cycling.1);
        let with_us = rng.random_bool(traffic.cyclists_with_us);
        let yaw = if with_us { heading } else { heading + PI } + gauss(rng, 0.0, 0.1, -1.0);
        let v = edge - side * rng.random_range(0.5..1.2);
        place(b, rng, SimClass::Cyclist, u, v, yaw, 0.3);
    }
}
