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
    /// Stops and joins the server thread, also when the suite panics (its shared memory is removed).
    struct Running(Arc<AtomicBool>, Option<std::thread::JoinHandle<()>>);
    impl Drop for Running {
        fn drop(&mut self) {
            self.0.store(true, Ordering::Relaxed);
            if let Some(h) = self.1.take() {
                let _ = h.join();
            }
        }
    }
    let name = unique_name("conformance-one-request");
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let thread = {
        let (name, stop) = (name.clone(), stop.clone());
        std::thread::spawn(move || {
            let opts = ServerOptions { name, session_active_requests: 1, ..Default::default() };
            let mut server = halfcar_env::server::server(opts, Config::default()).expect("server");
            ready_tx.send(()).unwrap();
            server.run(&stop).expect("server run");
        })
    };
    let _running = Running(stop, Some(thread));
    ready_rx.recv_timeout(Duration::from_secs(30)).expect("the in-process server did not start (30 s)");
    let opts = RemoteEnvOptions { timeout: Duration::from_secs(30), ..Default::default() };
    conformance_suite(&mut |c, n| {
        Box::new(RemoteEnv::connect(&name, Some(config_json(c)), n, opts.clone()).unwrap()) as Box<dyn VecEnv>
    });
}
