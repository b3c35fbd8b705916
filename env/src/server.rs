//! `halfcar-env serve`: the protocol server hosting [`BatchEnv`] sessions.
//!
//! Each session is a [`BatchEnv`] built from the config the client sends (the serde JSON form of
//! [`Config`], taken as is: nothing is merged into it) or, when it sends none, from the server's
//! default config (`serve --config/--set`). The wire format is `halfcar_protocol::wire`
//! (`protocol/WIRE.md`).

use crate::{BatchEnv, Config};
use halfcar_protocol::{EnvError, EnvFactory, Server, ServerOptions, VecEnv};

/// The factory making a session's env: the client's config (validated) or `default`.
pub fn factory(default: Config) -> EnvFactory {
    Box::new(move |config: Option<&serde_json::Value>, n: usize| -> Result<Box<dyn VecEnv>, EnvError> {
        let cfg = match config {
            Some(v) => Config::from_json_str(&v.to_string()).map_err(|e| EnvError::Config(e.to_string()))?,
            None => default.clone(),
        };
        Ok(Box::new(BatchEnv::new(cfg, n)?))
    })
}

/// A server of `BatchEnv` sessions (not yet running: call [`Server::run`]).
pub fn server(opts: ServerOptions, default: Config) -> Result<Server, EnvError> {
    Server::new(opts, factory(default))
}
