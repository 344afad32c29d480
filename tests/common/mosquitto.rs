//! A real MQTT broker for the publisher's tests: Debian's `mosquitto` on a free loopback
//! port with a generated config (anonymous, password file, TLS, persistence), and
//! `mosquitto_sub` as the reading client, its lines collected in a file.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// The directories Debian puts the broker and its clients in (`/usr/sbin` is not on every
/// user's `PATH`).
const DIRS: [&str; 4] = ["/usr/sbin", "/usr/bin", "/usr/local/sbin", "/usr/local/bin"];

/// The path of program `name`, from `PATH` or [`DIRS`].
pub fn program(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain(DIRS.iter().map(PathBuf::from))
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

/// Whether `mosquitto`, `mosquitto_sub` and `mosquitto_passwd` are installed; when not,
/// reports it ([`super::input::missing`]: fails under CI) and the test returns.
pub fn installed() -> bool {
    let missing: Vec<_> = ["mosquitto", "mosquitto_sub", "mosquitto_passwd"]
        .into_iter()
        .filter(|p| program(p).is_none())
        .collect();
    if missing.is_empty() {
        return true;
    }
    super::input::missing(
        &format!("the MQTT broker and clients ({})", missing.join(", ")),
        "install Debian's mosquitto and mosquitto-clients (apt-get install mosquitto mosquitto-clients)",
    );
    false
}

/// A free TCP port on 127.0.0.1 (bound, then let go).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// How a broker is set up.
#[derive(Debug, Clone, Default)]
pub struct BrokerConfig {
    /// A password file (`mosquitto_passwd`) with this user and password; anonymous
    /// clients are then refused.
    pub user: Option<(String, String)>,
    /// TLS with this CA, certificate and key (PEM files).
    pub tls: Option<(PathBuf, PathBuf, PathBuf)>,
    /// Sessions and queued messages survive a restart (persistence on, QoS 0 messages
    /// queued for offline persistent sessions too).
    pub persistent: bool,
}

/// A running `mosquitto`; killed when dropped.
pub struct Broker {
    child: Option<Child>,
    conf: PathBuf,
    /// Its port.
    pub port: u16,
    log: PathBuf,
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
}

impl Broker {
    /// Writes the config into `dir` and starts the broker on a free port.
    pub fn start(dir: &Path, config: &BrokerConfig) -> Broker {
        let port = free_port();
        let mut conf = format!("listener {port} 127.0.0.1\n");
        // Running as root, mosquitto would switch to the `mosquitto` user, who cannot read
        // the test's files.
        if is_root() {
            conf.push_str("user root\n");
        }
        match &config.user {
            Some((user, password)) => {
                let file = dir.join("passwd");
                let ok = Command::new(program("mosquitto_passwd").unwrap())
                    .args(["-b", "-c"])
                    .arg(&file)
                    .args([user, password])
                    .status()
                    .unwrap()
                    .success();
                assert!(ok, "mosquitto_passwd failed");
                conf.push_str(&format!(
                    "allow_anonymous false\npassword_file {}\n",
                    file.display()
                ));
            }
            None => conf.push_str("allow_anonymous true\n"),
        }
        if let Some((ca, cert, key)) = &config.tls {
            conf.push_str(&format!(
                "cafile {}\ncertfile {}\nkeyfile {}\n",
                ca.display(),
                cert.display(),
                key.display()
            ));
        }
        if config.persistent {
            let store = dir.join("store");
            std::fs::create_dir_all(&store).unwrap();
            conf.push_str(&format!(
                "persistence true\npersistence_location {}/\nqueue_qos0_messages true\n\
                 max_queued_messages 0\nautosave_interval 1\n",
                store.display()
            ));
        } else {
            conf.push_str("persistence false\n");
        }
        let conf_path = dir.join(format!("mosquitto-{port}.conf"));
        std::fs::write(&conf_path, conf).unwrap();
        let mut b = Broker {
            child: None,
            conf: conf_path,
            port,
            log: dir.join(format!("mosquitto-{port}.log")),
        };
        b.restart();
        b
    }

    /// Starts the broker again on its port (after [`stop`](Self::stop)).
    pub fn restart(&mut self) {
        assert!(self.child.is_none(), "the broker is running");
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.log)
            .unwrap();
        let child = Command::new(program("mosquitto").unwrap())
            .arg("-c")
            .arg(&self.conf)
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap();
        self.child = Some(child);
        for _ in 0..100 {
            if std::net::TcpStream::connect(("127.0.0.1", self.port)).is_ok() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        panic!("mosquitto does not listen on {}: {}", self.port, self.log());
    }

    /// Stops the broker (SIGTERM: it saves its persistent state) and waits for it.
    pub fn stop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = Command::new("kill")
                .args(["-TERM", &c.id().to_string()])
                .status();
            for _ in 0..100 {
                if c.try_wait().unwrap().is_some() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// Sends `sig` (`STOP`, `CONT`) to the running broker; whether it was delivered.
    fn signal(&self, sig: &str) -> bool {
        self.child.as_ref().is_some_and(|c| {
            Command::new("kill")
                .args([format!("-{sig}"), c.id().to_string()])
                .status()
                .is_ok_and(|s| s.success())
        })
    }

    /// Freezes the broker (SIGSTOP): its connections stay open and the kernel still
    /// accepts bytes into their buffers, but nothing is read, acknowledged or delivered,
    /// as a broker stuck on a full disk or a hung host looks from the network.
    pub fn pause(&self) -> bool {
        self.signal("STOP")
    }

    /// Lets a paused broker go on (SIGCONT).
    pub fn resume(&self) -> bool {
        self.signal("CONT")
    }

    /// What the broker logged.
    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// `mqtt://127.0.0.1:PORT`.
    pub fn url(&self) -> String {
        format!("mqtt://127.0.0.1:{}", self.port)
    }
}

impl Drop for Broker {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A `mosquitto_sub` reading `topic` (`-v`: one `TOPIC PAYLOAD` a line) into a file;
/// killed when dropped.
pub struct Subscriber {
    child: Child,
    out: tempfile::NamedTempFile,
}

impl Subscriber {
    /// Subscribes at QoS 1 with a persistent session under client ID `id` (it reconnects
    /// by itself when the broker comes back); `extra`: TLS or credential flags.
    pub fn start(broker: &Broker, topic: &str, id: &str, extra: &[&str]) -> Subscriber {
        let out = tempfile::NamedTempFile::new().unwrap();
        let child = Command::new(program("mosquitto_sub").unwrap())
            .args(["-h", "127.0.0.1", "-p", &broker.port.to_string()])
            .args(["-t", topic, "-v", "-q", "1", "-c", "-i", id])
            .args(extra)
            .stdout(out.reopen().unwrap())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        Subscriber { child, out }
    }

    /// Every `(topic, payload)` received so far (whole lines only).
    pub fn messages(&self) -> Vec<(String, serde_json::Value)> {
        let text = std::fs::read_to_string(self.out.path()).unwrap_or_default();
        let mut lines: Vec<&str> = text.split('\n').collect();
        lines.pop(); // an unfinished last line, or the empty string after the last '\n'
        lines
            .into_iter()
            .filter_map(|l| {
                let (topic, payload) = l.split_once(' ')?;
                let v = serde_json::from_str(payload)
                    .unwrap_or_else(|e| panic!("not JSON on {topic}: {e}: {payload}"));
                Some((topic.to_string(), v))
            })
            .collect()
    }
}

impl Drop for Subscriber {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The retained message of `topic` (`mosquitto_sub -C 1 -W 5 --retained-only`), if any.
pub fn retained(broker: &Broker, topic: &str, extra: &[&str]) -> Option<serde_json::Value> {
    let out = Command::new(program("mosquitto_sub").unwrap())
        .args(["-h", "127.0.0.1", "-p", &broker.port.to_string()])
        .args(["-t", topic, "-C", "1", "-W", "5", "--retained-only"])
        .args(extra)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.trim()).ok()
}

/// A CA and a certificate it signed for `localhost` and 127.0.0.1, as PEM files in `dir`:
/// (ca, cert, key).
pub fn ca_and_server_cert(dir: &Path, name: &str) -> (PathBuf, PathBuf, PathBuf) {
    use rcgen::{BasicConstraints, CertificateParams, CertifiedIssuer, IsCa, KeyPair};
    let mut ca = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca.distinguished_name
        .push(rcgen::DnType::CommonName, format!("{name} test CA"));
    let ca = CertifiedIssuer::self_signed(ca, KeyPair::generate().unwrap()).unwrap();
    let key = KeyPair::generate().unwrap();
    let leaf = CertificateParams::new(vec!["localhost".to_string(), "127.0.0.1".to_string()])
        .unwrap()
        .signed_by(&key, &ca)
        .unwrap();
    let files = (
        dir.join(format!("{name}-ca.pem")),
        dir.join(format!("{name}-cert.pem")),
        dir.join(format!("{name}-key.pem")),
    );
    std::fs::write(&files.0, ca.pem()).unwrap();
    std::fs::write(&files.1, leaf.pem()).unwrap();
    std::fs::write(&files.2, key.serialize_pem()).unwrap();
    files
}
