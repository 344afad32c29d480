//! A minimal raster canvas: an 8-bit RGB buffer with clipped, thick and dashed lines,
//! rectangles, text in a built-in 5×8 bitmap font, blitting, and PNG encode/decode
//! through the `png` crate.

use super::font::{GLYPH_H, GLYPH_W, glyph};
use std::io::Cursor;

/// An RGB colour.
pub type Rgb = [u8; 3];

/// What went wrong turning bytes into an image or an image into PNG bytes.
#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    /// The bytes are not a PNG the decoder can read.
    #[error("cannot decode PNG: {0}")]
    Decode(String),
    /// The PNG decoded to a pixel format this module does not convert.
    #[error("unsupported PNG pixel format: {0}")]
    Format(String),
    /// The encoder failed.
    #[error("cannot encode PNG: {0}")]
    Encode(String),
    /// An image of this size cannot be built.
    #[error("bad image size {0}×{1}")]
    Size(u32, u32),
}

/// An 8-bit RGB image, rows top to bottom, 3 bytes a pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width · height · 3` bytes, row-major.
    pub data: Vec<u8>,
}

/// How a line is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stroke {
    /// Colour.
    pub color: Rgb,
    /// Width in pixels (1 = a thin Bresenham line).
    pub width: u32,
    /// `Some((on, off))`: dashes of `on` pixels with gaps of `off` pixels.
    pub dash: Option<(u32, u32)>,
}

impl Stroke {
    /// A solid line.
    pub const fn solid(color: Rgb, width: u32) -> Self {
        Stroke {
            color,
            width,
            dash: None,
        }
    }
    /// A dashed line.
    pub const fn dashed(color: Rgb, width: u32, on: u32, off: u32) -> Self {
        Stroke {
            color,
            width,
            dash: Some((on, off)),
        }
    }
}

impl RgbImage {
    /// A `width × height` image filled with `fill`.
    pub fn new(width: u32, height: u32, fill: Rgb) -> Self {
        let n = width as usize * height as usize;
        let mut data = Vec::with_capacity(n * 3);
        for _ in 0..n {
            data.extend_from_slice(&fill);
        }
        RgbImage {
            width,
            height,
            data,
        }
    }

    /// The pixel at `(x, y)`, `None` outside the image.
    pub fn get(&self, x: u32, y: u32) -> Option<Rgb> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let i = (y as usize * self.width as usize + x as usize) * 3;
        Some([self.data[i], self.data[i + 1], self.data[i + 2]])
    }

    /// Sets the pixel at `(x, y)`; does nothing outside the image.
    pub fn put(&mut self, x: i64, y: i64, c: Rgb) {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return;
        }
        let i = (y as usize * self.width as usize + x as usize) * 3;
        self.data[i..i + 3].copy_from_slice(&c);
    }

    /// Fills the axis-aligned rectangle `[x0, x1) × [y0, y1)` (clipped).
    pub fn fill_rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: Rgb) {
        let (x0, x1) = (x0.max(0), x1.min(self.width as i64));
        let (y0, y1) = (y0.max(0), y1.min(self.height as i64));
        for y in y0..y1 {
            for x in x0..x1 {
                self.put(x, y, c);
            }
        }
    }

    /// Draws the segment `(x0, y0)–(x1, y1)` (pixel-centre coordinates), clipped to the
    /// image first, so far-away endpoints cost nothing.
    pub fn line(&mut self, p0: [f32; 2], p1: [f32; 2], stroke: Stroke) {
        let pad = stroke.width as f32;
        let Some((a, b)) = clip_segment(
            p0,
            p1,
            [-pad, -pad],
            [self.width as f32 + pad, self.height as f32 + pad],
        ) else {
            return;
        };
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let steps = dx.abs().max(dy.abs()).ceil().max(1.0) as usize;
        let r = stroke.width.max(1) as i64;
        let lo = -(r - 1) / 2;
        let hi = r / 2;
        for s in 0..=steps {
            if let Some((on, off)) = stroke.dash {
                let period = (on + off).max(1) as usize;
                if s % period >= on as usize {
                    continue;
                }
            }
            let t = s as f32 / steps as f32;
            let x = (a[0] + dx * t).round() as i64;
            let y = (a[1] + dy * t).round() as i64;
            for oy in lo..=hi {
                for ox in lo..=hi {
                    self.put(x + ox, y + oy, stroke.color);
                }
            }
        }
    }

    /// Draws a closed polygon outline.
    pub fn polygon(&mut self, pts: &[[f32; 2]], stroke: Stroke) {
        for i in 0..pts.len() {
            self.line(pts[i], pts[(i + 1) % pts.len()], stroke);
        }
    }

    /// Writes `text` with its top-left corner at `(x, y)`, each font pixel drawn as a
    /// `scale × scale` block. Returns the x just past the last glyph.
    pub fn text(&mut self, x: i64, y: i64, text: &str, c: Rgb, scale: u32) -> i64 {
        let s = scale.max(1) as i64;
        let mut cx = x;
        for ch in text.chars() {
            let cols = glyph(ch);
            for (gx, col) in cols.iter().enumerate() {
                for gy in 0..GLYPH_H {
                    if col >> gy & 1 == 1 {
                        let px = cx + gx as i64 * s;
                        let py = y + gy as i64 * s;
                        self.fill_rect(px, py, px + s, py + s, c);
                    }
                }
            }
            cx += (GLYPH_W as i64 + 1) * s;
        }
        cx
    }

    /// Copies `src` with its top-left corner at `(x, y)` (clipped).
    pub fn blit(&mut self, src: &RgbImage, x: i64, y: i64) {
        for sy in 0..src.height {
            for sx in 0..src.width {
                if let Some(c) = src.get(sx, sy) {
                    self.put(x + sx as i64, y + sy as i64, c);
                }
            }
        }
    }

    /// The pixel count of colour `c` inside `[x0, x1) × [y0, y1)` (clipped).
    pub fn count_color(&self, c: Rgb, x0: u32, y0: u32, x1: u32, y1: u32) -> usize {
        let mut n = 0;
        for y in y0..y1.min(self.height) {
            for x in x0..x1.min(self.width) {
                if self.get(x, y) == Some(c) {
                    n += 1;
                }
            }
        }
        n
    }
}

/// Width in pixels of `text` at `scale`.
pub fn text_width(text: &str, scale: u32) -> i64 {
    text.chars().count() as i64 * (GLYPH_W as i64 + 1) * scale.max(1) as i64
}

/// Liang–Barsky: the part of segment `p0–p1` inside the box `lo..hi`, if any
/// (in f64, so far-away endpoints keep their precision).
fn clip_segment(
    p0: [f32; 2],
    p1: [f32; 2],
    lo: [f32; 2],
    hi: [f32; 2],
) -> Option<([f32; 2], [f32; 2])> {
    if !(p0.iter().chain(&p1).all(|v| v.is_finite())) {
        return None;
    }
    let (p0, p1) = (p0.map(f64::from), p1.map(f64::from));
    let d = [p1[0] - p0[0], p1[1] - p0[1]];
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for k in 0..2 {
        for (p, q) in [(-d[k], p0[k] - lo[k] as f64), (d[k], hi[k] as f64 - p0[k])] {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
            }
        }
    }
    if t0 > t1 {
        return None;
    }
    let at = |t: f64| [(p0[0] + d[0] * t) as f32, (p0[1] + d[1] * t) as f32];
    Some((at(t0), at(t1)))
}

/// Encodes an image as an 8-bit RGB PNG.
pub fn encode_png(img: &RgbImage) -> Vec<u8> {
    try_encode_png(img).unwrap_or_default()
}

/// Encodes an image as an 8-bit RGB PNG, reporting encoder errors.
pub fn try_encode_png(img: &RgbImage) -> Result<Vec<u8>, ImageError> {
    if img.width == 0
        || img.height == 0
        || img.data.len() != img.width as usize * img.height as usize * 3
    {
        return Err(ImageError::Size(img.width, img.height));
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, img.width, img.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc
            .write_header()
            .map_err(|e| ImageError::Encode(e.to_string()))?;
        w.write_image_data(&img.data)
            .map_err(|e| ImageError::Encode(e.to_string()))?;
        w.finish().map_err(|e| ImageError::Encode(e.to_string()))?;
    }
    Ok(out)
}

/// Decodes a PNG (any bit depth; grey, grey+alpha, RGB, RGBA or palette) to RGB.
pub fn decode_png(bytes: &[u8]) -> Result<RgbImage, ImageError> {
    let mut dec = png::Decoder::new(Cursor::new(bytes));
    dec.set_transformations(png::Transformations::normalize_to_color8());
    let mut reader = dec
        .read_info()
        .map_err(|e| ImageError::Decode(e.to_string()))?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| ImageError::Decode("image too large".into()))?;
    let mut buf = vec![0u8; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| ImageError::Decode(e.to_string()))?;
    if info.bit_depth != png::BitDepth::Eight {
        return Err(ImageError::Format(format!("{:?}", info.bit_depth)));
    }
    let (w, h) = (info.width as usize, info.height as usize);
    let channels = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        other => return Err(ImageError::Format(format!("{other:?}"))),
    };
    let mut data = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        let row = &buf[y * info.line_size..y * info.line_size + w * channels];
        for px in row.chunks_exact(channels) {
            match channels {
                1 | 2 => data.extend_from_slice(&[px[0], px[0], px[0]]),
                _ => data.extend_from_slice(&px[..3]),
            }
        }
    }
    Ok(RgbImage {
        width: info.width,
        height: info.height,
        data,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trip() {
        let mut img = RgbImage::new(7, 5, [10, 20, 30]);
        img.put(3, 2, [255, 0, 0]);
        let bytes = encode_png(&img);
        let back = decode_png(&bytes).unwrap();
        assert_eq!(back, img);
        assert!(decode_png(b"not a png").is_err());
    }

    #[test]
    fn lines_are_clipped_and_dashed() {
        let mut img = RgbImage::new(20, 10, [0; 3]);
        img.line([-1e9, 5.0], [1e9, 5.0], Stroke::solid([1, 2, 3], 1));
        assert_eq!(img.count_color([1, 2, 3], 0, 0, 20, 10), 20);
        let mut img = RgbImage::new(20, 10, [0; 3]);
        img.line([0.0, 1.0], [19.0, 1.0], Stroke::dashed([9, 9, 9], 1, 2, 2));
        assert_eq!(img.count_color([9, 9, 9], 0, 0, 20, 10), 10);
        let mut img = RgbImage::new(20, 10, [0; 3]);
        img.line([2.0, 5.0], [10.0, 5.0], Stroke::solid([7, 7, 7], 3));
        // Square caps: columns 1..=11, rows 4..=6.
        assert_eq!(img.count_color([7, 7, 7], 0, 0, 20, 10), 33);
        img.line([f32::NAN, 0.0], [3.0, 3.0], Stroke::solid([1, 1, 1], 1));
    }

    #[test]
    fn text_draws_glyphs() {
        let mut img = RgbImage::new(40, 10, [0; 3]);
        let end = img.text(1, 1, "AP", [255; 3], 1);
        assert_eq!(end, 1 + 2 * 6);
        assert_eq!(text_width("AP", 1), 12);
        assert!(img.count_color([255; 3], 0, 0, 7, 10) > 10);
    }
}
