//! `halfcar-train frf`: the frequency response (transmissibility) of a policy against a baseline;
//! see [`crate::frf`].
//!
//! ```text
//! halfcar-train frf --policy lqr --out frf-lqr
//! halfcar-train frf --policy runs/x/policy.bin --baseline skyhook --set road.speed=10 --amplitude 0.01
//! ```

use crate::frf::{log_frequencies, wheelbase_notches, write_frf, FrfOptions, CHANNELS, DEFAULT_AMPLITUDE};
use halfcar_env::Config;
use std::path::PathBuf;

/// Arguments of `halfcar-train frf`.
#[derive(clap::Args, Debug)]
pub struct FrfArgs {
    /// The policy, as in `evaluate` (a baseline name or a trained policy file).
    #[arg(long)]
    pub policy: String,
    /// The controller it is drawn against (dashed); `none` for no baseline.
    #[arg(long, default_value = "passive")]
    pub baseline: String,
    /// TOML config file: the car, the controller settings and the speed (`road.speed`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Config overrides `section.key=value` (repeatable), e.g. `--set road.speed=10`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Road amplitude, m (the default keeps the passive car linear at every frequency).
    #[arg(long, default_value_t = DEFAULT_AMPLITUDE)]
    pub amplitude: f64,
    /// Lowest frequency, Hz.
    #[arg(long, default_value_t = 0.5)]
    pub f_min: f64,
    /// Highest frequency, Hz.
    #[arg(long, default_value_t = 20.0)]
    pub f_max: f64,
    /// Frequencies, evenly spaced on a log axis.
    #[arg(long, default_value_t = 80)]
    pub points: usize,
    /// Output folder.
    #[arg(long, default_value = "frf")]
    pub out: PathBuf,
}

/// Runs the subcommand.
pub fn run(args: FrfArgs) -> anyhow::Result<()> {
    let config = Config::load(args.config.as_deref(), &args.set)?;
    if !(args.f_min > 0.0 && args.f_max > args.f_min && args.f_max <= 200.0) {
        anyhow::bail!("--f-min/--f-max: {} .. {} Hz is not a range 0 < f_min < f_max <= 200", args.f_min, args.f_max);
    }
    if !(2..=2000).contains(&args.points) {
        anyhow::bail!("--points: {} is out of range: 2 to 2000", args.points);
    }
    let opts = FrfOptions {
        policy: args.policy,
        baseline: (args.baseline != "none").then_some(args.baseline),
        config,
        amplitude: args.amplitude,
        freqs: log_frequencies(args.f_min, args.f_max, args.points),
        out: args.out,
    };
    let r = write_frf(&opts)?;
    for (name, pts) in [("policy", Some(&r.policy)), ("baseline", r.baseline.as_ref())] {
        if let Some(pts) = pts {
            let hot: Vec<String> = pts.iter().filter(|p| p.nonlinear).map(|p| format!("{:.2}", p.f_hz)).collect();
            if !hot.is_empty() {
                eprintln!(
                    "warning: the {name} lifted a tyre or hit a bump stop at {} Hz: there the curve is the response at \
                     this amplitude, not a linear one (lower --amplitude)",
                    hot.join(", ")
                );
            }
        }
    }
    for (i, (name, _, unit)) in CHANNELS.iter().enumerate() {
        let (f, g) =
            r.policy.iter().map(|p| (p.f_hz, p.gain[i])).fold((0.0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
        eprintln!("{name:<16} peak {g:.4e} {unit} at {f:.2} Hz");
    }
    let v = opts.config.road.speed;
    let notches: Vec<String> =
        wheelbase_notches(v, opts.config.vehicle.wheelbase(), args.f_max).iter().map(|f| format!("{f:.2}")).collect();
    eprintln!("wheelbase notches at {v} m/s (heave (k+1/2) V/L, pitch k V/L): {} Hz", notches.join(", "));
    for f in &r.files {
        eprintln!("wrote {}", f.display());
    }
    Ok(())
}
