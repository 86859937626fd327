//! What `capture report` finds in a run directory: the learner checkpoint to record, and the
//! evaluation and suite files to tabulate, beside those named on the command line.

use std::path::{Path, PathBuf};

use capture_sim::task::evaluate::{EvaluationReport, SuiteReport};
use serde::de::DeserializeOwned;

use crate::{ReportError, Result};

/// The run's learner checkpoint: `RUN_DIR/checkpoints/learner/learner.safetensors`, else the
/// first (in path order) `RUN_DIR/*/*/checkpoints/learner/learner.safetensors`.
pub fn find_checkpoint(run_dir: &Path) -> Option<PathBuf> {
    let direct = run_dir.join("checkpoints/learner/learner.safetensors");
    if direct.is_file() {
        return Some(direct);
    }
    let mut nested: Vec<PathBuf> = std::fs::read_dir(run_dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .flat_map(|algo| {
            std::fs::read_dir(&algo)
                .into_iter()
                .flatten()
                .filter_map(|e| e.ok().map(|e| e.path()))
                .collect::<Vec<_>>()
        })
        .map(|seed| seed.join("checkpoints/learner/learner.safetensors"))
        .filter(|p| p.is_file())
        .collect();
    nested.sort();
    nested.into_iter().next()
}

fn read_json<T: DeserializeOwned>(path: &Path, what: &str) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| ReportError::read(path, e))?;
    serde_json::from_str(&text).map_err(|e| ReportError::Parse {
        path: path.display().to_string(),
        message: format!("not {what}: {e}"),
    })
}

/// An `evaluation.json` of `capture evaluate`.
pub fn read_evaluation(path: &Path) -> Result<EvaluationReport> {
    read_json(path, "an evaluation.json of capture evaluate")
}

/// A `suite.json` of `capture evaluate --suite`.
pub fn read_suite(path: &Path) -> Result<SuiteReport> {
    read_json(path, "a suite.json of capture evaluate --suite")
}

/// The files a report tabulates: the `LABEL=FILE` items given with `--<flag>`, then
/// `RUN_DIR/evaluations/<label>/<file_name>` for labels not given (in path order), each read
/// with `read`.
pub fn labelled<T>(
    items: &[String],
    flag: &str,
    run_dir: &Path,
    file_name: &str,
    read: impl Fn(&Path) -> Result<T>,
) -> Result<Vec<(String, PathBuf, T)>> {
    let mut out = Vec::new();
    for item in items {
        let (label, file) = item
            .split_once('=')
            .ok_or_else(|| ReportError::Argument(format!("--{flag} `{item}` is not LABEL=FILE")))?;
        let path = PathBuf::from(file);
        out.push((label.to_string(), path.clone(), read(&path)?));
    }
    if let Ok(entries) = std::fs::read_dir(run_dir.join("evaluations")) {
        let mut found: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path().join(file_name)))
            .filter(|p| p.is_file())
            .collect();
        found.sort();
        for path in found {
            let label = path
                .parent()
                .and_then(Path::file_name)
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            if !out.iter().any(|(l, _, _)| *l == label) {
                out.push((label, path.clone(), read(&path)?));
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Items given on the command line come first and win over a found file of the same
    /// label; the rest are found under `evaluations/<label>/` in path order.
    #[test]
    fn given_items_come_first_and_found_files_fill_in_the_other_labels() {
        let dir = tempfile::tempdir().expect("temp dir");
        for label in ["b", "a", "given"] {
            let folder = dir.path().join("evaluations").join(label);
            std::fs::create_dir_all(&folder).expect("folder");
            std::fs::write(folder.join("evaluation.json"), label).expect("write");
        }
        let elsewhere = dir.path().join("elsewhere.json");
        std::fs::write(&elsewhere, "mine").expect("write");
        let read =
            |path: &Path| std::fs::read_to_string(path).map_err(|e| ReportError::read(path, e));
        let item = format!("given={}", elsewhere.display());
        let found =
            labelled(&[item], "evaluation", dir.path(), "evaluation.json", read).expect("labelled");
        let seen: Vec<(&str, &str)> = found
            .iter()
            .map(|(label, _, text)| (label.as_str(), text.as_str()))
            .collect();
        assert_eq!(seen, [("given", "mine"), ("a", "a"), ("b", "b")]);
        let error = labelled(&["nolabel".into()], "suite", dir.path(), "suite.json", read)
            .expect_err("no =");
        assert_eq!(error.to_string(), "--suite `nolabel` is not LABEL=FILE");
        assert!(find_checkpoint(dir.path()).is_none());
    }
}
