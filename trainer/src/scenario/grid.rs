//! `benchmark --scenarios`: policies × scenarios × seeds, and the files a person reads
//! (`results.csv`, `results.md` with the at-a-glance table, `improvement.png` / `.svg`).
//!
//! Every (policy, scenario) cell is one in-process [`BatchEnv`] run
//! ([`super::run`]) reset with the same seed, so car `s` of every policy meets road stream
//! `seed + s` (common random numbers; a deterministic scenario is one car, the same road for
//! all). The cells run in parallel on rayon's threads. The passive car is always part of the
//! grid: it is the reference of every improvement.
//!
//! ## Statistics
//! A metric over the cars: RMS values pooled (root of the mean square), the others the mean
//! ([`super::aggregate`]). The improvement over passive of the headline metric is
//! [`super::improvement_pct`] of the aggregates, with the paired standard error over the seeds:
//! the standard deviation over cars of the per-car differences (of the squares, linearised, for
//! an RMS), divided by √n and scaled like the improvement. A deterministic scenario has one car:
//! its improvement is exact (no standard error).

use super::suite::{Suite, SuiteReport};
use super::{aggregate, improvement_pct, metric_names, run, Scenario, ScenarioRun};
use crate::baselines::by_name;
use crate::bench::{csv_field, mode_name};
use anyhow::Result;
use halfcar_env::params::{Config, ControlMode};
use halfcar_env::BatchEnv;
use indicatif::ProgressBar;
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

/// The grid to run.
#[derive(Clone, Debug)]
pub struct ScenarioGrid {
    /// Policy specs ([`by_name`]).
    pub policies: Vec<String>,
    /// Scenarios.
    pub scenarios: Vec<Scenario>,
    /// Cars (roads) per random scenario.
    pub seeds: usize,
    /// Reset seed (car `s` on stream `seed + s`).
    pub seed: u64,
    /// The car and controller settings every scenario runs with.
    pub config: Config,
}

impl ScenarioGrid {
    /// The policies run: `policies` with `passive` first if it is not listed.
    pub fn policies_run(&self) -> Vec<String> {
        let mut p: Vec<String> = self.policies.iter().map(|s| s.trim().to_string()).filter(|s| !s.is_empty()).collect();
        if !p.iter().any(|s| s == "passive") {
            p.insert(0, "passive".into());
        }
        p
    }

    /// Car-steps the grid runs.
    pub fn car_steps(&self) -> Result<u64> {
        let mut n = 0;
        for s in &self.scenarios {
            let c = s.config(&self.config)?;
            n += c.sim.episode_steps() * s.cars(self.seeds) as u64;
        }
        Ok(n * self.policies_run().len() as u64)
    }
}

/// What a grid run produced.
#[derive(Clone, Debug)]
pub struct ScenarioResults {
    /// The grid.
    pub grid: ScenarioGrid,
    /// One run per (policy, scenario), policies in [`ScenarioGrid::policies_run`] order, then
    /// scenarios.
    pub runs: Vec<ScenarioRun>,
    /// Wall time, s.
    pub wall_seconds: f64,
    /// Car-steps simulated.
    pub car_steps: u64,
    /// Rayon threads.
    pub threads: usize,
}

/// The (policy, scenario) runs of a grid in [`ScenarioResults::runs`] order, every pair checked
/// before any simulation (an empty grid, an unknown policy, a preview policy on a road without
/// look-ahead: errors name the scenario and the policy). [`run_grid`] runs them on rayon; the
/// Python package's Ray driver (`halfcar_gym.benchmark_ray --scenarios`) gets them from a worker
/// (`scenario_plan`) and spreads them over its actors.
pub fn tasks(grid: &ScenarioGrid) -> Result<Vec<(String, Scenario)>> {
    if grid.seeds == 0 || grid.scenarios.is_empty() {
        anyhow::bail!("the grid is empty: give at least one scenario and one seed");
    }
    let mut tasks = Vec::new();
    for p in &grid.policies_run() {
        for s in &grid.scenarios {
            let cfg = s.config(&grid.config)?;
            let (_, pc) = by_name(p, &cfg).map_err(|e| anyhow::anyhow!("scenario {:?}: policy {p:?}: {e}", s.name))?;
            BatchEnv::new(pc, 1).map_err(|e| anyhow::anyhow!("scenario {:?}: policy {p:?}: {e}", s.name))?;
            tasks.push((p.clone(), s.clone()));
        }
    }
    Ok(tasks)
}

/// Runs the grid; `progress` advances by car-steps. Every (policy, scenario) pair is checked
/// before any simulation (a preview policy on a road without look-ahead, an unknown policy).
pub fn run_grid(grid: &ScenarioGrid, progress: Option<&ProgressBar>) -> Result<ScenarioResults> {
    let tasks = tasks(grid)?;
    let car_steps = grid.car_steps()?;
    if let Some(pb) = progress {
        pb.set_length(car_steps);
    }
    let t0 = Instant::now();
    let runs = tasks
        .par_iter()
        .with_max_len(1)
        .map(|(p, s)| {
            run(p, s, &grid.config, grid.seeds, grid.seed, &mut |k| {
                if let Some(pb) = progress {
                    pb.inc(k)
                }
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(ScenarioResults {
        grid: grid.clone(),
        runs,
        wall_seconds: t0.elapsed().as_secs_f64(),
        car_steps,
        threads: rayon::current_num_threads(),
    })
}

/// One (policy, scenario) of the results.
#[derive(Clone, Debug)]
pub struct ScenarioRow {
    /// Policy spec.
    pub policy: String,
    /// The policy's description.
    pub description: String,
    /// Control mode.
    pub mode: ControlMode,
    /// Scenario name.
    pub scenario: String,
    /// Cars.
    pub cars: usize,
    /// Every metric of [`metric_names`], aggregated over the cars.
    pub values: Vec<(String, f64)>,
    /// The scenario's headline metric.
    pub headline: String,
    /// Its value.
    pub headline_value: f64,
    /// The passive car's on the same roads.
    pub passive_value: f64,
    /// [`improvement_pct`] of the headline (positive = better than passive).
    pub improvement_pct: f64,
    /// Its paired standard error over the seeds (NaN with one car).
    pub improvement_se: f64,
    /// Which of `bump_stop_fraction`, `tyre_liftoff_fraction` the policy raises above passive.
    pub raises: Vec<&'static str>,
}

impl ScenarioRow {
    /// A metric's aggregate by name.
    pub fn get(&self, name: &str) -> f64 {
        self.values.iter().find(|v| v.0 == name).map(|v| v.1).unwrap_or(f64::NAN)
    }
}

/// The per-car improvements (%) whose mean is (to first order) [`improvement_pct`] of `metric`
/// between per-car values `x` (policy) and `y` (passive, same roads): `100 (y − x) / |ȳ|`
/// (opposite sign for a larger-is-better metric), for an RMS of the squares, linearised
/// (`100 (y² − x²) / (2 mean(y²))`). Empty unless both have the same length.
pub fn paired_diffs(metric: &str, x: &[f64], y: &[f64]) -> Vec<f64> {
    let n = x.len();
    if y.len() != n || n == 0 {
        return vec![];
    }
    let sign = if super::higher_is_better(metric) { -1.0 } else { 1.0 };
    if metric.ends_with("_rms") {
        let ms = y.iter().map(|v| v * v).sum::<f64>() / n as f64;
        x.iter().zip(y).map(|(a, b)| sign * 100.0 * (b * b - a * a) / (2.0 * ms)).collect()
    } else {
        let m = (y.iter().sum::<f64>() / n as f64).abs();
        x.iter().zip(y).map(|(a, b)| sign * 100.0 * (b - a) / m).collect()
    }
}

/// The paired standard error of [`improvement_pct`] of `metric` between per-car values `x`
/// (policy) and `y` (passive, same roads): the standard error of the mean of [`paired_diffs`].
pub fn paired_se(metric: &str, x: &[f64], y: &[f64]) -> f64 {
    let n = x.len();
    if n < 2 || y.len() != n {
        return f64::NAN;
    }
    let d = paired_diffs(metric, x, y);
    let mean = d.iter().sum::<f64>() / n as f64;
    let var = d.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (var / n as f64).sqrt()
}

/// The rows of a run, in run order.
pub fn rows(results: &ScenarioResults) -> Vec<ScenarioRow> {
    let names = metric_names();
    let passive = |scenario: &str| {
        results.runs.iter().find(|r| r.policy == "passive" && r.scenario == scenario).expect("passive runs")
    };
    results
        .runs
        .iter()
        .map(|r| {
            let sc = results.grid.scenarios.iter().find(|s| s.name == r.scenario).expect("scenario of the grid");
            let p = passive(&r.scenario);
            let h = sc.headline.clone();
            let (hv, pv) = (r.value(&h), p.value(&h));
            let raises = ["bump_stop_fraction", "tyre_liftoff_fraction"]
                .into_iter()
                .filter(|m| r.value(m) > p.value(m) + 1e-12)
                .collect();
            ScenarioRow {
                policy: r.policy.clone(),
                description: r.description.clone(),
                mode: r.mode,
                scenario: r.scenario.clone(),
                cars: r.metrics.num_envs,
                values: names.iter().map(|n| (n.to_string(), aggregate(n, &r.values(n)))).collect(),
                improvement_pct: improvement_pct(&h, hv, pv),
                improvement_se: paired_se(&h, &r.values(&h), &p.values(&h)),
                headline: h,
                headline_value: hv,
                passive_value: pv,
                raises,
            }
        })
        .collect()
}

/// How a policy is labelled in tables and legends: a policy file by its last two path
/// components (the run folder and the file), a baseline by its spec.
pub fn label(spec: &str) -> String {
    let p = Path::new(spec);
    if spec.contains(std::path::MAIN_SEPARATOR) && p.components().count() > 2 {
        let c: Vec<_> = p.components().rev().take(2).collect();
        format!("{}/{}", c[1].as_os_str().to_string_lossy(), c[0].as_os_str().to_string_lossy())
    } else {
        spec.to_string()
    }
}

/// `results.csv`: `policy`, `scenario`, every metric of [`metric_names`] (aggregated over the
/// seeds), then `headline`, `headline_passive`, `improvement_pct`, `improvement_se`, `mode`,
/// `cars`.
pub fn csv(rows: &[ScenarioRow]) -> String {
    let names = metric_names();
    let mut s = String::from("policy,scenario");
    for n in &names {
        write!(s, ",{n}").unwrap();
    }
    s.push_str(",headline,headline_passive,improvement_pct,improvement_se,mode,cars\n");
    for r in rows {
        write!(s, "{},{}", csv_field(&r.policy), csv_field(&r.scenario)).unwrap();
        for n in &names {
            write!(s, ",{}", r.get(n)).unwrap();
        }
        writeln!(
            s,
            ",{},{},{},{},{},{}",
            r.headline,
            r.passive_value,
            r.improvement_pct,
            r.improvement_se,
            mode_name(r.mode),
            r.cars
        )
        .unwrap();
    }
    s
}

fn fmt_value(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.3}")
    } else {
        format!("{v:.4}")
    }
}

/// `results.md`: the at-a-glance table (the headline improvement of every policy in every
/// scenario, the best in bold, † where it raises bump-stop contact or lift-off time), the wins per
/// policy, and one table per scenario with the metrics it is judged on.
pub fn markdown(results: &ScenarioResults, rows: &[ScenarioRow]) -> String {
    let g = &results.grid;
    let c = &g.config;
    let policies = g.policies_run();
    let mut s = String::from("# Scenario benchmark\n\n");
    writeln!(
        s,
        "{} policies × {} scenarios; random roads on {} seeds (common to every policy), deterministic roads one car. \
         Car: damper `{:?}`, tyre `{:?}`, travel limit {} m, control period {} s, max force {} N. \
         Wall time {:.2} s for {} car-steps ({:.1} M car-steps/s, {} threads).\n",
        policies.len(),
        g.scenarios.len(),
        g.seeds,
        c.damper.model,
        c.vehicle.tyre_contact,
        c.vehicle.travel_limit,
        c.sim.control_dt(),
        c.control.max_force,
        results.wall_seconds,
        results.car_steps,
        results.car_steps as f64 / results.wall_seconds / 1e6,
        results.threads
    )
    .unwrap();
    s.push_str(
        "## At a glance\n\nImprovement of each scenario's headline metric over the passive car on the same roads, % \
         (positive = better; ± the paired standard error over the seeds; deterministic roads are exact). **Bold**: the \
         best in the row. †: raises bump-stop contact or tyre lift-off time above the passive car's.\n\n",
    );
    let mut header = String::from("| scenario | headline | passive |");
    let mut sep = String::from("|---|---|---:|");
    for p in policies.iter().filter(|p| *p != "passive") {
        write!(header, " {} |", label(p)).unwrap();
        sep.push_str("---:|");
    }
    writeln!(s, "{header}\n{sep}").unwrap();
    let get = |p: &str, sc: &str| rows.iter().find(|r| r.policy == p && r.scenario == sc);
    let mut wins = vec![0usize; policies.len()];
    for sc in &g.scenarios {
        let pv = get("passive", &sc.name).map(|r| r.headline_value).unwrap_or(f64::NAN);
        write!(s, "| {} | {} | {} |", sc.name, sc.headline, fmt_value(pv)).unwrap();
        let best = policies
            .iter()
            .filter_map(|p| get(p, &sc.name))
            .filter(|r| r.policy != "passive")
            .map(|r| r.improvement_pct)
            .fold(f64::NEG_INFINITY, f64::max);
        for (pi, p) in policies.iter().enumerate() {
            if p == "passive" {
                continue;
            }
            match get(p, &sc.name) {
                Some(r) => {
                    let mut cell = format!("{:+.1}", r.improvement_pct);
                    if r.improvement_se.is_finite() {
                        write!(cell, " ± {:.1}", r.improvement_se).unwrap();
                    }
                    if r.improvement_pct == best {
                        cell = format!("**{cell}**");
                    }
                    if !r.raises.is_empty() {
                        cell.push_str(" †");
                    }
                    if r.improvement_pct > 0.0 && r.raises.is_empty() {
                        wins[pi] += 1;
                    }
                    write!(s, " {cell} |").unwrap();
                }
                None => s.push_str(" – |"),
            }
        }
        s.push('\n');
    }
    write!(s, "| **beats passive** (no †) | | |").unwrap();
    for (pi, p) in policies.iter().enumerate() {
        if p != "passive" {
            write!(s, " {}/{} |", wins[pi], g.scenarios.len()).unwrap();
        }
    }
    s.push_str("\n\n");
    for sc in &g.scenarios {
        writeln!(
            s,
            "## {}\n\n{} ({} s{}).\n",
            sc.name,
            sc.description,
            sc.duration,
            if sc.warmup > 0.0 { format!(", {} s warm-up", sc.warmup) } else { String::new() }
        )
        .unwrap();
        let mut header = String::from("| policy |");
        let mut sep = String::from("|---|");
        for m in &sc.metrics {
            write!(header, " {m} |").unwrap();
            sep.push_str("---:|");
        }
        writeln!(s, "{header}\n{sep}").unwrap();
        for p in &policies {
            if let Some(r) = get(p, &sc.name) {
                write!(s, "| {} |", label(p)).unwrap();
                for m in &sc.metrics {
                    write!(s, " {} |", fmt_value(r.get(m))).unwrap();
                }
                s.push('\n');
            }
        }
        s.push('\n');
    }
    s.push_str(
        "Every metric of every run is in `results.csv` (one row per policy and scenario); `improvement.png` / `.svg` \
         draw the at-a-glance table.\n",
    );
    s
}

/// Draws the headline improvements as grouped horizontal bars (one group per scenario, one bar
/// per policy) to `stem.png` and `stem.svg`.
pub fn plot(results: &ScenarioResults, rows: &[ScenarioRow], stem: &Path) -> Result<()> {
    use plotters::prelude::*;
    crate::plot::register_font();
    let g = &results.grid;
    let policies: Vec<String> = g.policies_run().into_iter().filter(|p| p != "passive").collect();
    let ns = g.scenarios.len();
    let size = (1000u32, 130 + ns as u32 * (16 * policies.len().max(1) as u32 + 22));
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    draw(BitMapBackend::new(&png, size).into_drawing_area(), g, rows, &policies)?;
    draw(SVGBackend::new(&svg, size).into_drawing_area(), g, rows, &policies)?;
    return Ok(());

    fn draw<DB: DrawingBackend>(
        root: DrawingArea<DB, plotters::coord::Shift>,
        g: &ScenarioGrid,
        rows: &[ScenarioRow],
        policies: &[String],
    ) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        use crate::plot::PALETTE;
        let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow::anyhow!("plot: {e:?}");
        root.fill(&WHITE).map_err(err)?;
        let vals: Vec<f64> = rows.iter().filter(|r| r.policy != "passive").map(|r| r.improvement_pct).collect();
        let lo = vals.iter().copied().filter(|v| v.is_finite()).fold(0.0f64, f64::min);
        let hi = vals.iter().copied().filter(|v| v.is_finite()).fold(0.0f64, f64::max);
        let pad = 0.08 * (hi - lo).max(1.0);
        let ns = g.scenarios.len();
        let np = policies.len().max(1);
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Headline improvement over the passive car per scenario (%, positive = better)",
                ("sans-serif", 18),
            )
            .margin(14)
            .x_label_area_size(40)
            .y_label_area_size(230)
            .build_cartesian_2d((lo - pad)..(hi + pad), 0f64..ns as f64)
            .map_err(err)?;
        let names: Vec<String> = g.scenarios.iter().map(|s| format!("{} ({})", s.name, s.headline)).collect();
        chart
            .configure_mesh()
            .x_desc("improvement over passive (%)")
            .y_labels(ns * 2 + 1)
            .y_label_formatter(&|y| {
                let k = (ns as f64 - y - 0.5).round();
                if (ns as f64 - y - 0.5 - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < ns {
                    names[k as usize].clone()
                } else {
                    String::new()
                }
            })
            .label_style(("sans-serif", 12))
            .axis_desc_style(("sans-serif", 14))
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(err)?;
        let h = 0.8 / np as f64;
        for (pi, p) in policies.iter().enumerate() {
            let color = PALETTE[pi % PALETTE.len()];
            let bars: Vec<Rectangle<(f64, f64)>> = g
                .scenarios
                .iter()
                .enumerate()
                .filter_map(|(k, sc)| {
                    let r = rows.iter().find(|r| &r.policy == p && r.scenario == sc.name)?;
                    let top = ns as f64 - k as f64 - 0.1 - pi as f64 * h;
                    let v = if r.improvement_pct.is_finite() { r.improvement_pct } else { 0.0 };
                    Some(Rectangle::new([(0.0, top - h), (v, top)], color.filled()))
                })
                .collect();
            chart
                .draw_series(bars)
                .map_err(err)?
                .label(label(p))
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled()));
        }
        chart.draw_series(std::iter::once(PathElement::new(vec![(0.0, 0.0), (0.0, ns as f64)], BLACK))).map_err(err)?;
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
        Ok(())
    }
}

/// What [`write_outputs`] wrote: the rows and the suite's verdict.
#[derive(Clone, Debug)]
pub struct Written {
    /// One per (policy, scenario), in run order.
    pub rows: Vec<ScenarioRow>,
    /// The suite score of every policy ([`super::suite`]).
    pub suite: SuiteReport,
}

/// Writes `results.csv`, `results.md` (with the suite score after the at-a-glance table),
/// `suite.csv`, `suite.json`, `improvement.png`, `improvement.svg` and the self-contained
/// `report.html` (results.md with the plot, [`crate::html`]) into `dir`. Every file is written
/// to a temporary name first and renamed, so an interrupted run leaves no half-written file.
pub fn write_outputs(results: &ScenarioResults, dir: &Path) -> Result<Written> {
    std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("creating {}: {e}", dir.display()))?;
    let rows = rows(results);
    let suite = super::suite::score(results, &rows, &Suite::builtin());
    let write = |name: &str, text: String| -> Result<()> {
        crate::run::atomic::write_atomic(&dir.join(name), text.as_bytes())
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", dir.join(name).display()))
    };
    write("results.csv", csv(&rows))?;
    write("suite.csv", suite.csv())?;
    write("suite.json", suite.json())?;
    let md = markdown(results, &rows);
    // the suite score after the at-a-glance table (the first section), before the scenarios'
    let at = md.match_indices("\n## ").nth(1).map(|(i, _)| i + 1).unwrap_or(md.len());
    let md = format!("{}{}{}", &md[..at], suite.markdown(), &md[at..]);
    write("results.md", md.clone())?;
    plot(results, &rows, &dir.join("improvement"))?;
    crate::html::write_page(
        dir,
        "report.html",
        "Scenario benchmark",
        &format!("{md}\n![Headline improvement over passive per scenario](improvement.png)\n"),
    )?;
    Ok(Written { rows, suite })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paired_se_of_identical_runs_is_zero_and_scales() {
        let x = [1.0, 2.0, 3.0];
        assert_eq!(paired_se("J", &x, &x), 0.0);
        // passive 1.1, 2.2, 3.3 (mean 2.2): improvements 100·(0.1, 0.2, 0.3)/2.2 %, sd 100·0.1/2.2
        let y = [1.1, 2.2, 3.3];
        let want = 100.0 * 0.1 / 2.2 / 3f64.sqrt();
        assert!((paired_se("J", &x, &y) - want).abs() < 1e-9, "{}", paired_se("J", &x, &y));
        assert!(paired_se("J", &[1.0], &[2.0]).is_nan());
    }
}
