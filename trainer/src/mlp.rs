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
use halfcar_env::batch::{obs_len, ObsLayout, LANES};
use halfcar_protocol::EnvSpec;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Cars per forward tile: 16 f32, one AVX-512 register (two AVX ones). A tile of 16 lanes runs
/// in about the time of one of 8 where the vector units are 512 bits wide (the forward pass of a
/// `neuro` training run took half the CPU time with tiles of 8).
pub const TILE: usize = 16;

// a tile of the forward pass is a run of lanes of one of the env's blocks (`ObsLayout::LaneBlocks`)
const _: () = assert!(LANES % TILE == 0);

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
    /// Per network input: scale (with the env adaptation), offset.
    maps: Vec<(f32, f32)>,
}

/// Where a tile's lanes take a network parameter from: one network for all lanes (a broadcast)
/// or one network per lane ([`Population`]). Both give each lane the same operations in the same
/// order, so a car's outputs have the same bits whichever way it is computed.
trait LaneParams {
    /// Neurons per block of [`neurons`].
    const BLOCK: usize;
    fn lanes(&self, p: usize) -> [f32; TILE];
}

/// Every lane reads the same network.
struct Shared<'a>(&'a [f32]);

impl LaneParams for Shared<'_> {
    // one neuron at a time: blocks of broadcast weights LLVM compiled to scalar code with a
    // stack slot per lane (`--bench mlp`: one car 1.13 µs instead of 0.26, a 512-seed scenario
    // grid of a network 1.7× as long)
    const BLOCK: usize = 1;
    #[inline(always)]
    fn lanes(&self, p: usize) -> [f32; TILE] {
        [self.0[p]; TILE]
    }
}

/// Lane `k` reads network `k` of the tile: parameter-major, `[p][k]`.
struct PerLane<'a>(&'a [[f32; TILE]]);

impl LaneParams for PerLane<'_> {
    const BLOCK: usize = BLOCK;
    #[inline(always)]
    fn lanes(&self, p: usize) -> [f32; TILE] {
        self.0[p]
    }
}

/// Forward pass of one tile already in SoA form in `s.a[0..inputs]`; leaves the outputs in `s.a`.
#[inline(always)]
fn forward_tile_with<P: LaneParams>(shape: &MlpShape, params: &P, s: &mut Scratch) {
    let nl = shape.layers.len() - 1;
    for l in 0..nl {
        let (ni, no) = (shape.layers[l], shape.layers[l + 1]);
        let (wo, bo) = shape.layer_offsets(l);
        let act = if l + 1 == nl { shape.output } else { shape.hidden };
        let (inp, out) = (&s.a[..ni], &mut s.b[..no]);
        // the neurons in blocks: one neuron at a time is one chain of dependent adds per tile,
        // which left the core waiting on the adder's latency (the forward pass was half of a
        // `neuro` training run); a block's accumulators are independent chains that share each
        // input's load. The largest block is as many tiles as the vector registers hold
        // with room for the input and the weight.
        let mut j = 0;
        while P::BLOCK == BLOCK && no - j >= BLOCK {
            neurons::<BLOCK>(params, wo, bo, ni, j, inp, &mut out[j..j + BLOCK]);
            j += BLOCK;
        }
        while P::BLOCK > 1 && no - j >= 2 {
            neurons::<2>(params, wo, bo, ni, j, inp, &mut out[j..j + 2]);
            j += 2;
        }
        while j < no {
            neurons::<1>(params, wo, bo, ni, j, inp, &mut out[j..j + 1]);
            j += 1;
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

/// Neurons `j0..j0 + NB` of a layer (weights at `wo`, row-major, `ni` inputs; biases at `bo`) on
/// the tile `inp`, into `out`. Each lane's sum is its bias plus `w[j][i] · x[i]` in input order,
/// added one at a time: the same operations in the same order as one neuron alone, so the bits
/// do not depend on the block size.
#[inline(always)]
fn neurons<const NB: usize>(
    params: &impl LaneParams,
    wo: usize,
    bo: usize,
    ni: usize,
    j0: usize,
    inp: &[[f32; TILE]],
    out: &mut [[f32; TILE]],
) {
    let mut acc: [[f32; TILE]; NB] = std::array::from_fn(|q| params.lanes(bo + j0 + q));
    for (i, x) in inp.iter().enumerate() {
        // an index loop with a call per neuron, and the block sizes in straight-line loops: a
        // first version (a loop over `acc.iter_mut()` with the lane loop inline, the block size
        // chosen by a `match` inside a loop) kept the accumulators on the stack and went scalar
        #[allow(clippy::needless_range_loop)]
        for q in 0..NB {
            let w = params.lanes(wo + (j0 + q) * ni + i);
            madd(&mut acc[q], w, x);
        }
    }
    out[..NB].copy_from_slice(&acc);
}

/// `a += w · x` lane by lane (a multiply, then an add: no fused multiply-add, whose rounding
/// would differ from the scalar code's).
#[inline(always)]
fn madd(a: &mut [f32; TILE], w: [f32; TILE], x: &[f32; TILE]) {
    for k in 0..TILE {
        a[k] += w[k] * x[k];
    }
}

/// Neurons per block of [`neurons`]: accumulators for a block, plus an input and a weight, in
/// the vector registers (a tile is one 512-bit register with AVX-512, of which there are 32;
/// two of the 16 256-bit registers with AVX; four of the 16 128-bit ones otherwise).
const BLOCK: usize = if cfg!(target_feature = "avx512f") {
    8
} else if cfg!(target_feature = "avx") {
    4
} else {
    2
};

/// [`forward_tile_with`] of one network on every lane.
#[inline(never)]
fn forward_tile(mlp: &Mlp, s: &mut Scratch) {
    forward_tile_with(&mlp.shape, &Shared(&mlp.params), s)
}

/// [`forward_tile_with`] of one network per lane.
#[inline(never)]
fn forward_tile_per_lane(shape: &MlpShape, params: &[[f32; TILE]], s: &mut Scratch) {
    forward_tile_with(shape, &PerLane(params), s)
}

/// Writes a tile's network inputs into `a`: `a[i][l] = rows[l][inputs[i]] · sc[l] + of[l]` with
/// `(sc, of) = map(i)`, for the tile's rows (row-major, `obs_dim` channels; the lanes past the
/// last row get `0 · sc + of`, and their outputs are never stored). The gather is plain copies and
/// the affine map runs on whole tiles, with one car's multiply and add per lane (the same bits):
/// in a stand-alone copy 1.7× faster than the multiply-add inside the gather loop, which took a
/// quarter of a training run's CPU time. An 8 × 8 register transpose of the rows was no faster
/// than the copies.
#[inline(always)]
fn load_inputs(
    a: &mut [[f32; TILE]],
    rows: &[f32],
    obs_dim: usize,
    inputs: &[usize],
    map: impl Fn(usize) -> ([f32; TILE], [f32; TILE]),
) {
    let a = &mut a[..inputs.len()];
    if rows.len() < TILE * obs_dim {
        a.fill([0.0; TILE]);
    }
    for (l, row) in rows.chunks_exact(obs_dim).enumerate() {
        for (col, &c) in a.iter_mut().zip(inputs) {
            col[l] = row[c];
        }
    }
    affine_inputs(a, map);
}

/// `a[i] = a[i] · sc + of` lane by lane, `(sc, of) = map(i)`: a tile's raw inputs mapped.
#[inline(always)]
fn affine_inputs(a: &mut [[f32; TILE]], map: impl Fn(usize) -> ([f32; TILE], [f32; TILE])) {
    for (i, col) in a.iter_mut().enumerate() {
        let (sc, of) = map(i);
        for l in 0..TILE {
            col[l] = col[l] * sc[l] + of[l];
        }
    }
}

/// Writes a tile's network outputs `y` to its first `m` cars' action rows (`act_dim` channels,
/// from the tile's first car on): output `j` goes to channel `outputs[j]` as
/// `y[j] · sc + of` clipped to [−1, 1], with `(sc, of) = map(j)`.
#[inline(always)]
fn store_outputs(
    y: &[[f32; TILE]],
    actions: &mut [f32],
    m: usize,
    act_dim: usize,
    outputs: &[usize],
    map: impl Fn(usize) -> ([f32; TILE], [f32; TILE]),
) {
    for (j, &ch) in outputs.iter().enumerate() {
        let (sc, of) = map(j);
        let mut v = [0.0f32; TILE];
        for l in 0..TILE {
            v[l] = (y[j][l] * sc[l] + of[l]).clamp(-1.0, 1.0);
        }
        for (row, &v) in actions.chunks_mut(act_dim).zip(&v[..m]) {
            row[ch] = v;
        }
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
        s.maps.clear();
        s.maps.extend(
            (0..ni).map(|i| (net.in_scale[i] * adapt.get(net.inputs[i]).copied().unwrap_or(1.0), net.in_offset[i])),
        );
        let mut base = 0;
        while base < n {
            let m = (n - base).min(TILE);
            let rows = &obs[base * obs_dim..(base + m) * obs_dim];
            let maps = &s.maps;
            load_inputs(&mut s.a, rows, obs_dim, &net.inputs, |i| ([maps[i].0; TILE], [maps[i].1; TILE]));
            forward_tile(&net.mlp, s);
            store_outputs(&s.a, &mut actions[base * act_dim..], m, act_dim, &net.outputs, |j| {
                ([net.out_scale[j]; TILE], [net.out_offset[j]; TILE])
            });
            // forward_tile swapped a/b an odd or even number of times, which does not matter:
            // the inputs are rewritten into `a` each tile
            base += m;
        }
    }
}

/// Many [`NetPolicy`]s of one layout (the same networks' shapes, inputs and outputs), `k` cars
/// each, computed together: a tile's lanes are consecutive cars, each with its own policy's
/// network. Individuals on fewer roads than a tile has lanes (a scenario's event: `k` = 1; the
/// strategies' 2 and the GA's 8 roads) would otherwise fill part of a tile each. Every car gets
/// the bits its own policy's [`NetPolicy::forward`] gives (same operations in the same order per
/// lane).
pub struct Population {
    cars: usize,
    nets: Vec<LaneNets>,
    scratch: Scratch,
}

/// Network `q` of every policy, tile by tile, parameter-major within a tile.
struct LaneNets {
    shape: MlpShape,
    inputs: Vec<usize>,
    outputs: Vec<usize>,
    /// `tiles × num_params`.
    params: Vec<[f32; TILE]>,
    /// `tiles × inputs`: scale (with the env adaptation) and offset per lane.
    in_scale: Vec<[f32; TILE]>,
    in_offset: Vec<[f32; TILE]>,
    /// `tiles × outputs`.
    out_scale: Vec<[f32; TILE]>,
    out_offset: Vec<[f32; TILE]>,
}

impl Population {
    /// `policies` (after their [`Policy::reset`]) driving `k` consecutive cars each; `None` if
    /// their layouts differ or there is none.
    pub fn new(policies: &[NetPolicy], k: usize) -> Option<Self> {
        let first = policies.first()?;
        let same = |p: &NetPolicy| {
            p.nets.len() == first.nets.len()
                && p.nets
                    .iter()
                    .zip(&first.nets)
                    .all(|(a, b)| a.mlp.shape == b.mlp.shape && a.inputs == b.inputs && a.outputs == b.outputs)
        };
        if k == 0 || !policies.iter().all(same) {
            return None;
        }
        let cars = policies.len() * k;
        let tiles = cars.div_ceil(TILE);
        let nets = (0..first.nets.len())
            .map(|q| {
                let net0 = &first.nets[q];
                let (np, ni, no) = (net0.mlp.params.len(), net0.inputs.len(), net0.outputs.len());
                let mut n = LaneNets {
                    shape: net0.mlp.shape.clone(),
                    inputs: net0.inputs.clone(),
                    outputs: net0.outputs.clone(),
                    params: vec![[0.0; TILE]; tiles * np],
                    in_scale: vec![[0.0; TILE]; tiles * ni],
                    in_offset: vec![[0.0; TILE]; tiles * ni],
                    out_scale: vec![[0.0; TILE]; tiles * no],
                    out_offset: vec![[0.0; TILE]; tiles * no],
                };
                for car in 0..cars {
                    let (t, l) = (car / TILE, car % TILE);
                    let pol = &policies[car / k];
                    let net = &pol.nets[q];
                    for (p, &w) in net.mlp.params.iter().enumerate() {
                        n.params[t * np + p][l] = w;
                    }
                    for i in 0..ni {
                        let c = net.inputs[i];
                        n.in_scale[t * ni + i][l] = net.in_scale[i] * pol.adapt.get(c).copied().unwrap_or(1.0);
                        n.in_offset[t * ni + i][l] = net.in_offset[i];
                    }
                    for j in 0..no {
                        n.out_scale[t * no + j][l] = net.out_scale[j];
                        n.out_offset[t * no + j][l] = net.out_offset[j];
                    }
                }
                n
            })
            .collect();
        Some(Self { cars, nets, scratch: Scratch::default() })
    }

    /// Actions of every car, as [`NetPolicy::forward`] of each policy on its `k` cars.
    pub fn forward(&mut self, obs: &[f32], obs_dim: usize, actions: &mut [f32], act_dim: usize) {
        self.forward_in(ObsLayout::Rows, obs, obs_dim, actions, act_dim)
    }

    /// [`Population::forward`] on observations in `layout` (the same actions, to the bit).
    pub fn forward_in(&mut self, layout: ObsLayout, obs: &[f32], obs_dim: usize, actions: &mut [f32], act_dim: usize) {
        assert_eq!(obs.len(), obs_len(layout, self.cars, obs_dim), "observations of {} cars", self.cars);
        assert_eq!(actions.len(), self.cars * act_dim, "actions of {} cars", self.cars);
        let s = &mut self.scratch;
        for net in &self.nets {
            let width = net.shape.layers.iter().copied().max().unwrap();
            s.a.resize(width.max(s.a.len()), [0.0; TILE]);
            s.b.resize(width.max(s.b.len()), [0.0; TILE]);
            let (np, ni, no) = (net.shape.num_params(), net.inputs.len(), net.outputs.len());
            for t in 0..self.cars.div_ceil(TILE) {
                let base = t * TILE;
                let m = (self.cars - base).min(TILE);
                let map = |i| (net.in_scale[t * ni + i], net.in_offset[t * ni + i]);
                match layout {
                    ObsLayout::Rows => {
                        load_inputs(&mut s.a, &obs[base * obs_dim..(base + m) * obs_dim], obs_dim, &net.inputs, map)
                    }
                    ObsLayout::LaneBlocks => {
                        // the tile's lanes are a run of one block of the env's lanes
                        let block = &obs[base / LANES * LANES * obs_dim..][..LANES * obs_dim];
                        for (col, &c) in s.a.iter_mut().zip(&net.inputs) {
                            col.copy_from_slice(&block[c * LANES + base % LANES..][..TILE]);
                        }
                        affine_inputs(&mut s.a[..ni], map);
                    }
                }
                forward_tile_per_lane(&net.shape, &net.params[t * np..(t + 1) * np], s);
                store_outputs(&s.a, &mut actions[base * act_dim..], m, act_dim, &net.outputs, |j| {
                    (net.out_scale[t * no + j], net.out_offset[t * no + j])
                });
            }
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
    fn a_population_gives_each_car_its_own_policys_bits() {
        // two networks per policy (the per-axle layout), different weights, input maps and
        // env adaptation per policy, and batches that leave a tile partly empty
        let policy = |seed: usize| {
            let net = |q: usize| {
                let shape = MlpShape::new(&[3, 5, 1], Activation::Bipolar);
                let params =
                    (0..shape.num_params()).map(|i| (((i + 7 * seed + 3 * q) * 37 % 17) as f32 - 8.0) * 0.2).collect();
                let mut n = Net::plain(Mlp::new(shape, params), vec![0, 2, 1 + q], vec![q]);
                n.in_scale[1] = 1.0 + 0.1 * seed as f32;
                n.out_offset[0] = 0.05 * q as f32;
                n
            };
            let mut p = NetPolicy::new(vec![net(0), net(1)], Requirements::default(), "p");
            p.trained_scales = Some(vec![1.0, 2.0 + seed as f64, 0.5]);
            p.adapt_to(&[1.5, 2.0, 0.5]);
            p
        };
        // (9, 8): 72 cars, a second block of the env's 64 lanes
        for (npol, k) in [(1usize, 1usize), (9, 1), (3, 3), (2, 8), (5, 5), (9, 8)] {
            let mut pols: Vec<NetPolicy> = (0..npol).map(policy).collect();
            let cars = npol * k;
            let obs: Vec<f32> = (0..cars * 3).map(|i| ((i * 13 % 11) as f32 - 5.0) * 0.4).collect();
            let mut want = vec![0.0f32; cars * 2];
            for (j, p) in pols.iter_mut().enumerate() {
                p.forward(&obs[j * k * 3..(j + 1) * k * 3], 3, &mut want[j * k * 2..(j + 1) * k * 2], 2);
            }
            let mut got = vec![f32::NAN; cars * 2];
            let mut pop = Population::new(&pols, k).unwrap();
            pop.forward(&obs, 3, &mut got, 2);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&got), bits(&want), "{npol} policies × {k} cars");
            // the same observations in the env's lane blocks (padding lanes NaN: never read
            // into a stored action)
            let mut blocks = vec![f32::NAN; obs_len(ObsLayout::LaneBlocks, cars, 3)];
            for car in 0..cars {
                for ch in 0..3 {
                    blocks[(car / LANES * 3 + ch) * LANES + car % LANES] = obs[car * 3 + ch];
                }
            }
            let mut got = vec![f32::NAN; cars * 2];
            pop.forward_in(ObsLayout::LaneBlocks, &blocks, 3, &mut got, 2);
            assert_eq!(bits(&got), bits(&want), "{npol} policies × {k} cars, lane blocks");
        }
        // a different layout is refused
        let mut other = policy(0);
        other.nets[1].inputs = vec![0, 1, 2];
        assert!(Population::new(&[policy(0), other], 1).is_none());
        assert!(Population::new(&[], 1).is_none());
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
