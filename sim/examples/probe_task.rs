use capture_sim::task::{
    CaptureEnv, TaskConfig, scenario,
    scripted::{ScriptedController, ScriptedState},
};
fn main() {
    tracing_subscriber::fmt().with_env_filter("debug").init();
    let names: Vec<String> = std::env::args().skip(1).collect();
    for name in names {
        let spec = scenario::find(&name, &[]).expect("scenario");
        let mut env = CaptureEnv::new(TaskConfig::default()).expect("env");
        let t0 = std::time::Instant::now();
        let obs = env.reset(1, &spec);
        println!(
            "{name} reset {:?} in {:?} start_arm {:?}",
            obs.as_ref().map(|o| o.len()),
            t0.elapsed(),
            env.scenario().map(|s| s.start_arm)
        );
        let ctl = ScriptedController::default();
        let mut st = ScriptedState::default();
        let mut ret = 0.0;
        for k in 0..2000 {
            let a = ctl.act(&env, &mut st);
            let r = env.step(&a).expect("step");
            ret += r.reward;
            if k % 40 == 0 || r.terminated || r.truncated {
                let i = &r.info;
                println!(
                    "t={:.1} stage={:?} d_p={:.3} o_p={:.3} fingers={:?} arm={} palm={} hold={:.2} r={:.3} end={:?} maxqd={:.3}",
                    i.time,
                    i.stage,
                    i.d_p,
                    i.o_p,
                    i.contacts.finger,
                    i.contacts.arm,
                    i.contacts.palm,
                    i.hold_time,
                    r.reward,
                    i.end,
                    i.joint_velocities[..6]
                        .iter()
                        .fold(0.0f64, |m, v| m.max(v.abs()))
                );
            }
            if r.terminated || r.truncated {
                break;
            }
        }
        println!("{name} return {ret:.2}");
    }
}
