//! How a surface answers a laser pulse: its reflectance by material and incidence
//! angle, and whether an echo comes back at all.
//!
//! - Matte surfaces (walls, road, foliage, cloth) are Lambertian-like: the reported
//!   reflectance is the albedo times `0.4 + 0.6·cos θ` (θ the angle of incidence).
//! - Retro-reflective sheeting (sign faces, number plates, reflectors) sends the pulse
//!   back towards the sensor whatever the angle, so it reads bright (≈ 0.9) until very
//!   grazing incidence.
//! - Glossy car paint behaves like matte paint, except that dark paint at grazing
//!   incidence mirrors the pulse away: the darker and the more grazing, the likelier
//!   the return is lost.
//! - Glass (windows, windscreens) mostly transmits (the prim's porosity) or mirrors the
//!   pulse away; only a few rays give a weak echo, and a pane seen head-on gives a
//!   bright specular one.
//!
//! On top, every echo is weakened by range (`1 / (1 + (r / 40 m)²)`) and lost when it
//! falls below a random detection threshold, and a fixed fraction of returns is lost at
//! random (the sensor's dropouts). On KITTI's HDL-64E the reported value also fades
//! with range (`− 0.2·(r / 40 m)³`, [`Intensity`]), and a value below 0.04 reads 0, so that
//! beyond about 30 m most matte and painted surfaces read 0 while retro-reflectors stay
//! bright, as on a real HDL-64E: on the 12 real KITTI training frames, half the ground
//! returns beyond 30 m, 15 % of the returns above the ground within 10 m and 39 % of the
//! car returns read 0, and only 2.6 % of the car returns read above 0.6. The HDL-32E and
//! VLPs report calibrated reflectivity, which does not fade ([`Intensity::of`]). A sensor spec sets
//! every one of these numbers ([`Intensity`]).

use super::world::{Footprint, Material, Prim};
use crate::velodyne::SensorType;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// How a surface reflects.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Surface {
    /// Lambertian-like with the given albedo.
    Matte(f32),
    /// Glossy car paint with the given albedo.
    Paint(f32),
    /// Retro-reflective sheeting.
    Retro,
    /// Glass.
    Glass,
    /// Never returns (the recording car itself).
    Dark,
}

/// Below this albedo, paint mirrors grazing pulses away.
const DARK_PAINT: f32 = 0.2;
/// Below this cos θ, incidence on paint counts as grazing.
const GRAZING: f32 = 0.4;
/// Above this cos θ, glass seen head-on returns a specular echo.
const HEAD_ON: f32 = 0.9995;
/// Fraction of the non-transmitted pulses on glass that still give a (weak) echo.
const GLASS_ECHO: f32 = 0.2;
/// The range the fade is measured at, metres (and the default `echo_half_range_m`).
const HALF_RANGE: f32 = 40.0;

/// How a sensor turns a surface's reflectance into the value it reports and which weak
/// echoes it loses (a sensor spec's `intensity`, see `docs/sensor-spec.md`):
///
/// - the echo strength is `reflectance / (1 + (r / echo_half_range_m)²)`; it is lost
///   when below a random threshold drawn uniformly in `[0, detection_threshold)`;
/// - the reported value is `gain · reflectance^gamma − fade_at_40m · (r / 40 m)³ +
///   noise · N(0, 1)`, capped at 1, and values below `zero_below` read 0.
///
/// It is also a sensor spec's `intensity` block as written: every field optional, the
/// default calibrated reflectivity ([`Intensity::CALIBRATED`]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Intensity {
    /// Scale from reflectance to the reported value.
    pub gain: f32,
    /// Exponent of the reflectance in the reported value (1: linear).
    pub gamma: f32,
    /// Standard deviation of the reported value's noise.
    pub noise: f32,
    /// Reported value lost at 40 m (it grows with the cube of the range).
    pub fade_at_40m: f32,
    /// Reported values below this read 0 (the sensor rounds weak echoes down).
    pub zero_below: f32,
    /// Range at which the echo strength has halved, metres.
    pub echo_half_range_m: f32,
    /// Largest random detection threshold on the range-weakened echo.
    pub detection_threshold: f32,
}

impl Intensity {
    /// Calibrated reflectivity (the HDL-32E's and VLPs'): no fade, no floor.
    pub const CALIBRATED: Intensity = Intensity {
        gain: 1.0,
        gamma: 1.0,
        noise: 0.025,
        fade_at_40m: 0.0,
        zero_below: 0.0,
        echo_half_range_m: HALF_RANGE,
        detection_threshold: 0.012,
    };
    /// KITTI's HDL-64E, fitted to the 12 real training frames.
    pub const KITTI_HDL64E: Intensity = Intensity {
        fade_at_40m: 0.2,
        zero_below: 0.04,
        ..Intensity::CALIBRATED
    };

    /// How `sensor`'s reported reflectance fades with range. KITTI's HDL-64E reports raw
    /// intensity: weak echoes read 0 beyond about 30 m (half the ground returns at
    /// 30-40 m on the real training frames). The HDL-32E and VLP sensors report
    /// calibrated reflectivity, which does not fade: on the shared HDL-32E and VLP-16
    /// captures no range band reads 0 more than 2 % of the time.
    pub fn of(sensor: SensorType) -> Intensity {
        match sensor {
            SensorType::Hdl64e => Intensity::KITTI_HDL64E,
            SensorType::Hdl32e | SensorType::Vlp32c | SensorType::Vlp16 => Intensity::CALIBRATED,
        }
    }
}

impl Default for Intensity {
    fn default() -> Self {
        Intensity::CALIBRATED
    }
}

/// The surface a ray hits on `prim`: `axis0` when it entered through one of the faces
/// across the prism's heading (front or back of a rectangle), `local` the hit in the
/// prism's frame (along, across, height above its bottom).
pub fn surface(prim: &Prim, axis0: bool, local: [f32; 3]) -> Surface {
    match prim.material {
        Material::Paint(base) => {
            if let (Footprint::Rect { hw, .. }, true) = (prim.foot, axis0) {
                let [_, across, up] = local;
                if across.abs() < 0.27 && (0.12..0.3).contains(&up) {
                    return Surface::Retro; // number plate
                }
                if across.abs() > hw - 0.35 && (0.3..0.5).contains(&up) {
                    return Surface::Matte(0.5); // lamps
                }
            }
            Surface::Paint(base)
        }
        Material::Glass => Surface::Glass,
        Material::Rubber => Surface::Matte(0.04),
        Material::Cloth(b) | Material::Facade(b) | Material::Foliage(b) => Surface::Matte(b),
        Material::Metal(b) | Material::Concrete(b) | Material::Plastic(b) => Surface::Matte(b),
        Material::Bike => {
            if (0.35..0.45).contains(&local[2]) {
                Surface::Retro
            } else {
                Surface::Matte(0.35)
            }
        }
        Material::Bark => Surface::Matte(0.25),
        Material::Retro => {
            if axis0 {
                Surface::Retro
            } else {
                Surface::Matte(0.4)
            }
        }
        Material::Ego => Surface::Dark,
    }
}

/// Reported reflectance of `surface` at incidence `cos_inc` before range effects, or
/// `None` when the pulse is mirrored away (draws from `rng` for glass and paint).
pub fn reflect(surface: Surface, cos_inc: f32, rng: &mut ChaCha8Rng) -> Option<f32> {
    let cos_inc = cos_inc.clamp(0.0, 1.0);
    let lambert = |albedo: f32| albedo * (0.4 + 0.6 * cos_inc);
    match surface {
        Surface::Matte(a) => Some(lambert(a)),
        Surface::Paint(a) => {
            if a < DARK_PAINT && cos_inc < GRAZING {
                let lost = (1.0 - cos_inc / GRAZING) * (1.0 - a / DARK_PAINT);
                if rng.random::<f32>() < lost {
                    return None;
                }
            }
            Some(lambert(a))
        }
        Surface::Retro => Some(if cos_inc > 0.15 {
            0.9 + 0.08 * cos_inc
        } else {
            lambert(0.5)
        }),
        Surface::Glass => {
            if cos_inc > HEAD_ON {
                Some(0.45)
            } else if rng.random::<f32>() < GLASS_ECHO {
                Some(0.04 + 0.04 * cos_inc)
            } else {
                None
            }
        }
        Surface::Dark => None,
    }
}

/// The echo of a hit: the reflectance written to the frame, or `None` when it is lost
/// (random dropout, or too weak at this range), as the sensor's `intensity` says.
/// Draws from `rng`.
pub fn echo(
    reflectance: f32,
    range: f32,
    intensity: &Intensity,
    dropout: f32,
    rng: &mut ChaCha8Rng,
) -> Option<f32> {
    let i = intensity;
    let signal = reflectance / (1.0 + (range / i.echo_half_range_m).powi(2));
    let u: f32 = rng.random();
    let threshold = rng.random::<f32>() * i.detection_threshold;
    if u < dropout || signal < threshold {
        return None;
    }
    let rn: f32 = StandardNormal.sample(rng);
    // gamma 1 leaves the reflectance as it is, bit for bit.
    let curved = if i.gamma == 1.0 {
        reflectance
    } else {
        reflectance.max(0.0).powf(i.gamma)
    };
    let reported = i.gain * curved - i.fade_at_40m * (range / HALF_RANGE).powi(3) + i.noise * rn;
    Some(if reported < i.zero_below {
        0.0
    } else {
        reported.min(1.0)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn matte_falls_off_with_incidence_and_retro_does_not() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let head_on = reflect(Surface::Matte(0.4), 1.0, &mut rng).unwrap();
        let grazing = reflect(Surface::Matte(0.4), 0.1, &mut rng).unwrap();
        assert!(
            (head_on - 0.4).abs() < 1e-6 && grazing < 0.2,
            "{head_on} {grazing}"
        );
        let r1 = reflect(Surface::Retro, 1.0, &mut rng).unwrap();
        let r2 = reflect(Surface::Retro, 0.3, &mut rng).unwrap();
        assert!(r1 > 0.9 && r2 > 0.9);
    }

    #[test]
    fn dark_paint_at_grazing_incidence_loses_returns() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let kept = |a: f32, c: f32, rng: &mut ChaCha8Rng| {
            (0..1000)
                .filter(|_| reflect(Surface::Paint(a), c, rng).is_some())
                .count()
        };
        assert_eq!(kept(0.05, 0.9, &mut rng), 1000);
        assert_eq!(kept(0.7, 0.1, &mut rng), 1000);
        assert!(kept(0.05, 0.1, &mut rng) < 500);
    }

    #[test]
    fn glass_mostly_gives_nothing() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let echoes = (0..1000)
            .filter(|_| reflect(Surface::Glass, 0.6, &mut rng).is_some())
            .count();
        assert!((100..300).contains(&echoes), "{echoes}");
        assert!(reflect(Surface::Glass, 0.9999, &mut rng).is_some());
    }

    #[test]
    fn matte_echoes_fade_to_zero_at_range_and_retro_ones_do_not() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut median = |refl: f32, range: f32| {
            let mut v: Vec<f32> = (0..2001)
                .filter_map(|_| echo(refl, range, &Intensity::KITTI_HDL64E, 0.0, &mut rng))
                .collect();
            v.sort_by(f32::total_cmp);
            v[v.len() / 2]
        };
        let (near, mid, far) = (median(0.3, 10.0), median(0.3, 35.0), median(0.3, 50.0));
        assert!((near - 0.3).abs() < 0.01, "{near}");
        assert!(mid < 0.2 && mid > 0.1, "{mid}");
        assert_eq!(far, 0.0);
        assert!(median(0.95, 50.0) > 0.5);
        let kept = (0..1000)
            .filter_map(|_| echo(0.3, 50.0, &Intensity::CALIBRATED, 0.0, &mut rng))
            .filter(|&r| r > 0.2)
            .count();
        assert!(kept > 990, "{kept} of 1000 without a fade");
    }
}
