//! Static INT8 quantization of a float ONNX graph in QDQ form: `QuantizeLinear` /
//! `DequantizeLinear` pairs placed so that ONNX Runtime's QDQ fusions run the operators
//! between them as integer kernels (`Conv` → `QLinearConv`, `Add`, `Mul`, `Concat`,
//! `Sigmoid`, `LeakyRelu`, `GlobalAveragePool`, `AveragePool` → their `QLinear…` forms;
//! `MaxPool`, `Resize`, `Split`, reshapes and slices on the 8-bit values themselves).
//!
//! 1. [`plan`] decides, on the float graph, which nodes are quantized and which tensors
//!    need an activation range ([`Plan::tensors`], to observe on calibration frames with
//!    [`with_outputs`] and [`super::calibrate`]).
//! 2. [`quantize`] writes the QDQ graph from those ranges:
//!    - `Conv` weights: int8, symmetric, one scale per output channel (axis 0), in
//!      `[−127, 127]` (`[−63, 63]` with `reduce_range`, for AVX2 without VNNI); the bias
//!      int32 with scale `input scale × weight scale` (zero point 0);
//!    - activations: one (asymmetric) scale and zero point per tensor, int8 or uint8;
//!      every consumer reads the dequantized value, so each tensor has one Q/DQ pair;
//!    - `Conv → Relu`: the `Relu` is dropped and the convolution's output quantized with
//!      the `Relu` output's range (`[0, max]`: the clamp is the quantization's);
//!    - data-movement operators (`MaxPool`, `Resize`, `Split`, `Reshape`, …) give their
//!      outputs their input's scale and zero point (ONNX Runtime then drops the pairs);
//!    - other operators (`Mish`, `Softplus`, `BatchNormalization`, …) stay float between
//!      a `DequantizeLinear` and a `QuantizeLinear`: an FP32 island;
//!    - graph outputs stay float, and [`Keep`] keeps the first convolution (on the graph
//!      input) and the heads (the convolutions writing graph outputs) in FP32.
//!
//! A graph that already holds Q/DQ nodes, keeps tensors in external files, or has no
//! operator set 13 or newer (per-axis `DequantizeLinear`) is refused.
//!
//! This file holds the settings and [`plan`]; `rewrite` writes the QDQ graph
//! ([`quantize`]) and `scale` holds its numbers: scales, zero points and the 8-bit and
//! 32-bit values of weights, biases and constants.

mod rewrite;
mod scale;

pub use rewrite::quantize;
pub use scale::{act_params, f32_values};

use super::proto::{DataType, TypeProto, ValueInfoProto, type_proto};
use super::proto::{GraphProto, ModelProto, NodeProto};
use std::collections::{BTreeMap, HashMap, HashSet};

/// Operators with an integer kernel behind ONNX Runtime's QDQ fusions.
pub const COMPUTE_OPS: [&str; 8] = [
    "Conv",
    "Add",
    "Mul",
    "Concat",
    "Sigmoid",
    "LeakyRelu",
    "GlobalAveragePool",
    "AveragePool",
];
/// Operators that move or select 8-bit values without arithmetic: their outputs take
/// their data input's scale and zero point.
pub const MOVEMENT_OPS: [&str; 11] = [
    "MaxPool",
    "Resize",
    "Split",
    "Reshape",
    "Transpose",
    "Squeeze",
    "Unsqueeze",
    "Flatten",
    "Slice",
    "Expand",
    "Identity",
];

/// Why a model could not be quantized.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum QuantizeError {
    /// The model has no graph.
    #[error("the model has no graph")]
    NoGraph,
    /// The graph already holds quantization nodes.
    #[error("the model is already quantized (it has {0} nodes)")]
    AlreadyQuantized(String),
    /// The model's `ai.onnx` opset is older than 13.
    #[error("the model imports ai.onnx opset {0}; per-channel quantization needs 13 or newer")]
    Opset(i64),
    /// An initializer cannot be read as float32.
    #[error("initializer `{name}`: {reason}")]
    Initializer {
        /// The initializer.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// A tensor the plan quantizes has no calibrated range.
    #[error("no calibrated range for tensor `{0}` (did the calibration frames reach it?)")]
    MissingRange(String),
}

/// The 8-bit type of activations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActType {
    /// Signed 8-bit, `[−128, 127]` (S8S8 with int8 weights).
    Int8,
    /// Unsigned 8-bit, `[0, 255]` (U8S8).
    Uint8,
}

impl ActType {
    fn bounds(self) -> (i32, i32) {
        match self {
            ActType::Int8 => (-128, 127),
            ActType::Uint8 => (0, 255),
        }
    }

    fn data_type(self) -> DataType {
        match self {
            ActType::Int8 => DataType::Int8,
            ActType::Uint8 => DataType::Uint8,
        }
    }

    /// `int8` or `uint8`.
    pub fn name(self) -> &'static str {
        match self {
            ActType::Int8 => "int8",
            ActType::Uint8 => "uint8",
        }
    }
}

/// Which nodes stay FP32 whatever their operator.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Keep {
    /// Convolutions that read a graph input (the first layer).
    pub first: bool,
    /// Nodes that write a graph output (the heads).
    pub heads: bool,
}

/// Settings of [`plan`] and [`quantize`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Settings {
    /// Activation type.
    pub activations: ActType,
    /// Weights in 7 bits (`[−63, 63]`), for integer kernels that would overflow
    /// (AVX2 without VNNI, U8S8).
    pub reduce_range: bool,
    /// Nodes kept in FP32.
    pub keep: Keep,
}

/// What [`plan`] decided.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The graph with each `Conv → Relu` pair folded (the `Relu` removed, the convolution
    /// writing its output).
    graph: GraphProto,
    /// Tensors that need a calibrated range, in graph order (names of the input graph).
    pub tensors: Vec<String>,
    /// Tensors that take another's quantization (movement outputs → their input).
    inherit: BTreeMap<String, String>,
    /// Quantized nodes by index in `graph`.
    quantized: HashSet<usize>,
    /// `Relu` nodes folded into their convolution.
    pub folded_relus: usize,
}

/// What [`quantize`] did, for the command's report.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Summary {
    /// Quantized nodes by operator.
    pub quantized: BTreeMap<String, usize>,
    /// Nodes left in FP32 by operator.
    pub float: BTreeMap<String, usize>,
    /// Names of the compute nodes kept in FP32 by [`Keep`].
    pub kept: Vec<String>,
    /// Q/DQ pairs inserted on activations.
    pub qdq_pairs: usize,
    /// `Relu` nodes folded into their convolution.
    pub folded_relus: usize,
}

fn is_default_domain(n: &NodeProto) -> bool {
    matches!(n.domain.as_str(), "" | "ai.onnx")
}

fn op_of(n: &NodeProto) -> Option<&str> {
    is_default_domain(n).then_some(n.op_type.as_str())
}

/// The model's graph, checked: not quantized yet, tensors inside the file, opset ≥ 13.
fn checked_graph(model: &ModelProto) -> Result<&GraphProto, QuantizeError> {
    let graph = model.graph.as_ref().ok_or(QuantizeError::NoGraph)?;
    if let Some(n) = graph.node.iter().find(|n| {
        matches!(
            n.op_type.as_str(),
            "QuantizeLinear" | "DequantizeLinear" | "QLinearConv" | "DynamicQuantizeLinear"
        )
    }) {
        return Err(QuantizeError::AlreadyQuantized(n.op_type.clone()));
    }
    if let Some(t) = graph.initializer.iter().find(|t| t.data_location == 1) {
        return Err(QuantizeError::Initializer {
            name: t.name.clone(),
            reason: "stored in an external file (save the model with its tensors inside)".into(),
        });
    }
    let opset = model
        .opset_import
        .iter()
        .find(|o| matches!(o.domain.as_str(), "" | "ai.onnx"))
        .map_or(0, |o| o.version);
    if opset < 13 {
        return Err(QuantizeError::Opset(opset));
    }
    Ok(graph)
}

/// Decides which nodes are quantized and which tensors need a range (see the module docs).
pub fn plan(model: &ModelProto, settings: &Settings) -> Result<Plan, QuantizeError> {
    let mut graph = checked_graph(model)?.clone();
    let inits: HashSet<String> = graph.initializer.iter().map(|t| t.name.clone()).collect();
    let outputs: HashSet<String> = graph.output.iter().map(|v| v.name.clone()).collect();
    let inputs: HashSet<String> = graph
        .input
        .iter()
        .map(|v| v.name.clone())
        .filter(|n| !inits.contains(n))
        .collect();

    let rule = |g: &GraphProto| compute_nodes(g, settings, &inits, &inputs, &outputs);
    let before = rule(&graph);
    let folded_relus = fold_relus(&mut graph, &outputs, &before);
    let consumers = consumer_map(&graph);
    let mut quantized = rule(&graph);
    let mut s: HashSet<String> = HashSet::new();
    let is_act = |t: &String| !t.is_empty() && !inits.contains(t);
    for &i in &quantized {
        let n = &graph.node[i];
        let data_inputs = if n.op_type == "Conv" {
            &n.input[..1]
        } else {
            &n.input[..]
        };
        s.extend(data_inputs.iter().filter(|t| is_act(t)).cloned());
        s.extend(n.output.iter().filter(|t| !outputs.contains(*t)).cloned());
    }
    // Movement nodes join where their input or an output is quantized, to a fixed point.
    let mut inherit = BTreeMap::new();
    loop {
        let mut changed = false;
        for (i, n) in graph.node.iter().enumerate() {
            if quantized.contains(&i) || !op_of(n).is_some_and(|op| MOVEMENT_OPS.contains(&op)) {
                continue;
            }
            let Some(x) = n.input.first().filter(|t| is_act(t)) else {
                continue;
            };
            if n.output.iter().any(|t| outputs.contains(t)) {
                continue;
            }
            let feeds_quantized = n.output.iter().any(|t| {
                s.contains(t)
                    || consumers
                        .get(t)
                        .is_some_and(|c| c.iter().any(|j| quantized.contains(j)))
            });
            if s.contains(x) || feeds_quantized {
                quantized.insert(i);
                s.insert(x.clone());
                for t in &n.output {
                    s.insert(t.clone());
                    inherit.insert(t.clone(), x.clone());
                }
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    let mut tensors: Vec<String> = Vec::new();
    let mut seen = HashSet::new();
    let ordered = inputs
        .iter()
        .filter(|t| graph.input.iter().any(|v| &v.name == *t))
        .cloned()
        .chain(graph.node.iter().flat_map(|n| n.output.iter().cloned()));
    for t in ordered {
        if s.contains(&t) && !inherit.contains_key(&t) && seen.insert(t.clone()) {
            tensors.push(t);
        }
    }
    Ok(Plan {
        graph,
        tensors,
        inherit,
        quantized,
        folded_relus,
    })
}

/// The compute nodes (by index) that are quantized: a [`COMPUTE_OPS`] operator not kept
/// by [`Keep`], a `Conv` only with initializer weights.
fn compute_nodes(
    graph: &GraphProto,
    settings: &Settings,
    inits: &HashSet<String>,
    inputs: &HashSet<String>,
    outputs: &HashSet<String>,
) -> HashSet<usize> {
    let mut quantized = HashSet::new();
    for (i, n) in graph.node.iter().enumerate() {
        let Some(op) = op_of(n) else { continue };
        if !COMPUTE_OPS.contains(&op) {
            continue;
        }
        let first = n.input.iter().any(|t| inputs.contains(t));
        let head = n.output.iter().any(|t| outputs.contains(t));
        if (settings.keep.first && first && op == "Conv") || (settings.keep.heads && head) {
            continue;
        }
        if op == "Conv" && !n.input.get(1).is_some_and(|w| inits.contains(w)) {
            continue; // weights computed at run time: leave it float
        }
        quantized.insert(i);
    }
    quantized
}

/// Folds `Conv → Relu` where the convolution is quantized (index in `quantized`), the
/// `Relu` is its only consumer and neither writes a graph output; returns how many.
fn fold_relus(
    graph: &mut GraphProto,
    outputs: &HashSet<String>,
    quantized: &HashSet<usize>,
) -> usize {
    let consumers = consumer_map(graph);
    let producer: HashMap<&str, usize> = graph
        .node
        .iter()
        .enumerate()
        .flat_map(|(i, n)| n.output.iter().map(move |o| (o.as_str(), i)))
        .collect();
    let mut folds = Vec::new();
    for (i, n) in graph.node.iter().enumerate() {
        if op_of(n) != Some("Relu") || n.input.len() != 1 || n.output.len() != 1 {
            continue;
        }
        let x = &n.input[0];
        let Some(&p) = producer.get(x.as_str()) else {
            continue;
        };
        let conv = &graph.node[p];
        let only_consumer = consumers.get(x).is_some_and(|c| c.len() == 1);
        let relu_out = outputs.contains(&n.output[0]);
        if op_of(conv) == Some("Conv")
            && quantized.contains(&p)
            && only_consumer
            && !outputs.contains(x)
            && !relu_out
        {
            folds.push((p, i));
        }
    }
    let removed: HashSet<usize> = folds.iter().map(|&(_, r)| r).collect();
    for &(p, r) in &folds {
        let y = graph.node[r].output[0].clone();
        graph.node[p].output[0] = y;
    }
    let mut i = 0;
    graph.node.retain(|_| {
        i += 1;
        !removed.contains(&(i - 1))
    });
    folds.len()
}

/// For each tensor, the indices of the nodes that read it.
fn consumer_map(graph: &GraphProto) -> HashMap<String, Vec<usize>> {
    let mut m: HashMap<String, Vec<usize>> = HashMap::new();
    for (i, n) in graph.node.iter().enumerate() {
        for t in &n.input {
            m.entry(t.clone()).or_default().push(i);
        }
    }
    m
}

/// A copy of `model` that also outputs `tensors` (float32, shape left to the runtime),
/// for observing them on calibration frames.
pub fn with_outputs(model: &ModelProto, tensors: &[String]) -> ModelProto {
    let mut m = model.clone();
    if let Some(g) = m.graph.as_mut() {
        let have: HashSet<String> = g.output.iter().map(|v| v.name.clone()).collect();
        for t in tensors.iter().filter(|t| !have.contains(*t)) {
            g.output.push(ValueInfoProto {
                name: t.clone(),
                r#type: Some(TypeProto {
                    value: Some(type_proto::Value::TensorType(type_proto::Tensor {
                        elem_type: DataType::Float as i32,
                        shape: None,
                    })),
                    denotation: String::new(),
                }),
                doc_string: String::new(),
            });
        }
    }
    m
}

#[cfg(test)]
mod tests;
