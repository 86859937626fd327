use capture_sim::task::{scenario::{self, AttitudeSpec}, CaptureEnv, TaskConfig};
use capture_sim::TargetKind;
fn main() {
    tracing_subscriber::fmt().with_env_filter("info").init();
    let base = scenario::find("fig11", &[]).expect("fig11");
    for kind in TargetKind::ALL {
    for s in [[1.0,1.0,1.0],[-1.0,1.0,-1.0],[1.0,-1.0,1.0],[-1.0,-1.0,-1.0],[1.0,1.0,-1.0],[-1.0,1.0,1.0],[1.0,-1.0,-1.0],[-1.0,-1.0,1.0]] {
        let mut spec = base.clone();
        spec.targets = vec![kind];
        spec.attitude = AttitudeSpec::Fixed([0.79*s[0], 0.79*s[1], 0.57*s[2]]);
        let mut env = CaptureEnv::new(TaskConfig::default()).expect("env");
        println!("{kind} {:?} -> {}", spec.attitude, env.reset(1, &spec).is_ok());
    }
    }
}
