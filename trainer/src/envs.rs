//! Making a [`VecEnv`] from a short spec, so every subcommand runs in-process or over iceoryx2
//! with the same code.
//!
//! | spec | env |
//! |---|---|
//! | `local` | [`halfcar_env::BatchEnv`] in this process |
//! | `ipc:NAME` | a session on the `halfcar-env serve --name NAME` server ([`halfcar_protocol::RemoteEnv`]) |
//!
//! Both give bit-identical results for the same config, number of cars and seed.

use anyhow::Result;
use halfcar_env::{BatchEnv, Config};
use halfcar_protocol::{RemoteEnv, RemoteEnvOptions, VecEnv};
use serde::{Deserialize, Serialize};

/// Builds the env `spec` (`local` or `ipc:NAME`) of `num_envs` cars configured by `config`.
pub fn make_env(spec: &str, config: &Config, num_envs: usize) -> anyhow::Result<Box<dyn VecEnv>> {
    let spec = spec.trim();
    if spec == "local" {
        return Ok(Box::new(BatchEnv::new(config.clone(), num_envs)?));
    }
    if let Some(name) = spec.strip_prefix("ipc:") {
        if name.is_empty() {
            anyhow::bail!("--env ipc:NAME needs the server's name (halfcar-env serve --name NAME)");
        }
        let json: serde_json::Value = serde_json::from_str(&config.to_json())?;
        let env = RemoteEnv::connect(name, Some(json), num_envs, RemoteEnvOptions::default())
            .map_err(|e| anyhow::anyhow!("--env {spec}: {e}"))?;
        return Ok(Box::new(env));
    }
    anyhow::bail!("--env {spec:?}: expected `local` or `ipc:NAME`")
}

/// Whether envs of this spec may be created and stepped on several threads at once (in-process
/// envs may; remote sessions are driven one at a time).
pub fn is_local(spec: &str) -> bool {
    spec.trim() == "local"
}

/// Where environments come from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum EnvChoice {
    /// The in-process [`BatchEnv`].
    Local,
    /// Any env made by a spec string (`ipc:NAME`) through the trainer's env factory.
    Spec(String),
}

impl EnvChoice {
    /// Parses `local` or another spec.
    pub fn parse(s: &str) -> Self {
        if s == "local" {
            EnvChoice::Local
        } else {
            EnvChoice::Spec(s.to_string())
        }
    }

    /// An env of `n` cars ([`make_env`]).
    pub fn make(&self, config: &Config, n: usize) -> Result<Box<dyn VecEnv>> {
        match self {
            EnvChoice::Local => Ok(Box::new(BatchEnv::new(config.clone(), n)?)),
            EnvChoice::Spec(s) => make_env(s, config, n),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn local_and_errors() {
        let env = make_env("local", &Config::default(), 3).unwrap();
        assert_eq!(env.spec().num_envs, 3);
        let e = make_env("tcp:foo", &Config::default(), 3).err().unwrap().to_string();
        assert!(e.contains("local") && e.contains("ipc:NAME"), "{e}");
        let e = make_env("ipc:", &Config::default(), 3).err().unwrap().to_string();
        assert!(e.contains("NAME"), "{e}");
    }
}
