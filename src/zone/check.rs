//! A zone file checked against what the service serves, so that a zone cannot silently
//! count nothing: every class it names must be one of the model's (case-sensitive; the
//! nearest name is suggested), its sensor must be configured, and a zone that lies
//! wholly outside every region its sensor's detector covers is warned about, naming the
//! zone and the region.

use super::{Shape, Zone, ZoneError, contains};

/// A region one sensor's detector sees, in the zones' frame (the detector's frame, after
/// the sensor's pose; metres, x forward, y left).
#[derive(Debug, Clone, PartialEq)]
pub struct Coverage {
    /// What it is, for messages (e.g. `the model's region x 0..40 m, y -40..40 m`).
    pub label: String,
    /// Its outline, a simple polygon.
    pub polygon: Vec<[f32; 2]>,
}

/// One configured sensor and the regions its detector covers.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorCoverage {
    /// The sensor's name.
    pub name: String,
    /// Its regions (a zone outside all of them counts nothing there).
    pub regions: Vec<Coverage>,
}

/// What a zone file is checked against: the model's class names and the configured
/// sensors.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ZoneContext {
    /// The model's class names, in its order.
    pub classes: Vec<String>,
    /// Every configured sensor.
    pub sensors: Vec<SensorCoverage>,
}

/// Checks `zones` against `context`: an unknown class or sensor is an error naming the
/// zone; the returned warnings name each zone that lies wholly outside the coverage of a
/// sensor it applies to (it would count nothing there).
pub fn check(zones: &[Zone], context: &ZoneContext) -> Result<Vec<String>, ZoneError> {
    let mut warnings = Vec::new();
    for z in zones {
        let bad = |reason: String| ZoneError::Invalid {
            name: z.name.clone(),
            reason,
        };
        for class in z.classes.iter().flatten() {
            if !context.classes.iter().any(|c| c == class) {
                return Err(bad(format!(
                    "unknown class {class:?}{}; the model's classes are {} (names are \
                     case-sensitive)",
                    suggestion(class, context.classes.iter()),
                    context.classes.join(", ")
                )));
            }
        }
        let sensors: Vec<&SensorCoverage> = match &z.sensor {
            Some(name) => match context.sensors.iter().find(|s| s.name == *name) {
                Some(s) => vec![s],
                None if context.sensors.is_empty() => {
                    return Err(bad(format!(
                        "sensor {name:?} is not configured (no sensor is: --sensor)"
                    )));
                }
                None => {
                    return Err(bad(format!(
                        "sensor {name:?} is not configured{}; the sensors are {}",
                        suggestion(name, context.sensors.iter().map(|s| &s.name)),
                        context
                            .sensors
                            .iter()
                            .map(|s| s.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    )));
                }
            },
            None => context.sensors.iter().collect(),
        };
        for s in sensors {
            if !s.regions.iter().any(|r| overlaps(&z.shape, &r.polygon)) {
                let regions: Vec<&str> = s.regions.iter().map(|r| r.label.as_str()).collect();
                warnings.push(format!(
                    "zone {:?} lies wholly outside what sensor {:?}'s detector covers ({}): \
                     it counts nothing there",
                    z.name,
                    s.name,
                    regions.join("; ")
                ));
            }
        }
    }
    if !zones.is_empty() && context.sensors.is_empty() {
        warnings.push("no sensor is configured (--sensor): the zones count nothing".into());
    }
    Ok(warnings)
}

/// ` (did you mean "X"?)` for the known name nearest to `name`, when one is near: the
/// same but for case, or within a third of its letters by edit distance.
fn suggestion<'a>(name: &str, known: impl Iterator<Item = &'a String>) -> String {
    let lower = name.to_lowercase();
    known
        .map(|k| (edit_distance(&lower, &k.to_lowercase()), k))
        .filter(|(d, _)| *d <= (name.chars().count() / 3).max(1))
        .min_by_key(|(d, _)| *d)
        .map(|(_, k)| format!(" (did you mean {k:?}?)"))
        .unwrap_or_default()
}

/// Levenshtein distance over characters.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let cur = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != *cb)).min(row[j] + 1).min(cur + 1);
            prev = cur;
        }
    }
    row[b.len()]
}

/// Whether a zone's shape and polygon `region` share any point (touching counts).
pub fn overlaps(shape: &Shape, region: &[[f32; 2]]) -> bool {
    let v = shape.vertices();
    if v.iter().any(|&q| contains(region, q)) {
        return true;
    }
    if let Shape::Polygon(p) = shape
        && region.iter().any(|&q| contains(p, q))
    {
        return true;
    }
    let edges = |p: &[[f32; 2]], closed: bool| -> Vec<[[f32; 2]; 2]> {
        let n = p.len();
        let m = if closed { n } else { n - 1 };
        (0..m).map(|i| [p[i], p[(i + 1) % n]]).collect()
    };
    let zone_edges = edges(v, matches!(shape, Shape::Polygon(_)));
    let region_edges = edges(region, true);
    zone_edges
        .iter()
        .any(|a| region_edges.iter().any(|b| segments_meet(*a, *b)))
}

/// Whether two closed segments share a point.
fn segments_meet([p, q]: [[f32; 2]; 2], [r, s]: [[f32; 2]; 2]) -> bool {
    let orient = |a: [f32; 2], b: [f32; 2], c: [f32; 2]| {
        let v = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        if v > 0.0 {
            1
        } else if v < 0.0 {
            -1
        } else {
            0
        }
    };
    let on = |a: [f32; 2], b: [f32; 2], c: [f32; 2]| {
        c[0] >= a[0].min(b[0])
            && c[0] <= a[0].max(b[0])
            && c[1] >= a[1].min(b[1])
            && c[1] <= a[1].max(b[1])
    };
    let (o1, o2, o3, o4) = (
        orient(p, q, r),
        orient(p, q, s),
        orient(r, s, p),
        orient(r, s, q),
    );
    (o1 != o2 && o3 != o4)
        || (o1 == 0 && on(p, q, r))
        || (o2 == 0 && on(p, q, s))
        || (o3 == 0 && on(r, s, p))
        || (o4 == 0 && on(r, s, q))
}

#[cfg(test)]
mod tests {
    use super::super::parse;
    use super::*;

    fn context() -> ZoneContext {
        let region = Coverage {
            label: "the model's region x 0..40 m, y -40..40 m".into(),
            polygon: vec![[0.0, -40.0], [40.0, -40.0], [40.0, 40.0], [0.0, 40.0]],
        };
        ZoneContext {
            classes: vec!["Car".into(), "Pedestrian".into(), "Cyclist".into()],
            sensors: ["north", "south"]
                .map(|n| SensorCoverage {
                    name: n.into(),
                    regions: vec![region.clone()],
                })
                .into(),
        }
    }

    fn refusal(yaml: &str) -> String {
        check(&parse(yaml).unwrap(), &context())
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn unknown_classes_are_refused_with_the_nearest_name() {
        let e = refusal("zones:\n  - name: stop\n    line: [[5, 0], [6, 0]]\n    classes: [car]\n");
        assert!(e.starts_with("zone \"stop\": unknown class \"car\""), "{e}");
        assert!(e.contains("did you mean \"Car\"?"), "{e}");
        assert!(e.contains("Car, Pedestrian, Cyclist"), "{e}");
        let e = refusal(
            "zones:\n  - name: walk\n    line: [[5, 0], [6, 0]]\n    classes: [Car, Pedestrain]\n",
        );
        assert!(
            e.contains("\"Pedestrain\" (did you mean \"Pedestrian\"?)"),
            "{e}"
        );
        // Nothing near: no suggestion, the list only.
        let e = refusal("zones:\n  - name: w\n    line: [[5, 0], [6, 0]]\n    classes: [Truck]\n");
        assert!(!e.contains("did you mean"), "{e}");
        assert!(e.contains("Truck"), "{e}");
    }

    #[test]
    fn unknown_sensors_are_refused_with_the_nearest_name() {
        let e = refusal("zones:\n  - name: gate\n    sensor: nort\n    line: [[5, 0], [6, 0]]\n");
        assert!(e.starts_with("zone \"gate\": sensor \"nort\""), "{e}");
        assert!(e.contains("did you mean \"north\"?"), "{e}");
        assert!(e.contains("north, south"), "{e}");
        let none = ZoneContext {
            sensors: Vec::new(),
            ..context()
        };
        let zones =
            parse("zones:\n  - name: gate\n    sensor: north\n    line: [[5, 0], [6, 0]]\n")
                .unwrap();
        let e = check(&zones, &none).unwrap_err().to_string();
        assert!(e.contains("no sensor is"), "{e}");
    }

    #[test]
    fn a_zone_outside_the_coverage_is_warned_by_name_and_region() {
        let zones = parse(
            "zones:\n  - name: behind\n    sensor: north\n    polygon: [[-20, -5], [-5, -5], [-5, 5]]\n  \
             - name: far\n    line: [[45, -5], [45, 5]]\n  \
             - name: across\n    line: [[-5, 0], [50, 0]]\n  \
             - name: around\n    polygon: [[-100, -100], [100, -100], [100, 100], [-100, 100]]\n  \
             - name: edge\n    line: [[40, 0], [50, 0]]\n",
        )
        .unwrap();
        let w = check(&zones, &context()).unwrap();
        assert_eq!(w.len(), 3, "{w:?}");
        assert!(
            w[0].contains("zone \"behind\"") && w[0].contains("\"north\""),
            "{w:?}"
        );
        assert!(w[0].contains("x 0..40 m, y -40..40 m"), "{w:?}");
        // A zone for every sensor is outside each of them.
        assert!(
            w[1].contains("\"far\"") && w[1].contains("\"north\""),
            "{w:?}"
        );
        assert!(
            w[2].contains("\"far\"") && w[2].contains("\"south\""),
            "{w:?}"
        );
        // Known classes and sensors inside pass without a word.
        let ok = parse(
            "zones:\n  - name: a\n    sensor: south\n    line: [[10, -5], [10, 5]]\n    \
             classes: [Car, Cyclist]\n",
        )
        .unwrap();
        assert!(check(&ok, &context()).unwrap().is_empty());
        // Zones but no sensor: said once.
        let none = ZoneContext {
            sensors: Vec::new(),
            ..context()
        };
        let w = check(&ok[..0], &none).unwrap();
        assert!(w.is_empty());
        let zones = parse("zones:\n  - name: a\n    line: [[10, -5], [10, 5]]\n").unwrap();
        assert_eq!(check(&zones, &none).unwrap().len(), 1);
    }

    #[test]
    fn edit_distances() {
        assert_eq!(edit_distance("pedestrain", "pedestrian"), 2);
        assert_eq!(edit_distance("car", "car"), 0);
        assert_eq!(edit_distance("", "abc"), 3);
        assert_eq!(edit_distance("kitten", "sitting"), 3);
    }
}
