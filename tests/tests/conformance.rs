//! The conformance suite, run for the in-process env and for the remote env over a real
//! `halfcar-env serve` process.

use halfcar_env::{BatchEnv, Config};
use halfcar_protocol::{RemoteEnv, RemoteEnvOptions, ServerOptions, VecEnv};
use halfcar_tests::{config_json, conformance_suite, unique_name, ServerProc};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

#[test]
fn local_env_conforms() {
    conformance_suite(&mut |c, n| Box::new(BatchEnv::new(c.clone(), n).unwrap()) as Box<dyn VecEnv>);
}

#[test]
fn remote_env_conforms() {
    let server = ServerProc::spawn(&unique_name("conformance"), &[]);
    let opts = RemoteEnvOptions { timeout: Duration::from_secs(30), ..Default::default() };
    conformance_suite(&mut |c, n| {
        Box::new(RemoteEnv::connect(&server.name, Some(config_json(c)), n, opts.clone()).unwrap()) as Box<dyn VecEnv>
    });
}

/// The Rust client releases the previous response while it waits for the next one, which needs
/// a second active request; against a server that allows one (builds before 2026-12-16) it must
/// release first. The whole suite against such a server, run in this process.
#[test]
fn remote_env_conforms_with_a_one_request_server() {
    let name = unique_name("conformance-one-request");
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let server = {
        let (name, stop) = (name.clone(), stop.clone());
        std::thread::spawn(move || {
            let opts = ServerOptions { name, session_active_requests: 1, ..Default::default() };
            let mut server = halfcar_env::server::server(opts, Config::default()).expect("server");
            ready_tx.send(()).unwrap();
            server.run(&stop).expect("server run");
        })
    };
    ready_rx.recv_timeout(Duration::from_secs(30)).expect("the in-process server did not start within 30 s");
    let opts = RemoteEnvOptions { timeout: Duration::from_secs(30), ..Default::default() };
    conformance_suite(&mut |c, n| {
        Box::new(RemoteEnv::connect(&name, Some(config_json(c)), n, opts.clone()).unwrap()) as Box<dyn VecEnv>
    });
    stop.store(true, Ordering::Relaxed);
    server.join().expect("server thread");
}
