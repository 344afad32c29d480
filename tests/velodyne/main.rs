//! The Velodyne decoder on the real captures in `../shared/data/velodyne`: packets, product
//! bytes, rotations, lost packets ([`captures`]), point by point against the
//! `velodyne-decoder` reference ([`oracle`]), and captures replayed over loopback UDP
//! ([`replay`]).

mod captures;
mod common;
#[path = "../common/input.rs"]
mod input;
mod oracle;
mod pose;
mod replay;
