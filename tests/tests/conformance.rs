//! The conformance suite, run for the in-process env and for the remote env over a real
//! `halfcar-env serve` process.

use halfcar_env::BatchEnv;
use halfcar_protocol::{RemoteEnv, RemoteEnvOptions, VecEnv};
use halfcar_tests::{config_json, conformance_suite, unique_name, ServerProc};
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
