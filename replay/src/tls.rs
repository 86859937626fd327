//! Optional TLS (rustls, ring) for the replay and parameters servers and their clients.
//!
//! A server with [`ServerTls`] serves only TLS: PEM certificate chain and private key read
//! from the configured paths. A client with [`ClientTls`] trusts only the PEM CA certificate
//! at its path and checks the server's name (`domain`, else the endpoint's host). A missing
//! or unreadable file is [`ReplayError::Tls`] naming it; so is a certificate or key that
//! rustls refuses.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tonic::transport::{Certificate, ClientTlsConfig, Endpoint, Identity, Server, ServerTlsConfig};

use crate::error::ReplayError;

/// A server's certificate and key (`[tls]` in a server's TOML).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServerTls {
    /// PEM certificate chain, the server's certificate first.
    pub cert: PathBuf,
    /// PEM private key (PKCS#8, PKCS#1 or SEC1).
    pub key: PathBuf,
}

/// What a client trusts (`[replay_tls]` / `[parameters_tls]` in a client's TOML).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClientTls {
    /// PEM certificate of the CA that signed the server's certificate.
    pub ca: PathBuf,
    /// Name the server's certificate must carry; default: the endpoint's host.
    #[serde(default)]
    pub domain: Option<String>,
}

/// `error` and the reasons beneath it: tonic's transport error says only "transport error"
/// and keeps what rustls refused in its sources.
fn with_reasons(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(cause) = source {
        let reason = cause.to_string();
        if !text.ends_with(&reason) {
            text.push_str(": ");
            text.push_str(&reason);
        }
        source = cause.source();
    }
    text
}

fn read(path: &Path, what: &str) -> Result<Vec<u8>, ReplayError> {
    std::fs::read(path).map_err(|error| ReplayError::Tls {
        path: path.to_owned(),
        message: format!("cannot read the {what}: {error}"),
    })
}

impl ServerTls {
    /// Reads the certificate and key into tonic's server TLS settings.
    pub fn load(&self) -> Result<ServerTlsConfig, ReplayError> {
        let cert = read(&self.cert, "certificate")?;
        let key = read(&self.key, "private key")?;
        Ok(ServerTlsConfig::new().identity(Identity::from_pem(cert, key)))
    }

    /// `builder` serving TLS only; a certificate or key rustls refuses is an error.
    pub fn apply(&self, builder: Server) -> Result<Server, ReplayError> {
        builder
            .tls_config(self.load()?)
            .map_err(|error| ReplayError::Tls {
                path: self.cert.clone(),
                message: format!(
                    "certificate {} / key {}: {}",
                    self.cert.display(),
                    self.key.display(),
                    with_reasons(&error)
                ),
            })
    }
}

impl ClientTls {
    /// Reads the CA certificate into tonic's client TLS settings.
    pub fn load(&self) -> Result<ClientTlsConfig, ReplayError> {
        let ca = read(&self.ca, "CA certificate")?;
        let mut config = ClientTlsConfig::new().ca_certificate(Certificate::from_pem(ca));
        if let Some(domain) = &self.domain {
            config = config.domain_name(domain.clone());
        }
        Ok(config)
    }

    /// `endpoint` speaking TLS with this trust. The endpoint must be `https://`: tonic
    /// would speak plaintext to an `http://` one despite the TLS settings.
    pub fn apply(&self, endpoint: Endpoint) -> Result<Endpoint, ReplayError> {
        if endpoint.uri().scheme_str() != Some("https") {
            return Err(ReplayError::Config(format!(
                "{}: TLS is configured (CA {}), so the address must be https://",
                endpoint.uri(),
                self.ca.display()
            )));
        }
        endpoint
            .tls_config(self.load()?)
            .map_err(|error| ReplayError::Tls {
                path: self.ca.clone(),
                message: with_reasons(&error),
            })
    }
}

/// `builder` with TLS when `tls` is given.
pub fn server_builder(builder: Server, tls: Option<&ServerTls>) -> Result<Server, ReplayError> {
    match tls {
        Some(tls) => tls.apply(builder),
        None => Ok(builder),
    }
}

/// `endpoint` with TLS when `tls` is given.
pub fn client_endpoint(
    endpoint: Endpoint,
    tls: Option<&ClientTls>,
) -> Result<Endpoint, ReplayError> {
    match tls {
        Some(tls) => tls.apply(endpoint),
        None => Ok(endpoint),
    }
}
