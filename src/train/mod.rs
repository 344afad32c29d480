//! The Burn trainer (cargo feature `train`): the Complex-YOLOv1 network, its ONNX
//! exporter, the KITTI-format dataset with targets, the YOLO + Euler loss, and the
//! training loop.
//!
//! | module | concept |
//! |--------|---------|
//! | [`net`] | network modules and the `#[derive(Config)]` model config |
//! | [`average`] | the element-wise mean of several checkpoints (a "model soup") |
//! | [`export`] | Burn module → ONNX model with `complex_yolo` metadata |
//! | [`data`] | KITTI-format dataset → BEV tensors, targets, augmentation, loader |
//! | [`loss`] | L = L_YOLO + L_Euler |
//! | [`trainer`] | the training loop, checkpoints, logs, validation, export of the best epoch |

pub mod average;
pub mod data;
pub mod export;
pub mod loss;
pub mod net;
pub mod trainer;
