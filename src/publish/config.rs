//! What configures the MQTT publisher: the broker URL (`mqtt://` or `mqtts://`), the
//! credentials, the TLS roots, the topic layout under a prefix, the queue bound and the
//! zones interval; checked before anything connects.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

/// The default port of `mqtt://`.
pub const MQTT_PORT: u16 = 1883;
/// The default port of `mqtts://`.
pub const MQTTS_PORT: u16 = 8883;
/// The default bound of a sensor's outgoing queue, messages.
pub const DEFAULT_QUEUE: usize = 1000;
/// The default interval of the retained `zones` message.
pub const DEFAULT_ZONES_INTERVAL: Duration = Duration::from_secs(5);
/// The default site (`--site`), and so the default prefix `cyolo/default`.
pub const DEFAULT_SITE: &str = "default";

/// Why the MQTT settings were refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The broker URL is malformed.
    #[error("--mqtt-url {url:?}: {why} (expected mqtt://HOST[:PORT] or mqtts://HOST[:PORT])")]
    Url {
        /// The URL given.
        url: String,
        /// What is wrong.
        why: &'static str,
    },
    /// The site name is not usable in a topic.
    #[error("--site {0:?} must be 1-64 letters, digits, '-', '_' or '.'")]
    Site(String),
    /// The topic prefix is not usable.
    #[error("--mqtt-topic-prefix {prefix:?}: {why}")]
    Prefix {
        /// The prefix given.
        prefix: String,
        /// What is wrong.
        why: &'static str,
    },
    /// A file could not be read.
    #[error("{what} {path}: {source}")]
    File {
        /// Which flag's file.
        what: &'static str,
        /// Its path.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The password file is empty or the password comes without a user name.
    #[error("{0}")]
    Credentials(&'static str),
    /// The CA file holds no usable certificate, or the TLS settings were refused.
    #[error("MQTT TLS: {0}")]
    Tls(String),
    /// A bound or interval is zero.
    #[error("{0} must be at least 1")]
    Zero(&'static str),
}

/// Plain TCP or TLS.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scheme {
    /// `mqtt://`: plain TCP.
    Mqtt,
    /// `mqtts://`: TLS (rustls).
    Mqtts,
}

/// A parsed `--mqtt-url`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BrokerUrl {
    /// Plain or TLS.
    pub scheme: Scheme,
    /// Host name or IP address (no brackets).
    pub host: String,
    /// Port.
    pub port: u16,
}

impl std::fmt::Display for BrokerUrl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let scheme = match self.scheme {
            Scheme::Mqtt => "mqtt",
            Scheme::Mqtts => "mqtts",
        };
        if self.host.contains(':') {
            write!(f, "{scheme}://[{}]:{}", self.host, self.port)
        } else {
            write!(f, "{scheme}://{}:{}", self.host, self.port)
        }
    }
}

impl std::str::FromStr for BrokerUrl {
    type Err = ConfigError;

    /// `mqtt://HOST[:PORT]` or `mqtts://HOST[:PORT]` (IPv6 hosts in brackets); no user
    /// name, password, path or query (credentials come from their own flags).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = |why| ConfigError::Url {
            url: s.to_string(),
            why,
        };
        let (scheme, rest) = if let Some(r) = s.strip_prefix("mqtt://") {
            (Scheme::Mqtt, r)
        } else if let Some(r) = s.strip_prefix("mqtts://") {
            (Scheme::Mqtts, r)
        } else {
            return Err(bad("the scheme must be mqtt:// or mqtts://"));
        };
        let rest = rest.strip_suffix('/').unwrap_or(rest);
        if rest.contains('@') {
            return Err(bad(
                "no credentials in the URL: use --mqtt-username and --mqtt-password-file",
            ));
        }
        if rest.contains(['/', '?', '#']) {
            return Err(bad("no path or query after the host and port"));
        }
        let default_port = match scheme {
            Scheme::Mqtt => MQTT_PORT,
            Scheme::Mqtts => MQTTS_PORT,
        };
        let (host, port) = if let Some(v6) = rest.strip_prefix('[') {
            let (host, after) = v6.split_once(']').ok_or_else(|| bad("unclosed '['"))?;
            match after {
                "" => (host, None),
                p => (
                    host,
                    Some(p.strip_prefix(':').ok_or_else(|| bad("junk after ']'"))?),
                ),
            }
        } else {
            match rest.split_once(':') {
                Some((h, p)) => (h, Some(p)),
                None => (rest, None),
            }
        };
        if host.is_empty() {
            return Err(bad("no host"));
        }
        let port = match port {
            None => default_port,
            Some(p) => match p.parse::<u16>() {
                Ok(0) | Err(_) => return Err(bad("the port must be a number in 1-65535")),
                Ok(p) => p,
            },
        };
        Ok(BrokerUrl {
            scheme,
            host: host.to_string(),
            port,
        })
    }
}

/// The four topics of one sensor: `<prefix>/<sensor>/{objects,events,zones,status}`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topics {
    /// Every answered rotation's tracked objects (QoS 0).
    pub objects: String,
    /// Zone events (QoS 1).
    pub events: String,
    /// Zone counts and occupancy (QoS 1, retained).
    pub zones: String,
    /// `online` / `offline` (QoS 1, retained; `offline` is the last will).
    pub status: String,
}

impl Topics {
    /// The topics of `sensor` under `prefix`.
    pub fn new(prefix: &str, sensor: &str) -> Self {
        let t = |kind: &str| format!("{prefix}/{sensor}/{kind}");
        Topics {
            objects: t("objects"),
            events: t("events"),
            zones: t("zones"),
            status: t("status"),
        }
    }
}

/// Which of a sensor's topics a message goes to (the `topic_kind` metric label).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, strum::EnumIter, strum::IntoStaticStr)]
#[strum(serialize_all = "snake_case")]
pub enum TopicKind {
    /// `…/objects`.
    Objects,
    /// `…/events`.
    Events,
    /// `…/zones`.
    Zones,
    /// `…/status`.
    Status,
}

/// The user name and password the broker is given.
#[derive(Clone, PartialEq, Eq)]
pub struct Credentials {
    /// User name.
    pub username: String,
    /// Password (from `--mqtt-password-file`; never logged).
    pub password: Option<String>,
}

impl std::fmt::Debug for Credentials {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Credentials")
            .field("username", &self.username)
            .field("password", &self.password.as_ref().map(|_| "<hidden>"))
            .finish()
    }
}

/// Everything the publisher needs, checked.
#[derive(Debug, Clone)]
pub struct MqttConfig {
    /// The broker.
    pub url: BrokerUrl,
    /// The site (`--site`): part of the default prefix and of the client IDs.
    pub site: String,
    /// The topic prefix, no trailing `/` (default `cyolo/<site>`).
    pub prefix: String,
    /// User name and password, if the broker wants them.
    pub credentials: Option<Credentials>,
    /// The TLS client settings of `mqtts://` (`None` for `mqtt://`).
    pub tls: Option<Arc<rustls::ClientConfig>>,
    /// The bound of each sensor's outgoing queue, messages.
    pub queue: usize,
    /// How often each sensor's retained `zones` message is sent.
    pub zones_interval: Duration,
    /// Leave Nagle's algorithm on for the broker connections (`--mqtt-tcp-nodelay false`);
    /// by default TCP_NODELAY is set and a message goes out at once.
    pub nagle: bool,
}

/// The settings as the flags give them, before they are checked ([`MqttSettings::check`]).
#[derive(Debug, Clone, Default)]
pub struct MqttSettings {
    /// `--mqtt-url`.
    pub url: String,
    /// `--site`.
    pub site: String,
    /// `--mqtt-topic-prefix` (`None`: `cyolo/<site>`).
    pub prefix: Option<String>,
    /// `--mqtt-username`.
    pub username: Option<String>,
    /// `--mqtt-password-file`.
    pub password_file: Option<PathBuf>,
    /// `--mqtt-ca-file` (`None` with `mqtts://`: the system's roots).
    pub ca_file: Option<PathBuf>,
    /// `--mqtt-queue`.
    pub queue: usize,
    /// `--mqtt-zones-interval-s`.
    pub zones_interval_s: f64,
    /// `--mqtt-tcp-nodelay false`.
    pub nagle: bool,
}

/// Whether `s` may be a topic level of ours (site, sensor): 1-64 of `[A-Za-z0-9._-]`.
pub fn is_topic_name(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 64
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.'))
}

fn check_prefix(prefix: &str) -> Result<String, ConfigError> {
    let bad = |why| ConfigError::Prefix {
        prefix: prefix.to_string(),
        why,
    };
    let p = prefix.trim_end_matches('/');
    if p.is_empty() {
        return Err(bad("must not be empty"));
    }
    if p.starts_with('/') {
        return Err(bad("must not start with '/'"));
    }
    if p.contains(['+', '#', '\0']) {
        return Err(bad("must not contain the wildcards '+' or '#' (or NUL)"));
    }
    if p.split('/').any(str::is_empty) {
        return Err(bad("must not contain an empty level ('//')"));
    }
    if p.len() > 200 {
        return Err(bad("longer than 200 bytes"));
    }
    Ok(p.to_string())
}

fn read(what: &'static str, path: &Path) -> Result<Vec<u8>, ConfigError> {
    std::fs::read(path).map_err(|source| ConfigError::File {
        what,
        path: path.to_path_buf(),
        source,
    })
}

/// The rustls client settings for the broker: roots from `ca_file` (PEM) or the system's.
pub fn tls_config(ca_file: Option<&Path>) -> Result<rustls::ClientConfig, ConfigError> {
    use rustls::pki_types::CertificateDer;
    use rustls::pki_types::pem::PemObject;
    let mut roots = rustls::RootCertStore::empty();
    match ca_file {
        Some(path) => {
            let pem = read("--mqtt-ca-file", path)?;
            let certs = CertificateDer::pem_slice_iter(&pem)
                .collect::<Result<Vec<_>, _>>()
                .map_err(|e| ConfigError::Tls(format!("{}: {e}", path.display())))?;
            let (added, _) = roots.add_parsable_certificates(certs);
            if added == 0 {
                return Err(ConfigError::Tls(format!(
                    "{}: no usable CA certificate (PEM)",
                    path.display()
                )));
            }
        }
        None => {
            let found = rustls_native_certs::load_native_certs();
            roots.add_parsable_certificates(found.certs);
            if roots.is_empty() {
                return Err(ConfigError::Tls(
                    "no system CA certificate found; give --mqtt-ca-file".into(),
                ));
            }
        }
    }
    Ok(
        rustls::ClientConfig::builder_with_provider(crate::tls::provider())
            .with_safe_default_protocol_versions()
            .map_err(|e| ConfigError::Tls(e.to_string()))?
            .with_root_certificates(roots)
            .with_no_client_auth(),
    )
}

impl MqttSettings {
    /// Checks the settings and reads their files.
    pub fn check(&self) -> Result<MqttConfig, ConfigError> {
        let url: BrokerUrl = self.url.parse()?;
        if !is_topic_name(&self.site) {
            return Err(ConfigError::Site(self.site.clone()));
        }
        let prefix = check_prefix(
            self.prefix
                .as_deref()
                .unwrap_or(&format!("cyolo/{}", self.site)),
        )?;
        let password = match &self.password_file {
            Some(path) => {
                let bytes = read("--mqtt-password-file", path)?;
                let text = String::from_utf8(bytes).map_err(|_| {
                    ConfigError::Credentials("--mqtt-password-file is not UTF-8 text")
                })?;
                let pw = text.trim_end_matches(['\r', '\n']).to_string();
                if pw.is_empty() {
                    return Err(ConfigError::Credentials("--mqtt-password-file is empty"));
                }
                Some(pw)
            }
            None => None,
        };
        let credentials = match (&self.username, password) {
            (Some(u), password) if !u.is_empty() => Some(Credentials {
                username: u.clone(),
                password,
            }),
            (Some(_), _) => return Err(ConfigError::Credentials("--mqtt-username is empty")),
            (None, Some(_)) => {
                return Err(ConfigError::Credentials(
                    "--mqtt-password-file needs --mqtt-username",
                ));
            }
            (None, None) => None,
        };
        let tls = match url.scheme {
            Scheme::Mqtts => Some(Arc::new(tls_config(self.ca_file.as_deref())?)),
            Scheme::Mqtt if self.ca_file.is_some() => {
                return Err(ConfigError::Tls(
                    "--mqtt-ca-file needs an mqtts:// --mqtt-url".into(),
                ));
            }
            Scheme::Mqtt => None,
        };
        if self.queue == 0 {
            return Err(ConfigError::Zero("--mqtt-queue"));
        }
        let zones_interval = Duration::try_from_secs_f64(self.zones_interval_s)
            .ok()
            .filter(|d| !d.is_zero())
            .ok_or(ConfigError::Zero("--mqtt-zones-interval-s"))?;
        Ok(MqttConfig {
            url,
            site: self.site.clone(),
            prefix,
            credentials,
            tls,
            queue: self.queue,
            zones_interval,
            nagle: self.nagle,
        })
    }
}

impl MqttConfig {
    /// The topics of `sensor`.
    pub fn topics(&self, sensor: &str) -> Topics {
        Topics::new(&self.prefix, sensor)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings(url: &str) -> MqttSettings {
        MqttSettings {
            url: url.into(),
            site: DEFAULT_SITE.into(),
            queue: DEFAULT_QUEUE,
            zones_interval_s: 5.0,
            ..MqttSettings::default()
        }
    }

    #[test]
    fn urls_parse_with_default_ports_and_refuse_what_they_cannot_mean() {
        let u: BrokerUrl = "mqtt://broker.local".parse().unwrap();
        assert_eq!(
            (u.scheme, u.host.as_str(), u.port),
            (Scheme::Mqtt, "broker.local", 1883)
        );
        let u: BrokerUrl = "mqtts://10.0.0.5:18883/".parse().unwrap();
        assert_eq!((u.scheme, u.port), (Scheme::Mqtts, 18883));
        let u: BrokerUrl = "mqtt://[::1]:1884".parse().unwrap();
        assert_eq!((u.host.as_str(), u.port), ("::1", 1884));
        assert_eq!(u.to_string(), "mqtt://[::1]:1884");
        for bad in [
            "tcp://h:1883",
            "mqtt://",
            "mqtt://h:0",
            "mqtt://h:99999",
            "mqtt://u:p@h",
            "mqtt://h/topic",
            "mqtt://[::1",
        ] {
            let e = bad.parse::<BrokerUrl>().unwrap_err().to_string();
            assert!(e.contains("--mqtt-url"), "{bad}: {e}");
        }
    }

    #[test]
    fn the_prefix_defaults_to_the_site_and_refuses_wildcards() {
        let c = settings("mqtt://127.0.0.1").check().unwrap();
        assert_eq!(c.prefix, "cyolo/default");
        assert_eq!(c.topics("pole").events, "cyolo/default/pole/events");
        let mut s = settings("mqtt://127.0.0.1");
        s.site = "north-gate".into();
        assert_eq!(s.check().unwrap().prefix, "cyolo/north-gate");
        s.prefix = Some("city/traffic/".into());
        assert_eq!(
            s.check().unwrap().topics("a").status,
            "city/traffic/a/status"
        );
        for bad in ["", "/x", "a/+/b", "a/#", "a//b"] {
            s.prefix = Some(bad.into());
            assert!(
                matches!(s.check(), Err(ConfigError::Prefix { .. })),
                "{bad}"
            );
        }
        s.prefix = None;
        s.site = "a/b".into();
        assert!(matches!(s.check(), Err(ConfigError::Site(_))));
    }

    #[test]
    fn credentials_come_from_a_file_and_need_a_user() {
        let dir = tempfile::tempdir().unwrap();
        let pw = dir.path().join("pw");
        std::fs::write(&pw, "s3cret\n").unwrap();
        let mut s = settings("mqtt://127.0.0.1");
        s.password_file = Some(pw.clone());
        assert!(matches!(s.check(), Err(ConfigError::Credentials(_))));
        s.username = Some("cyolo".into());
        let c = s.check().unwrap().credentials.unwrap();
        assert_eq!(c.password.as_deref(), Some("s3cret"));
        assert!(!format!("{c:?}").contains("s3cret"));
        std::fs::write(&pw, "\n").unwrap();
        assert!(matches!(s.check(), Err(ConfigError::Credentials(_))));
        s.password_file = Some(dir.path().join("absent"));
        assert!(s.check().unwrap_err().to_string().contains("absent"));
    }

    #[test]
    fn tls_needs_a_usable_ca_and_an_mqtts_url() {
        let dir = tempfile::tempdir().unwrap();
        let ca = dir.path().join("ca.pem");
        std::fs::write(&ca, "not a certificate").unwrap();
        let mut s = settings("mqtts://127.0.0.1");
        s.ca_file = Some(ca.clone());
        assert!(matches!(s.check(), Err(ConfigError::Tls(_))));
        let cert = rcgen::generate_simple_self_signed(vec!["localhost".into()]).unwrap();
        std::fs::write(&ca, cert.cert.pem()).unwrap();
        assert!(s.check().unwrap().tls.is_some());
        s.url = "mqtt://127.0.0.1".into();
        assert!(matches!(s.check(), Err(ConfigError::Tls(_))));
    }

    #[test]
    fn zero_bounds_are_refused() {
        let mut s = settings("mqtt://127.0.0.1");
        s.queue = 0;
        assert!(matches!(s.check(), Err(ConfigError::Zero("--mqtt-queue"))));
        s.queue = 1;
        s.zones_interval_s = 0.0;
        assert!(s.check().is_err());
        s.zones_interval_s = f64::NAN;
        assert!(s.check().is_err());
    }
}
