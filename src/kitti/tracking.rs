//! The KITTI tracking format: label files with frame and track id, the tracking
//! calibration file, and the dataset layout.
//!
//! The layout (the official one, and what `cyolo synth --sequence` writes), under a
//! folder or its `training/`:
//!
//! - `velodyne/SSSS/FFFFFF.bin`: the frames of sequence `SSSS`;
//! - `label_02/SSSS.txt`: one object a line, `frame track_id type truncated occluded
//!   alpha x1 y1 x2 y2 h w l x y z rotation_y` (plus a score in result files); track
//!   id −1 for `DontCare`; `type` one of Car, Van, Truck, Pedestrian, Person_sitting,
//!   Person (KITTI tracking's name for a sitting person), Cyclist, Tram, Misc,
//!   DontCare; `truncated` the benchmark's integer level 0, 1, 2;
//! - `calib/SSSS.txt`: `P0` … `P3`, `R_rect`, `Tr_velo_cam`, `Tr_imu_velo`, each key
//!   followed by its numbers with or without a colon (the official files write
//!   `R_rect 9.999e-01 …`; the object benchmark's key names are accepted too).
//!
//! A `DontCare` line of the official files has no 3D box (`h w l` −1000, location
//! `−10 −1 −1`); the simulator's keep theirs ([`Label::has_box`]).

use super::{Calib, KittiError, Label, OCCLUSION_UNSET};
use std::path::{Path, PathBuf};

/// One line of a KITTI tracking label file (`label_02/SSSS.txt`): the frame, the track
/// id (−1 for `DontCare`) and the object's 15 KITTI fields (plus a score in result
/// files).
#[derive(Debug, Clone, PartialEq)]
pub struct TrackingLabel {
    /// Frame index within the sequence.
    pub frame: usize,
    /// Track id, −1 for `DontCare`.
    pub track_id: i64,
    /// The object (`truncated` holds the integer truncation level).
    pub label: Label,
}

/// Splits off the first whitespace-separated token.
fn token(s: &str) -> (&str, &str) {
    let s = s.trim_start();
    let end = s.find(char::is_whitespace).unwrap_or(s.len());
    (&s[..end], &s[end..])
}

impl TrackingLabel {
    /// The devkit's line format: integers for frame, track id, truncated (when whole)
    /// and occluded, six decimals elsewhere. No trailing newline.
    pub fn to_line(&self) -> String {
        let l = &self.label;
        let occ = if l.occluded == OCCLUSION_UNSET {
            -1
        } else {
            i32::from(l.occluded)
        };
        let trunc = if l.truncated.fract() == 0.0 {
            format!("{}", l.truncated as i32)
        } else {
            format!("{:.2}", l.truncated)
        };
        let [bl, bt, br, bb] = l.bbox;
        let [x, y, z] = l.location;
        let mut s = format!(
            "{} {} {} {trunc} {occ} {:.6} {bl:.6} {bt:.6} {br:.6} {bb:.6} {:.6} {:.6} {:.6} {x:.6} {y:.6} {z:.6} {:.6}",
            self.frame, self.track_id, l.kind, l.alpha, l.h, l.w, l.l, l.rotation_y
        );
        if let Some(score) = l.score {
            s.push_str(&format!(" {score:.6}"));
        }
        s
    }

    /// Parses one line (`frame track_id` and 15 or 16 KITTI fields), reporting errors
    /// at line number `line_no`.
    ///
    /// # Errors
    ///
    /// [`KittiError::Label`] naming the bad field.
    pub fn parse_line(line: &str, line_no: usize) -> Result<TrackingLabel, KittiError> {
        let err = |field: &'static str, reason: String| KittiError::Label {
            line: line_no,
            field,
            reason,
        };
        let (f, rest) = token(line);
        let frame = f
            .parse::<usize>()
            .map_err(|_| err("frame", format!("{f:?} is not a frame number")))?;
        let (id, rest) = token(rest);
        let track_id = id
            .parse::<i64>()
            .map_err(|_| err("track_id", format!("{id:?} is not an integer")))?;
        let label = Label::parse_line_at(rest, line_no)?;
        Ok(TrackingLabel {
            frame,
            track_id,
            label,
        })
    }
}

/// Parses a tracking label file's text; blank lines are skipped (and still counted
/// for the line numbers in errors).
///
/// # Errors
///
/// The first bad line's [`KittiError::Label`].
pub fn parse_tracking_labels(text: &str) -> Result<Vec<TrackingLabel>, KittiError> {
    super::label::parse_lines(text, TrackingLabel::parse_line)
}

/// Reads and parses a tracking label file.
///
/// # Errors
///
/// [`KittiError::Io`], or the first bad line's error with the file's name.
pub fn load_tracking_labels(path: &Path) -> Result<Vec<TrackingLabel>, KittiError> {
    let text = super::read_text(path)?;
    parse_tracking_labels(&text).map_err(|e| e.in_file(path))
}

/// Parses a KITTI tracking calib file (`calib/SSSS.txt`): keys with or without a
/// colon, `R_rect` / `Tr_velo_cam` or the object benchmark's `R0_rect` /
/// `Tr_velo_to_cam`; the rest as [`Calib::parse`].
///
/// # Errors
///
/// [`KittiError::Calib`] for a bad line, [`KittiError::CalibMissing`] for a missing
/// matrix.
pub fn parse_tracking_calib(text: &str) -> Result<Calib, KittiError> {
    Calib::parse_keyed(text, true)
}

/// Reads and parses a tracking calib file (see [`parse_tracking_calib`]).
///
/// # Errors
///
/// As [`parse_tracking_calib`], with the file's name, or [`KittiError::Io`].
pub fn load_tracking_calib(path: &Path) -> Result<Calib, KittiError> {
    let text = super::read_text(path)?;
    parse_tracking_calib(&text).map_err(|e| e.in_file(path))
}

/// A calibration as a tracking calib file: [`Calib::to_kitti_string`] with the
/// tracking files' key names (`R_rect`, `Tr_velo_cam`, `Tr_imu_velo`), colons kept
/// (what `cyolo synth --sequence` writes; [`parse_tracking_calib`] and
/// [`Calib::parse`] both read it).
pub fn tracking_calib_text(calib: &Calib) -> String {
    calib
        .to_kitti_string()
        .replace("R0_rect:", "R_rect:")
        .replace("Tr_velo_to_cam:", "Tr_velo_cam:")
        .replace("Tr_imu_to_velo:", "Tr_imu_velo:")
}

/// KITTI tracking's folder name of sequence `index` (`0003`).
pub fn sequence_id(index: usize) -> String {
    format!("{index:04}")
}

/// A KITTI tracking-layout folder: the one holding `velodyne/`, `label_02/` and
/// `calib/` (see the module docs).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TrackingDataset {
    root: PathBuf,
}

impl TrackingDataset {
    /// The layout rooted at `root` (for writing: nothing is checked).
    pub fn at(root: impl Into<PathBuf>) -> TrackingDataset {
        TrackingDataset { root: root.into() }
    }

    /// Opens `data/training` or else `data`, whichever holds `velodyne/` and
    /// `label_02/`.
    ///
    /// # Errors
    ///
    /// [`KittiError::NoTrackingLayout`] when neither does.
    pub fn open(data: &Path) -> Result<TrackingDataset, KittiError> {
        [data.join("training"), data.to_path_buf()]
            .into_iter()
            .find(|r| r.join("velodyne").is_dir() && r.join("label_02").is_dir())
            .map(TrackingDataset::at)
            .ok_or_else(|| KittiError::NoTrackingLayout(data.to_path_buf()))
    }

    /// The folder holding `velodyne/`, `label_02/` and `calib/`.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `velodyne/SSSS/` of sequence `seq`.
    pub fn velodyne_dir(&self, seq: &str) -> PathBuf {
        self.root.join("velodyne").join(seq)
    }

    /// `label_02/SSSS.txt` of sequence `seq`.
    pub fn label_path(&self, seq: &str) -> PathBuf {
        self.root.join("label_02").join(format!("{seq}.txt"))
    }

    /// `calib/SSSS.txt` of sequence `seq`.
    pub fn calib_path(&self, seq: &str) -> PathBuf {
        self.root.join("calib").join(format!("{seq}.txt"))
    }

    /// `image_02/SSSS/FFFFFF.png` of frame `frame` of sequence `seq`.
    pub fn image_path(&self, seq: &str, frame: usize) -> PathBuf {
        self.root
            .join("image_02")
            .join(seq)
            .join(format!("{frame:06}.png"))
    }

    /// The image size `(width, height)` of sequence `seq` from the PNG header of the
    /// frame `frame`.
    ///
    /// # Errors
    ///
    /// As [`super::png_size`] (no such image, not a PNG).
    pub fn image_size(&self, seq: &str, frame: usize) -> Result<(u32, u32), KittiError> {
        super::png_size(&self.image_path(seq, frame))
    }

    /// The sequence folders under `velodyne/`, sorted.
    ///
    /// # Errors
    ///
    /// [`KittiError::Io`] when `velodyne/` cannot be read.
    pub fn sequences(&self) -> Result<Vec<String>, KittiError> {
        let dir = self.root.join("velodyne");
        let io = |source| KittiError::Io {
            path: dir.clone(),
            source,
        };
        let mut ids = Vec::new();
        for e in std::fs::read_dir(&dir).map_err(io)? {
            let e = e.map_err(io)?;
            if e.path().is_dir()
                && let Some(name) = e.file_name().to_str()
            {
                ids.push(name.to_string());
            }
        }
        ids.sort();
        Ok(ids)
    }

    /// The frames of sequence `seq` as (frame number, `.bin` file), by number.
    ///
    /// # Errors
    ///
    /// [`KittiError::Io`] when its folder cannot be read.
    pub fn frames(&self, seq: &str) -> Result<Vec<(usize, PathBuf)>, KittiError> {
        let dir = self.velodyne_dir(seq);
        let io = |source| KittiError::Io {
            path: dir.clone(),
            source,
        };
        let mut out = Vec::new();
        for e in std::fs::read_dir(&dir).map_err(io)? {
            let path = e.map_err(io)?.path();
            if path.extension().is_some_and(|x| x == "bin")
                && let Some(n) = path
                    .file_stem()
                    .and_then(|s| s.to_str())
                    .and_then(|s| s.parse::<usize>().ok())
            {
                out.push((n, path));
            }
        }
        out.sort();
        Ok(out)
    }

    /// The label lines of sequence `seq`.
    ///
    /// # Errors
    ///
    /// As [`load_tracking_labels`].
    pub fn labels(&self, seq: &str) -> Result<Vec<TrackingLabel>, KittiError> {
        load_tracking_labels(&self.label_path(seq))
    }

    /// The calibration of sequence `seq`, `None` when it has no calib file.
    ///
    /// # Errors
    ///
    /// As [`load_tracking_calib`].
    pub fn calib(&self, seq: &str) -> Result<Option<Calib>, KittiError> {
        let path = self.calib_path(seq);
        if path.is_file() {
            load_tracking_calib(&path).map(Some)
        } else {
            Ok(None)
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::kitti::{class_map, label_to_box};

    /// A calib file as the official KITTI tracking files write it (values of a
    /// typical tracking calibration, rounded): the projections with colons, the rest
    /// without.
    pub(crate) const CALIB: &str = "\
P0: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 0.000000000000e+00 0.000000000000e+00 7.215377000000e+02 1.728540000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00
P1: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 -3.875744000000e+02 0.000000000000e+00 7.215377000000e+02 1.728540000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00
P2: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 4.485728000000e+01 0.000000000000e+00 7.215377000000e+02 1.728540000000e+02 2.163791000000e-01 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 2.745884000000e-03
P3: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 -3.395242000000e+02 0.000000000000e+00 7.215377000000e+02 1.728540000000e+02 2.199936000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 2.729905000000e-03
R_rect 9.999239000000e-01 9.837760000000e-03 -7.445048000000e-03 -9.869795000000e-03 9.999421000000e-01 -4.278459000000e-03 7.402527000000e-03 4.351614000000e-03 9.999631000000e-01
Tr_velo_cam 7.533745000000e-03 -9.999714000000e-01 -6.166020000000e-04 -4.069766000000e-03 1.480249000000e-02 7.280733000000e-04 -9.998902000000e-01 -7.631618000000e-02 9.998621000000e-01 7.523790000000e-03 1.480755000000e-02 -2.717806000000e-01
Tr_imu_velo 9.999976000000e-01 7.553071000000e-04 -2.035826000000e-03 -8.086759000000e-01 -7.854027000000e-04 9.998898000000e-01 -1.482298000000e-02 3.195559000000e-01 2.024406000000e-03 1.482454000000e-02 9.998881000000e-01 -7.997231000000e-01
";

    /// Label lines in the official layout: every type, DontCare with track id −1 and
    /// no 3D box, `Person` (tracking's sitting person).
    pub(crate) const LABELS: &str = "\
0 -1 DontCare -1 -1 -10.000000 219.310000 188.490000 245.500000 218.560000 -1000.000000 -1000.000000 -1000.000000 -10.000000 -1.000000 -1.000000 -1.000000
0 0 Van 0 0 -1.793451 296.744956 161.752147 455.226042 292.372804 2.000000 1.823255 4.433886 -4.552284 1.858523 13.410495 -2.115488
0 1 Cyclist 0 0 -1.936993 737.619499 161.531951 931.112229 374.000000 1.739063 0.824591 1.785241 1.640400 1.675660 5.776261 -1.675458
0 2 Pedestrian 0 0 -2.523309 1106.137292 166.576807 1204.470628 323.876144 1.714062 0.767881 0.972283 6.301919 1.652419 8.455685 -1.900245
1 0 Van 0 0 -1.796862 294.898777 156.024256 452.199718 284.621269 2.000000 1.823255 4.433886 -4.650955 1.766774 13.581085 -2.121565
1 3 Car 1 1 -1.5 100 150 300 250 1.5 1.6 3.9 -8.0 1.7 20.0 -1.6
1 4 Truck 2 2 0.1 600 120 700 200 3.2 2.5 9.0 2.0 1.6 40.0 0.1
1 5 Person_sitting 0 3 0.2 800 180 820 220 1.2 0.6 0.8 3.0 1.6 12.0 0.2
1 6 Person 0 0 0.2 830 180 850 220 1.2 0.6 0.8 3.5 1.6 12.0 0.2
1 7 Tram 0 0 0.3 400 100 600 250 3.4 2.6 16.0 -2.0 1.6 30.0 0.3
1 8 Misc 0 0 0.4 900 190 930 230 1.0 1.0 1.0 5.0 1.6 15.0 0.4
";

    #[test]
    fn reads_the_official_calib_layout() {
        let c = parse_tracking_calib(CALIB).unwrap();
        assert_eq!(c.p2[0][3], 4.485728e+01);
        assert_eq!(c.r0_rect[0][1], 9.837760e-03);
        assert_eq!(c.tr_velo_to_cam[2][3], -2.717806e-01);
        // The same with a colon after every key.
        let colons: String = CALIB
            .lines()
            .map(|l| match l.split_once(' ') {
                Some((k, rest)) if !k.ends_with(':') => format!("{k}: {rest}\n"),
                _ => format!("{l}\n"),
            })
            .collect();
        assert_eq!(parse_tracking_calib(&colons).unwrap(), c);
        // The object benchmark's parser wants its colons.
        assert!(Calib::parse(CALIB).is_err());
        // Bad values are still errors, named by line and key.
        let bad = CALIB.replace("R_rect 9.999239000000e-01", "R_rect x");
        let err = parse_tracking_calib(&bad).unwrap_err().to_string();
        assert!(err.contains("line 5") && err.contains("R_rect"), "{err}");
        let err = parse_tracking_calib("P2: 1 2 3 4 5 6 7 8 9 10 11 12\n").unwrap_err();
        assert!(err.to_string().contains("R0_rect"), "{err}");
    }

    #[test]
    fn what_the_writer_writes_reads_back() {
        let typical = Calib::typical();
        let text = tracking_calib_text(&typical);
        assert!(
            text.lines().any(|l| l.starts_with("Tr_velo_cam: ")),
            "{text}"
        );
        assert_eq!(parse_tracking_calib(&text).unwrap(), typical);
        assert_eq!(Calib::parse(&text).unwrap(), typical);
    }

    #[test]
    fn reads_the_official_label_layout() {
        let labels = parse_tracking_labels(LABELS).unwrap();
        assert_eq!(labels.len(), 11);
        let dc = &labels[0];
        assert_eq!(
            (dc.frame, dc.track_id, dc.label.kind.as_str()),
            (0, -1, "DontCare")
        );
        assert!(!dc.label.has_box());
        assert!(
            labels[1..]
                .iter()
                .all(|l| l.label.has_box() && l.track_id >= 0)
        );
        let kinds: Vec<&str> = labels.iter().map(|l| l.label.kind.as_str()).collect();
        assert_eq!(
            kinds,
            [
                "DontCare",
                "Van",
                "Cyclist",
                "Pedestrian",
                "Van",
                "Car",
                "Truck",
                "Person_sitting",
                "Person",
                "Tram",
                "Misc"
            ]
        );
        let mapped: Vec<Option<&str>> = kinds.iter().map(|k| class_map(k)).collect();
        assert_eq!(
            mapped,
            [
                None,
                Some("Car"),
                Some("Cyclist"),
                Some("Pedestrian"),
                Some("Car"),
                Some("Car"),
                None,
                Some("Pedestrian"),
                Some("Pedestrian"),
                None,
                None
            ]
        );
        let car = &labels[5];
        assert_eq!((car.label.truncated, car.label.occluded), (1.0, 1));
        assert_eq!(labels[7].label.occluded, 3);
        // The van 13.4 m ahead in the camera frame is ~13.7 m ahead of the LiDAR.
        let calib = parse_tracking_calib(CALIB).unwrap();
        let b = label_to_box(&labels[1].label, &calib);
        assert!(
            (b.x - 13.7).abs() < 0.3 && (b.y - 4.55).abs() < 0.3,
            "{b:?}"
        );
        // The lines read back as written (six decimals).
        let text: String = labels.iter().map(|l| l.to_line() + "\n").collect();
        assert_eq!(parse_tracking_labels(&text).unwrap(), labels);
    }

    #[test]
    fn opens_the_layout_from_disk() {
        let dir = tempfile::tempdir().unwrap();
        assert!(matches!(
            TrackingDataset::open(dir.path()),
            Err(KittiError::NoTrackingLayout(_))
        ));
        let t = dir.path().join("training");
        for d in ["velodyne/0001", "velodyne/0000", "label_02", "calib"] {
            std::fs::create_dir_all(t.join(d)).unwrap();
        }
        std::fs::write(t.join("velodyne/0000/000010.bin"), b"").unwrap();
        std::fs::write(t.join("velodyne/0000/000002.bin"), b"").unwrap();
        std::fs::write(t.join("label_02/0000.txt"), LABELS).unwrap();
        std::fs::write(t.join("calib/0000.txt"), CALIB).unwrap();
        let data = TrackingDataset::open(dir.path()).unwrap();
        assert_eq!(data.root(), t);
        assert_eq!(TrackingDataset::open(&t).unwrap(), data);
        assert_eq!(data.sequences().unwrap(), ["0000", "0001"]);
        let frames = data.frames("0000").unwrap();
        assert_eq!(frames.iter().map(|f| f.0).collect::<Vec<_>>(), [2, 10]);
        assert_eq!(data.labels("0000").unwrap().len(), 11);
        assert!(data.calib("0000").unwrap().is_some());
        assert_eq!(data.calib("0001").unwrap(), None);
        let err = data.labels("0001").unwrap_err();
        assert!(matches!(err, KittiError::Io { .. }), "{err}");
        std::fs::write(t.join("label_02/0001.txt"), "0 x Car").unwrap();
        let err = data.labels("0001").unwrap_err().to_string();
        assert!(
            err.contains("0001.txt") && err.contains("track_id"),
            "{err}"
        );
    }
}
