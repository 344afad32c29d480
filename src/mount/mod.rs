//! Pure sensor-mounting geometry, with no network and no live state: where a sensor sits
//! and how it is tilted ([`pose`]: the rigid transform from a sensor's frame into the
//! detector's), and the ground plane of a cloud with the pose that levels it
//! ([`ground`]), and which views of a rotation its detector looks at ([`cover`]). The live sensors ([`crate::sensor`]) apply these to their rotations;
//! `cyolo ground` proposes a pose from a recorded cloud.
//!
//! * [`pose`]: a sensor's extrinsic (translation + roll / pitch / yaw, or a 4×4 matrix);
//! * [`ground`]: RANSAC ground-plane estimate that proposes a pose;
//! * [`cover`]: `front` (the model's region ahead) or `surround` (ahead and behind, the
//!   points turned by 180°), and the regions each view covers in the sensor frame.

pub mod cover;
pub mod ground;
pub mod pose;

pub use cover::{Cover, CoverError, View};
pub use ground::{GroundConfig, GroundError, GroundPlane};
pub use pose::{Pose, PoseError};
