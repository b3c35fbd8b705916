//! Test oracles: MODEL.md §9's reference figures (`oracle.json`).

/// The oracle: `../shared/oracle.json` beside the checkout when present (the contract's current
/// copy), else the copy in `testdata/` of this repository.
pub fn oracle() -> serde_json::Value {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let candidates = [format!("{root}/../shared/oracle.json"), format!("{root}/testdata/oracle.json")];
    for p in &candidates {
        if let Ok(text) = std::fs::read_to_string(p) {
            return serde_json::from_str(&text).unwrap_or_else(|e| panic!("{p}: {e}"));
        }
    }
    panic!("no oracle.json at {candidates:?}");
}

/// A number from the oracle by path, e.g. `oracle_f64(&["passive_linear", "J"])`.
pub fn oracle_f64(path: &[&str]) -> f64 {
    let mut v = oracle();
    for k in path {
        v = v[*k].clone();
    }
    v.as_f64().unwrap_or_else(|| panic!("oracle has no number at {path:?}"))
}

/// A road file of ASAM's OpenCRG examples (`belgian_block.crg`, `handmade_straight.crg`):
/// `../shared/roads/` beside the checkout when present, else the copy in `testdata/roads/`
/// (Apache-2.0, see its NOTICE).
pub fn road_file(name: &str) -> std::path::PathBuf {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let shared = std::path::PathBuf::from(format!("{root}/../shared/roads/{name}"));
    if shared.exists() {
        return shared;
    }
    std::path::PathBuf::from(format!("{root}/testdata/roads/{name}"))
}
