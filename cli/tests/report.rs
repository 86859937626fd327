//! `capture evaluate`, `capture report` and `capture render` as a user runs them: the real
//! binary, real MuJoCo, files on disk.

use std::path::Path;
use std::process::{Command, Output};

fn capture(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_capture"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("run capture")
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

fn fails_with(args: &[&str], message: &str) {
    let output = capture(args);
    assert!(!output.status.success(), "{args:?} succeeded");
    let text = stderr(&output);
    assert!(
        text.contains(message),
        "{args:?}: expected `{message}` in\n{text}"
    );
    assert!(!text.contains("panicked"), "{args:?} panicked:\n{text}");
}

#[test]
fn bad_inputs_get_clear_errors() {
    let dir = tempfile::tempdir().expect("temp dir");
    let missing = dir.path().join("missing");
    let missing = missing.to_str().expect("utf-8");
    fails_with(&["report", missing], "does not exist");
    fails_with(
        &[
            "evaluate",
            "--checkpoint",
            "/nonexistent/learner.safetensors",
        ],
        "cannot read checkpoint /nonexistent/learner.safetensors",
    );
    let garbage = dir.path().join("garbage.safetensors");
    std::fs::write(&garbage, b"not a safetensors file").expect("write");
    fails_with(
        &["evaluate", "--checkpoint", garbage.to_str().expect("utf-8")],
        "is not a usable policy checkpoint",
    );
    fails_with(
        &["evaluate", "--policy", "scripted", "--scenarios", "moon"],
        "unknown scenario `moon`",
    );
    fails_with(
        &[
            "render",
            "--policy",
            "scripted",
            "--scenario",
            "moon",
            "--out",
            missing,
        ],
        "unknown scenario `moon`",
    );
    fails_with(
        &[
            "report",
            dir.path().to_str().expect("utf-8"),
            "--evaluation",
            "nolabel",
        ],
        "is not LABEL=FILE",
    );
}

/// Writes a `capture train`-style metrics file: env steps and training return.
fn write_run(dir: &Path, sac: bool, returns: &[f64]) {
    std::fs::create_dir_all(dir).expect("run dir");
    std::fs::write(
        dir.join("config.json"),
        format!("{{\"sac\": {sac}, \"seed\": 0}}"),
    )
    .expect("config");
    let lines: String = returns
        .iter()
        .enumerate()
        .map(|(k, r)| format!("{{\"env_steps\": {}, \"train_return\": {r}}}\n", k * 1000))
        .collect();
    std::fs::write(dir.join("metrics.jsonl"), lines).expect("metrics");
}

/// `capture evaluate` of `who` (policy arguments) on `fig11`, written to `out`; must succeed.
fn evaluate_fig11(who: &[&str], out: &Path) -> Output {
    let mut args = vec!["evaluate"];
    args.extend_from_slice(who);
    let out = out.to_str().expect("utf-8");
    args.extend_from_slice(&["--scenarios", "fig11", "--episodes", "1", "--out", out]);
    let output = capture(&args);
    assert!(output.status.success(), "{}", stderr(&output));
    output
}

/// `capture report RUN --scenarios fig11 --no-render` with `extra` arguments; must succeed.
fn report_fig11(run: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["report", run.to_str().expect("utf-8")];
    args.extend_from_slice(&["--scenarios", "fig11", "--no-render"]);
    args.extend_from_slice(extra);
    let output = capture(&args);
    assert!(output.status.success(), "{}", stderr(&output));
    output
}

#[test]
fn report_on_a_tiny_run_directory_writes_the_figures_and_the_page() {
    let dir = tempfile::tempdir().expect("temp dir");
    let run = dir.path().join("run");
    write_run(&run.join("oac/seed0"), false, &[1.0, 3.0, 6.0]);
    write_run(&run.join("oac/seed1"), false, &[2.0, 4.0, 5.0]);
    write_run(&run.join("sac/seed0"), true, &[1.0, 2.0, 2.5]);
    let evaluation_dir = run.join("evaluations/scripted");
    let output = evaluate_fig11(&["--policy", "scripted"], &evaluation_dir);
    let table = String::from_utf8_lossy(&output.stdout);
    assert!(table.contains("fig11 (satellite)"), "{table}");
    assert!(table.contains("success (Wilson 95 %)"), "{table}");

    let out = dir.path().join("out");
    let page = dir.path().join("docs/RESULTS.md");
    let output = report_fig11(
        &run,
        &[
            "--out",
            out.to_str().expect("utf-8"),
            "--page",
            page.to_str().expect("utf-8"),
        ],
    );
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains("no learner checkpoint"), "{stdout}");

    for name in ["fig08", "fig09", "fig10", "fig11", "fig12", "fig13"] {
        for ext in ["png", "svg"] {
            let path = out.join(format!("{name}.{ext}"));
            let size = std::fs::metadata(&path)
                .unwrap_or_else(|_| panic!("{} missing", path.display()))
                .len();
            assert!(size > 1000, "{} is {size} bytes", path.display());
        }
    }
    let csv = std::fs::read_to_string(out.join("trajectories/fig11.csv")).expect("csv");
    assert!(csv.lines().count() > 10);
    let table3: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("table3.json")).expect("table3"))
            .expect("json");
    assert_eq!(table3[0]["scenario"], "fig11");
    let curves: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("curves.json")).expect("curves"))
            .expect("json");
    let algos: Vec<&str> = curves
        .as_array()
        .expect("array")
        .iter()
        .filter_map(|c| c["algo"].as_str())
        .collect();
    assert_eq!(algos, ["oac", "sac"]);
    assert_eq!(curves[0]["runs"].as_array().map(Vec::len), Some(2));

    let text = std::fs::read_to_string(&page).expect("page");
    assert!(
        text.contains("Scripted baseline, not a learned policy"),
        "{text}"
    );
    assert!(
        text.contains("../out/fig09.png"),
        "links relative to the page:\n{text}"
    );
    assert!(text.contains("capture evaluate --policy scripted --scenarios fig11"));
    assert!(text.contains("capture report"));
    assert!(text.contains("## Table 3, measured"));
    assert!(text.contains("pictures skipped (--no-render)"));
}

/// Where Mesa's libEGL would be; rendering is checked for real wherever it is.
fn egl_present() -> bool {
    [
        "/usr/lib/x86_64-linux-gnu/libEGL.so.1",
        "/usr/lib/aarch64-linux-gnu/libEGL.so.1",
        "/usr/lib64/libEGL.so.1",
        "/usr/lib/libEGL.so.1",
    ]
    .iter()
    .any(|p| Path::new(p).exists())
}

#[test]
fn render_draws_a_filmstrip_and_an_animation() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("frames");
    let output = capture(&[
        "render",
        "--policy",
        "scripted",
        "--scenario",
        "fig11",
        "--out",
        out.to_str().expect("utf-8"),
        "--width",
        "160",
        "--height",
        "120",
        "--frames",
        "4",
        "--gif-every",
        "100",
    ]);
    if !egl_present() {
        assert!(!output.status.success());
        let text = stderr(&output);
        assert!(text.contains("scripts/install-render-deps.sh"), "{text}");
        println!("skipped the picture checks: no libEGL.so.1 on this machine");
        return;
    }
    assert!(output.status.success(), "{}", stderr(&output));
    // The filmstrip: four 160 × 120 tiles in one row, each with a 24 px caption.
    let png = std::fs::read(out.join("fig11-filmstrip.png")).expect("filmstrip");
    assert_eq!(&png[1..4], b"PNG");
    let width = u32::from_be_bytes(png[16..20].try_into().expect("4 bytes"));
    let height = u32::from_be_bytes(png[20..24].try_into().expect("4 bytes"));
    assert_eq!((width, height), (640, 144));
    // The animation: frames of the requested size that show something (not one flat colour).
    let file = std::fs::File::open(out.join("fig11.gif")).expect("gif");
    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::RGBA);
    let mut decoder = options.read_info(file).expect("a GIF");
    let mut frames = 0;
    while let Some(frame) = decoder.read_next_frame().expect("a frame") {
        assert_eq!((frame.width, frame.height), (160, 120));
        let first = &frame.buffer[..4];
        let varied = frame.buffer.chunks(4).filter(|p| p != &first).count();
        assert!(varied > 160 * 120 / 20, "frame {frames} is nearly uniform");
        frames += 1;
    }
    assert!(frames >= 2, "{frames} frames");
    assert!(out.join("fig11.csv").exists());
}

#[test]
fn a_checkpoint_in_the_run_directory_is_what_report_records() {
    // An untrained policy: the tools must take any checkpoint, trained or not.
    let dims = capture_agent::Dims {
        obs_dim: capture_sim::task::OBS_DIM,
        act_dim: capture_sim::task::ACT_DIM,
    };
    let learner = capture_agent::Learner::new(
        &capture_agent::OacConfig::oac_reference(),
        dims,
        &candle_core::Device::Cpu,
    )
    .expect("learner");
    let dir = tempfile::tempdir().expect("temp dir");
    let run = dir.path().join("run");
    let checkpoint = run.join("checkpoints/learner/learner.safetensors");
    std::fs::create_dir_all(checkpoint.parent().expect("parent")).expect("dirs");
    std::fs::write(&checkpoint, learner.actor_bytes().expect("blob")).expect("write");
    write_run(&run, false, &[0.0, 1.0]);

    let evaluation = run.join("evaluations/oac");
    evaluate_fig11(
        &["--checkpoint", checkpoint.to_str().expect("utf-8")],
        &evaluation,
    );
    let copy = format!(
        "again={}",
        evaluation.join("evaluation.json").to_str().expect("utf-8")
    );
    report_fig11(&run, &["--evaluation", &copy]);
    let page = std::fs::read_to_string(run.join("report/RESULTS.md")).expect("page");
    assert!(page.contains("learner.safetensors`"), "{page}");
    assert!(!page.contains("Scripted baseline"), "{page}");
    assert!(page.contains("### Side by side"), "{page}");
    assert!(page.contains("| again: success (Wilson 95 %)"), "{page}");
    assert!(run.join("report/fig09.png").exists());
}
