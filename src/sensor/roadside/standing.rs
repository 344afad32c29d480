//! Whether a static network `Pedestrian` box holds a person standing rather than street
//! furniture (`static_vru=pedestrians`): someone waiting at a crossing since before the
//! background was learned is part of it, and so are a bin, a bollard, a cabinet and a
//! sign post the network may read as a person. A person reaches head height and has
//! nothing just above the head; a bin or a bollard stays low, a post or a sign goes on up.

use super::LabelledPoints;
use crate::cluster::Ground;
use crate::erpn::Detection3d;

/// The highest of the footprint's points below [`CLEAR_FROM_M`] must be at least this far
/// above the ground (m): a head (the simulator's people are 1.76 ± 0.11 m tall).
pub const HEAD_MIN_M: f32 = 1.5;

/// No point of the footprint may lie between this height above the ground (m)…
pub const CLEAR_FROM_M: f32 = 2.3;

/// …and this one (m): a post, a sign plate or a shelter roof over the box. A tree's crown
/// higher up does not count.
pub const CLEAR_TO_M: f32 = 3.3;

/// True when the points inside `d`'s footprint look like a person standing (see the
/// module docs), heights taken above `ground` under the box.
pub fn looks_standing(d: &Detection3d, points: &LabelledPoints, ground: &Ground) -> bool {
    let b = &d.box3d;
    let (footprint, floor) = (b.bev(), ground.z_at(b.x, b.y));
    let mut top = f32::NEG_INFINITY;
    for p in &points.xyz {
        if !footprint.contains(p[0], p[1], 0.0) {
            continue;
        }
        let h = p[2] - floor;
        if h >= CLEAR_FROM_M {
            if h <= CLEAR_TO_M {
                return false;
            }
        } else {
            top = top.max(h);
        }
    }
    top >= HEAD_MIN_M
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::background::Label;
    use crate::geometry::Box3d;

    const ROAD: f32 = -crate::model::SENSOR_HEIGHT;

    fn person_box() -> Detection3d {
        let b = Box3d {
            x: 8.0,
            y: 2.0,
            z: ROAD + 0.88,
            l: 0.8,
            w: 0.66,
            h: 1.76,
            yaw: 0.0,
        };
        Detection3d::from_box3d("Pedestrian".into(), 0.6, &b)
    }

    /// Background points at (8, 2) at these heights above the road.
    fn column(heights: &[f32]) -> LabelledPoints {
        LabelledPoints {
            xyz: heights.iter().map(|h| [8.0, 2.0, ROAD + h]).collect(),
            labels: vec![Label::Background; heights.len()],
        }
    }

    #[test]
    fn a_person_reaches_head_height_with_nothing_just_above() {
        let (d, g) = (person_box(), Ground::Level { z_m: ROAD });
        let person = [0.3, 0.7, 1.1, 1.5, 1.72];
        assert!(looks_standing(&d, &column(&person), &g));
        // Under a tree whose crown starts at 3.6 m, still a person.
        let under_tree = [0.3, 0.7, 1.1, 1.5, 1.72, 3.6, 4.4, 5.0];
        assert!(looks_standing(&d, &column(&under_tree), &g));
        // A bin or a cabinet top stays low.
        assert!(!looks_standing(&d, &column(&[0.6, 1.2, 1.3]), &g));
        // A post or a sign goes on up past 2.3 m.
        let post = [0.3, 1.0, 1.7, 2.5, 3.2, 4.0];
        assert!(!looks_standing(&d, &column(&post), &g));
        // Points outside the footprint do not count.
        let mut far = column(&person);
        far.xyz.push([20.0, 2.0, ROAD + 2.8]);
        far.labels.push(Label::Background);
        assert!(looks_standing(&d, &far, &g));
        assert!(!looks_standing(&d, &LabelledPoints::default(), &g));
    }
}
