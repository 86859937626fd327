//! Presets and the serde contract of `OacConfig`.

use capture_agent::{AgentError, OacConfig, Preset};

type TestResult = Result<(), Box<dyn std::error::Error>>;

#[test]
fn paper_preset_is_table_2() {
    let cfg = Preset::Paper.config();
    assert_eq!(cfg.policy_lr, 0.003);
    assert_eq!(cfg.critic_lr, 0.003);
    assert_eq!(cfg.gamma, 0.99);
    assert_eq!(cfg.tau, 0.005);
    assert_eq!(cfg.batch_size, 256);
    assert_eq!(cfg.buffer_capacity, 1_000_000);
    assert_eq!(cfg.episodes, 3500);
    assert_eq!(cfg.target_entropy_for(14), -14.0);
    assert!(cfg.validate().is_ok());
}

#[test]
fn oac_reference_preset() {
    let cfg = Preset::OacReference.config();
    assert_eq!(cfg.policy_lr, 3e-4);
    assert_eq!(cfg.critic_lr, 3e-4);
    assert_eq!(cfg.beta_ub, 4.66);
    assert_eq!(cfg.delta, 23.53);
    assert_eq!(cfg.warmup_steps, 10_000);
}

#[test]
fn presets_parse_by_name() -> TestResult {
    assert_eq!("paper".parse::<Preset>()?, Preset::Paper);
    assert_eq!("oac-reference".parse::<Preset>()?, Preset::OacReference);
    assert!(matches!(
        "sac".parse::<Preset>(),
        Err(AgentError::UnknownPreset(_))
    ));
    Ok(())
}

#[test]
fn config_round_trips_and_rejects_unknown_fields() -> TestResult {
    let cfg = OacConfig {
        target_entropy: Some(-7.0),
        ..OacConfig::paper()
    };
    let json = serde_json::to_string(&cfg)?;
    assert_eq!(serde_json::from_str::<OacConfig>(&json)?, cfg);

    let mut value: serde_json::Value = serde_json::from_str(&json)?;
    value
        .as_object_mut()
        .ok_or("object")?
        .insert("learning_rate".into(), 1.0.into());
    assert!(serde_json::from_value::<OacConfig>(value).is_err());

    let mut value: serde_json::Value = serde_json::from_str(&json)?;
    value
        .as_object_mut()
        .ok_or("object")?
        .remove("target_entropy");
    assert_eq!(
        serde_json::from_value::<OacConfig>(value)?.target_entropy,
        None
    );
    Ok(())
}

#[test]
fn out_of_range_values_are_rejected() {
    let bad = [
        OacConfig {
            gamma: 1.5,
            ..OacConfig::paper()
        },
        OacConfig {
            tau: 0.0,
            ..OacConfig::paper()
        },
        OacConfig {
            delta: -1.0,
            ..OacConfig::paper()
        },
        OacConfig {
            log_std_min: 3.0,
            ..OacConfig::paper()
        },
        OacConfig {
            hidden_sizes: [0, 256],
            ..OacConfig::paper()
        },
    ];
    for cfg in bad {
        assert!(
            matches!(cfg.validate(), Err(AgentError::Config(_))),
            "{cfg:?}"
        );
    }
}
