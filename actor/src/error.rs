//! The one error type of the actor and evaluator.

#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    #[error("simulation: {0}")]
    Sim(#[from] capture_sim::SimError),
    #[error("capture planner: {0}")]
    Planner(#[from] capture_planner::PlannerError),
    #[error("agent: {0}")]
    Agent(#[from] capture_agent::error::AgentError),
    #[error("replay: {0}")]
    Replay(#[from] capture_replay::error::ReplayError),
    #[error("parameters service: {0}")]
    Parameters(String),
    #[error("invalid actor config: {0}")]
    Config(String),
    #[error("the environment thread stopped: {0}")]
    Thread(String),
}
