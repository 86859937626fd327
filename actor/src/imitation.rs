//! A behaviour-cloning run (`capture imitate`): DAgger rounds of the scripted controller's
//! labels ([`crate::dagger`]), a held-out check after each round, and an optional long fit on
//! every row with the learning rate annealed. Its run directory holds what
//! `capture evaluate --checkpoint <out>/learner.safetensors` needs:
//!
//! - `config.json`: the command, the network sizes (`oac`), the task the policy acts in
//!   (`train_task`) and the rounds' settings (`dagger`);
//! - `rounds.jsonl`: one [`RoundReport`] per round, with the wall time and the check;
//! - `learner.safetensors`: the policy after the last round (after the final fit, if any),
//!   with `config.json`'s content in its header (`capture_agent::checkpoint_state::RUN_CONFIG_KEY`);
//! - `final-fit.json`: the final fit's errors and times; `check-round<k>.json`,
//!   `check-final.json`: the held-out checks; `rows.safetensors` with `save_rows`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use capture_sim::planner::CapturePlanner;
use capture_sim::task::labelled::LabelledEnd;
use serde::Serialize;

use crate::dagger::{Dagger, DaggerConfig, RoundReport};
use crate::error::ActorError;
use crate::evaluation::{HeldOut, score_weights};

/// One behaviour-cloning run.
#[derive(Debug, Clone)]
pub struct Imitation {
    /// The rounds' settings (teacher, task, network, fits).
    pub config: DaggerConfig,
    /// DAgger rounds to run (0 with `rows_from`: fit the loaded rows only).
    pub rounds: usize,
    /// Labelled rows (`rows.safetensors` of an earlier run) to start from.
    pub rows_from: Option<PathBuf>,
    /// Whether to write every labelled row to `rows.safetensors`.
    pub save_rows: bool,
    /// Adam steps of the final fit on every row (0: none).
    pub final_updates: usize,
    /// The rate the final fit's cosine ends at.
    pub final_lr: f64,
    /// The held-out check after each round and the final fit (`episodes` 0: none).
    pub check: HeldOut,
    /// The run directory; it must not hold a run yet.
    pub out: PathBuf,
    /// The command line, recorded in `config.json`.
    pub command: String,
}

/// A held-out check's captures: (scenario, captured, episodes) per scenario.
pub type Captures = Vec<(String, usize, usize)>;

/// What a run reports as it goes.
#[derive(Debug)]
pub enum Progress<'a> {
    /// An episode of round `round` ended (from the thread that ran it).
    Episode { round: usize, end: &'a LabelledEnd },
    /// A round was fitted and saved.
    Round {
        report: &'a RoundReport,
        check: Option<&'a [(String, usize, usize)]>,
    },
    /// A stage began: a held-out check, the final fit.
    Stage(String),
    /// The final fit ended with these errors (mean over its steps; on every row after it).
    FinalFit { fit_error: f64, error_after: f64 },
}

#[derive(Serialize)]
struct RunConfig<'a> {
    command: &'a str,
    oac: &'a capture_agent::OacConfig,
    train_task: &'a capture_sim::task::TaskConfig,
    dagger: &'a DaggerConfig,
    rounds: usize,
}

/// One line of `rounds.jsonl`.
#[derive(Serialize)]
struct RoundLine<'a> {
    #[serde(flatten)]
    report: &'a RoundReport,
    wall_s: f64,
    /// The held-out check after the round: captures per target, of `check.episodes` each.
    check: Option<&'a [(String, usize, usize)]>,
}

fn file_error(path: &Path, error: impl std::fmt::Display) -> ActorError {
    ActorError::Rows {
        path: path.to_owned(),
        message: error.to_string(),
    }
}

fn write_json(path: &Path, value: &impl Serialize) -> Result<(), ActorError> {
    let bytes = serde_json::to_vec_pretty(value).map_err(|e| file_error(path, e))?;
    std::fs::write(path, bytes).map_err(|e| file_error(path, e))
}

impl Imitation {
    /// Refuses settings that cannot make a policy, and a directory that already holds a run.
    pub fn validate(&self) -> Result<(), ActorError> {
        let refuse = |message: String| Err(ActorError::Config(message));
        if self.rounds == 0 && self.rows_from.is_none() {
            return refuse("0 rounds need rows_from: there would be no rows to fit".into());
        }
        if !(self.final_lr.is_finite() && self.final_lr >= 0.0) {
            return refuse(format!(
                "final_lr {} is not a learning rate (finite and >= 0)",
                self.final_lr
            ));
        }
        if self.out.join("rounds.jsonl").exists() {
            return refuse(format!(
                "{} already holds a run; choose another directory",
                self.out.display()
            ));
        }
        self.config
            .episodes
            .validate()
            .map_err(|e| ActorError::Config(e.to_string()))?;
        self.config.oac.validate()?;
        Ok(())
    }

    /// Runs the rounds, the checks and the final fit, writing the run directory as it goes;
    /// returns the path of the policy's weights.
    pub fn run(
        &self,
        planner: Arc<dyn CapturePlanner>,
        progress: &(dyn Fn(Progress<'_>) + Sync),
    ) -> Result<PathBuf, ActorError> {
        self.validate()?;
        std::fs::create_dir_all(&self.out).map_err(|e| file_error(&self.out, e))?;
        let config = &self.config;
        let manifest = RunConfig {
            command: &self.command,
            oac: &config.oac,
            train_task: &config.task,
            dagger: config,
            rounds: self.rounds,
        };
        let config_path = self.out.join("config.json");
        write_json(&config_path, &manifest)?;
        // The weights file carries the manifest too, so that it describes itself.
        let metadata = std::collections::HashMap::from([(
            capture_agent::checkpoint_state::RUN_CONFIG_KEY.to_owned(),
            serde_json::to_string(&manifest).map_err(|e| file_error(&config_path, e))?,
        )]);
        let mut dagger = Dagger::new(config.clone(), planner.clone())?;
        if let Some(path) = &self.rows_from {
            let rows = dagger.load_rows(path)?;
            tracing::info!(rows, from = %path.display(), "labelled rows loaded");
        }
        let weights = self.out.join("learner.safetensors");
        let rounds_path = self.out.join("rounds.jsonl");
        let mut lines =
            std::fs::File::create(&rounds_path).map_err(|e| file_error(&rounds_path, e))?;
        let started = Instant::now();
        // The held-out check of the present policy, written to `name`: its captures per
        // scenario.
        let check =
            |dagger: &Dagger, label: &str, name: &str| -> Result<Option<Captures>, ActorError> {
                if self.check.episodes == 0 {
                    return Ok(None);
                }
                progress(Progress::Stage(format!("{label}: held-out check")));
                let evaluation = score_weights(
                    dagger.learner().actor_bytes()?,
                    &config.oac,
                    None,
                    label,
                    &config.task,
                    planner.clone(),
                    &self.check,
                )?;
                write_json(&self.out.join(name), &evaluation)?;
                Ok(Some(
                    evaluation
                        .targets
                        .iter()
                        .map(|t| (t.scenario.clone(), t.successes, t.episodes))
                        .collect(),
                ))
            };
        for round in 0..self.rounds {
            let report = dagger.run_round(&|end| progress(Progress::Episode { round, end }))?;
            dagger
                .learner()
                .save_with_metadata(&weights, metadata.clone())?;
            let check = check(
                &dagger,
                &format!("imitate round {round}"),
                &format!("check-round{round}.json"),
            )?;
            let line = RoundLine {
                report: &report,
                wall_s: started.elapsed().as_secs_f64(),
                check: check.as_deref(),
            };
            let text = serde_json::to_string(&line).map_err(|e| file_error(&rounds_path, e))?;
            writeln!(lines, "{text}").map_err(|e| file_error(&rounds_path, e))?;
            progress(Progress::Round {
                report: &report,
                check: check.as_deref(),
            });
        }
        if self.save_rows {
            dagger.save_rows(&self.out.join("rows.safetensors"))?;
        }
        if self.final_updates > 0 {
            progress(Progress::Stage(format!(
                "final fit: {} updates, learning rate {} to {}",
                self.final_updates, config.lr, self.final_lr
            )));
            let fit_started = Instant::now();
            let fit_error = dagger.final_fit(self.final_updates, self.final_lr)?;
            let fit_wall_s = fit_started.elapsed().as_secs_f64();
            let error_after = dagger.error_on_rows()?;
            dagger
                .learner()
                .save_with_metadata(&weights, metadata.clone())?;
            let check = check(&dagger, "imitate final fit", "check-final.json")?;
            let summary = serde_json::json!({
                "updates": self.final_updates,
                "lr": config.lr,
                "final_lr": self.final_lr,
                "fit_error": fit_error,
                "error_on_rows_after": error_after,
                "total_updates": dagger.updates(),
                "rows": dagger.rows(),
                "rows_from": self.rows_from,
                "check": check,
                "backend": config.backend.name(),
                "standardize_inputs": config.standardize_inputs,
                "fit_wall_s": fit_wall_s,
                "wall_s": started.elapsed().as_secs_f64(),
            });
            write_json(&self.out.join("final-fit.json"), &summary)?;
            progress(Progress::FinalFit {
                fit_error,
                error_after,
            });
        }
        Ok(weights)
    }
}
