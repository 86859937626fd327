//! Arbitrary wire batches never make the decoder panic, and a refused batch
//! leaves the table untouched.
#![allow(clippy::unwrap_used)]

mod common;

use bytes::Bytes;
use capture_proto::replay::v1::TransitionBatch;
use capture_replay::{BatchLimits, Table, Transitions};
use common::{ACT_DIM, EXTRAS_DIM, OBS_DIM, extras_batch, small_batch, small_config};
use proptest::prelude::*;

fn column() -> impl Strategy<Value = Bytes> {
    prop_oneof![
        proptest::collection::vec(any::<u8>(), 0..96).prop_map(Bytes::from),
        proptest::collection::vec(any::<f32>(), 0..24)
            .prop_map(|values| Bytes::from(capture_proto::columns::pack_f32(&values))),
    ]
}

fn wire_batch() -> impl Strategy<Value = TransitionBatch> {
    (
        prop_oneof![Just(1u32), any::<u32>()],
        prop_oneof![Just(3u32), 0..8u32, any::<u32>()],
        prop_oneof![Just(2u32), 0..8u32, any::<u32>()],
        prop_oneof![0..8u32, any::<u32>()],
        prop_oneof![Just(0u32), 0..4u32, any::<u32>()],
        [
            column(),
            column(),
            column(),
            column(),
            column(),
            column(),
            column(),
        ],
    )
        .prop_map(
            |(spec_version, obs_dim, act_dim, count, extras_dim, columns)| {
                let [obs, action, reward, next_obs, terminated, truncated, extras] = columns;
                TransitionBatch {
                    spec_version,
                    obs_dim,
                    act_dim,
                    count,
                    obs,
                    action,
                    reward,
                    next_obs,
                    terminated,
                    truncated,
                    extras_dim,
                    extras,
                }
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn decoder_never_panics(batch in wire_batch()) {
        let limits = BatchLimits::new(3, 2, 256);
        if let Ok(transitions) = Transitions::from_proto(&batch, &limits) {
            prop_assert_eq!(transitions.count() as u32, batch.count);
            prop_assert!(transitions.obs.iter().all(|value| value.is_finite()));
        }
    }

    #[test]
    fn decoder_with_extras_never_panics(batch in wire_batch()) {
        let limits = BatchLimits::with_extras(3, 2, 2, 256);
        if let Ok(transitions) = Transitions::from_proto(&batch, &limits) {
            prop_assert_eq!(transitions.extras.len(), transitions.count() * 2);
            prop_assert!(transitions.extras.iter().all(|value| value.is_finite()));
        }
    }

    #[test]
    fn prost_decoding_of_arbitrary_bytes_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
        use prost::Message;
        if let Ok(batch) = TransitionBatch::decode(bytes.as_slice()) {
            let _ = Transitions::from_proto(&batch, &BatchLimits::new(3, 2, 256));
        }
    }

    #[test]
    fn refused_batches_leave_the_table_untouched(batch in wire_batch()) {
        let table = Table::new(small_config()).unwrap();
        let runtime = tokio::runtime::Builder::new_current_thread().build().unwrap();
        runtime.block_on(table.insert(&small_batch(0, 4))).unwrap();
        if let Ok(transitions) = table.decode(&batch) {
            runtime.block_on(table.insert(&transitions)).unwrap();
        } else {
            prop_assert_eq!(table.contents(), small_batch(0, 4));
        }
    }

    #[test]
    fn valid_batches_round_trip(start in 0usize..1000, count in 1usize..64) {
        let batch = small_batch(start, count);
        let decoded = Transitions::from_proto(&batch.to_proto(), &BatchLimits::new(3, 2, 256)).unwrap();
        prop_assert_eq!(decoded, batch);
    }

    #[test]
    fn valid_batches_with_extras_round_trip(start in 0usize..1000, count in 1usize..64) {
        let batch = extras_batch(start, count);
        let limits = BatchLimits::with_extras(OBS_DIM, ACT_DIM, EXTRAS_DIM, 256);
        let decoded = Transitions::from_proto(&batch.to_proto(), &limits).unwrap();
        prop_assert_eq!(decoded, batch);
    }
}
