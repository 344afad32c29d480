//! Where a training source's frames live on disk, whichever KITTI layout holds them:
//!
//! - the object layout ([`kitti::Dataset`]): `velodyne/NNNNNN.bin`, `label_2/NNNNNN.txt`,
//!   `calib/NNNNNN.txt`, one file of each a frame; a frame's id is its file stem;
//! - the tracking layout ([`kitti::TrackingDataset`], the official one and what `cyolo
//!   synth --sequence` writes): `velodyne/SSSS/FFFFFF.bin`, `label_02/SSSS.txt` and
//!   `calib/SSSS.txt` a sequence; a frame's id is `SSSS/FFFFFF`. Each sequence's labels
//!   and calibration are read once, when the source opens, so a bad file is refused
//!   before training starts.
//!
//! A split names frames (object layout: ids) or, for the tracking layout, whole
//! sequences (`0003`) and single frames (`0003/000012`), one a line, in a file given by
//! path or as `ImageSets/<name>.txt` beside the data, as [`kitti::Dataset::open`] reads
//! it. The levelling pose of a pole-mounted frame ([`crate::synth::Levelling`]) is keyed
//! by the frame number in the object layout and by the sequence number in the tracking
//! layout ([`Frames::level_key`]).

use std::collections::hash_map::Entry;
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use crate::kitti::{self, Calib, KittiError, Label, TrackingDataset};

/// A source's frames, in either layout (see the [module docs](self)).
#[derive(Debug)]
pub enum Frames {
    /// One file of each kind a frame.
    Object(kitti::Dataset),
    /// Sequences: one label and one calibration file each.
    Tracking(Sequences),
}

/// The frames of a tracking-layout folder, with every sequence's labels and calibration.
#[derive(Debug)]
pub struct Sequences {
    data: TrackingDataset,
    ids: Vec<String>,
    frames: Vec<SeqFrame>,
    seqs: Vec<Sequence>,
}

#[derive(Debug)]
struct SeqFrame {
    seq: usize,
    number: usize,
    bin: PathBuf,
}

#[derive(Debug)]
struct Sequence {
    name: String,
    calib: Calib,
    labels: HashMap<usize, Vec<Label>>,
}

impl Frames {
    /// Opens `root` (or its `training/`): the tracking layout where `velodyne/` and
    /// `label_02/` are, else the object layout; `split` as in the [module docs](self).
    pub fn open(root: &Path, split: Option<&str>) -> Result<Frames, KittiError> {
        match TrackingDataset::open(root) {
            Ok(data) => Sequences::open(data, split).map(Frames::Tracking),
            Err(_) => kitti::Dataset::open(root, split).map(Frames::Object),
        }
    }

    /// The folder holding `velodyne/`.
    pub fn root(&self) -> &Path {
        match self {
            Frames::Object(d) => &d.root,
            Frames::Tracking(s) => s.data.root(),
        }
    }

    /// Frame ids in split order.
    pub fn ids(&self) -> &[String] {
        match self {
            Frames::Object(d) => &d.ids,
            Frames::Tracking(s) => &s.ids,
        }
    }

    /// The point file of frame `index`.
    pub fn velodyne_path(&self, index: usize) -> PathBuf {
        match self {
            Frames::Object(d) => d.velodyne_path(&d.ids[index]),
            Frames::Tracking(s) => s.frames[index].bin.clone(),
        }
    }

    /// The label file frame `index`'s labels come from.
    pub fn label_path(&self, index: usize) -> PathBuf {
        match self {
            Frames::Object(d) => d.label_path(&d.ids[index]),
            Frames::Tracking(s) => s.data.label_path(&s.seqs[s.frames[index].seq].name),
        }
    }

    /// The calibration file of frame `index`.
    pub fn calib_path(&self, index: usize) -> PathBuf {
        match self {
            Frames::Object(d) => d.calib_path(&d.ids[index]),
            Frames::Tracking(s) => s.data.calib_path(&s.seqs[s.frames[index].seq].name),
        }
    }

    /// The labels of frame `index` (camera frame, as KITTI writes them).
    pub fn labels(&self, index: usize) -> Result<Vec<Label>, KittiError> {
        match self {
            Frames::Object(d) => d.labels(&d.ids[index]),
            Frames::Tracking(s) => {
                let f = &s.frames[index];
                Ok(s.seqs[f.seq]
                    .labels
                    .get(&f.number)
                    .cloned()
                    .unwrap_or_default())
            }
        }
    }

    /// The calibration of frame `index`.
    pub fn calib(&self, index: usize) -> Result<Calib, KittiError> {
        match self {
            Frames::Object(d) => d.calib(&d.ids[index]),
            Frames::Tracking(s) => Ok(s.seqs[s.frames[index].seq].calib.clone()),
        }
    }

    /// The camera image size of frame `index` from its PNG header.
    pub fn image_size(&self, index: usize) -> Result<(u32, u32), KittiError> {
        match self {
            Frames::Object(d) => d.image_size(&d.ids[index]),
            Frames::Tracking(s) => {
                let f = &s.frames[index];
                s.data.image_size(&s.seqs[f.seq].name, f.number)
            }
        }
    }

    /// The id frame `index`'s levelling pose is stored under: the frame's id (object
    /// layout), its sequence's number (tracking layout).
    pub fn level_key(&self, index: usize) -> &str {
        match self {
            Frames::Object(d) => &d.ids[index],
            Frames::Tracking(s) => &s.seqs[s.frames[index].seq].name,
        }
    }
}

impl Sequences {
    fn open(data: TrackingDataset, split: Option<&str>) -> Result<Sequences, KittiError> {
        let all = data.sequences()?;
        // (sequence, frame number or every frame) in split order.
        let wanted: Vec<(String, Option<usize>)> = match split {
            None => all.iter().map(|s| (s.clone(), None)).collect(),
            Some(split) => kitti::split_lines(data.root(), split)?
                .into_iter()
                .map(|entry| parse_entry(split, &entry, &all))
                .collect::<Result<_, _>>()?,
        };
        let mut seqs: Vec<Sequence> = Vec::new();
        // Per sequence: its index in `seqs` and its frames on disk, listed once.
        let mut known: HashMap<String, (usize, Vec<(usize, PathBuf)>)> = HashMap::new();
        let mut frames = Vec::new();
        let mut ids = Vec::new();
        let mut seen = HashSet::new();
        for (name, only) in wanted {
            if let Entry::Vacant(slot) = known.entry(name.clone()) {
                seqs.push(Sequence::open(&data, &name)?);
                slot.insert((seqs.len() - 1, data.frames(&name)?));
            }
            let (seq, on_disk) = &known[&name];
            let seq = *seq;
            let picked: Vec<(usize, PathBuf)> = match only {
                None => on_disk.clone(),
                Some(n) => match on_disk.iter().find(|(k, _)| *k == n) {
                    Some(f) => vec![f.clone()],
                    None => {
                        return Err(KittiError::SplitEntry {
                            split: split.unwrap_or_default().to_string(),
                            entry: format!("{name}/{n:06}"),
                            reason: "no such frame under velodyne/",
                        });
                    }
                },
            };
            for (number, bin) in picked {
                let id = format!("{name}/{number:06}");
                if !seen.insert(id.clone()) {
                    continue;
                }
                ids.push(id);
                frames.push(SeqFrame { seq, number, bin });
            }
        }
        Ok(Sequences {
            data,
            ids,
            frames,
            seqs,
        })
    }
}

impl Sequence {
    fn open(data: &TrackingDataset, name: &str) -> Result<Sequence, KittiError> {
        // A sequence needs its calibration to place its labels: a missing file is an error.
        let calib = kitti::load_tracking_calib(&data.calib_path(name))?;
        let mut labels: HashMap<usize, Vec<Label>> = HashMap::new();
        for l in data.labels(name)? {
            labels.entry(l.frame).or_default().push(l.label);
        }
        Ok(Sequence {
            name: name.to_string(),
            calib,
            labels,
        })
    }
}

/// `SSSS` or `SSSS/FFFFFF` → (sequence, frame), the sequence one of `known`.
fn parse_entry(
    split: &str,
    entry: &str,
    known: &[String],
) -> Result<(String, Option<usize>), KittiError> {
    let bad = |reason| KittiError::SplitEntry {
        split: split.to_string(),
        entry: entry.to_string(),
        reason,
    };
    let (seq, frame) = match entry.split_once('/') {
        Some((s, f)) => (s, Some(f)),
        None => (entry, None),
    };
    if !known.iter().any(|k| k == seq) {
        return Err(bad("no such sequence under velodyne/"));
    }
    let frame = match frame {
        None => None,
        Some(f) => Some(
            f.parse::<usize>()
                .map_err(|_| bad("expected SSSS or SSSS/FFFFFF"))?,
        ),
    };
    Ok((seq.to_string(), frame))
}
