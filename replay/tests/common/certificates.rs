//! A CA and a `localhost` server certificate made with `rcgen`, for the TLS tests of this crate
//! and of `capture-tests` (which includes this file by path).
#![allow(dead_code, clippy::unwrap_used)]

use std::path::Path;

use capture_replay::tls::{ClientTls, ServerTls};
use rcgen::{BasicConstraints, CertificateParams, CertifiedIssuer, IsCa, KeyPair};

/// Writes `ca.pem`, `server.pem` (for `localhost`) and `server.key` into `dir`; returns the
/// server's settings and a client's trust in that CA.
pub fn make_certificates(dir: &Path) -> (ServerTls, ClientTls) {
    let mut ca_params = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    let ca = CertifiedIssuer::self_signed(ca_params, KeyPair::generate().unwrap()).unwrap();
    let server_key = KeyPair::generate().unwrap();
    let server_cert = CertificateParams::new(vec!["localhost".to_owned()])
        .unwrap()
        .signed_by(&server_key, &ca)
        .unwrap();
    std::fs::write(dir.join("ca.pem"), ca.pem()).unwrap();
    std::fs::write(dir.join("server.pem"), server_cert.pem()).unwrap();
    std::fs::write(dir.join("server.key"), server_key.serialize_pem()).unwrap();
    (
        ServerTls {
            cert: dir.join("server.pem"),
            key: dir.join("server.key"),
        },
        ClientTls {
            ca: dir.join("ca.pem"),
            domain: Some("localhost".into()),
        },
    )
}
