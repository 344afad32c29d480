//! One sensor's zone counting: each frame's confirmed tracks against the zones of the
//! sensor, giving the frame's events (enter, exit, cross) and every zone's counts,
//! occupancy and dwell times. State survives a reload for zones that did not change.

use super::{Shape, Zone, ZoneSet, contains, crossing};
use crate::track::{TrackEvent, TrackedObject};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};

/// What happened to a track at a zone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ZoneEventKind {
    /// Its centre moved into the polygon.
    Enter,
    /// Its centre left the polygon, or the track ended inside it.
    Exit,
    /// It crossed the line.
    Cross,
}

/// One event of a frame.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct ZoneEvent {
    /// The zone.
    pub zone: String,
    /// What happened.
    pub kind: ZoneEventKind,
    /// `in` or `out`: a line's direction (right to left of A → B is `in`), a
    /// polygon's enter (`in`) or exit (`out`).
    pub direction: &'static str,
    /// The track.
    pub track_id: u64,
    /// Its class.
    pub class: String,
    /// On exit: seconds since it entered.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dwell_s: Option<f64>,
}

/// Counts of one class at one zone.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, utoipa::ToSchema)]
pub struct ZoneCounts {
    /// Crossings `in` (lines) or entries (polygons).
    #[serde(rename = "in")]
    pub inward: u64,
    /// Crossings `out` (lines) or exits (polygons).
    #[serde(rename = "out")]
    pub outward: u64,
    /// Polygons only (always there, 0 before the first exit; absent for lines): seconds
    /// spent inside by the tracks that left, summed.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(nullable = false)]
    pub dwell_s_total: Option<f64>,
}

/// A zone's state after a frame, as answers show it.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct ZoneStatus {
    /// Name.
    pub name: String,
    /// `line` or `polygon`.
    pub kind: &'static str,
    /// Its vertices.
    pub vertices: Vec<[f32; 2]>,
    /// Counts by class since the zone was (re)defined.
    pub counts: BTreeMap<String, ZoneCounts>,
    /// Polygons: tracks inside now, by class.
    pub occupancy: BTreeMap<String, u32>,
}

/// One zone and what it has seen.
#[derive(Debug)]
struct ZoneState {
    zone: Zone,
    /// The classes it counts from the start (its own, or every model class).
    classes: Vec<String>,
    /// Tracks inside a polygon: class and entry time.
    inside: HashMap<u64, (String, f64)>,
    counts: BTreeMap<String, ZoneCounts>,
}

impl ZoneState {
    /// A zone that has seen nothing; every class in `classes` starts at 0 (so its series
    /// exist before the first event).
    fn new(zone: Zone, classes: &[String]) -> Self {
        let mut z = ZoneState {
            zone,
            classes: classes.to_vec(),
            inside: HashMap::new(),
            counts: BTreeMap::new(),
        };
        z.counts = classes.iter().map(|c| (c.clone(), z.zero())).collect();
        z
    }

    /// No count yet: a polygon's with its dwell total at 0.
    fn zero(&self) -> ZoneCounts {
        ZoneCounts {
            dwell_s_total: matches!(self.zone.shape, Shape::Polygon(_)).then_some(0.0),
            ..ZoneCounts::default()
        }
    }

    fn event(
        &mut self,
        kind: ZoneEventKind,
        inward: bool,
        (track_id, class): (u64, &str),
        dwell_s: Option<f64>,
    ) -> ZoneEvent {
        let zero = self.zero();
        let c = self.counts.entry(class.to_string()).or_insert(zero);
        if inward {
            c.inward += 1;
        } else {
            c.outward += 1;
        }
        if let Some(d) = dwell_s {
            *c.dwell_s_total.get_or_insert(0.0) += d;
        }
        ZoneEvent {
            zone: self.zone.name.clone(),
            kind,
            direction: if inward { "in" } else { "out" },
            track_id,
            class: class.to_string(),
            dwell_s,
        }
    }

    fn status(&self) -> ZoneStatus {
        let mut occupancy = BTreeMap::new();
        if matches!(self.zone.shape, Shape::Polygon(_)) {
            for c in &self.classes {
                occupancy.insert(c.clone(), 0);
            }
            for (class, _) in self.inside.values() {
                *occupancy.entry(class.clone()).or_insert(0) += 1;
            }
        }
        ZoneStatus {
            name: self.zone.name.clone(),
            kind: self.zone.shape.kind(),
            vertices: self.zone.shape.vertices().to_vec(),
            counts: self.counts.clone(),
            occupancy,
        }
    }
}

/// The zone counting of one sensor.
#[derive(Debug)]
pub struct ZoneCounter {
    sensor: String,
    generation: u64,
    zones: Vec<ZoneState>,
    /// Each reported track's last centre.
    last: HashMap<u64, [f32; 2]>,
}

impl ZoneCounter {
    /// No zones yet, for `sensor`.
    pub fn new(sensor: &str) -> Self {
        ZoneCounter {
            sensor: sensor.to_string(),
            generation: u64::MAX,
            zones: Vec::new(),
            last: HashMap::new(),
        }
    }

    /// Takes the zones of `set` (those of this sensor) unless they are in force already,
    /// keeping the state of every zone whose definition and counted classes did not
    /// change.
    pub fn configure(&mut self, set: &ZoneSet) {
        if set.generation == self.generation {
            return;
        }
        self.generation = set.generation;
        let mut old: Vec<ZoneState> = std::mem::take(&mut self.zones);
        self.zones = set
            .zones
            .iter()
            .filter(|z| z.applies_to(&self.sensor))
            .map(|z| {
                let classes = set.counted(z);
                match old
                    .iter()
                    .position(|s| s.zone == *z && s.classes == classes)
                {
                    Some(i) => old.swap_remove(i),
                    None => ZoneState::new(z.clone(), classes),
                }
            })
            .collect();
    }

    /// Counts one frame at `t` seconds: the confirmed `tracks` and the tracks that
    /// `ended`. Returns the frame's events and every zone's status.
    pub fn update(
        &mut self,
        tracks: &[TrackedObject],
        ended: &[TrackEvent],
        t: f64,
    ) -> (Vec<ZoneEvent>, Vec<ZoneStatus>) {
        let mut events = Vec::new();
        for tr in tracks {
            let (id, class) = (tr.track_id, tr.object.class.as_str());
            let now = [tr.object.box3d.x, tr.object.box3d.y];
            if !now.iter().all(|v| v.is_finite()) {
                continue;
            }
            let before = self.last.insert(id, now);
            for z in &mut self.zones {
                if !z.zone.counts(class) {
                    continue;
                }
                match &z.zone.shape {
                    Shape::Line(line) => {
                        if let Some(inward) = before.and_then(|b| crossing(*line, b, now)) {
                            events.push(z.event(ZoneEventKind::Cross, inward, (id, class), None));
                        }
                    }
                    Shape::Polygon(p) => {
                        let is_in = contains(p, now);
                        match (z.inside.contains_key(&id), is_in) {
                            (false, true) => {
                                z.inside.insert(id, (class.to_string(), t));
                                events.push(z.event(ZoneEventKind::Enter, true, (id, class), None));
                            }
                            (true, false) => {
                                let entered = z.inside.remove(&id).map_or(t, |(_, e)| e);
                                let dwell = Some((t - entered).max(0.0));
                                events.push(z.event(
                                    ZoneEventKind::Exit,
                                    false,
                                    (id, class),
                                    dwell,
                                ));
                            }
                            _ => {}
                        }
                    }
                }
            }
        }
        for e in ended {
            self.last.remove(&e.track_id);
            for z in &mut self.zones {
                if let Some((class, entered)) = z.inside.remove(&e.track_id) {
                    let dwell = Some((t - entered).max(0.0));
                    events.push(z.event(ZoneEventKind::Exit, false, (e.track_id, &class), dwell));
                }
            }
        }
        (events, self.zones.iter().map(ZoneState::status).collect())
    }

    /// Every zone's status now (for scrapes).
    pub fn statuses(&self) -> Vec<ZoneStatus> {
        self.zones.iter().map(ZoneState::status).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::erpn::Detection3d;
    use crate::track::TrackEndReason;

    fn track(id: u64, class: &str, x: f32, y: f32) -> TrackedObject {
        TrackedObject {
            track_id: id,
            object: Detection3d {
                class: class.into(),
                score: 0.9,
                box3d: crate::geometry::Box3d {
                    x,
                    y,
                    z: -0.9,
                    l: 4.0,
                    w: 1.7,
                    h: 1.5,
                    yaw: 0.0,
                },
            },
            velocity: [0.0; 2],
            age: 5,
            hits: 5,
            source: None,
            is_static: None,
        }
    }

    /// Generation `generation` of `yaml`'s zones, for a model of three classes.
    fn zones(generation: u64, yaml: &str) -> ZoneSet {
        ZoneSet {
            generation,
            zones: super::super::parse(yaml).unwrap().into(),
            classes: ["Car", "Pedestrian", "Cyclist"].map(String::from).into(),
        }
    }

    #[test]
    fn a_car_crossing_a_line_both_ways_is_counted_once_each() {
        let mut c = ZoneCounter::new("pole");
        c.configure(&zones(
            0,
            "zones:\n  - name: l\n    line: [[10, -5], [10, 5]]\n",
        ));
        let mut all = Vec::new();
        // Forward through x = 10 (left to right of A → B: out), then back (in).
        for (k, x) in [6.0, 8.0, 9.5, 10.5, 12.0, 11.0, 9.0, 8.0]
            .iter()
            .enumerate()
        {
            let (ev, st) = c.update(&[track(1, "Car", *x, 0.0)], &[], k as f64 * 0.1);
            assert_eq!(st.len(), 1);
            all.extend(ev);
        }
        let dirs: Vec<_> = all.iter().map(|e| (e.kind, e.direction)).collect();
        assert_eq!(
            dirs,
            [(ZoneEventKind::Cross, "out"), (ZoneEventKind::Cross, "in")]
        );
        let (_, st) = c.update(&[], &[], 1.0);
        assert_eq!(st[0].counts["Car"].inward, 1);
        assert_eq!(st[0].counts["Car"].outward, 1);
        assert!(st[0].occupancy.is_empty());
        // No class filter: every model class from the start; a line has no dwell total.
        assert_eq!(
            st[0].counts.keys().collect::<Vec<_>>(),
            ["Car", "Cyclist", "Pedestrian"]
        );
        assert_eq!(st[0].counts["Cyclist"], ZoneCounts::default());
        let json = serde_json::to_value(&st[0]).unwrap();
        assert!(
            json["counts"]["Car"].get("dwell_s_total").is_none(),
            "{json}"
        );
    }

    #[test]
    fn polygon_entry_exit_dwell_and_occupancy_per_class() {
        let mut c = ZoneCounter::new("pole");
        c.configure(&zones(
            0,
            "zones:\n  - name: p\n    polygon: [[0, 0], [10, 0], [10, 10], [0, 10]]\n    classes: [Pedestrian]\n",
        ));
        // The class it names, and only that one, is there at 0 before any event, with a
        // dwell total.
        let st = c.statuses();
        assert_eq!(st[0].counts.keys().collect::<Vec<_>>(), ["Pedestrian"]);
        assert_eq!(st[0].counts["Pedestrian"].dwell_s_total, Some(0.0));
        assert_eq!(st[0].occupancy["Pedestrian"], 0);
        let json = serde_json::to_value(&st[0]).unwrap();
        assert_eq!(json["counts"]["Pedestrian"]["dwell_s_total"], 0.0);
        let (ev, st) = c.update(
            &[track(1, "Pedestrian", 5.0, 5.0), track(2, "Car", 5.0, 5.0)],
            &[],
            1.0,
        );
        assert_eq!(ev.len(), 1, "the car is not counted: {ev:?}");
        assert_eq!((ev[0].kind, ev[0].track_id), (ZoneEventKind::Enter, 1));
        assert_eq!(st[0].occupancy["Pedestrian"], 1);
        let (ev, st) = c.update(&[track(1, "Pedestrian", 12.0, 5.0)], &[], 3.5);
        assert_eq!(ev[0].kind, ZoneEventKind::Exit);
        assert_eq!(ev[0].dwell_s, Some(2.5));
        assert_eq!(st[0].occupancy["Pedestrian"], 0);
        // A track that ends inside exits with it.
        c.update(&[track(3, "Pedestrian", 1.0, 1.0)], &[], 4.0);
        let end = TrackEvent {
            track_id: 3,
            class: "Pedestrian".into(),
            age: 9,
            reason: TrackEndReason::Missed,
        };
        let (ev, st) = c.update(&[], &[end], 5.0);
        assert_eq!(
            (ev[0].kind, ev[0].dwell_s),
            (ZoneEventKind::Exit, Some(1.0))
        );
        let counts = st[0].counts["Pedestrian"];
        assert_eq!((counts.inward, counts.outward), (2, 2));
        assert_eq!(counts.dwell_s_total, Some(3.5));
    }

    #[test]
    fn a_reload_keeps_unchanged_zones_and_drops_others_sensors() {
        let mut c = ZoneCounter::new("pole");
        let yaml = "zones:\n  - name: l\n    line: [[10, -5], [10, 5]]\n";
        c.configure(&zones(0, yaml));
        c.update(&[track(1, "Car", 9.0, 0.0)], &[], 0.0);
        c.update(&[track(1, "Car", 11.0, 0.0)], &[], 0.1);
        // The same zone plus one of another sensor: the count stays, the other is not ours.
        c.configure(&zones(
            1,
            &format!("{yaml}  - name: m\n    sensor: other\n    line: [[0, 0], [1, 0]]\n"),
        ));
        let st = c.statuses();
        assert_eq!(st.len(), 1);
        assert_eq!(st[0].counts["Car"].outward, 1);
        // Moved: a new zone, counts from zero.
        c.configure(&zones(
            2,
            "zones:\n  - name: l\n    line: [[20, -5], [20, 5]]\n",
        ));
        assert_eq!(c.statuses()[0].counts["Car"], ZoneCounts::default());
    }
}
