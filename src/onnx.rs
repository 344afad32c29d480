//! ONNX model files without Python or `protoc`: protobuf messages for the subset of
//! ONNX's format we need ([`proto`], generated from `proto/onnx/onnx_subset.proto`), a
//! small [`GraphBuilder`] to write our own graphs, and [`ModelInfo`] to summarise any `.onnx` file (IR version, opsets, producer,
//! inputs and outputs with shapes, `metadata_props`, parameter and node counts).
//! [`quantize`] rewrites a float graph into INT8 QDQ form from activation ranges that
//! [`calibrate`] picks.

pub mod calibrate;
pub mod functions;
pub mod proto;
pub mod quantize;

use prost::Message;
use proto::tensor_shape_proto::{Dimension, dimension};
use proto::{
    AttributeProto, AttributeType, DataType, GraphProto, ModelProto, NodeProto, OperatorSetIdProto,
    StringStringEntryProto, TensorProto, TensorShapeProto, TypeProto, ValueInfoProto, type_proto,
};
use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

/// The IR version we write (the one that goes with opset 18).
pub const IR_VERSION: i64 = 8;
/// The `ai.onnx` opset we write (first with a native `Mish`).
pub const OPSET: i64 = 18;

/// Why an ONNX file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum OnnxError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The bytes are not an ONNX `ModelProto`.
    #[error("not an ONNX model (protobuf decode failed): {0}")]
    Decode(#[from] prost::DecodeError),
    /// The model has no graph.
    #[error("ONNX model has no graph")]
    NoGraph,
}

/// One axis of a tensor shape. Serialises as its size, its name or `null`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Dim {
    /// A fixed size.
    Fixed(i64),
    /// A named dynamic size, e.g. `batch`.
    Param(String),
    /// A dynamic size without a name.
    Unknown,
}

impl Dim {
    /// The fixed size, `None` for a dynamic axis.
    pub fn fixed(&self) -> Option<i64> {
        match self {
            Dim::Fixed(v) => Some(*v),
            _ => None,
        }
    }
}

impl serde::Serialize for Dim {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Dim::Fixed(v) => s.serialize_i64(*v),
            Dim::Param(p) => s.serialize_str(p),
            Dim::Unknown => s.serialize_none(),
        }
    }
}

/// The schema of [`Dim`]'s JSON: an integer, a string or `null`.
impl utoipa::PartialSchema for Dim {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{ObjectBuilder, SchemaType, Type};
        ObjectBuilder::new()
            .schema_type(SchemaType::Array(vec![
                Type::Integer,
                Type::String,
                Type::Null,
            ]))
            .description(Some(
                "An axis: its size, the name of a dynamic axis (e.g. `batch`) or null.",
            ))
            .into()
    }
}

impl utoipa::ToSchema for Dim {}

impl std::fmt::Display for Dim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Dim::Fixed(v) => write!(f, "{v}"),
            Dim::Param(p) => write!(f, "{p}"),
            Dim::Unknown => write!(f, "?"),
        }
    }
}

/// A graph input or output: name, element type and shape. The one description of a model
/// tensor: read from a file here, from a session by the engine, served by `/v1/model`.
#[derive(utoipa::ToSchema)]
#[schema(as = Tensor)]
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TensorInfo {
    /// Value name.
    pub name: String,
    /// Element type name, e.g. `FLOAT`.
    pub elem_type: String,
    /// Axes; `None` when the file gives no shape.
    pub shape: Option<Vec<Dim>>,
}

impl TensorInfo {
    /// A float32 tensor of the given axes.
    pub fn f32(name: impl Into<String>, dims: Vec<Dim>) -> TensorInfo {
        TensorInfo {
            name: name.into(),
            elem_type: data_type_name(DataType::Float as i32),
            shape: Some(dims),
        }
    }

    /// The shape as [`crate::model::Shape`] (dynamic axes `None`; no shape = rank 0).
    pub fn model_shape(&self) -> crate::model::Shape {
        self.shape
            .iter()
            .flatten()
            .map(Dim::fixed)
            .collect::<Vec<_>>()
    }
}

/// Summary of an ONNX model file.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ModelInfo {
    /// IR version.
    pub ir_version: i64,
    /// Operator set imports: (domain, `ai.onnx` for the default, version).
    pub opsets: Vec<(String, i64)>,
    /// Producer name.
    pub producer_name: String,
    /// Producer version.
    pub producer_version: String,
    /// Graph inputs that are not initializers.
    pub inputs: Vec<TensorInfo>,
    /// Graph outputs.
    pub outputs: Vec<TensorInfo>,
    /// `metadata_props`.
    pub metadata: BTreeMap<String, String>,
    /// Sum of the initializers' element counts.
    pub parameters: u64,
    /// Number of initializers.
    pub initializers: usize,
    /// Node count by operator (domain-qualified unless `ai.onnx`).
    pub ops: BTreeMap<String, usize>,
}

impl ModelInfo {
    /// Reads and summarises the model file at `path`.
    pub fn read(path: impl AsRef<Path>) -> Result<ModelInfo, OnnxError> {
        let model = read_model(path)?;
        Self::from_proto(&model)
    }

    /// Summarises a model from its bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<ModelInfo, OnnxError> {
        Self::from_proto(&ModelProto::decode(bytes)?)
    }

    /// Summarises a decoded model.
    pub fn from_proto(model: &ModelProto) -> Result<ModelInfo, OnnxError> {
        let graph = model.graph.as_ref().ok_or(OnnxError::NoGraph)?;
        let init: HashSet<&str> = graph.initializer.iter().map(|t| t.name.as_str()).collect();
        let mut ops = BTreeMap::new();
        for n in &graph.node {
            let key = match n.domain.as_str() {
                "" | "ai.onnx" => n.op_type.clone(),
                d => format!("{d}::{}", n.op_type),
            };
            *ops.entry(key).or_insert(0) += 1;
        }
        Ok(ModelInfo {
            ir_version: model.ir_version,
            opsets: model
                .opset_import
                .iter()
                .map(|o| {
                    let d = if o.domain.is_empty() {
                        "ai.onnx".to_string()
                    } else {
                        o.domain.clone()
                    };
                    (d, o.version)
                })
                .collect(),
            producer_name: model.producer_name.clone(),
            producer_version: model.producer_version.clone(),
            inputs: graph
                .input
                .iter()
                .filter(|v| !init.contains(v.name.as_str()))
                .map(tensor_info)
                .collect(),
            outputs: graph.output.iter().map(tensor_info).collect(),
            metadata: model
                .metadata_props
                .iter()
                .map(|e| (e.key.clone(), e.value.clone()))
                .collect(),
            parameters: graph
                .initializer
                .iter()
                .map(|t| t.dims.iter().map(|&d| d.max(0) as u64).product::<u64>())
                .sum(),
            initializers: graph.initializer.len(),
            ops,
        })
    }

    /// Total node count.
    pub fn node_count(&self) -> usize {
        self.ops.values().sum()
    }

    /// The `ai.onnx` opset version, if imported.
    pub fn onnx_opset(&self) -> Option<i64> {
        self.opsets
            .iter()
            .find(|(d, _)| d == "ai.onnx")
            .map(|(_, v)| *v)
    }

    /// Inputs as `(name, shape)` pairs for [`crate::model::ModelMeta::check_io`].
    pub fn input_shapes(&self) -> Vec<(String, crate::model::Shape)> {
        self.inputs
            .iter()
            .map(|t| (t.name.clone(), t.model_shape()))
            .collect()
    }

    /// Outputs as `(name, shape)` pairs for [`crate::model::ModelMeta::check_io`].
    pub fn output_shapes(&self) -> Vec<(String, crate::model::Shape)> {
        self.outputs
            .iter()
            .map(|t| (t.name.clone(), t.model_shape()))
            .collect()
    }
}

/// Reads and summarises the model file at `path` (same as [`ModelInfo::read`]).
pub fn read_model_info(path: impl AsRef<Path>) -> Result<ModelInfo, OnnxError> {
    ModelInfo::read(path)
}

/// Reads and decodes a model file.
pub fn read_model(path: impl AsRef<Path>) -> Result<ModelProto, OnnxError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| OnnxError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(ModelProto::decode(bytes.as_slice())?)
}

/// Encodes and writes a model file.
pub fn write_model(model: &ModelProto, path: impl AsRef<Path>) -> Result<(), OnnxError> {
    let path = path.as_ref();
    std::fs::write(path, model.encode_to_vec()).map_err(|source| OnnxError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Sets (or adds) the `metadata_props` entry `key` of `model` to `value`; the graph and
/// every other entry stay as they are.
pub fn set_metadata(model: &mut ModelProto, key: &str, value: &str) {
    match model.metadata_props.iter_mut().find(|e| e.key == key) {
        Some(e) => e.value = value.to_string(),
        None => model.metadata_props.push(StringStringEntryProto {
            key: key.to_string(),
            value: value.to_string(),
        }),
    }
}

/// The ONNX name of a `TensorProto.DataType` value, e.g. `FLOAT` (`TYPE<n>` if unknown).
pub fn data_type_name(t: i32) -> String {
    DataType::try_from(t)
        .map(|d| format!("{d:?}").to_uppercase())
        .unwrap_or_else(|_| format!("TYPE{t}"))
}

fn tensor_info(v: &ValueInfoProto) -> TensorInfo {
    let tensor = v
        .r#type
        .as_ref()
        .and_then(|t| t.value.as_ref())
        .map(|type_proto::Value::TensorType(t)| t);
    TensorInfo {
        name: v.name.clone(),
        elem_type: tensor
            .map(|t| data_type_name(t.elem_type))
            .unwrap_or_else(|| "UNKNOWN".into()),
        shape: tensor.and_then(|t| t.shape.as_ref()).map(|s| {
            s.dim
                .iter()
                .map(|d| match &d.value {
                    Some(dimension::Value::DimValue(v)) => Dim::Fixed(*v),
                    Some(dimension::Value::DimParam(p)) if !p.is_empty() => Dim::Param(p.clone()),
                    _ => Dim::Unknown,
                })
                .collect()
        }),
    }
}

/// An integer attribute.
pub fn attr_int(name: &str, v: i64) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: AttributeType::Int as i32,
        i: Some(v),
        ..Default::default()
    }
}

/// A float attribute.
pub fn attr_float(name: &str, v: f32) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: AttributeType::Float as i32,
        f: Some(v),
        ..Default::default()
    }
}

/// A string attribute.
pub fn attr_string(name: &str, v: &str) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: AttributeType::String as i32,
        s: Some(v.as_bytes().to_vec()),
        ..Default::default()
    }
}

/// An integer-list attribute.
pub fn attr_ints(name: &str, v: &[i64]) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: AttributeType::Ints as i32,
        ints: v.to_vec(),
        ..Default::default()
    }
}

/// A float32 tensor with its data in `raw_data`.
pub fn tensor_f32(name: &str, dims: &[i64], data: &[f32]) -> TensorProto {
    TensorProto {
        name: name.into(),
        dims: dims.to_vec(),
        data_type: DataType::Float as i32,
        raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ..Default::default()
    }
}

/// An int64 tensor with its data in `raw_data`.
pub fn tensor_i64(name: &str, dims: &[i64], data: &[i64]) -> TensorProto {
    TensorProto {
        name: name.into(),
        dims: dims.to_vec(),
        data_type: DataType::Int64 as i32,
        raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ..Default::default()
    }
}

/// A float32 tensor value description.
pub fn value_info_f32(name: &str, dims: &[Dim]) -> ValueInfoProto {
    let dim = dims
        .iter()
        .map(|d| Dimension {
            value: match d {
                Dim::Fixed(v) => Some(dimension::Value::DimValue(*v)),
                Dim::Param(p) => Some(dimension::Value::DimParam(p.clone())),
                Dim::Unknown => None,
            },
            denotation: String::new(),
        })
        .collect();
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            value: Some(type_proto::Value::TensorType(type_proto::Tensor {
                elem_type: DataType::Float as i32,
                shape: Some(TensorShapeProto { dim }),
            })),
            denotation: String::new(),
        }),
        doc_string: String::new(),
    }
}

/// Builds a [`GraphProto`] node by node, naming intermediate values `{prefix}_{n}`.
#[derive(Debug, Default)]
pub struct GraphBuilder {
    graph: GraphProto,
    counter: usize,
}

impl GraphBuilder {
    /// An empty graph called `name`.
    pub fn new(name: &str) -> Self {
        GraphBuilder {
            graph: GraphProto {
                name: name.into(),
                ..Default::default()
            },
            counter: 0,
        }
    }

    /// Adds a float32 initializer and returns its name.
    pub fn initializer_f32(&mut self, name: &str, dims: &[i64], data: &[f32]) -> String {
        self.graph.initializer.push(tensor_f32(name, dims, data));
        name.to_string()
    }

    /// Adds an int64 initializer and returns its name.
    pub fn initializer_i64(&mut self, name: &str, dims: &[i64], data: &[i64]) -> String {
        self.graph.initializer.push(tensor_i64(name, dims, data));
        name.to_string()
    }

    /// Adds a float32 graph input (use [`Dim::Param`] for a dynamic batch axis).
    pub fn input(&mut self, name: &str, dims: &[Dim]) {
        self.graph.input.push(value_info_f32(name, dims));
    }

    /// Declares a float32 graph output.
    pub fn output(&mut self, name: &str, dims: &[Dim]) {
        self.graph.output.push(value_info_f32(name, dims));
    }

    /// A fresh value name `{prefix}_{n}`.
    pub fn fresh(&mut self, prefix: &str) -> String {
        self.counter += 1;
        format!("{prefix}_{}", self.counter)
    }

    /// Adds a node with explicit output names.
    pub fn node(
        &mut self,
        op_type: &str,
        inputs: &[&str],
        outputs: &[&str],
        attributes: Vec<AttributeProto>,
    ) {
        let name = format!("{op_type}_{}", self.graph.node.len());
        self.graph.node.push(NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: outputs.iter().map(|s| s.to_string()).collect(),
            name,
            op_type: op_type.into(),
            attribute: attributes,
            ..Default::default()
        });
    }

    /// Adds a single-output node and returns the name of its (fresh) output.
    pub fn op(
        &mut self,
        op_type: &str,
        inputs: &[&str],
        attributes: Vec<AttributeProto>,
    ) -> String {
        let out = self.fresh(&op_type.to_lowercase());
        self.node(op_type, inputs, &[&out], attributes);
        out
    }

    /// Renames the value `from` to `to` in every node output and input (for graph outputs
    /// with fixed names).
    pub fn rename(&mut self, from: &str, to: &str) {
        for n in &mut self.graph.node {
            for v in n.input.iter_mut().chain(n.output.iter_mut()) {
                if v == from {
                    *v = to.to_string();
                }
            }
        }
    }

    /// The graph built so far.
    pub fn build(self) -> GraphProto {
        self.graph
    }
}

/// Wraps a graph into a model with the `ai.onnx` opset [`OPSET`], IR [`IR_VERSION`], the
/// producer and `metadata_props`.
pub fn model(
    graph: GraphProto,
    producer_name: &str,
    producer_version: &str,
    metadata: &[(&str, &str)],
) -> ModelProto {
    ModelProto {
        ir_version: IR_VERSION,
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: OPSET,
        }],
        producer_name: producer_name.into(),
        producer_version: producer_version.into(),
        graph: Some(graph),
        metadata_props: metadata
            .iter()
            .map(|(k, v)| StringStringEntryProto {
                key: k.to_string(),
                value: v.to_string(),
            })
            .collect(),
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The messages generated from `proto/onnx/onnx_subset.proto` decode the shipped model
    /// and encode it again byte for byte (it was written by the hand-written messages they
    /// replace, so the wire format is unchanged).
    #[test]
    fn the_shipped_model_round_trips_byte_for_byte() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/models/complex-yolo-v1.onnx");
        let bytes = std::fs::read(path).unwrap();
        let model = read_model(path).unwrap();
        assert!(model.graph.as_ref().is_some_and(|g| !g.node.is_empty()));
        assert_eq!(model.encode_to_vec(), bytes);
    }

    fn tiny() -> ModelProto {
        let mut g = GraphBuilder::new("tiny");
        g.input(
            "x",
            &[Dim::Param("batch".into()), Dim::Fixed(2), Dim::Fixed(4)],
        );
        let w = g.initializer_f32("w", &[1, 2, 1], &[2.0, 3.0]);
        let s = g.initializer_i64("split", &[2], &[1, 1]);
        let y = g.op("Mul", &["x", &w], vec![]);
        g.node("Split", &[&y, &s], &["a", "b"], vec![attr_int("axis", 1)]);
        g.node("Concat", &["b", "a"], &["y"], vec![attr_int("axis", 1)]);
        g.output(
            "y",
            &[Dim::Param("batch".into()), Dim::Fixed(2), Dim::Unknown],
        );
        model(g.build(), "test", "1", &[("k", "v")])
    }

    #[test]
    fn round_trips_and_summarises() {
        let m = tiny();
        let bytes = m.encode_to_vec();
        assert_eq!(ModelProto::decode(bytes.as_slice()).unwrap(), m);
        let info = ModelInfo::from_bytes(&bytes).unwrap();
        assert_eq!(info.ir_version, IR_VERSION);
        assert_eq!(info.onnx_opset(), Some(OPSET));
        assert_eq!(info.producer_name, "test");
        assert_eq!(info.parameters, 4);
        assert_eq!(info.initializers, 2);
        assert_eq!(info.node_count(), 3);
        assert_eq!(info.ops["Split"], 1);
        assert_eq!(info.metadata["k"], "v");
        assert_eq!(info.inputs.len(), 1);
        assert_eq!(
            info.inputs[0].shape.as_ref().unwrap(),
            &[Dim::Param("batch".into()), Dim::Fixed(2), Dim::Fixed(4)]
        );
        assert_eq!(info.outputs[0].model_shape(), vec![None, Some(2), None]);
        assert_eq!(info.inputs[0].elem_type, "FLOAT");
    }

    #[test]
    fn proto2_wire_format() {
        // dims (field 1) unpacked: tag byte 0x08 per element; raw_data field 9 (0x4a).
        let t = tensor_f32("", &[2, 3], &[0.0; 6]);
        let b = t.encode_to_vec();
        assert_eq!(&b[..4], &[0x08, 2, 0x08, 3]);
        assert!(b.windows(2).any(|w| w == [0x4a, 24]));
        // An INT attribute with value 0 is still written (has_i).
        let a = attr_int("ceil_mode", 0);
        assert!(a.encode_to_vec().windows(2).any(|w| w == [0x18, 0]));
    }

    #[test]
    fn rejects_garbage_and_missing_files() {
        assert!(matches!(
            ModelInfo::from_bytes(&[0xff, 0xff, 0xff]),
            Err(OnnxError::Decode(_))
        ));
        assert!(matches!(
            ModelInfo::from_bytes(&[]),
            Err(OnnxError::NoGraph)
        ));
        let err = ModelInfo::read("/nonexistent/model.onnx").unwrap_err();
        assert!(err.to_string().contains("/nonexistent/model.onnx"), "{err}");
    }

    #[test]
    fn initializer_inputs_are_not_model_inputs() {
        let mut m = tiny();
        let g = m.graph.as_mut().unwrap();
        g.input.push(value_info_f32("w", &[Dim::Fixed(1)]));
        let info = ModelInfo::from_proto(&m).unwrap();
        assert_eq!(info.inputs.len(), 1);
    }
}
