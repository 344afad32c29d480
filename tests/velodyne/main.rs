//! The Velodyne decoder on the real captures in `../shared/data/velodyne`: packets, product
//! bytes, rotations, lost packets ([`captures`]), point by point against the
//! `velodyne-decoder` reference ([`oracle`]), captures replayed over loopback UDP
//! ([`replay`]), and simulated captures of our packet writer read by the reference
//! ([`writer`]); `cyolo background` learning the static capture ([`background`]).

mod background;
mod captures;
mod common;
#[path = "../common/input.rs"]
mod input;
mod oracle;
mod pose;
mod replay;
mod writer;
