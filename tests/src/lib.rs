//! Cross-crate tests live in `tests/tests/`; this library holds what several of them share:
//! the `capture` binary of the test's profile, its processes, readings of their memory and
//! CPU from `/proc`, and draws of rows from a replay server.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;

/// The `capture` binary of this test's profile, built once per test run.
///
/// A package's integration tests only get its own binaries built, so this runs
/// `cargo build --workspace --tests --bins` (cargo's own `$CARGO`, the same profile and target
/// directory) before the first process starts. That also keeps a stale binary from being
/// tested. It is the set of units `cargo test --workspace` builds, with the same features, so
/// after that command it does nothing; `cargo build -p capture` would resolve the features of
/// `capture` alone and compile a second copy of candle, tonic and the workspace (about 10
/// minutes on 2 cores). The build runs without the variables cargo sets for a test process
/// (`CARGO_MANIFEST_DIR`, `CARGO_PKG_NAME`, …): ring's build script declares
/// `rerun-if-env-changed` on them, so inheriting them reran it and rebuilt ring, rustls, tonic
/// and the workspace.
pub fn capture_binary() -> PathBuf {
    static BINARY: OnceLock<PathBuf> = OnceLock::new();
    BINARY
        .get_or_init(|| {
            let exe = std::env::current_exe().expect("test executable");
            let profile_dir = exe
                .parent()
                .and_then(Path::parent)
                .expect("target/<profile> directory");
            let target_dir = profile_dir.parent().expect("target directory");
            let release = profile_dir
                .file_name()
                .is_some_and(|name| name == "release");
            let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
            let mut build = Command::new(cargo);
            build
                .args(["build", "--quiet", "--workspace", "--tests", "--bins"])
                .arg("--target-dir")
                .arg(target_dir)
                .current_dir(env!("CARGO_MANIFEST_DIR"));
            for (name, _) in std::env::vars_os() {
                if name.to_str().is_some_and(set_for_the_test_process) {
                    build.env_remove(&name);
                }
            }
            if release {
                build.arg("--release");
            }
            let status = build.status().expect("run cargo build --workspace");
            assert!(
                status.success(),
                "`cargo build --workspace --tests --bins` failed: {status}"
            );
            let binary = profile_dir.join("capture");
            assert!(
                binary.exists(),
                "{} is missing after the build",
                binary.display()
            );
            binary
        })
        .clone()
}

/// Whether cargo sets the variable `name` for the process it runs a test in (and not for
/// itself).
fn set_for_the_test_process(name: &str) -> bool {
    name.starts_with("CARGO_PKG_")
        || matches!(
            name,
            "CARGO_MANIFEST_DIR"
                | "CARGO_MANIFEST_PATH"
                | "CARGO_MANIFEST_LINKS"
                | "CARGO_CRATE_NAME"
                | "CARGO_BIN_NAME"
                | "CARGO_PRIMARY_PACKAGE"
                | "CARGO_TARGET_TMPDIR"
                | "OUT_DIR"
        )
}

/// A child process killed when dropped.
#[derive(Debug)]
pub struct Process(pub Child);

impl Drop for Process {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts `capture <args>` and returns it with the address it printed (`… listening on ADDR`).
pub fn start_server(args: &[&str], dir: &Path) -> (Process, String) {
    let mut command = Command::new(capture_binary());
    command.args(args);
    start_command(command, dir)
}

/// Starts `capture <args>` with at most `max_open_files` descriptors (`ulimit -n`), and
/// returns it with the address it printed.
pub fn start_server_with_open_files(
    args: &[&str],
    dir: &Path,
    max_open_files: u32,
) -> (Process, String) {
    let mut command = Command::new("sh");
    command
        .arg("-c")
        .arg(format!("ulimit -n {max_open_files} && exec \"$0\" \"$@\""))
        .arg(capture_binary())
        .args(args);
    start_command(command, dir)
}

/// Spawns `command` in `dir` and reads the address from its first line of output.
pub fn start_command(mut command: Command, dir: &Path) -> (Process, String) {
    let mut child = command
        .current_dir(dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn capture");
    let stdout = child.stdout.take().expect("stdout");
    let mut line = String::new();
    BufReader::new(stdout)
        .read_line(&mut line)
        .expect("read the listening line");
    let address = line.trim().rsplit(' ').next().expect("address").to_string();
    assert!(address.contains(':'), "unexpected first line `{line}`");
    (Process(child), address)
}

impl Process {
    /// The process id.
    pub fn pid(&self) -> u32 {
        self.0.id()
    }

    /// Resident set size, KiB (`VmRSS` of `/proc/<pid>/status`).
    pub fn rss_kib(&self) -> u64 {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.pid()))
            .expect("read /proc/<pid>/status");
        status
            .lines()
            .find_map(|line| line.strip_prefix("VmRSS:"))
            .and_then(|value| value.trim().trim_end_matches("kB").trim().parse().ok())
            .expect("VmRSS in /proc/<pid>/status")
    }

    /// CPU time used so far, in clock ticks (user + system, fields 14 and 15 of
    /// `/proc/<pid>/stat`; 100 per second on Linux).
    pub fn cpu_ticks(&self) -> u64 {
        let stat = std::fs::read_to_string(format!("/proc/{}/stat", self.pid()))
            .expect("read /proc/<pid>/stat");
        // The command name (field 2) may hold spaces; the fields after it follow its `)`.
        let after = &stat[stat.rfind(')').expect("`)` in stat") + 2..];
        let fields: Vec<&str> = after.split(' ').collect();
        let field = |n: usize| -> u64 { fields[n - 3].parse().expect("a tick count") };
        field(14) + field(15)
    }

    /// Whether the process is still running (not exited, not a zombie).
    pub fn alive(&mut self) -> bool {
        matches!(self.0.try_wait(), Ok(None))
    }
}

/// The replay server of a test whose actors stream the task's rows (`extras_dim` values of
/// expert labels each) and whose draws begin at the first row: 10,000 rows, no rate limit.
pub fn test_replay(extras_dim: usize) -> capture_replay::config::ReplayConfig {
    let mut replay = capture_replay::config::ReplayConfig {
        obs_dim: capture_sim::task::OBS_DIM as u32,
        act_dim: capture_sim::task::ACT_DIM as u32,
        extras_dim: extras_dim as u32,
        capacity: 10_000,
        ..capture_replay::config::ReplayConfig::default()
    };
    replay.rate_limiter.min_size_to_sample = 1;
    replay
}

/// A replay server with `actors` streaming into it and no learner, run until every actor has
/// taken its `max_env_steps`: the cluster (fire the trigger, then join it, to stop it) and a
/// client of its replay server.
pub async fn actors_into_replay(
    replay: capture_replay::config::ReplayConfig,
    actors: Vec<capture_actor::ActorConfig>,
) -> (
    capture_cluster::Cluster,
    capture_cluster::shutdown::ShutdownTrigger,
    capture_replay::client::ReplayClient,
) {
    let spec = capture_cluster::ClusterSpec::without_learning(replay, actors);
    let (stop, shutdown) = capture_cluster::shutdown::channel();
    let mut cluster = capture_cluster::Cluster::start(spec, &shutdown)
        .await
        .expect("cluster");
    cluster.actors_finished().await.expect("actor");
    let client = capture_replay::client::ReplayClient::connect(
        capture_replay::client::ClientConfig::new(cluster.replay_address().expect("replay")),
    )
    .await
    .expect("connect");
    (cluster, stop, client)
}

/// Draws `rows` transitions from the replay server behind `client` (uniformly, with
/// replacement) and decodes them with `replay`'s dimensions: the rows an actor streamed, as
/// the learner would see them.
pub async fn sample_transitions(
    client: &mut capture_replay::client::ReplayClient,
    replay: &capture_replay::config::ReplayConfig,
    rows: u32,
) -> capture_replay::batch::Transitions {
    let response = client
        .sample(rows, std::time::Duration::ZERO)
        .await
        .expect("sample");
    capture_replay::batch::Transitions::from_proto(
        response.batch.as_ref().expect("batch"),
        &capture_replay::batch::BatchLimits::with_extras(
            replay.obs_dim,
            replay.act_dim,
            replay.extras_dim,
            rows,
        ),
    )
    .expect("decode")
}
