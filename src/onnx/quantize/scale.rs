//! The numbers of the QDQ graph: an activation range's scale and zero point, and the
//! 8-bit (or 32-bit) values that replace a float initializer: per-channel symmetric int8
//! convolution weights, their int32 bias, and per-tensor constants of `Add`, `Mul` and
//! `Concat`.

use super::super::proto::{DataType, TensorProto};
use super::{ActType, QuantizeError};

/// An initializer's values as float32 (`raw_data` or `float_data`).
pub fn f32_values(t: &TensorProto) -> Result<Vec<f32>, QuantizeError> {
    let bad = |reason: &str| QuantizeError::Initializer {
        name: t.name.clone(),
        reason: reason.into(),
    };
    if t.data_type != DataType::Float as i32 {
        return Err(bad("not float32"));
    }
    let n: i64 = t.dims.iter().product();
    let values: Vec<f32> = if !t.raw_data.is_empty() {
        if !t.raw_data.len().is_multiple_of(4) {
            return Err(bad("raw_data is not a whole number of float32s"));
        }
        t.raw_data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()
    } else {
        t.float_data.clone()
    };
    if values.len() as i64 != n {
        return Err(bad(&format!(
            "holds {} values for dims {:?}",
            values.len(),
            t.dims
        )));
    }
    if values.iter().any(|v| !v.is_finite()) {
        return Err(bad("holds a non-finite value"));
    }
    Ok(values)
}

/// Scale and zero point of an activation range (`lo ≤ 0 ≤ hi` after widening).
pub fn act_params(lo: f32, hi: f32, t: ActType) -> (f32, i32) {
    let (qmin, qmax) = t.bounds();
    let (lo, hi) = (lo.min(0.0), hi.max(0.0));
    let scale = ((hi - lo) / (qmax - qmin) as f32).max(1e-8);
    let zp = (qmin as f32 - lo / scale).round() as i32;
    (scale, zp.clamp(qmin, qmax))
}
/// A constant's one scale and zero point (its range widened to hold 0) and its values
/// quantized with them, as the bytes of `act`.
pub(super) fn constant(values: &[f32], act: ActType) -> (f32, i32, Vec<u8>) {
    let (lo, hi) = values
        .iter()
        .fold((0.0f32, 0.0f32), |(a, b), &v| (a.min(v), b.max(v)));
    let (scale, zp) = act_params(lo, hi, act);
    let (qmin, qmax) = act.bounds();
    let raw = values
        .iter()
        .map(|&v| ((v / scale).round() as i32 + zp).clamp(qmin, qmax) as i8 as u8)
        .collect();
    (scale, zp, raw)
}

/// A convolution's weights (`values`, `out_ch` channels of equal length) in int8,
/// symmetric, one scale per output channel: `[−127, 127]`, `[−63, 63]` with
/// `reduce_range`; an all-zero channel gets scale 1. The scales and the weights' bytes.
pub(super) fn weights(values: &[f32], out_ch: usize, reduce_range: bool) -> (Vec<f32>, Vec<u8>) {
    let qmax = if reduce_range { 63.0 } else { 127.0 };
    let per = values.len() / out_ch;
    let scales: Vec<f32> = values
        .chunks(per)
        .map(|c| {
            let amax = c.iter().fold(0.0f32, |a, v| a.max(v.abs()));
            if amax > 0.0 { amax / qmax } else { 1.0 }
        })
        .collect();
    let raw: Vec<u8> = values
        .chunks(per)
        .zip(&scales)
        .flat_map(|(c, &s)| {
            c.iter()
                .map(move |&v| (v / s).round().clamp(-qmax, qmax) as i8 as u8)
        })
        .collect();
    (scales, raw)
}

/// A convolution's bias in int32 with scale `input scale × weight scale` per channel
/// (zero point 0): the scales and the values' little-endian bytes.
pub(super) fn bias(bias: &[f32], weight_scales: &[f32], x_scale: f32) -> (Vec<f32>, Vec<u8>) {
    let scales: Vec<f32> = weight_scales.iter().map(|s| s * x_scale).collect();
    let raw: Vec<u8> = bias
        .iter()
        .zip(&scales)
        .flat_map(|(&v, &s)| {
            ((v / s).round().clamp(i32::MIN as f32, i32::MAX as f32) as i32).to_le_bytes()
        })
        .collect();
    (scales, raw)
}
