//! FMI 2.0 Co-Simulation export: what an FMU of this project holds and how it behaves.
//!
//! An FMU is a zip archive with `modelDescription.xml`, the shared library
//! `binaries/linux64/<modelIdentifier>.so` (or the platform's: [`platform`]) that implements FMI's C functions, `resources/` and
//! `documentation/`. Both FMUs of the project (the plant, [`plant`], exported by `halfcar-env
//! export-fmu`; trained or baseline controllers, exported by `halfcar-train export-fmu`) carry
//! the same library, built from the crate `halfcar-fmu` (`libhalfcar_fmu.so`): it reads
//! `resources/halfcar.json` ([`Resources`]) at `fmi2Instantiate` and runs a [`Slave`] of the kind
//! written there. The env crate owns the [`Slave`] trait, the plant, the description and the
//! archive; the trainer crate the controller; `halfcar-fmu` only the C ABI and FMI's state
//! machine, so that the env crate never depends on the trainer.
//!
//! Value references are positions in the variable list ([`Description::variables`]), which the
//! export and the instantiated slave compute with the same function.

pub mod plant;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// FMI 2.0 causality of a variable.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Causality {
    /// Set before initialisation (`variability = "fixed"`).
    Parameter,
    /// Set by the importer at communication points.
    Input,
    /// Computed by the FMU.
    Output,
}

/// FMI 2.0 variability of a variable.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variability {
    /// Fixed after initialisation (parameters).
    Fixed,
    /// Changes only at communication points.
    Discrete,
    /// Changes continuously in time.
    Continuous,
}

/// One scalar real variable of an FMU.
#[derive(Clone, Debug, PartialEq)]
pub struct Variable {
    /// Name (a config key such as `vehicle.body_mass` for parameters).
    pub name: String,
    /// Causality.
    pub causality: Causality,
    /// Variability.
    pub variability: Variability,
    /// Unit (one of [`UNITS`]; empty for dimensionless).
    pub unit: &'static str,
    /// One line for people.
    pub description: String,
    /// Start value (parameters and inputs).
    pub start: Option<f64>,
}

impl Variable {
    /// A fixed parameter with its start value.
    pub fn parameter(name: impl Into<String>, unit: &'static str, description: impl Into<String>, start: f64) -> Self {
        let (name, description) = (name.into(), description.into());
        Self {
            name,
            causality: Causality::Parameter,
            variability: Variability::Fixed,
            unit,
            description,
            start: Some(start),
        }
    }
    /// An input with its start value.
    pub fn input(
        name: impl Into<String>,
        variability: Variability,
        unit: &'static str,
        description: impl Into<String>,
        start: f64,
    ) -> Self {
        let (name, description) = (name.into(), description.into());
        Self { name, causality: Causality::Input, variability, unit, description, start: Some(start) }
    }
    /// An output.
    pub fn output(
        name: impl Into<String>,
        variability: Variability,
        unit: &'static str,
        description: impl Into<String>,
    ) -> Self {
        let (name, description) = (name.into(), description.into());
        Self { name, causality: Causality::Output, variability, unit, description, start: None }
    }
}

/// The units the FMUs use, with their SI base-unit exponents `(kg, m, s, rad)` and factor.
pub const UNITS: [(&str, [i32; 4], f64); 14] = [
    ("m", [0, 1, 0, 0], 1.0),
    ("m/s", [0, 1, -1, 0], 1.0),
    ("m/s2", [0, 1, -2, 0], 1.0),
    ("rad", [0, 0, 0, 1], 1.0),
    ("rad/s", [0, 0, -1, 1], 1.0),
    ("rad/s2", [0, 0, -2, 1], 1.0),
    ("deg", [0, 0, 0, 1], std::f64::consts::PI / 180.0),
    ("N", [1, 1, -2, 0], 1.0),
    ("N/m", [1, 0, -2, 0], 1.0),
    ("N.s/m", [1, 0, -1, 0], 1.0),
    ("N.m", [1, 2, -2, 0], 1.0),
    ("kg", [1, 0, 0, 0], 1.0),
    ("kg.m2", [1, 2, 0, 0], 1.0),
    ("s", [0, 0, 1, 0], 1.0),
];

/// Unit and description of an observation channel or state by its `obs_names` name.
pub fn channel_unit(name: &str) -> (&'static str, &'static str) {
    match name {
        "body_acc" => ("m/s2", "body vertical acceleration at the CG"),
        "pitch_acc" => ("rad/s2", "body pitch acceleration (nose up +)"),
        "passenger_acc" => ("m/s2", "passenger (seat mass) vertical acceleration"),
        "front_travel" => ("m", "front suspension travel d_f (extension +)"),
        "rear_travel" => ("m", "rear suspension travel d_r (extension +)"),
        "front_travel_rate" => ("m/s", "front strut extension rate"),
        "rear_travel_rate" => ("m/s", "rear strut extension rate"),
        "front_body_velocity" => ("m/s", "body vertical velocity above the front axle"),
        "rear_body_velocity" => ("m/s", "body vertical velocity above the rear axle"),
        "z_p" => ("m", "passenger displacement from static equilibrium"),
        "z_b" => ("m", "body displacement at the CG"),
        "theta" => ("rad", "body pitch (nose up +)"),
        "z_uf" => ("m", "front unsprung mass displacement"),
        "z_ur" => ("m", "rear unsprung mass displacement"),
        "zdot_p" => ("m/s", "passenger velocity"),
        "zdot_b" => ("m/s", "body velocity at the CG"),
        "thetadot" => ("rad/s", "pitch rate"),
        "zdot_uf" => ("m/s", "front unsprung mass velocity"),
        "zdot_ur" => ("m/s", "rear unsprung mass velocity"),
        "q_f" => ("m", "road elevation under the front tyre"),
        "q_r" => ("m", "road elevation under the rear tyre"),
        _ => ("", "observation channel"),
    }
}

/// What a `modelDescription.xml` says.
#[derive(Clone, Debug)]
pub struct Description {
    /// `modelName`.
    pub model_name: String,
    /// `modelIdentifier`: the library's file name without `.so`.
    pub model_identifier: String,
    /// `description`.
    pub description: String,
    /// `guid`, `{8-4-4-4-12}` hex ([`guid`]).
    pub guid: String,
    /// The variables; value reference = position.
    pub variables: Vec<Variable>,
    /// Default experiment `(startTime, stopTime, stepSize)`, s.
    pub experiment: (f64, f64, f64),
    /// `canInterpolateInputs`: the FMU reads `fmi2SetRealInputDerivatives`.
    pub can_interpolate_inputs: bool,
    /// Whether the outputs at a communication point depend on the inputs set at that point
    /// (direct feedthrough: the controller) or only on earlier ones (the plant).
    pub direct_feedthrough: bool,
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// A real number as FMI's XML wants it (round-trip exact).
fn xml_real(v: f64) -> String {
    if v == v.trunc() && v.abs() < 1e15 {
        format!("{v:.1}")
    } else {
        format!("{v:e}")
    }
}

impl Description {
    /// `modelDescription.xml`.
    pub fn xml(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
        let _ = writeln!(
            s,
            r#"<fmiModelDescription fmiVersion="2.0" modelName="{}" guid="{}" description="{}" generationTool="halfcar {}" variableNamingConvention="flat" numberOfEventIndicators="0">"#,
            xml_escape(&self.model_name),
            self.guid,
            xml_escape(&self.description),
            env!("CARGO_PKG_VERSION")
        );
        let _ = writeln!(
            s,
            r#"  <CoSimulation modelIdentifier="{}" needsExecutionTool="false" canHandleVariableCommunicationStepSize="true" canInterpolateInputs="{}" maxOutputDerivativeOrder="0" canRunAsynchronuously="false" canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false"/>"#,
            self.model_identifier, self.can_interpolate_inputs
        );
        let used: Vec<&str> =
            UNITS.iter().map(|u| u.0).filter(|u| self.variables.iter().any(|v| v.unit == *u)).collect();
        if !used.is_empty() {
            s.push_str("  <UnitDefinitions>\n");
            for (name, e, factor) in UNITS.iter().filter(|u| used.contains(&u.0)) {
                let mut attrs = String::new();
                for (k, v) in ["kg", "m", "s", "rad"].iter().zip(e) {
                    if *v != 0 {
                        let _ = write!(attrs, r#" {k}="{v}""#);
                    }
                }
                if *factor != 1.0 {
                    let _ = write!(attrs, r#" factor="{}""#, xml_real(*factor));
                }
                let _ = writeln!(s, r#"    <Unit name="{name}"><BaseUnit{attrs}/></Unit>"#);
            }
            s.push_str("  </UnitDefinitions>\n");
        }
        s.push_str("  <LogCategories>\n");
        for (c, d) in LOG_CATEGORIES {
            let _ = writeln!(s, r#"    <Category name="{c}" description="{d}"/>"#);
        }
        s.push_str("  </LogCategories>\n");
        let (t0, t1, h) = self.experiment;
        let _ = writeln!(
            s,
            r#"  <DefaultExperiment startTime="{}" stopTime="{}" stepSize="{}"/>"#,
            xml_real(t0),
            xml_real(t1),
            xml_real(h)
        );
        s.push_str("  <ModelVariables>\n");
        for (vr, v) in self.variables.iter().enumerate() {
            let causality = match v.causality {
                Causality::Parameter => "parameter",
                Causality::Input => "input",
                Causality::Output => "output",
            };
            let variability = match v.variability {
                Variability::Fixed => "fixed",
                Variability::Discrete => "discrete",
                Variability::Continuous => "continuous",
            };
            let initial = match v.causality {
                Causality::Parameter => r#" initial="exact""#,
                Causality::Input => "",
                Causality::Output => r#" initial="calculated""#,
            };
            let _ = writeln!(
                s,
                r#"    <!-- {} --><ScalarVariable name="{}" valueReference="{vr}" description="{}" causality="{causality}" variability="{variability}"{initial}>"#,
                vr + 1,
                xml_escape(&v.name),
                xml_escape(&v.description)
            );
            let mut attrs = String::new();
            if !v.unit.is_empty() {
                let _ = write!(attrs, r#" unit="{}""#, v.unit);
            }
            if let Some(x) = v.start {
                let _ = write!(attrs, r#" start="{}""#, xml_real(x));
            }
            let _ = writeln!(s, "      <Real{attrs}/>\n    </ScalarVariable>");
        }
        s.push_str("  </ModelVariables>\n  <ModelStructure>\n    <Outputs>\n");
        let index = |c: Causality| -> Vec<usize> {
            self.variables.iter().enumerate().filter(|(_, v)| v.causality == c).map(|(i, _)| i + 1).collect()
        };
        let (outputs, inputs, params) =
            (index(Causality::Output), index(Causality::Input), index(Causality::Parameter));
        let list = |v: &[usize]| v.iter().map(|i| i.to_string()).collect::<Vec<_>>().join(" ");
        let kinds = |n: usize| vec!["dependent"; n].join(" ");
        for o in &outputs {
            if self.direct_feedthrough {
                let _ = writeln!(
                    s,
                    r#"      <Unknown index="{o}" dependencies="{}" dependenciesKind="{}"/>"#,
                    list(&inputs),
                    kinds(inputs.len())
                );
            } else {
                let _ = writeln!(s, r#"      <Unknown index="{o}" dependencies=""/>"#);
            }
        }
        s.push_str("    </Outputs>\n    <InitialUnknowns>\n");
        let known: Vec<usize> = {
            let mut k = inputs.clone();
            k.extend(&params);
            k.sort();
            k
        };
        for o in &outputs {
            let _ = writeln!(
                s,
                r#"      <Unknown index="{o}" dependencies="{}" dependenciesKind="{}"/>"#,
                list(&known),
                kinds(known.len())
            );
        }
        s.push_str("    </InitialUnknowns>\n  </ModelStructure>\n</fmiModelDescription>\n");
        s
    }

    /// A documentation page (`documentation/index.html`): what the FMU is, its variables and
    /// `notes` (HTML paragraphs) on its behaviour.
    pub fn documentation(&self, notes: &str) -> String {
        let mut s = format!(
            "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{0}</title>\n<style>body{{font-family:sans-serif;max-width:60em}}td,th{{padding:2px 8px;text-align:left}}</style></head><body>\n<h1>{0}</h1>\n<p>{1}</p>\n{notes}\n",
            xml_escape(&self.model_name),
            xml_escape(&self.description)
        );
        let (t0, t1, h) = self.experiment;
        let _ = writeln!(
            s,
            "<p>FMI 2.0 Co-Simulation, model identifier <code>{}</code>, GUID <code>{}</code>. Default experiment: {t0} s to {t1} s, communication step {h} s.</p>",
            self.model_identifier, self.guid
        );
        s.push_str("<h2>Variables</h2>\n<table>\n<tr><th>vr</th><th>name</th><th>causality</th><th>unit</th><th>start</th><th>description</th></tr>\n");
        for (vr, v) in self.variables.iter().enumerate() {
            let c = match v.causality {
                Causality::Parameter => "parameter",
                Causality::Input => "input",
                Causality::Output => "output",
            };
            let start = v.start.map(|x| x.to_string()).unwrap_or_default();
            let _ = writeln!(
                s,
                "<tr><td>{vr}</td><td><code>{}</code></td><td>{c}</td><td>{}</td><td>{start}</td><td>{}</td></tr>",
                xml_escape(&v.name),
                v.unit,
                xml_escape(&v.description)
            );
        }
        s.push_str("</table>\n</body></html>\n");
        s
    }
}

impl Description {
    /// The exporters' one-line summary of the FMU written to `out`.
    pub fn summary(&self, out: &Path) -> String {
        let count = |c| self.variables.iter().filter(|v| v.causality == c).count();
        format!(
            "wrote {} ({}: {} inputs, {} outputs, {} parameters, step {} s)",
            out.display(),
            self.model_name,
            count(Causality::Input),
            count(Causality::Output),
            count(Causality::Parameter),
            self.experiment.2
        )
    }
}

/// Variable `vr` of `vars`, or the error naming the range of value references.
pub fn variable(vars: &[Variable], vr: usize) -> Result<&Variable, String> {
    vars.get(vr).ok_or_else(|| format!("value reference {vr} does not exist (0..{})", vars.len()))
}

/// `Ok` when `vr` is a parameter or an input of `vars` (what `fmi2SetReal` may set).
pub fn check_settable(vars: &[Variable], vr: usize) -> Result<(), String> {
    let v = variable(vars, vr)?;
    if v.causality == Causality::Output {
        return Err(format!("{} (vr {vr}) is an output: it cannot be set", v.name));
    }
    Ok(())
}

/// The config of a slave: the exported `toml` with each parameter whose value differs from its
/// start as an override `KEY=VALUE` (parameters are named by their config keys).
pub fn configure(toml: &str, vars: &[Variable], values: &[f64]) -> Result<crate::Config, String> {
    let overrides: Vec<String> = vars
        .iter()
        .zip(values)
        .filter(|(v, x)| v.causality == Causality::Parameter && v.start.map(f64::to_bits) != Some(x.to_bits()))
        .map(|(v, x)| format!("{}={x:?}", v.name))
        .collect();
    crate::Config::from_toml_with_overrides(toml, &overrides).map_err(|e| format!("parameters: {e}"))
}

/// The log categories the FMUs report under (`fmi2SetDebugLogging`).
pub const LOG_CATEGORIES: [(&str, &str); 3] = [
    ("logStatusError", "errors: bad input, calls out of FMI's order, a config the model refuses"),
    ("logStatusWarning", "warnings"),
    ("logAll", "everything, including each call's arguments"),
];

/// A deterministic GUID of `bytes` (two 64-bit FNV-1a hashes, formatted as a UUID): the same
/// FMU contents give the same GUID.
pub fn guid(bytes: &[u8]) -> String {
    let fnv = |seed: u64| {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325 ^ seed;
        for b in bytes {
            h ^= *b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        h
    };
    let (a, b) = (fnv(0), fnv(0x9e37_79b9_7f4a_7c15));
    format!(
        "{{{:08x}-{:04x}-{:04x}-{:04x}-{:012x}}}",
        a >> 32,
        (a >> 16) & 0xffff,
        a & 0xffff,
        b >> 48,
        b & 0xffff_ffff_ffff
    )
}

/// `resources/halfcar.json`: what the library instantiates.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Resources {
    /// `"plant"` or `"controller"`.
    pub kind: String,
    /// The GUID of the model description (checked at `fmi2Instantiate`).
    pub guid: String,
    /// The config (TOML) the FMU was exported with; parameters override its keys.
    pub config_toml: String,
    /// Controllers: the policy spec (a baseline name) or the file name of a policy in
    /// `resources/`.
    pub policy: Option<String>,
    /// The `halfcar` version that wrote the FMU.
    pub version: String,
}

/// The file name of the resources manifest.
pub const RESOURCES_FILE: &str = "halfcar.json";

/// A co-simulation slave: what the FMI functions of `halfcar-fmu` call, after checking FMI's
/// call order. Errors are messages for FMI's logger (they name the variable and what is allowed).
pub trait Slave: Send {
    /// The variables (value reference = position).
    fn variables(&self) -> &[Variable];
    /// Sets a parameter or input (the caller checked the causality against the state).
    fn set_real(&mut self, vr: usize, value: f64) -> Result<(), String>;
    /// Sets the time derivative of an input (`fmi2SetRealInputDerivatives`).
    fn set_input_derivative(&mut self, vr: usize, order: i32, value: f64) -> Result<(), String>;
    /// Reads any variable. In initialisation mode the outputs are those of the initial state
    /// for the parameters and inputs set so far.
    fn get_real(&mut self, vr: usize) -> Result<f64, String>;
    /// Builds the model from the parameters (at `fmi2ExitInitializationMode`, and for the
    /// outputs during initialisation), starting at `start_time`.
    fn initialize(&mut self, start_time: f64) -> Result<(), String>;
    /// One communication step from `t` of length `h` (> 0).
    fn do_step(&mut self, t: f64, h: f64) -> Result<(), String>;
    /// Back to the state after instantiation (`fmi2Reset`): start values again.
    fn reset(&mut self);
}

/// Reads the manifest of an FMU's resources folder.
pub fn read_resources(dir: &Path) -> Result<Resources, String> {
    let p = dir.join(RESOURCES_FILE);
    let text = std::fs::read_to_string(&p).map_err(|e| format!("cannot read {}: {e}", p.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{} is not a halfcar FMU manifest: {e}", p.display()))
}

/// FMI 2.0's platform folder under `binaries/`, the library's file name as cargo builds it, and
/// its extension inside the FMU, for the platform this was compiled for (an FMU carries the
/// binary of the platform it was exported on; export on each platform you need).
pub const fn platform() -> (&'static str, &'static str, &'static str) {
    if cfg!(target_os = "windows") {
        (if cfg!(target_pointer_width = "64") { "win64" } else { "win32" }, "halfcar_fmu.dll", "dll")
    } else if cfg!(target_os = "macos") {
        ("darwin64", "libhalfcar_fmu.dylib", "dylib")
    } else {
        (if cfg!(target_pointer_width = "64") { "linux64" } else { "linux32" }, "libhalfcar_fmu.so", "so")
    }
}

/// Where the FMU library is: `explicit`, else `$HALFCAR_FMU_LIB`, else the library
/// ([`platform`]) beside the running executable (or one folder up: cargo puts test binaries in
/// `deps/`).
pub fn find_library(explicit: Option<&Path>) -> anyhow::Result<PathBuf> {
    let name = platform().1;
    if let Some(p) = explicit {
        anyhow::ensure!(p.is_file(), "--lib {}: no such file (the FMU library {name})", p.display());
        return Ok(p.to_path_buf());
    }
    if let Some(p) = std::env::var_os("HALFCAR_FMU_LIB") {
        let p = PathBuf::from(p);
        anyhow::ensure!(p.is_file(), "HALFCAR_FMU_LIB={}: no such file (the FMU library {name})", p.display());
        return Ok(p);
    }
    let exe = std::env::current_exe()?;
    let dir = exe.parent().unwrap_or(Path::new("."));
    for d in [Some(dir), dir.parent()].into_iter().flatten() {
        let p = d.join(name);
        if p.is_file() {
            return Ok(p);
        }
    }
    anyhow::bail!(
        "the FMU library {name} is not built beside {}: build it with `cargo build -p halfcar-fmu` \
         (`--release` for target/release), or name it with --lib or HALFCAR_FMU_LIB",
        dir.display()
    )
}

/// Writes the FMU archive `out`: the description, `binaries/<platform>/<id>.<ext>` (a copy of
/// `library`, [`platform`]), `resources/halfcar.json` and `extra` resource files, and the
/// documentation page.
pub fn write_fmu(
    out: &Path,
    desc: &Description,
    resources: &Resources,
    extra: &[(String, Vec<u8>)],
    documentation: &str,
    library: &Path,
) -> anyhow::Result<()> {
    use anyhow::Context;
    use std::io::Write;
    let lib = std::fs::read(library).with_context(|| format!("cannot read the FMU library {}", library.display()))?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let tmp = out.with_extension("fmu.partial");
    let file = std::fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
    let mut zip = zip::ZipWriter::new(file);
    let opts = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    let add = |zip: &mut zip::ZipWriter<std::fs::File>, name: &str, bytes: &[u8]| -> anyhow::Result<()> {
        zip.start_file(name, opts)?;
        zip.write_all(bytes)?;
        Ok(())
    };
    add(&mut zip, "modelDescription.xml", desc.xml().as_bytes())?;
    let (dir, _, ext) = platform();
    add(&mut zip, &format!("binaries/{dir}/{}.{ext}", desc.model_identifier), &lib)?;
    add(&mut zip, &format!("resources/{RESOURCES_FILE}"), serde_json::to_string_pretty(resources)?.as_bytes())?;
    for (name, bytes) in extra {
        add(&mut zip, &format!("resources/{name}"), bytes)?;
    }
    add(&mut zip, "documentation/index.html", documentation.as_bytes())?;
    zip.finish()?;
    std::fs::rename(&tmp, out).with_context(|| format!("cannot write {}", out.display()))?;
    Ok(())
}

/// The GUID of an FMU from everything that defines it: the description without its GUID, the
/// manifest without its GUID, and the extra resource files.
pub fn content_guid(desc: &Description, resources: &Resources, extra: &[(String, Vec<u8>)]) -> String {
    let mut d = desc.clone();
    d.guid.clear();
    let mut r = resources.clone();
    r.guid.clear();
    let mut bytes = d.xml().into_bytes();
    bytes.extend(serde_json::to_vec(&r).unwrap_or_default());
    for (n, b) in extra {
        bytes.extend(n.as_bytes());
        bytes.extend(b);
    }
    guid(&bytes)
}

/// Parses FMI's `fmuResourceLocation` (`file:///abs/path`, `file:/abs/path`, percent-escaped)
/// into a folder.
pub fn resource_dir(uri: &str) -> Result<PathBuf, String> {
    let rest = uri
        .strip_prefix("file://localhost")
        .or_else(|| uri.strip_prefix("file://"))
        .or_else(|| uri.strip_prefix("file:"))
        .ok_or_else(|| format!("fmuResourceLocation {uri:?} is not a file: URI"))?;
    let bytes = rest.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' && i + 2 < bytes.len() {
            let hex = std::str::from_utf8(&bytes[i + 1..i + 3]).ok().and_then(|h| u8::from_str_radix(h, 16).ok());
            if let Some(b) = hex {
                out.push(b);
                i += 3;
                continue;
            }
        }
        out.push(bytes[i]);
        i += 1;
    }
    let s = String::from_utf8(out).map_err(|_| format!("fmuResourceLocation {uri:?} is not UTF-8"))?;
    Ok(PathBuf::from(s))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resource_uris() {
        assert_eq!(resource_dir("file:///tmp/a%20b/resources").unwrap(), PathBuf::from("/tmp/a b/resources"));
        assert_eq!(resource_dir("file:/tmp/x/").unwrap(), PathBuf::from("/tmp/x/"));
        assert_eq!(resource_dir("file://localhost/tmp/x").unwrap(), PathBuf::from("/tmp/x"));
        assert!(resource_dir("http://x").is_err());
    }

    #[test]
    fn guid_is_deterministic_and_uuid_shaped() {
        let g = guid(b"halfcar");
        assert_eq!(g, guid(b"halfcar"));
        assert_ne!(g, guid(b"halfcat"));
        assert_eq!(g.len(), 38);
        assert_eq!(g.matches('-').count(), 4);
    }

    #[test]
    fn xml_reals_round_trip() {
        for v in [0.0, 1.0, 690.0, 0.001, 1e-9, 26647.931882941266, -1500.0, 1e300] {
            assert_eq!(xml_real(v).parse::<f64>().unwrap(), v, "{v}");
        }
    }
}
