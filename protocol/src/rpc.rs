//! A byte-level request-response endpoint for worker processes: one request at a time, answered
//! by a handler, with the same waiting and liveness rules as the env protocol (every wait has a
//! deadline and names what it waited for; a blocked side checks its peer between slices of at
//! most [`MAX_BLOCK`]).
//!
//! This module moves bytes only: what a request means is the handler's business
//! (`halfcar-train worker` evaluates individuals with it).
//!
//! Services of a worker named `NAME` (iceoryx2 0.10, `ipc::Service`):
//!
//! | service | pattern | types |
//! |---|---|---|
//! | `halfcar/NAME/worker/rpc` | request-response | `[u8]` → `[u8]`, one active request per client |
//! | `halfcar/NAME/worker/wake` | event | clients notify after sending, the worker listens |
//! | `halfcar/NAME/worker/done` | event | the worker notifies after answering, clients listen |
//!
//! The names sit under `halfcar/NAME/` like an env server's, so the tools that find a run's
//! leftover services by name find a worker's too; they cannot collide with an env server of the
//! same name (its services are `halfcar/NAME/control`, `…/wake`, `…/session/…`).

use crate::vecenv::EnvError;
use crate::wire::MAX_BLOCK;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

type BytesServer = iceoryx2::port::server::Server<ipc::Service, [u8], (), [u8], ()>;
type BytesClient = iceoryx2::port::client::Client<ipc::Service, [u8], (), [u8], ()>;
type BytesFactory = iceoryx2::service::port_factory::request_response::PortFactory<ipc::Service, [u8], (), [u8], ()>;
type EventFactory = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// `halfcar/NAME/worker/rpc`.
pub fn rpc_service(name: &str) -> String {
    format!("halfcar/{name}/worker/rpc")
}
/// `halfcar/NAME/worker/wake`.
pub fn wake_service(name: &str) -> String {
    format!("halfcar/{name}/worker/wake")
}
/// `halfcar/NAME/worker/done`.
pub fn done_service(name: &str) -> String {
    format!("halfcar/{name}/worker/done")
}

fn transport(what: &str, e: impl std::fmt::Debug) -> EnvError {
    EnvError::Transport(format!("{what}: {e:?}"))
}

fn service_name(s: &str) -> Result<ServiceName, EnvError> {
    ServiceName::new(s).map_err(|e| transport(&format!("service name {s:?}"), e))
}

/// The worker's side: owns the services, answers requests with a handler.
pub struct RpcServer {
    name: String,
    node: Node<ipc::Service>,
    _rpc: BytesFactory,
    server: BytesServer,
    _wake: EventFactory,
    listener: Listener<ipc::Service>,
    _done: EventFactory,
    notifier: Notifier<ipc::Service>,
}

impl RpcServer {
    /// Cleans dead nodes' resources, then creates the services of worker `name` (fails when a
    /// live worker of that name exists).
    pub fn new(name: &str) -> Result<Self, EnvError> {
        crate::wire::quiet_iceoryx2_logs();
        let node_name = NodeName::new(&format!("halfcar-worker-{name}")).map_err(|e| transport("node name", e))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .create::<ipc::Service>()
            .map_err(|e| transport("creating the iceoryx2 node", e))?;
        node.try_cleanup_dead_nodes();
        let rpc = node
            .service_builder(&service_name(&rpc_service(name))?)
            .request_response::<[u8], [u8]>()
            .max_clients(4)
            .max_servers(1)
            .max_active_requests_per_client(1)
            .max_response_buffer_size(1)
            .create()
            .map_err(|e| {
                EnvError::Transport(format!(
                    "creating {} failed ({e:?}): is a worker named `{name}` already running?",
                    rpc_service(name)
                ))
            })?;
        let server = rpc
            .server_builder()
            .initial_max_slice_len(1 << 16)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|e| transport("creating the worker's server port", e))?;
        let wake = node
            .service_builder(&service_name(&wake_service(name))?)
            .event()
            .max_notifiers(8)
            .max_listeners(2)
            .create()
            .map_err(|e| transport(&format!("creating {}", wake_service(name)), e))?;
        let listener = wake.listener_builder().create().map_err(|e| transport("creating the listener", e))?;
        let done = node
            .service_builder(&service_name(&done_service(name))?)
            .event()
            .max_notifiers(2)
            .max_listeners(8)
            .create()
            .map_err(|e| transport(&format!("creating {}", done_service(name)), e))?;
        let notifier = done.notifier_builder().create().map_err(|e| transport("creating the notifier", e))?;
        Ok(Self { name: name.to_string(), node, _rpc: rpc, server, _wake: wake, listener, _done: done, notifier })
    }

    /// The worker's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Answers requests with `handle` until `stop` is set, the process receives SIGINT/SIGTERM
    /// or `keep_going()` returns false (checked at least every [`MAX_BLOCK`]; the worker uses
    /// it to exit when the process that started it is gone).
    pub fn run(
        &mut self,
        stop: &AtomicBool,
        keep_going: &mut dyn FnMut() -> bool,
        handle: &mut dyn FnMut(&[u8]) -> Vec<u8>,
    ) -> Result<(), EnvError> {
        while !stop.load(Ordering::Relaxed) {
            while let Some(req) = self.server.receive().map_err(|e| transport("receiving a worker request", e))? {
                let out = handle(req.payload());
                let r = req
                    .loan_slice_uninit(out.len().max(1))
                    .map_err(|e| transport(&format!("loaning a {}-byte response", out.len()), e))?;
                let mut bytes = out;
                if bytes.is_empty() {
                    bytes.push(b'\n');
                }
                r.write_from_slice(&bytes).send().map_err(|e| transport("sending the response", e))?;
                let _ = self.notifier.notify();
            }
            if self.node.wait(Duration::ZERO).is_err() || !keep_going() {
                break;
            }
            match self.listener.timed_wait(|_| {}, MAX_BLOCK) {
                Ok(_) => {}
                Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => {}
                Err(e) => return Err(transport("waiting on the wake event", e)),
            }
        }
        Ok(())
    }
}

/// A client of one worker (the Rust counterpart of the Python actor's client; tests use it).
pub struct RpcClient {
    name: String,
    _node: Node<ipc::Service>,
    _rpc: BytesFactory,
    client: BytesClient,
    _wake: EventFactory,
    notifier: Notifier<ipc::Service>,
    _done: EventFactory,
    listener: Listener<ipc::Service>,
}

impl RpcClient {
    /// Opens the services of worker `name`, waiting up to `timeout` for them to appear.
    pub fn connect(name: &str, timeout: Duration) -> Result<Self, EnvError> {
        crate::wire::quiet_iceoryx2_logs();
        let node =
            NodeBuilder::new().create::<ipc::Service>().map_err(|e| transport("creating the iceoryx2 node", e))?;
        let deadline = Instant::now() + timeout;
        let rpc = loop {
            match node.service_builder(&service_name(&rpc_service(name))?).request_response::<[u8], [u8]>().open() {
                Ok(s) => break s,
                Err(e) if Instant::now() >= deadline => {
                    return Err(EnvError::Timeout {
                        what: format!("worker `{name}`'s service {} to appear (last error: {e:?})", rpc_service(name)),
                        after_ms: timeout.as_millis() as u64,
                    })
                }
                Err(_) => std::thread::sleep(Duration::from_millis(5)),
            }
        };
        let client = rpc
            .client_builder()
            .initial_max_slice_len(1 << 16)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|e| transport("creating the worker client", e))?;
        let wake = node
            .service_builder(&service_name(&wake_service(name))?)
            .event()
            .open()
            .map_err(|e| transport(&format!("opening {}", wake_service(name)), e))?;
        let notifier = wake.notifier_builder().create().map_err(|e| transport("creating the notifier", e))?;
        let done = node
            .service_builder(&service_name(&done_service(name))?)
            .event()
            .open()
            .map_err(|e| transport(&format!("opening {}", done_service(name)), e))?;
        let listener = done.listener_builder().create().map_err(|e| transport("creating the listener", e))?;
        Ok(Self { name: name.into(), _node: node, _rpc: rpc, client, _wake: wake, notifier, _done: done, listener })
    }

    /// Sends `request` and waits up to `timeout` for the answer; `alive()` is asked between
    /// blocking slices of at most [`MAX_BLOCK`] (a worker killed by SIGKILL is not signalled).
    pub fn call(
        &self,
        request: &[u8],
        timeout: Duration,
        alive: &mut dyn FnMut() -> bool,
    ) -> Result<Vec<u8>, EnvError> {
        let what = format!("worker `{}`", self.name);
        let r = self
            .client
            .loan_slice_uninit(request.len().max(1))
            .map_err(|e| transport(&format!("{what}: loaning a {}-byte request", request.len()), e))?;
        let pending =
            if request.is_empty() { r.write_from_slice(b"\n").send() } else { r.write_from_slice(request).send() }
                .map_err(|e| transport(&format!("{what}: sending the request"), e))?;
        let _ = self.notifier.notify();
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(resp) = pending.receive().map_err(|e| transport(&format!("{what}: receiving"), e))? {
                return Ok(resp.payload().to_vec());
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(EnvError::Timeout {
                    what: format!("the answer of {what}"),
                    after_ms: timeout.as_millis() as u64,
                });
            }
            if !alive() {
                return Err(EnvError::PeerGone(format!("{what} is gone (its process ended) before answering")));
            }
            let _ = self.listener.timed_wait(|_| {}, MAX_BLOCK.min(deadline - now));
        }
    }
}
