//! `cyolo quantize --profile DIR`: both models under ONNX Runtime's profiler (a session
//! option; the session writes Chrome-trace JSON, one event per kernel run with the
//! kernel's operator after ONNX Runtime's fusions, its provider and output types), so the
//! report says which operators became integer kernels (8-bit outputs) and which stayed
//! float.

use super::calib::session;
use crate::cli::RuntimeArgs;
use anyhow::Context;
use complex_yolo::model::INPUT_NAME;
use ndarray::Array4;
use ort::value::TensorRef;
use std::collections::BTreeMap;
use std::path::Path;

/// How a kernel computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Kind {
    /// 8-bit outputs (QLinearConv, QLinearAdd, int8 MaxPool, …).
    Integer,
    /// QuantizeLinear / DequantizeLinear between the two.
    Convert,
    /// Float outputs.
    Float,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Integer => "integer",
            Kind::Convert => "convert",
            Kind::Float => "float",
        }
    }
}

/// Per operator: kind, distinct nodes, total microseconds.
type Table = BTreeMap<(Kind, String), (std::collections::BTreeSet<String>, f64)>;

/// Reads a profile's kernel events into a [`Table`].
fn read_profile(path: &Path) -> anyhow::Result<Table> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let events: Vec<serde_json::Value> =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let mut table = Table::new();
    for e in &events {
        if e["cat"] != "Node"
            || !e["name"]
                .as_str()
                .is_some_and(|n| n.ends_with("_kernel_time"))
        {
            continue;
        }
        let args = &e["args"];
        let op = args["op_name"].as_str().unwrap_or("?").to_string();
        let out_type = args["output_type_shape"][0]
            .as_object()
            .and_then(|o| o.keys().next().cloned())
            .unwrap_or_default();
        let kind = match op.as_str() {
            "QuantizeLinear" | "DequantizeLinear" => Kind::Convert,
            _ if out_type == "int8" || out_type == "uint8" => Kind::Integer,
            _ => Kind::Float,
        };
        let node = e["name"]
            .as_str()
            .unwrap_or("")
            .trim_end_matches("_kernel_time")
            .to_string();
        let entry = table.entry((kind, op)).or_default();
        entry.0.insert(node);
        entry.1 += e["dur"].as_f64().unwrap_or(0.0);
    }
    Ok(table)
}

/// Profiles `fp32` and `int8` on `frames` and prints the kernels by operator.
pub fn run(
    fp32: &Path,
    int8: &Path,
    dir: &Path,
    frames: &[Array4<f32>],
    runtime: &RuntimeArgs,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let frames = &frames[..frames.len().min(10)];
    for (label, path) in [("fp32", fp32), ("int8", int8)] {
        let model = complex_yolo::onnx::read_model(path)?;
        let mut s = session(&model, runtime, Some(&dir.join(label)))?;
        for f in frames {
            let input = TensorRef::from_array_view(f.view()).map_err(|e| anyhow::anyhow!("{e}"))?;
            s.run(ort::inputs![INPUT_NAME => input])
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        let file = s.end_profiling().map_err(|e| anyhow::anyhow!("{e}"))?;
        let table = read_profile(Path::new(&file))?;
        let total: f64 = table.values().map(|(_, us)| us).sum::<f64>() / frames.len() as f64 / 1e3;
        outln!(
            "\n{label}: {} (profile {file}), kernels {total:.2} ms a frame",
            path.display()
        )?;
        outln!("| kernel | operator | nodes | ms a frame | share |")?;
        outln!("|---|---|---:|---:|---:|")?;
        for ((kind, op), (nodes, us)) in &table {
            let ms = us / frames.len() as f64 / 1e3;
            outln!(
                "| {} | {op} | {} | {ms:.3} | {:.0} % |",
                kind.name(),
                nodes.len(),
                100.0 * ms / total.max(1e-9)
            )?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_kernel_events_by_operator_and_kind() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("p.json");
        let ev = |name: &str, op: &str, ty: &str, dur: f64| {
            serde_json::json!({"cat": "Node", "name": name, "dur": dur,
                "args": {"op_name": op, "output_type_shape": [{ty: [1, 2]}]}})
        };
        let events = serde_json::json!([
            {"cat": "Session", "name": "model_run", "dur": 999.0},
            ev("c1_kernel_time", "QLinearConv", "int8", 10.0),
            ev("c1_kernel_time", "QLinearConv", "int8", 30.0),
            ev("m1_kernel_time", "Mish", "float", 5.0),
            ev("q1_kernel_time", "QuantizeLinear", "int8", 1.0),
            ev("c1_fence_before", "QLinearConv", "int8", 100.0),
        ]);
        std::fs::write(&p, events.to_string()).unwrap();
        let t = read_profile(&p).unwrap();
        let conv = &t[&(Kind::Integer, "QLinearConv".to_string())];
        assert_eq!((conv.0.len(), conv.1), (1, 40.0));
        assert_eq!(t[&(Kind::Float, "Mish".to_string())].1, 5.0);
        assert!(t.contains_key(&(Kind::Convert, "QuantizeLinear".to_string())));
        assert_eq!(t.len(), 3);
    }
}
