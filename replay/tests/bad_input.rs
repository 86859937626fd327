//! Bad batches and bad tokens get the right status, and nothing is stored.
#![allow(clippy::unwrap_used)]

mod common;

use bytes::Bytes;
use capture_proto::replay::v1::{InfoRequest, InsertRequest, SampleRequest, TransitionBatch};
use capture_replay::ReplayClient;
use capture_replay::config::AuthConfig;
use capture_replay::error::ReplayError;
use common::{TestServer, extras_batch, extras_config, small_batch, small_config};
use tonic::{Code, Status};

/// Sends one batch on a fresh stream; returns the status the stream ended with.
async fn insert_status(client: &mut ReplayClient, batch: TransitionBatch) -> Code {
    insert_outcome(client, batch).await.code()
}

/// Like [`insert_status`], with the status's message (OK when the batch was acked).
async fn insert_outcome(client: &mut ReplayClient, batch: TransitionBatch) -> Status {
    let request = InsertRequest {
        sequence: 7,
        batch: Some(batch),
    };
    let mut raw = client.raw();
    let mut acks = match raw.insert(tokio_stream::iter(vec![request])).await {
        Ok(response) => response.into_inner(),
        Err(status) => return status,
    };
    match acks.message().await {
        Ok(Some(_)) => Status::ok("acked"),
        Ok(None) => Status::unknown("the stream ended without an ack"),
        Err(status) => status,
    }
}

fn code_of(error: ReplayError) -> Code {
    match error {
        ReplayError::Status(status) => status.code(),
        other => panic!("expected a status, got {other}"),
    }
}

fn with_f32(bytes: &Bytes, index: usize, value: f32) -> Bytes {
    let mut bytes = bytes.to_vec();
    bytes[index * 4..index * 4 + 4].copy_from_slice(&value.to_le_bytes());
    Bytes::from(bytes)
}

#[tokio::test]
async fn every_bad_batch_is_refused_whole() {
    let server = TestServer::start(small_config()).await;
    let mut client = server.client().await;
    assert_eq!(
        insert_status(&mut client, small_batch(0, 10).to_proto()).await,
        Code::Ok
    );
    let good = small_batch(10, 10).to_proto();

    let mut cases: Vec<(&str, TransitionBatch, Code)> = Vec::new();
    let mut nan = good.clone();
    nan.obs = with_f32(&good.obs, 17, f32::NAN);
    cases.push(("nan in obs", nan, Code::InvalidArgument));
    let mut infinite = good.clone();
    infinite.reward = with_f32(&good.reward, 9, f32::INFINITY);
    cases.push(("infinite reward", infinite, Code::InvalidArgument));
    let mut wrong_dims = good.clone();
    wrong_dims.obs_dim = 4;
    cases.push(("wrong obs_dim", wrong_dims, Code::InvalidArgument));
    let mut wrong_act = good.clone();
    wrong_act.act_dim = 1;
    cases.push(("wrong act_dim", wrong_act, Code::InvalidArgument));
    let mut short = good.clone();
    short.action = good.action.slice(..good.action.len() - 4);
    cases.push(("byte length mismatch", short, Code::InvalidArgument));
    let mut ragged = good.clone();
    ragged.next_obs = good.next_obs.slice(..good.next_obs.len() - 1);
    cases.push(("ragged column", ragged, Code::InvalidArgument));
    let mut version = good.clone();
    version.spec_version = 2;
    cases.push(("wrong spec version", version, Code::InvalidArgument));
    let mut flag = good.clone();
    flag.terminated = with_f32(&good.terminated, 3, 0.5);
    cases.push(("flag not 0/1", flag, Code::InvalidArgument));
    let mut empty = good.clone();
    empty.count = 0;
    cases.push(("count 0", empty, Code::InvalidArgument));
    let too_many = small_batch(0, 300).to_proto();
    cases.push(("count over max_batch", too_many, Code::ResourceExhausted));

    for (name, batch, expected) in cases {
        assert_eq!(insert_status(&mut client, batch).await, expected, "{name}");
        let info = client.info().await.unwrap();
        assert_eq!(info.size, 10, "{name} changed the size");
        assert_eq!(info.total_inserted, 10, "{name} changed the count");
    }
    assert_eq!(server.table.contents(), small_batch(0, 10));
    assert_eq!(client.info().await.unwrap().rejected_batches, 10);
    server.stop().await.unwrap();
}

#[tokio::test]
async fn every_bad_extras_column_is_refused_whole_and_named() {
    let server = TestServer::start(extras_config()).await;
    let mut client = server.client().await;
    assert_eq!(
        insert_status(&mut client, extras_batch(0, 10).to_proto()).await,
        Code::Ok
    );
    let good = extras_batch(10, 10).to_proto();

    let mut cases: Vec<(&str, TransitionBatch, &str)> = Vec::new();
    let mut short = good.clone();
    short.extras = good.extras.slice(..good.extras.len() - 4);
    cases.push((
        "extras one value short",
        short,
        "column extras has 156 bytes",
    ));
    let mut missing = good.clone();
    missing.extras = Bytes::new();
    cases.push(("extras missing", missing, "column extras has 0 bytes"));
    let mut wrong_dim = good.clone();
    wrong_dim.extras_dim = 3;
    cases.push(("wrong extras_dim", wrong_dim, "extras_dim is 3"));
    let mut no_dim = good.clone();
    no_dim.extras_dim = 0;
    no_dim.extras = Bytes::new();
    cases.push(("batch without extras", no_dim, "extras_dim is 0"));
    let mut nan = good.clone();
    nan.extras = with_f32(&good.extras, 2 * 4 + 1, f32::NAN);
    cases.push((
        "nan in extras",
        nan,
        "column extras holds the non-finite value NaN at row 2, element 1",
    ));
    let mut infinite = good.clone();
    infinite.extras = with_f32(&good.extras, 9 * 4 + 3, f32::NEG_INFINITY);
    cases.push((
        "infinite extra",
        infinite,
        "column extras holds the non-finite value -inf at row 9, element 3",
    ));

    for (name, batch, message) in cases {
        let status = insert_outcome(&mut client, batch).await;
        assert_eq!(status.code(), Code::InvalidArgument, "{name}: {status:?}");
        assert!(
            status.message().contains(message),
            "{name}: {}",
            status.message()
        );
        let info = client.info().await.unwrap();
        assert_eq!(info.size, 10, "{name} changed the size");
        assert_eq!(info.total_inserted, 10, "{name} changed the count");
    }
    assert_eq!(server.table.contents(), extras_batch(0, 10));
    assert_eq!(client.info().await.unwrap().rejected_batches, 6);
    server.stop().await.unwrap();
}

#[tokio::test]
async fn extras_sent_to_a_server_without_extras_are_refused() {
    let server = TestServer::start(small_config()).await;
    let mut client = server.client().await;
    let status = insert_outcome(&mut client, extras_batch(0, 5).to_proto()).await;
    assert_eq!(status.code(), Code::InvalidArgument);
    assert!(
        status
            .message()
            .contains("extras_dim is 4, the server is configured with 0"),
        "{}",
        status.message()
    );
    let mut stray = small_batch(0, 5).to_proto();
    stray.extras = Bytes::from(capture_proto::columns::pack_f32(&[1.0; 5]));
    let status = insert_outcome(&mut client, stray).await;
    assert_eq!(status.code(), Code::InvalidArgument);
    assert!(
        status
            .message()
            .contains("column extras has 20 bytes, expected 0"),
        "{}",
        status.message()
    );
    assert_eq!(client.info().await.unwrap().size, 0);
    assert_eq!(server.table.contents(), small_batch(0, 0));
    server.stop().await.unwrap();
}

#[tokio::test]
async fn bad_batch_ends_stream_after_good_ones() {
    let server = TestServer::start(small_config()).await;
    let mut client = server.client().await;
    let mut session = client.open_insert(1).await.unwrap();
    session.send(small_batch(0, 5).to_proto()).await.unwrap();
    let mut bad = small_batch(5, 5).to_proto();
    bad.obs_dim = 9;
    let sent = session.send(bad).await;
    let result = match sent {
        Ok(_) => session.finish().await.map(|_| ()),
        Err(error) => Err(error),
    };
    let error = result.unwrap_err();
    assert!(error.to_string().contains("obs_dim is 9"), "{error}");
    assert_eq!(code_of(error), Code::InvalidArgument);
    assert_eq!(client.info().await.unwrap().size, 5);
    server.stop().await.unwrap();
}

#[tokio::test]
async fn oversized_message_is_refused() {
    let mut config = small_config();
    config.max_message_bytes = 4096;
    // A config must fit `max_batch` rows in a message (50 rows of 54 bytes and framing do);
    // a client can still send more than that, which the transport refuses.
    config.max_batch = 50;
    let server = TestServer::start(config).await;
    let mut client = server.client().await;
    // 200 transitions of obs 3 / act 2 are 200 * 11 * 4 = 8800 bytes > 4096.
    let code = insert_status(&mut client, small_batch(0, 200).to_proto()).await;
    assert_eq!(code, Code::OutOfRange);
    assert_eq!(client.info().await.unwrap().size, 0);
    server.stop().await.unwrap();
}

#[tokio::test]
async fn sample_size_is_checked() {
    let server = TestServer::start(small_config()).await;
    let mut client = server.client().await;
    let mut raw = client.raw();
    let zero = raw
        .sample(SampleRequest {
            batch_size: 0,
            timeout_ms: 0,
        })
        .await
        .unwrap_err();
    assert_eq!(zero.code(), Code::InvalidArgument);
    let huge = raw
        .sample(SampleRequest {
            batch_size: 10_000,
            timeout_ms: 0,
        })
        .await
        .unwrap_err();
    assert_eq!(huge.code(), Code::InvalidArgument);
    let empty = raw
        .sample(SampleRequest {
            batch_size: 4,
            timeout_ms: 0,
        })
        .await
        .unwrap_err();
    assert_eq!(empty.code(), Code::FailedPrecondition);
    assert_eq!(
        client.checkpoint().await.map_err(code_of).unwrap_err(),
        Code::FailedPrecondition
    );
    server.stop().await.unwrap();
}

#[tokio::test]
async fn tokens_are_enforced() {
    let mut config = small_config();
    config.auth = AuthConfig {
        write_token: Some("writer-secret".into()),
        read_token: Some("reader-secret".into()),
    };
    let server = TestServer::start(config).await;
    let mut anonymous = server.client().await;
    let mut wrong = server.client_with_token("guess").await;
    let mut reader = server.client_with_token("reader-secret").await;
    let mut writer = server.client_with_token("writer-secret").await;

    assert_eq!(
        insert_status(&mut anonymous, small_batch(0, 5).to_proto()).await,
        Code::Unauthenticated
    );
    assert_eq!(
        insert_status(&mut wrong, small_batch(0, 5).to_proto()).await,
        Code::Unauthenticated
    );
    assert_eq!(
        insert_status(&mut reader, small_batch(0, 5).to_proto()).await,
        Code::PermissionDenied
    );
    assert_eq!(
        anonymous
            .raw()
            .info(InfoRequest {})
            .await
            .unwrap_err()
            .code(),
        Code::Unauthenticated
    );
    assert_eq!(
        wrong.info().await.map_err(code_of).unwrap_err(),
        Code::Unauthenticated
    );
    assert_eq!(
        reader.checkpoint().await.map_err(code_of).unwrap_err(),
        Code::PermissionDenied
    );
    assert_eq!(reader.info().await.unwrap().size, 0);

    assert_eq!(
        insert_status(&mut writer, small_batch(0, 5).to_proto()).await,
        Code::Ok
    );
    assert_eq!(
        reader
            .sample(3, std::time::Duration::ZERO)
            .await
            .unwrap()
            .indices
            .len(),
        3
    );
    assert_eq!(writer.info().await.unwrap().size, 5);
    server.stop().await.unwrap();
}
