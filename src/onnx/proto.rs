//! The `prost` messages of the ONNX subset this crate reads and writes, generated at
//! build time from [`proto/onnx/onnx_subset.proto`](../../../proto/onnx/onnx_subset.proto)
//! (protox + prost, as for the gRPC messages). Field numbers are ONNX's; fields we never
//! use are left out (decoding skips unknown fields, so any model still parses).

include!(concat!(env!("OUT_DIR"), "/onnx.rs"));

pub use attribute_proto::AttributeType;
pub use tensor_proto::DataType;
