//! Optional API keys (`cyolo serve --api-key-file`): the key file, hashing, the check and
//! the roles.
//!
//! The file holds one entry per client: a `name` (the `client` label of
//! `cyolo_auth_requests_total`), the SHA-256 hex digest of its key (`cyolo hash-key`
//! prints it; keys are never stored in clear) and a [`Role`]. Two formats:
//!
//! ```yaml
//! # keys.yaml (a `.yaml` / `.yml` file, or one starting with `keys:`)
//! keys:
//!   - name: ingest-a
//!     role: detect
//!     sha256: 9f86d081884c7d659a2feaa0c55ad015a3bf4f1b2b0b822cd15d6c15b0f00a08
//! ```
//!
//! ```text
//! # keys.txt: NAME ROLE SHA256 a line; `#` starts a comment
//! ingest-a detect 9f86d081884c7d659a2feaa0c55ad015a3bf4f1b2b0b822cd15d6c15b0f00a08
//! ```
//!
//! A presented key is hashed and its digest compared with every entry's in constant time
//! ([`subtle`]), so neither the time nor an early exit tells how much of a guess was right.
//! How a refusal is answered (HTTP 401 / 403, gRPC `UNAUTHENTICATED` /
//! `PERMISSION_DENIED`) is the error table's business ([`crate::pipeline::ErrorKind`]).

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use subtle::ConstantTimeEq;

/// The `client` label of a caller whose key is missing or unknown.
pub const UNKNOWN_CLIENT: &str = "-";
/// The header that may carry a key instead of `Authorization: Bearer KEY`.
pub const API_KEY_HEADER: &str = "x-api-key";
/// Keys shorter than this are accepted but `cyolo hash-key` warns about them.
pub const MIN_RECOMMENDED_KEY_LEN: usize = 16;
/// Longest client name.
pub const MAX_NAME_LEN: usize = 64;

/// What a client may call.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    utoipa::ToSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Detect, render, stream, subscribe and the read-only `GET` endpoints.
    Detect,
    /// Everything, `/v1/admin/*` included.
    Admin,
}

impl Role {
    /// The name in the key file, e.g. `detect`.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Detect => "detect",
            Role::Admin => "admin",
        }
    }

    /// Whether a client of this role may call what needs `needed`.
    pub fn allows(self, needed: Role) -> bool {
        self >= needed
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Role {
    type Err = String;

    fn from_str(s: &str) -> Result<Role, String> {
        match s {
            "detect" => Ok(Role::Detect),
            "admin" => Ok(Role::Admin),
            other => Err(format!("unknown role {other:?} (detect or admin)")),
        }
    }
}

/// The SHA-256 digest of `key`.
pub fn digest(key: &str) -> [u8; 32] {
    Sha256::digest(key.as_bytes()).into()
}

/// The SHA-256 of `key` as 64 lower-case hex digits: what the key file stores.
pub fn hash_key(key: &str) -> String {
    digest(key).iter().map(|b| format!("{b:02x}")).collect()
}

/// Checks that `key` can be sent in an HTTP header or gRPC metadata: not empty, visible
/// ASCII only (no spaces, which header parsers trim).
pub fn check_key_text(key: &str) -> Result<(), String> {
    if key.is_empty() {
        return Err("the key is empty".into());
    }
    if let Some(c) = key.chars().find(|c| !c.is_ascii_graphic()) {
        return Err(format!(
            "the key holds {c:?}: keys are visible ASCII without spaces"
        ));
    }
    Ok(())
}

/// 64 hex digits → 32 bytes.
fn parse_digest(hex: &str) -> Result<[u8; 32], String> {
    let bad = || {
        format!(
            "`sha256` must be 64 hex digits (a SHA-256 digest, `cyolo hash-key` prints it), \
             found {} characters",
            hex.len()
        )
    };
    if hex.len() != 64 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(bad());
    }
    let mut out = [0u8; 32];
    for (i, byte) in out.iter_mut().enumerate() {
        *byte = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).map_err(|_| bad())?;
    }
    Ok(out)
}

/// Checks a client name (it becomes a Prometheus label value and shows in logs).
fn check_name(name: &str) -> Result<(), String> {
    let ok = |c: char| c.is_ascii_alphanumeric() || "_.-@".contains(c);
    if name.is_empty() || name.len() > MAX_NAME_LEN || !name.chars().all(ok) {
        return Err(format!(
            "name {name:?} must be 1 to {MAX_NAME_LEN} of A-Z a-z 0-9 _ . - @"
        ));
    }
    if name == UNKNOWN_CLIENT {
        return Err(format!(
            "name {UNKNOWN_CLIENT:?} is reserved for unknown callers"
        ));
    }
    Ok(())
}

/// One configured client.
#[derive(Clone)]
pub struct Client {
    name: String,
    role: Role,
    digest: [u8; 32],
}

impl Client {
    /// A client from its name, role and the SHA-256 hex digest of its key.
    pub fn new(name: &str, role: Role, sha256: &str) -> Result<Client, String> {
        check_name(name)?;
        Ok(Client {
            name: name.to_string(),
            role,
            digest: parse_digest(sha256)?,
        })
    }

    /// The name (the `client` metric label).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The role.
    pub fn role(&self) -> Role {
        self.role
    }
}

/// Without the digest: logs and `Debug` output never show it.
impl fmt::Debug for Client {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Client")
            .field("name", &self.name)
            .field("role", &self.role)
            .finish_non_exhaustive()
    }
}

/// Why a request was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Denial {
    /// No key was presented.
    #[error("an API key is required (`Authorization: Bearer KEY` or `x-api-key: KEY`)")]
    Missing,
    /// The key is not in the key file.
    #[error("unknown API key")]
    Unknown,
    /// The key is known but its role is too low.
    #[error("client {client:?} has role {role}; this needs role {needed}")]
    Forbidden {
        /// The client's name.
        client: String,
        /// Its role.
        role: Role,
        /// The role needed.
        needed: Role,
    },
}

impl Denial {
    /// The client's name, [`UNKNOWN_CLIENT`] when the key is missing or unknown.
    pub fn client(&self) -> &str {
        match self {
            Denial::Forbidden { client, .. } => client,
            Denial::Missing | Denial::Unknown => UNKNOWN_CLIENT,
        }
    }
}

/// The key file could not be read or is not valid.
#[derive(Debug, thiserror::Error)]
pub enum KeyFileError {
    /// The file could not be read.
    #[error("API key file {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// The file is not YAML of the key-file format.
    #[error("API key file {}: {reason}", path.display())]
    Yaml {
        /// The file.
        path: PathBuf,
        /// What is wrong, with its line and column.
        reason: String,
    },
    /// One entry is not valid.
    #[error("API key file {}, {at}: {reason}", path.display())]
    Entry {
        /// The file.
        path: PathBuf,
        /// Where: `line N` (plain text) or `entry N` (YAML, from 1).
        at: String,
        /// What is wrong.
        reason: String,
    },
    /// The file holds no key (every request would be refused).
    #[error("API key file {}: no keys", path.display())]
    Empty {
        /// The file.
        path: PathBuf,
    },
}

/// The YAML key file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct YamlFile {
    keys: Vec<YamlEntry>,
}

/// One YAML entry.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct YamlEntry {
    name: String,
    role: Role,
    sha256: String,
}

/// The configured clients.
#[derive(Debug, Clone)]
pub struct KeySet {
    clients: Vec<Client>,
}

impl KeySet {
    /// Reads and checks the key file at `path` (YAML or plain text, see the module docs).
    pub fn load(path: &Path) -> Result<KeySet, KeyFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| KeyFileError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        KeySet::parse(path, &text)
    }

    /// Parses the text of the key file `path` (the path picks the format and names the
    /// file in errors).
    pub fn parse(path: &Path, text: &str) -> Result<KeySet, KeyFileError> {
        let yaml_ext = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("yaml") || e.eq_ignore_ascii_case("yml"));
        let first = text
            .lines()
            .map(str::trim)
            .find(|l| !l.is_empty() && !l.starts_with('#'));
        let entries = if yaml_ext || first.is_some_and(|l| l.starts_with("keys:")) {
            parse_yaml(path, text)?
        } else {
            parse_text(path, text)?
        };
        KeySet::from_entries(path, entries)
    }

    /// Checks uniqueness of names and digests; `entries` are `(where, client)`.
    fn from_entries(path: &Path, entries: Vec<(String, Client)>) -> Result<KeySet, KeyFileError> {
        if entries.is_empty() {
            return Err(KeyFileError::Empty {
                path: path.to_path_buf(),
            });
        }
        let mut clients: Vec<Client> = Vec::with_capacity(entries.len());
        for (at, c) in entries {
            let bad = |reason: String| KeyFileError::Entry {
                path: path.to_path_buf(),
                at: at.clone(),
                reason,
            };
            if clients.iter().any(|o| o.name == c.name) {
                return Err(bad(format!("client name {:?} is used twice", c.name)));
            }
            if let Some(o) = clients.iter().find(|o| o.digest == c.digest) {
                return Err(bad(format!(
                    "{:?} has the same key as {:?} (each client needs its own key)",
                    c.name, o.name
                )));
            }
            clients.push(c);
        }
        Ok(KeySet { clients })
    }

    /// The configured clients, in file order.
    pub fn clients(&self) -> &[Client] {
        &self.clients
    }

    /// The client whose key is `key`. Every entry's digest is compared, in constant time,
    /// whatever matches first.
    pub fn identify(&self, key: &str) -> Option<&Client> {
        let presented = digest(key);
        let mut found = None;
        for c in &self.clients {
            if bool::from(c.digest.ct_eq(&presented)) {
                found = Some(c);
            }
        }
        found
    }

    /// The client presenting `key` if it may call what needs `needed`.
    pub fn authorize(&self, key: Option<&str>, needed: Role) -> Result<&Client, Denial> {
        let key = key.ok_or(Denial::Missing)?;
        let client = self.identify(key).ok_or(Denial::Unknown)?;
        if !client.role.allows(needed) {
            return Err(Denial::Forbidden {
                client: client.name.clone(),
                role: client.role,
                needed,
            });
        }
        Ok(client)
    }
}

/// The entries of a YAML key file, each with `entry N`.
fn parse_yaml(path: &Path, text: &str) -> Result<Vec<(String, Client)>, KeyFileError> {
    let file: YamlFile = serde_norway::from_str(text).map_err(|e| KeyFileError::Yaml {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    file.keys
        .into_iter()
        .enumerate()
        .map(|(i, e)| {
            let at = format!("entry {} ({:?})", i + 1, e.name);
            match Client::new(&e.name, e.role, e.sha256.trim()) {
                Ok(c) => Ok((at, c)),
                Err(reason) => Err(KeyFileError::Entry {
                    path: path.to_path_buf(),
                    at,
                    reason,
                }),
            }
        })
        .collect()
}

/// The entries of a plain-text key file (`NAME ROLE SHA256` a line), each with `line N`.
fn parse_text(path: &Path, text: &str) -> Result<Vec<(String, Client)>, KeyFileError> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let at = format!("line {}", i + 1);
        let bad = |reason: String| KeyFileError::Entry {
            path: path.to_path_buf(),
            at: at.clone(),
            reason,
        };
        let fields: Vec<&str> = line.split_whitespace().collect();
        let [name, role, sha256] = fields[..] else {
            return Err(bad(format!(
                "expected `NAME ROLE SHA256`, found {} fields",
                fields.len()
            )));
        };
        let role: Role = role.parse().map_err(bad)?;
        out.push((at.clone(), Client::new(name, role, sha256).map_err(bad)?));
    }
    Ok(out)
}

/// The key of an `Authorization` header value `Bearer KEY` (scheme in any case).
pub fn bearer_token(value: &str) -> Option<&str> {
    let (scheme, token) = value.trim().split_once(' ')?;
    let token = token.trim();
    (scheme.eq_ignore_ascii_case("bearer") && !token.is_empty()).then_some(token)
}

#[cfg(test)]
mod tests {
    use super::*;

    const KEY: &str = "s3cret-key-for-ingest-0001";

    fn set(entries: &[(&str, Role, &str)]) -> KeySet {
        let text: String = entries
            .iter()
            .map(|(n, r, k)| format!("{n} {r} {}\n", hash_key(k)))
            .collect();
        KeySet::parse(Path::new("keys.txt"), &text).unwrap()
    }

    #[test]
    fn hashing_is_sha256_hex() {
        // The SHA-256 of "test" (FIPS 180-2 test vectors give the same).
        assert_eq!(
            hash_key("test"),
            "9f86d081884c7d659a2feaa0c55ad015a3bf4f1b2b0b822cd15d6c15b0f00a08"
        );
        assert_eq!(hash_key(KEY).len(), 64);
        assert_eq!(parse_digest(&hash_key(KEY)).unwrap(), digest(KEY));
        assert_eq!(
            parse_digest(&hash_key(KEY).to_uppercase()).unwrap(),
            digest(KEY)
        );
    }

    #[test]
    fn keys_are_checked_against_digests_and_roles() {
        let keys = set(&[
            ("ingest", Role::Detect, KEY),
            ("ops", Role::Admin, "ops-key"),
        ]);
        assert_eq!(keys.clients().len(), 2);
        let c = keys.authorize(Some(KEY), Role::Detect).unwrap();
        assert_eq!((c.name(), c.role()), ("ingest", Role::Detect));
        assert_eq!(
            keys.authorize(Some(KEY), Role::Admin).unwrap_err(),
            Denial::Forbidden {
                client: "ingest".into(),
                role: Role::Detect,
                needed: Role::Admin
            }
        );
        assert_eq!(
            keys.authorize(Some("ops-key"), Role::Admin).unwrap().name(),
            "ops"
        );
        assert_eq!(
            keys.authorize(Some("ops-key"), Role::Detect)
                .unwrap()
                .name(),
            "ops"
        );
        assert_eq!(
            keys.authorize(None, Role::Detect).unwrap_err(),
            Denial::Missing
        );
        let unknown = keys.authorize(Some("nope"), Role::Detect).unwrap_err();
        assert_eq!(unknown, Denial::Unknown);
        assert_eq!(unknown.client(), UNKNOWN_CLIENT);
        // The digest itself is not a key.
        assert!(keys.identify(&hash_key(KEY)).is_none());
    }

    #[test]
    fn a_key_differing_only_in_its_last_byte_is_refused() {
        let keys = set(&[("ingest", Role::Detect, KEY)]);
        let mut near = KEY.as_bytes().to_vec();
        *near.last_mut().unwrap() ^= 1;
        let near = String::from_utf8(near).unwrap();
        assert_eq!(near.len(), KEY.len());
        assert_ne!(near, KEY);
        assert!(keys.identify(&near).is_none());
        assert_eq!(
            keys.authorize(Some(&near), Role::Detect).unwrap_err(),
            Denial::Unknown
        );
        // Prefixes and extensions too.
        assert!(keys.identify(&KEY[..KEY.len() - 1]).is_none());
        assert!(keys.identify(&format!("{KEY}x")).is_none());
        assert!(keys.identify(KEY).is_some());
    }

    #[test]
    fn both_file_formats_read_the_same_clients() {
        let h = hash_key(KEY);
        let yaml = format!(
            "# clients\nkeys:\n  - name: ingest\n    role: detect\n    sha256: {h}\n  \
             - name: ops\n    role: admin\n    sha256: {}\n",
            hash_key("other")
        );
        let text = format!(
            "# clients\n\ningest detect {h}  # the yard\nops admin {}\n",
            hash_key("other")
        );
        for (path, body) in [("k.yaml", &yaml), ("k.conf", &yaml), ("k.txt", &text)] {
            let keys = KeySet::parse(Path::new(path), body).unwrap();
            let got: Vec<(&str, Role)> = keys
                .clients()
                .iter()
                .map(|c| (c.name(), c.role()))
                .collect();
            assert_eq!(
                got,
                [("ingest", Role::Detect), ("ops", Role::Admin)],
                "{path}"
            );
            assert!(keys.identify(KEY).is_some());
        }
    }

    #[test]
    fn bad_files_name_the_file_and_the_entry() {
        let h = hash_key(KEY);
        let cases = [
            (
                "k.txt",
                format!("a detect {h}\nb detect short\n"),
                "k.txt, line 2",
            ),
            (
                "k.txt",
                format!("a detect {h}\n\nb root {}\n", hash_key("x")),
                "line 3",
            ),
            (
                "k.txt",
                "a detect\n".into(),
                "line 1: expected `NAME ROLE SHA256`",
            ),
            (
                "k.txt",
                format!("a detect {h}\nb admin {h}\n"),
                "line 2: \"b\" has the same key as \"a\"",
            ),
            (
                "k.txt",
                format!("a detect {h}\na admin {}\n", hash_key("x")),
                "used twice",
            ),
            ("k.txt", format!("- detect {h}\n"), "reserved"),
            ("k.txt", format!("a/b detect {h}\n"), "line 1: name \"a/b\""),
            ("k.txt", "# nothing\n".into(), "k.txt: no keys"),
            (
                "k.yaml",
                format!(
                    "keys:\n  - name: a\n    role: detect\n    sha256: {h}\n  - name: b\n    role: detect\n    sha256: {KEY}\n"
                ),
                "entry 2 (\"b\"): `sha256` must be 64 hex digits",
            ),
            (
                "k.yaml",
                "keys:\n  - name: a\n    role: root\n".into(),
                "k.yaml: keys[0].role",
            ),
            ("k.yaml", "keys: []\n".into(), "no keys"),
        ];
        for (path, body, want) in cases {
            let e = KeySet::parse(Path::new(path), &body)
                .unwrap_err()
                .to_string();
            assert!(e.contains(want), "{e:?} lacks {want:?}");
            assert!(e.contains("API key file"), "{e}");
        }
        let e = KeySet::load(Path::new("/nonexistent/keys.txt")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/keys.txt"), "{e}");
    }

    #[test]
    fn debug_output_never_shows_digests() {
        let keys = set(&[("ingest", Role::Detect, KEY)]);
        let text = format!("{keys:?}");
        assert!(text.contains("ingest"), "{text}");
        assert!(!text.contains(&hash_key(KEY)[..8]), "{text}");
        assert!(!text.contains("digest"), "{text}");
    }

    #[test]
    fn bearer_tokens_and_key_text() {
        assert_eq!(bearer_token("Bearer abc"), Some("abc"));
        assert_eq!(bearer_token("bearer  abc "), Some("abc"));
        assert_eq!(bearer_token("Basic abc"), None);
        assert_eq!(bearer_token("Bearer "), None);
        assert_eq!(bearer_token("abc"), None);
        check_key_text(KEY).unwrap();
        for bad in ["", "with space", "tab\t", "é"] {
            assert!(check_key_text(bad).is_err(), "{bad:?}");
        }
        assert!(Role::Admin.allows(Role::Detect));
        assert!(!Role::Detect.allows(Role::Admin));
        assert_eq!("admin".parse::<Role>(), Ok(Role::Admin));
        assert!("root".parse::<Role>().is_err());
    }
}
