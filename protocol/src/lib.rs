//! # halfcar-protocol
//!
//! The contract between halfcar's environment and everything that drives it.
//!
//! * [`VecEnv`]: the vectorised environment interface (reset/step over caller-owned buffers),
//!   implemented in-process by `halfcar_env::BatchEnv` and over shared memory by [`RemoteEnv`],
//!   so trainers, benchmarks and tests are written once against the trait.
//! * [`wire`]: protocol v1, the versioned wire format (service names, `#[repr(C)]` headers with
//!   explicit iceoryx2 type names, status codes, `[f32]` slice layouts, control-plane JSON).
//! * [`Server`]: the server endpoint (`halfcar-env serve` wraps it with the physics env);
//!   [`RemoteEnv`]: the Rust client.
//! * [`rpc`]: a request-response endpoint of bytes for worker processes (`halfcar-train worker`),
//!   with the same deadlines and liveness checks.
//!
//! This crate knows nothing of physics: it moves batches of `f32` and small headers.
//!
//! ## Wire format (protocol v1; `protocol/WIRE.md` is the byte-by-byte reference)
//!
//! Services of a server named `NAME` (iceoryx2 0.10, `ipc::Service`, default config):
//!
//! | service | pattern | types |
//! |---|---|---|
//! | `halfcar/NAME/control` | request-response | `[u8]` JSON → `[u8]` JSON, no user headers |
//! | `halfcar/NAME/wake` | event | clients notify, the server listens |
//! | `halfcar/NAME/session/SID` | request-response | `[f32]` + [`wire::RequestHeader`] → `[f32]` + [`wire::ResponseHeader`] |
//! | `halfcar/NAME/session/SID/wake` | event | the server notifies, the client listens |
//!
//! Control plane: `{"op":"open","version":1,"num_envs":N,"config":{...}|null}` →
//! `{"ok":true,"session":SID,"service":...,"wake_service":...,"server_wake_service":...,
//! "server_node_id":"<u128>","server_pid":P,"spec":{EnvSpec},"request_len":...,
//! "reset_response_len":...,"step_response_len":...,"metrics_response_len":...}` or
//! `{"ok":false,"version":1,"status":CODE,"error":"..."}`; `{"op":"info"}` → version and limits.
//!
//! `RequestHeader` (`halfcar_v1_RequestHeader`, 40 bytes): `version: u32 @0`, `op: u32 @4`
//! (1 RESET, 2 STEP, 3 METRICS, 4 CLOSE), `session: u64 @8`, `seed: u64 @16`, `seq: u64 @24`,
//! `spin_until_ns: u64 @32`.
//!
//! `ResponseHeader` (`halfcar_v1_ResponseHeader`, 48 bytes): `version: u32 @0`,
//! `status: u32 @4` ([`wire::status`]), `session: u64 @8`, `seq: u64 @16`,
//! `spin_until_ns: u64 @24`, `detail0: u64 @32`, `detail1: u64 @40`.
//!
//! Slices (`n` cars, `od` obs channels, `ad = 2`, `m` metrics, `q = ceil(n/4)`): STEP request
//! `n·ad` actions; RESET response `n·od` obs; STEP response `obs (n·od) | rewards (n) |
//! terminated (q elements holding n bytes) | truncated (q elements holding n bytes)`; METRICS
//! response `2·n·m` elements whose bytes are `n·m` little-endian f64; RESET/METRICS/CLOSE
//! requests and error responses are empty.
//!
//! Waiting: each side busy-polls until the `spin_until_ns` it advertises (CLOCK_MONOTONIC; the
//! first 5 µs on the CPU, then yielding it between polls, so that a waiting side does not slow a
//! multi-threaded step on a 2-core machine), then blocks on its wake event in slices of ≤ 100 ms;
//! a sender notifies the peer unless the peer's advertised spin deadline is more than 20 µs away.
//! Liveness: clients check the server's node between blocking slices; the server cleans dead
//! nodes and reclaims sessions without a client port every 100 ms.
//!
//! ## Example
//!
//! The per-car metrics a [`VecEnv`] returns are a table of named columns:
//!
//! ```
//! use halfcar_protocol::{wire, Metrics};
//! let m = Metrics { names: vec!["J".into(), "body_acc_rms".into()], num_envs: 2, values: vec![0.7, 0.9, 1.1, 1.0] };
//! assert_eq!(m.get(1, "J"), Some(1.1));
//! assert!((m.mean("J", None).unwrap() - 0.9).abs() < 1e-12);
//! assert_eq!(wire::PROTOCOL_VERSION, 1);
//! ```
#![warn(missing_docs)]

pub mod client;
pub mod rpc;
pub mod server;
pub mod vecenv;
pub mod wire;

pub use client::{send_control_bytes, server_info, RemoteEnv, RemoteEnvOptions, StepView};
pub use server::{EnvFactory, Server, ServerOptions};
pub use vecenv::{
    check_actions_finite, check_step_buffers, check_step_buffers_with, CarState, EnvError, EnvSpec, Metrics,
    StepBuffers, VecEnv,
};
pub use wire::{ServiceNames, PROTOCOL_VERSION};
