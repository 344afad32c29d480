//! The two choices a roadside sensor's spec names by word: whether it learns its
//! background (`background=`) and what becomes of pedestrian and cyclist boxes on that
//! background (`static_vru=`).

use serde::{Deserialize, Serialize};
use std::str::FromStr;

/// Whether a sensor learns its static background (`background=` of its spec).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum BackgroundMode {
    /// The network alone (the default).
    #[default]
    Off,
    /// Learn the background; clusters of foreground points join the network's detections.
    Learn,
}

impl BackgroundMode {
    /// `off` or `learn`.
    pub fn as_str(self) -> &'static str {
        match self {
            BackgroundMode::Off => "off",
            BackgroundMode::Learn => "learn",
        }
    }
}

impl std::fmt::Display for BackgroundMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A `background=` value that names no mode.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("background {0:?}: expected learn or off")]
pub struct BadMode(pub String);

impl FromStr for BackgroundMode {
    type Err = BadMode;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "off" => Ok(BackgroundMode::Off),
            "learn" => Ok(BackgroundMode::Learn),
            _ => Err(BadMode(s.to_string())),
        }
    }
}

/// What becomes of the network's `Pedestrian` and `Cyclist` boxes that sit on learned
/// background (`static_vru=` of a sensor's spec). A walker or a rider is part of the
/// background only after standing still for `bg_absorb_s`, or when it stood there before
/// the background was learned; a small box on background is otherwise furniture (a
/// bollard, a sign post, a bin).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StaticVru {
    /// Drop both (the default).
    #[default]
    Drop,
    /// Keep both, marked static.
    Keep,
    /// Keep a static pedestrian whose points look like a person standing (someone
    /// waiting at a crossing since before the background was learned; see
    /// [`super::standing`]), marked static; drop the other static pedestrians and every
    /// static cyclist.
    Pedestrians,
}

impl StaticVru {
    /// Whether a static network box of `class` is dropped; `standing` tells whether its
    /// points look like a person standing (asked only where it matters).
    pub fn drops(self, class: &str, standing: impl FnOnce() -> bool) -> bool {
        match (self, class) {
            (StaticVru::Drop, "Pedestrian" | "Cyclist") | (StaticVru::Pedestrians, "Cyclist") => {
                true
            }
            (StaticVru::Pedestrians, "Pedestrian") => !standing(),
            _ => false,
        }
    }
}

impl FromStr for StaticVru {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "drop" => Ok(StaticVru::Drop),
            "keep" => Ok(StaticVru::Keep),
            "pedestrians" => Ok(StaticVru::Pedestrians),
            _ => Err(format!(
                "static_vru {s:?}: expected drop, keep or pedestrians"
            )),
        }
    }
}
