//! The reward options of `cost`: `reward = "relative"` (the improvement over a passive twin on the
//! same road) and `reward_scale`, against the plain env step by step, through autoresets and a
//! divergence.

use halfcar_env::{BatchEnv, Config};
use halfcar_protocol::{StepBuffers, VecEnv};

struct Run {
    env: BatchEnv,
    obs: Vec<f32>,
    r: Vec<f32>,
    te: Vec<u8>,
    tr: Vec<u8>,
}

impl Run {
    fn new(c: Config, n: usize, seed: u64) -> Self {
        let mut env = BatchEnv::new(c, n).unwrap();
        let mut obs = vec![0.0; n * env.spec().obs_dim];
        env.reset(seed, &mut obs).unwrap();
        Self { env, obs, r: vec![0.0; n], te: vec![0; n], tr: vec![0; n] }
    }
    fn step(&mut self, a: &[f32]) {
        let b =
            StepBuffers { obs: &mut self.obs, rewards: &mut self.r, terminated: &mut self.te, truncated: &mut self.tr };
        self.env.step(a, b).unwrap();
    }
}

fn wiggle(s: usize, k: usize) -> f32 {
    (((s * 7 + k * 13) % 17) as f32 / 8.0 - 1.0) * 0.8
}

#[test]
fn relative_reward_is_the_passive_twins_cost_minus_the_cars() {
    let mut c = Config::default();
    c.sim.duration = 0.05;
    c.sim.warmup = 0.0;
    c.sim.substeps = 5;
    let n = 70; // two tiles, the second partly padding
    let mut rel_c = c.clone();
    rel_c.cost.reward = halfcar_env::params::RewardKind::Relative;
    let mut passive_c = c.clone();
    passive_c.control.mode = halfcar_env::params::ControlMode::Passive;
    let (mut rel, mut abs, mut pas) = (Run::new(rel_c, n, 7), Run::new(c, n, 7), Run::new(passive_c, n, 7));
    assert_eq!(rel.obs, abs.obs, "observations are the car's, not the twin's");
    let zeros = vec![0.0f32; 2 * n];
    let (mut gain, mut loss) = (false, false);
    for s in 0..45 {
        // 10 control steps per episode: four autoresets
        let a: Vec<f32> = (0..2 * n).map(|k| wiggle(s, k)).collect();
        rel.step(&a);
        abs.step(&a);
        pas.step(&zeros);
        assert_eq!(rel.obs, abs.obs);
        assert_eq!((&rel.te, &rel.tr), (&abs.te, &abs.tr));
        for i in 0..n {
            assert_eq!(rel.r[i], abs.r[i] - pas.r[i], "step {s} car {i}");
        }
        gain |= rel.r.iter().any(|&r| r > 0.0);
        loss |= rel.r.iter().any(|&r| r < 0.0);
    }
    assert!(gain && loss, "the wiggling cars are sometimes better, sometimes worse than passive");
}

#[test]
fn a_twin_restarts_with_its_car_after_a_divergence() {
    // car 0 pumps a 1 MN actuator until it diverges; then every car drives passively (a = 0), so
    // each car equals its twin and the relative reward is exactly 0 — also for car 0, whose twin
    // had to restart with it on the same new road
    let mut c = Config::default();
    c.control.max_force = 1e6;
    c.cost.reward = halfcar_env::params::RewardKind::Relative;
    let mut run = Run::new(c, 3, 0);
    let mut diverged = None;
    for k in 0..3000 {
        let f = if (k / 300) % 2 == 0 { 1.0 } else { -1.0 };
        run.step(&[f, f, 0.0, 0.0, 0.0, 0.0]);
        if run.te[0] == 1 {
            diverged = Some(k);
            break;
        }
        assert_eq!(&run.r[1..], &[0.0, 0.0], "passive cars equal their twins");
    }
    assert!(diverged.is_some(), "the car must diverge");
    assert!(run.r[0] < -1e4, "the divergence penalty stays in the relative reward: {}", run.r[0]);
    for _ in 0..200 {
        run.step(&[0.0; 6]);
        assert_eq!(run.r, vec![0.0; 3]);
        assert_eq!(run.te, vec![0; 3]);
    }
}

#[test]
fn reward_scale_multiplies_every_reward() {
    let mut c = Config::default();
    c.sim.duration = 0.02;
    c.sim.warmup = 0.0;
    let mut scaled_c = c.clone();
    scaled_c.cost.reward_scale = 0.1;
    let (mut a, mut b) = (Run::new(c, 5, 3), Run::new(scaled_c, 5, 3));
    for s in 0..30 {
        let act: Vec<f32> = (0..10).map(|k| wiggle(s, k)).collect();
        a.step(&act);
        b.step(&act);
        for i in 0..5 {
            assert_eq!(b.r[i], (a.r[i] as f64 * 0.1) as f32);
        }
    }
}

#[test]
fn bad_reward_options_name_the_key() {
    let e = Config::from_toml_str("[cost]\nreward = \"delta\"").unwrap_err().to_string();
    assert!(e.contains("reward") && e.contains("relative"), "{e}");
    let e = Config::from_toml_str("[cost]\nreward_scale = 0.0").unwrap_err().to_string();
    assert!(e.contains("cost.reward_scale") && e.contains("> 0"), "{e}");
}
