//! Raw LiDAR frames: bytes → validated points.
//!
//! A frame is the KITTI / Velodyne `.bin` layout: consecutive little-endian `f32`
//! records `x, y, z, reflectance`, 16 bytes a point, in the LiDAR frame (x forward,
//! y left, z up, metres; reflectance 0..1). The same bytes arrive as an HTTP body
//! (`application/octet-stream`), a gRPC message or a file.
//!
//! [`parse`] validates a frame without panicking on any input ([`check_points`] applies
//! the same limits to points decoded elsewhere, a live sensor's rotation):
//! - empty input, a length that is not a multiple of 16, or more points than the
//!   caller's limit are rejected with a [`FrameError`] that says what is wrong;
//! - points with any non-finite field (NaN, ±∞) are dropped and counted in
//!   [`ParsedFrame::dropped`].
//!
//! When the bytes are 4-byte aligned and every point is finite, the returned frame
//! borrows them (zero-copy, [`Cow::Borrowed`]); otherwise it owns a copy of the finite
//! points.
//!
//! # Endianness
//!
//! The wire format is little-endian. On a little-endian target (x86-64, AArch64: every
//! target this crate ships for) [`Point`] has exactly the wire layout and the zero-copy
//! path is used. On a big-endian target the zero-copy path is compiled out and every
//! frame is decoded field by field with `f32::from_le_bytes` (an owned copy), so the
//! results are the same, only slower.

use std::borrow::Cow;
use std::path::{Path, PathBuf};

/// Bytes of one point record on the wire.
pub const POINT_BYTES: usize = 16;

/// One LiDAR return: position in metres (LiDAR frame) and reflectance.
///
/// `#[repr(C)]` with four `f32`s: on little-endian targets the in-memory layout is
/// the KITTI `.bin` record, so a frame's bytes can be viewed as `&[Point]` directly.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Point {
    /// Forward, metres.
    pub x: f32,
    /// Left, metres.
    pub y: f32,
    /// Up, metres.
    pub z: f32,
    /// Reflectance, nominally 0..1.
    pub r: f32,
}

impl Point {
    /// A point from its four fields.
    pub const fn new(x: f32, y: f32, z: f32, r: f32) -> Self {
        Point { x, y, z, r }
    }

    /// True when all four fields are finite (no NaN, no ±∞).
    #[inline]
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.z.is_finite() && self.r.is_finite()
    }

    /// Decodes one 16-byte little-endian record.
    #[inline]
    fn from_le_record(rec: &[u8; POINT_BYTES]) -> Self {
        let f = |i: usize| f32::from_le_bytes([rec[i], rec[i + 1], rec[i + 2], rec[i + 3]]);
        Point::new(f(0), f(4), f(8), f(12))
    }
}

/// A parsed frame: its finite points and how many non-finite ones were dropped.
#[derive(Debug, Clone, PartialEq)]
pub struct ParsedFrame<'a> {
    /// The finite points, borrowed from the input bytes when possible.
    pub points: Cow<'a, [Point]>,
    /// Points dropped because a field was NaN or infinite.
    pub dropped: usize,
}

impl ParsedFrame<'_> {
    /// Number of (kept) points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when no point was kept (every point was non-finite).
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// True when the points borrow the input bytes (the zero-copy path).
    pub fn is_borrowed(&self) -> bool {
        matches!(self.points, Cow::Borrowed(_))
    }

    /// Detaches the frame from the input bytes (copies only when borrowed).
    pub fn into_owned(self) -> ParsedFrame<'static> {
        ParsedFrame {
            points: Cow::Owned(self.points.into_owned()),
            dropped: self.dropped,
        }
    }
}

/// Why a frame was rejected.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// The input has no bytes.
    #[error(
        "frame is empty: expected {POINT_BYTES}-byte records x, y, z, reflectance (f32 little-endian)"
    )]
    Empty,
    /// The input length is not a whole number of 16-byte records.
    #[error(
        "frame length {len} bytes is not a multiple of {POINT_BYTES} (x, y, z, reflectance as f32)"
    )]
    BadLength {
        /// Length of the input, bytes.
        len: usize,
    },
    /// The frame holds more points than allowed.
    #[error("frame has {points} points, more than the limit of {max}")]
    TooManyPoints {
        /// Points in the frame.
        points: usize,
        /// The configured limit.
        max: usize,
    },
    /// A frame file could not be read.
    #[error("cannot read frame file {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
}

/// Parses and validates one frame of little-endian `x, y, z, r` f32 records.
///
/// Returns a borrowed frame when `bytes` is 4-byte aligned (on a little-endian
/// target) and every point is finite; otherwise an owned copy of the finite points,
/// with the non-finite ones counted in [`ParsedFrame::dropped`].
///
/// # Errors
///
/// [`FrameError::Empty`] for no bytes, [`FrameError::BadLength`] when the length is
/// not a multiple of 16, [`FrameError::TooManyPoints`] when it holds more than
/// `max_points` points (non-finite ones included).
pub fn parse(bytes: &[u8], max_points: usize) -> Result<ParsedFrame<'_>, FrameError> {
    if bytes.is_empty() {
        return Err(FrameError::Empty);
    }
    if !bytes.len().is_multiple_of(POINT_BYTES) {
        return Err(FrameError::BadLength { len: bytes.len() });
    }
    let n = bytes.len() / POINT_BYTES;
    if n > max_points {
        return Err(FrameError::TooManyPoints {
            points: n,
            max: max_points,
        });
    }
    #[cfg(target_endian = "little")]
    if let Ok(points) = bytemuck::try_cast_slice::<u8, Point>(bytes) {
        return Ok(keep_finite(points));
    }
    // Unaligned input (or a big-endian target): decode record by record.
    let mut kept = Vec::with_capacity(n);
    for rec in bytes.chunks_exact(POINT_BYTES) {
        let rec: &[u8; POINT_BYTES] = rec.try_into().expect("chunks_exact yields 16 bytes");
        let p = Point::from_le_record(rec);
        if p.is_finite() {
            kept.push(p);
        }
    }
    let dropped = n - kept.len();
    Ok(ParsedFrame {
        points: Cow::Owned(kept),
        dropped,
    })
}

/// The checks [`parse`] applies to bytes, for points already decoded (a sensor's rotation):
/// none or more than `max_points` is a [`FrameError`]; non-finite points are dropped and
/// counted. Borrows `points` when every one is finite.
pub fn check_points(points: &[Point], max_points: usize) -> Result<ParsedFrame<'_>, FrameError> {
    if points.is_empty() {
        return Err(FrameError::Empty);
    }
    if points.len() > max_points {
        return Err(FrameError::TooManyPoints {
            points: points.len(),
            max: max_points,
        });
    }
    Ok(keep_finite(points))
}

/// The finite points of `points` (borrowed when every one is) and how many were not.
fn keep_finite(points: &[Point]) -> ParsedFrame<'_> {
    let dropped = points.iter().filter(|p| !p.is_finite()).count();
    let points = match dropped {
        0 => Cow::Borrowed(points),
        _ => Cow::Owned(points.iter().copied().filter(Point::is_finite).collect()),
    };
    ParsedFrame { points, dropped }
}

/// Reads a KITTI `.bin` file: its finite points (non-finite ones are dropped).
///
/// # Errors
///
/// [`FrameError::Io`] when the file cannot be read, and the errors of [`parse`]
/// (there is no point limit).
pub fn read_bin(path: impl AsRef<Path>) -> Result<Vec<Point>, FrameError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| FrameError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(parse(&bytes, usize::MAX)?.points.into_owned())
}

/// Encodes points as a frame: little-endian `x, y, z, r` f32 records, 16 bytes each.
pub fn to_bytes(points: &[Point]) -> Vec<u8> {
    #[cfg(target_endian = "little")]
    {
        bytemuck::cast_slice(points).to_vec()
    }
    #[cfg(not(target_endian = "little"))]
    {
        let mut out = Vec::with_capacity(points.len() * POINT_BYTES);
        for p in points {
            for v in [p.x, p.y, p.z, p.r] {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const KITTI: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/kitti");

    fn sample() -> Vec<Point> {
        vec![
            Point::new(1.0, 2.0, 3.0, 0.5),
            Point::new(-4.5, 0.25, -1.75, 0.0),
            Point::new(40.0, -40.0, 1.25, 1.0),
        ]
    }

    /// Little-endian bytes written by hand, independent of [`to_bytes`].
    fn le_bytes(points: &[[f32; 4]]) -> Vec<u8> {
        points
            .iter()
            .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
            .collect()
    }

    /// A 4-byte aligned copy of `bytes`, shifted by `offset` bytes from alignment.
    fn placed(bytes: &[u8], offset: usize) -> (Vec<u32>, usize) {
        let mut store = vec![0u32; bytes.len() / 4 + 2];
        let raw: &mut [u8] = bytemuck::cast_slice_mut(&mut store);
        raw[offset..offset + bytes.len()].copy_from_slice(bytes);
        (store, offset)
    }

    #[test]
    fn aligned_finite_input_is_borrowed() {
        let pts = sample();
        let bytes = to_bytes(&pts);
        let (store, off) = placed(&bytes, 0);
        let raw: &[u8] = bytemuck::cast_slice(&store);
        let frame = parse(&raw[off..off + bytes.len()], 10).unwrap();
        assert_eq!(frame.dropped, 0);
        assert_eq!(&*frame.points, &pts[..]);
        if cfg!(target_endian = "little") {
            assert!(frame.is_borrowed());
            assert_eq!(frame.points.as_ptr() as *const u8, raw.as_ptr());
        }
    }

    #[test]
    fn decoded_points_get_the_checks_of_bytes() {
        let mut pts = sample();
        let frame = check_points(&pts, 3).unwrap();
        assert!(frame.is_borrowed() && frame.dropped == 0);
        assert!(matches!(check_points(&[], 3), Err(FrameError::Empty)));
        assert!(matches!(
            check_points(&pts, 2),
            Err(FrameError::TooManyPoints { points: 3, max: 2 })
        ));
        pts[1].y = f32::NAN;
        let frame = check_points(&pts, 3).unwrap();
        assert_eq!((frame.dropped, frame.points.len()), (1, 2));
        let bytes = to_bytes(&pts);
        let parsed = parse(&bytes, 3).unwrap();
        assert_eq!(
            (parsed.dropped, parsed.points),
            (frame.dropped, frame.points)
        );
    }

    #[test]
    fn unaligned_input_is_copied_exactly() {
        let pts = sample();
        let bytes = le_bytes(&[
            [1.0, 2.0, 3.0, 0.5],
            [-4.5, 0.25, -1.75, 0.0],
            [40.0, -40.0, 1.25, 1.0],
        ]);
        for off in 1..4 {
            let (store, off) = placed(&bytes, off);
            let raw: &[u8] = bytemuck::cast_slice(&store);
            let frame = parse(&raw[off..off + bytes.len()], 3).unwrap();
            assert!(!frame.is_borrowed(), "offset {off} must take the copy path");
            assert_eq!(frame.dropped, 0);
            assert_eq!(&*frame.points, &pts[..]);
        }
    }

    #[test]
    fn non_finite_points_are_dropped_and_counted() {
        let rows = [
            [1.0, 2.0, 3.0, 0.5],
            [f32::NAN, 0.0, 0.0, 0.0],
            [0.0, f32::INFINITY, 0.0, 0.0],
            [0.0, 0.0, f32::NEG_INFINITY, 0.0],
            [0.0, 0.0, 0.0, f32::NAN],
            [7.0, 8.0, 9.0, 0.1],
        ];
        let bytes = le_bytes(&rows);
        let want = [
            Point::new(1.0, 2.0, 3.0, 0.5),
            Point::new(7.0, 8.0, 9.0, 0.1),
        ];
        for off in 0..4 {
            let (store, off) = placed(&bytes, off);
            let raw: &[u8] = bytemuck::cast_slice(&store);
            let frame = parse(&raw[off..off + bytes.len()], 6).unwrap();
            assert!(!frame.is_borrowed());
            assert_eq!(frame.dropped, 4, "offset {off}");
            assert_eq!(&*frame.points, &want[..]);
        }
        // Every point non-finite: an empty frame, not an error.
        let bytes = le_bytes(&[[f32::NAN; 4]]);
        let frame = parse(&bytes, 1).unwrap();
        assert!(frame.is_empty());
        assert_eq!(frame.dropped, 1);
    }

    #[test]
    fn rejects_empty_input() {
        assert!(matches!(parse(&[], 10), Err(FrameError::Empty)));
        assert!(parse(&[], 10).unwrap_err().to_string().contains("empty"));
    }

    #[test]
    fn rejects_partial_records_naming_the_length() {
        for len in [1, 15, 17, 33] {
            let bytes = vec![0u8; len];
            let err = parse(&bytes, 100).unwrap_err();
            assert!(matches!(err, FrameError::BadLength { len: l } if l == len));
            assert!(err.to_string().contains(&len.to_string()), "{err}");
        }
    }

    #[test]
    fn rejects_too_many_points_naming_both() {
        let bytes = to_bytes(&sample());
        let err = parse(&bytes, 2).unwrap_err();
        assert!(matches!(
            err,
            FrameError::TooManyPoints { points: 3, max: 2 }
        ));
        let msg = err.to_string();
        assert!(msg.contains('3') && msg.contains('2'), "{msg}");
        assert_eq!(parse(&bytes, 3).unwrap().len(), 3);
    }

    #[test]
    fn to_bytes_is_little_endian_records() {
        let pts = sample();
        let bytes = to_bytes(&pts);
        assert_eq!(bytes.len(), pts.len() * POINT_BYTES);
        assert_eq!(&bytes[..4], &1.0f32.to_le_bytes());
        assert_eq!(&bytes[16 + 8..16 + 12], &(-1.75f32).to_le_bytes());
        assert_eq!(&*parse(&bytes, 3).unwrap().points, &pts[..]);
    }

    #[test]
    fn reads_real_kitti_frames() {
        let path = format!("{KITTI}/training/velodyne/000000.bin");
        let pts = read_bin(&path).unwrap();
        let len = std::fs::metadata(&path).unwrap().len() as usize;
        assert_eq!(pts.len(), len / POINT_BYTES);
        assert!(pts.len() > 100_000);
        assert!(pts.iter().all(Point::is_finite));
        assert!(pts.iter().all(|p| (0.0..=1.0).contains(&p.r)));
        // Round trip through the wire format.
        let bytes = to_bytes(&pts);
        assert_eq!(bytes, std::fs::read(&path).unwrap());
    }

    #[test]
    fn read_bin_reports_missing_file() {
        let err = read_bin("/nonexistent/000000.bin").unwrap_err();
        assert!(matches!(err, FrameError::Io { .. }));
        assert!(err.to_string().contains("/nonexistent/000000.bin"), "{err}");
    }
}
