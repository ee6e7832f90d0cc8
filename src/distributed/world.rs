//! Which rank this process is, from the variables `torchrun` (and SLURM or Kubernetes PyTorchJob set-ups
//! that follow it) export: `RANK`, `WORLD_SIZE`, `LOCAL_RANK`, `MASTER_ADDR`, `MASTER_PORT`.

use super::process_group::DistributedError;

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct World {
    pub rank: usize,
    pub size: usize,
    pub local_rank: usize,
    pub master_addr: String,
    pub master_port: u16,
    /// torchrun's agent already serves the rendezvous store at MASTER_ADDR:MASTER_PORT
    /// (`TORCHELASTIC_USE_AGENT_STORE=True`), so rank 0 joins it instead of serving one.
    pub agent_store: bool,
    /// torchrun's restart count: each attempt rendezvouses under its own key prefix.
    pub attempt: u32,
}

impl World {
    /// The launcher's world, or None when `RANK` and `WORLD_SIZE` are both unset (a plain single-process
    /// run). A partial or malformed set is an error that names the variable.
    pub fn from_env() -> Result<Option<Self>, DistributedError> {
        Self::from_lookup(|name| std::env::var(name).ok())
    }

    pub fn from_lookup(get: impl Fn(&str) -> Option<String>) -> Result<Option<Self>, DistributedError> {
        if get("RANK").is_none() && get("WORLD_SIZE").is_none() {
            return Ok(None);
        }
        let number = |name: &str, default: Option<&str>| -> Result<u64, DistributedError> {
            let text = get(name).or(default.map(str::to_string)).ok_or_else(|| DistributedError::Environment {
                variable: name.into(),
                problem: "is unset while RANK or WORLD_SIZE is set".into(),
            })?;
            text.trim().parse().map_err(|_| DistributedError::Environment {
                variable: name.into(),
                problem: format!("is {text:?}, not a non-negative integer"),
            })
        };
        let (rank, size) = (number("RANK", None)? as usize, number("WORLD_SIZE", None)? as usize);
        if size == 0 || rank >= size {
            return Err(DistributedError::Environment {
                variable: "RANK".into(),
                problem: format!("is {rank} with WORLD_SIZE {size}: ranks run from 0 to WORLD_SIZE - 1"),
            });
        }
        let port = number("MASTER_PORT", Some("29500"))?;
        let master_port = u16::try_from(port).ok().filter(|p| *p > 0).ok_or_else(|| DistributedError::Environment {
            variable: "MASTER_PORT".into(),
            problem: format!("is {port}, not a TCP port (1-65535)"),
        })?;
        Ok(Some(Self {
            rank,
            size,
            local_rank: number("LOCAL_RANK", Some(&rank.to_string()))? as usize,
            master_addr: get("MASTER_ADDR").unwrap_or_else(|| "127.0.0.1".into()),
            master_port,
            agent_store: get("TORCHELASTIC_USE_AGENT_STORE").as_deref() == Some("True"),
            attempt: number("TORCHELASTIC_RESTART_COUNT", Some("0"))? as u32,
        }))
    }

    pub fn is_leader(&self) -> bool {
        self.rank == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn world(vars: &[(&str, &str)]) -> Result<Option<World>, DistributedError> {
        let map: HashMap<String, String> = vars.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        World::from_lookup(|k| map.get(k).cloned())
    }

    #[test]
    fn no_variables_is_a_single_process() {
        assert_eq!(world(&[]).unwrap(), None);
    }

    #[test]
    fn torchrun_variables_give_the_rank() {
        let w = world(&[("RANK", "1"), ("WORLD_SIZE", "2"), ("MASTER_ADDR", "10.0.0.2"), ("MASTER_PORT", "29400")]).unwrap().unwrap();
        assert_eq!((w.rank, w.size, w.local_rank, w.master_addr.as_str(), w.master_port), (1, 2, 1, "10.0.0.2", 29400));
        assert!(!w.is_leader() && !w.agent_store);
    }

    #[test]
    fn bad_variables_are_named() {
        let e = world(&[("RANK", "0")]).unwrap_err().to_string();
        assert!(e.contains("WORLD_SIZE") && e.contains("unset"), "{e}");
        let e = world(&[("RANK", "2"), ("WORLD_SIZE", "2")]).unwrap_err().to_string();
        assert!(e.contains("RANK") && e.contains("WORLD_SIZE - 1"), "{e}");
        let e = world(&[("RANK", "0"), ("WORLD_SIZE", "2"), ("MASTER_PORT", "99999")]).unwrap_err().to_string();
        assert!(e.contains("MASTER_PORT"), "{e}");
        let e = world(&[("RANK", "x"), ("WORLD_SIZE", "2")]).unwrap_err().to_string();
        assert!(e.contains("\"x\""), "{e}");
    }
}
