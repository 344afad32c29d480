//! Scale-out by sensor: one sensors file for the whole site, and each instance serves the
//! sensors that its shard (`--shard INDEX/COUNT`) is assigned by rendezvous
//! (highest-random-weight) hashing of the sensor names. Every instance computes the same
//! assignment from the names alone (a fixed hash, not std's randomly seeded one), and
//! going from `COUNT` to `COUNT + 1` instances moves only the sensors the new instance
//! wins, about `1 / (COUNT + 1)` of them; none moves between the old instances. With few
//! sensors hashing is uneven (12 names over 3 gave 3 / 5 / 4), so a sensor's spec may pin
//! it to an instance (`shard=INDEX`, [`Placement::Pinned`]); the others are hashed as
//! before (a pin moves no other sensor).
//!
//! Also the instance's epoch ([`instance_epoch`]): when this process started, in ms since
//! the Unix epoch, which makes a track ID unique across restarts (`EPOCH-ID`, the
//! `track_uid` of the MQTT messages): a restarted instance starts its trackers afresh.

use super::spec::SensorSpec;
use serde::Serialize;
use std::str::FromStr;
use std::sync::OnceLock;
use std::time::SystemTime;

/// The most instances a site may be split over.
pub const MAX_SHARDS: u32 = 1024;

/// Why a shard was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ShardError {
    /// Not `INDEX/COUNT` with `INDEX < COUNT <= MAX_SHARDS`.
    #[error("shard {0:?}: expected INDEX/COUNT with 0 <= INDEX < COUNT <= {MAX_SHARDS}, or auto")]
    Syntax(String),
    /// `auto`: the host name does not end in `-N`.
    #[error(
        "--shard auto: host name {0:?} does not end in -N (a StatefulSet pod's ordinal); \
         give --shard INDEX/COUNT"
    )]
    Hostname(String),
    /// `auto`: no instance count.
    #[error("--shard auto needs the instance count (--shard-count, CYOLO_SHARD_COUNT)")]
    NoCount,
    /// A sensor pinned (`shard=INDEX`) to an instance the site does not have.
    #[error(
        "sensor {sensor:?}: shard={index}, but --shard {shard} makes {count} instances \
         (a pinned sensor's shard must be 0..{count})"
    )]
    Pinned {
        /// The sensor.
        sensor: String,
        /// Its pin.
        index: u32,
        /// The instances.
        count: u32,
        /// This instance's shard.
        shard: Shard,
    },
    /// A peer URL template without `{index}`.
    #[error(
        "--shard-peer-url {0:?} must contain {{index}} (e.g. http://cyolo-{{index}}.cyolo:8080)"
    )]
    PeerUrl(String),
}

/// This instance's part of the site: instance `index` of `count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
pub struct Shard {
    /// This instance, from 0.
    pub index: u32,
    /// Instances in all.
    pub count: u32,
}

impl Default for Shard {
    /// One instance serves every sensor.
    fn default() -> Self {
        Shard { index: 0, count: 1 }
    }
}

impl Shard {
    /// Instance `index` of `count`, checked.
    pub fn new(index: u32, count: u32) -> Result<Self, ShardError> {
        if count == 0 || count > MAX_SHARDS || index >= count {
            return Err(ShardError::Syntax(format!("{index}/{count}")));
        }
        Ok(Shard { index, count })
    }

    /// The shard of a Kubernetes StatefulSet pod: INDEX is the ordinal that ends its host
    /// name (`cyolo-2` → 2), COUNT is given (the StatefulSet's replicas).
    pub fn from_hostname(host: &str, count: Option<u32>) -> Result<Self, ShardError> {
        let count = count.ok_or(ShardError::NoCount)?;
        let host = host.trim();
        // A fully qualified name: the pod's own label is the first.
        let label = host.split('.').next().unwrap_or_default();
        let index = label
            .rsplit_once('-')
            .and_then(|(_, n)| n.parse::<u32>().ok())
            .ok_or_else(|| ShardError::Hostname(host.to_string()))?;
        Shard::new(index, count)
    }

    /// The shard that serves the sensor called `name`.
    pub fn owner_of(self, name: &str) -> u32 {
        owner(name, self.count)
    }

    /// Whether this shard serves the sensor called `name` (unpinned).
    pub fn serves(self, name: &str) -> bool {
        self.owner_of(name) == self.index
    }

    /// The shard that serves `spec`'s sensor and how it was chosen: its pin
    /// (`shard=INDEX`, which must be below the count), else rendezvous hashing of its name.
    pub fn place(self, spec: &SensorSpec) -> Result<(u32, Placement), ShardError> {
        match spec.shard {
            Some(index) if index < self.count => Ok((index, Placement::Pinned)),
            Some(index) => Err(ShardError::Pinned {
                sensor: spec.name.clone(),
                index,
                count: self.count,
                shard: self,
            }),
            None => Ok((self.owner_of(&spec.name), Placement::Hashed)),
        }
    }
}

/// How a sensor's instance was chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Placement {
    /// By its spec's `shard=INDEX`.
    Pinned,
    /// By rendezvous hashing of its name.
    Hashed,
}

impl Placement {
    /// A spec's placement: pinned when it names its shard.
    pub fn of(spec: &SensorSpec) -> Self {
        if spec.shard.is_some() {
            Placement::Pinned
        } else {
            Placement::Hashed
        }
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// `--shard`: `INDEX/COUNT`, or `auto` (from the host name, [`Shard::from_hostname`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShardArg {
    /// Given.
    Fixed(Shard),
    /// From the StatefulSet ordinal in the host name.
    Auto,
}

impl FromStr for ShardArg {
    type Err = ShardError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let t = text.trim();
        if t.eq_ignore_ascii_case("auto") {
            return Ok(ShardArg::Auto);
        }
        let bad = || ShardError::Syntax(text.to_string());
        let (i, n) = t.split_once('/').ok_or_else(bad)?;
        let index = i.trim().parse::<u32>().map_err(|_| bad())?;
        let count = n.trim().parse::<u32>().map_err(|_| bad())?;
        Shard::new(index, count).map(ShardArg::Fixed)
    }
}

/// A 64-bit hash fixed for all time and every platform: FNV-1a over the bytes, then
/// SplitMix64's finaliser (FNV alone mixes its last bytes poorly).
pub fn stable_hash(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h = (h ^ (h >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    h = (h ^ (h >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    h ^ (h >> 31)
}

/// The rendezvous weight of sensor `name` on shard `index`.
fn weight(name: &str, index: u32) -> u64 {
    let mut key = Vec::with_capacity(name.len() + 5);
    key.extend_from_slice(name.as_bytes());
    key.push(0);
    key.extend_from_slice(&index.to_le_bytes());
    stable_hash(&key)
}

/// The shard, of `count`, that serves the sensor called `name`: the one with the highest
/// weight (ties, never seen in practice, to the lower index). `count` 0 is taken as 1.
pub fn owner(name: &str, count: u32) -> u32 {
    (0..count.max(1))
        .max_by_key(|&i| (weight(name, i), std::cmp::Reverse(i)))
        .unwrap_or(0)
}

/// A sensor of the site that another instance serves, as `GET /v1/sensors` lists it.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct ServedElsewhere {
    /// Name.
    pub name: String,
    /// The shard (instance index) that serves it.
    pub shard: u32,
    /// `pinned` (its spec's `shard=INDEX`) or `hashed` (rendezvous hashing of its name).
    pub placement: Placement,
    /// Its instance's base URL (`--shard-peer-url` with `{index}` replaced); absent when no
    /// template is configured.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub url: Option<String>,
}

/// How this instance takes its part of a site's sensors.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ShardConfig {
    /// This instance's shard.
    pub shard: Shard,
    /// The base URL of instance `{index}` (`http://cyolo-{index}.cyolo:8080`), if known.
    pub peer_url: Option<String>,
    /// The site's sensors other instances serve (not bound here; their zones are checked
    /// but not counted here).
    pub elsewhere: Vec<SensorSpec>,
}

impl ShardConfig {
    /// Splits the site's `sensors` for `shard`: those served here, and the config that
    /// remembers the others. A `peer_url` must contain `{index}`, and every pinned
    /// sensor's shard must be below the count.
    pub fn split(
        sensors: Vec<SensorSpec>,
        shard: Shard,
        peer_url: Option<String>,
    ) -> Result<(Vec<SensorSpec>, ShardConfig), ShardError> {
        if let Some(u) = &peer_url
            && !u.contains("{index}")
        {
            return Err(ShardError::PeerUrl(u.clone()));
        }
        let mut here = Vec::new();
        let mut elsewhere = Vec::new();
        for s in sensors {
            if shard.place(&s)?.0 == shard.index {
                here.push(s);
            } else {
                elsewhere.push(s);
            }
        }
        Ok((
            here,
            ShardConfig {
                shard,
                peer_url,
                elsewhere,
            },
        ))
    }

    /// The sensors served elsewhere, with their shard and instance URL, by name.
    pub fn served_elsewhere(&self) -> Vec<ServedElsewhere> {
        let mut list: Vec<ServedElsewhere> = self
            .elsewhere
            .iter()
            .map(|s| {
                // Checked by `split`: a pin here is below the count.
                let (shard, placement) = self
                    .shard
                    .place(s)
                    .unwrap_or((self.shard.owner_of(&s.name), Placement::Hashed));
                ServedElsewhere {
                    name: s.name.clone(),
                    shard,
                    placement,
                    url: self
                        .peer_url
                        .as_ref()
                        .map(|t| t.replace("{index}", &shard.to_string())),
                }
            })
            .collect();
        list.sort_by(|a, b| a.name.cmp(&b.name));
        list
    }
}

/// When this process started, ms since the Unix epoch (fixed at the first call, which
/// the service makes as it starts): the prefix of every `track_uid`.
pub fn instance_epoch() -> u64 {
    static EPOCH: OnceLock<u64> = OnceLock::new();
    *EPOCH.get_or_init(|| {
        SystemTime::now()
            .duration_since(SystemTime::UNIX_EPOCH)
            .map(|d| d.as_millis() as u64)
            .unwrap_or(0)
    })
}

/// A track ID unique across restarts of the instance: `EPOCH-ID`.
pub fn track_uid(epoch: u64, track_id: u64) -> String {
    format!("{epoch}-{track_id}")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(n: usize) -> Vec<String> {
        (0..n).map(|i| format!("pole-{i:04}")).collect()
    }

    #[test]
    fn the_hash_and_the_assignment_are_fixed() {
        // Pinned values: a change here reassigns every site's sensors.
        assert_eq!(stable_hash(b""), 0xf52a_15e9_a9b5_e89b);
        assert_eq!(stable_hash(b"north"), 0x85f3_4330_5927_dc6d);
        assert_eq!(owner("north", 3), 1);
        let a: Vec<u32> = names(50).iter().map(|n| owner(n, 5)).collect();
        let b: Vec<u32> = names(50).iter().map(|n| owner(n, 5)).collect();
        assert_eq!(a, b);
        assert_eq!(owner("anything", 1), 0);
        assert_eq!(owner("anything", 0), 0);
    }

    #[test]
    fn sensors_spread_evenly_over_the_instances() {
        let names = names(1000);
        for count in [2u32, 3, 4, 7, 10] {
            let mut per = vec![0usize; count as usize];
            for n in &names {
                per[owner(n, count) as usize] += 1;
            }
            let mean = 1000.0 / f64::from(count);
            for (i, &k) in per.iter().enumerate() {
                let off = (k as f64 - mean).abs() / mean;
                assert!(
                    off < 0.2,
                    "{count} shards: shard {i} has {k} (mean {mean:.0})"
                );
            }
        }
    }

    #[test]
    fn adding_an_instance_moves_about_one_in_count_and_only_to_it() {
        let names = names(1000);
        for count in [1u32, 2, 3, 5, 9] {
            let mut moved = 0usize;
            for n in &names {
                let (before, after) = (owner(n, count), owner(n, count + 1));
                if before != after {
                    assert_eq!(after, count, "{n} moved between old instances");
                    moved += 1;
                }
            }
            let expect = 1000.0 / f64::from(count + 1);
            let off = (moved as f64 - expect).abs() / expect;
            assert!(
                off < 0.2,
                "{count}→{}: {moved} moved, expected ~{expect:.0}",
                count + 1
            );
        }
    }

    #[test]
    fn shard_forms_and_the_statefulset_host_name() {
        assert_eq!(
            "1/3".parse(),
            Ok(ShardArg::Fixed(Shard::new(1, 3).unwrap()))
        );
        assert_eq!(" 0 / 1 ".parse(), Ok(ShardArg::Fixed(Shard::default())));
        assert_eq!("AUTO".parse(), Ok(ShardArg::Auto));
        for bad in ["3/3", "1", "a/2", "0/0", "-1/2", "1/2/3", "0/5000"] {
            assert!(bad.parse::<ShardArg>().is_err(), "{bad}");
        }
        let s = Shard::from_hostname("cyolo-2", Some(3)).unwrap();
        assert_eq!((s.index, s.count), (2, 3));
        let s = Shard::from_hostname("cyolo-sensors-0.cyolo.site.svc", Some(2)).unwrap();
        assert_eq!(s.index, 0);
        assert_eq!(
            Shard::from_hostname("cyolo-2", None),
            Err(ShardError::NoCount)
        );
        assert!(matches!(
            Shard::from_hostname("laptop", Some(2)),
            Err(ShardError::Hostname(_))
        ));
        assert!(Shard::from_hostname("cyolo-3", Some(3)).is_err());
        assert_eq!(Shard::new(1, 3).unwrap().to_string(), "1/3");
    }

    #[test]
    fn a_split_serves_each_sensor_exactly_once() {
        let specs: Vec<SensorSpec> = (0..12)
            .map(|i| {
                format!("s{i}=udp://127.0.0.1:{},type=hdl-32e", 3000 + i)
                    .parse()
                    .unwrap()
            })
            .collect();
        let peer = Some("http://cyolo-{index}.cyolo:8080".to_string());
        let mut seen = Vec::new();
        for index in 0..3 {
            let shard = Shard::new(index, 3).unwrap();
            let (here, cfg) = ShardConfig::split(specs.clone(), shard, peer.clone()).unwrap();
            assert_eq!(here.len() + cfg.elsewhere.len(), 12);
            assert!(here.iter().all(|s| shard.serves(&s.name)));
            for e in cfg.served_elsewhere() {
                assert_ne!(e.shard, index);
                assert_eq!(
                    e.url.as_deref(),
                    Some(format!("http://cyolo-{}.cyolo:8080", e.shard).as_str())
                );
            }
            seen.extend(here.into_iter().map(|s| s.name));
        }
        seen.sort();
        let mut all: Vec<String> = specs.iter().map(|s| s.name.clone()).collect();
        all.sort();
        assert_eq!(seen, all);
        let err = ShardConfig::split(specs, Shard::default(), Some("http://x:8080".into()));
        assert!(matches!(err, Err(ShardError::PeerUrl(_))));
    }

    #[test]
    fn a_pin_overrides_the_hash_for_its_sensor_only_and_is_checked_against_the_count() {
        let spec = |t: &str| -> SensorSpec { t.parse().unwrap() };
        let mut specs: Vec<SensorSpec> = (0..12)
            .map(|i| spec(&format!("s{i}=udp://127.0.0.1:{},type=hdl-32e", 3000 + i)))
            .collect();
        let three = |i| Shard::new(i, 3).unwrap();
        let hashed: Vec<u32> = specs.iter().map(|s| three(0).owner_of(&s.name)).collect();
        // Pin the first sensor away from where hashing put it.
        let pin = (hashed[0] + 1) % 3;
        specs[0].shard = Some(pin);
        assert_eq!(three(0).place(&specs[0]), Ok((pin, Placement::Pinned)));
        assert_eq!(
            three(0).place(&specs[1]),
            Ok((hashed[1], Placement::Hashed))
        );
        for index in 0..3 {
            let (here, cfg) = ShardConfig::split(specs.clone(), three(index), None).unwrap();
            let here: Vec<&str> = here.iter().map(|s| s.name.as_str()).collect();
            assert_eq!(
                here.contains(&"s0"),
                index == pin,
                "shard {index}: {here:?}"
            );
            // Every other sensor stays where hashing put it.
            for (i, s) in specs.iter().enumerate().skip(1) {
                assert_eq!(here.contains(&s.name.as_str()), hashed[i] == index);
            }
            for e in cfg.served_elsewhere() {
                let want = if e.name == "s0" {
                    (pin, Placement::Pinned)
                } else {
                    (e.shard, Placement::Hashed)
                };
                assert_eq!((e.shard, e.placement), want, "{e:?}");
            }
        }
        // A pin beyond the count stops the start with a clear error, whatever the shard.
        specs[5].shard = Some(3);
        let err = ShardConfig::split(specs.clone(), three(1), None).unwrap_err();
        assert!(matches!(
            err,
            ShardError::Pinned {
                index: 3,
                count: 3,
                ..
            }
        ));
        let text = err.to_string();
        assert!(
            text.contains("\"s5\"") && text.contains("shard=3") && text.contains("0..3"),
            "{text}"
        );
        assert_eq!(Placement::of(&specs[5]), Placement::Pinned);
        assert_eq!(Placement::of(&specs[6]), Placement::Hashed);
    }

    #[test]
    fn track_uids_carry_the_epoch() {
        let e = instance_epoch();
        assert_eq!(instance_epoch(), e, "fixed for the process");
        assert!(e > 1_700_000_000_000, "ms since the Unix epoch");
        assert_eq!(track_uid(1_766_570_000_123, 42), "1766570000123-42");
    }
}
