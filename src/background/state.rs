//! The background state file: a small versioned binary format, little-endian.
//!
//! | field | type |
//! |-------|------|
//! | magic | 8 bytes, [`MAGIC`] |
//! | format version | u32, [`FORMAT_VERSION`] |
//! | sensor name length, name | u8, UTF-8 bytes (`vlp-16`, …) |
//! | lasers, bins, window | u32 each |
//! | rotations | u64 |
//! | first time, last time | f64 each (s) |
//! | per cell: far, near, candidate far, candidate near | f32 each |
//! | per cell: candidate since | f64 |
//! | per cell: rotations seen | u32 |
//! | per cell: ring position | u8 |
//! | per cell: [`WINDOW`] × (nearest, farthest) observations | f32 each |
//! | checksum | u64, FNV-1a of every byte before it |
//!
//! A file of another sensor, laser count, bin count or window is refused
//! ([`BackgroundError::Mismatch`]), as is one that is cut short, has trailing bytes, a bad
//! checksum or impossible values ([`BackgroundError::Corrupt`]). The settings other than the
//! bin count are not stored: the configuration given to [`BackgroundModel::load`] applies.
//! [`BackgroundModel::save`] writes a temporary file next to the target and renames it, so a
//! crash never leaves half a file.

use super::{BackgroundConfig, BackgroundError, BackgroundModel, Cell, WINDOW};
use crate::velodyne::SensorType;
use std::path::Path;

/// The first bytes of a state file.
pub const MAGIC: [u8; 8] = *b"CYOLOBG\0";
/// The version of the format this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// FNV-1a, 64 bits.
pub(super) fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

impl BackgroundModel {
    /// The state as bytes (the format in the [module docs](self)).
    pub fn to_bytes(&self) -> Vec<u8> {
        let n = self.cells.len();
        let mut b = Vec::with_capacity(64 + n * (29 + WINDOW * 8));
        b.extend_from_slice(&MAGIC);
        b.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        let name = self.sensor.name().as_bytes();
        b.push(name.len() as u8);
        b.extend_from_slice(name);
        for v in [self.lasers, self.config.bins, WINDOW] {
            b.extend_from_slice(&(v as u32).to_le_bytes());
        }
        b.extend_from_slice(&self.rotations.to_le_bytes());
        b.extend_from_slice(&self.first_time.to_le_bytes());
        b.extend_from_slice(&self.last_time.to_le_bytes());
        for c in &self.cells {
            for v in [c.far, c.near, c.cand_far, c.cand_near] {
                b.extend_from_slice(&v.to_le_bytes());
            }
            b.extend_from_slice(&c.cand_since.to_le_bytes());
            b.extend_from_slice(&c.seen.to_le_bytes());
        }
        b.extend_from_slice(&self.ring_pos);
        for o in &self.window {
            b.extend_from_slice(&o[0].to_le_bytes());
            b.extend_from_slice(&o[1].to_le_bytes());
        }
        let sum = fnv1a(&b);
        b.extend_from_slice(&sum.to_le_bytes());
        b
    }

    /// Restores a model of `sensor` with `config` from bytes; `path` names the source in
    /// errors.
    pub fn from_bytes(
        bytes: &[u8],
        sensor: SensorType,
        config: BackgroundConfig,
        path: &str,
    ) -> Result<Self, BackgroundError> {
        let corrupt = |what: &str| BackgroundError::Corrupt {
            path: path.into(),
            what: what.into(),
        };
        if bytes.len() < MAGIC.len() || bytes[..MAGIC.len()] != MAGIC {
            return Err(BackgroundError::NotAStateFile(path.into()));
        }
        let mut r = Reader {
            bytes,
            pos: MAGIC.len(),
        };
        let version = r.u32().ok_or_else(|| corrupt("cut short in the header"))?;
        if version != FORMAT_VERSION {
            return Err(BackgroundError::Version {
                path: path.into(),
                found: version,
            });
        }
        if bytes.len() < 8 + r.pos {
            return Err(corrupt("cut short in the header"));
        }
        let (body, tail) = bytes.split_at(bytes.len() - 8);
        let stored = u64::from_le_bytes(tail.try_into().expect("8 bytes"));
        let short = || corrupt("cut short in the header");
        let name_len = r.u8().ok_or_else(short)? as usize;
        let name = r.take(name_len).ok_or_else(short)?;
        let name = String::from_utf8_lossy(name).into_owned();
        let lasers = r.u32().ok_or_else(short)? as usize;
        let bins = r.u32().ok_or_else(short)? as usize;
        let window = r.u32().ok_or_else(short)? as usize;
        let mut model = BackgroundModel::new(sensor, config)?;
        if name != sensor.name()
            || lasers != model.lasers
            || bins != config.bins
            || window != WINDOW
        {
            return Err(BackgroundError::Mismatch {
                path: path.into(),
                found: format!("{name} with {lasers} lasers, {bins} bins, window {window}"),
                expected: format!(
                    "{} with {} lasers, {} bins, window {WINDOW}",
                    sensor.name(),
                    model.lasers,
                    config.bins
                ),
            });
        }
        let n = model.cells.len();
        let expected_len = r.pos + 24 + n * (28 + 1 + WINDOW * 8) + 8;
        if bytes.len() != expected_len {
            return Err(corrupt(&format!(
                "{} bytes, the layout needs {expected_len}",
                bytes.len()
            )));
        }
        if fnv1a(body) != stored {
            return Err(corrupt("checksum mismatch"));
        }
        let err = || corrupt("cut short");
        model.rotations = r.u64().ok_or_else(err)?;
        model.first_time = r.f64().ok_or_else(err)?;
        model.last_time = r.f64().ok_or_else(err)?;
        for c in &mut model.cells {
            let mut f = [0.0f32; 4];
            for v in &mut f {
                *v = r.f32().ok_or_else(err)?;
            }
            *c = Cell {
                far: f[0],
                near: f[1],
                cand_far: f[2],
                cand_near: f[3],
                cand_since: r.f64().ok_or_else(err)?,
                seen: r.u32().ok_or_else(err)?,
            };
            let ranges_ok = f.iter().all(|v| !v.is_nan() && *v >= 0.0) && c.near <= c.far;
            if !ranges_ok || c.cand_since.is_nan() {
                return Err(corrupt("a cell holds an impossible range"));
            }
        }
        model.ring_pos.copy_from_slice(r.take(n).ok_or_else(err)?);
        if model.ring_pos.iter().any(|&p| p as usize >= WINDOW) {
            return Err(corrupt("a ring position is out of range"));
        }
        for o in &mut model.window {
            *o = [r.f32().ok_or_else(err)?, r.f32().ok_or_else(err)?];
            if o.iter().any(|v| v.is_nan()) {
                return Err(corrupt("an observation is NaN"));
            }
        }
        Ok(model)
    }

    /// Writes the state to `path` (through a temporary file and a rename).
    pub fn save(&self, path: &Path) -> Result<(), BackgroundError> {
        let io = |source| BackgroundError::Io {
            path: path.display().to_string(),
            source,
        };
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(".tmp");
        std::fs::write(&tmp, self.to_bytes()).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// Reads a state file written by [`Self::save`] for `sensor` with `config`.
    pub fn load(
        path: &Path,
        sensor: SensorType,
        config: BackgroundConfig,
    ) -> Result<Self, BackgroundError> {
        let bytes = std::fs::read(path).map_err(|source| BackgroundError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_bytes(&bytes, sensor, config, &path.display().to_string())
    }
}

/// A cursor over the file's bytes.
struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let s = self.bytes.get(self.pos..self.pos.checked_add(n)?)?;
        self.pos += n;
        Some(s)
    }
    fn u8(&mut self) -> Option<u8> {
        Some(self.take(1)?[0])
    }
    fn u32(&mut self) -> Option<u32> {
        Some(u32::from_le_bytes(self.take(4)?.try_into().ok()?))
    }
    fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }
    fn f32(&mut self) -> Option<f32> {
        Some(f32::from_le_bytes(self.take(4)?.try_into().ok()?))
    }
    fn f64(&mut self) -> Option<f64> {
        Some(f64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }
}
