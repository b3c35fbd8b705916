//! Every number of the model, with its unit and source (docs/src/model.md §3), loadable from TOML.
//!
//! A config file has the sections `[vehicle]`, `[damper]`, `[road]`, `[sim]`, `[control]` and
//! `[cost]`, plus the top-level key `observation`. Every key is optional (its default is docs/src/model.md's)
//! and unknown keys are errors. `--set section.key=value` overrides take TOML values
//! (`road.class="D"`, `road.class=D`, `cost.weights=[0.5,0.1,0.2,0.1,0.1]`).
//!
//! ```toml
//! observation = "sensors"
//! [road]
//! class = "D"
//! speed = 30.0
//! rear = "delayed"
//! [control]
//! mode = "active"
//! max_force = 2000.0
//! ```

use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

/// A configuration error; the message names the key, the value and the allowed range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A value outside its allowed range.
    #[error("{key} = {value} is out of range: {allowed}")]
    OutOfRange {
        /// `section.key`.
        key: String,
        /// The offending value, printed.
        value: String,
        /// The allowed range, in words.
        allowed: String,
    },
    /// Malformed TOML, an unknown key or a value of the wrong type.
    #[error("{0}")]
    Parse(String),
    /// A `--set` override that is not `section.key=value`.
    #[error("--set {0:?}: expected section.key=value (a TOML value, e.g. road.class=\"D\" or cost.weights=[0.2,0.2,0.2,0.2,0.2])")]
    BadOverride(String),
    /// The config file could not be read.
    #[error("cannot read config file {path}: {reason}")]
    Io {
        /// The path given.
        path: String,
        /// The OS error.
        reason: String,
    },
}

/// Vehicle masses, stiffnesses and geometry (docs/src/model.md §3; Sun, Gao & Kaynak 2011 half car).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct VehicleParams {
    /// Sprung (body) mass m_b, kg. Heavier bodies ride softer but sag more.
    pub body_mass: f64,
    /// Body pitch inertia I about the CG, kg·m².
    pub pitch_inertia: f64,
    /// Front unsprung (axle + tyre) mass m_uf, kg.
    pub front_unsprung_mass: f64,
    /// Rear unsprung mass m_ur, kg.
    pub rear_unsprung_mass: f64,
    /// Front suspension spring k_f, N/m.
    pub front_spring: f64,
    /// Rear suspension spring k_r, N/m.
    pub rear_spring: f64,
    /// Front tyre vertical stiffness k_tf, N/m.
    pub front_tyre_stiffness: f64,
    /// Rear tyre vertical stiffness k_tr, N/m.
    pub rear_tyre_stiffness: f64,
    /// Distance a from the CG to the front axle, m.
    pub cg_to_front_axle: f64,
    /// Distance b from the CG to the rear axle, m.
    pub cg_to_rear_axle: f64,
    /// Seat + passenger mass m_p, kg (assumption: 75 kg).
    pub seat_mass: f64,
    /// Seat stiffness k_p, N/m (default m_p (2π·3 Hz)²: a 3 Hz seat).
    pub seat_stiffness: f64,
    /// Seat damping c_p, N·s/m (default damping ratio 0.25).
    pub seat_damping: f64,
    /// Distance e of the seat ahead of the CG, m (negative = behind).
    pub seat_offset: f64,
    /// `unilateral` (default: the tyre pushes but never pulls, the wheel flies while its total
    /// load would be negative) or `linear` (the paper's tyre, which can pull the wheel down).
    /// docs/src/model.md §10.
    pub tyre_contact: TyreContact,
    /// Suspension travel from static equilibrium at which the bump (compression) and rebound
    /// (extension) stops engage, m (default 0.08, both directions).
    pub travel_limit: f64,
    /// Stiffness of the bump and rebound stops beyond `travel_limit`, N/m (default 150 000;
    /// 0 = no stops, the paper's suspension).
    pub bump_stop_stiffness: f64,
    /// Height h of the body's CG above the ground, m (default 0.55): under a speed profile the
    /// longitudinal acceleration a_x adds `m_b h a_x` to the pitch equation (braking pitches
    /// the nose down). No effect at constant speed.
    pub cg_height: f64,
}

/// Tyre–road contact (docs/src/model.md §10).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum TyreContact {
    /// The tyre pushes but never pulls: dynamic tyre force `min(k_t t, F_static)`.
    #[default]
    Unilateral,
    /// The paper's linear spring, which stays on the road whatever the load (docs/src/model.md §2).
    Linear,
}

impl Default for VehicleParams {
    fn default() -> Self {
        let seat_mass = 75.0;
        let seat_stiffness = seat_mass * (2.0 * std::f64::consts::PI * 3.0_f64).powi(2);
        let seat_damping = 2.0 * 0.25 * (seat_stiffness * seat_mass).sqrt();
        Self {
            body_mass: 690.0,
            pitch_inertia: 1222.0,
            front_unsprung_mass: 40.0,
            rear_unsprung_mass: 45.0,
            front_spring: 18_000.0,
            rear_spring: 22_000.0,
            front_tyre_stiffness: 200_000.0,
            rear_tyre_stiffness: 200_000.0,
            cg_to_front_axle: 1.3,
            cg_to_rear_axle: 1.5,
            seat_mass,
            seat_stiffness,
            seat_damping,
            seat_offset: 0.4,
            tyre_contact: TyreContact::Unilateral,
            travel_limit: 0.08,
            bump_stop_stiffness: 150_000.0,
            cg_height: 0.55,
        }
    }
}

impl VehicleParams {
    /// Wheelbase L = a + b, m.
    pub fn wheelbase(&self) -> f64 {
        self.cg_to_front_axle + self.cg_to_rear_axle
    }
}

/// Damper characteristic (paper Eq. 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum DamperModel {
    /// Eq. 1: `extension` coefficient when V > 0, `compression` when V < 0.
    Asymmetric,
    /// One coefficient, the mean of `extension` and `compression` (the linearised model).
    Linear,
}

/// The shock absorber.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct DamperParams {
    /// `asymmetric` (Eq. 1, default) or `linear`.
    pub model: DamperModel,
    /// Rebound (extension, V > 0) coefficient, N·s/m (Eq. 1: 2502).
    pub extension: f64,
    /// Compression (V < 0) coefficient, N·s/m (Eq. 1: 1034).
    pub compression: f64,
}

impl Default for DamperParams {
    fn default() -> Self {
        Self { model: DamperModel::Asymmetric, extension: 2502.0, compression: 1034.0 }
    }
}

impl DamperParams {
    /// Mean coefficient (extension + compression) / 2, N·s/m: 1768 for Eq. 1.
    pub fn mean(&self) -> f64 {
        0.5 * (self.extension + self.compression)
    }
    /// `(extension, compression)` coefficients actually used by the model.
    pub fn coefficients(&self) -> (f64, f64) {
        match self.model {
            DamperModel::Asymmetric => (self.extension, self.compression),
            DamperModel::Linear => (self.mean(), self.mean()),
        }
    }
}

/// ISO 8608 road class A–H.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub enum RoadClass {
    /// 16·10⁻⁶ m³
    A,
    /// 64·10⁻⁶ m³
    B,
    /// 256·10⁻⁶ m³ (the paper's road)
    C,
    /// 1024·10⁻⁶ m³
    D,
    /// 4096·10⁻⁶ m³
    E,
    /// 16384·10⁻⁶ m³
    F,
    /// 65536·10⁻⁶ m³
    G,
    /// 262144·10⁻⁶ m³
    H,
}

impl RoadClass {
    /// All classes, A to H.
    pub const ALL: [RoadClass; 8] = [
        RoadClass::A,
        RoadClass::B,
        RoadClass::C,
        RoadClass::D,
        RoadClass::E,
        RoadClass::F,
        RoadClass::G,
        RoadClass::H,
    ];
    /// Geometric mean roughness G_q(n0) of the class, m³.
    pub fn roughness(self) -> f64 {
        16e-6 * 4f64.powi(self as i32)
    }
    /// Parses "A".."H" (case-insensitive).
    pub fn parse(s: &str) -> Option<Self> {
        let s = s.trim();
        if s.len() != 1 {
            return None;
        }
        let c = s.chars().next()?.to_ascii_uppercase();
        Self::ALL.iter().copied().find(|k| format!("{k:?}").starts_with(c))
    }
}

impl fmt::Display for RoadClass {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{self:?}")
    }
}

/// How the rear wheel's road relates to the front wheel's.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum RearRoad {
    /// An independent random road (the paper's W = [w1 w2]).
    Independent,
    /// The front road L/V seconds later (one track, what a real car feels).
    Delayed,
}

/// What a road file (`road.source = "profile"` or `"crg"`) gives past either end of its data
/// (docs/src/model.md §10).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Border {
    /// The elevation at the nearest end (OpenCRG's "keep" mode; default).
    #[default]
    Hold,
    /// The data again from its start (periodic continuation; the ends should match).
    Repeat,
    /// Elevation 0 outside the data.
    Zero,
    /// A car that would drive past either end is a config error.
    Error,
}

/// Where the `preview` observation's look-ahead samples sit over the look-ahead P.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum PreviewSpacing {
    /// `road_ahead_i` is the road met in `i·P/K` s (default).
    #[default]
    Uniform,
    /// `road_ahead_i` is the road met in `(i/K)²·P` s: dense near the wheel, where an optimal
    /// preview controller's gains on the road ahead are largest (they decay with the closed-loop
    /// time constants), sparse far ahead.
    Quadratic,
}

impl PreviewSpacing {
    /// Fraction of the look-ahead of sample `i` of `k`.
    pub fn fraction(self, i: usize, k: usize) -> f64 {
        let f = i as f64 / k as f64;
        match self {
            PreviewSpacing::Uniform => f,
            PreviewSpacing::Quadratic => f * f,
        }
    }
}

/// Road input (docs/src/model.md §4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct RoadParams {
    /// ISO 8608 class "A".."H"; ignored when `roughness` is set. Default "C".
    pub class: Option<RoadClass>,
    /// G_q(n0) in m³, overriding `class`. 0 is a perfectly smooth road (the cost and the
    /// observation scales are then normalised by the class C road's passive statistics).
    pub roughness: Option<f64>,
    /// Vehicle speed V, m/s.
    pub speed: f64,
    /// `independent` (default) or `delayed` rear road.
    pub rear: RearRoad,
    /// Reference spatial frequency n0, 1/m (ISO 8608: 0.1).
    pub n0: f64,
    /// Lowest spatial frequency n00, 1/m (the filter's corner is f0 = n00·V).
    pub n00: f64,
    /// Look-ahead of the road in front of the front wheel, s (0 to 1; needs `rear = "delayed"`):
    /// the generator runs this far ahead and the `preview` observations read it. Rounded to
    /// whole physics steps. The road itself does not depend on it (same seed, same road).
    pub preview: f64,
    /// K, the road samples per group of the `preview` observation (1 to 64): K over the
    /// look-ahead and K over the wheelbase.
    pub preview_samples: u32,
    /// `uniform` (default) or `quadratic` spacing of the K look-ahead samples. Not written to
    /// the config JSON when uniform.
    #[serde(skip_serializing_if = "is_uniform")]
    pub preview_spacing: PreviewSpacing,
    /// Distinct random roads in a batch: car `i` of a batch reset with seed `s` drives stream
    /// `s + (i mod streams)`, so a batch of `P·K` cars holds P controllers on the same K roads
    /// (common random numbers, as the GA evaluates a generation). 0 (default): every car its own
    /// stream `s + i`. Not written to the config JSON when 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub streams: u64,
    /// What the road is (docs/src/model.md §10): `iso8608` (the random road of §4, default), `flat`,
    /// `profile` (a CSV file `x,z` in metres) or `crg` (an ASAM OpenCRG file).
    pub source: RoadSource,
    /// The road file of `source = "profile"` or `"crg"`. A relative path in a config file is
    /// relative to that file's folder; given with `--set` or through the API, to the working
    /// directory.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
    /// The lateral position v of the track on an OpenCRG road, m (0 = its reference line).
    pub crg_v: f64,
    /// Past either end of a road file: `hold` (default, the end elevation: OpenCRG's keep mode),
    /// `repeat`, `zero` or `error`.
    pub border: Border,
    /// Where the front tyre starts, m: x_0 of `x(t) = x_0 + ∫V dt` (on an OpenCRG road
    /// `u = reference_line_start_u + x`; on a CSV profile the file's own x).
    pub start: f64,
    /// Bumps, potholes and steps added to any source (`[[road.events]]`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub events: Vec<RoadEvent>,
    /// Piecewise-linear speed V(t): `[[t0, V0], [t1, V1], ...]` (s, m/s; t strictly increasing,
    /// V >= 0), held outside its points. Replaces `speed` when set; the cost's normalisation
    /// then uses the profile's first speed (its largest if the profile starts from rest).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub speed_profile: Vec<[f64; 2]>,
}

/// Road sources (docs/src/model.md §10).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum RoadSource {
    /// The ISO 8608 random road (docs/src/model.md §4), generated in distance.
    #[default]
    Iso8608,
    /// A perfectly flat road (events only).
    Flat,
    /// A CSV profile `x,z` (m), linear between its points.
    Profile,
    /// An ASAM OpenCRG file, the line `v = crg_v`.
    Crg,
}

impl RoadSource {
    /// Whether the road is the same function z(x) for every car (not random).
    pub fn is_deterministic(self) -> bool {
        self != RoadSource::Iso8608
    }
}

/// The kinds of [`RoadEvent`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// A cosine bump `h/2 (1 − cos(2π s/ℓ))` over `0 ≤ s ≤ ℓ`.
    Bump,
    /// The same shape downwards, `depth` deep.
    Pothole,
    /// `height` for `s ≥ 0` (a kerb; negative for a step down).
    Step,
    /// A sinusoid `h sin(2π s/ℓ)` of amplitude `height` and wavelength `length` for `s ≥ 0`, to
    /// the end of the road (the input of a frequency response: f = V/ℓ).
    Sine,
}

/// One road event at distance `at` along the track (docs/src/model.md §10), added to the source.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RoadEvent {
    /// `bump`, `pothole`, `step` or `sine`.
    pub kind: EventKind,
    /// Where it starts, m (the same x as `road.start`).
    pub at: f64,
    /// Height h of a bump or step, or the amplitude of a sine, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height: Option<f64>,
    /// Depth of a pothole, m (> 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<f64>,
    /// Length ℓ of a bump or pothole, or the wavelength of a sine, m (> 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length: Option<f64>,
}

impl RoadEvent {
    /// The event's elevation at x, m.
    #[inline]
    pub fn elevation(&self, x: f64) -> f64 {
        let s = x - self.at;
        match self.kind {
            EventKind::Step => {
                if s >= 0.0 {
                    self.height.unwrap_or(0.0)
                } else {
                    0.0
                }
            }
            EventKind::Bump | EventKind::Pothole => {
                let l = self.length.unwrap_or(0.0);
                if !(0.0..=l).contains(&s) {
                    return 0.0;
                }
                let h = match self.kind {
                    EventKind::Bump => self.height.unwrap_or(0.0),
                    _ => -self.depth.unwrap_or(0.0),
                };
                0.5 * h * (1.0 - (std::f64::consts::TAU * s / l).cos())
            }
            EventKind::Sine => {
                if s < 0.0 {
                    return 0.0;
                }
                self.height.unwrap_or(0.0) * (std::f64::consts::TAU * s / self.length.unwrap_or(1.0)).sin()
            }
        }
    }
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

fn is_uniform(v: &PreviewSpacing) -> bool {
    *v == PreviewSpacing::Uniform
}

impl Default for RoadParams {
    fn default() -> Self {
        Self {
            class: None,
            roughness: None,
            speed: 20.0,
            rear: RearRoad::Independent,
            n0: 0.1,
            n00: 0.011,
            preview: 0.0,
            preview_samples: 8,
            preview_spacing: PreviewSpacing::Uniform,
            streams: 0,
            source: RoadSource::Iso8608,
            file: None,
            crg_v: 0.0,
            border: Border::Hold,
            start: 0.0,
            events: Vec::new(),
            speed_profile: Vec::new(),
        }
    }
}

impl RoadParams {
    /// Effective G_q(n0), m³.
    pub fn gq(&self) -> f64 {
        self.roughness.unwrap_or_else(|| self.class.unwrap_or(RoadClass::C).roughness())
    }
    /// The speed the road's statistics and the cost's normalisation refer to, m/s: `speed`, or
    /// with a speed profile its first speed (its largest if it starts from rest).
    pub fn reference_speed(&self) -> f64 {
        match self.speed_profile.first() {
            None => self.speed,
            Some(&[_, v0]) if v0 > 0.0 => v0,
            Some(_) => self.speed_profile.iter().map(|p| p[1]).fold(0.0, f64::max),
        }
    }
    /// Whether the road is driven at a varying speed (`speed_profile` is set).
    pub fn has_profile(&self) -> bool {
        !self.speed_profile.is_empty()
    }
    /// Filter corner frequency f0 = n00·V at the reference speed, Hz.
    pub fn f0(&self) -> f64 {
        self.n00 * self.reference_speed()
    }
    /// Stationary road variance σ² = π G_q n0² V / (2 f0), m².
    pub fn variance(&self) -> f64 {
        std::f64::consts::PI * self.gq() * self.n0 * self.n0 * self.reference_speed() / (2.0 * self.f0())
    }
    /// One-sided temporal PSD of the filtered road at frequency f (Hz), m²/Hz:
    /// `G_q n0² V / (f² + f0²)`.
    pub fn psd(&self, f: f64) -> f64 {
        self.gq() * self.n0 * self.n0 * self.reference_speed() / (f * f + self.f0() * self.f0())
    }
    /// The look-ahead in physics steps of `dt`: `round(preview / dt)`.
    pub fn lead_steps(&self, dt: f64) -> usize {
        (self.preview / dt).round() as usize
    }
    /// ISO 8608 one-sided temporal PSD `G_q(n0) (n/n0)^-2 / V` at f = n V, m²/Hz.
    pub fn iso_psd(&self, f: f64) -> f64 {
        let n = f / self.speed;
        self.gq() * (n / self.n0).powi(-2) / self.speed
    }
}

/// Integration and episode timing (docs/src/model.md §5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct SimParams {
    /// Physics step Δt, s (RK4; 1 ms resolves the 10–12 Hz wheel hop comfortably).
    pub dt: f64,
    /// Physics steps per control period (the action is held over them).
    pub substeps: u32,
    /// Episode length, s (truncation).
    pub duration: f64,
    /// Time at the start of each episode excluded from the metrics, s.
    pub warmup: f64,
    /// The float type the batched env computes the physics in: `"f32"` (default: about twice the
    /// throughput, every docs/src/model.md figure within its tolerance, J̄ and RMS within 1e-4 of f64; the
    /// sums behind every metric stay f64) or `"f64"` (reference runs).
    pub precision: Precision,
    /// Whether the batched env keeps the docs/src/model.md §8/§10 metrics (`true`, the default): their
    /// running sums and maxima are a quarter of an f32 step. `false` for runs that read only
    /// observations, rewards and flags (RL training): those stay the same to the bit, and
    /// `metrics()` is an error that names this key.
    pub metrics: bool,
}

impl Default for SimParams {
    fn default() -> Self {
        Self { dt: 1e-3, substeps: 1, duration: 10.0, warmup: 1.0, precision: Precision::F32, metrics: true }
    }
}

/// The batched env's float type (`sim.precision`): the state, RK4, the road and the Wk filter in
/// f64 or f32; metric sums in f64 either way ([`crate::real`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// Double precision.
    F64,
    /// Single precision (the default).
    #[default]
    F32,
}

impl SimParams {
    /// Control period Δt·substeps, s.
    pub fn control_dt(&self) -> f64 {
        self.dt * self.substeps as f64
    }
    /// Control steps per episode.
    pub fn episode_steps(&self) -> u64 {
        (self.duration / self.control_dt()).round().max(1.0) as u64
    }
    /// Physics steps excluded from the metrics at the start of each episode.
    pub fn warmup_steps(&self) -> u64 {
        (self.warmup / self.dt).round() as u64
    }
}

/// What the action does (docs/src/model.md §7).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ControlMode {
    /// Actions are ignored: the passive car.
    Passive,
    /// `u_i = a_i · max_force` added to the passive strut.
    Active,
    /// The adjustable damper's average coefficient in [c_min, c_max] is commanded.
    SemiActive,
}

/// Actuator settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct ControlParams {
    /// `active` (default), `semi_active` or `passive`.
    pub mode: ControlMode,
    /// Active actuator limit F_max, N (action ±1).
    pub max_force: f64,
    /// Semi-active lowest average damping c_min, N·s/m (action −1; Eq. 2's monotone branch: 1058).
    pub min_damping: f64,
    /// Semi-active highest average damping c_max, N·s/m (action +1; Eq. 2's monotone branch: 1937).
    pub max_damping: f64,
}

impl Default for ControlParams {
    fn default() -> Self {
        Self { mode: ControlMode::Active, max_force: 1500.0, min_damping: 1058.0, max_damping: 1937.0 }
    }
}

/// Cost weights ρ1..ρ5 of paper Eq. 8 (docs/src/model.md §6).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct CostParams {
    /// ρ for body acceleration, pitch acceleration, passenger acceleration, suspension travel and
    /// dynamic tyre load; each channel is normalised by its passive mean square.
    pub weights: [f64; 5],
}

impl Default for CostParams {
    fn default() -> Self {
        Self { weights: [0.2; 5] }
    }
}

/// Which observations a car reports (each channel scaled by its passive RMS).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ObservationPreset {
    /// Body acceleration only (the paper's network input).
    Paper,
    /// Body, pitch, passenger acceleration; front/rear deflection and its rate; front/rear body
    /// corner vertical velocity (9 channels).
    Sensors,
    /// The 12 states.
    Full,
    /// `sensors` + K samples of the road ahead of the front wheel over the look-ahead + K samples
    /// of the front road over the last wheelbase (what the rear wheel meets next); needs
    /// `road.rear = "delayed"`. K = `road.preview_samples`.
    Preview,
    /// What a preview controller's state is: the 10 mechanical states and every front-road
    /// sample from the look-ahead horizon back to the rear wheel (one per physics step); needs
    /// `road.rear = "delayed"` (the `preview-lqr` baseline uses it).
    PreviewState,
    /// The 10 mechanical states + the 2K road samples of `preview`: what the preview LQR knows,
    /// sampled as sparsely as `preview` (a controller reading `sensors` cannot see the tyre
    /// deflection, the wheel's height over the road). Needs `road.rear = "delayed"`. Last in the
    /// list: policy files store the preset by its position.
    FullPreview,
}

impl ObservationPreset {
    /// Whether the env can write this observation in lane blocks
    /// ([`crate::batch::ObsLayout::LaneBlocks`]): `paper`, `sensors` and `full`.
    pub fn has_lane_blocks(self) -> bool {
        matches!(self, Self::Paper | Self::Sensors | Self::Full)
    }
}

/// Most physics steps the rear wheel may lag the front wheel on a delayed road (the history each
/// car keeps): 10 000 steps, i.e. 2.8 m at 0.28 m/s with the 1 ms default step.
pub const MAX_DELAY_STEPS: f64 = 10_000.0;

/// The whole configuration of an environment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Observation preset: `paper`, `sensors` (default), `full`, `preview`, `preview_state` or
    /// `full_preview`.
    pub observation: ObservationPreset,
    /// Vehicle.
    pub vehicle: VehicleParams,
    /// Damper.
    pub damper: DamperParams,
    /// Road.
    pub road: RoadParams,
    /// Integration and episode timing.
    pub sim: SimParams,
    /// Control mode and actuator.
    pub control: ControlParams,
    /// Cost weights.
    pub cost: CostParams,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            observation: ObservationPreset::Sensors,
            vehicle: VehicleParams::default(),
            damper: DamperParams::default(),
            road: RoadParams::default(),
            sim: SimParams::default(),
            control: ControlParams::default(),
            cost: CostParams::default(),
        }
    }
}

/// Named presets.
impl Config {
    /// docs/src/model.md §3 defaults: nonlinear damper, class C at 20 m/s, independent roads, active mode.
    pub fn paper() -> Self {
        Self::default()
    }
    /// The linearised passive car of docs/src/model.md §9's first row (C = 1768 N·s/m, independent roads).
    pub fn linear_passive() -> Self {
        let mut c = Self::default();
        c.damper.model = DamperModel::Linear;
        c.control.mode = ControlMode::Passive;
        c
    }
    /// One track: the rear wheel meets the front wheel's road L/V later.
    pub fn delayed_road() -> Self {
        let mut c = Self::default();
        c.road.rear = RearRoad::Delayed;
        c
    }
    /// Looks a preset up by name (`paper`, `default`, `linear_passive`, `delayed_road`).
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "paper" | "default" => Some(Self::paper()),
            "linear_passive" => Some(Self::linear_passive()),
            "delayed_road" => Some(Self::delayed_road()),
            _ => None,
        }
    }
}

fn de_err(e: impl fmt::Display) -> ConfigError {
    ConfigError::Parse(e.to_string().trim().replace('\n', " "))
}

/// A JSON value as TOML (`None` for `null`, which object members drop: the field's default).
fn json_to_toml(v: &serde_json::Value, path: &str) -> Result<Option<toml::Value>, ConfigError> {
    use serde_json::Value as J;
    Ok(Some(match v {
        J::Null => return Ok(None),
        J::Bool(b) => toml::Value::Boolean(*b),
        J::Number(n) => match n.as_i64() {
            Some(i) => toml::Value::Integer(i),
            None => toml::Value::Float(n.as_f64().unwrap_or(f64::NAN)),
        },
        J::String(s) => toml::Value::String(s.clone()),
        J::Array(a) => toml::Value::Array(
            a.iter()
                .enumerate()
                .map(|(i, x)| {
                    json_to_toml(x, &format!("{path}[{i}]"))?
                        .ok_or_else(|| ConfigError::Parse(format!("null is not a value in `{path}[{i}]`")))
                })
                .collect::<Result<_, _>>()?,
        ),
        J::Object(o) => {
            let mut t = toml::Table::new();
            for (k, x) in o {
                let p = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
                if let Some(x) = json_to_toml(x, &p)? {
                    t.insert(k.clone(), x);
                }
            }
            toml::Value::Table(t)
        }
    }))
}

/// Accepts `class = "C"` in any case (and rejects anything but A..H with the allowed set). A road
/// that is one track by nature (a road file, a flat road, events) gets `rear = "delayed"` unless
/// the key is given (then [`Config::validate`] refuses `independent` with the reason).
fn normalise_table(t: &mut toml::Table) -> Result<(), ConfigError> {
    if let Some(toml::Value::Table(road)) = t.get_mut("road") {
        let deterministic = matches!(road.get("source"), Some(toml::Value::String(s)) if s != "iso8608");
        let events = matches!(road.get("events"), Some(toml::Value::Array(a)) if !a.is_empty());
        if (deterministic || events) && !road.contains_key("rear") {
            road.insert("rear".into(), toml::Value::String("delayed".into()));
        }
        if let Some(v) = road.get_mut("class") {
            let s = match &*v {
                toml::Value::String(s) => s.clone(),
                other => other.to_string(),
            };
            let class = RoadClass::parse(&s).ok_or_else(|| ConfigError::OutOfRange {
                key: "road.class".into(),
                value: format!("{s:?}"),
                allowed: "one of the ISO 8608 classes \"A\"..\"H\"".into(),
            })?;
            *v = toml::Value::String(class.to_string());
        }
    }
    Ok(())
}

/// Parses a `section.key=value` override into (path, TOML value). A value that is not valid TOML
/// is taken as a bare string (`road.class=D`).
pub fn parse_override(s: &str) -> Result<(Vec<String>, toml::Value), ConfigError> {
    let (k, v) = s.split_once('=').ok_or_else(|| ConfigError::BadOverride(s.into()))?;
    let path: Vec<String> = k.trim().split('.').map(|p| p.trim().to_string()).collect();
    if path.iter().any(|p| p.is_empty()) || path.len() > 2 {
        return Err(ConfigError::BadOverride(s.into()));
    }
    let v = v.trim();
    let doc = format!("x = {v}");
    let value = match doc.parse::<toml::Table>() {
        Ok(mut t) => t.remove("x").ok_or_else(|| ConfigError::BadOverride(s.into()))?,
        Err(_) => toml::Value::String(v.to_string()),
    };
    Ok((path, value))
}

/// Applies overrides to a TOML table.
fn apply_overrides(t: &mut toml::Table, overrides: &[String]) -> Result<(), ConfigError> {
    for o in overrides {
        let (path, value) = parse_override(o)?;
        if path.len() == 1 {
            t.insert(path[0].clone(), value);
        } else {
            let sec = t.entry(path[0].clone()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
            match sec {
                toml::Value::Table(s) => {
                    s.insert(path[1].clone(), value);
                }
                _ => return Err(ConfigError::Parse(format!("`{}` is not a section", path[0]))),
            }
        }
    }
    Ok(())
}

impl Config {
    /// Parses a TOML document (missing keys take their defaults) and validates it.
    pub fn from_toml_str(s: &str) -> Result<Self, ConfigError> {
        Self::from_toml_with_overrides(s, &[])
    }

    /// Parses a TOML document, applies `--set` style overrides, then validates.
    pub fn from_toml_with_overrides(s: &str, overrides: &[String]) -> Result<Self, ConfigError> {
        let t: toml::Table = s.parse().map_err(de_err)?;
        Self::from_table_with_overrides(t, overrides)
    }

    /// Reads an optional TOML file and applies overrides. A relative `road.file` in the file is
    /// taken relative to the file's folder (one given by an override, to the working directory).
    pub fn load(path: Option<&Path>, overrides: &[String]) -> Result<Self, ConfigError> {
        let text = match path {
            Some(p) => std::fs::read_to_string(p)
                .map_err(|e| ConfigError::Io { path: p.display().to_string(), reason: e.to_string() })?,
            None => String::new(),
        };
        let dir = path.and_then(|p| p.parent()).filter(|d| !d.as_os_str().is_empty());
        let mut t: toml::Table = text.parse().map_err(de_err)?;
        if let (Some(dir), Some(toml::Value::Table(road))) = (dir, t.get_mut("road")) {
            if let Some(toml::Value::String(f)) = road.get_mut("file") {
                *f = crate::road::builtin::resolve(dir, f);
            }
        }
        Self::from_table_with_overrides(t, overrides)
    }

    /// This car and controller on another road: the `[road]` section replaced by `road` (keys
    /// it does not give take their defaults, as in a file: `rear` becomes `"delayed"` on a
    /// deterministic road) and `sim.duration` / `sim.warmup` set; the rest (vehicle, damper,
    /// control, cost, observation, `sim.dt`, `sim.substeps`) kept. Validated like a file.
    pub fn with_road(&self, road: &toml::Table, duration: f64, warmup: f64) -> Result<Self, ConfigError> {
        let mut t: toml::Table = self.to_toml().parse().map_err(de_err)?;
        t.insert("road".into(), toml::Value::Table(road.clone()));
        match t.entry("sim").or_insert_with(|| toml::Value::Table(toml::Table::new())) {
            toml::Value::Table(sim) => {
                sim.insert("duration".into(), toml::Value::Float(duration));
                sim.insert("warmup".into(), toml::Value::Float(warmup));
            }
            _ => return Err(ConfigError::Parse("`sim` is not a section".into())),
        }
        Self::from_table_with_overrides(t, &[])
    }

    fn from_table_with_overrides(mut t: toml::Table, overrides: &[String]) -> Result<Self, ConfigError> {
        apply_overrides(&mut t, overrides)?;
        normalise_table(&mut t)?;
        let c: Config = Config::deserialize(toml::Value::Table(t)).map_err(de_err)?;
        c.validate()?;
        Ok(c)
    }

    /// Parses the JSON form (the control plane's), validating it. The JSON goes through the same
    /// TOML path as config files, so a wrong value's error names its key (`in road.speed`), which
    /// serde_json's own errors (line and column) do not; `null` means "default".
    pub fn from_json_str(s: &str) -> Result<Self, ConfigError> {
        let v: serde_json::Value = serde_json::from_str(s).map_err(de_err)?;
        let mut t = match json_to_toml(&v, "")? {
            Some(toml::Value::Table(t)) => t,
            _ => return Err(ConfigError::Parse("a config must be a JSON object of sections".into())),
        };
        normalise_table(&mut t)?;
        let c: Config = Config::deserialize(toml::Value::Table(t)).map_err(de_err)?;
        c.validate()?;
        Ok(c)
    }

    /// The JSON form.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("config serialises")
    }

    /// The TOML form (every key spelled out).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("config serialises")
    }

    /// Checks every number against its physical range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        fn range(key: &str, v: f64, lo: f64, hi: f64, lo_open: bool, what: &str) -> Result<(), ConfigError> {
            let ok = v.is_finite() && (if lo_open { v > lo } else { v >= lo }) && v <= hi;
            if ok {
                Ok(())
            } else {
                Err(ConfigError::OutOfRange { key: key.into(), value: format!("{v}"), allowed: what.into() })
            }
        }
        fn pos(key: &str, v: f64, hi: f64) -> Result<(), ConfigError> {
            range(key, v, 0.0, hi, true, &format!("a finite number > 0 and <= {hi:e}"))
        }
        let v = &self.vehicle;
        pos("vehicle.body_mass", v.body_mass, 1e6)?;
        pos("vehicle.pitch_inertia", v.pitch_inertia, 1e7)?;
        pos("vehicle.front_unsprung_mass", v.front_unsprung_mass, 1e5)?;
        pos("vehicle.rear_unsprung_mass", v.rear_unsprung_mass, 1e5)?;
        pos("vehicle.front_spring", v.front_spring, 1e8)?;
        pos("vehicle.rear_spring", v.rear_spring, 1e8)?;
        pos("vehicle.front_tyre_stiffness", v.front_tyre_stiffness, 1e9)?;
        pos("vehicle.rear_tyre_stiffness", v.rear_tyre_stiffness, 1e9)?;
        pos("vehicle.cg_to_front_axle", v.cg_to_front_axle, 20.0)?;
        pos("vehicle.cg_to_rear_axle", v.cg_to_rear_axle, 20.0)?;
        pos("vehicle.seat_mass", v.seat_mass, 1e4)?;
        pos("vehicle.seat_stiffness", v.seat_stiffness, 1e8)?;
        range("vehicle.seat_damping", v.seat_damping, 0.0, 1e7, false, "a finite number >= 0 and <= 1e7")?;
        range(
            "vehicle.seat_offset",
            v.seat_offset,
            -v.cg_to_rear_axle,
            v.cg_to_front_axle,
            false,
            &format!(
                "between -cg_to_rear_axle and cg_to_front_axle: [-{}, {}] m",
                v.cg_to_rear_axle, v.cg_to_front_axle
            ),
        )?;
        range("vehicle.travel_limit", v.travel_limit, 0.0, 1.0, true, "a finite number > 0 and <= 1 m")?;
        range(
            "vehicle.bump_stop_stiffness",
            v.bump_stop_stiffness,
            0.0,
            1e9,
            false,
            "a finite number >= 0 and <= 1e9 N/m (0 = no bump stops)",
        )?;
        range("vehicle.cg_height", v.cg_height, 0.0, 5.0, false, "a finite number >= 0 and <= 5 m")?;
        range("damper.extension", self.damper.extension, 0.0, 1e7, false, "a finite number >= 0 and <= 1e7 N s/m")?;
        range("damper.compression", self.damper.compression, 0.0, 1e7, false, "a finite number >= 0 and <= 1e7 N s/m")?;
        let r = &self.road;
        if let Some(g) = r.roughness {
            range(
                "road.roughness",
                g,
                0.0,
                1.0,
                false,
                "a finite number >= 0 and <= 1 m^3 (ISO 8608 class H is 2.62e-1)",
            )?;
        }
        range("road.speed", r.speed, 0.0, 100.0, true, "a finite number > 0 and <= 100 m/s")?;
        pos("road.n0", r.n0, 10.0)?;
        pos("road.n00", r.n00, 10.0)?;
        let s = &self.sim;
        // the lower bound keeps step counts (duration / dt) far inside u64: with dt = 1e-300
        // they saturated and the error blamed sim.warmup (found by the config fuzz test)
        range(
            "sim.dt",
            s.dt,
            1e-6,
            0.01,
            false,
            "a finite number >= 1e-6 and <= 0.01 s (RK4 needs ~20 steps per wheel-hop period)",
        )?;
        if s.substeps == 0 || s.substeps > 10_000 {
            return Err(ConfigError::OutOfRange {
                key: "sim.substeps".into(),
                value: s.substeps.to_string(),
                allowed: "an integer in [1, 10000]".into(),
            });
        }
        range(
            "sim.duration",
            s.duration,
            s.control_dt() * 0.5,
            1e6,
            false,
            &format!("at least one control period ({} s) and at most 1e6 s", s.control_dt()),
        )?;
        range(
            "sim.warmup",
            s.warmup,
            0.0,
            s.duration,
            false,
            &format!("between 0 and sim.duration ({} s)", s.duration),
        )?;
        // the batched kernel counts an episode's physics steps (and one control period past its
        // end) in 32 bits
        if (s.episode_steps() + 1) * s.substeps as u64 > u32::MAX as u64 {
            return Err(ConfigError::OutOfRange {
                key: "sim.duration".into(),
                value: s.duration.to_string(),
                allowed: format!(
                    "at most {} physics steps per episode (sim.duration / sim.dt, with sim.dt = {} s)",
                    u32::MAX as u64 - s.substeps as u64,
                    s.dt
                ),
            });
        }
        if s.warmup_steps() >= (s.duration / s.dt).round() as u64 {
            return Err(ConfigError::OutOfRange {
                key: "sim.warmup".into(),
                value: s.warmup.to_string(),
                allowed: format!("shorter than sim.duration ({} s) so that some samples are measured", s.duration),
            });
        }
        self.validate_track()?;
        // the delayed rear road keeps wheelbase / (speed · dt) past front-road samples per car:
        // bounded, so that no config can make an env allocate without limit (80 KB per car here)
        // with a speed profile the delay varies (the road checks it over the episode); a
        // deterministic road keeps no history (its rear wheel reads the road's table)
        let delay = if r.has_profile() || r.source.is_deterministic() {
            0.0
        } else {
            self.vehicle.wheelbase() / (self.road.speed * s.dt)
        };
        if self.road.rear == RearRoad::Delayed && (delay.is_nan() || delay > MAX_DELAY_STEPS) {
            return Err(ConfigError::OutOfRange {
                key: "road.speed".into(),
                value: self.road.speed.to_string(),
                allowed: format!(
                    "with road.rear = \"delayed\", at least wheelbase / (sim.dt · {MAX_DELAY_STEPS}) = {} m/s \
                     (the rear wheel's delay is kept as at most {MAX_DELAY_STEPS} steps)",
                    self.vehicle.wheelbase() / (s.dt * MAX_DELAY_STEPS)
                ),
            });
        }
        range("road.preview", r.preview, 0.0, 1.0, false, "a finite number >= 0 and <= 1 s")?;
        if r.preview_samples == 0 || r.preview_samples > 64 {
            return Err(ConfigError::OutOfRange {
                key: "road.preview_samples".into(),
                value: r.preview_samples.to_string(),
                allowed: "an integer in [1, 64]".into(),
            });
        }
        let needs_track = r.preview > 0.0
            || matches!(
                self.observation,
                ObservationPreset::Preview | ObservationPreset::PreviewState | ObservationPreset::FullPreview
            );
        if needs_track && r.rear != RearRoad::Delayed {
            let key = if r.preview > 0.0 { "road.preview" } else { "observation" };
            let value = if r.preview > 0.0 { r.preview.to_string() } else { format!("{:?}", self.observation) };
            return Err(ConfigError::OutOfRange {
                key: key.into(),
                value,
                allowed: "road preview needs road.rear = \"delayed\" (the road ahead is the road the car will \
                          drive; an independent rear road has no such history)"
                    .into(),
            });
        }
        // the history grows by the look-ahead: keep the same bound on what a car stores
        #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN must fail this check
        if r.rear == RearRoad::Delayed && !(r.preview / s.dt + delay <= MAX_DELAY_STEPS) {
            return Err(ConfigError::OutOfRange {
                key: "road.preview".into(),
                value: r.preview.to_string(),
                allowed: format!(
                    "at most {} s with sim.dt = {} (look-ahead plus wheelbase delay are kept as at most \
                     {MAX_DELAY_STEPS} steps)",
                    ((MAX_DELAY_STEPS - delay) * s.dt).max(0.0),
                    s.dt
                ),
            });
        }
        if needs_track && (r.source.is_deterministic() || !r.events.is_empty() || r.has_profile()) {
            let (key, value) = if r.has_profile() {
                ("road.speed_profile", format!("{:?}", r.speed_profile))
            } else if r.source.is_deterministic() {
                ("road.source", format!("{:?}", r.source).to_lowercase())
            } else {
                ("road.events", format!("{} events", r.events.len()))
            };
            return Err(ConfigError::OutOfRange {
                key: key.into(),
                value,
                allowed: "road preview (road.preview > 0 or a preview observation) only on the random road \
                          (road.source = \"iso8608\") at a constant road.speed without road.events: the look-ahead \
                          reads the random road's history"
                    .into(),
            });
        }
        let c = &self.control;
        range("control.max_force", c.max_force, 0.0, 1e6, false, "a finite number >= 0 and <= 1e6 N")?;
        range("control.min_damping", c.min_damping, 0.0, 1e7, false, "a finite number >= 0 and <= 1e7 N s/m")?;
        range(
            "control.max_damping",
            c.max_damping,
            c.min_damping,
            1e7,
            false,
            &format!("a finite number >= control.min_damping ({}) and <= 1e7 N s/m", c.min_damping),
        )?;
        for (i, w) in self.cost.weights.iter().enumerate() {
            range(&format!("cost.weights[{i}]"), *w, 0.0, 1e6, false, "a finite number >= 0 and <= 1e6")?;
        }
        if self.cost.weights.iter().sum::<f64>() <= 0.0 {
            return Err(ConfigError::OutOfRange {
                key: "cost.weights".into(),
                value: format!("{:?}", self.cost.weights),
                allowed: "at least one weight > 0".into(),
            });
        }
        Ok(())
    }
}

impl Config {
    /// The keys of docs/src/model.md §10's road: sources, file, events, speed profile, rear relation.
    fn validate_track(&self) -> Result<(), ConfigError> {
        let r = &self.road;
        let bad = |key: &str, value: String, allowed: &str| -> Result<(), ConfigError> {
            Err(ConfigError::OutOfRange { key: key.into(), value, allowed: allowed.into() })
        };
        let finite = |key: &str, v: f64, lim: f64| -> Result<(), ConfigError> {
            if v.is_finite() && v.abs() <= lim {
                Ok(())
            } else {
                bad(key, v.to_string(), &format!("a finite number in [-{lim:e}, {lim:e}] m"))
            }
        };
        finite("road.crg_v", r.crg_v, 1e4)?;
        finite("road.start", r.start, 1e7)?;
        match (r.source, &r.file) {
            (RoadSource::Profile | RoadSource::Crg, None) => {
                return bad(
                    "road.file",
                    "(not set)".into(),
                    &format!(
                        "the path of the {} file that road.source = \"{}\" reads",
                        if r.source == RoadSource::Crg { "OpenCRG" } else { "CSV x,z" },
                        if r.source == RoadSource::Crg { "crg" } else { "profile" }
                    ),
                )
            }
            (RoadSource::Iso8608 | RoadSource::Flat, Some(f)) => {
                return bad(
                    "road.file",
                    format!("{f:?}"),
                    "only with road.source = \"profile\" or \"crg\" (set the source, or remove the file)",
                )
            }
            (_, Some(f)) if f.is_empty() => return bad("road.file", "\"\"".into(), "a file path"),
            _ => {}
        }
        for (i, e) in r.events.iter().enumerate() {
            let key = |k: &str| format!("road.events[{i}].{k}");
            finite(&key("at"), e.at, 1e7)?;
            let (need, refuse): (&[&str], &[&str]) = match e.kind {
                EventKind::Bump => (&["height", "length"], &["depth"]),
                EventKind::Pothole => (&["depth", "length"], &["height"]),
                EventKind::Step => (&["height"], &["depth", "length"]),
                EventKind::Sine => (&["height", "length"], &["depth"]),
            };
            let get = |k: &str| match k {
                "height" => e.height,
                "depth" => e.depth,
                _ => e.length,
            };
            let kind = format!("{:?}", e.kind).to_lowercase();
            for k in need {
                match get(k) {
                    None => return bad(&key(k), "(not set)".into(), &format!("required for kind = \"{kind}\"")),
                    Some(v) if *k == "height" => {
                        if !(v.is_finite() && v.abs() <= 1.0) {
                            return bad(&key(k), v.to_string(), "a finite number in [-1, 1] m");
                        }
                    }
                    Some(v) => {
                        if !(v.is_finite() && v > 0.0 && v <= 1e4) {
                            return bad(&key(k), v.to_string(), "a finite number > 0 and <= 1e4 m");
                        }
                    }
                }
            }
            for k in refuse {
                if let Some(v) = get(k) {
                    return bad(
                        &key(k),
                        v.to_string(),
                        &format!("not a key of kind = \"{kind}\" (it takes {})", need.join(" and ")),
                    );
                }
            }
        }
        if (r.source.is_deterministic() || !r.events.is_empty()) && r.rear == RearRoad::Independent {
            return bad(
                "road.rear",
                "\"independent\"".into(),
                "\"delayed\" (the default here): on a road file, a flat road or with road.events the rear wheel \
                 meets the front wheel's road L metres later; an independent rear road exists only for the \
                 random road without events",
            );
        }
        let p = &r.speed_profile;
        for (i, pt) in p.iter().enumerate() {
            let [t, v] = *pt;
            if !(t.is_finite() && t.abs() <= 1e6) {
                return bad(&format!("road.speed_profile[{i}][0]"), t.to_string(), "a finite time in [-1e6, 1e6] s");
            }
            if !(v.is_finite() && (0.0..=100.0).contains(&v)) {
                return bad(&format!("road.speed_profile[{i}][1]"), v.to_string(), "a speed >= 0 and <= 100 m/s");
            }
            if i > 0 && t <= p[i - 1][0] {
                return bad(
                    &format!("road.speed_profile[{i}][0]"),
                    t.to_string(),
                    &format!("a time after the previous point's {} s (times strictly increasing)", p[i - 1][0]),
                );
            }
        }
        if r.has_profile() && r.reference_speed() <= 0.0 {
            return bad("road.speed_profile", format!("{p:?}"), "a profile with some speed > 0 (the car must move)");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_match_model_md() {
        let c = Config::default();
        assert_eq!(c.vehicle.body_mass, 690.0);
        assert!((c.vehicle.seat_stiffness - 26_648.0).abs() < 1.0, "{}", c.vehicle.seat_stiffness);
        assert!((c.vehicle.seat_damping - 706.9).abs() < 0.1, "{}", c.vehicle.seat_damping);
        assert_eq!(c.damper.mean(), 1768.0);
        assert_eq!(c.road.gq(), 256e-6);
        assert!((c.road.f0() - 0.22).abs() < 1e-12);
        c.validate().unwrap();
    }

    #[test]
    fn road_classes() {
        assert_eq!(RoadClass::A.roughness(), 16e-6);
        assert_eq!(RoadClass::H.roughness(), 262144e-6);
        assert_eq!(RoadClass::parse("d"), Some(RoadClass::D));
        assert_eq!(RoadClass::parse("Z"), None);
    }

    #[test]
    fn toml_and_overrides() {
        let c = Config::from_toml_with_overrides(
            "[road]\nspeed = 30.0\n",
            &[
                "road.class=\"D\"".into(),
                "cost.weights=[0.5,0.1,0.2,0.1,0.1]".into(),
                "control.mode=semi_active".into(),
            ],
        )
        .unwrap();
        assert_eq!(c.road.speed, 30.0);
        assert_eq!(c.road.class, Some(RoadClass::D));
        assert_eq!(c.cost.weights, [0.5, 0.1, 0.2, 0.1, 0.1]);
        assert_eq!(c.control.mode, ControlMode::SemiActive);
        let c = Config::from_toml_with_overrides("", &["road.class=d".into(), "observation=full".into()]).unwrap();
        assert_eq!(c.road.class, Some(RoadClass::D));
        assert_eq!(c.observation, ObservationPreset::Full);
        // integers are accepted where floats are expected
        let c = Config::from_toml_with_overrides("", &["road.speed=25".into()]).unwrap();
        assert_eq!(c.road.speed, 25.0);
    }

    #[test]
    fn json_round_trip() {
        let mut c = Config::delayed_road();
        c.road.class = Some(RoadClass::B);
        let back = Config::from_json_str(&c.to_json()).unwrap();
        assert_eq!(back, c);
        // the TOML writer rounds the last digit of some floats: compare through JSON-exact values
        c.vehicle.seat_stiffness = 26648.0;
        let back = Config::from_toml_str(&c.to_toml()).unwrap();
        assert_eq!(back, c);
    }

    fn err(toml: &str, overrides: &[&str]) -> String {
        let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        Config::from_toml_with_overrides(toml, &o).unwrap_err().to_string()
    }

    #[test]
    fn every_error_names_key_value_and_range() {
        let e = err("[vehicle]\nbody_mas = 3.0\n", &[]);
        assert!(e.contains("body_mas") && e.contains("body_mass"), "{e}");
        let e = err("[vehicl]\nbody_mass = 3.0\n", &[]);
        assert!(e.contains("vehicl"), "{e}");
        let e = err("", &["vehicle.body_mass=-1"]);
        assert!(e.contains("vehicle.body_mass") && e.contains("-1") && e.contains("> 0"), "{e}");
        let e = err("", &["road.class=Q"]);
        assert!(e.contains("road.class") && e.contains("Q") && e.contains("A"), "{e}");
        let e = err("", &["road.speed=0"]);
        assert!(e.contains("road.speed") && e.contains("> 0"), "{e}");
        let e = err("", &["road.rear=sideways"]);
        assert!(e.contains("sideways") && e.contains("independent"), "{e}");
        let e = err("", &["sim.dt=0.5"]);
        assert!(e.contains("sim.dt") && e.contains("0.5"), "{e}");
        let e = err("", &["sim.substeps=0"]);
        assert!(e.contains("sim.substeps") && e.contains("[1, 10000]"), "{e}");
        let e = err("", &["sim.warmup=20"]);
        assert!(e.contains("sim.warmup") && e.contains("20"), "{e}");
        let e = err("", &["control.mode=rocket"]);
        assert!(e.contains("rocket") && e.contains("semi_active"), "{e}");
        let e = err("", &["control.max_damping=100"]);
        assert!(e.contains("control.max_damping") && e.contains("min_damping"), "{e}");
        let e = err("", &["cost.weights=[1,2]"]);
        assert!(e.contains("weights"), "{e}");
        let e = err("", &["cost.weights=[0,0,0,0,0]"]);
        assert!(e.contains("cost.weights") && e.contains("> 0"), "{e}");
        let e = err("", &["cost.weights=[1,1,1,1,-1]"]);
        assert!(e.contains("cost.weights[4]"), "{e}");
        let e = err("", &["vehicle.seat_offset=3"]);
        assert!(e.contains("vehicle.seat_offset") && e.contains("1.3"), "{e}");
        let e = err("", &["noequals"]);
        assert!(e.contains("noequals") && e.contains("section.key=value"), "{e}");
        let e = err("", &["damper.model=cubic"]);
        assert!(e.contains("cubic") && e.contains("asymmetric"), "{e}");
        let e = err("", &["road.roughness=2"]);
        assert!(e.contains("road.roughness"), "{e}");
        let e = err("this is not toml", &[]);
        assert!(!e.is_empty());
        let e = err("", &["observation=camera"]);
        assert!(e.contains("camera") && e.contains("sensors"), "{e}");
        let e = Config::load(Some(Path::new("/nonexistent/halfcar.toml")), &[]).unwrap_err().to_string();
        assert!(e.contains("/nonexistent/halfcar.toml"), "{e}");
        let e = Config::from_json_str("{\"road\": {\"speed\": -3}}").unwrap_err().to_string();
        assert!(e.contains("road.speed"), "{e}");
    }
}
