//! # complex-yolo
//!
//! Real-time 3D object detection on LiDAR point clouds after *Complex YOLOv1*:
//! raw Velodyne frame → bird's-eye-view map → CSP/DCA/BNCA network (ONNX Runtime) →
//! Euler Region Proposal decode → rotated NMS → oriented 3D boxes.
//!
//! ## Module map
//!
//! Bottom to top; a module imports only from rows above it.
//!
//! | row | module | concept |
//! |-----|--------|---------|
//! | 1 | [`geometry`] | rotated BEV boxes, polygon IoU, 3D IoU |
//! | 1 | [`pointcloud`] | raw frame bytes → validated points; files of other formats known by their magic and refused |
//! | 1 | [`model`] | the model-file metadata contract |
//! | 1 | [`onnx`] | ONNX protobuf messages: read any model file, write ours; fast forms of slow operators ([`onnx::functions`]); INT8 QDQ rewriting ([`onnx::quantize`]) from calibrated activation ranges ([`onnx::calibrate`]) |
//! | 1 | [`auth`] | optional API keys: the hashed key file, constant-time check, roles |
//! | 1 | [`tls`] | TLS for HTTP and gRPC: PEM certificate and key, checked at start (rustls) |
//! | 1 | [`velodyne`] | Velodyne UDP packets, pcap captures, rotations (HDL-32E, VLP-16, VLP-32C, HDL-64E); writing packets and captures |
//! | 2 | [`kitti`] | KITTI labels, calibration and dataset layout (object and tracking benchmarks) |
//! | 2 | [`mount`] | sensor mounting geometry: pose (extrinsic), ground-plane fit, cover (the views of a rotation the detector runs and the regions they cover) |
//! | 2 | [`bev`] | points → `[3, rows, cols]` tensor (scalar and SIMD) |
//! | 2 | [`erpn`] | head tensors → boxes → NMS → 3D |
//! | 2 | [`background`] | a fixed sensor's learned static scene: per laser × azimuth bin, foreground / background points, state file |
//! | 3 | [`cluster`] | objects from foreground points: ground removed, BEV connected components (linked across gaps that grow with range), L-shape boxes, class by size (refined by a track's speed), those no detection explains |
//! | 3 | [`engine`] | the inference seam ([`engine::Backend`], errors, settings), the ONNX Runtime backend (`engine/ort.rs`), a deterministic fake, inference workers |
//! | 4 | [`render`] | BEV and camera pictures with boxes |
//! | 4 | [`synth`] | simulated LiDAR street scenes (HDL-64E, HDL-32E, VLP-32C, VLP-16, or any spinning lidar from a YAML sensor spec) in KITTI format, from a car's roof or a roadside pole (all-round labels); sequences as a live sensor's capture |
//! | 5 | [`pipeline`] | the one way from points to boxes (BEV → backend → decode): a served frame end to end, with stage timings, recording every outcome; [`pipeline::Detector`] on the calling thread for the offline tools |
//! | 5 | [`track`] | multi-object tracking: constant-velocity Kalman filter, optimal assignment (per class; a cluster's guessed class may continue a larger class's track), track life cycle (kept through a fixed sensor's blind disc), MOT metrics |
//! | 5 | [`zone`] | counting zones over tracks: polygons and lines, events, counts, hot-reloaded file checked against the model's classes, the sensors and their coverage |
//! | 6 | [`metrics`] | Prometheus registry |
//! | 6 | [`sensor`] | live sensors: UDP packets → rotations → pose ([`mount`]) → the pipeline, newest first; silence; the regions their detectors cover; a fixed sensor's learned background ([`background`]) and cluster objects ([`cluster`]) beside the network's (`background=learn`); pcap replay; which instance of a site serves which sensor (`--shard`, rendezvous hashing) |
//! | 6 | [`reload`] | hot model reload: load, check, warm up, swap with no frame failing |
//! | 6 | [`eval`] | KITTI AP (BEV/3D/2D, R11/R40), the operating point at the serving scores (by range and heading) and the rule that chooses them, the thesis's tables, PR curves |
//! | 7 | [`http`] | axum REST API: wire types, frame routes, probes and admin, the OpenAPI document and route list |
//! | 7 | [`grpc`] | tonic gRPC API: unary, bidirectional stream, health, reflection |
//! | 7 | [`publish`] | MQTT publishing of each sensor's tracks, zone events, counts and status: topic layout, versioned JSON messages, bounded queue, reconnecting client |
//! | 7 | `train` | Burn network, loss, trainer and exporter (feature `train`) |
//! | 8 | [`service`] | the served stack from one config: engine, metrics, pipeline, HTTP, gRPC, sensors and the MQTT publisher |
//! | 9 | [`loadtest`] | the served stack on loopback driven by simulated HTTP, gRPC and UDP sensors, open or closed loop: HDR latency, drops by cause, capacity search, the report; the one recorder of the measuring tools |
//!
//! The `cyolo` binary (`src/main.rs`, `src/cli/`) is a thin layer of commands over these.

#![warn(missing_docs)]

pub mod auth;
pub mod geometry;
pub mod model;
pub mod onnx;
pub mod pointcloud;
pub mod tls;
pub mod velodyne;

pub mod background;
pub mod bev;
pub mod erpn;
pub mod kitti;
pub mod mount;

pub mod cluster;
pub mod engine;

pub mod render;
pub mod synth;

pub mod pipeline;
pub mod track;
pub mod zone;

pub mod eval;
pub mod metrics;
pub mod reload;
pub mod sensor;

pub mod grpc;
pub mod http;
pub mod publish;
#[cfg(feature = "train")]
pub mod train;

pub mod service;

pub mod loadtest;
