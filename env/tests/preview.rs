//! Road preview (issue 9): the look-ahead generator and the `preview` / `preview_state`
//! observations line up in time with the road the wheels actually meet, to the sample.

use halfcar_env::params::{ObservationPreset, Precision, RearRoad};
use halfcar_env::{BatchEnv, Config};
use halfcar_protocol::{StepBuffers, VecEnv};

/// Per step: the observation rows, `(q_f, q_r)` of every car, and which episode each car is in.
struct Run {
    obs: Vec<Vec<f32>>,
    road: Vec<Vec<(f64, f64)>>,
    episode: Vec<Vec<u32>>,
    od: usize,
}

fn config(observation: ObservationPreset, preview: f64) -> Config {
    let mut c = Config::default();
    c.road.rear = RearRoad::Delayed;
    c.road.preview = preview;
    c.road.preview_samples = 10;
    c.observation = observation;
    // short episodes, so that the autoreset path (a fresh history) is crossed several times
    c.sim.duration = 1.3;
    c.sim.warmup = 0.1;
    c
}

fn run(c: Config, cars: usize, steps: usize) -> Run {
    let mut env = BatchEnv::new(c, cars).unwrap();
    let od = env.spec().obs_dim;
    let mut obs = vec![0f32; cars * od];
    env.reset(77, &mut obs).unwrap();
    let (mut r, mut te, mut tr) = (vec![0f32; cars], vec![0u8; cars], vec![0u8; cars]);
    let state = |env: &BatchEnv| (0..cars).map(|i| (env.state(i)[10], env.state(i)[11])).collect::<Vec<_>>();
    let mut out = Run { obs: vec![obs.clone()], road: vec![state(&env)], episode: vec![vec![0; cars]], od };
    let mut pending = vec![false; cars];
    for k in 0..steps {
        // a varying action, so that the cars do not all sit still
        let a: Vec<f32> = (0..cars * 2).map(|i| ((k as f32) * 0.01 + i as f32).sin() * 0.5).collect();
        env.step(&a, StepBuffers { obs: &mut obs, rewards: &mut r, terminated: &mut te, truncated: &mut tr }).unwrap();
        let mut ep = out.episode.last().unwrap().clone();
        for i in 0..cars {
            // NEXT_STEP autoreset: the step after a done flag returns the new episode's first obs
            if pending[i] {
                ep[i] += 1;
            }
            pending[i] = te[i] != 0 || tr[i] != 0;
        }
        out.obs.push(obs.clone());
        out.road.push(state(&env));
        out.episode.push(ep);
    }
    out
}

/// A road sample `v` (exact in f64) as the kernel of precision `p` scales it into an observation.
fn scaled(v: f64, scale: f64, p: Precision) -> f32 {
    match p {
        Precision::F64 => (v * (1.0 / scale)) as f32,
        Precision::F32 => v as f32 * (1.0 / scale) as f32,
    }
}

const PRECISIONS: [Precision; 2] = [Precision::F64, Precision::F32];

#[test]
fn the_road_under_the_wheels_does_not_depend_on_the_look_ahead() {
    // the whole simulation, not only the road: every state of every car, bit for bit
    let plain = run(config(ObservationPreset::Full, 0.0), 70, 3000);
    for preview in [0.05, 0.5, 1.0] {
        let ahead = run(config(ObservationPreset::Full, preview), 70, 3000);
        assert!(plain.obs == ahead.obs, "look-ahead {preview} s changed the run");
        assert!(plain.episode == ahead.episode);
    }
}

#[test]
fn preview_channels_are_the_road_the_wheels_meet_later() {
    for p in PRECISIONS {
        preview_channels(p);
    }
}

fn preview_channels(p: Precision) {
    let mut c = config(ObservationPreset::Preview, 0.5);
    c.sim.precision = p;
    let env = BatchEnv::new(c.clone(), 1).unwrap();
    let spec = env.spec().clone();
    assert_eq!(spec.obs_dim, 9 + 20);
    assert_eq!(spec.obs_names[9], "road_ahead_0");
    assert_eq!(spec.obs_names[19], "road_rear_0");
    let scale = spec.obs_scales[9];
    assert!((scale / c.road.variance().sqrt() - 1.0).abs() < 1e-9, "road channels scale by the road RMS");
    let cars = 5;
    let r = run(c, cars, 3000);
    let od = r.od;
    let (lead, delay) = (500usize, 140usize); // 0.5 s and L/V = 2.8 / 20 s at 1 ms
    let (ahead_step, rear_step) = (lead / 10, delay / 10);
    let mut checked = [0usize; 3];
    for k in 0..r.obs.len() {
        for i in 0..cars {
            let row = &r.obs[k][i * od..(i + 1) * od];
            let (qf, qr) = r.road[k][i];
            // the rear wheel's road is the front's 0.14 s earlier, to the sample
            if k >= delay && r.episode[k - delay][i] == r.episode[k][i] {
                assert_eq!(qr, r.road[k - delay][i].0, "step {k} car {i}");
                checked[0] += 1;
            }
            assert_eq!(row[9], scaled(qf, scale, p), "road_ahead_0 is q_f");
            assert_eq!(row[19], scaled(qr, scale, p), "road_rear_0 is q_r");
            for j in 0..10 {
                // what the front wheel meets j·50 steps later
                let later = k + j * ahead_step;
                if later < r.obs.len() && r.episode[later][i] == r.episode[k][i] {
                    assert_eq!(row[9 + j], scaled(r.road[later][i].0, scale, p), "road_ahead_{j} step {k}");
                    checked[1] += 1;
                }
                // what the rear wheel meets j·14 steps later
                let later = k + j * rear_step;
                if later < r.obs.len() && r.episode[later][i] == r.episode[k][i] {
                    assert_eq!(row[19 + j], scaled(r.road[later][i].1, scale, p), "road_rear_{j} step {k}");
                    checked[2] += 1;
                }
            }
        }
    }
    // the checks ran across episodes (three autoresets per car) and most pairs were in one
    assert!(r.episode.last().unwrap().iter().all(|&e| e >= 2), "{:?}", r.episode.last());
    assert!(checked.iter().all(|&n| n > 10_000), "{checked:?}");
}

#[test]
fn preview_state_holds_every_sample_from_the_horizon_to_the_rear_wheel() {
    for p in PRECISIONS {
        preview_state(p);
    }
}

fn preview_state(p: Precision) {
    let mut c = config(ObservationPreset::PreviewState, 0.1);
    c.sim.precision = p;
    let r = run(c.clone(), 3, 2000);
    let env = BatchEnv::new(c, 1).unwrap();
    let spec = env.spec();
    let (lead, delay) = (100usize, 140usize);
    assert_eq!(spec.obs_dim, 10 + lead + delay + 2);
    assert_eq!(spec.obs_names[10], "road_0");
    let scale = spec.obs_scales[10];
    let od = r.od;
    let mut checked = 0;
    for k in 0..r.obs.len() {
        for i in 0..3 {
            let row = &r.obs[k][i * od..(i + 1) * od];
            for j in 0..lead + delay + 1 {
                // road_j is j steps behind the horizon: under the front wheel after lead − j
                // steps (j ≤ lead) or passed by it j − lead steps ago
                let t = k as i64 + lead as i64 - j as i64;
                if t >= 0 && (t as usize) < r.obs.len() && r.episode[t as usize][i] == r.episode[k][i] {
                    assert_eq!(row[10 + j], scaled(r.road[t as usize][i].0, scale, p), "road_{j} step {k}");
                    checked += 1;
                }
            }
        }
    }
    assert!(checked > 500_000, "{checked}");
}

#[test]
fn preview_needs_a_delayed_road_and_a_bounded_history() {
    let err = |over: &[&str]| {
        Config::from_toml_with_overrides("", &over.iter().map(|s| s.to_string()).collect::<Vec<_>>())
            .unwrap_err()
            .to_string()
    };
    let e = err(&["road.preview=0.2"]);
    assert!(e.contains("road.preview") && e.contains("delayed"), "{e}");
    for preset in ["preview", "preview_state", "full_preview"] {
        let e = err(&[&format!("observation={preset}")]);
        assert!(e.contains("observation") && e.contains("delayed"), "{preset}: {e}");
    }
    let e = err(&["road.rear=delayed", "road.preview=1.5"]);
    assert!(e.contains("road.preview = 1.5") && e.contains("<= 1 s"), "{e}");
    let e = err(&["road.rear=delayed", "road.preview_samples=0"]);
    assert!(e.contains("road.preview_samples") && e.contains("[1, 64]"), "{e}");
    let e = err(&["road.rear=delayed", "road.preview=1", "sim.dt=2e-5", "sim.warmup=0"]);
    assert!(e.contains("road.preview") && e.contains("steps"), "{e}");
}

#[test]
fn quadratic_spacing_puts_the_look_ahead_samples_at_i_squared() {
    for p in PRECISIONS {
        quadratic_spacing(p);
    }
}

fn quadratic_spacing(p: Precision) {
    let mut c = config(ObservationPreset::Preview, 0.5);
    c.sim.precision = p;
    c.road.preview_samples = 5;
    c.road.preview_spacing = halfcar_env::params::PreviewSpacing::Quadratic;
    let scale = BatchEnv::new(c.clone(), 1).unwrap().spec().obs_scales[9];
    let r = run(c, 3, 2500);
    let od = r.od;
    // (i/5)² · 500 steps: 0, 20, 80, 180, 320 (whole steps, so no interpolation)
    let ahead = [0usize, 20, 80, 180, 320];
    let mut checked = 0;
    for k in 0..r.obs.len() {
        for i in 0..3 {
            let row = &r.obs[k][i * od..(i + 1) * od];
            for (j, &s) in ahead.iter().enumerate() {
                let later = k + s;
                if later < r.obs.len() && r.episode[later][i] == r.episode[k][i] {
                    assert_eq!(row[9 + j], scaled(r.road[later][i].0, scale, p), "road_ahead_{j} step {k}");
                    checked += 1;
                }
            }
            // the wheelbase samples do not move: road_rear_0 is still q_r
            assert_eq!(row[9 + 5], scaled(r.road[k][i].1, scale, p));
        }
    }
    assert!(checked > 20_000, "{checked}");
    // the default is not written to the config JSON, quadratic is
    let mut c = Config::default();
    assert!(!c.to_json().contains("preview_spacing"));
    c.road.preview_spacing = halfcar_env::params::PreviewSpacing::Quadratic;
    assert!(c.to_json().contains("\"preview_spacing\":\"quadratic\""));
    let e = Config::load(None, &["road.preview_spacing=cubic".into()]).unwrap_err().to_string();
    assert!(e.contains("preview_spacing") || e.contains("uniform"), "{e}");
}

#[test]
fn full_preview_is_the_mechanical_states_and_the_preview_road_channels() {
    // same seed and actions: the physics does not depend on the observation, so the channels of
    // the three presets come from one simulation and must agree bit for bit
    let (cars, steps) = (9, 1500);
    let full = run(config(ObservationPreset::Full, 0.3), cars, steps);
    let preview = run(config(ObservationPreset::Preview, 0.3), cars, steps);
    let both = run(config(ObservationPreset::FullPreview, 0.3), cars, steps);
    let env = BatchEnv::new(config(ObservationPreset::FullPreview, 0.3), 1).unwrap();
    let spec = env.spec();
    assert_eq!(spec.obs_dim, 10 + 20);
    assert_eq!(&spec.obs_names[..2], ["z_p", "z_b"]);
    assert_eq!(spec.obs_names[10], "road_ahead_0");
    assert_eq!(spec.obs_names[29], "road_rear_9");
    let full_spec = BatchEnv::new(config(ObservationPreset::Full, 0.3), 1).unwrap().spec().clone();
    assert_eq!(spec.obs_scales[..10], full_spec.obs_scales[..10]);
    for k in 0..=steps {
        for i in 0..cars {
            let row = &both.obs[k][i * 30..(i + 1) * 30];
            assert_eq!(row[..10], full.obs[k][i * 12..i * 12 + 10], "states, step {k} car {i}");
            assert_eq!(row[10..], preview.obs[k][i * 29 + 9..(i + 1) * 29], "road, step {k} car {i}");
        }
    }
    assert!(both.episode.last().unwrap().iter().all(|&e| e >= 1), "the run crossed an autoreset");
}
