//! The roadside keys of a sensor (`background=learn` with `bg_*`, `static_*`, `cluster_*`
//! and `parked_cars`) turned into the [`RoadsideConfig`] its live path runs with.

use super::SensorSpec;
use crate::sensor::roadside::{BackgroundMode, RoadsideConfig};

impl SensorSpec {
    /// The background learning and cluster settings of a sensor with `background=learn`
    /// (`None` with `off`); an error that says which key is wrong.
    pub fn roadside(&self) -> Result<Option<RoadsideConfig>, String> {
        let given = [
            ("bg_bins", self.bg_bins.is_some()),
            ("bg_learn_rotations", self.bg_learn_rotations.is_some()),
            ("bg_absorb_s", self.bg_absorb_s.is_some()),
            ("bg_release_s", self.bg_release_s.is_some()),
            ("bg_margin_m", self.bg_margin_m.is_some()),
            ("static_fraction", self.static_fraction.is_some()),
            ("cluster_min_points", self.cluster_min_points.is_some()),
            ("cluster_link_per_m", self.cluster_link_per_m.is_some()),
            ("cluster_walk_max_mps", self.cluster_walk_max_mps.is_some()),
            (
                "cluster_cycle_max_mps",
                self.cluster_cycle_max_mps.is_some(),
            ),
            (
                "cluster_cycle_max_h_m",
                self.cluster_cycle_max_h_m.is_some(),
            ),
            ("static_still_s", self.static_still_s.is_some()),
            ("static_still_m", self.static_still_m.is_some()),
            ("static_vru", self.static_vru.is_some()),
            ("cluster_move_m", self.cluster_move_m.is_some()),
            ("parked_cars", self.parked_cars.is_some()),
            ("car_structure_top_m", self.car_structure_top_m.is_some()),
            (
                "car_structure_width_m",
                self.car_structure_width_m.is_some(),
            ),
            ("blind_coast_s", self.blind_coast_s.is_some()),
            ("static_hold_s", self.static_hold_s.is_some()),
            ("speed_classes", self.speed_classes.is_some()),
            ("cluster_confirms", self.cluster_confirms.is_some()),
            ("cluster_association", self.cluster_association.is_some()),
        ];
        if self.background == BackgroundMode::Off {
            return match given.iter().find(|(_, set)| *set) {
                Some((key, _)) => Err(format!("{key} needs background=learn")),
                None => Ok(None),
            };
        }
        let mut c = RoadsideConfig::default();
        let b = &mut c.background;
        b.bins = self.bg_bins.unwrap_or(b.bins);
        b.learn_rotations = self.bg_learn_rotations.unwrap_or(b.learn_rotations);
        b.absorb_s = self.bg_absorb_s.unwrap_or(b.absorb_s);
        b.release_s = self.bg_release_s.unwrap_or(b.release_s);
        b.margin_m = self.bg_margin_m.unwrap_or(b.margin_m);
        c.static_fraction = self.static_fraction.unwrap_or(c.static_fraction);
        c.clusters.min_points = self.cluster_min_points.unwrap_or(c.clusters.min_points);
        c.clusters.link_per_m = self.cluster_link_per_m.unwrap_or(c.clusters.link_per_m);
        let v = &mut c.clusters.speeds;
        v.walk_max_mps = self.cluster_walk_max_mps.unwrap_or(v.walk_max_mps);
        v.cycle_max_mps = self.cluster_cycle_max_mps.unwrap_or(v.cycle_max_mps);
        v.cycle_max_height_m = self.cluster_cycle_max_h_m.unwrap_or(v.cycle_max_height_m);
        c.still_s = self.static_still_s.unwrap_or(c.still_s);
        c.still_radius_m = self.static_still_m.unwrap_or(c.still_radius_m);
        c.cluster_move_m = self.cluster_move_m.unwrap_or(c.cluster_move_m);
        c.car_structure_top_m = self.car_structure_top_m.unwrap_or(c.car_structure_top_m);
        c.car_structure_width_m = self
            .car_structure_width_m
            .unwrap_or(c.car_structure_width_m);
        let two = |key: &str, v: &Option<String>, [yes, no]: [&str; 2], now: bool| match v {
            None => Ok(now),
            Some(v) => match v.trim().to_ascii_lowercase() {
                t if t == yes => Ok(true),
                t if t == no => Ok(false),
                _ => Err(format!("{key} {v:?}: expected {yes} or {no}")),
            },
        };
        if let Some(v) = &self.static_vru {
            c.static_vru = v.parse()?;
        }
        c.blind_coast_s = self.blind_coast_s.unwrap_or(c.blind_coast_s);
        c.static_hold_s = self.static_hold_s.unwrap_or(c.static_hold_s);
        c.speed_network = two(
            "speed_classes",
            &self.speed_classes,
            ["all", "cluster"],
            c.speed_network,
        )?;
        let on_off = ["on", "off"];
        c.cluster_confirms = two(
            "cluster_confirms",
            &self.cluster_confirms,
            on_off,
            c.cluster_confirms,
        )?;
        c.cluster_any_class = two(
            "cluster_association",
            &self.cluster_association,
            ["any", "class"],
            c.cluster_any_class,
        )?;
        c.parked_cars = two("parked_cars", &self.parked_cars, on_off, c.parked_cars)?;
        c.validate()?;
        Ok(Some(c))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor::roadside::StaticVru;
    use crate::sensor::spec::read_config;

    #[test]
    fn background_keys_on_the_command_line_and_in_yaml() {
        let off: SensorSpec = "a=udp://0.0.0.0:1,type=vlp-16".parse().unwrap();
        assert_eq!(off.background, BackgroundMode::Off);
        assert_eq!(off.roadside(), Ok(None));
        let s: SensorSpec = "a=udp://0.0.0.0:1,type=vlp-16,background=learn,bg_bins=720,\
                             bg_absorb_s=30,static_fraction=0.8,cluster_min_points=8"
            .parse()
            .unwrap();
        let r = s.roadside().unwrap().expect("learn");
        assert_eq!(r.background.bins, 720);
        assert_eq!(r.background.absorb_s, 30.0);
        assert_eq!(r.background.learn_rotations, 10, "the rest at defaults");
        assert_eq!(r.static_fraction, 0.8);
        assert_eq!(r.clusters.min_points, 8);
        assert_eq!(r.clusters.speeds.walk_max_mps, 3.0, "default");
        assert_eq!(r.clusters.speeds.cycle_max_height_m, 2.3, "default");
        let s: SensorSpec = "a=udp://0.0.0.0:1,type=vlp-16,background=learn,\
                             cluster_walk_max_mps=2.5,cluster_cycle_max_mps=9,\
                             cluster_cycle_max_h_m=0"
            .parse()
            .unwrap();
        let v = s.roadside().unwrap().expect("learn").clusters.speeds;
        assert_eq!(
            (v.walk_max_mps, v.cycle_max_mps, v.cycle_max_height_m),
            (2.5, 9.0, 0.0)
        );
        let s: SensorSpec = "a=udp://0.0.0.0:1,type=vlp-16,background=learn,static_still_s=4,\
                             static_still_m=0.5,static_vru=keep,cluster_move_m=0,parked_cars=off,\
                             blind_coast_s=0,speed_classes=cluster,cluster_confirms=off,\
                             cluster_association=class,cluster_link_per_m=0,\
                             car_structure_top_m=2.6,car_structure_width_m=1.2,static_hold_s=5"
            .parse()
            .unwrap();
        let r = s.roadside().unwrap().expect("learn");
        assert_eq!((r.car_structure_top_m, r.car_structure_width_m), (2.6, 1.2));
        assert_eq!(
            (r.still_s, r.still_radius_m, r.cluster_move_m),
            (4.0, 0.5, 0.0)
        );
        assert!(r.static_vru == StaticVru::Keep && !r.parked_cars);
        assert_eq!((r.blind_coast_s, r.static_hold_s), (0.0, 5.0));
        assert!(!r.speed_network && !r.cluster_confirms);
        assert!(!r.cluster_any_class && r.clusters.link_per_m == 0.0);
        let d = RoadsideConfig::default();
        assert_eq!(
            (d.still_s, d.still_radius_m, d.cluster_move_m),
            (2.0, 1.0, 0.5)
        );
        assert!(d.static_vru == StaticVru::Drop && d.parked_cars && d.blind_coast_s == 5.0);
        assert!(d.speed_network);
        assert!(d.cluster_confirms && d.cluster_any_class && d.clusters.link_per_m == 0.04);

        let err = |t: &str| t.parse::<SensorSpec>().unwrap_err().to_string();
        let e = err("a=udp://0.0.0.0:1,type=vlp-16,bg_bins=720");
        assert!(e.contains("bg_bins needs background=learn"), "{e}");
        let e = err("a=udp://0.0.0.0:1,type=vlp-16,background=on");
        assert!(e.contains("\"on\"") && e.contains("learn or off"), "{e}");
        let e = err("a=udp://0.0.0.0:1,type=vlp-16,background=learn,bg_bins=many");
        assert!(e.contains("bg_bins \"many\""), "{e}");
        let e = err("a=udp://0.0.0.0:1,type=vlp-16,background=learn,static_fraction=1.5");
        assert!(e.contains("static_fraction"), "{e}");
        let e = err("a=udp://0.0.0.0:1,type=vlp-16,background=learn,bg_learn_rotations=99");
        assert!(e.contains("bg_learn_rotations"), "{e}");
        let e = err("a=udp://0.0.0.0:1,type=vlp-16,background=learn,cluster_min_points=0");
        assert!(e.contains("cluster_min_points"), "{e}");
        let e = err("a=udp://0.0.0.0:1,type=vlp-16,background=learn,cluster_cycle_max_mps=2");
        assert!(e.contains("cluster_cycle_max_mps"), "{e}");
        for (bad, key) in [
            ("static_still_s=0", "static_still_s"),
            ("static_still_m=-1", "static_still_m"),
            ("static_vru=maybe", "static_vru"),
            ("cluster_move_m=x", "cluster_move_m"),
            ("parked_cars=yes", "parked_cars"),
            ("blind_coast_s=-1", "blind_coast_s"),
            ("static_hold_s=-1", "static_hold_s"),
            ("static_hold_s=long", "static_hold_s"),
            ("cluster_cycle_max_h_m=-2", "cluster_cycle_max_h_m"),
            ("speed_classes=some", "speed_classes"),
            ("cluster_confirms=1", "cluster_confirms"),
            ("cluster_association=all", "cluster_association"),
            ("cluster_link_per_m=0.5", "cluster_link_per_m"),
            ("cluster_link_per_m=far", "cluster_link_per_m"),
        ] {
            let e = err(&format!(
                "a=udp://0.0.0.0:1,type=vlp-16,background=learn,{bad}"
            ));
            assert!(e.contains(key), "{e}");
        }
        let e = err("a=udp://0.0.0.0:1,type=vlp-16,cluster_walk_max_mps=2");
        assert!(
            e.contains("cluster_walk_max_mps needs background=learn"),
            "{e}"
        );

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sensors.yaml");
        std::fs::write(
            &path,
            "sensors:\n  - name: pole\n    url: udp://0.0.0.0:2368\n    type: hdl-32e\n    background: learn\n    bg_release_s: 2.5\n",
        )
        .unwrap();
        let specs = read_config(&path).unwrap();
        let r = specs[0].roadside().unwrap().expect("learn");
        assert_eq!(r.background.release_s, 2.5);
        std::fs::write(
            &path,
            "sensors:\n  - name: pole\n    url: udp://0.0.0.0:2368\n    type: hdl-32e\n    bg_margin_m: 0.3\n",
        )
        .unwrap();
        let e = read_config(&path).unwrap_err().to_string();
        assert!(e.contains("bg_margin_m needs background=learn"), "{e}");
    }
}
