//! Multilayer perceptrons with the paper's bipolar sigmoid, a batched forward pass over many cars,
//! and [`NetPolicy`]: one or more networks driving the action channels of a batch of cars.
//!
//! Parameters are one flat vector, layer by layer: the weight matrix `W` (outputs × inputs,
//! row-major: `W[j * inputs + i]`) followed by the bias vector. Hidden layers use the paper's
//! Eq. 9, `y = 2/(1+e^−x) − 1` (= tanh(x/2)), or ReLU (SAC/TD3 actors exported from
//! stable-baselines3); the output layer is bipolar (GA networks: the action is already in
//! [−1, 1]; a tanh-squashed RL actor with its last layer doubled) or linear (backprop networks,
//! MATLAB's `purelin`; PPO's Gaussian mean).
//!
//! The forward pass works on tiles of [`TILE`] cars in structure-of-arrays form, so every neuron's
//! multiply-add and the sigmoid (a branch-free `exp`) vectorise across cars. Each car's output is
//! computed with the same operations in the same order whatever the batch size, so results do not
//! depend on how cars are grouped.

use crate::policy::{Policy, Requirements};
use halfcar_protocol::EnvSpec;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Cars per forward tile (8 f32: one AVX register; a generation's K = 8 roads fill one tile).
pub const TILE: usize = 8;

/// A neuron's transfer function.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// Paper Eq. 9: `2/(1+e^−x) − 1`, in (−1, 1).
    Bipolar,
    /// Identity (MATLAB `purelin`).
    Linear,
    /// `max(x, 0)` (+0 for x ≤ 0 and NaN): the hidden layers of stable-baselines3's SAC and TD3
    /// actors (`python -m halfcar_gym.rl`).
    Relu,
}

/// `max(x, 0)` with +0 for every x ≤ 0 (and NaN), one compare-and-select.
#[inline(always)]
pub fn relu(x: f32) -> f32 {
    if x > 0.0 {
        x
    } else {
        0.0
    }
}

/// Branch-free `e^x` for f32, relative error < 2e-7 on [−87, 87] (inputs are clamped there).
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 87.0);
    // round to nearest with the 1.5·2²³ trick (`f32::round` is a library call that does not
    // vectorise)
    const MAGIC: f32 = 12_582_912.0;
    let t = x * std::f32::consts::LOG2_E + MAGIC;
    let n = t - MAGIC;
    // the low mantissa bits of t hold n as a two's-complement integer (wrapping integer ops
    // only, so the loop stays vectorised even with overflow checks on)
    let ni = t.to_bits().wrapping_sub(MAGIC.to_bits());
    // Cody–Waite split of ln 2 keeps r exact to f32 precision.
    let r = x - n * 0.693_145_75 - n * 1.428_606_8e-6;
    // e^r on |r| ≤ ln2/2: degree-6 Taylor (remainder < 3e-8), in Estrin's form: three levels of
    // independent products instead of Horner's six dependent multiply-adds (the sigmoid's
    // latency bounds the forward pass)
    let r2 = r * r;
    let r4 = r2 * r2;
    let p = ((1.0 + r) + r2 * (0.5 + r * (1.0 / 6.0))) + r4 * ((1.0 / 24.0 + r * (1.0 / 120.0)) + r2 * (1.0 / 720.0));
    let bits = ni.wrapping_add(127) << 23;
    p * f32::from_bits(bits)
}

/// Paper Eq. 9, `2/(1+e^−x) − 1`, evaluated as `(1−t)/(1+t)` with `t = e^−x`.
#[inline(always)]
pub fn bipolar(x: f32) -> f32 {
    let t = fast_exp(-x);
    (1.0 - t) / (1.0 + t)
}

/// Shape of a network: layer sizes (inputs first, outputs last) and transfer functions.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct MlpShape {
    /// Neurons per layer, inputs first: the paper's network is `[1, 10, 3, 1]`.
    pub layers: Vec<usize>,
    /// Transfer function of the hidden layers.
    pub hidden: Activation,
    /// Transfer function of the output layer.
    pub output: Activation,
}

impl MlpShape {
    /// A network with bipolar hidden layers and the given output transfer function.
    pub fn new(layers: &[usize], output: Activation) -> Self {
        assert!(layers.len() >= 2 && layers.iter().all(|&n| n > 0), "an MLP needs ≥ 2 non-empty layers");
        Self { layers: layers.to_vec(), hidden: Activation::Bipolar, output }
    }

    /// Number of parameters (weights and biases).
    pub fn num_params(&self) -> usize {
        self.layers.windows(2).map(|w| w[0] * w[1] + w[1]).sum()
    }

    /// Inputs.
    pub fn inputs(&self) -> usize {
        self.layers[0]
    }

    /// Outputs.
    pub fn outputs(&self) -> usize {
        *self.layers.last().unwrap()
    }

    /// `"1-10-3-1"`.
    pub fn describe(&self) -> String {
        self.layers.iter().map(|n| n.to_string()).collect::<Vec<_>>().join("-")
    }

    /// Offsets `(weights, biases)` of layer `l` (0-based, between layer `l` and `l+1`) in the flat
    /// parameter vector.
    pub fn layer_offsets(&self, l: usize) -> (usize, usize) {
        let mut off = 0;
        for w in self.layers.windows(2).take(l) {
            off += w[0] * w[1] + w[1];
        }
        (off, off + self.layers[l] * self.layers[l + 1])
    }
}

/// A network and its flat f32 parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Mlp {
    /// Shape.
    pub shape: MlpShape,
    /// `shape.num_params()` parameters, layer by layer (W row-major, then b).
    pub params: Vec<f32>,
}

impl Mlp {
    /// A network with the given parameters (length checked).
    pub fn new(shape: MlpShape, params: Vec<f32>) -> Self {
        assert_eq!(params.len(), shape.num_params(), "parameter count of a {} network", shape.describe());
        Self { shape, params }
    }

    /// One sample, scalar (for tests and small jobs).
    // The index loop over the weight row is the plain form of the dot product; an iterator rewrite would not be clearer.
    #[allow(clippy::needless_range_loop)]
    pub fn forward_one(&self, x: &[f32]) -> Vec<f32> {
        let mut a = x.to_vec();
        let nl = self.shape.layers.len() - 1;
        for l in 0..nl {
            let (ni, no) = (self.shape.layers[l], self.shape.layers[l + 1]);
            let (wo, bo) = self.shape.layer_offsets(l);
            let act = if l + 1 == nl { self.shape.output } else { self.shape.hidden };
            let mut out = vec![0.0f32; no];
            for (j, o) in out.iter_mut().enumerate() {
                let mut s = self.params[bo + j];
                for i in 0..ni {
                    s += self.params[wo + j * ni + i] * a[i];
                }
                *o = match act {
                    Activation::Bipolar => bipolar(s),
                    Activation::Linear => s,
                    Activation::Relu => relu(s),
                };
            }
            a = out;
        }
        a
    }
}

/// Scratch space for the tiled forward pass.
#[derive(Clone, Debug, Default)]
pub struct Scratch {
    a: Vec<[f32; TILE]>,
    b: Vec<[f32; TILE]>,
    /// Per network input: observation channel, scale, offset.
    maps: Vec<(usize, f32, f32)>,
}

/// Forward pass of one tile already in SoA form in `s.a[0..inputs]`; leaves the outputs in `s.a`.
#[inline(never)]
fn forward_tile(mlp: &Mlp, s: &mut Scratch) {
    let shape = &mlp.shape;
    let nl = shape.layers.len() - 1;
    for l in 0..nl {
        let (ni, no) = (shape.layers[l], shape.layers[l + 1]);
        let (wo, bo) = shape.layer_offsets(l);
        let w = &mlp.params[wo..wo + ni * no];
        let bias = &mlp.params[bo..bo + no];
        let act = if l + 1 == nl { shape.output } else { shape.hidden };
        let (inp, out) = (&s.a[..ni], &mut s.b[..no]);
        for j in 0..no {
            let mut acc = [bias[j]; TILE];
            let row = &w[j * ni..(j + 1) * ni];
            for (i, x) in inp.iter().enumerate() {
                let wi = row[i];
                for k in 0..TILE {
                    acc[k] += wi * x[k];
                }
            }
            out[j] = acc;
        }
        // the sigmoid over the whole layer at once: its `exp` is a long dependent chain, and the
        // layer's neurons give the core independent chains to overlap (one neuron at a time left
        // it waiting on latency: the forward pass was a third of a `paper` training run)
        if act == Activation::Bipolar {
            for v in out.as_flattened_mut() {
                *v = bipolar(*v);
            }
        } else if act == Activation::Relu {
            for v in out.as_flattened_mut() {
                *v = relu(*v);
            }
        }
        std::mem::swap(&mut s.a, &mut s.b);
    }
}

/// One network of a [`NetPolicy`] with the affine maps around it.
///
/// Input channel `i` of the network is `obs[inputs[i]] * in_scale[i] + in_offset[i]`; its output
/// `j` becomes action channel `outputs[j]` as `y * out_scale[j] + out_offset[j]`, clipped to
/// [−1, 1]. GA networks use identity maps; the backprop network's maps are the paper's
/// normalisation to [−1, 1] ("uniformed" data) and its inverse.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Net {
    /// The network.
    pub mlp: Mlp,
    /// Observation channel feeding each network input.
    pub inputs: Vec<usize>,
    /// Action channel written by each network output.
    pub outputs: Vec<usize>,
    /// Input scale per network input.
    pub in_scale: Vec<f32>,
    /// Input offset per network input.
    pub in_offset: Vec<f32>,
    /// Output scale per network output.
    pub out_scale: Vec<f32>,
    /// Output offset per network output.
    pub out_offset: Vec<f32>,
}

impl Net {
    /// A network reading observation channels `inputs` and writing action channels `outputs`
    /// with identity maps.
    pub fn plain(mlp: Mlp, inputs: Vec<usize>, outputs: Vec<usize>) -> Self {
        assert_eq!(inputs.len(), mlp.shape.inputs());
        assert_eq!(outputs.len(), mlp.shape.outputs());
        let (ni, no) = (inputs.len(), outputs.len());
        Self {
            mlp,
            inputs,
            outputs,
            in_scale: vec![1.0; ni],
            in_offset: vec![0.0; ni],
            out_scale: vec![1.0; no],
            out_offset: vec![0.0; no],
        }
    }
}

/// A controller made of networks, each driving some action channels from some observations.
#[derive(Clone, Debug)]
pub struct NetPolicy {
    /// The networks.
    pub nets: Vec<Net>,
    /// Observation preset and control mode the networks were trained for.
    pub requirements: Requirements,
    /// Name for tables.
    pub name: String,
    /// Observation scales (passive RMS per channel) the networks were trained with; on
    /// [`Policy::reset`] each channel is rescaled by `env scale / trained scale`, so a policy
    /// trained on one road reads the same physical signal on another.
    pub trained_scales: Option<Vec<f64>>,
    adapt: Vec<f32>,
    scratch: Scratch,
}

impl NetPolicy {
    /// A policy from its networks.
    pub fn new(nets: Vec<Net>, requirements: Requirements, name: impl Into<String>) -> Self {
        Self {
            nets,
            requirements,
            name: name.into(),
            trained_scales: None,
            adapt: Vec::new(),
            scratch: Scratch::default(),
        }
    }

    /// Sets the per-channel rescaling for an env with observation scales `env_scales`.
    pub fn adapt_to(&mut self, env_scales: &[f64]) {
        self.adapt = match &self.trained_scales {
            Some(t) if t.len() == env_scales.len() && t != env_scales => {
                env_scales.iter().zip(t).map(|(e, t)| (e / t) as f32).collect()
            }
            _ => Vec::new(),
        };
    }

    /// Actions for `n` cars, observations row-major with `obs_dim` channels, `act_dim` actions.
    pub fn forward(&mut self, obs: &[f32], obs_dim: usize, actions: &mut [f32], act_dim: usize) {
        let n = obs.len() / obs_dim.max(1);
        if n < PAR_MIN_CARS || rayon::current_num_threads() == 1 {
            return forward_cars(&self.nets, &self.adapt, &mut self.scratch, obs, obs_dim, actions, act_dim);
        }
        // large batches on the thread pool (a car's actions do not depend on its chunk)
        let (nets, adapt) = (&self.nets, &self.adapt);
        obs.par_chunks(PAR_CHUNK_CARS * obs_dim)
            .zip(actions.par_chunks_mut(PAR_CHUNK_CARS * act_dim))
            .for_each_init(Scratch::default, |s, (o, a)| forward_cars(nets, adapt, s, o, obs_dim, a, act_dim));
    }
}

/// Batches of at least this many cars are split across the thread pool.
pub const PAR_MIN_CARS: usize = 1024;
/// Cars per parallel chunk (a multiple of [`TILE`]).
const PAR_CHUNK_CARS: usize = 512;

/// The forward pass of `nets` over the cars of `obs` (row-major, `obs_dim` channels), tile by tile.
fn forward_cars(
    nets: &[Net],
    adapt: &[f32],
    s: &mut Scratch,
    obs: &[f32],
    obs_dim: usize,
    actions: &mut [f32],
    act_dim: usize,
) {
    let n = obs.len() / obs_dim.max(1);
    for net in nets {
        let ni = net.inputs.len();
        let width = net.mlp.shape.layers.iter().copied().max().unwrap();
        s.a.resize(width.max(s.a.len()), [0.0; TILE]);
        s.b.resize(width.max(s.b.len()), [0.0; TILE]);
        // per input: channel, scale (with the env adaptation), offset
        s.maps.clear();
        s.maps.extend((0..ni).map(|i| {
            let c = net.inputs[i];
            (c, net.in_scale[i] * adapt.get(c).copied().unwrap_or(1.0), net.in_offset[i])
        }));
        let mut base = 0;
        while base < n {
            let m = (n - base).min(TILE);
            let rows = &obs[base * obs_dim..(base + m) * obs_dim];
            for (col, &(c, sc, of)) in s.a.iter_mut().zip(&s.maps) {
                *col = [0.0; TILE];
                for (v, row) in col.iter_mut().zip(rows.chunks_exact(obs_dim)) {
                    *v = row[c] * sc + of;
                }
            }
            forward_tile(&net.mlp, s);
            for (j, &ch) in net.outputs.iter().enumerate() {
                let (sc, of) = (net.out_scale[j], net.out_offset[j]);
                let col = &s.a[j];
                for k in 0..m {
                    actions[(base + k) * act_dim + ch] = (col[k] * sc + of).clamp(-1.0, 1.0);
                }
            }
            // forward_tile swapped a/b an odd or even number of times, which does not matter:
            // the inputs are rewritten into `a` each tile
            base += m;
        }
    }
}

impl Policy for NetPolicy {
    fn name(&self) -> String {
        self.name.clone()
    }
    fn requirements(&self) -> Requirements {
        self.requirements
    }
    fn reset(&mut self, spec: &EnvSpec) {
        self.adapt_to(&spec.obs_scales);
    }
    fn act(&mut self, spec: &EnvSpec, obs: &[f32], actions: &mut [f32]) {
        self.forward(obs, spec.obs_dim, actions, spec.act_dim);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_and_bipolar_are_accurate() {
        for i in -2000..=2000 {
            let x = i as f32 * 0.01;
            let e = fast_exp(x);
            assert!(((e as f64) / (x as f64).exp() - 1.0).abs() < 1e-6, "exp({x})");
            let y = bipolar(x);
            let want = 2.0 / (1.0 + (-(x as f64)).exp()) - 1.0;
            assert!((y as f64 - want).abs() < 2e-7, "bipolar({x}) = {y}, want {want}");
        }
        assert_eq!(bipolar(200.0), 1.0);
        assert_eq!(bipolar(-200.0), -1.0);
    }

    #[test]
    fn tiled_forward_matches_scalar_for_any_batch() {
        let shape = MlpShape::new(&[3, 5, 4, 2], Activation::Bipolar);
        let params: Vec<f32> = (0..shape.num_params()).map(|i| ((i * 37 % 17) as f32 - 8.0) * 0.15).collect();
        let mlp = Mlp::new(shape, params);
        let net = Net::plain(mlp.clone(), vec![0, 1, 2], vec![0, 1]);
        let mut pol = NetPolicy::new(vec![net], Requirements::default(), "t");
        // the last size takes the parallel path (chunks of PAR_CHUNK_CARS on the thread pool)
        for n in [1usize, 15, 16, 17, 40, PAR_MIN_CARS + 1001] {
            let obs: Vec<f32> = (0..n * 3).map(|i| ((i * 13 % 11) as f32 - 5.0) * 0.3).collect();
            let mut act = vec![0.0f32; n * 2];
            pol.forward(&obs, 3, &mut act, 2);
            for c in 0..n {
                let y = mlp.forward_one(&obs[c * 3..c * 3 + 3]);
                assert_eq!(&act[c * 2..c * 2 + 2], &y[..], "car {c} of {n}");
            }
        }
    }
}
