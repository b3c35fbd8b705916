//! CMA-ES, the (μ/μ_w, λ) covariance matrix adaptation evolution strategy, as in Hansen's
//! tutorial ("The CMA Evolution Strategy: A Tutorial", arXiv:1604.00772, 2016, Table 1 and
//! Fig. 6 of its appendix), with two forms:
//!
//! * **full covariance** for the small networks (the 194 genes of the 9-16-2 network): samples
//!   `x_k = m + σ B D z_k`, `C = B D² Bᵀ` decomposed lazily, every `eigen_interval`
//!   generations (default 10; or the tutorial's rule `1 / ((c_1 + c_μ) n 10)`);
//! * **separable** (sep-CMA-ES, Ros & Hansen, "A Simple Modification in CMA-ES Achieving Linear
//!   Time and Space Complexity", PPSN 2008) for networks of thousands of genes: a diagonal `C`
//!   with the learning rates `c_1` and `c_μ` multiplied by `(n + 2)/3`; `O(n)` per sample.
//!
//! Defaults (tutorial, with `n` genes and `λ` the population): `μ = ⌊λ/2⌋`, weights
//! `w_i ∝ ln((λ + 1)/2) − ln i` (i ≤ μ, summing to 1), `μ_eff = 1/Σw²`,
//! `c_σ = (μ_eff + 2)/(n + μ_eff + 5)`, `d_σ = 1 + 2 max(0, √((μ_eff − 1)/(n + 1)) − 1) + c_σ`,
//! `c_c = (4 + μ_eff/n)/(n + 4 + 2μ_eff/n)`, `c_1 = 2/((n + 1.3)² + μ_eff)`,
//! `c_μ = min(1 − c_1, 2(μ_eff − 2 + 1/μ_eff)/((n + 2)² + μ_eff))`, the stall indicator
//! `h_σ` with threshold `1.4 + 2/(n + 1)`, `c_m = 1`. No mirrored sampling (it biases
//! CMA-ES's step-size adaptation unless selection is pairwise) and no fitness shaping beyond
//! the rank-based weights, which already are one.

use super::{norm, normals, strategy_rng, Search};
use crate::ga::{ranking, Rng};
use serde::{Deserialize, Serialize};

/// Which covariance model (config key `cmaes.covariance`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Covariance {
    /// Full for at most `full_max_genes` genes, separable above (default).
    #[default]
    Auto,
    /// Full covariance matrix (`O(n²)` memory and per-sample time, `O(n³)` per decomposition).
    Full,
    /// Diagonal covariance (sep-CMA-ES).
    Separable,
}

/// CMA-ES settings: the config file's `[cmaes]` section. The population λ is the preset's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CmaesConfig {
    /// Initial step size σ₀ (the tutorial: about a fifth of the range of the optimum's
    /// coordinates; the networks' weights start at 0 and end within a few tenths). Default 0.1,
    /// the σ₀ of the EvoTorch comparison of issue 41. (0, 10].
    pub sigma0: f64,
    /// `auto` (default), `full` or `separable`.
    pub covariance: Covariance,
    /// `auto`: the most genes for which the covariance is full (default 1000: a decomposition of
    /// a 1000 × 1000 matrix costs about a second). 1..=20000.
    pub full_max_genes: usize,
    /// Full covariance: generations between two eigendecompositions of C (default 10); 0 is the
    /// tutorial's lazy rule `1 / ((c_1 + c_μ) n 10)` generations (at least 1), which is every
    /// generation for the 194 genes and λ = 64 of the `neuro` preset, where one decomposition
    /// costs 2.4 ms of CPU on the development VM (from the user time of 800-generation runs with
    /// and without it), 7 % of a main-job generation's 34 ms. C moves by
    /// `c_1 + c_μ ≈ 0.08 %` per generation there, so B and D stay within 1 % of C's over 10
    /// generations; measured, the main job's held-out J̄ moves within the seeds' spread (seeds
    /// 0–2 at 64 × 800 × 4 roads: 0.7182 every generation, 0.7186 every 10). 0..=1000.
    pub eigen_interval: usize,
}

impl Default for CmaesConfig {
    fn default() -> Self {
        Self { sigma0: 0.1, covariance: Covariance::Auto, full_max_genes: 1000, eigen_interval: 10 }
    }
}

impl CmaesConfig {
    /// Checks the ranges; the message names the key.
    pub fn validate(&self, population: usize) -> Result<(), String> {
        if !(self.sigma0 > 0.0 && self.sigma0 <= 10.0) {
            return Err(format!("cmaes.sigma0 = {} is out of range: (0, 10]", self.sigma0));
        }
        if !(1..=20_000).contains(&self.full_max_genes) {
            return Err(format!("cmaes.full_max_genes = {} is out of range: 1..=20000", self.full_max_genes));
        }
        if self.eigen_interval > 1000 {
            return Err(format!("cmaes.eigen_interval = {} is out of range: 0..=1000", self.eigen_interval));
        }
        if population < 4 {
            return Err(format!("population = {population} is out of range for cmaes: at least 4"));
        }
        Ok(())
    }
}

/// The CMA-ES state (everything a checkpoint needs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CmaEs {
    /// Settings.
    pub config: CmaesConfig,
    /// Genes n.
    pub n: usize,
    /// Population λ.
    pub lambda: usize,
    /// Recombination weights of the best μ (sum 1).
    pub weights: Vec<f64>,
    /// μ_eff.
    pub mueff: f64,
    /// c_σ.
    pub cs: f64,
    /// d_σ.
    pub ds: f64,
    /// c_c.
    pub cc: f64,
    /// c_1.
    pub c1: f64,
    /// c_μ.
    pub cmu: f64,
    /// E‖N(0, I)‖.
    pub chi_n: f64,
    /// Diagonal covariance (sep-CMA-ES).
    pub separable: bool,
    /// Generations told.
    pub generation: usize,
    /// Distribution mean m.
    pub mean: Vec<f64>,
    /// Step size σ.
    pub sigma: f64,
    /// Evolution path of C.
    pub pc: Vec<f64>,
    /// Conjugate evolution path of σ.
    pub ps: Vec<f64>,
    /// C: row-major n × n (full) or its diagonal (separable).
    pub c: Vec<f64>,
    /// Eigenvectors of C as columns, row-major n × n (full; empty when separable: B = I).
    pub b: Vec<f64>,
    /// Square roots of C's eigenvalues.
    pub d: Vec<f64>,
    /// Generation of the last decomposition.
    pub eigen_generation: usize,
    /// Generator state.
    pub rng: Rng,
    /// This generation's samples z_k ~ N(0, I) once asked.
    pub z: Vec<Vec<f64>>,
}

impl CmaEs {
    /// A strategy at `mean` with λ = `lambda` and the run seed `seed`.
    pub fn new(config: CmaesConfig, mean: Vec<f64>, lambda: usize, seed: u64) -> Self {
        let n = mean.len();
        let nf = n as f64;
        let mu = lambda / 2;
        let raw: Vec<f64> = (1..=mu).map(|i| ((lambda as f64 + 1.0) / 2.0).ln() - (i as f64).ln()).collect();
        let s: f64 = raw.iter().sum();
        let weights: Vec<f64> = raw.iter().map(|w| w / s).collect();
        let mueff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        let cs = (mueff + 2.0) / (nf + mueff + 5.0);
        let ds = 1.0 + 2.0 * (((mueff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + cs;
        let cc = (4.0 + mueff / nf) / (nf + 4.0 + 2.0 * mueff / nf);
        let mut c1 = 2.0 / ((nf + 1.3).powi(2) + mueff);
        let mut cmu = (1.0 - c1).min(2.0 * (mueff - 2.0 + 1.0 / mueff) / ((nf + 2.0).powi(2) + mueff));
        let separable = match config.covariance {
            Covariance::Full => false,
            Covariance::Separable => true,
            Covariance::Auto => n > config.full_max_genes,
        };
        if separable {
            // Ros & Hansen (2008): a diagonal C learns (n + 2)/3 times faster
            c1 *= (nf + 2.0) / 3.0;
            cmu = (1.0 - c1).min(cmu * (nf + 2.0) / 3.0);
        }
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        let (c, b) = if separable {
            (vec![1.0; n], Vec::new())
        } else {
            let mut id = vec![0.0; n * n];
            for i in 0..n {
                id[i * n + i] = 1.0;
            }
            (id.clone(), id)
        };
        Self {
            sigma: config.sigma0,
            config,
            n,
            lambda,
            weights,
            mueff,
            cs,
            ds,
            cc,
            c1,
            cmu,
            chi_n,
            separable,
            generation: 0,
            mean,
            pc: vec![0.0; n],
            ps: vec![0.0; n],
            c,
            b,
            d: vec![1.0; n],
            eigen_generation: 0,
            rng: strategy_rng(seed, 0xc3a5),
            z: Vec::new(),
        }
    }

    /// `B D z` of every `z` (the steps before σ).
    fn ys_of(&self, zs: &[&[f64]]) -> Vec<Vec<f64>> {
        let dzs: Vec<Vec<f64>> = zs.iter().map(|z| z.iter().zip(&self.d).map(|(z, d)| z * d).collect()).collect();
        if self.separable {
            return dzs;
        }
        mat_vecs(&self.b, self.n, &dzs)
    }

    /// `B z`.
    fn b_of(&self, z: &[f64]) -> Vec<f64> {
        if self.separable {
            return z.to_vec();
        }
        mat_vecs(&self.b, self.n, &[z.to_vec()]).remove(0)
    }

    /// Generations between decompositions.
    fn eigen_every(&self) -> usize {
        if self.config.eigen_interval > 0 {
            return self.config.eigen_interval;
        }
        ((1.0 / ((self.c1 + self.cmu) * self.n as f64 * 10.0)).floor() as usize).max(1)
    }

    /// Decomposes C into B and D (full form).
    fn decompose(&mut self) {
        let n = self.n;
        // symmetric by construction; average the halves against rounding before decomposing
        let m = nalgebra::DMatrix::from_fn(n, n, |i, j| 0.5 * (self.c[i * n + j] + self.c[j * n + i]));
        let e = nalgebra::SymmetricEigen::new(m);
        let floor = 1e-300;
        for i in 0..n {
            self.d[i] = e.eigenvalues[i].max(floor).sqrt();
            for j in 0..n {
                self.b[i * n + j] = e.eigenvectors[(i, j)];
            }
        }
        self.eigen_generation = self.generation;
    }

    /// Largest over smallest D (the square root of C's condition number).
    pub fn axis_ratio(&self) -> f64 {
        let max = self.d.iter().copied().fold(0.0, f64::max);
        let min = self.d.iter().copied().fold(f64::INFINITY, f64::min);
        max / min
    }

    /// Drops the asked samples (the run ended after evaluating them).
    pub fn close(&mut self) {
        self.z.clear();
        self.generation += 1;
    }
}

/// `M v` for each `v` of `vs`, `m` row-major `n × n`: each entry's dot product summed in column
/// order from −0, as `Iterator::sum` does (the same bits as one product at a time), with the
/// vectors side by side so that their sums, independent chains, run in the vector lanes. One
/// product at a time was one chain of dependent adds per entry; the 97 products of a generation of
/// 64 individuals (`ask`'s 64, `tell`'s 33) were a sixth of a 1600-generation run's CPU time on
/// the thread the evaluation waits for (perf).
fn mat_vecs(m: &[f64], n: usize, vs: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let k = vs.len();
    assert!(m.len() == n * n && vs.iter().all(|v| v.len() == n));
    // vt[j][c] = vs[c][j]
    let mut vt = vec![0.0; n * k];
    for (c, v) in vs.iter().enumerate() {
        for (j, &x) in v.iter().enumerate() {
            vt[j * k + c] = x;
        }
    }
    let mut out = vec![vec![0.0; n]; k];
    let mut acc = vec![0.0; k];
    for (i, row) in m.chunks_exact(n).enumerate() {
        acc.fill(-0.0);
        for (&a, col) in row.iter().zip(vt.chunks_exact(k)) {
            for (s, x) in acc.iter_mut().zip(col) {
                *s += a * x;
            }
        }
        for (o, &s) in out.iter_mut().zip(&acc) {
            o[i] = s;
        }
    }
    out
}

impl Search for CmaEs {
    fn ask(&mut self) -> Vec<Vec<f64>> {
        if self.z.is_empty() {
            self.z = (0..self.lambda).map(|_| normals(&mut self.rng, self.n)).collect();
        }
        let zs: Vec<&[f64]> = self.z.iter().map(|z| &z[..]).collect();
        self.ys_of(&zs).iter().map(|y| y.iter().zip(&self.mean).map(|(y, m)| m + self.sigma * y).collect()).collect()
    }

    fn tell(&mut self, fitness: &[f64]) {
        assert_eq!(fitness.len(), self.lambda, "one fitness per individual");
        if self.z.is_empty() {
            self.ask();
        }
        let n = self.n;
        let order = ranking(fitness);
        let mu = self.weights.len();
        // weighted mean of the selected z and y = B D z
        let mut zw = vec![0.0; n];
        for (w, &k) in self.weights.iter().zip(&order[..mu]) {
            for (a, z) in zw.iter_mut().zip(&self.z[k]) {
                *a += w * z;
            }
        }
        let mut zs: Vec<&[f64]> = order[..mu].iter().map(|&k| &self.z[k][..]).collect();
        zs.push(&zw);
        let mut ys = self.ys_of(&zs);
        let yw = ys.pop().expect("y_w");
        for (m, y) in self.mean.iter_mut().zip(&yw) {
            *m += self.sigma * y;
        }
        // σ path: C^{-1/2} y_w = B z_w
        let bz = self.b_of(&zw);
        let a = (self.cs * (2.0 - self.cs) * self.mueff).sqrt();
        for (p, v) in self.ps.iter_mut().zip(&bz) {
            *p = (1.0 - self.cs) * *p + a * v;
        }
        let psn = norm(&self.ps);
        let g = (self.generation + 1) as f64;
        let hsig = psn / (1.0 - (1.0 - self.cs).powf(2.0 * g)).sqrt() / self.chi_n < 1.4 + 2.0 / (n as f64 + 1.0);
        let h = if hsig { 1.0 } else { 0.0 };
        let a = h * (self.cc * (2.0 - self.cc) * self.mueff).sqrt();
        for (p, v) in self.pc.iter_mut().zip(&yw) {
            *p = (1.0 - self.cc) * *p + a * v;
        }
        // C ← (1 − c1 − cμ) C + c1 (pc pcᵀ + δ(hσ) C) + cμ Σ w y yᵀ, δ = (1 − hσ) cc (2 − cc)
        let delta = (1.0 - h) * self.cc * (2.0 - self.cc);
        let keep = 1.0 - self.c1 - self.cmu + self.c1 * delta;
        if self.separable {
            for i in 0..n {
                let rank_mu: f64 = self.weights.iter().zip(&ys).map(|(w, y)| w * y[i] * y[i]).sum();
                self.c[i] = keep * self.c[i] + self.c1 * self.pc[i] * self.pc[i] + self.cmu * rank_mu;
                self.d[i] = self.c[i].max(1e-300).sqrt();
            }
        } else {
            let wy: Vec<Vec<f64>> =
                self.weights.iter().zip(&ys).map(|(w, y)| y.iter().map(|v| self.cmu * w * v).collect()).collect();
            for i in 0..n {
                let row = &mut self.c[i * n..(i + 1) * n];
                let pci = self.c1 * self.pc[i];
                for (j, cij) in row.iter_mut().enumerate() {
                    *cij = keep * *cij + pci * self.pc[j];
                }
                for (wyk, yk) in wy.iter().zip(&ys) {
                    let s = wyk[i];
                    for (cij, v) in row.iter_mut().zip(yk) {
                        *cij += s * v;
                    }
                }
            }
        }
        // σ: cumulative step-size adaptation (exponent capped at 1 against a blow-up)
        self.sigma *= ((self.cs / self.ds) * (psn / self.chi_n - 1.0)).min(1.0).exp();
        self.z.clear();
        self.generation += 1;
        if !self.separable && self.generation - self.eigen_generation >= self.eigen_every() {
            self.decompose();
        }
    }

    fn generation(&self) -> usize {
        self.generation
    }

    fn centre(&self) -> Option<Vec<f64>> {
        Some(self.mean.clone())
    }

    fn stats(&self) -> Vec<(String, f64)> {
        vec![("sigma".into(), self.sigma), ("axis_ratio".into(), self.axis_ratio())]
    }
}
