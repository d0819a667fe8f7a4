//! The DriveStack-VLA planner with its critic (paper §3.5, Fig. S1): one prefill of the actor, the greedy plan
//! and K − 1 sampled candidates from that one prefix (its KV cache forked), the score head ranks them, and the
//! gate takes the best or, when its score is below δ_s, refines it within Δ_max.

use std::path::{Path, PathBuf};

use drivestack_model::actor::checkpoint::load_tokenizer;
use drivestack_model::actor::{ActionDecoding, Actor, Observation};
use drivestack_model::burn::tensor::{Tensor, TensorData};
use drivestack_model::cpu_device;
use drivestack_model::critic::gate::{choose, Choice};
use drivestack_model::critic::{Critic, POSE_DIMS};
use drivestack_model::tokenizer::TextTokenizer;
use drivestack_tokenizer::ActionTokenizer;
use serde::{Deserialize, Serialize};

use crate::critic_train::CRITIC_DIR;
use crate::error::{Result, TrainError};
use crate::eval::{codebook_dir, resolve_checkpoint, resolve_checkpoint_of};
use crate::grpo::candidate_plan;
use crate::run::ACTOR_DIR;

/// The planner's switches.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    /// Candidates: the greedy plan and K − 1 sampled ones (the paper's K = 4).
    pub k: usize,
    /// Refine a best candidate scored below δ_s.
    pub refine: bool,
    /// δ_s. The paper leaves it open; of 0.5 and 0.8, 0.8 gave the higher mean held-out EPDMS on world 1's three
    /// seeds (0.717 against 0.714: within the spread; see the README's stage-3 section).
    pub delta_s: f32,
    /// Sampling temperature of the further candidates.
    pub temperature: f32,
    /// Grammar-masked sampling (the critic can only score candidates that decode).
    pub grammar: bool,
    /// Keep a refined plan only when the score head rates it above the candidate it came from (not in the
    /// paper: a check by the critic's own judge, one more score of one trajectory).
    #[serde(default)]
    pub refine_check: bool,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig { k: 4, refine: true, delta_s: 0.8, temperature: 1.0, grammar: true, refine_check: false }
    }
}

/// What the planner did on one observation.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanChoice {
    /// The decodable candidates' plans (the greedy one first when it decodes).
    pub candidates: Vec<Vec<[f64; 3]>>,
    /// Their generated ids (with the end id), same order.
    pub tokens: Vec<Vec<u32>>,
    /// Their predicted scores ŝ.
    pub scores: Vec<f32>,
    /// Whether the greedy plan decodes (then it is candidate 0).
    pub greedy_decodes: bool,
    /// The gate's choice.
    pub choice: Choice,
    /// The plan driven: the chosen candidate, refined when the gate said so (and the check, when on, agreed).
    pub plan: Vec<[f64; 3]>,
    /// Whether the plan driven is the refined one.
    pub refined: bool,
    /// ŝ of the refined plan, when the gate refined.
    pub refined_score: Option<f32>,
}

/// One observation's decodable candidates with their predicted scores, before the gate.
pub struct ScoredCandidates {
    /// The plans, in drawing order (the greedy one first when it decodes).
    pub candidates: Vec<Vec<[f64; 3]>>,
    /// Their generated ids (with the end id).
    pub tokens: Vec<Vec<u32>>,
    /// Their predicted scores ŝ.
    pub scores: Vec<f32>,
    /// Each one's index among the drawn candidates (0 the greedy plan, j ≥ 1 the j-th sampled one).
    pub drawn: Vec<usize>,
    /// `E_h = P_h(E)` of the observation, for the refinement head.
    pub env_h: Tensor<3>,
}

/// A host copy of a tensor's values.
fn host_f32<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().map_err(|e| TrainError::Input(format!("{e:?}")))
}

/// Whether `path` is a critic run (or one of its checkpoints).
pub fn is_critic_run(path: &Path) -> bool {
    resolve_checkpoint_of(path, CRITIC_DIR).is_ok_and(|ck| ck.join(CRITIC_DIR).is_dir())
}

/// The actor checkpoint a critic run serves (its `config.toml`'s `actor`).
pub fn critic_actor(run: &Path) -> Result<PathBuf> {
    let mut dir = run.to_path_buf();
    // A checkpoint directory of the run: the run is two levels up.
    if run.join(CRITIC_DIR).is_dir() {
        dir = run.join("../..");
    }
    let path = dir.join(crate::run::CONFIG_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| TrainError::io(&path, e))?;
    let v: toml::Value = toml::from_str(&text).map_err(|e| TrainError::file(&path, format!("not TOML: {e}")))?;
    let actor = v
        .get("actor")
        .and_then(|a| a.as_str())
        .ok_or_else(|| TrainError::file(&path, "actor: missing (the critic run names the actor it serves)"))?;
    Ok(PathBuf::from(actor))
}

/// An actor with its critic.
pub struct CriticPlanner {
    /// The actor (frozen).
    pub actor: Actor,
    /// Its critic.
    pub critic: Critic,
    /// The actor's text tokenizer.
    pub tok: TextTokenizer,
    /// The run's action codebook.
    pub codebook: ActionTokenizer,
    /// The actor checkpoint.
    pub actor_checkpoint: PathBuf,
    /// The critic checkpoint.
    pub critic_checkpoint: PathBuf,
    /// The switches.
    pub config: PlannerConfig,
}

impl CriticPlanner {
    /// Loads the critic of run (or checkpoint) `path` and the actor it serves.
    pub fn load(path: &Path, config: PlannerConfig) -> Result<CriticPlanner> {
        if config.k == 0 || !(config.temperature.is_finite() && config.temperature > 0.0) {
            return Err(TrainError::Input(format!(
                "planner: k {} must be at least 1 and the temperature {} finite and > 0",
                config.k, config.temperature
            )));
        }
        let ck = resolve_checkpoint_of(path, CRITIC_DIR)?;
        let critic_dir = ck.join(CRITIC_DIR);
        let device = cpu_device();
        let critic = Critic::load_dir(&critic_dir, &device)?;
        let actor_ck = resolve_checkpoint(&critic_actor(path)?)?;
        let actor_dir = actor_ck.join(ACTOR_DIR);
        let actor = Actor::load_dir(&actor_dir, &device)?;
        if actor.config.vlm.text.hidden_size != critic.config.d_model {
            return Err(TrainError::file(&critic_dir, "the critic was trained for an actor of another width"));
        }
        let tok = load_tokenizer(&actor_dir)?
            .ok_or_else(|| TrainError::file(&actor_dir, "no tokenizer.json: the actor cannot write its prompt"))?;
        let cb = codebook_dir(&actor_ck)?;
        let codebook = ActionTokenizer::load(&cb).map_err(|e| TrainError::file(&cb, e.to_string()))?;
        Ok(CriticPlanner { actor, critic, tok, codebook, actor_checkpoint: actor_ck, critic_checkpoint: ck, config })
    }

    /// Plans `obs`: one prefill, K candidates from its prefix, scored, gated, maybe refined. `seed` seeds the
    /// sampled candidates. `None` when no candidate decodes.
    pub fn plan(&self, obs: &Observation, seed: u64) -> Result<Option<PlanChoice>> {
        let c = self.config;
        match self.scored_candidates(obs, seed, c.k)? {
            Some(scored) => self.decide(&scored, c.k, c.refine).map(Some),
            None => Ok(None),
        }
    }

    /// The first half of [`CriticPlanner::plan`] for `k` candidates: one prefill, the greedy plan and `k` − 1
    /// sampled ones from its prefix, each scored by the score head. Sampled candidate j depends on the seed and j
    /// only, so the candidates of a smaller K are the first ones of these (what `eval --sweep-k` relies on).
    pub fn scored_candidates(&self, obs: &Observation, seed: u64, k: usize) -> Result<Option<ScoredCandidates>> {
        let c = self.config;
        let end = self.codebook.vocabulary().end_id;
        let prefix = self.actor.prefill(&self.tok, obs)?;
        let env = prefix
            .env
            .clone()
            .ok_or_else(|| TrainError::Input("the actor's prompt has no camera or BEV tokens".into()))?;
        let mut all: Vec<Vec<u32>> = Vec::with_capacity(k);
        for t in self.actor.decode_actions(&prefix, ActionDecoding::Greedy)?.tokens {
            all.push(t.into_iter().chain([end]).collect());
        }
        if k > 1 {
            let decoding = ActionDecoding::Sample { temperature: c.temperature, seed };
            for mut t in self.actor.decode_candidates_with(&prefix, 0, k - 1, decoding, c.grammar)?.tokens {
                if c.grammar {
                    t.push(end);
                }
                all.push(t);
            }
        }
        let (mut candidates, mut tokens, mut drawn) = (Vec::new(), Vec::new(), Vec::new());
        for (j, ids) in all.into_iter().enumerate() {
            if let Some(plan) = candidate_plan(&self.codebook, &ids) {
                candidates.push(plan);
                tokens.push(ids);
                drawn.push(j);
            }
        }
        if candidates.is_empty() {
            return Ok(None);
        }
        let device = self.actor.device();
        let (n, t) = (candidates.len(), candidates[0].len());
        let flat: Vec<f32> = candidates.iter().flatten().flat_map(|p| p.map(|v| v as f32)).collect();
        let trajs = Tensor::<4>::from_data(TensorData::new(flat, [1, n, t, POSE_DIMS]), &device);
        let env_h = self.critic.project(env);
        let scores = host_f32(self.critic.score(trajs, self.critic.pool(env_h.clone())))?;
        Ok(Some(ScoredCandidates { candidates, tokens, scores, drawn, env_h }))
    }

    /// The second half of [`CriticPlanner::plan`]: the gate over the candidates among the first `k` drawn (at
    /// least one must decode), and the refinement when the gate says so and `refine` is on.
    pub fn decide(&self, scored: &ScoredCandidates, k: usize, refine: bool) -> Result<PlanChoice> {
        let keep: Vec<usize> = (0..scored.candidates.len()).filter(|&i| scored.drawn[i] < k).collect();
        let pick = |v: &[Vec<[f64; 3]>]| keep.iter().map(|&i| v[i].clone()).collect::<Vec<_>>();
        let candidates = pick(&scored.candidates);
        let tokens: Vec<Vec<u32>> = keep.iter().map(|&i| scored.tokens[i].clone()).collect();
        let scores: Vec<f32> = keep.iter().map(|&i| scored.scores[i]).collect();
        let greedy_decodes = scored.drawn.first() == Some(&0);
        let choice = choose(&scores, self.config.delta_s, refine)
            .ok_or_else(|| TrainError::Input(format!("none of the first {k} candidates decodes")))?;
        let (plan, refined, refined_score) = match choice {
            Choice::Take { index } => (candidates[index].clone(), false, None),
            Choice::Refine { index } => {
                let t = candidates[index].len();
                let device = self.actor.device();
                let v: Vec<f32> = candidates[index].iter().flat_map(|p| p.map(|x| x as f32)).collect();
                let tau0 = Tensor::<3>::from_data(TensorData::new(v, [1, t, POSE_DIMS]), &device);
                let tau_ref = self.critic.refine(tau0, scored.env_h.clone());
                let pooled = self.critic.pool(scored.env_h.clone());
                let s_ref = host_f32(self.critic.score(tau_ref.clone().unsqueeze_dim(1), pooled))?[0];
                let r = host_f32(tau_ref)?;
                let plan = r.chunks(POSE_DIMS).map(|p| [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]).collect();
                if self.config.refine_check && s_ref.partial_cmp(&scores[index]) != Some(std::cmp::Ordering::Greater) {
                    (candidates[index].clone(), false, Some(s_ref))
                } else {
                    (plan, true, Some(s_ref))
                }
            }
        };
        Ok(PlanChoice { candidates, tokens, scores, greedy_decodes, choice, plan, refined, refined_score })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::codebook_dir;
    use crate::test_support::{stage1_run, world};
    use drivestack_model::actor::bench::synthetic_observation;
    use drivestack_model::actor::passes::pass_counts;
    use drivestack_model::critic::CriticConfig;

    /// A planner over a one-step `tiny` stage-1 actor and fresh heads.
    fn planner(dir: &Path, config: PlannerConfig) -> CriticPlanner {
        let (scenes, maps) = world();
        stage1_run(dir, &scenes, &maps, 1);
        let actor_checkpoint = resolve_checkpoint(dir).expect("a checkpoint");
        let actor_dir = actor_checkpoint.join(ACTOR_DIR);
        let device = cpu_device();
        let actor = Actor::load_dir(&actor_dir, &device).expect("the actor loads");
        let tok = load_tokenizer(&actor_dir).expect("reads").expect("a tokenizer");
        let codebook = ActionTokenizer::load(codebook_dir(&actor_checkpoint).expect("a codebook")).expect("loads");
        let critic =
            Critic::new(CriticConfig::for_actor(actor.config.vlm.text.hidden_size), 3, &device).expect("heads");
        let critic_checkpoint = actor_checkpoint.clone();
        CriticPlanner { actor, critic, tok, codebook, actor_checkpoint, critic_checkpoint, config }
    }

    #[test]
    fn the_k_candidates_share_one_prefill_and_one_batched_tail() {
        let tmp = tempfile::tempdir().expect("temp dir");
        // δ_s above any score: the gate refines.
        let mut p = planner(tmp.path(), PlannerConfig { k: 4, delta_s: 2.0, ..PlannerConfig::default() });
        let obs = synthetic_observation(&p.actor.config, 3, false);
        let bev = u64::from(p.actor.bev.is_some());

        let before = pass_counts();
        let four = p.plan(&obs, 9).expect("plans").expect("grammar-masked candidates decode");
        let d4 = pass_counts().since(before);
        assert_eq!((d4.bev_encoder, d4.vision_encoder, d4.prefill), (bev, 1, 1), "{d4:?}");
        assert_eq!(four.candidates.len(), 4);
        assert!(matches!(four.choice, Choice::Refine { .. }));
        assert_ne!(four.plan, four.candidates[four.choice.index()], "the refined plan moved");
        assert!(four.refined && four.refined_score.is_some());
        // With the check, the refined plan is driven exactly when the score head rates it above its candidate.
        p.config.refine_check = true;
        let checked = p.plan(&obs, 9).expect("plans").expect("decodes");
        let (i, s_ref) = (checked.choice.index(), checked.refined_score.expect("refinement ran"));
        assert_eq!(s_ref, four.refined_score.unwrap());
        assert_eq!(checked.refined, s_ref > checked.scores[i]);
        let unrefined = checked.plan == checked.candidates[i];
        assert_eq!(unrefined, !checked.refined);
        p.config.refine_check = false;

        p.config.k = 1;
        let before = pass_counts();
        p.plan(&obs, 9).expect("plans").expect("decodes");
        let d1 = pass_counts().since(before);
        assert_eq!((d1.bev_encoder, d1.vision_encoder, d1.prefill), (bev, 1, 1), "{d1:?}");
        assert!(d1.decode_step > 0);
        // K = 4: the greedy tail and one batched tail of the 3 sampled candidates, as many steps as K = 2.
        assert_eq!(d4.decode_step, 2 * d1.decode_step, "{d4:?} against {d1:?}");
        p.config.k = 2;
        let before = pass_counts();
        let two = p.plan(&obs, 9).expect("plans").expect("decodes");
        assert_eq!(pass_counts().since(before).decode_step, d4.decode_step);

        // The candidates of a smaller K are the first ones of a larger K's (same seed).
        let scored = p.scored_candidates(&obs, 9, 4).expect("scores").expect("decodes");
        assert_eq!(scored.drawn, [0, 1, 2, 3]);
        let nested = p.decide(&scored, 2, true).expect("decides");
        assert_eq!(nested.candidates, two.candidates);
        assert_eq!(nested.scores, two.scores);
        assert_eq!(nested.plan, two.plan);
        assert_eq!(scored.candidates, four.candidates);
    }
}
