//! Whole-actor checkpoints: one directory that holds everything [`Actor::load_dir`] needs to rebuild an actor
//! bit for bit.
//!
//! Layout of a checkpoint directory:
//!
//! * `config.json` + `model.safetensors`: the Qwen3-VL part, written by [`crate::checkpoint::save_dir`] in the
//!   Hugging Face layout (canonical names, PyTorch `[out, in]` linear weights, f32), so the directory still loads
//!   in Hugging Face tooling and through [`Qwen3Vl::load_dir`].
//! * `drivestack_actor.safetensors`: every other parameter (BEV encoder, `P_bev` mergers, ego embedding), f32,
//!   under the dotted module path of the parameter (`bev.backbone.stem.weight`, `bev_deepstack.0.fc1.weight`,
//!   `ego_embed.fc2.bias`; `Vec` entries by index, `Option`s add no component). The values are stored in the
//!   layout the modules hold them (a [`crate::layers::Dense`] weight is `[in, out]`), because these parts have no
//!   PyTorch counterpart to be compatible with. (A tied decoder's head is its embedding, so the Hugging Face
//!   layout holds all of the Qwen3-VL part, trained or not.)
//! * `tokenizer.json` (optional, [`Actor::save_dir_with`]): the text tokenizer of a from-scratch preset.
//! * `drivestack_actor.json`: `{"format": "drivestack-actor", "version": 1, ...}` with the actor configuration
//!   minus the Qwen3-VL part (which is `config.json`) and the special ids. It is written last, and an earlier one is
//!   removed first, so a directory with this file is a complete checkpoint.
//!
//! Every file is written atomically (temporary sibling + rename).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::{Bool, Device, Int, Tensor, TensorData};
use drivestack_scene::CameraName;
use drivestack_tokenizer::vocab::Vocabulary;
use serde::{Deserialize, Serialize};

use super::bev::BevConfig;
use super::config::{ActorConfig, BevMode, BevSemantic};
use super::model::Actor;
use super::prompt::{EgoEncoding, SpecialIds};
use crate::error::{ModelError, Result};
use crate::model::Qwen3Vl;
use crate::tokenizer::TextTokenizer;
use crate::weights::{read_safetensors, write_atomic, write_safetensors, HostTensor, StoreDtype};

/// The `format` value of `drivestack_actor.json`.
pub const ACTOR_FORMAT: &str = "drivestack-actor";
/// The `version` this build writes and reads.
pub const ACTOR_VERSION: u32 = 1;
/// The actor's description file (written last).
pub const ACTOR_JSON: &str = "drivestack_actor.json";
/// The actor's non-Qwen3-VL parameters.
pub const ACTOR_TENSORS: &str = "drivestack_actor.safetensors";
/// The optional text tokenizer.
pub const TOKENIZER_JSON: &str = "tokenizer.json";

/// The module-path component under which the Qwen3-VL part sits (saved separately, in the Hugging Face layout).
const VLM_FIELD: &str = "vlm";

/// The contents of `drivestack_actor.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ActorFile {
    /// Always [`ACTOR_FORMAT`].
    format: String,
    /// [`ACTOR_VERSION`].
    version: u32,
    /// [`ActorConfig::bev`].
    bev: BevConfig,
    /// [`ActorConfig::vocab`].
    vocab: Vocabulary,
    /// [`ActorConfig::mode`].
    mode: BevMode,
    /// [`ActorConfig::ego`].
    ego: EgoEncoding,
    /// [`ActorConfig::front_size`].
    front_size: (u32, u32),
    /// [`ActorConfig::bev_cameras`].
    bev_cameras: Vec<CameraName>,
    /// [`ActorConfig::bev_semantic`] (absent in files written before the head existed, and when there is none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    bev_semantic: Option<BevSemantic>,
    /// [`Actor::special`].
    special: SpecialIds,
}

/// Collects the float parameters under their dotted module paths, except those below the top-level field
/// `skip` (the actor's Qwen3-VL part, saved in the Hugging Face layout); the critic's checkpoint uses it too.
#[derive(Default)]
pub(crate) struct CollectParams {
    pub(crate) skip: Option<&'static str>,
    path: Vec<String>,
    pub(crate) tensors: BTreeMap<String, HostTensor>,
    /// Integer or boolean parameters (none exist today): they cannot be stored as f32, so saving refuses them.
    pub(crate) unsupported: Vec<String>,
}

impl CollectParams {
    fn outside_vlm(&self) -> bool {
        self.skip.is_none_or(|skip| self.path.first().map(String::as_str) != Some(skip))
    }
}

impl ModuleVisitor for CollectParams {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }

    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if self.outside_vlm() {
            self.tensors.insert(self.path.join("."), HostTensor::from_tensor(param.val()));
        }
    }

    fn visit_int<const D: usize>(&mut self, _param: &Param<Tensor<D, Int>>) {
        if self.outside_vlm() {
            self.unsupported.push(self.path.join("."));
        }
    }

    fn visit_bool<const D: usize>(&mut self, _param: &Param<Tensor<D, Bool>>) {
        if self.outside_vlm() {
            self.unsupported.push(self.path.join("."));
        }
    }
}

/// Replaces the float parameters (except those below the top-level field `skip`: the actor's Qwen3-VL part, which
/// comes from the Hugging Face files) with the stored tensors of the same dotted path, checking each shape;
/// records what is missing, mis-shaped or left over instead of panicking (a mapper cannot return an error).
pub(crate) struct RestoreParams<'a> {
    pub(crate) skip: Option<&'static str>,
    pub(crate) path: Vec<String>,
    pub(crate) stored: &'a BTreeMap<String, HostTensor>,
    pub(crate) used: BTreeSet<String>,
    pub(crate) errors: Vec<String>,
}

impl RestoreParams<'_> {
    fn outside_vlm(&self) -> bool {
        self.skip.is_none_or(|skip| self.path.first().map(String::as_str) != Some(skip))
    }
}

impl ModuleMapper for RestoreParams<'_> {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }

    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        if !self.outside_vlm() {
            return param;
        }
        let name = self.path.join(".");
        let Some(t) = self.stored.get(&name) else {
            let expected = param.val().dims();
            self.errors.push(format!("tensor `{name}` is missing (expected shape {expected:?})"));
            return param;
        };
        let expected = param.val().dims().to_vec();
        self.used.insert(name.clone());
        if t.shape != expected || t.data.len() != expected.iter().product::<usize>() {
            self.errors.push(format!("tensor `{name}`: expected shape {expected:?}, found {:?}", t.shape));
            return param;
        }
        let data = TensorData::new(t.data.clone(), expected);
        param.map(|old| Tensor::from_data(data, &old.device()))
    }

    fn map_int<const D: usize>(&mut self, param: Param<Tensor<D, Int>>) -> Param<Tensor<D, Int>> {
        if self.outside_vlm() {
            self.errors.push(format!("integer parameter `{}` cannot be restored", self.path.join(".")));
        }
        param
    }

    fn map_bool<const D: usize>(&mut self, param: Param<Tensor<D, Bool>>) -> Param<Tensor<D, Bool>> {
        if self.outside_vlm() {
            self.errors.push(format!("boolean parameter `{}` cannot be restored", self.path.join(".")));
        }
        param
    }
}

/// Wraps a tensor-level error of the Qwen3-VL loader with the file it concerns (the loader's own errors name the
/// tensor only).
fn in_file(path: &Path, e: ModelError) -> ModelError {
    match e {
        e @ (ModelError::MissingTensor { .. }
        | ModelError::ShapeMismatch { .. }
        | ModelError::DuplicateTensor { .. }
        | ModelError::UnsupportedDtype { .. }) => {
            ModelError::SafeTensors { path: path.to_path_buf(), message: e.to_string() }
        }
        other => other,
    }
}

pub(crate) fn config_err(path: &Path, message: impl Into<String>) -> ModelError {
    ModelError::Config { path: path.to_path_buf(), message: message.into() }
}

/// Reads and checks `drivestack_actor.json`: the format marker and the version first (so an unsupported file is
/// reported as such rather than as a missing field), then the fields.
fn read_actor_file(path: &Path) -> Result<ActorFile> {
    let text = std::fs::read_to_string(path).map_err(|e| ModelError::io(path, e))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| config_err(path, format!("invalid JSON: {e}")))?;
    match v.get("format").and_then(|f| f.as_str()) {
        Some(ACTOR_FORMAT) => {}
        Some(other) => return Err(config_err(path, format!("format: expected `{ACTOR_FORMAT}`, found `{other}`"))),
        None => return Err(config_err(path, format!("format: missing (expected `{ACTOR_FORMAT}`)"))),
    }
    match v.get("version").and_then(|x| x.as_u64()) {
        Some(n) if n == u64::from(ACTOR_VERSION) => {}
        Some(n) => {
            return Err(config_err(
                path,
                format!("version: unsupported version {n} (this build reads {ACTOR_VERSION})"),
            ))
        }
        None => return Err(config_err(path, "version: missing or not an unsigned integer")),
    }
    serde_json::from_value(v).map_err(|e| config_err(path, e.to_string()))
}

/// Removes `path` if it exists.
pub(crate) fn remove_if_present(path: &Path) -> Result<()> {
    match std::fs::remove_file(path) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(ModelError::io(path, e)),
    }
}

impl Actor {
    /// The parameters outside the Qwen3-VL part under their dotted module paths (what
    /// `drivestack_actor.safetensors` holds), in name order.
    pub fn export_actor_tensors(&self) -> Result<BTreeMap<String, HostTensor>> {
        let mut v = CollectParams { skip: Some(VLM_FIELD), ..CollectParams::default() };
        self.visit(&mut v);
        if !v.unsupported.is_empty() {
            return Err(ModelError::Input(format!(
                "non-float parameters cannot be saved: {}",
                v.unsupported.join(", ")
            )));
        }
        Ok(v.tensors)
    }

    /// Saves the whole actor into `dir` (created if needed); see the [module docs](self) for the layout. The
    /// weights are stored as f32, so [`Actor::load_dir`] gives back bit-identical parameters. Weights on an
    /// autodiff device are read as they are (call `.valid()` first to drop the graph). A `tokenizer.json` already in
    /// `dir` is left as it is.
    pub fn save_dir(&self, dir: &Path) -> Result<()> {
        self.save_dir_with(dir, None)
    }

    /// [`Actor::save_dir`], also writing `tokenizer` as `tokenizer.json` (the from-scratch presets' tokenizer,
    /// which exists nowhere else; read it back with [`load_tokenizer`]).
    pub fn save_dir_with(&self, dir: &Path, tokenizer: Option<&TextTokenizer>) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| ModelError::io(dir, e))?;
        // Without the old description, a save interrupted half way leaves no directory that looks complete.
        let json_path = dir.join(ACTOR_JSON);
        remove_if_present(&json_path)?;
        let c = &self.config;
        let file = ActorFile {
            format: ACTOR_FORMAT.to_string(),
            version: ACTOR_VERSION,
            bev: c.bev.clone(),
            vocab: c.vocab,
            mode: c.mode,
            ego: c.ego,
            front_size: c.front_size,
            bev_cameras: c.bev_cameras.clone(),
            bev_semantic: c.bev_semantic,
            special: self.special,
        };
        let json = serde_json::to_string_pretty(&file).map_err(|e| config_err(&json_path, e.to_string()))?;
        let tensors = self.export_actor_tensors()?;
        crate::checkpoint::save_dir(&self.vlm, dir, StoreDtype::F32)?;
        write_safetensors(&dir.join(ACTOR_TENSORS), &tensors, StoreDtype::F32)?;
        if let Some(tok) = tokenizer {
            write_atomic(&dir.join(TOKENIZER_JSON), tok.to_json()?.as_bytes())?;
        }
        write_atomic(&json_path, json.as_bytes())
    }

    /// Loads an actor saved by [`Actor::save_dir`] onto `device`. Every failure is an error naming the file and
    /// the field or tensor: a missing file, a wrong `format` or unsupported `version`, a configuration that does
    /// not validate, a missing or mis-shaped tensor (with both shapes), tensors the actor has no parameter for.
    pub fn load_dir(dir: &Path, device: &Device) -> Result<Actor> {
        let json_path = dir.join(ACTOR_JSON);
        let file = read_actor_file(&json_path)?;
        let vlm = Qwen3Vl::load_dir(dir, device).map_err(|e| in_file(&dir.join("model.safetensors"), e))?;
        let config = ActorConfig {
            vlm: vlm.config.clone(),
            bev: file.bev,
            vocab: file.vocab,
            mode: file.mode,
            ego: file.ego,
            front_size: file.front_size,
            bev_cameras: file.bev_cameras,
            bev_semantic: file.bev_semantic,
        };
        config.validate().map_err(|e| e.in_file(&json_path))?;
        let tensors_path = dir.join(ACTOR_TENSORS);
        let stored = read_safetensors(&tensors_path)?;
        // The fresh parts only give the module structure; every one of their parameters is overwritten below.
        let actor = Actor::with_vlm(vlm, config, file.special, 0)?;
        let mut restore = RestoreParams {
            skip: Some(VLM_FIELD),
            path: Vec::new(),
            stored: &stored,
            used: BTreeSet::new(),
            errors: Vec::new(),
        };
        let actor = actor.map(&mut restore);
        let mut errors = restore.errors;
        let unknown: Vec<&str> = stored.keys().filter(|k| !restore.used.contains(*k)).map(String::as_str).collect();
        if !unknown.is_empty() {
            errors.push(format!("unknown tensors (no such actor parameter): {}", unknown.join(", ")));
        }
        if !errors.is_empty() {
            return Err(ModelError::SafeTensors { path: tensors_path, message: errors.join("; ") });
        }
        Ok(actor)
    }
}

/// The `tokenizer.json` of a checkpoint directory, if it has one.
pub fn load_tokenizer(dir: &Path) -> Result<Option<TextTokenizer>> {
    let path: PathBuf = dir.join(TOKENIZER_JSON);
    if !path.exists() {
        return Ok(None);
    }
    TextTokenizer::from_file(&path).map(Some)
}

/// Whether `dir` holds a complete actor checkpoint (its `drivestack_actor.json`, written last, exists).
pub fn is_actor_checkpoint(dir: &Path) -> bool {
    dir.join(ACTOR_JSON).is_file()
}
