//! Hardening against a live `halfcar-env serve`: fuzzed control-plane messages and action
//! batches (the server answers every one with a typed reply and keeps serving the other
//! sessions), and the permissions of the shared memory and service files it creates.

use halfcar_env::Config;
use halfcar_protocol::{send_control_bytes, server_info, EnvError, RemoteEnv, RemoteEnvOptions, VecEnv};
use halfcar_tests::{config_json, unique_name, Outputs, ServerProc};
use proptest::prelude::*;
use proptest::strategy::ValueTree;
use proptest::test_runner::{Config as PtConfig, TestRunner};
use std::os::unix::fs::PermissionsExt;
use std::time::Duration;

const T: Duration = Duration::from_secs(10);

fn opts() -> RemoteEnvOptions {
    RemoteEnvOptions { timeout: Duration::from_secs(20), ..Default::default() }
}

/// Control-plane bytes: arbitrary bytes, truncated and mangled valid requests, wrong versions,
/// huge and negative numbers, wrong types and deep or large configs.
fn control_bytes() -> impl Strategy<Value = Vec<u8>> {
    let valid = serde_json::json!({"op": "open", "version": 1, "num_envs": 2}).to_string();
    let cfg = Config::default().to_json();
    prop_oneof![
        prop::collection::vec(any::<u8>(), 0..200),
        (0usize..valid.len()).prop_map(move |n| valid.as_bytes()[..n].to_vec()),
        (any::<u32>(), any::<u64>())
            .prop_map(|(v, n)| format!(r#"{{"op":"open","version":{v},"num_envs":{n}}}"#).into_bytes()),
        prop_oneof![Just("-1"), Just("1e30"), Just("\"2\""), Just("null"), Just("[2]"), Just("18446744073709551616")]
            .prop_map(|n| format!(r#"{{"op":"open","version":1,"num_envs":{n}}}"#).into_bytes()),
        "[a-z_]{0,12}".prop_map(|op| format!(r#"{{"op":"{op}"}}"#).into_bytes()),
        (0usize..cfg.len(), any::<u8>()).prop_map(move |(i, b)| {
            let mut c = cfg.clone().into_bytes();
            c[i] = b;
            let mut out = br#"{"op":"open","version":1,"num_envs":1,"config":"#.to_vec();
            out.extend(c);
            out.push(b'}');
            out
        }),
        (1usize..3000).prop_map(|d| {
            let mut s = r#"{"op":"open","version":1,"num_envs":1,"config":"#.to_string();
            s.push_str(&"[".repeat(d));
            s.push_str(&"]".repeat(d));
            s.push('}');
            s.into_bytes()
        }),
        Just(
            format!(
                r#"{{"op":"open","version":1,"num_envs":1,"config":{{"cost":{{"weights":[{}]}}}}}}"#,
                vec!["0.1"; 100_000].join(",")
            )
            .into_bytes()
        ),
    ]
}

#[test]
fn fuzzed_control_messages_get_typed_replies_and_the_server_keeps_serving() {
    let server = ServerProc::spawn(&unique_name("fuzz-control"), &["--max-cars", "64"]);
    let name = server.name.clone();
    let mut good = RemoteEnv::connect(&name, None, 4, opts()).unwrap();
    let mut out = Outputs::for_env(&good);
    good.reset(3, &mut out.obs).unwrap();
    let cases = std::env::var("HALFCAR_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(300u32);
    let strategy = control_bytes();
    let mut runner = TestRunner::new(PtConfig { failure_persistence: None, ..PtConfig::default() });
    let mut opened = 0usize;
    for _ in 0..cases {
        let bytes = strategy.new_tree(&mut runner).unwrap().current();
        let shown = String::from_utf8_lossy(&bytes[..bytes.len().min(200)]).into_owned();
        match send_control_bytes(&name, &bytes, T) {
            Ok(v) => {
                // either ok (a session opened: only a well-formed open can do that) or a typed
                // error with a status and a message
                if v["ok"] == serde_json::Value::Bool(true) {
                    assert!(v["session"].is_u64(), "{v} for {shown}");
                    opened += 1;
                } else {
                    assert!(v["status"].is_u64() && v["error"].is_string(), "untyped reply {v} for {shown}");
                }
            }
            // the client side refuses some inputs (an empty request) before sending
            Err(EnvError::Transport(_)) => {}
            Err(e) => panic!("unexpected {e:?} for {shown}"),
        }
        // the other session is unharmed after every message
        out.step(&mut good, &[0.1; 8]).unwrap_or_else(|e| panic!("the good session failed after {shown}: {e}"));
    }
    // sessions opened by raw messages are never connected, so the server reclaims them
    let t = std::time::Instant::now();
    while server_info(&name, T).unwrap().sessions != 1 {
        assert!(t.elapsed() < Duration::from_secs(30), "{opened} unconnected sessions were not reclaimed");
        std::thread::sleep(Duration::from_millis(50));
    }
    let info = server_info(&name, T).unwrap();
    assert_eq!(info.max_cars, 64);
}

#[test]
fn fuzzed_action_batches_over_shared_memory() {
    let server = ServerProc::spawn(&unique_name("fuzz-actions"), &[]);
    let mut cfg = Config::default();
    cfg.sim.duration = 0.2;
    cfg.sim.warmup = 0.05;
    let mut env = RemoteEnv::connect(&server.name, Some(config_json(&cfg)), 5, opts()).unwrap();
    let mut out = Outputs::for_env(&env);
    env.reset(1, &mut out.obs).unwrap();
    let strategy = prop::collection::vec(any::<u32>(), 0..14);
    let mut runner = TestRunner::new(PtConfig { failure_persistence: None, ..PtConfig::default() });
    for _ in 0..300 {
        let a: Vec<f32> =
            strategy.new_tree(&mut runner).unwrap().current().iter().map(|b| f32::from_bits(*b)).collect();
        match out.step(&mut env, &a) {
            Ok(()) => assert!(a.len() == 10 && a.iter().all(|v| v.is_finite()), "{a:?}"),
            Err(EnvError::WrongLength { expected: 10, got, .. }) => assert_eq!(got, a.len()),
            Err(EnvError::NonFiniteAction { index, .. }) => {
                assert_eq!(Some(index), a.iter().position(|v| !v.is_finite()), "{a:?}")
            }
            Err(e) => panic!("unexpected {e:?} for {a:?}"),
        }
        out.step(&mut env, &[0.0; 10]).unwrap();
    }
}

/// Data-plane requests with any header the client can make (op code, version, session id, seed)
/// and any payload: each gets a typed status back, and the session works afterwards (a CLOSE,
/// which a fuzzer may send, ends it: the next session is opened then).
#[test]
fn fuzzed_data_plane_headers_get_typed_errors() {
    let server = ServerProc::spawn(&unique_name("fuzz-data"), &[]);
    let mut other = RemoteEnv::connect(&server.name, None, 3, opts()).unwrap();
    let mut other_out = Outputs::for_env(&other);
    other.reset(2, &mut other_out.obs).unwrap();
    let strategy = (
        prop_oneof![0u32..8, any::<u32>()],
        prop_oneof![Just(None), any::<u32>().prop_map(Some)],
        prop_oneof![Just(None), any::<u64>().prop_map(Some)],
        any::<u64>(),
        prop::collection::vec(any::<u32>(), 0..12),
    );
    let mut runner = TestRunner::new(PtConfig { failure_persistence: None, ..PtConfig::default() });
    let mut env = RemoteEnv::connect(&server.name, None, 2, opts()).unwrap();
    let mut closes = 0;
    for _ in 0..300 {
        let (op, version, session, seed, bits) = strategy.new_tree(&mut runner).unwrap().current();
        let payload: Vec<f32> = bits.iter().map(|b| f32::from_bits(*b)).collect();
        let (v0, s0) = (1, env.session());
        env.debug_override(version, session);
        let r = env.debug_request(op, seed, &payload);
        env.debug_override(Some(v0), Some(s0));
        match r {
            Ok(_)
            | Err(EnvError::VersionMismatch { .. })
            | Err(EnvError::UnknownSession(_))
            | Err(EnvError::WrongLength { .. })
            | Err(EnvError::NonFiniteAction { .. })
            | Err(EnvError::NotReset) => {}
            Err(EnvError::Transport(m)) if m.contains("malformed") => {}
            // a payload longer than the session's request slice is refused by the client itself
            Err(EnvError::Transport(m)) if m.contains("ExceedsMaxLoanSize") => {}
            Err(e) => panic!("op {op} version {version:?} session {session:?}: untyped {e:?}"),
        }
        let well_formed = version.is_none_or(|v| v == v0) && session.is_none_or(|s| s == s0);
        if op == 4 && well_formed {
            // a well-formed CLOSE ended the session
            closes += 1;
            env = RemoteEnv::connect(&server.name, None, 2, opts()).unwrap();
        }
        other_out.step(&mut other, &[0.2; 6]).expect("the other session keeps serving");
    }
    eprintln!("{closes} sessions closed by fuzzed CLOSE requests");
    let mut out = Outputs::for_env(&env);
    env.reset(0, &mut out.obs).unwrap();
    out.step(&mut env, &[0.0; 4]).unwrap();
}

/// Files below `dir` (recursively) with their mode bits.
fn files(dir: &std::path::Path) -> Vec<(std::path::PathBuf, u32)> {
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let p = e.path();
            let Ok(m) = std::fs::symlink_metadata(&p) else { continue };
            out.push((p.clone(), m.permissions().mode() & 0o777));
            if m.is_dir() {
                out.extend(files(&p));
            }
        }
    }
    out
}

/// Every shared-memory segment and every service, node and port file the server and a session
/// add is readable and writable by the owner only; directories have no access for others.
#[test]
fn the_servers_shared_memory_and_service_files_are_owner_only() {
    let roots = [std::path::PathBuf::from("/dev/shm"), std::path::PathBuf::from("/tmp/iceoryx2")];
    let before: std::collections::HashSet<_> = roots.iter().flat_map(|r| files(r)).map(|f| f.0).collect();
    let server = ServerProc::spawn(&unique_name("perms"), &[]);
    let mut env = RemoteEnv::connect(&server.name, None, 3, opts()).unwrap();
    let mut out = Outputs::for_env(&env);
    env.reset(0, &mut out.obs).unwrap();
    let new: Vec<_> = roots.iter().flat_map(|r| files(r)).filter(|f| !before.contains(&f.0)).collect();
    assert!(new.iter().any(|f| f.0.starts_with("/dev/shm")), "the session's segments are in /dev/shm");
    for (p, mode) in &new {
        // iceoryx2's one domain-wide node counter (`iox2_…_node.<version>.global_mgmt`) is shared
        // by every user's processes, so iceoryx2 makes it world-writable on first use; it holds
        // no session data (README, threat model)
        if p.to_string_lossy().ends_with(".global_mgmt") {
            continue;
        }
        if std::fs::symlink_metadata(p).map(|m| m.is_dir()).unwrap_or(false) {
            assert_eq!(mode & 0o007, 0, "{} has mode {mode:o}: others may enter it", p.display());
        } else {
            assert_eq!(mode & 0o077, 0, "{} has mode {mode:o}: not owner-only", p.display());
        }
    }
    drop(env);
}
