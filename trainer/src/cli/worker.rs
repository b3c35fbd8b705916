//! `halfcar-train worker`: serve evaluation requests ([`crate::worker`]) until stopped.
//!
//! ```text
//! halfcar-train worker --name NAME [--threads N]
//! ```
//!
//! Prints `ready NAME` on stdout once its services exist. Stops on SIGINT/SIGTERM and when the
//! process that started it exits (its parent pid changes), so an actor's worker never outlives
//! the actor.

use crate::worker::Worker;
use halfcar_protocol::rpc::RpcServer;
use std::io::Write;
use std::sync::atomic::AtomicBool;

/// Arguments of `halfcar-train worker`.
#[derive(clap::Args, Debug)]
pub struct WorkerArgs {
    /// Worker name: its services are `halfcar/NAME/worker/{rpc,wake,done}`.
    #[arg(long)]
    pub name: String,
    /// Evaluation threads (0: `RAYON_NUM_THREADS`, else one per core). A Ray actor passes the
    /// CPUs Ray gave it, so several workers on one node do not oversubscribe it.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

/// Runs `halfcar-train worker`.
pub fn run(args: WorkerArgs) -> anyhow::Result<()> {
    if args.threads > 0 {
        rayon::ThreadPoolBuilder::new()
            .num_threads(args.threads)
            .build_global()
            .map_err(|e| anyhow::anyhow!("--threads {}: {e}", args.threads))?;
    }
    let mut server = RpcServer::new(&args.name)?;
    let parent = std::os::unix::process::parent_id();
    let mut worker = Worker::new();
    {
        let mut out = std::io::stdout().lock();
        writeln!(out, "ready {} threads={}", args.name, rayon::current_num_threads())?;
        out.flush()?;
    }
    let stop = AtomicBool::new(false);
    server.run(&stop, &mut || std::os::unix::process::parent_id() == parent, &mut |req| worker.handle(req))?;
    Ok(())
}
