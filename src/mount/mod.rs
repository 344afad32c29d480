//! Pure sensor-mounting geometry, with no network and no live state: where a sensor sits
//! and how it is tilted ([`pose`]: the rigid transform from a sensor's frame into the
//! detector's), and the ground plane of a cloud with the pose that levels it
//! ([`ground`]). The live sensors ([`crate::sensor`]) apply these to their rotations;
//! `cyolo ground` proposes a pose from a recorded cloud.
//!
//! * [`pose`]: a sensor's extrinsic (translation + roll / pitch / yaw, or a 4×4 matrix);
//! * [`ground`]: RANSAC ground-plane estimate that proposes a pose.

pub mod ground;
pub mod pose;

pub use ground::{GroundConfig, GroundError, GroundPlane};
pub use pose::{Pose, PoseError};
