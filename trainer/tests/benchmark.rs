//! `halfcar-train benchmark` and `evaluate` end to end: the output files parse and contain every
//! cell of the grid; the evaluate JSON has the simulate keys plus improvement_pct and J_passive.

use std::collections::BTreeSet;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_halfcar-train"))
}

#[test]
fn benchmark_files_parse_and_cover_the_grid() {
    let dir = std::env::temp_dir().join(format!("halfcar-bench-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = bin()
        .args(["benchmark", "--policies", "skyhook,lqr,clipped-lqr", "--roads", "A,C", "--speeds", "10,25"])
        .args(["--seeds", "4", "--quiet", "--set", "sim.duration=2", "--set", "sim.warmup=0.5", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    // results.csv: a header and one row per (policy, road, speed), passive added as reference
    let csv = std::fs::read_to_string(dir.join("results.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(&header[..5], &["policy", "mode", "road", "speed", "seeds"]);
    for k in ["J_mean", "J_lo95", "J_hi95", "body_acc_rms_mean", "front_tyre_load_rms_hi95", "J_vs_passive_pct_mean"] {
        assert!(header.contains(&k), "missing column {k}");
    }
    let mut cells = BTreeSet::new();
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), header.len(), "{line}");
        assert_eq!(f[4], "4");
        for v in &f[5..] {
            let x: f64 = v.parse().unwrap_or_else(|_| panic!("{v:?} in {line}"));
            assert!(!x.is_nan(), "{line}");
        }
        let j = |name: &str| f[header.iter().position(|h| *h == name).unwrap()].parse::<f64>().unwrap();
        assert!(j("J_lo95") <= j("J_mean") && j("J_mean") <= j("J_hi95"), "{line}");
        if f[0] == "passive" {
            assert_eq!(j("J_vs_passive_pct_mean"), 0.0);
        }
        assert!(cells.insert((f[0].to_string(), f[2].to_string(), f[3].to_string())), "duplicate {line}");
    }
    let mut want = BTreeSet::new();
    for p in ["passive", "skyhook", "lqr", "clipped-lqr"] {
        for r in ["A", "C"] {
            for v in ["10", "25"] {
                want.insert((p.to_string(), r.to_string(), v.to_string()));
            }
        }
    }
    assert_eq!(cells, want);

    // results.md: one table per road, every policy and speed, a bold best per column
    let md = std::fs::read_to_string(dir.join("results.md")).unwrap();
    for s in ["## Road class A", "## Road class C", "| 10 m/s |", "| 25 m/s |", "| lqr |", "| clipped-lqr |", "**"] {
        assert!(md.contains(s), "results.md lacks {s:?}:\n{md}");
    }
    let table_rows = md.lines().filter(|l| l.starts_with("| ") && !l.starts_with("| policy")).count();
    assert_eq!(table_rows, 4 * 2);
    assert_eq!(md.matches("**").count() / 2 - 1, 2 * 2, "one bold best per column:\n{md}");

    // plots
    let png = std::fs::read(dir.join("j_vs_speed.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let svg = std::fs::read_to_string(dir.join("j_vs_speed.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("Road class C") && svg.contains("clipped-lqr"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn evaluate_json_has_simulate_keys_and_improvements() {
    let out = bin()
        .args(["evaluate", "--policy", "lqr", "--cars", "8", "--seed", "3", "--json", "--set", "sim.duration=3"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for k in halfcar_env::summary::HEADLINE {
        assert!(v[k].is_number(), "{k} missing: {v}");
        assert!(v["improvement_pct"][k].is_number(), "improvement_pct.{k} missing: {v}");
    }
    for k in ["comfort", "tyre_liftoff_fraction", "peak_force", "front_force_rms", "cars", "J_passive", "policy"] {
        assert!(!v[k].is_null(), "{k} missing: {v}");
    }
    let (j, jp) = (v["J"].as_f64().unwrap(), v["J_passive"].as_f64().unwrap());
    let pct = v["improvement_pct"]["J"].as_f64().unwrap();
    assert!((pct - 100.0 * (jp - j) / jp).abs() < 1e-9);
    assert!(j < jp, "the LQR beats passive: {j} vs {jp}");
    // the table form, and a clear error for an unknown policy
    let out = bin()
        .args(["evaluate", "--policy", "skyhook@semi_active", "--cars", "4", "--set", "sim.duration=2"])
        .output()
        .unwrap();
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("vs passive"));
    let out = bin().args(["evaluate", "--policy", "sky-hook"]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("sky-hook") && err.contains("skyhook"), "{err}");
}
