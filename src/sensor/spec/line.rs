//! The command-line form of a sensor (`NAME=udp://HOST:PORT,type=T,key=value,...`): its
//! pieces split into keys, each key's value parsed, the result checked like a YAML file's.

use super::{SensorSpec, SpecError, default_cut, udp_url};
use crate::mount::{Cover, Pose};
use crate::sensor::roadside::BackgroundMode;
use crate::velodyne::SensorType;
use std::path::PathBuf;
use std::str::FromStr;

impl FromStr for SensorSpec {
    type Err = SpecError;

    /// `NAME=udp://HOST:PORT,type=T[,pose=x,y,z,roll,pitch,yaw][,cut=DEG][,calibration=PATH]`
    /// `[,cover=front|surround][,background=learn|off][,bg_bins=N][,bg_learn_rotations=N]`
    /// `[,bg_absorb_s=S][,bg_release_s=S][,bg_margin_m=M][,static_fraction=F]`
    /// `[,cluster_min_points=N][,cluster_link_per_m=K][,cluster_walk_max_mps=V][,cluster_cycle_max_mps=V]`
    /// `[,cluster_cycle_max_h_m=M]`
    /// `[,static_still_s=S][,static_still_m=M][,static_vru=drop|keep|pedestrians][,cluster_move_m=M]`
    /// `[,parked_cars=on|off][,car_structure_top_m=M][,car_structure_width_m=M]`
    /// `[,blind_coast_s=S][,static_hold_s=S][,speed_classes=all|cluster]`
    /// `[,cluster_confirms=on|off][,cluster_association=any|class][,track_min_hits=N]`
    /// `[,track_max_misses=N][,track_high_score_car=S][,track_high_score_pedestrian=S]`
    /// `[,track_high_score_cyclist=S][,shard=INDEX]`.
    /// A pose's own commas are allowed: a piece without `=` continues the previous value.
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let bad = |reason: String| SpecError::Syntax {
            spec: text.to_string(),
            reason,
        };
        let (name, rest) = text
            .split_once('=')
            .ok_or_else(|| bad("expected NAME=udp://HOST:PORT,type=...".into()))?;
        let mut pieces = rest.split(',');
        let url = pieces.next().unwrap_or_default();
        let url = udp_url::parse(url).map_err(bad)?;
        let mut keys: Vec<(String, String)> = Vec::new();
        for piece in pieces {
            match piece.split_once('=') {
                Some((k, v)) => keys.push((k.trim().to_ascii_lowercase(), v.trim().to_string())),
                None => match keys.last_mut() {
                    Some((_, v)) => {
                        v.push(',');
                        v.push_str(piece.trim());
                    }
                    None => return Err(bad(format!("{piece:?} is not key=value"))),
                },
            }
        }
        let (mut sensor_type, mut pose, mut cut, mut calibration, mut cover) =
            (None, Pose::identity(), default_cut(), None, Cover::Front);
        let mut background = BackgroundMode::Off;
        let (mut bg_bins, mut bg_learn_rotations, mut cluster_min_points) = (None, None, None);
        let (mut bg_absorb_s, mut bg_release_s) = (None, None);
        let (mut bg_margin_m, mut static_fraction) = (None, None);
        let (mut cluster_walk_max_mps, mut cluster_cycle_max_mps) = (None, None);
        let (mut shard, mut cluster_link_per_m, mut cluster_association) = (None, None, None);
        let (mut track_min_hits, mut track_max_misses) = (None, None);
        let (mut track_high_score_car, mut track_high_score_pedestrian) = (None, None);
        let mut track_high_score_cyclist = None;
        let (mut static_still_s, mut static_still_m) = (None, None);
        let (mut static_vru, mut cluster_move_m, mut parked_cars) = (None, None, None);
        let (mut blind_coast_s, mut speed_classes, mut cluster_confirms) = (None, None, None);
        let (mut static_hold_s, mut cluster_cycle_max_h_m) = (None, None);
        let (mut car_structure_top_m, mut car_structure_width_m) = (None, None);
        fn num<T: FromStr>(key: &str, v: &str, what: &str) -> Result<Option<T>, String> {
            v.parse::<T>()
                .map(Some)
                .map_err(|_| format!("{key} {v:?} is not {what}"))
        }
        for (k, v) in keys {
            match k.as_str() {
                "type" => {
                    sensor_type = Some(v.parse::<SensorType>().map_err(|e| bad(e.to_string()))?)
                }
                "pose" => pose = v.parse::<Pose>().map_err(|e| bad(format!("pose: {e}")))?,
                "cut" | "cut_azimuth" => {
                    cut = v
                        .parse::<f32>()
                        .map_err(|_| bad(format!("cut {v:?} is not a number of degrees")))?
                }
                "calibration" => calibration = Some(PathBuf::from(v)),
                "cover" => cover = v.parse::<Cover>().map_err(|e| bad(e.to_string()))?,
                "background" => {
                    background = v
                        .parse::<BackgroundMode>()
                        .map_err(|e| bad(e.to_string()))?
                }
                "bg_bins" => bg_bins = num(&k, &v, "a whole number of bins").map_err(bad)?,
                "bg_learn_rotations" => {
                    bg_learn_rotations = num(&k, &v, "a whole number of rotations").map_err(bad)?
                }
                "bg_absorb_s" => bg_absorb_s = num(&k, &v, "a number of seconds").map_err(bad)?,
                "bg_release_s" => bg_release_s = num(&k, &v, "a number of seconds").map_err(bad)?,
                "bg_margin_m" => bg_margin_m = num(&k, &v, "a number of metres").map_err(bad)?,
                "static_fraction" => {
                    static_fraction = num(&k, &v, "a fraction in (0, 1]").map_err(bad)?
                }
                "cluster_min_points" => {
                    cluster_min_points = num(&k, &v, "a whole number of points").map_err(bad)?
                }
                "cluster_link_per_m" => {
                    cluster_link_per_m = num(&k, &v, "a number of metres per metre").map_err(bad)?
                }
                "cluster_walk_max_mps" => {
                    cluster_walk_max_mps = num(&k, &v, "a speed in m/s").map_err(bad)?
                }
                "cluster_cycle_max_mps" => {
                    cluster_cycle_max_mps = num(&k, &v, "a speed in m/s").map_err(bad)?
                }
                "cluster_cycle_max_h_m" => {
                    cluster_cycle_max_h_m = num(&k, &v, "a height in m").map_err(bad)?
                }
                "shard" => shard = num(&k, &v, "an instance index (0, 1, ...)").map_err(bad)?,
                "static_still_s" => {
                    static_still_s = num(&k, &v, "a number of seconds").map_err(bad)?
                }
                "static_still_m" => {
                    static_still_m = num(&k, &v, "a number of metres").map_err(bad)?
                }
                "static_vru" => static_vru = Some(v),
                "cluster_move_m" => {
                    cluster_move_m = num(&k, &v, "a number of metres").map_err(bad)?
                }
                "parked_cars" => parked_cars = Some(v),
                "car_structure_top_m" => {
                    car_structure_top_m = num(&k, &v, "a number of metres").map_err(bad)?
                }
                "car_structure_width_m" => {
                    car_structure_width_m = num(&k, &v, "a number of metres").map_err(bad)?
                }
                "speed_classes" => speed_classes = Some(v),
                "cluster_confirms" => cluster_confirms = Some(v),
                "cluster_association" => cluster_association = Some(v),
                "track_min_hits" => {
                    track_min_hits = num(&k, &v, "a whole number of frames").map_err(bad)?
                }
                "track_max_misses" => {
                    track_max_misses = num(&k, &v, "a whole number of frames").map_err(bad)?
                }
                "track_high_score_car" => {
                    track_high_score_car = num(&k, &v, "a score").map_err(bad)?
                }
                "track_high_score_pedestrian" => {
                    track_high_score_pedestrian = num(&k, &v, "a score").map_err(bad)?
                }
                "track_high_score_cyclist" => {
                    track_high_score_cyclist = num(&k, &v, "a score").map_err(bad)?
                }
                "blind_coast_s" => {
                    blind_coast_s = num(&k, &v, "a number of seconds").map_err(bad)?
                }
                "static_hold_s" => {
                    static_hold_s = num(&k, &v, "a number of seconds").map_err(bad)?
                }
                other => {
                    return Err(bad(format!(
                        "unknown key {other:?} (expected type, pose, cut, calibration, cover, \
                         background, bg_bins, bg_learn_rotations, bg_absorb_s, bg_release_s, \
                         bg_margin_m, static_fraction, cluster_min_points, cluster_link_per_m, \
                         cluster_walk_max_mps, cluster_cycle_max_mps, cluster_cycle_max_h_m, \
                         static_still_s, static_still_m, static_vru, cluster_move_m, parked_cars, \
                         car_structure_top_m, car_structure_width_m, blind_coast_s, \
                         static_hold_s, speed_classes, cluster_confirms, cluster_association, \
                         track_min_hits, track_max_misses, track_high_score_car, \
                         track_high_score_pedestrian, track_high_score_cyclist, shard)"
                    )));
                }
            }
        }
        let sensor_type = sensor_type
            .ok_or_else(|| bad("type=hdl-32e|vlp-16|vlp-32c|hdl-64e is required".into()))?;
        SensorSpec {
            name: name.trim().to_string(),
            url,
            sensor_type,
            pose,
            cut_azimuth: cut,
            calibration,
            cover,
            background,
            bg_bins,
            bg_learn_rotations,
            bg_absorb_s,
            bg_release_s,
            bg_margin_m,
            static_fraction,
            cluster_min_points,
            cluster_link_per_m,
            cluster_walk_max_mps,
            cluster_cycle_max_mps,
            cluster_cycle_max_h_m,
            shard,
            static_still_s,
            static_still_m,
            static_vru,
            cluster_move_m,
            parked_cars,
            car_structure_top_m,
            car_structure_width_m,
            blind_coast_s,
            static_hold_s,
            speed_classes,
            cluster_confirms,
            cluster_association,
            track_min_hits,
            track_max_misses,
            track_high_score_car,
            track_high_score_pedestrian,
            track_high_score_cyclist,
        }
        .check(text)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn command_line_form_with_a_pose() {
        let s: SensorSpec = "pole-1=udp://0.0.0.0:2368,type=hdl-32e,pose=0,0,5,0,10,0,cut=90"
            .parse()
            .unwrap();
        assert_eq!(s.name, "pole-1");
        assert_eq!(s.url, "0.0.0.0:2368".parse().unwrap());
        assert_eq!(s.sensor_type, SensorType::Hdl32e);
        assert_eq!(s.cut_azimuth, 90.0);
        assert_eq!(s.pose, "0,0,5,0,10,0".parse::<Pose>().unwrap());
        let plain: SensorSpec = "a=127.0.0.1:2368,type=vlp-16".parse().unwrap();
        assert!(plain.pose.is_identity());
        assert_eq!(plain.cut_azimuth, 180.0);
        assert_eq!(plain.cover, Cover::Front);
        assert_eq!(plain.shard, None);
        let pinned: SensorSpec = "p=127.0.0.1:2368,type=vlp-16,shard=2".parse().unwrap();
        assert_eq!(pinned.shard, Some(2));
        let pole: SensorSpec = "p=127.0.0.1:2368,type=vlp-16,pose=0,0,5,0,0,0,cover=surround"
            .parse()
            .unwrap();
        assert_eq!(pole.cover, Cover::Surround);
        assert_eq!(pole.pose, "0,0,5,0,0,0".parse::<Pose>().unwrap());
    }

    #[test]
    fn bad_forms_say_what_is_wrong() {
        let err = |t: &str| t.parse::<SensorSpec>().unwrap_err().to_string();
        assert!(err("udp://0.0.0.0:2368").contains("NAME=udp"));
        assert!(err("a=udp://0.0.0.0:2368").contains("type="));
        assert!(err("a=tcp://0.0.0.0:2368,type=vlp-16").contains("only udp"));
        assert!(err("a=udp://nowhere,type=vlp-16").contains("udp://IP:PORT"));
        assert!(err("a=udp://0.0.0.0:1,type=vlp-99").contains("unknown Velodyne"));
        assert!(err("a=udp://0.0.0.0:1,type=vlp-16,speed=3").contains("unknown key"));
        assert!(err("a b=udp://0.0.0.0:1,type=vlp-16").contains("letters, digits"));
        assert!(err("a=udp://0.0.0.0:1,type=hdl-64e").contains("calibration"));
        assert!(err("a=udp://0.0.0.0:1,type=vlp-16,pose=1,2").contains("pose"));
        let e = err("a=udp://0.0.0.0:1,type=vlp-16,shard=-1");
        assert!(e.contains("shard \"-1\" is not an instance index"), "{e}");
        let e = err("a=udp://0.0.0.0:1,type=vlp-16,cover=back");
        assert!(
            e.contains("\"back\"") && e.contains("front or surround"),
            "{e}"
        );
    }
}
