//! Batch gradient descent with momentum and an adaptive learning rate: MATLAB's `traingdx`, which
//! the paper's "advanced back propagation" with momentum 0.9, learning rate 0.01, increase 1.05,
//! decrease 0.6 and error ratio 1.04 describes.
//!
//! The performance is the mean squared error over all samples and outputs (MATLAB `mse`). With
//! `g = −∂perf/∂X`, each epoch (the update of `traingdx.m`):
//!
//! ```text
//! dX  = mc·dX + (1 − mc)·lr·g
//! X2  = X + dX,  perf2 = perf(X2)
//! if perf2 / perf > max_perf_inc:   lr ← lr·lr_dec;  dX ← lr·g;   (step rejected, X kept)
//! else: if perf2 < perf: lr ← lr·lr_inc;  X ← X2, perf ← perf2, g ← −∂perf/∂X at X2
//! ```
//!
//! Networks use the flat layout of [`crate::mlp`] (f64 here; converted to f32 for control).

use crate::mlp::{Activation, MlpShape};
use serde::{Deserialize, Serialize};

/// `traingdx` settings (MATLAB defaults except `epochs`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GdxConfig {
    /// Initial learning rate (0.01).
    pub lr: f64,
    /// Learning-rate factor after an epoch that lowered the error (1.05).
    pub lr_inc: f64,
    /// Learning-rate factor after a rejected epoch (0.6).
    pub lr_dec: f64,
    /// Error ratio above which an epoch is rejected (1.04).
    pub max_perf_inc: f64,
    /// Momentum constant (0.9).
    pub mc: f64,
    /// Maximum number of epochs.
    pub epochs: usize,
    /// Stop when the error falls to this value.
    pub goal: f64,
    /// Stop when the gradient norm falls below this value.
    pub min_grad: f64,
}

impl Default for GdxConfig {
    fn default() -> Self {
        Self {
            lr: 0.01,
            lr_inc: 1.05,
            lr_dec: 0.6,
            max_perf_inc: 1.04,
            mc: 0.9,
            epochs: 2000,
            goal: 0.0,
            min_grad: 1e-7,
        }
    }
}

/// A regression data set: `n` rows of inputs and targets, row-major.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Data {
    /// `n × inputs`.
    pub x: Vec<f64>,
    /// `n × outputs`.
    pub t: Vec<f64>,
    /// Inputs per row.
    pub inputs: usize,
    /// Outputs per row.
    pub outputs: usize,
}

impl Data {
    /// Rows.
    pub fn len(&self) -> usize {
        self.x.len() / self.inputs.max(1)
    }
    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

fn act(a: Activation, s: f64) -> f64 {
    match a {
        Activation::Bipolar => 2.0 / (1.0 + (-s).exp()) - 1.0,
        Activation::Linear => s,
        Activation::Relu => s.max(0.0),
    }
}

fn dact(a: Activation, y: f64) -> f64 {
    match a {
        Activation::Bipolar => 0.5 * (1.0 - y * y),
        Activation::Linear => 1.0,
        Activation::Relu => (y > 0.0) as u8 as f64,
    }
}

/// Forward pass of one sample, f64, into `acts` (one buffer per layer, inputs first).
fn forward_into(shape: &MlpShape, p: &[f64], x: &[f64], acts: &mut [Vec<f64>]) {
    let nl = shape.layers.len() - 1;
    acts[0].clear();
    acts[0].extend_from_slice(x);
    for l in 0..nl {
        let (ni, no) = (shape.layers[l], shape.layers[l + 1]);
        let (wo, bo) = shape.layer_offsets(l);
        let a = if l + 1 == nl { shape.output } else { shape.hidden };
        let (lo, hi) = acts.split_at_mut(l + 1);
        let prev = &lo[l];
        let out = &mut hi[0];
        out.clear();
        for j in 0..no {
            let row = &p[wo + j * ni..wo + (j + 1) * ni];
            let s: f64 = row.iter().zip(prev.iter()).map(|(w, x)| w * x).sum();
            out.push(act(a, p[bo + j] + s));
        }
    }
}

fn buffers(shape: &MlpShape) -> Vec<Vec<f64>> {
    shape.layers.iter().map(|&n| Vec::with_capacity(n)).collect()
}

/// Forward pass of one sample, f64; returns every layer's outputs (inputs first).
pub fn forward(shape: &MlpShape, p: &[f64], x: &[f64]) -> Vec<Vec<f64>> {
    let mut acts = buffers(shape);
    forward_into(shape, p, x, &mut acts);
    acts
}

/// Mean squared error over all samples and outputs.
// Index loops over samples and outputs mirror the flat data layout; iterator rewrites would not be clearer.
#[allow(clippy::needless_range_loop)]
pub fn mse(shape: &MlpShape, p: &[f64], d: &Data) -> f64 {
    let mut acts = buffers(shape);
    let nl = shape.layers.len() - 1;
    let mut s = 0.0;
    for r in 0..d.len() {
        forward_into(shape, p, &d.x[r * d.inputs..(r + 1) * d.inputs], &mut acts);
        for k in 0..d.outputs {
            let e = d.t[r * d.outputs + k] - acts[nl][k];
            s += e * e;
        }
    }
    s / (d.len() * d.outputs).max(1) as f64
}

/// Mean squared error and its gradient with respect to the parameters (backpropagation).
pub fn mse_grad(shape: &MlpShape, p: &[f64], d: &Data) -> (f64, Vec<f64>) {
    let nl = shape.layers.len() - 1;
    let mut g = vec![0.0; p.len()];
    let mut s = 0.0;
    let norm = 1.0 / (d.len() * d.outputs).max(1) as f64;
    let mut acts = buffers(shape);
    let width = shape.layers.iter().copied().max().unwrap();
    let mut delta = vec![0.0; width];
    let mut back = vec![0.0; width];
    for r in 0..d.len() {
        forward_into(shape, p, &d.x[r * d.inputs..(r + 1) * d.inputs], &mut acts);
        // δ at the output: ∂perf/∂s = −2 e · f'(y) / (n·outputs)
        for k in 0..d.outputs {
            let y = acts[nl][k];
            let e = d.t[r * d.outputs + k] - y;
            s += e * e;
            delta[k] = -2.0 * e * norm * dact(shape.output, y);
        }
        for l in (0..nl).rev() {
            let (ni, no) = (shape.layers[l], shape.layers[l + 1]);
            let (wo, bo) = shape.layer_offsets(l);
            let prev = &acts[l];
            for j in 0..no {
                g[bo + j] += delta[j];
                let gr = &mut g[wo + j * ni..wo + (j + 1) * ni];
                for i in 0..ni {
                    gr[i] += delta[j] * prev[i];
                }
            }
            if l > 0 {
                for i in 0..ni {
                    let mut b = 0.0;
                    for j in 0..no {
                        b += p[wo + j * ni + i] * delta[j];
                    }
                    back[i] = b * dact(shape.hidden, prev[i]);
                }
                delta[..ni].copy_from_slice(&back[..ni]);
            }
        }
    }
    (s * norm, g)
}

/// The state of a `traingdx` run, advanced one epoch at a time by [`Gdx::epoch`].
#[derive(Clone, Debug, PartialEq)]
pub struct Gdx {
    /// Settings.
    pub config: GdxConfig,
    /// Current parameters X.
    pub params: Vec<f64>,
    /// Current learning rate.
    pub lr: f64,
    /// Last weight change dX.
    pub dx: Vec<f64>,
    /// Error at `params`.
    pub perf: f64,
    /// `−∂perf/∂X` at `params`.
    pub neg_grad: Vec<f64>,
    /// Epochs done.
    pub epochs: usize,
    /// Epochs rejected (error rose by more than `max_perf_inc`).
    pub rejected: usize,
}

/// How an epoch ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EpochOutcome {
    /// Step taken, error fell: learning rate increased.
    Improved,
    /// Step taken, error rose by at most `max_perf_inc`: learning rate kept.
    Accepted,
    /// Step rejected, learning rate decreased.
    Rejected,
}

impl Gdx {
    /// Starts from `params` on the training data `d`.
    pub fn new(config: GdxConfig, shape: &MlpShape, params: Vec<f64>, d: &Data) -> Self {
        let (perf, g) = mse_grad(shape, &params, d);
        let n = params.len();
        Self {
            lr: config.lr,
            config,
            params,
            dx: vec![0.0; n],
            perf,
            neg_grad: g.iter().map(|v| -v).collect(),
            epochs: 0,
            rejected: 0,
        }
    }

    /// One `traingdx` epoch.
    pub fn epoch(&mut self, shape: &MlpShape, d: &Data) -> EpochOutcome {
        let c = &self.config;
        for i in 0..self.dx.len() {
            self.dx[i] = c.mc * self.dx[i] + (1.0 - c.mc) * self.lr * self.neg_grad[i];
        }
        let x2: Vec<f64> = self.params.iter().zip(&self.dx).map(|(x, d)| x + d).collect();
        let (perf2, g2) = mse_grad(shape, &x2, d);
        self.epochs += 1;
        if perf2 / self.perf > c.max_perf_inc {
            self.lr *= c.lr_dec;
            for i in 0..self.dx.len() {
                self.dx[i] = self.lr * self.neg_grad[i];
            }
            self.rejected += 1;
            return EpochOutcome::Rejected;
        }
        let improved = perf2 < self.perf;
        if improved {
            self.lr *= c.lr_inc;
        }
        self.params = x2;
        self.perf = perf2;
        self.neg_grad = g2.iter().map(|v| -v).collect();
        if improved {
            EpochOutcome::Improved
        } else {
            EpochOutcome::Accepted
        }
    }

    /// Gradient norm at the current parameters.
    pub fn grad_norm(&self) -> f64 {
        self.neg_grad.iter().map(|g| g * g).sum::<f64>().sqrt()
    }

    /// Runs epochs until `epochs`, the goal or the minimum gradient.
    pub fn run(&mut self, shape: &MlpShape, d: &Data) {
        self.run_observed(shape, d, |_| {});
    }

    /// [`Gdx::run`], calling `after_epoch` with the state after every epoch.
    pub fn run_observed(&mut self, shape: &MlpShape, d: &Data, mut after_epoch: impl FnMut(&Gdx)) {
        while self.epochs < self.config.epochs
            && self.perf > self.config.goal
            && self.grad_norm() > self.config.min_grad
        {
            self.epoch(shape, d);
            after_epoch(self);
        }
    }
}

/// Nguyen–Widrow-like random initial parameters: weights uniform in ±1/√inputs, biases ±0.5.
pub fn init_params(shape: &MlpShape, rng: &mut crate::ga::Rng) -> Vec<f64> {
    let mut p = vec![0.0; shape.num_params()];
    for l in 0..shape.layers.len() - 1 {
        let (ni, no) = (shape.layers[l], shape.layers[l + 1]);
        let (wo, bo) = shape.layer_offsets(l);
        let r = 1.0 / (ni as f64).sqrt();
        for v in &mut p[wo..wo + ni * no] {
            *v = (2.0 * rng.uniform() - 1.0) * r * 2.0;
        }
        for v in &mut p[bo..bo + no] {
            *v = (2.0 * rng.uniform() - 1.0) * 0.5;
        }
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line() -> (MlpShape, Data) {
        // y = 2x + 1 on 11 points: a linear 1-1 network has the exact answer w = 2, b = 1
        let shape = MlpShape::new(&[1, 1], Activation::Linear);
        let x: Vec<f64> = (0..11).map(|i| -1.0 + 0.2 * i as f64).collect();
        let t = x.iter().map(|v| 2.0 * v + 1.0).collect();
        (shape, Data { x, t, inputs: 1, outputs: 1 })
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let shape = MlpShape::new(&[2, 4, 3, 2], Activation::Linear);
        let mut rng = crate::ga::Rng::new(3);
        let p = init_params(&shape, &mut rng);
        let x: Vec<f64> = (0..20).map(|_| rng.uniform() * 2.0 - 1.0).collect();
        let t: Vec<f64> = (0..20).map(|_| rng.uniform() * 2.0 - 1.0).collect();
        let d = Data { x, t, inputs: 2, outputs: 2 };
        let (_, g) = mse_grad(&shape, &p, &d);
        for i in 0..p.len() {
            let mut a = p.clone();
            let mut b = p.clone();
            a[i] += 1e-6;
            b[i] -= 1e-6;
            let fd = (mse(&shape, &a, &d) - mse(&shape, &b, &d)) / 2e-6;
            assert!((fd - g[i]).abs() < 1e-6, "param {i}: fd {fd} vs {}", g[i]);
        }
    }

    #[test]
    fn first_epoch_follows_the_traingdx_rules() {
        let (shape, d) = line();
        let mut gdx = Gdx::new(GdxConfig::default(), &shape, vec![0.0, 0.0], &d);
        // perf(0,0) = mean((2x+1)²) = 4·mean(x²) + 1 = 4·0.4 + 1
        assert!((gdx.perf - 2.6).abs() < 1e-12);
        let g0 = gdx.neg_grad.clone();
        // −∂perf/∂w = 2·mean(e·x) = 2·2·mean(x²) = 1.6; −∂perf/∂b = 2·mean(e) = 2
        assert!((g0[0] - 1.6).abs() < 1e-12 && (g0[1] - 2.0).abs() < 1e-12, "{g0:?}");
        assert_eq!(gdx.epoch(&shape, &d), EpochOutcome::Improved);
        // dX = (1 − 0.9)·0.01·g, lr → 0.0105
        assert!((gdx.params[0] - 0.001 * 1.6).abs() < 1e-15);
        assert!((gdx.params[1] - 0.001 * 2.0).abs() < 1e-15);
        assert!((gdx.lr - 0.0105).abs() < 1e-15);
        // a huge learning rate overshoots: the step is rejected, X kept, lr × 0.6, dX = lr·g
        let before = gdx.params.clone();
        gdx.lr = 100.0;
        assert_eq!(gdx.epoch(&shape, &d), EpochOutcome::Rejected);
        assert_eq!(gdx.params, before);
        assert!((gdx.lr - 60.0).abs() < 1e-12);
        assert!((gdx.dx[0] - 60.0 * gdx.neg_grad[0]).abs() < 1e-9);
        assert_eq!(gdx.rejected, 1);
    }

    #[test]
    fn converges_to_the_known_answer() {
        let (shape, d) = line();
        let mut gdx = Gdx::new(GdxConfig { epochs: 5000, ..GdxConfig::default() }, &shape, vec![0.0, 0.0], &d);
        gdx.run(&shape, &d);
        assert!((gdx.params[0] - 2.0).abs() < 1e-3 && (gdx.params[1] - 1.0).abs() < 1e-3, "{:?}", gdx.params);
        assert!(gdx.rejected > 0, "the adaptive rate grows until it overshoots at least once");
        // and a 1-10-3-1 bipolar network fits a smooth curve
        let shape = MlpShape::new(&[1, 10, 3, 1], Activation::Linear);
        let x: Vec<f64> = (0..50).map(|i| -1.0 + 2.0 * i as f64 / 49.0).collect();
        let t: Vec<f64> = x.iter().map(|v| (2.0 * v).sin() * 0.8).collect();
        let d = Data { x, t, inputs: 1, outputs: 1 };
        let p = init_params(&shape, &mut crate::ga::Rng::new(1));
        let mut gdx = Gdx::new(GdxConfig { epochs: 3000, ..GdxConfig::default() }, &shape, p, &d);
        let start = gdx.perf;
        gdx.run(&shape, &d);
        assert!(gdx.perf < 0.01 * start, "mse {} from {start}", gdx.perf);
    }
}
