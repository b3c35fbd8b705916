//! The preview LQR in simulation (issue 9): the batched env with `preview_state` observations
//! driven by the discrete preview LQR reproduces the exact closed-loop J̄ of its design. This pins
//! the alignment of the observation with the design's shift register: one step of offset changes
//! J̄ by more than the tolerance (checked below).

use halfcar_env::params::{Config, ControlMode, DamperModel, RearRoad};
use halfcar_env::BatchEnv;
use halfcar_protocol::Metrics;
use halfcar_trainer::baselines::{by_name, PreviewLqrPolicy};
use halfcar_trainer::eval::rollout;
use halfcar_trainer::policy::Policy;

const CARS: usize = 256;

fn config(preview: f64) -> Config {
    let mut c = Config::default();
    c.damper.model = DamperModel::Linear;
    c.road.rear = RearRoad::Delayed;
    c.road.preview = preview;
    c.sim.dt = 2e-3;
    c.sim.duration = 30.0;
    c.control.mode = ControlMode::Active;
    c
}

fn j_mean_se(m: &Metrics) -> (f64, f64) {
    let xs: Vec<f64> = (0..m.num_envs).map(|i| m.get(i, "J").unwrap()).collect();
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

fn simulate(c: &Config, policy: &mut dyn Policy) -> Metrics {
    let mut c = c.clone();
    c.observation = policy.requirements().observation.unwrap();
    let mut env = BatchEnv::new(c, CARS).unwrap();
    rollout(&mut env, policy, 5).unwrap().0
}

#[test]
fn preview_lqr_in_the_env_equals_its_exact_figure() {
    // 256 cars x 29 s measured: the standard error of J̄ comes out at ~0.3 %; assert 2 % and that
    // it is at least 4 standard errors. The exact figure assumes a linear plant and no clipping;
    // the forces' RMS is ~300 N against F_max = 1500 N, so clipping is a > 5 sigma event.
    for (preview, exact_issue) in [(0.0, 0.561), (0.1, 0.387)] {
        let c = config(preview);
        let mut p = PreviewLqrPolicy::new(&c).unwrap();
        let exact = p.design.statistics().unwrap().j;
        assert!((exact - exact_issue).abs() < 1e-3, "{exact}");
        let (j, se) = j_mean_se(&simulate(&c, &mut p));
        eprintln!("look-ahead {preview} s: simulated J̄ {j:.4} ± {se:.4}, exact {exact:.4}");
        assert!(4.0 * se < 0.02 * exact, "standard error {se} too large for the tolerance");
        assert!((j / exact - 1.0).abs() < 0.02, "look-ahead {preview}: simulated {j} vs exact {exact}");
    }
}

#[test]
fn a_register_one_step_off_is_visibly_worse() {
    // The counterfactual that makes the test above meaningful: the same gain applied to the
    // register shifted by one sample (every road tap read one step late) costs > 2 % more.
    let c = config(0.1);
    let p = PreviewLqrPolicy::new(&c).unwrap();
    let k = &p.design.dare.k;
    let mut late = k.clone();
    for i in 0..2 {
        for j in 10..k.ncols() {
            late[(i, j)] = if j + 1 < k.ncols() { k[(i, j + 1)] } else { 0.0 };
        }
    }
    let good = p.design.statistics().unwrap().j;
    let bad = p.design.plant.evaluate(&late, &p.design.mult).unwrap().j;
    eprintln!("exact J̄ {good:.4}, one step late {bad:.4}");
    assert!(bad > good * 1.02, "{bad} vs {good}");
}

#[test]
fn preview_lqr_beats_the_lqr_on_the_same_road_and_says_what_it_needs() {
    let c = config(0.1);
    let (mut prev, pc) = by_name("preview-lqr", &c).unwrap();
    let (mut lqr, lc) = by_name("lqr", &c).unwrap();
    let (jp, _) = j_mean_se(&simulate(&pc, prev.as_mut()));
    let (jl, _) = j_mean_se(&simulate(&lc, lqr.as_mut()));
    assert!(jp < 0.6 * jl, "preview {jp} vs lqr {jl}");
    // design weights change the trade-off but not the measure
    let (mut w, wc) = by_name("preview-lqr:body=1:pitch=0.05:passenger=0.05:travel=0.05:tyre=0.05", &c).unwrap();
    let m = simulate(&wc, w.as_mut());
    let body = |m: &Metrics| m.mean("body_acc_rms", None).unwrap();
    assert!(body(&m) < body(&simulate(&pc, prev.as_mut())), "a body-weighted design has less body acceleration");
    let err = |c: &Config| by_name("preview-lqr", c).err().unwrap().to_string();
    let mut ind = c.clone();
    ind.road.rear = RearRoad::Independent;
    ind.road.preview = 0.0;
    assert!(err(&ind).contains("road.rear"), "{}", err(&ind));
    let mut sub = c.clone();
    sub.sim.substeps = 2;
    assert!(err(&sub).contains("sim.substeps"), "{}", err(&sub));
    assert!(by_name("skyhook:body=1", &c).err().unwrap().to_string().contains("design weight"));
}

#[test]
fn tune_preview_writes_its_files_and_the_spec_it_prints_evaluates() {
    // a short search (exact, no noise), then the check by simulation; the JSON's simulated
    // improvements must be what `evaluate` gives for the same spec on the same held-out roads
    let dir = std::env::temp_dir().join(format!("halfcar-tune-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let set = ["road.rear=delayed", "road.preview=0.05", "sim.dt=0.002", "damper.model=linear", "sim.duration=3"];
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_halfcar-train"));
    cmd.args(["tune-preview", "--generations", "2", "--population", "6", "--cars", "8", "--quiet", "--out"]).arg(&dir);
    for s in set {
        cmd.args(["--set", s]);
    }
    let out = cmd.output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let csv = std::fs::read_to_string(dir.join("search.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    assert!(csv.starts_with("generation,best_margin,mean_margin,body,pitch,passenger,front_travel"));
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("tune.json")).unwrap()).unwrap();
    let spec = j["policy"].as_str().unwrap().to_string();
    assert!(spec.starts_with("preview-lqr:body="), "{spec}");
    let md = std::fs::read_to_string(dir.join("table1.md")).unwrap();
    assert!(md.contains("| front_tyre_load_rms | 25.8 |") && md.contains("**margin**"), "{md}");
    let mut c = Config::from_toml_with_overrides("", &set.map(String::from)).unwrap();
    c.control.mode = ControlMode::Active;
    let seed = j["heldout_seed"].as_u64().unwrap();
    let e = halfcar_trainer::eval::evaluate("local", &c, &spec, 8, seed).unwrap();
    let keys = [
        "body_acc_rms",
        "pitch_acc_rms",
        "passenger_acc_rms",
        "front_travel_rms",
        "front_tyre_load_rms",
        "rear_tyre_load_rms",
    ];
    for (i, k) in keys.iter().enumerate() {
        let want = e.improvement_pct[*k];
        let got = j["simulated_improvement_pct"][i].as_f64().unwrap();
        assert!((got - want).abs() < 1e-9, "{k}: {got} vs evaluate {want}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
