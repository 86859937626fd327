//! TLS and bearer tokens on the learner's parameters server (`capture_learner::serve_parameters`)
//! and its clients (`capture_actor::weights`), on 127.0.0.1:0 with a CA and a `localhost`
//! certificate made in the test. Synchronisation waits on the weights stream, not on sleeps.

#[path = "../../replay/tests/common/certificates.rs"]
mod certificates;

use bytes::Bytes;
use capture_actor::weights::{WeightsSource, fetch, watch_versions};
use capture_actor::{ActorConfig, ActorError, ActorStatus};
use capture_learner::{LearnerConfig, LearnerError, LearnerStatus, ParameterStore};
use capture_replay::config::AuthConfig;
use capture_replay::parameters::WeightsVersion;
use capture_replay::tls::{ClientTls, ServerTls};
use certificates::make_certificates;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{oneshot, watch};
use tonic::Code;

const WRITE_TOKEN: &str = "publisher-token";
const READ_TOKEN: &str = "reader-token";

fn tokens() -> AuthConfig {
    AuthConfig {
        write_token: Some(WRITE_TOKEN.into()),
        read_token: Some(READ_TOKEN.into()),
    }
}

fn blob(version: u64) -> Bytes {
    Bytes::from(vec![version as u8; 3000])
}

/// A parameters server with `tls` and `auth` on 127.0.0.1:0, holding version 3.
struct Server {
    port: u16,
    store: Arc<ParameterStore>,
    stop: oneshot::Sender<()>,
    task: tokio::task::JoinHandle<Result<(), LearnerError>>,
}

impl Server {
    async fn start(tls: &ServerTls, auth: &AuthConfig) -> Self {
        let store = Arc::new(ParameterStore::new());
        store
            .publish(WeightsVersion::new(3, 30, blob(3)))
            .expect("publish");
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind");
        let port = listener.local_addr().expect("address").port();
        let (stop, stopped) = oneshot::channel::<()>();
        let serving = capture_learner::serve_parameters(
            listener,
            store.clone(),
            auth,
            Some(tls),
            &Default::default(),
            async move {
                let _ = stopped.await;
            },
        )
        .expect("valid server settings");
        Self {
            port,
            store,
            stop,
            task: tokio::spawn(serving),
        }
    }

    fn https(&self) -> String {
        format!("https://127.0.0.1:{}", self.port)
    }

    async fn stop(self) {
        let _ = self.stop.send(());
        self.task
            .await
            .expect("server task")
            .expect("server stopped cleanly");
    }
}

fn source(address: &str, token: Option<&str>, tls: Option<&ClientTls>) -> WeightsSource {
    WeightsSource::new(address, token, tls).expect("valid client settings")
}

#[tokio::test]
async fn weights_over_tls_need_the_ca_and_a_token() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (server_tls, client_tls) = make_certificates(dir.path());
    let server = Server::start(&server_tls, &tokens()).await;

    // TLS, the right CA and the read token (or the write token): the published version.
    for token in [READ_TOKEN, WRITE_TOKEN] {
        let fetched = fetch(
            &source(&server.https(), Some(token), Some(&client_tls)),
            None,
        )
        .await
        .expect("fetch over TLS")
        .expect("a published version");
        assert_eq!((fetched.version, fetched.blob), (3, blob(3)));
    }

    // Plaintext against the TLS port gets nothing.
    let plain = source(
        &format!("http://127.0.0.1:{}", server.port),
        Some(READ_TOKEN),
        None,
    );
    let error = fetch(&plain, None).await.expect_err("plaintext was served");
    eprintln!("plaintext client: {error}");

    // Nor does a client that trusts another CA.
    let other = tempfile::tempdir().expect("tempdir");
    let (_, stranger) = make_certificates(other.path());
    let error = fetch(
        &source(&server.https(), Some(READ_TOKEN), Some(&stranger)),
        None,
    )
    .await
    .expect_err("a certificate of an unknown CA was trusted");
    eprintln!("client trusting another CA: {error}");

    // TLS without a token, or with an unknown one: UNAUTHENTICATED.
    for token in [None, Some("not-a-token")] {
        let error = fetch(&source(&server.https(), token, Some(&client_tls)), None)
            .await
            .expect_err("weights without a valid token");
        match error {
            ActorError::ParametersStatus(status) => {
                assert_eq!(status.code(), Code::Unauthenticated, "{status:?}")
            }
            other => panic!("expected UNAUTHENTICATED, got {other}"),
        }
    }
    server.stop().await;
}

#[tokio::test]
async fn a_watch_over_tls_sees_a_newly_published_version() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (server_tls, client_tls) = make_certificates(dir.path());
    let server = Server::start(&server_tls, &tokens()).await;

    let (sender, mut receiver) = watch::channel::<Option<WeightsVersion>>(None);
    let watcher = tokio::spawn(watch_versions(
        source(&server.https(), Some(READ_TOKEN), Some(&client_tls)),
        sender,
    ));
    let within = Duration::from_secs(60);
    let version_of = |w: &Option<WeightsVersion>| w.as_ref().map_or(0, |w| w.version);
    tokio::time::timeout(within, receiver.wait_for(|w| version_of(w) == 3))
        .await
        .expect("version 3 within 60 s")
        .expect("watcher alive");
    server
        .store
        .publish(WeightsVersion::new(4, 40, blob(4)))
        .expect("publish");
    let seen = tokio::time::timeout(within, receiver.wait_for(|w| version_of(w) == 4))
        .await
        .expect("version 4 within 60 s")
        .expect("watcher alive")
        .clone()
        .expect("a version");
    assert_eq!((seen.training_step, seen.blob), (40, blob(4)));
    watcher.abort();
    server.stop().await;
}

#[tokio::test]
async fn bad_tls_files_and_tokens_are_errors_of_each_role() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (server_tls, client_tls) = make_certificates(dir.path());
    let listener = || async {
        tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind")
    };
    let store = Arc::new(ParameterStore::new());

    // The parameters server: a missing key, a read token without a write token.
    let missing_key = ServerTls {
        key: dir.path().join("absent.key"),
        ..server_tls.clone()
    };
    let Err(error) = capture_learner::serve_parameters(
        listener().await,
        store.clone(),
        &tokens(),
        Some(&missing_key),
        &Default::default(),
        std::future::pending(),
    ) else {
        panic!("a missing key was accepted");
    };
    assert!(matches!(error, LearnerError::Tls { .. }), "{error}");
    assert!(error.to_string().contains("absent.key"), "{error}");
    let read_only = AuthConfig {
        write_token: None,
        read_token: Some(READ_TOKEN.into()),
    };
    let Err(error) = capture_learner::serve_parameters(
        listener().await,
        store.clone(),
        &read_only,
        None,
        &Default::default(),
        std::future::pending(),
    ) else {
        panic!("a read token without a write token was accepted");
    };
    assert!(
        error.to_string().contains("parameters_auth.read_token"),
        "{error}"
    );

    // The weights client: a missing CA, an http:// address with TLS configured.
    let missing_ca = ClientTls {
        ca: dir.path().join("absent-ca.pem"),
        ..client_tls.clone()
    };
    let error = WeightsSource::new("https://127.0.0.1:1", None, Some(&missing_ca))
        .expect_err("a missing CA was accepted");
    assert!(matches!(error, ActorError::Tls { .. }), "{error}");
    assert!(error.to_string().contains("absent-ca.pem"), "{error}");
    let error = WeightsSource::new("http://127.0.0.1:1", None, Some(&client_tls))
        .expect_err("TLS settings on an http:// address were accepted");
    assert!(error.to_string().contains("https://"), "{error}");

    // The actor and the learner stop at start on a missing replay CA, before connecting.
    let actor = ActorConfig {
        replay: "https://127.0.0.1:1".into(),
        replay_tls: Some(missing_ca.clone()),
        ..ActorConfig::default()
    };
    let (status, _) = watch::channel(ActorStatus::default());
    let error = capture_actor::run(actor, status, std::future::pending())
        .await
        .expect_err("the actor started without its CA");
    assert!(
        matches!(&error, ActorError::Tls { path, .. } if path == &missing_ca.ca),
        "{error}"
    );
    let learner = LearnerConfig {
        replay: "https://127.0.0.1:1".into(),
        replay_tls: Some(missing_ca.clone()),
        ..LearnerConfig::default()
    };
    let (status, _) = watch::channel(LearnerStatus::default());
    let error = capture_learner::run(learner, store, status, std::future::pending())
        .await
        .expect_err("the learner started without its CA");
    assert!(
        matches!(&error, LearnerError::Tls { path, .. } if path == &missing_ca.ca),
        "{error}"
    );
}
