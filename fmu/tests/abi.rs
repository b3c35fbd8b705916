//! The C functions as an importer calls them, including the calls a careless importer makes:
//! null components and arrays, calls out of FMI's order, no logger at all. Every one returns a
//! status and none crashes (the messages through a logger are checked with FMPy in
//! `python-client/tests/test_fmu.py`).

use halfcar_env::fmu::{plant, Resources, RESOURCES_FILE};
use halfcar_env::Config;
use halfcar_fmu::*;
use std::ffi::{c_void, CString};
use std::path::PathBuf;

/// A plant FMU's resources folder (no archive: the library is this test binary).
fn plant_resources(tag: &str) -> (PathBuf, CString) {
    let dir = std::env::temp_dir().join(format!("halfcar-fmu-abi-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let res = Resources {
        kind: "plant".into(),
        guid: "{abi-test}".into(),
        config_toml: Config::default().to_toml(),
        policy: None,
        version: "test".into(),
    };
    std::fs::write(dir.join(RESOURCES_FILE), serde_json::to_string(&res).unwrap()).unwrap();
    (dir.clone(), CString::new(format!("file://{}", dir.display())).unwrap())
}

fn instantiate(uri: &CString, guid: &str, fmu_type: i32) -> *mut c_void {
    let g = CString::new(guid).unwrap();
    let callbacks = CallbackFunctions {
        logger: None,
        allocate_memory: None,
        free_memory: None,
        step_finished: None,
        component_environment: std::ptr::null_mut(),
    };
    unsafe { fmi2Instantiate(c"abi".as_ptr(), fmu_type, g.as_ptr(), uri.as_ptr(), &callbacks, 0, 0) }
}

fn vr_of(name: &str) -> u32 {
    let d = plant::description(&Config::default());
    d.variables.iter().position(|v| v.name == name).unwrap() as u32
}

#[test]
fn null_pointers_and_wrong_arguments_are_errors_not_crashes() {
    unsafe {
        assert_eq!(fmi2DoStep(std::ptr::null_mut(), 0.0, 0.001, 1), ERROR);
        assert_eq!(fmi2GetReal(std::ptr::null_mut(), std::ptr::null(), 0, std::ptr::null_mut()), ERROR);
        fmi2FreeInstance(std::ptr::null_mut());
        let none = fmi2Instantiate(std::ptr::null(), 1, std::ptr::null(), std::ptr::null(), std::ptr::null(), 0, 0);
        assert!(none.is_null());
    }
    let (dir, uri) = plant_resources("null");
    assert!(instantiate(&uri, "{abi-test}", 0).is_null(), "model exchange is refused");
    assert!(instantiate(&uri, "{another}", 1).is_null(), "a GUID mismatch is refused");
    assert!(instantiate(&CString::new("file:///no/such/dir").unwrap(), "{abi-test}", 1).is_null());
    let c = instantiate(&uri, "{abi-test}", 1);
    assert!(!c.is_null());
    unsafe {
        // a null array with entries
        assert_eq!(fmi2GetReal(c, std::ptr::null(), 3, std::ptr::null_mut()), ERROR);
        assert_eq!(fmi2Reset(c), OK);
        let vr = [vr_of("z_b")];
        let mut out = [0.0];
        // outputs before initialisation, a step before initialisation
        assert_eq!(fmi2GetReal(c, vr.as_ptr(), 1, out.as_mut_ptr()), ERROR);
        assert_eq!(fmi2Reset(c), OK);
        assert_eq!(fmi2DoStep(c, 0.0, 0.001, 1), ERROR);
        // in the error state only fmi2Get*, fmi2Reset, fmi2FreeInstance
        assert_eq!(fmi2EnterInitializationMode(c), ERROR);
        assert_eq!(fmi2Reset(c), OK);
        assert_eq!(fmi2EnterInitializationMode(c), OK);
        assert_eq!(fmi2ExitInitializationMode(c), OK);
        assert_eq!(fmi2GetInteger(c, vr.as_ptr(), 1, [0i32].as_mut_ptr()), ERROR);
        assert_eq!(fmi2Reset(c), OK);
        let mut state = std::ptr::null_mut();
        assert_eq!(fmi2GetFMUstate(c, &mut state), ERROR);
        fmi2FreeInstance(c);
    }
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_step_on_a_road_ramp_through_the_abi() {
    let (dir, uri) = plant_resources("ramp");
    let c = instantiate(&uri, "{abi-test}", 1);
    assert!(!c.is_null());
    let (rf, rr, zb) = (vr_of("road_front"), vr_of("road_rear"), vr_of("z_b"));
    unsafe {
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), OK);
        assert_eq!(fmi2EnterInitializationMode(c), OK);
        assert_eq!(fmi2SetReal(c, [rf, rr].as_ptr(), 2, [0.01, 0.01].as_ptr()), OK);
        let mut out = [0.0];
        // the initial outputs: the car rests on the 1 cm road
        assert_eq!(fmi2GetReal(c, [zb].as_ptr(), 1, out.as_mut_ptr()), OK);
        assert!((out[0] - 0.01).abs() < 1e-15, "{}", out[0]);
        assert_eq!(fmi2ExitInitializationMode(c), OK);
        let mut t = 0.0;
        for _ in 0..100 {
            // the road at this communication point, rising 0.1 m/s over the step
            let q = 0.01 + 0.1 * t;
            assert_eq!(fmi2SetReal(c, [rf, rr].as_ptr(), 2, [q, q].as_ptr()), OK);
            assert_eq!(fmi2SetRealInputDerivatives(c, [rf, rr].as_ptr(), 2, [1, 1].as_ptr(), [0.1, 0.1].as_ptr()), OK);
            assert_eq!(fmi2DoStep(c, t, 0.005, 1), OK, "five physics steps per communication step");
            t += 0.005;
        }
        let mut last = 0.0;
        assert_eq!(fmi2GetRealStatus(c, 2, &mut last), OK);
        assert!((last - 0.5).abs() < 1e-12);
        let mut q = [0.0, 0.0];
        assert_eq!(fmi2GetReal(c, [vr_of("q_f"), zb].as_ptr(), 2, q.as_mut_ptr()), OK);
        assert!((q[0] - 0.06).abs() < 1e-12, "the road rose 0.1 m/s for 0.5 s: {}", q[0]);
        assert!(q[1] > 0.03, "the body follows: {}", q[1]);
        assert_eq!(fmi2Terminate(c), OK);
        assert_eq!(fmi2DoStep(c, t, 0.005, 1), ERROR, "no step after fmi2Terminate");
        fmi2FreeInstance(c);
    }
    std::fs::remove_dir_all(dir).unwrap();
}
