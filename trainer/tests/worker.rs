//! `halfcar-train worker` (issue 24): a worker process answers "evaluate these individuals" with
//! the J̄ the in-process trainer computes, to the bit, for a whole generation or any chunk of
//! it; errors name the field; a killed worker is reported, not waited for.

use halfcar_env::Config;
use halfcar_protocol::rpc::RpcClient;
use halfcar_protocol::EnvError;
use halfcar_trainer::eval::{evaluate_genes, LocalEvaluator};
use halfcar_trainer::policy::Requirements;
use halfcar_trainer::train::{Arch, Preset};
use halfcar_trainer::worker::Worker;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

fn small() -> (Preset, Config) {
    let mut p = Preset::neuro_ga();
    p.roads = 3;
    p.train_duration = 0.8;
    p.train_warmup = 0.2;
    let cfg = p.train_config(&Config::default());
    (p, cfg)
}

fn genes(n: usize, g: usize) -> Vec<Vec<f64>> {
    let mut rng = halfcar_trainer::ga::Rng::new(5);
    (0..n).map(|_| (0..g).map(|_| 0.3 * rng.normal()).collect()).collect()
}

fn request(json: serde_json::Value, values: &[f64]) -> Vec<u8> {
    let mut b = json.to_string().into_bytes();
    b.push(b'\n');
    for v in values {
        b.extend_from_slice(&v.to_le_bytes());
    }
    b
}

fn parse(answer: &[u8]) -> (serde_json::Value, Vec<f64>) {
    let nl = answer.iter().position(|&b| b == b'\n').expect("a JSON line");
    let json = serde_json::from_slice(&answer[..nl]).unwrap();
    let vals = answer[nl + 1..].chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect();
    (json, vals)
}

fn in_process(p: &Preset, cfg: &Config, g: &[Vec<f64>], seed: u64) -> Vec<f64> {
    let mut ev = LocalEvaluator::new(cfg, p.roads).unwrap();
    let req = Requirements { observation: Some(cfg.observation), mode: Some(cfg.control.mode) };
    evaluate_genes(&mut ev, &p.arch, g, req, "x", seed).unwrap().iter().map(|e| e.j).collect()
}

fn evaluate_request(p: &Preset, cfg: &Config, g: &[Vec<f64>], seed: u64) -> Vec<u8> {
    let cfg_json: serde_json::Value = serde_json::from_str(&cfg.to_json()).unwrap();
    let flat: Vec<f64> = g.iter().flatten().copied().collect();
    request(
        serde_json::json!({"op": "evaluate", "config": cfg_json, "arch": "joint:16", "roads": p.roads,
                           "seed": seed, "individuals": g.len()}),
        &flat,
    )
}

#[test]
fn the_worker_answers_what_the_in_process_evaluator_computes() {
    let (p, cfg) = small();
    assert_eq!(p.arch, Arch::Joint { hidden: vec![16] });
    let g = genes(7, p.arch.genes(9));
    let want = in_process(&p, &cfg, &g, 99);
    let mut w = Worker::new();
    let (json, js) = parse(&w.handle(&evaluate_request(&p, &cfg, &g, 99)));
    assert_eq!(json["ok"], true, "{json}");
    assert_eq!(js, want);
    // a chunk of the generation (what one of several actors gets): the same individuals' J̄
    let (_, part) = parse(&w.handle(&evaluate_request(&p, &cfg, &g[2..6], 99)));
    assert_eq!(part, want[2..6]);
    // errors name what is wrong
    let (json, _) = parse(&w.handle(b"{\"op\":\"evaluate\"}\n"));
    assert_eq!(json["ok"], false);
    assert!(json["error"].as_str().unwrap().contains("config"), "{json}");
    let mut bad = evaluate_request(&p, &cfg, &g, 99);
    bad.truncate(bad.len() - 8);
    let (json, _) = parse(&w.handle(&bad));
    assert!(json["error"].as_str().unwrap().contains("expected"), "{json}");
}

fn spawn(name: &str) -> Child {
    let mut child = Command::new(env!("CARGO_BIN_EXE_halfcar-train"))
        .args(["worker", "--name", name, "--threads", "2"])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.as_mut().unwrap()).read_line(&mut line).unwrap();
    assert!(line.starts_with(&format!("ready {name}")), "{line:?}");
    child
}

#[test]
fn a_worker_process_gives_the_same_numbers_and_a_killed_one_is_reported() {
    let name = format!("test-worker-{}", std::process::id());
    let mut child = spawn(&name);
    let (p, cfg) = small();
    let g = genes(5, p.arch.genes(9));
    let client = RpcClient::connect(&name, Duration::from_secs(10)).unwrap();
    let pid = child.id();
    let alive = &mut || std::path::Path::new(&format!("/proc/{pid}")).exists();
    let (json, js) = parse(&client.call(&evaluate_request(&p, &cfg, &g, 7), Duration::from_secs(60), alive).unwrap());
    assert_eq!(json["ok"], true, "{json}");
    assert_eq!(js, in_process(&p, &cfg, &g, 7));
    let (json, _) = parse(&client.call(b"{\"op\":\"ping\"}\n", Duration::from_secs(10), alive).unwrap());
    assert_eq!(json["threads"], 2);
    // a worker killed mid-request: the client says so instead of waiting for its deadline
    let mut long = p.clone();
    long.train_duration = 600.0;
    let lcfg = long.train_config(&Config::default());
    let req = evaluate_request(&long, &lcfg, &genes(64, p.arch.genes(9)), 7);
    let killer = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(300));
        child.kill().unwrap();
        child.wait().unwrap();
    });
    let mut alive = || std::path::Path::new(&format!("/proc/{pid}")).exists();
    let err = client.call(&req, Duration::from_secs(120), &mut alive).unwrap_err();
    killer.join().unwrap();
    assert!(matches!(err, EnvError::PeerGone(_)), "{err}");
}

fn scenario_job(p: &Preset, base: &Config, scenarios: &str) -> serde_json::Value {
    serde_json::json!({"config": serde_json::from_str::<serde_json::Value>(&base.to_json()).unwrap(),
                       "scenarios": scenarios, "preset": serde_json::to_value(p).unwrap()})
}

#[test]
fn scenario_training_chunks_give_the_in_process_scores() {
    use halfcar_trainer::scenario::{train, Library};
    let mut p = Preset::neuro_ga();
    p.roads = 2;
    p.train_duration = 0.6;
    p.train_warmup = 0.1;
    let base = Config::default();
    let mut sc = Library::builtin().select(&["iso-c-20".into(), "bump".into()]).unwrap();
    sc[0].weight = 2.0;
    let toml = train::to_toml(&sc);
    let od = halfcar_env::batch::observation_channels(&p.train_config(&base)).0.len();
    let g = genes(5, p.arch.genes(od));
    let mut ev = train::evaluator(&p, &base, &toml).unwrap();
    let req = p.requirements(&base);
    let want: Vec<f64> = evaluate_genes(&mut ev, &p.arch, &g, req, "x", 11).unwrap().iter().map(|e| e.j).collect();
    assert!(want.iter().all(|j| j.is_finite() && *j > 0.0), "{want:?}");
    let mut w = Worker::new();
    let ask = |w: &mut Worker, part: &[Vec<f64>]| {
        let mut job = scenario_job(&p, &base, &toml);
        job["op"] = "scenario_evaluate".into();
        job["arch"] = p.arch.spec().into();
        job["seed"] = 11.into();
        job["individuals"] = part.len().into();
        let flat: Vec<f64> = part.iter().flatten().copied().collect();
        let (json, v) = parse(&w.handle(&request(job, &flat)));
        assert_eq!(json["ok"], true, "{json}");
        assert_eq!(v.len(), 7 * part.len());
        assert!(v.chunks(7).all(|e| e[1..].iter().all(|m| m.is_nan())));
        v.chunks(7).map(|e| e[0]).collect::<Vec<f64>>()
    };
    assert_eq!(ask(&mut w, &g), want);
    // chunks as two actors get them: the passive reference is re-run in each, on the same roads,
    // so the ratios and penalties (and the scores) do not depend on the chunk
    let (a, b) = (ask(&mut w, &g[..2]), ask(&mut w, &g[2..]));
    assert_eq!([a, b].concat(), want);
    let mut job = scenario_job(&p, &base, &toml);
    job["op"] = "scenario_spec".into();
    let (json, _) = parse(&w.handle(&request(job, &[])));
    assert_eq!(json["spec"]["obs_dim"], od, "{json}");
    // iso-c-20: 0.6 s at the control period on 2 roads; bump: its own episode on one car
    let steps =
        |s: &halfcar_trainer::scenario::Scenario| train::training_config(&p, s, &base).unwrap().sim.episode_steps();
    assert_eq!(json["car_steps"], steps(&sc[0]) * 2 + steps(&sc[1]));
}

#[test]
fn a_scenario_grid_spread_over_requests_writes_the_in_process_files() {
    use halfcar_trainer::scenario::grid::{run_grid, write_outputs, ScenarioGrid};
    use halfcar_trainer::scenario::Library;
    let base = Config::default();
    let items = vec!["bump".to_string(), "iso-c-20".to_string()];
    let grid = ScenarioGrid {
        policies: vec!["skyhook".into()],
        scenarios: Library::builtin().select(&items).unwrap(),
        seeds: 3,
        seed: 4,
        config: base.clone(),
    };
    let tmp = std::env::temp_dir().join(format!("halfcar-worker-scn-{}", std::process::id()));
    let (a, b) = (tmp.join("a"), tmp.join("b"));
    let results = run_grid(&grid, None).unwrap();
    let written = write_outputs(&results, &a).unwrap();
    let head = serde_json::json!({"config": serde_json::from_str::<serde_json::Value>(&base.to_json()).unwrap(),
        "policies": ["skyhook"], "scenarios": items, "seeds": 3, "seed": 4});
    let with = |op: &str, extra: serde_json::Value| {
        let mut j = head.clone();
        j["op"] = op.into();
        for (k, v) in extra.as_object().unwrap() {
            j[k] = v.clone();
        }
        j
    };
    let mut w = Worker::new();
    let (plan, _) = parse(&w.handle(&request(with("scenario_plan", serde_json::json!({})), &[])));
    assert_eq!(plan["ok"], true, "{plan}");
    let tasks = plan["tasks"].as_array().unwrap();
    let order: Vec<(String, String)> =
        tasks.iter().map(|t| (t["policy"].as_str().unwrap().into(), t["scenario"].as_str().unwrap().into())).collect();
    assert_eq!(order, results.runs.iter().map(|r| (r.policy.clone(), r.scenario.clone())).collect::<Vec<_>>());
    assert_eq!(plan["car_steps"], results.car_steps);
    // run the tasks in reverse (as a scheduler may), then write them in plan order
    let mut answers = vec![];
    for t in tasks.iter().rev() {
        let extra = serde_json::json!({"policy": t["policy"], "scenario": t["scenario"]});
        let (json, v) = parse(&w.handle(&request(with("scenario_run", extra), &[])));
        assert_eq!(json["ok"], true, "{json}");
        answers.push((json, v));
    }
    answers.reverse();
    let runs: Vec<serde_json::Value> = tasks
        .iter()
        .zip(&answers)
        .map(|(t, (j, _))| {
            serde_json::json!({"policy": t["policy"], "scenario": t["scenario"], "description": j["description"],
                "mode": j["mode"], "names": j["names"], "settling": j["settling"], "car_steps": j["car_steps"]})
        })
        .collect();
    let values: Vec<f64> = answers.iter().flat_map(|(_, v)| v.iter().copied()).collect();
    let extra = serde_json::json!({"runs": runs, "wall_seconds": 1.0, "threads": 2, "out": b.display().to_string()});
    let (json, _) = parse(&w.handle(&request(with("scenario_write", extra), &values)));
    assert_eq!(json["ok"], true, "{json}");
    assert_eq!(json["suite"], written.suite.lines());
    for f in ["results.csv", "suite.csv", "suite.json", "improvement.svg"] {
        assert_eq!(std::fs::read(a.join(f)).unwrap(), std::fs::read(b.join(f)).unwrap(), "{f}");
    }
    // the checks of run_grid, before any simulation, naming the scenario and the policy
    let mut bad = with("scenario_plan", serde_json::json!({}));
    bad["policies"] = serde_json::json!(["skyhook", "no-such-policy"]);
    let (json, _) = parse(&w.handle(&request(bad, &[])));
    let e = json["error"].as_str().unwrap();
    assert!(e.contains("scenario \"bump\"") && e.contains("no-such-policy"), "{e}");
    let mut bad = with("scenario_plan", serde_json::json!({}));
    bad["scenarios"] = serde_json::json!(["no-such-scenario"]);
    let (json, _) = parse(&w.handle(&request(bad, &[])));
    assert!(json["error"].as_str().unwrap().contains("unknown scenario \"no-such-scenario\""), "{json}");
    std::fs::remove_dir_all(&tmp).unwrap();
}
