//! [`Backend`]: which implementation of the networks runs, wherever a caller can choose.

use serde::{Deserialize, Serialize};

/// Which implementation of the networks runs: the learner's updates, or an actor's
/// exploratory actions.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Backend {
    /// [`crate::FusedLearner`] and [`crate::FusedActor`]: the hand-fused CPU kernels, the
    /// fastest on a CPU (`agent/PERF.md`).
    #[default]
    Fused,
    /// [`crate::Learner`] and [`crate::Actor`]: candle on [`crate::default_device()`], that is
    /// CUDA device 0 in a build with the `cuda` feature on a machine with a GPU, the CPU
    /// otherwise. Its learner checkpoints have the fused learner's format: either backend
    /// resumes the other's exactly.
    Candle,
}

impl Backend {
    /// The name in config files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Backend::Fused => "fused",
            Backend::Candle => "candle",
        }
    }
}

impl std::str::FromStr for Backend {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [Backend::Fused, Backend::Candle]
            .into_iter()
            .find(|b| b.name() == s)
            .ok_or_else(|| format!("unknown backend `{s}`: use fused or candle"))
    }
}

#[cfg(test)]
mod tests {
    use super::Backend;

    #[test]
    fn names_parse_back_and_unknown_names_are_refused() {
        for backend in [Backend::Fused, Backend::Candle] {
            assert_eq!(backend.name().parse::<Backend>(), Ok(backend));
        }
        let error = "cuda".parse::<Backend>().expect_err("refused");
        assert!(error.contains("fused or candle"), "{error}");
    }
}
