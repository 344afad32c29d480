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
//!   [`ParsedFrame::dropped`];
//! - a file of another format that starts with its magic ([`sniff`]: pcap, pcapng, PCD,
//!   LAS, PLY, gzip) is refused as what it is ([`FrameError::NotAFrame`], with the
//!   command that converts it), whatever its length, rather than read as points.
//!   The magics need at least three bytes each and read as no plausible first point
//!   (a first x of |x| < 2e-18 m or > 1e4 m), so a real frame is never taken for one.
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
    /// The input is a file of another format ([`sniff`]), not a frame.
    #[error(
        "this is {}, not a frame of f32 x, y, z, reflectance records: {}",
        .0.name(),
        .0.advice()
    )]
    NotAFrame(Foreign),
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

/// A file format that is not a frame, known by its first bytes ([`sniff`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Foreign {
    /// A classic libpcap capture (`cyolo decode` reads it).
    Pcap,
    /// A pcapng capture.
    Pcapng,
    /// A Point Cloud Library `.pcd` file.
    Pcd,
    /// An ASPRS LAS (or LAZ) file.
    Las,
    /// A PLY file.
    Ply,
    /// gzip-compressed data.
    Gzip,
}

impl Foreign {
    /// What the file is, with an article: `a pcap capture`.
    pub fn name(self) -> &'static str {
        match self {
            Foreign::Pcap => "a pcap capture",
            Foreign::Pcapng => "a pcapng capture",
            Foreign::Pcd => "a PCD point cloud file",
            Foreign::Las => "a LAS point cloud file",
            Foreign::Ply => "a PLY file",
            Foreign::Gzip => "gzip-compressed data",
        }
    }

    /// How to make frames of it.
    pub fn advice(self) -> &'static str {
        match self {
            Foreign::Pcap => {
                "`cyolo decode CAPTURE --sensor-type TYPE --out DIR` writes its rotations as \
                 frames (DIR/000000.bin, ...)"
            }
            Foreign::Pcapng => {
                "convert it to classic pcap (`editcap -F pcap IN.pcapng OUT.pcap`), then \
                 `cyolo decode OUT.pcap --sensor-type TYPE --out DIR` writes its rotations as \
                 frames"
            }
            Foreign::Pcd | Foreign::Las | Foreign::Ply => {
                "export its points as little-endian f32 x, y, z, reflectance records (KITTI \
                 .bin), x forward, y left, z up in metres, reflectance 0-1"
            }
            Foreign::Gzip => "decompress it first (`gunzip FILE`) and send what it holds",
        }
    }
}

/// The format `bytes` start with, when it is a known one that is not a frame: the
/// magic and, where the format has them, the version bytes after it.
pub fn sniff(bytes: &[u8]) -> Option<Foreign> {
    let u32_at = |i: usize, le: bool| {
        let b: [u8; 4] = bytes.get(i..i + 4)?.try_into().ok()?;
        Some(if le {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    };
    let u16_at = |i: usize, le: bool| {
        let b: [u8; 2] = bytes.get(i..i + 2)?.try_into().ok()?;
        Some(if le {
            u16::from_le_bytes(b)
        } else {
            u16::from_be_bytes(b)
        })
    };
    // pcap: the magic (µs or ns timestamps) in the writer's byte order, version 2.x.
    let pcap = [true, false].into_iter().any(|le| {
        matches!(u32_at(0, le), Some(0xa1b2_c3d4 | 0xa1b2_3c4d)) && u16_at(4, le) == Some(2)
    });
    // pcapng: a section header block, then its byte-order magic.
    let pcapng = bytes.starts_with(&[0x0a, 0x0d, 0x0d, 0x0a])
        && [true, false]
            .into_iter()
            .any(|le| u32_at(8, le) == Some(0x1a2b_3c4d));
    let pcd = bytes.starts_with(b"# .PCD") || bytes.starts_with(b"VERSION ");
    // LAS: the signature, then version 1.x at byte 24.
    let las = bytes.starts_with(b"LASF") && bytes.get(24) == Some(&1);
    let ply = bytes.starts_with(b"ply\n") || bytes.starts_with(b"ply\r\n");
    // gzip: the magic, deflate, no reserved flag bits.
    let gzip = bytes.len() >= 4 && bytes[..3] == [0x1f, 0x8b, 0x08] && bytes[3] & 0xe0 == 0;
    [
        (pcap, Foreign::Pcap),
        (pcapng, Foreign::Pcapng),
        (pcd, Foreign::Pcd),
        (las, Foreign::Las),
        (ply, Foreign::Ply),
        (gzip, Foreign::Gzip),
    ]
    .into_iter()
    .find_map(|(hit, format)| hit.then_some(format))
}

/// Parses and validates one frame of little-endian `x, y, z, r` f32 records.
///
/// Returns a borrowed frame when `bytes` is 4-byte aligned (on a little-endian
/// target) and every point is finite; otherwise an owned copy of the finite points,
/// with the non-finite ones counted in [`ParsedFrame::dropped`].
///
/// # Errors
///
/// [`FrameError::Empty`] for no bytes, [`FrameError::NotAFrame`] for a file of another
/// format ([`sniff`]), [`FrameError::BadLength`] when the length is not a multiple of 16,
/// [`FrameError::TooManyPoints`] when it holds more than `max_points` points (non-finite
/// ones included).
pub fn parse(bytes: &[u8], max_points: usize) -> Result<ParsedFrame<'_>, FrameError> {
    if bytes.is_empty() {
        return Err(FrameError::Empty);
    }
    if let Some(format) = sniff(bytes) {
        return Err(FrameError::NotAFrame(format));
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

    /// The first bytes of each known format, as its writers write them.
    fn foreign_heads() -> Vec<(Vec<u8>, Foreign)> {
        let pcap_le = [&0xa1b2_c3d4_u32.to_le_bytes()[..], &[2, 0, 4, 0], &[0; 16]].concat();
        let pcap_be_ns = [&0xa1b2_3c4d_u32.to_be_bytes()[..], &[0, 2, 0, 4], &[0; 16]].concat();
        let pcapng = [
            &[0x0a, 0x0d, 0x0d, 0x0a][..],
            &[28, 0, 0, 0],
            &0x1a2b_3c4d_u32.to_le_bytes(),
        ]
        .concat();
        let mut las = b"LASF".to_vec();
        las.resize(24, 0);
        las.extend_from_slice(&[1, 2]);
        vec![
            (pcap_le, Foreign::Pcap),
            (pcap_be_ns, Foreign::Pcap),
            (pcapng, Foreign::Pcapng),
            (
                b"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n".to_vec(),
                Foreign::Pcd,
            ),
            (
                b"VERSION 0.7\nFIELDS x y z intensity\n".to_vec(),
                Foreign::Pcd,
            ),
            (las, Foreign::Las),
            (
                b"ply\nformat binary_little_endian 1.0\n".to_vec(),
                Foreign::Ply,
            ),
            (vec![0x1f, 0x8b, 0x08, 0x08, 0, 0, 0, 0], Foreign::Gzip),
        ]
    }

    #[test]
    fn other_formats_are_refused_as_what_they_are() {
        for (head, format) in foreign_heads() {
            assert_eq!(sniff(&head), Some(format), "{head:?}");
            // Padded to whole records, as a file that happens to fit.
            let mut file = head.clone();
            file.resize(
                head.len().next_multiple_of(POINT_BYTES) + 4 * POINT_BYTES,
                0,
            );
            let err = parse(&file, usize::MAX).unwrap_err();
            assert!(
                matches!(err, FrameError::NotAFrame(f) if f == format),
                "{err}"
            );
            let msg = err.to_string();
            assert!(msg.contains(format.name()), "{msg}");
            assert!(msg.contains(format.advice()), "{msg}");
            // Not a plausible first point either.
            let x = f32::from_le_bytes(head[..4].try_into().unwrap()).abs();
            assert!(!(2e-18..=1e4).contains(&x), "{format:?}: x = {x}");
        }
        let msg = FrameError::NotAFrame(Foreign::Pcap).to_string();
        assert!(msg.contains("cyolo decode"), "{msg}");
        // The real captures of the shared data.
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/velodyne");
        let capture = std::fs::read(format!("{dir}/hdl32_example.pcap")).unwrap();
        assert_eq!(sniff(&capture), Some(Foreign::Pcap));
        assert!(matches!(
            read_bin(format!("{dir}/velodyne_vlp16.pcap")),
            Err(FrameError::NotAFrame(Foreign::Pcap))
        ));
    }

    #[test]
    fn real_frames_and_near_misses_are_frames() {
        for entry in std::fs::read_dir(format!("{KITTI}/training/velodyne")).unwrap() {
            let bytes = std::fs::read(entry.unwrap().path()).unwrap();
            assert_eq!(sniff(&bytes), None);
        }
        // The magic without what follows it in the format is not enough.
        let pcap_v1 = [&0xa1b2_c3d4_u32.to_le_bytes()[..], &[1, 0, 4, 0]].concat();
        let las_v2 = [&b"LASF"[..], &[0; 20], &[2, 0]].concat();
        let gzip_reserved = [0x1f, 0x8b, 0x08, 0xe0];
        for bytes in [
            &pcap_v1[..],
            &las_v2,
            &gzip_reserved,
            b"ply",
            b"# PCD",
            &[0x1f, 0x8b],
        ] {
            assert_eq!(sniff(bytes), None, "{bytes:?}");
        }
    }

    #[test]
    fn read_bin_reports_missing_file() {
        let err = read_bin("/nonexistent/000000.bin").unwrap_err();
        assert!(matches!(err, FrameError::Io { .. }));
        assert!(err.to_string().contains("/nonexistent/000000.bin"), "{err}");
    }
}
