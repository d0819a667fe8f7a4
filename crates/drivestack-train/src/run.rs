//! Run directories: the resolved configuration, the per-step metrics, validation results, the codebook and the
//! checkpoints of one training run, and the lock that keeps a second process out.
//!
//! ```text
//! RUN/
//!   config.toml            the resolved configuration (what a resume must match)
//!   run.lock               the owning process (removed when it ends; a dead owner's lock is taken over)
//!   metrics.jsonl          one object per optimiser step, appended and flushed every step
//!   val.jsonl              validation results (never in metrics.jsonl)
//!   codebook/              the action codebook the run trains against
//!   checkpoints/step-000100/
//!     actor/               Hugging Face layout (config.json, model.safetensors, tokenizer.json): eval and the
//!                          next stage read this
//!     params.bpk           the actor's parameters with their ids, optimizer.bpk the optimiser state keyed by
//!                          them (burnpack)
//!     state.json           step, epoch, data position, RNG position, spent budget (format-versioned)
//!   checkpoints/latest     the name of the newest complete checkpoint
//! ```
//!
//! A checkpoint is written into a temporary directory and renamed into place, then `latest` is replaced
//! atomically: a kill at any moment leaves the previous checkpoint whole, and at most one checkpoint interval of
//! work is lost. Re-running the same command resumes from `latest`; `metrics.jsonl` is cut back to the
//! checkpoint's step so that the resumed run writes the same curve an uninterrupted one would.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use drivestack_model::actor::Actor;
use drivestack_model::burn::module::Module;
use drivestack_model::burn::optim::ModuleOptimizer;
use drivestack_model::burn::store::ModuleRecord;
use drivestack_model::burn::tensor::Bytes;
use drivestack_model::tokenizer::TextTokenizer;
use drivestack_scene::dataset::atomic_write;
use serde::{Deserialize, Serialize};

use crate::error::{Result, TrainError};

/// The format version of `state.json` (and of the checkpoint directory's layout).
pub const CHECKPOINT_FORMAT_VERSION: u64 = 1;
/// The resolved configuration's file name.
pub const CONFIG_FILE: &str = "config.toml";
/// The per-step metrics' file name.
pub const METRICS_FILE: &str = "metrics.jsonl";
/// The validation results' file name.
pub const VAL_FILE: &str = "val.jsonl";
/// The lock's file name.
pub const LOCK_FILE: &str = "run.lock";
/// Where the checkpoints live.
pub const CHECKPOINTS_DIR: &str = "checkpoints";
/// The codebook directory's name.
pub const CODEBOOK_DIR: &str = "codebook";
/// The Hugging Face-layout actor inside a checkpoint.
pub const ACTOR_DIR: &str = "actor";

/// A locked run directory.
#[derive(Debug)]
pub struct RunDir {
    dir: PathBuf,
    lock: PathBuf,
}

impl RunDir {
    /// Creates (or opens) `dir` and takes its lock. A lock held by a live process is refused; one left by a
    /// process that is gone is taken over.
    pub fn open(dir: impl AsRef<Path>) -> Result<RunDir> {
        let dir = dir.as_ref().to_path_buf();
        fs::create_dir_all(dir.join(CHECKPOINTS_DIR)).map_err(|e| TrainError::io(&dir, e))?;
        let lock = dir.join(LOCK_FILE);
        for _ in 0..2 {
            match fs::OpenOptions::new().write(true).create_new(true).open(&lock) {
                Ok(mut f) => {
                    writeln!(f, "{}", std::process::id()).map_err(|e| TrainError::io(&lock, e))?;
                    return Ok(RunDir { dir, lock });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let owner = fs::read_to_string(&lock).unwrap_or_default();
                    let pid: Option<u32> = owner.trim().parse().ok();
                    if pid.is_some_and(process_alive) {
                        return Err(TrainError::Run {
                            dir,
                            message: format!(
                                "locked by process {} ({LOCK_FILE}); another training run is using this directory",
                                owner.trim()
                            ),
                        });
                    }
                    // The owner is gone (killed): take the lock over.
                    fs::remove_file(&lock).map_err(|e| TrainError::io(&lock, e))?;
                }
                Err(e) => return Err(TrainError::io(&lock, e)),
            }
        }
        Err(TrainError::Run { dir, message: format!("could not take {LOCK_FILE}") })
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// Writes the resolved configuration, or checks it against the one already there: a resume with other
    /// settings is refused, naming the first lines that differ.
    pub fn write_or_check_config(&self, resolved: &str) -> Result<()> {
        let path = self.dir.join(CONFIG_FILE);
        match fs::read_to_string(&path) {
            Ok(old) if old == resolved => Ok(()),
            Ok(old) => {
                let diff: Vec<String> = old
                    .lines()
                    .zip(resolved.lines())
                    .filter(|(a, b)| a != b)
                    .take(4)
                    .map(|(a, b)| format!("`{a}` (run) against `{b}` (now)"))
                    .collect();
                let diff = if diff.is_empty() { "the number of settings differs".to_string() } else { diff.join("; ") };
                Err(TrainError::Run {
                    dir: self.dir.clone(),
                    message: format!(
                        "the run was started with other settings or data ({CONFIG_FILE}): {diff}; use another --out or \
                         the same settings"
                    ),
                })
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                atomic_write(&path, resolved.as_bytes()).map_err(TrainError::from)
            }
            Err(e) => Err(TrainError::io(path, e)),
        }
    }

    /// The newest complete checkpoint, if any.
    pub fn latest(&self) -> Result<Option<PathBuf>> {
        let path = self.dir.join(CHECKPOINTS_DIR).join("latest");
        match fs::read_to_string(&path) {
            Ok(name) => {
                let name = name.trim();
                let ck = self.dir.join(CHECKPOINTS_DIR).join(name);
                if name.is_empty() || name.contains('/') || !ck.is_dir() {
                    return Err(TrainError::file(path, format!("names `{name}`, which is not a checkpoint here")));
                }
                Ok(Some(ck))
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(TrainError::io(path, e)),
        }
    }

    /// Writes checkpoint `step` atomically: `fill` writes its files into a fresh temporary directory, which is
    /// then renamed to `checkpoints/step-NNNNNN` and named in `latest`. Older checkpoints beyond the newest
    /// `keep_last` are deleted unless their step is a multiple of `keep_every` (0: none kept for that).
    pub fn write_checkpoint(
        &self,
        step: u64,
        keep_last: usize,
        keep_every: u64,
        fill: impl FnOnce(&Path) -> Result<()>,
    ) -> Result<PathBuf> {
        let root = self.dir.join(CHECKPOINTS_DIR);
        let name = checkpoint_name(step);
        let tmp = root.join(format!(".{name}.{}.tmp", std::process::id()));
        if tmp.exists() {
            fs::remove_dir_all(&tmp).map_err(|e| TrainError::io(&tmp, e))?;
        }
        fs::create_dir_all(&tmp).map_err(|e| TrainError::io(&tmp, e))?;
        fill(&tmp)?;
        let fin = root.join(&name);
        if fin.exists() {
            fs::remove_dir_all(&fin).map_err(|e| TrainError::io(&fin, e))?;
        }
        fs::rename(&tmp, &fin).map_err(|e| TrainError::io(&fin, e))?;
        atomic_write(&root.join("latest"), name.as_bytes())?;
        self.prune(step, keep_last.max(1), keep_every)?;
        Ok(fin)
    }

    /// Deletes checkpoints beyond the newest `keep_last` whose step is not a multiple of `keep_every`, and
    /// temporary directories of interrupted writes.
    fn prune(&self, newest: u64, keep_last: usize, keep_every: u64) -> Result<()> {
        let root = self.dir.join(CHECKPOINTS_DIR);
        let mut steps = Vec::new();
        for e in fs::read_dir(&root).map_err(|e| TrainError::io(&root, e))?.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') && name.ends_with(".tmp") && !name.contains(&format!(".{}.", std::process::id())) {
                let _ = fs::remove_dir_all(e.path());
            } else if let Some(s) = name.strip_prefix("step-").and_then(|s| s.parse::<u64>().ok()) {
                steps.push(s);
            }
        }
        steps.sort_unstable();
        let recent: Vec<u64> = steps.iter().rev().take(keep_last).copied().collect();
        for s in steps {
            let keep = s == newest || recent.contains(&s) || (keep_every > 0 && s.is_multiple_of(keep_every));
            if !keep {
                let p = root.join(checkpoint_name(s));
                fs::remove_dir_all(&p).map_err(|e| TrainError::io(&p, e))?;
            }
        }
        Ok(())
    }

    /// Cuts `metrics.jsonl` back to the steps `<= step` (a resume redoes the steps after its checkpoint), then
    /// opens it for appending.
    pub fn metrics_from(&self, step: u64) -> Result<MetricsLog> {
        let path = self.dir.join(METRICS_FILE);
        let kept = match fs::read_to_string(&path) {
            Ok(text) => text
                .lines()
                .filter(|l| {
                    serde_json::from_str::<serde_json::Value>(l)
                        .ok()
                        .and_then(|v| v.get("step").and_then(|s| s.as_u64()))
                        .is_some_and(|s| s <= step)
                })
                .map(|l| format!("{l}\n"))
                .collect::<String>(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(TrainError::io(path, e)),
        };
        atomic_write(&path, kept.as_bytes())?;
        let file = fs::OpenOptions::new().append(true).open(&path).map_err(|e| TrainError::io(&path, e))?;
        Ok(MetricsLog { path, file })
    }

    /// Appends one validation result to `val.jsonl`.
    pub fn append_val(&self, record: &impl Serialize) -> Result<()> {
        let path = self.dir.join(VAL_FILE);
        let mut f =
            fs::OpenOptions::new().create(true).append(true).open(&path).map_err(|e| TrainError::io(&path, e))?;
        let line = serde_json::to_string(record).map_err(|e| TrainError::Input(e.to_string()))?;
        writeln!(f, "{line}").and_then(|_| f.sync_data()).map_err(|e| TrainError::io(&path, e))
    }
}

impl Drop for RunDir {
    fn drop(&mut self) {
        let _ = fs::remove_file(&self.lock);
    }
}

/// `step-000100`.
pub fn checkpoint_name(step: u64) -> String {
    format!("step-{step:06}")
}

/// An open `metrics.jsonl`.
#[derive(Debug)]
pub struct MetricsLog {
    path: PathBuf,
    file: fs::File,
}

impl MetricsLog {
    /// Appends one object and flushes it to the file.
    pub fn append(&mut self, record: &impl Serialize) -> Result<()> {
        let line = serde_json::to_string(record).map_err(|e| TrainError::Input(e.to_string()))?;
        writeln!(self.file, "{line}").and_then(|_| self.file.flush()).map_err(|e| TrainError::io(&self.path, e))
    }
}

/// Writes a training checkpoint's weights into `dir`: the actor in Hugging Face layout with its tokenizer
/// (`actor/`, what `eval` and the next stage read), its parameters with their ids (`params.bpk`) and the
/// optimiser state keyed by them (`optimizer.bpk`), each file atomically.
pub fn write_weights(dir: &Path, actor: &Actor, tok: &TextTokenizer, optim: &ModuleOptimizer) -> Result<()> {
    actor.valid().save_dir_with(&dir.join(ACTOR_DIR), Some(tok))?;
    write_training_state(dir, actor, optim)
}

/// Reads what [`write_weights`] wrote in checkpoint `ck`: `actor` with the stored parameters and `fresh` (an
/// optimiser of the run's settings) with the stored state. A truncated or foreign file is an error naming it.
pub fn read_weights(ck: &Path, actor: Actor, fresh: ModuleOptimizer) -> Result<(Actor, ModuleOptimizer)> {
    read_training_state(ck, actor, fresh)
}

/// Writes what a resume needs of any trained module into checkpoint `dir`: its parameters with their ids
/// (`params.bpk`) and the optimiser state keyed by them (`optimizer.bpk`), each file atomically.
pub fn write_training_state<M: Module>(dir: &Path, module: &M, optim: &ModuleOptimizer) -> Result<()> {
    let params =
        module.clone().into_record().into_bytes().map_err(|e| TrainError::Input(format!("parameter record: {e:?}")))?;
    atomic_write(&dir.join("params.bpk"), &params)?;
    let opt = optim.into_bytes().map_err(|e| TrainError::Input(format!("optimiser record: {e:?}")))?;
    atomic_write(&dir.join("optimizer.bpk"), &opt)?;
    Ok(())
}

/// Reads what [`write_training_state`] wrote in checkpoint `ck` into `module` and `fresh`.
pub fn read_training_state<M: Module>(ck: &Path, module: M, fresh: ModuleOptimizer) -> Result<(M, ModuleOptimizer)> {
    let bytes = |path: &Path| -> Result<Bytes> {
        fs::read(path).map(Bytes::from_bytes_vec).map_err(|e| TrainError::io(path, e))
    };
    let params = ck.join("params.bpk");
    let record = ModuleRecord::from_bytes(bytes(&params)?)
        .map_err(|e| TrainError::file(&params, format!("not a parameter record (truncated?): {e:?}")))?;
    let module = module.try_load_record(record).map_err(|e| TrainError::file(&params, format!("{e:?}")))?;
    let opt = ck.join("optimizer.bpk");
    let optim = fresh
        .from_bytes(bytes(&opt)?)
        .map_err(|e| TrainError::file(&opt, format!("not an optimiser record (truncated?): {e:?}")))?;
    Ok((module, optim))
}

/// Whether process `pid` is alive (Linux: `/proc/<pid>`; elsewhere a lock is always taken as live).
fn process_alive(pid: u32) -> bool {
    if cfg!(target_os = "linux") {
        pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists()
    } else {
        true
    }
}

/// Reads a format-versioned JSON file written by [`write_json`].
pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let bytes = fs::read(path).map_err(|e| TrainError::io(path, e))?;
    let v: serde_json::Value = serde_json::from_slice(&bytes)
        .map_err(|e| TrainError::file(path, format!("not valid JSON (truncated?): {e}")))?;
    match v.get("format_version").and_then(|x| x.as_u64()) {
        Some(CHECKPOINT_FORMAT_VERSION) => {}
        other => {
            return Err(TrainError::file(
                path,
                format!("format_version is {other:?}, this build reads {CHECKPOINT_FORMAT_VERSION}"),
            ))
        }
    }
    serde_json::from_value(v).map_err(|e| TrainError::file(path, e.to_string()))
}

/// Writes `value` as pretty JSON, atomically.
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(|e| TrainError::Input(e.to_string()))?;
    atomic_write(path, text.as_bytes()).map_err(TrainError::from)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_live_lock_is_refused_and_released_on_drop() {
        let tmp = tempfile::tempdir().expect("temp dir");
        let run = RunDir::open(tmp.path()).expect("first opener");
        // This process is alive: a second opener is refused.
        let err = RunDir::open(tmp.path()).expect_err("locked");
        assert!(err.to_string().contains("locked by process"), "{err}");
        drop(run);
        let _again = RunDir::open(tmp.path()).expect("released");
        // A lock of a dead process is taken over.
        drop(_again);
        fs::write(tmp.path().join(LOCK_FILE), "4000000000\n").expect("fake lock");
        RunDir::open(tmp.path()).expect("a stale lock is taken over");
    }

    #[test]
    fn a_changed_config_is_refused_with_the_difference() {
        let tmp = tempfile::tempdir().expect("temp dir");
        let run = RunDir::open(tmp.path()).expect("opens");
        run.write_or_check_config("a = 1\nb = 2\n").expect("first write");
        run.write_or_check_config("a = 1\nb = 2\n").expect("same settings");
        let err = run.write_or_check_config("a = 1\nb = 3\n").expect_err("changed");
        assert!(err.to_string().contains("`b = 2` (run) against `b = 3` (now)"), "{err}");
    }

    #[test]
    fn checkpoints_are_pruned_and_latest_points_at_the_newest() {
        let tmp = tempfile::tempdir().expect("temp dir");
        let run = RunDir::open(tmp.path()).expect("opens");
        for step in [10, 20, 30, 40, 50] {
            run.write_checkpoint(step, 2, 20, |d| {
                fs::write(d.join("x"), step.to_string()).map_err(|e| TrainError::io(d, e))
            })
            .expect("writes");
        }
        let mut names: Vec<String> = fs::read_dir(tmp.path().join(CHECKPOINTS_DIR))
            .expect("lists")
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        // The newest two (40, 50) and every 20th (20, 40).
        assert_eq!(names, vec!["latest", "step-000020", "step-000040", "step-000050"]);
        assert_eq!(run.latest().expect("reads"), Some(tmp.path().join(CHECKPOINTS_DIR).join("step-000050")));
    }

    #[test]
    fn metrics_are_cut_back_to_the_checkpoint() {
        let tmp = tempfile::tempdir().expect("temp dir");
        let run = RunDir::open(tmp.path()).expect("opens");
        let mut m = run.metrics_from(0).expect("opens");
        for step in 1..=5u64 {
            m.append(&serde_json::json!({ "step": step, "loss": step as f64 })).expect("appends");
        }
        drop(m);
        let _m = run.metrics_from(3).expect("cuts");
        let text = fs::read_to_string(tmp.path().join(METRICS_FILE)).expect("reads");
        assert_eq!(text.lines().count(), 3, "{text}");
    }

    #[test]
    fn wrong_versions_and_truncated_state_name_the_file() {
        let tmp = tempfile::tempdir().expect("temp dir");
        let p = tmp.path().join("state.json");
        fs::write(&p, "{\"format_version\": 99, \"step\": 1}").expect("writes");
        let err = read_json::<serde_json::Value>(&p).expect_err("wrong version");
        assert!(err.to_string().contains("state.json") && err.to_string().contains("format_version"), "{err}");
        fs::write(&p, "{\"format_version\": 1, \"st").expect("writes");
        let err = read_json::<serde_json::Value>(&p).expect_err("truncated");
        assert!(err.to_string().contains("state.json") && err.to_string().contains("truncated"), "{err}");
    }
}
