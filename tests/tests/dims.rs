//! The agent crate states the capture task's sizes without depending on the simulation; this
//! keeps its constant equal to the environment's.

#[test]
fn the_agent_uses_the_environments_observation_and_action_sizes() {
    assert_eq!(
        capture_agent::CAPTURE_DIMS.obs_dim,
        capture_sim::task::OBS_DIM
    );
    assert_eq!(
        capture_agent::CAPTURE_DIMS.act_dim,
        capture_sim::task::ACT_DIM
    );
}
