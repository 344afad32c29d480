//! TLS for the HTTP and gRPC ports (rustls, ring provider): one certificate chain and
//! private key, PEM files, read and checked at start so that a bad file is a one-line
//! error before anything listens.
//!
//! HTTP offers `http/1.1` over ALPN (the HTTP port speaks HTTP/1.1); tonic builds its own
//! rustls config for gRPC (`h2`) from the same PEM bytes.

use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, PrivateKeyDer};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A certificate chain and its private key, as PEM files.
#[derive(Debug, Clone)]
pub struct TlsFiles {
    /// The certificate chain (leaf first), PEM.
    pub cert: PathBuf,
    /// The leaf's private key (PKCS#8, PKCS#1 or SEC1), PEM.
    pub key: PathBuf,
}

/// A certificate or key that cannot serve.
#[derive(Debug, thiserror::Error)]
pub enum TlsError {
    /// The file could not be read.
    #[error("TLS {what} {path}: {source}")]
    Read {
        /// `certificate` or `key`.
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file holds no usable PEM block of that kind.
    #[error("TLS {what} {path}: {reason}")]
    Pem {
        /// `certificate` or `key`.
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// rustls refused the pair (e.g. the key does not belong to the certificate).
    #[error("TLS certificate {cert} with key {key}: {source}")]
    Config {
        /// The certificate file.
        cert: PathBuf,
        /// The key file.
        key: PathBuf,
        /// rustls's reason.
        source: rustls::Error,
    },
}

/// The PEM files read and checked: the HTTP server's rustls config and, for tonic, the
/// PEM bytes.
#[derive(Debug, Clone)]
pub struct TlsIdentity {
    /// rustls config of the HTTP port (ALPN `http/1.1`).
    pub http: Arc<rustls::ServerConfig>,
    /// The certificate chain, PEM bytes (for gRPC).
    pub cert_pem: Vec<u8>,
    /// The private key, PEM bytes (for gRPC).
    pub key_pem: Vec<u8>,
}

impl TlsFiles {
    /// Reads both files and checks that they make a server identity.
    pub fn load(&self) -> Result<TlsIdentity, TlsError> {
        let cert_pem = read(&self.cert, "certificate")?;
        let key_pem = read(&self.key, "key")?;
        let pem_error = |what, path: &Path, reason: String| TlsError::Pem {
            what,
            path: path.to_path_buf(),
            reason,
        };
        let chain = CertificateDer::pem_slice_iter(&cert_pem)
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| pem_error("certificate", &self.cert, e.to_string()))?;
        if chain.is_empty() {
            return Err(pem_error(
                "certificate",
                &self.cert,
                "no CERTIFICATE block".into(),
            ));
        }
        let key = PrivateKeyDer::from_pem_slice(&key_pem)
            .map_err(|e| pem_error("key", &self.key, e.to_string()))?;
        // ring, as tonic's `tls-ring` uses for gRPC: one provider for both ports, built
        // from crates.io with the C compiler alone. rustls 0.23.48 deprecates it for
        // lacking post-quantum key exchange (aws-lc-rs has it).
        #[allow(deprecated)]
        let provider = Arc::new(rustls::crypto::ring::default_provider());
        let config_error = |source| TlsError::Config {
            cert: self.cert.clone(),
            key: self.key.clone(),
            source,
        };
        let mut http = rustls::ServerConfig::builder_with_provider(provider)
            .with_safe_default_protocol_versions()
            .map_err(config_error)?
            .with_no_client_auth()
            .with_single_cert(chain, key)
            .map_err(config_error)?;
        http.alpn_protocols = vec![b"http/1.1".to_vec()];
        Ok(TlsIdentity {
            http: Arc::new(http),
            cert_pem,
            key_pem,
        })
    }
}

/// Same files, same identity (the rustls config follows from the PEM bytes).
impl PartialEq for TlsIdentity {
    fn eq(&self, other: &Self) -> bool {
        self.cert_pem == other.cert_pem && self.key_pem == other.key_pem
    }
}

fn read(path: &Path, what: &'static str) -> Result<Vec<u8>, TlsError> {
    std::fs::read(path).map_err(|source| TlsError::Read {
        what,
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn files(dir: &Path, cert: &str, key: &str) -> TlsFiles {
        let (c, k) = (dir.join("cert.pem"), dir.join("key.pem"));
        std::fs::write(&c, cert).unwrap();
        std::fs::write(&k, key).unwrap();
        TlsFiles { cert: c, key: k }
    }

    #[test]
    fn bad_files_are_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let missing = TlsFiles {
            cert: dir.path().join("none.pem"),
            key: dir.path().join("none.key"),
        };
        let e = missing.load().unwrap_err().to_string();
        assert!(e.contains("certificate") && e.contains("none.pem"), "{e}");
        let e = files(dir.path(), "not pem", "not pem")
            .load()
            .unwrap_err()
            .to_string();
        assert!(e.contains("no CERTIFICATE block"), "{e}");
        let generated = rcgen::generate_simple_self_signed(vec!["localhost".into()]).unwrap();
        let cert = generated.cert.pem();
        let e = files(
            dir.path(),
            &cert,
            "-----BEGIN PRIVATE KEY-----\nAAAA\n-----END PRIVATE KEY-----\n",
        )
        .load()
        .unwrap_err()
        .to_string();
        assert!(e.contains("key.pem"), "{e}");
        // A key of another certificate.
        let other = rcgen::generate_simple_self_signed(vec!["localhost".into()]).unwrap();
        let e = files(dir.path(), &cert, &other.signing_key.serialize_pem())
            .load()
            .unwrap_err()
            .to_string();
        assert!(e.contains("cert.pem") && e.contains("key.pem"), "{e}");
        let ok = files(dir.path(), &cert, &generated.signing_key.serialize_pem())
            .load()
            .unwrap();
        assert_eq!(ok.http.alpn_protocols, vec![b"http/1.1".to_vec()]);
    }
}
