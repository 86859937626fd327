//! TLS on a real server on 127.0.0.1:0, with a CA and server certificate made in the test.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::Arc;

use bytes::Bytes;
use capture_proto::learner::v1::parameters_client::ParametersClient;
use capture_replay::client::Backoff;
use capture_replay::parameters::{ParameterStore, WeightsVersion};
use capture_replay::server::serve_table;
use capture_replay::tls::{ClientTls, ServerTls, client_endpoint};
use capture_replay::{ClientConfig, ReplayClient, ReplayConfig, ReplayError, Table};
use common::certificates::make_certificates;
use common::{small_batch, small_config};
use tokio::net::TcpListener;
use tonic::transport::Endpoint;

fn once() -> Backoff {
    Backoff {
        attempts: 1,
        ..Backoff::default()
    }
}

#[tokio::test]
async fn transitions_and_weights_over_tls_and_plaintext_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (server_tls, client_tls) = make_certificates(dir.path());
    let config = ReplayConfig {
        tls: Some(server_tls),
        ..small_config()
    };
    let store = Arc::new(ParameterStore::new());
    let table = Arc::new(Table::new(config).unwrap());
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let address = listener.local_addr().unwrap();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(serve_table(
        listener,
        table.clone(),
        Some(store.clone()),
        async move {
            let _ = stopped.await;
        },
    ));

    // Transitions in over TLS.
    let config = ClientConfig::new(format!("https://{address}")).with_tls(client_tls.clone());
    let mut client = ReplayClient::connect(config).await.unwrap();
    let mut session = client.open_insert(2).await.unwrap();
    let mut acks = session
        .send(small_batch(0, 40).to_proto())
        .await
        .unwrap()
        .into_iter()
        .collect::<Vec<_>>();
    acks.extend(session.finish().await.unwrap());
    assert_eq!(acks.iter().map(|a| u64::from(a.accepted)).sum::<u64>(), 40);
    assert_eq!(client.info().await.unwrap().size, 40);

    // Weights out over TLS.
    let blob = Bytes::from((0..3000u32).map(|i| i as u8).collect::<Vec<_>>());
    store
        .publish(WeightsVersion::new(3, 30, blob.clone()))
        .unwrap();
    let endpoint = client_endpoint(
        Endpoint::from_shared(format!("https://{address}")).unwrap(),
        Some(&client_tls),
    )
    .unwrap();
    let mut parameters = ParametersClient::new(endpoint.connect().await.unwrap());
    let fetched = common::get_latest(&mut parameters).await;
    let fetched = fetched.expect("a whole version");
    assert_eq!((fetched.version, fetched.blob.clone()), (3, blob));

    // A plaintext client gets nothing from the TLS port.
    let plain = ClientConfig {
        backoff: once(),
        ..ClientConfig::new(format!("http://{address}"))
    };
    match ReplayClient::connect(plain).await {
        Err(_) => {}
        Ok(mut plain) => assert!(plain.info().await.is_err(), "plaintext was served"),
    }

    // Nor does a client that trusts another CA.
    let other = tempfile::tempdir().unwrap();
    let (_, stranger) = make_certificates(other.path());
    let untrusting = ClientConfig {
        backoff: once(),
        ..ClientConfig::new(format!("https://{address}")).with_tls(stranger)
    };
    match ReplayClient::connect(untrusting).await {
        Err(_) => {}
        Ok(mut client) => assert!(client.info().await.is_err(), "an unknown CA was trusted"),
    }

    stop.send(()).unwrap();
    server.await.unwrap().unwrap();
}

/// What a replay server with `tls` fails with at start.
async fn start_error(tls: ServerTls) -> ReplayError {
    let config = ReplayConfig {
        tls: Some(tls),
        ..small_config()
    };
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    serve_table(
        listener,
        Arc::new(Table::new(config).unwrap()),
        None,
        std::future::pending(),
    )
    .await
    .unwrap_err()
}

#[tokio::test]
async fn missing_or_bad_tls_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (server_tls, client_tls) = make_certificates(dir.path());

    let missing = ServerTls {
        key: dir.path().join("absent.key"),
        ..server_tls.clone()
    };
    let error = start_error(missing).await;
    assert!(matches!(error, ReplayError::Tls { .. }), "{error}");
    let message = error.to_string();
    assert!(
        message.contains("absent.key") && message.contains("private key"),
        "{message}"
    );

    // A certificate file that holds no certificate.
    std::fs::write(dir.path().join("garbage.pem"), "not a certificate").unwrap();
    let garbage = ServerTls {
        cert: dir.path().join("garbage.pem"),
        ..server_tls
    };
    let error = start_error(garbage).await;
    assert!(error.to_string().contains("garbage.pem"), "{error}");

    let no_ca = ClientConfig::new("https://127.0.0.1:1").with_tls(ClientTls {
        ca: dir.path().join("absent-ca.pem"),
        ..client_tls
    });
    let error = ReplayClient::connect(no_ca).await.unwrap_err().to_string();
    assert!(
        error.contains("absent-ca.pem") && error.contains("CA"),
        "{error}"
    );

    let toml = "[tls]\ncert = \"a.pem\"\nkey = \"a.key\"\nextra = 1\n";
    assert!(ReplayConfig::from_toml_str(toml).is_err());
}
