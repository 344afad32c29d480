//! TLS for the HTTP and gRPC ports (rustls, ring provider): one certificate chain and
//! private key, PEM files, read and checked at start so that a bad file is a one-line
//! error before anything listens, and read again on [`TlsIdentity::reload`] (SIGHUP) so a
//! renewed certificate serves without a restart.
//!
//! HTTP offers `http/1.1` over ALPN (the HTTP port speaks HTTP/1.1), gRPC `h2`; both
//! configs take the certificate from one store.

use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, PrivateKeyDer};
use rustls::server::{ClientHello, ResolvesServerCert};
use rustls::sign::CertifiedKey;
use std::path::{Path, PathBuf};
use std::sync::{Arc, RwLock};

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

/// The certificate in service, swapped by [`TlsIdentity::reload`]: rustls asks for it at
/// every handshake, so a reload changes what new connections get and nothing else.
#[derive(Debug)]
struct CertStore {
    current: RwLock<Arc<CertifiedKey>>,
}

impl ResolvesServerCert for CertStore {
    fn resolve(&self, _hello: ClientHello<'_>) -> Option<Arc<CertifiedKey>> {
        Some(
            self.current
                .read()
                .unwrap_or_else(|e| e.into_inner())
                .clone(),
        )
    }
}

/// The PEM files read and checked, and the rustls configs of both ports, which take the
/// certificate from one store. Clones share the store: a [`TlsIdentity::reload`] through
/// any of them serves every port.
#[derive(Debug, Clone)]
pub struct TlsIdentity {
    files: TlsFiles,
    store: Arc<CertStore>,
    /// rustls config of the HTTP port (ALPN `http/1.1`).
    pub http: Arc<rustls::ServerConfig>,
    /// rustls config of the gRPC port (ALPN `h2`).
    pub grpc: Arc<rustls::ServerConfig>,
}

impl TlsFiles {
    /// Reads both files and checks that they make a server identity.
    pub fn load(&self) -> Result<TlsIdentity, TlsError> {
        let key = self.certified_key()?;
        let store = Arc::new(CertStore {
            current: RwLock::new(Arc::new(key)),
        });
        let config = |alpn: &[u8]| {
            let mut c = rustls::ServerConfig::builder_with_provider(provider())
                .with_safe_default_protocol_versions()
                .map_err(|source| self.config_error(source))?
                .with_no_client_auth()
                .with_cert_resolver(store.clone());
            c.alpn_protocols = vec![alpn.to_vec()];
            Ok(Arc::new(c))
        };
        Ok(TlsIdentity {
            http: config(b"http/1.1")?,
            grpc: config(b"h2")?,
            files: self.clone(),
            store,
        })
    }

    /// The chain and key of the files, checked to belong together.
    fn certified_key(&self) -> Result<CertifiedKey, TlsError> {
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
        let certified = CertifiedKey::from_der(chain, key, &provider())
            .map_err(|source| self.config_error(source))?;
        // `from_der` lets a key whose public half it cannot read pass; ring reads them all.
        certified
            .keys_match()
            .map_err(|source| self.config_error(source))?;
        Ok(certified)
    }

    fn config_error(&self, source: rustls::Error) -> TlsError {
        TlsError::Config {
            cert: self.cert.clone(),
            key: self.key.clone(),
            source,
        }
    }
}

impl TlsIdentity {
    /// Reads the files again and, when they make a valid identity, serves it to every new
    /// connection on both ports (connections already open keep theirs). A bad file is an
    /// error and changes nothing: the old certificate keeps serving.
    pub fn reload(&self) -> Result<(), TlsError> {
        let key = self.files.certified_key()?;
        *self
            .store
            .current
            .write()
            .unwrap_or_else(|e| e.into_inner()) = Arc::new(key);
        Ok(())
    }

    /// The certificate and key files.
    pub fn files(&self) -> &TlsFiles {
        &self.files
    }

    /// The DER bytes of the leaf certificate in service.
    pub fn leaf_der(&self) -> Vec<u8> {
        let current = self.store.current.read().unwrap_or_else(|e| e.into_inner());
        current.cert.first().map(|c| c.to_vec()).unwrap_or_default()
    }
}

/// The same identity: one certificate store (clones of one [`TlsFiles::load`]).
impl PartialEq for TlsIdentity {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.store, &other.store)
    }
}

/// ring, as tonic's `tls-ring` feature uses elsewhere: one provider for both ports, built
/// from crates.io with the C compiler alone. rustls 0.23.48 deprecates it for lacking
/// post-quantum key exchange (aws-lc-rs has it). The MQTT client's TLS uses it too.
pub fn provider() -> Arc<rustls::crypto::CryptoProvider> {
    #[allow(deprecated)]
    Arc::new(rustls::crypto::ring::default_provider())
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
        let good = files(dir.path(), &cert, &generated.signing_key.serialize_pem());
        let ok = good.load().unwrap();
        assert_eq!(ok.http.alpn_protocols, vec![b"http/1.1".to_vec()]);
        assert_eq!(ok.grpc.alpn_protocols, vec![b"h2".to_vec()]);
        let first = ok.leaf_der();
        // A reload from broken files is refused and keeps the certificate; one from a new
        // pair serves it through every clone.
        std::fs::write(&good.cert, "not pem").unwrap();
        assert!(ok.reload().is_err());
        assert_eq!(ok.leaf_der(), first);
        let renewed = rcgen::generate_simple_self_signed(vec!["localhost".into()]).unwrap();
        std::fs::write(&good.cert, renewed.cert.pem()).unwrap();
        std::fs::write(&good.key, renewed.signing_key.serialize_pem()).unwrap();
        let clone = ok.clone();
        clone.reload().unwrap();
        assert_eq!(ok.leaf_der(), renewed.cert.der().to_vec());
        assert_ne!(ok.leaf_der(), first);
    }
}
