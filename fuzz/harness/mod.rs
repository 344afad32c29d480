//! The fuzz harness: one `pub fn <target>(data: &[u8])` per fuzz target, each in its own
//! module of this folder.
//!
//! Shared by the libFuzzer targets in `fuzz/fuzz_targets/` (`#[path = "../harness/mod.rs"]`)
//! and by the stable replay test `tests/fuzz_replay.rs`, which runs every seed and every
//! regression file through the same functions in a plain `cargo test`.
//!
//! Every function uses only the public API of `complex_yolo`. Bad input must come back
//! as an error from the library; a panic here is a bug: either an invariant the
//! function asserts (the message says which) or a panic inside the library.

#![allow(dead_code)] // each fuzz target uses one of the functions

mod erpn_decode;
mod grpc_detect;
mod http_detect;
mod kitti;
mod model_meta;
mod pointcloud_bev;
mod served;
mod velodyne_packet;

#[allow(unused_imports)] // each fuzz target uses one of them, the replay test all
pub use self::{
    erpn_decode::erpn_decode,
    grpc_detect::grpc_detect,
    http_detect::http_detect,
    kitti::{kitti_calib, kitti_label},
    model_meta::model_meta,
    pointcloud_bev::pointcloud_bev,
    served::{MAX_MESSAGE_BYTES, MAX_POINTS},
    velodyne_packet::velodyne_packet,
};

/// Byte `i` of `bytes`, 0 past the end.
fn byte(bytes: &[u8], i: usize) -> u8 {
    bytes.get(i).copied().unwrap_or(0)
}
