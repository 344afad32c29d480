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

use super::proto::{DataType, TypeProto, ValueInfoProto, type_proto};
use super::proto::{GraphProto, ModelProto, NodeProto, TensorProto};
use super::{attr_int, tensor_f32};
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

/// An initializer's values as float32 (`raw_data` or `float_data`).
pub fn f32_values(t: &TensorProto) -> Result<Vec<f32>, QuantizeError> {
    let bad = |reason: &str| QuantizeError::Initializer {
        name: t.name.clone(),
        reason: reason.into(),
    };
    if t.data_type != DataType::Float as i32 {
        return Err(bad("not float32"));
    }
    let n: i64 = t.dims.iter().product();
    let values: Vec<f32> = if !t.raw_data.is_empty() {
        if !t.raw_data.len().is_multiple_of(4) {
            return Err(bad("raw_data is not a whole number of float32s"));
        }
        t.raw_data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()
    } else {
        t.float_data.clone()
    };
    if values.len() as i64 != n {
        return Err(bad(&format!(
            "holds {} values for dims {:?}",
            values.len(),
            t.dims
        )));
    }
    if values.iter().any(|v| !v.is_finite()) {
        return Err(bad("holds a non-finite value"));
    }
    Ok(values)
}

/// Scale and zero point of an activation range (`lo ≤ 0 ≤ hi` after widening).
pub fn act_params(lo: f32, hi: f32, t: ActType) -> (f32, i32) {
    let (qmin, qmax) = t.bounds();
    let (lo, hi) = (lo.min(0.0), hi.max(0.0));
    let scale = ((hi - lo) / (qmax - qmin) as f32).max(1e-8);
    let zp = (qmin as f32 - lo / scale).round() as i32;
    (scale, zp.clamp(qmin, qmax))
}

fn tensor_bytes(name: &str, dims: &[i64], t: DataType, raw: Vec<u8>) -> TensorProto {
    TensorProto {
        name: name.into(),
        dims: dims.to_vec(),
        data_type: t as i32,
        raw_data: raw,
        ..Default::default()
    }
}

fn qnode(op: &str, inputs: [&str; 3], output: &str, axis: Option<i64>) -> NodeProto {
    NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![output.into()],
        name: output.into(),
        op_type: op.into(),
        attribute: axis.map(|a| vec![attr_int("axis", a)]).unwrap_or_default(),
        ..Default::default()
    }
}

/// The QDQ model (see the module docs): `ranges` by tensor name for every
/// [`Plan::tensors`] entry. The model's other fields (metadata included) are kept.
pub fn quantize(
    model: &ModelProto,
    plan: &Plan,
    ranges: &HashMap<String, (f32, f32)>,
    settings: &Settings,
) -> Result<(ModelProto, Summary), QuantizeError> {
    checked_graph(model)?;
    let g = &plan.graph;
    let act = settings.activations;
    // Activation parameters, inherited ones resolved through their source.
    let mut params: HashMap<String, (f32, i32)> = HashMap::new();
    for t in &plan.tensors {
        let &(lo, hi) = ranges
            .get(t)
            .ok_or_else(|| QuantizeError::MissingRange(t.clone()))?;
        params.insert(t.clone(), act_params(lo, hi, act));
    }
    for (t, src) in &plan.inherit {
        let mut root = src;
        while let Some(up) = plan.inherit.get(root) {
            root = up;
        }
        let p = *params
            .get(root)
            .ok_or_else(|| QuantizeError::MissingRange(root.clone()))?;
        params.insert(t.clone(), p);
    }

    let inits: HashMap<&str, &TensorProto> =
        g.initializer.iter().map(|t| (t.name.as_str(), t)).collect();
    let mut new_inits: Vec<TensorProto> = Vec::new();
    let mut replaced: HashSet<String> = HashSet::new();
    let mut summary = Summary {
        folded_relus: plan.folded_relus,
        ..Default::default()
    };
    let zp_tensor =
        |name: &str, zp: i32| tensor_bytes(name, &[], act.data_type(), vec![zp as i8 as u8]);
    let dq = |t: &str| format!("{t}_dequantized");
    // One Q/DQ pair per quantized activation.
    let pair = |t: &str,
                (scale, zp): (f32, i32),
                out: &mut Vec<NodeProto>,
                inits: &mut Vec<TensorProto>| {
        let (s, z, q) = (
            format!("{t}_scale"),
            format!("{t}_zero_point"),
            format!("{t}_quantized"),
        );
        inits.push(tensor_f32(&s, &[], &[scale]));
        inits.push(zp_tensor(&z, zp));
        out.push(qnode("QuantizeLinear", [t, &s, &z], &q, None));
        out.push(qnode("DequantizeLinear", [&q, &s, &z], &dq(t), None));
    };
    let mut nodes: Vec<NodeProto> = Vec::new();
    for v in &g.input {
        if let Some(&p) = params.get(&v.name) {
            pair(&v.name, p, &mut nodes, &mut new_inits);
            summary.qdq_pairs += 1;
        }
    }
    let graph_outputs: HashSet<&str> = g.output.iter().map(|v| v.name.as_str()).collect();
    for (i, n) in g.node.iter().enumerate() {
        let mut n = n.clone();
        let op = n.op_type.clone();
        let quantized = plan.quantized.contains(&i);
        let x = n.input.first().cloned().unwrap_or_default();
        for t in n.input.iter_mut() {
            if params.contains_key(t.as_str()) {
                *t = dq(t);
            }
        }
        if quantized {
            *summary.quantized.entry(op.clone()).or_default() += 1;
            if op == "Conv" {
                let (pre, gone) =
                    quantize_conv(&mut n, &x, &inits, &params, settings, &mut new_inits)?;
                nodes.extend(pre);
                replaced.extend(gone);
            } else if matches!(op.as_str(), "Add" | "Mul" | "Concat") {
                for t in n.input.iter_mut() {
                    if let Some(init) = inits.get(t.as_str()) {
                        let name = t.clone();
                        if replaced.contains(&name) {
                            *t = dq(&name); // quantized for an earlier node
                            continue;
                        }
                        let values = f32_values(init)?;
                        let (lo, hi) = values
                            .iter()
                            .fold((0.0f32, 0.0f32), |(a, b), &v| (a.min(v), b.max(v)));
                        let (scale, zp) = act_params(lo, hi, act);
                        let (qmin, qmax) = act.bounds();
                        let raw = values
                            .iter()
                            .map(|&v| {
                                ((v / scale).round() as i32 + zp).clamp(qmin, qmax) as i8 as u8
                            })
                            .collect();
                        let q = format!("{name}_quantized");
                        new_inits.push(tensor_bytes(&q, &init.dims, act.data_type(), raw));
                        new_inits.push(tensor_f32(&format!("{name}_scale"), &[], &[scale]));
                        new_inits.push(zp_tensor(&format!("{name}_zero_point"), zp));
                        nodes.push(qnode(
                            "DequantizeLinear",
                            [&q, &format!("{name}_scale"), &format!("{name}_zero_point")],
                            &dq(&name),
                            None,
                        ));
                        replaced.insert(name.clone());
                        *t = dq(&name);
                    }
                }
            }
        } else {
            *summary.float.entry(op.clone()).or_default() += 1;
            if COMPUTE_OPS.contains(&op.as_str()) && is_default_domain(&n) {
                summary.kept.push(if n.name.is_empty() {
                    n.output[0].clone()
                } else {
                    n.name.clone()
                });
            }
        }
        let outs: Vec<String> = n.output.clone();
        nodes.push(n);
        for t in outs.iter().filter(|t| !graph_outputs.contains(t.as_str())) {
            if let Some(&p) = params.get(t) {
                pair(t, p, &mut nodes, &mut new_inits);
                summary.qdq_pairs += 1;
            }
        }
    }
    let mut graph = g.clone();
    graph.node = nodes;
    // Quantized weights replace float ones no longer read anywhere.
    let read: HashSet<&str> = graph
        .node
        .iter()
        .flat_map(|n| n.input.iter().map(String::as_str))
        .collect();
    let mut initializer: Vec<TensorProto> = g
        .initializer
        .iter()
        .filter(|t| !replaced.contains(&t.name) || read.contains(t.name.as_str()))
        .cloned()
        .collect();
    initializer.extend(new_inits);
    graph.initializer = initializer;
    graph.value_info.clear();
    let mut out = model.clone();
    out.graph = Some(graph);
    Ok((out, summary))
}

/// Points a quantized `Conv` at per-channel int8 weights and an int32 bias (see the
/// module docs); its data input already reads the dequantized activation.
/// Returns the weights' `DequantizeLinear` nodes (to go before it) and the float
/// initializers it no longer reads.
fn quantize_conv(
    n: &mut NodeProto,
    x: &str,
    inits: &HashMap<&str, &TensorProto>,
    params: &HashMap<String, (f32, i32)>,
    settings: &Settings,
    new_inits: &mut Vec<TensorProto>,
) -> Result<(Vec<NodeProto>, Vec<String>), QuantizeError> {
    let x = x.to_string();
    let (x_scale, _) = *params
        .get(&x)
        .ok_or_else(|| QuantizeError::MissingRange(x.clone()))?;
    let wname = n.input[1].clone();
    let w = inits[wname.as_str()];
    let values = f32_values(w)?;
    let out_ch = *w.dims.first().unwrap_or(&0) as usize;
    if out_ch == 0 || !values.len().is_multiple_of(out_ch) {
        return Err(QuantizeError::Initializer {
            name: wname,
            reason: format!("dims {:?} are not a convolution's weights", w.dims),
        });
    }
    let qmax = if settings.reduce_range { 63.0 } else { 127.0 };
    let per = values.len() / out_ch;
    let scales: Vec<f32> = values
        .chunks(per)
        .map(|c| {
            let amax = c.iter().fold(0.0f32, |a, v| a.max(v.abs()));
            if amax > 0.0 { amax / qmax } else { 1.0 }
        })
        .collect();
    let raw: Vec<u8> = values
        .chunks(per)
        .zip(&scales)
        .flat_map(|(c, &s)| {
            c.iter()
                .map(move |&v| (v / s).round().clamp(-qmax, qmax) as i8 as u8)
        })
        .collect();
    let names = |t: &str| {
        (
            format!("{t}_quantized"),
            format!("{t}_scale"),
            format!("{t}_zero_point"),
        )
    };
    let (wq, ws, wz) = names(&wname);
    new_inits.push(tensor_bytes(&wq, &w.dims, DataType::Int8, raw));
    new_inits.push(tensor_f32(&ws, &[out_ch as i64], &scales));
    new_inits.push(tensor_bytes(
        &wz,
        &[out_ch as i64],
        DataType::Int8,
        vec![0; out_ch],
    ));
    let mut pre = vec![qnode(
        "DequantizeLinear",
        [&wq, &ws, &wz],
        &format!("{wname}_dequantized"),
        Some(0),
    )];
    n.input[1] = format!("{wname}_dequantized");
    let mut replaced = vec![wname.clone()];
    if let Some(bname) = n.input.get(2).filter(|b| !b.is_empty()).cloned() {
        let b = inits
            .get(bname.as_str())
            .ok_or_else(|| QuantizeError::Initializer {
                name: bname.clone(),
                reason: "a convolution bias computed at run time".into(),
            })?;
        let bias = f32_values(b)?;
        if bias.len() != out_ch {
            return Err(QuantizeError::Initializer {
                name: bname,
                reason: format!("{} values for {out_ch} output channels", bias.len()),
            });
        }
        let bscales: Vec<f32> = scales.iter().map(|s| s * x_scale).collect();
        let raw: Vec<u8> = bias
            .iter()
            .zip(&bscales)
            .flat_map(|(&v, &s)| {
                ((v / s).round().clamp(i32::MIN as f32, i32::MAX as f32) as i32).to_le_bytes()
            })
            .collect();
        let (bq, bs, bz) = names(&bname);
        new_inits.push(tensor_bytes(&bq, &[out_ch as i64], DataType::Int32, raw));
        new_inits.push(tensor_f32(&bs, &[out_ch as i64], &bscales));
        new_inits.push(tensor_bytes(
            &bz,
            &[out_ch as i64],
            DataType::Int32,
            vec![0; 4 * out_ch],
        ));
        pre.push(qnode(
            "DequantizeLinear",
            [&bq, &bs, &bz],
            &format!("{bname}_dequantized"),
            Some(0),
        ));
        n.input[2] = format!("{bname}_dequantized");
        replaced.push(bname);
    }
    Ok((pre, replaced))
}

#[cfg(test)]
mod tests;
