//! Critic checkpoints: a directory with `critic.safetensors` (every parameter under its dotted module path, f32,
//! in the layout the modules hold) and `critic.json` (`{"format": "drivestack-critic", "version": 1, "config":
//! …}`), written atomically, the description last, so a directory with `critic.json` is complete.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use burn::module::Module;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use super::{Critic, CriticConfig};
use crate::actor::checkpoint::{config_err, remove_if_present, CollectParams, RestoreParams};
use crate::error::{ModelError, Result};
use crate::weights::{read_safetensors, write_atomic, write_safetensors, StoreDtype};

/// The `format` value of `critic.json`.
pub const CRITIC_FORMAT: &str = "drivestack-critic";
/// The `version` this build writes and reads.
pub const CRITIC_VERSION: u32 = 1;
/// The critic's description (written last).
pub const CRITIC_JSON: &str = "critic.json";
/// The critic's parameters.
pub const CRITIC_TENSORS: &str = "critic.safetensors";

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CriticFile {
    format: String,
    version: u32,
    config: CriticConfig,
}

/// Whether `dir` holds a complete critic checkpoint.
pub fn is_critic_checkpoint(dir: &Path) -> bool {
    dir.join(CRITIC_JSON).is_file()
}

impl Critic {
    /// Saves the critic into `dir` (created if needed). Weights on an autodiff device are read as they are.
    pub fn save_dir(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| ModelError::io(dir, e))?;
        let json_path = dir.join(CRITIC_JSON);
        remove_if_present(&json_path)?;
        let mut v = CollectParams::default();
        self.visit(&mut v);
        if !v.unsupported.is_empty() {
            return Err(ModelError::Input(format!("non-float critic parameters: {}", v.unsupported.join(", "))));
        }
        write_safetensors(&dir.join(CRITIC_TENSORS), &v.tensors, StoreDtype::F32)?;
        let file = CriticFile { format: CRITIC_FORMAT.into(), version: CRITIC_VERSION, config: self.config.clone() };
        let json = serde_json::to_string_pretty(&file).map_err(|e| config_err(&json_path, e.to_string()))?;
        write_atomic(&json_path, json.as_bytes())
    }

    /// Loads a critic saved by [`Critic::save_dir`]; every failure names the file and the field or tensor.
    pub fn load_dir(dir: &Path, device: &Device) -> Result<Critic> {
        let json_path = dir.join(CRITIC_JSON);
        let text = std::fs::read_to_string(&json_path).map_err(|e| ModelError::io(&json_path, e))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| config_err(&json_path, format!("invalid JSON: {e}")))?;
        match v.get("format").and_then(|f| f.as_str()) {
            Some(CRITIC_FORMAT) => {}
            other => {
                return Err(config_err(&json_path, format!("format: expected `{CRITIC_FORMAT}`, found {other:?}")))
            }
        }
        match v.get("version").and_then(|x| x.as_u64()) {
            Some(n) if n == u64::from(CRITIC_VERSION) => {}
            other => {
                return Err(config_err(
                    &json_path,
                    format!("version: expected {CRITIC_VERSION} (this build's), found {other:?}"),
                ))
            }
        }
        let file: CriticFile = serde_json::from_value(v).map_err(|e| config_err(&json_path, e.to_string()))?;
        file.config.validate().map_err(|e| e.in_file(&json_path))?;
        let tensors_path = dir.join(CRITIC_TENSORS);
        let stored = read_safetensors(&tensors_path)?;
        let fresh = Critic::new(file.config, 0, device)?;
        let mut restore =
            RestoreParams { skip: None, path: Vec::new(), stored: &stored, used: BTreeSet::new(), errors: Vec::new() };
        let critic = fresh.map(&mut restore);
        let mut errors = restore.errors;
        let unknown: Vec<&str> = stored.keys().filter(|k| !restore.used.contains(*k)).map(String::as_str).collect();
        if !unknown.is_empty() {
            errors.push(format!("unknown tensors (no such critic parameter): {}", unknown.join(", ")));
        }
        if !errors.is_empty() {
            return Err(ModelError::SafeTensors { path: tensors_path, message: errors.join("; ") });
        }
        Ok(critic)
    }

    /// Every parameter under its dotted module path (for comparisons and tests).
    pub fn export_tensors(&self) -> BTreeMap<String, crate::weights::HostTensor> {
        let mut v = CollectParams::default();
        self.visit(&mut v);
        v.tensors
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_saved_critic_loads_bit_for_bit_and_bad_files_are_named() {
        let device = crate::cpu_device();
        let config = CriticConfig { d_h: 16, score_hidden: 8, ..CriticConfig::for_actor(24) };
        let critic = Critic::new(config, 7, &device).expect("builds");
        let tmp = tempfile::tempdir().expect("temp dir");
        let dir = tmp.path().join("critic");
        critic.save_dir(&dir).expect("saves");
        assert!(is_critic_checkpoint(&dir));
        let back = Critic::load_dir(&dir, &device).expect("loads");
        assert_eq!(back.config, critic.config);
        assert_eq!(back.export_tensors(), critic.export_tensors());
        // Another seed gives other weights (the comparison above can fail).
        let other = Critic::new(critic.config.clone(), 8, &device).expect("builds");
        assert_ne!(other.export_tensors(), critic.export_tensors());

        let json = dir.join(CRITIC_JSON);
        let text = std::fs::read_to_string(&json).expect("reads");
        std::fs::write(&json, text.replace("\"version\": 1", "\"version\": 9")).expect("writes");
        let err = Critic::load_dir(&dir, &device).expect_err("a future version").to_string();
        assert!(err.contains("critic.json") && err.contains("version"), "{err}");
        std::fs::write(&json, text.replace("\"d_h\": 16", "\"d_h\": 12")).expect("writes");
        let err = Critic::load_dir(&dir, &device).expect_err("shapes differ").to_string();
        assert!(err.contains("critic.safetensors") && err.contains("expected shape"), "{err}");
    }
}
