//! The MQTT flags of `cyolo serve` (`--mqtt-url` and the rest), checked into a
//! [`MqttConfig`]; see `docs/mqtt.md`.

use complex_yolo::publish::config::{DEFAULT_QUEUE, DEFAULT_SITE, DEFAULT_ZONES_INTERVAL};
use complex_yolo::publish::{MqttConfig, MqttSettings};
use std::path::PathBuf;

/// MQTT publishing of `cyolo serve`.
#[derive(clap::Args, Debug, Clone)]
pub struct MqttArgs {
    /// Publish every live sensor's tracks, zone events, zone counts and status to this MQTT
    /// broker: `mqtt://HOST[:PORT]` (default port 1883) or `mqtts://HOST[:PORT]` (TLS,
    /// default port 8883). None: no publishing. Topics, messages and schemas: docs/mqtt.md.
    #[arg(long, env = "CYOLO_MQTT_URL")]
    pub mqtt_url: Option<String>,
    /// With mqtts://: the CA certificate(s) (PEM) the broker's certificate must chain to
    /// (default: the system's roots).
    #[arg(long, env = "CYOLO_MQTT_CA_FILE", requires = "mqtt_url")]
    pub mqtt_ca_file: Option<PathBuf>,
    /// The user name given to the broker.
    #[arg(long, env = "CYOLO_MQTT_USERNAME", requires = "mqtt_url")]
    pub mqtt_username: Option<String>,
    /// A file holding the broker password (its first line, trailing newline dropped);
    /// needs --mqtt-username.
    #[arg(long, env = "CYOLO_MQTT_PASSWORD_FILE", requires = "mqtt_username")]
    pub mqtt_password_file: Option<PathBuf>,
    /// The site's name: the default topic prefix is `cyolo/<site>` and the MQTT client IDs
    /// start `cyolo-<site>-<sensor>`.
    #[arg(long, env = "CYOLO_SITE", default_value = DEFAULT_SITE)]
    pub site: String,
    /// The topic prefix: a sensor publishes to `<prefix>/<sensor>/objects|events|zones|status`
    /// (default `cyolo/<site>`).
    #[arg(long, env = "CYOLO_MQTT_TOPIC_PREFIX", requires = "mqtt_url")]
    pub mqtt_topic_prefix: Option<String>,
    /// Each sensor's outgoing queue, messages: while the broker is down or slow the oldest
    /// queued message makes room for a new one (counted in
    /// `cyolo_mqtt_dropped_total{reason="queue_full"}`); the detector never waits.
    #[arg(long, env = "CYOLO_MQTT_QUEUE", default_value_t = DEFAULT_QUEUE)]
    pub mqtt_queue: usize,
    /// Seconds between two retained `zones` messages of a sensor (counts and occupancy).
    #[arg(long, env = "CYOLO_MQTT_ZONES_INTERVAL_S", default_value_t = DEFAULT_ZONES_INTERVAL.as_secs_f64())]
    pub mqtt_zones_interval_s: f64,
    /// Set TCP_NODELAY on the broker connections (`true`, the default): a message goes out
    /// at once. `false` lets Nagle's algorithm hold a message written while the previous
    /// one is unacknowledged (a rotation's `events` after its `objects`) until the
    /// broker's delayed ACK, up to ~40 ms on Linux.
    #[arg(long, env = "CYOLO_MQTT_TCP_NODELAY", default_value_t = true, action = clap::ArgAction::Set)]
    pub mqtt_tcp_nodelay: bool,
}

impl MqttArgs {
    /// The checked settings, `None` without `--mqtt-url`.
    pub fn config(&self) -> anyhow::Result<Option<MqttConfig>> {
        let Some(url) = &self.mqtt_url else {
            return Ok(None);
        };
        let settings = MqttSettings {
            url: url.clone(),
            site: self.site.clone(),
            prefix: self.mqtt_topic_prefix.clone(),
            username: self.mqtt_username.clone(),
            password_file: self.mqtt_password_file.clone(),
            ca_file: self.mqtt_ca_file.clone(),
            queue: self.mqtt_queue,
            zones_interval_s: self.mqtt_zones_interval_s,
            nagle: !self.mqtt_tcp_nodelay,
        };
        Ok(Some(settings.check()?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        mqtt: MqttArgs,
    }

    #[test]
    fn no_url_no_publisher_and_the_defaults_are_documented_ones() {
        let a = Cli::try_parse_from(["serve"]).unwrap().mqtt;
        assert!(a.config().unwrap().is_none());
        assert_eq!(a.mqtt_queue, 1000);
        assert_eq!(a.mqtt_zones_interval_s, 5.0);
        assert!(a.mqtt_tcp_nodelay);
        let a = Cli::try_parse_from([
            "serve",
            "--mqtt-url",
            "mqtt://127.0.0.1:1884",
            "--site",
            "gate",
        ])
        .unwrap()
        .mqtt;
        let c = a.config().unwrap().unwrap();
        assert_eq!(c.prefix, "cyolo/gate");
        assert_eq!(c.url.port, 1884);
        assert!(!c.nagle, "TCP_NODELAY is the default");
        let url = ["serve", "--mqtt-url", "mqtt://h"];
        let off = [&url[..], &["--mqtt-tcp-nodelay", "false"]].concat();
        let a = Cli::try_parse_from(off).unwrap().mqtt;
        assert!(a.config().unwrap().unwrap().nagle);
    }

    #[test]
    fn flags_that_need_the_url_or_a_user_are_refused_alone() {
        assert!(Cli::try_parse_from(["serve", "--mqtt-username", "u"]).is_err());
        assert!(
            Cli::try_parse_from([
                "serve",
                "--mqtt-url",
                "mqtt://h",
                "--mqtt-password-file",
                "p"
            ])
            .is_err()
        );
        let a = Cli::try_parse_from(["serve", "--mqtt-url", "http://h"])
            .unwrap()
            .mqtt;
        assert!(a.config().unwrap_err().to_string().contains("mqtt://"));
    }
}
