use halfcar_env::{BatchEnv, Config};
use halfcar_protocol::{StepBuffers, VecEnv};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mut c = Config::default();
    if args[1] == "f32" {
        c.sim.precision = halfcar_env::params::Precision::F32;
    }
    let n: usize = args[2].parse().unwrap();
    let steps: usize = args[3].parse().unwrap();
    let mut env = BatchEnv::new(c, n).unwrap();
    let od = env.spec().obs_dim;
    let mut obs = vec![0f32; n * od];
    let (mut r, mut te, mut tr) = (vec![0f32; n], vec![0u8; n], vec![0u8; n]);
    let act: Vec<f32> = (0..2 * n).map(|k| ((k % 7) as f32 - 3.0) / 3.0).collect();
    env.reset(1, &mut obs).unwrap();
    let t0 = std::time::Instant::now();
    for _ in 0..steps {
        env.step(&act, StepBuffers { obs: &mut obs, rewards: &mut r, terminated: &mut te, truncated: &mut tr })
            .unwrap();
    }
    let dt = t0.elapsed().as_secs_f64();
    println!("{} {n}: {:.2} M car-steps/s", args[1], (n * steps) as f64 / dt / 1e6);
}
