//! The calibration frames of `cyolo quantize` (`--calib` folders → BEV tensors) and the
//! activations observed on them under ONNX Runtime.

use crate::cli::RuntimeArgs;
use anyhow::{Context, bail};
use complex_yolo::bev::{BevEncoder, BevTensor};
use complex_yolo::engine::OnnxModel;
use complex_yolo::kitti::Dataset;
use complex_yolo::model::{BevSpec, INPUT_NAME};
use complex_yolo::onnx::calibrate::{Method, Observer};
use complex_yolo::onnx::proto::ModelProto;
use ndarray::Array4;
use ort::session::Session;
use ort::value::TensorRef;
use prost::Message;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The calibration frames as `[1, 3, rows, cols]` BEV tensors, and where they came from.
pub struct Frames {
    /// One tensor a frame.
    pub frames: Vec<Array4<f32>>,
    /// e.g. `training 12 (kitti-real-train.txt) + synth 32 of 1600 (train)`.
    pub description: String,
}

/// One `--calib` entry: `DIR[,split=SPLIT][,frames=N]`.
#[derive(Debug, PartialEq)]
struct Source {
    dir: PathBuf,
    split: Option<String>,
    frames: Option<usize>,
}

fn parse_source(s: &str) -> anyhow::Result<Source> {
    let mut parts = s.split(',');
    let dir = parts
        .next()
        .filter(|d| !d.is_empty())
        .with_context(|| format!("--calib {s:?}: give DIR[,split=SPLIT][,frames=N]"))?;
    let mut src = Source {
        dir: dir.into(),
        split: None,
        frames: None,
    };
    for p in parts {
        match p.split_once('=') {
            Some(("split", v)) if !v.is_empty() => src.split = Some(v.into()),
            Some(("frames", v)) => {
                src.frames = Some(
                    v.parse()
                        .with_context(|| format!("--calib {s:?}: frames={v}"))?,
                )
            }
            _ => bail!("--calib {s:?}: unknown part {p:?} (expected split=SPLIT or frames=N)"),
        }
    }
    Ok(src)
}

/// `n` of `ids` evenly spaced (all of them when `n` is 0 or at least their number).
fn evenly<T: Clone>(ids: &[T], n: usize) -> Vec<T> {
    if n == 0 || n >= ids.len() {
        return ids.to_vec();
    }
    (0..n).map(|i| ids[i * ids.len() / n].clone()).collect()
}

/// Reads the frames of every `--calib` entry and encodes them on `spec`'s grid.
pub fn load_frames(
    sources: &[String],
    default_frames: usize,
    spec: &BevSpec,
) -> anyhow::Result<Frames> {
    let mut encoder = BevEncoder::new(spec);
    let mut tensor = BevTensor::new(spec, 1);
    let mut frames = Vec::new();
    let mut parts = Vec::new();
    for s in sources {
        let src = parse_source(s)?;
        let ds = Dataset::open(&src.dir, src.split.as_deref())
            .with_context(|| format!("opening calibration data {}", src.dir.display()))?;
        if src
            .split
            .as_deref()
            .is_some_and(|s| s.contains("val") || s.contains("test"))
        {
            eprintln!(
                "warning: --calib {s}: a validation or test split calibrates the model on the \
                 frames it will be measured on"
            );
        }
        let ids = evenly(&ds.ids, src.frames.unwrap_or(default_frames));
        for id in &ids {
            let path = ds.velodyne_path(id);
            let points = complex_yolo::pointcloud::read_bin(&path)
                .with_context(|| format!("calibration frame {}", path.display()))?;
            encoder.encode(&points, &mut tensor);
            frames.push(tensor.view().to_owned());
        }
        let name = ds.root.file_name().map_or_else(
            || ds.root.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        let split = src.split.as_deref().map(|s| {
            Path::new(s)
                .file_name()
                .map_or(s.to_string(), |f| f.to_string_lossy().into_owned())
        });
        parts.push(format!(
            "{name} {}{}{}",
            ids.len(),
            if ids.len() < ds.ids.len() {
                format!(" of {}", ds.ids.len())
            } else {
                String::new()
            },
            split.map(|s| format!(" ({s})")).unwrap_or_default()
        ));
    }
    if frames.is_empty() {
        bail!(
            "the calibration set is empty: no frames in {}",
            sources.join(", ")
        );
    }
    Ok(Frames {
        frames,
        description: parts.join(" + "),
    })
}

/// A CPU session of `model`'s bytes with the engine's settings of `runtime`
/// ([`complex_yolo::engine::session_builder`]: intra-op threads, spinning), `Mish`
/// retargeted at the fast form as the engine runs it; profiled into `profile` if given.
pub fn session(
    model: &ModelProto,
    runtime: &RuntimeArgs,
    profile: Option<&Path>,
) -> anyhow::Result<Session> {
    let mut model = model.clone();
    complex_yolo::onnx::functions::retarget_mish(&mut model);
    let env = complex_yolo::engine::environment()?;
    let err = |e: ort::Error| anyhow::anyhow!("ONNX Runtime: {e}");
    let mut builder = complex_yolo::engine::session_builder(env, &runtime.config()).map_err(err)?;
    if let Some(p) = profile {
        builder = builder
            .with_profiling(p)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    builder
        .commit_from_memory(&model.encode_to_vec())
        .map_err(err)
}

/// Runs `model` with `tensors` as extra outputs on every frame and observes each.
pub fn observe(
    model: &ModelProto,
    tensors: &[String],
    frames: &[Array4<f32>],
    runtime: &RuntimeArgs,
) -> anyhow::Result<HashMap<String, Observer>> {
    let probe = complex_yolo::onnx::quantize::with_outputs(model, tensors);
    let mut session = session(&probe, runtime, None).context("the calibration session")?;
    let mut observers: HashMap<String, Observer> = tensors
        .iter()
        .map(|t| (t.clone(), Observer::default()))
        .collect();
    for frame in frames {
        let input = TensorRef::from_array_view(frame.view()).map_err(|e| anyhow::anyhow!("{e}"))?;
        let outputs = session
            .run(ort::inputs![INPUT_NAME => input])
            .map_err(|e| anyhow::anyhow!("calibration inference: {e}"))?;
        for (name, obs) in observers.iter_mut() {
            let value = outputs
                .get(name)
                .with_context(|| format!("calibration output `{name}` missing"))?;
            let (_, data) = value
                .try_extract_tensor::<f32>()
                .map_err(|e| anyhow::anyhow!("calibration output `{name}`: {e}"))?;
            obs.observe(data);
        }
    }
    Ok(observers)
}

/// Each tensor's range under `method`.
pub fn ranges(
    observed: &HashMap<String, Observer>,
    method: Method,
) -> anyhow::Result<HashMap<String, (f32, f32)>> {
    observed
        .iter()
        .map(|(name, o)| {
            let r = o.range(method).with_context(|| {
                format!("tensor `{name}` took no finite value on the calibration frames")
            })?;
            Ok((name.clone(), r))
        })
        .collect()
}

/// Per head of the two models on `frame`: (output, max |Δ|, mean |Δ|, fp32 max − min).
pub fn compare(
    fp32: &Path,
    int8: &Path,
    frame: &Array4<f32>,
    runtime: &RuntimeArgs,
) -> anyhow::Result<Vec<(String, f32, f32, f32)>> {
    let config = runtime.config();
    let a = OnnxModel::load(fp32, &config)?;
    let b = OnnxModel::load(int8, &config)?;
    let (ha, hb) = (a.run(frame.view())?, b.run(frame.view())?);
    Ok(a.meta()
        .heads
        .iter()
        .zip(ha.iter().zip(&hb))
        .map(|(h, (x, y))| {
            let d: Vec<f32> = x.iter().zip(y.iter()).map(|(p, q)| (p - q).abs()).collect();
            let max = d.iter().fold(0.0f32, |m, v| m.max(*v));
            let mean = d.iter().sum::<f32>() / d.len().max(1) as f32;
            let (lo, hi) = x
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), v| {
                    (l.min(*v), h.max(*v))
                });
            (h.output.clone(), max, mean, hi - lo)
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calib_entries_parse_or_say_what_is_wrong() {
        assert_eq!(
            parse_source("data/synth,split=train,frames=8").unwrap(),
            Source {
                dir: "data/synth".into(),
                split: Some("train".into()),
                frames: Some(8)
            }
        );
        assert_eq!(parse_source("d").unwrap().split, None);
        assert!(parse_source("").is_err());
        assert!(parse_source("d,frames=x").is_err());
        assert!(
            parse_source("d,colour=red")
                .unwrap_err()
                .to_string()
                .contains("colour")
        );
        assert_eq!(evenly(&[0, 1, 2, 3, 4, 5, 6, 7], 4), vec![0, 2, 4, 6]);
        assert_eq!(evenly(&[0, 1], 0), vec![0, 1]);
    }
}
