//! `drivestack plan`: one scene planned by a critic run — the candidates drawn from one prefill, their predicted
//! scores ŝ and their true PDMS / EPDMS (scored afterwards against the scene's future, which the planner never
//! sees), the gate's choice and the refined plan — as text or JSON and as a BEV picture.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Args;
use drivestack_pdm::{MetricCache, PreparedCache, V2Options};
use drivestack_raster::{render_scene_bev, save_png, score_color, BevPlotOptions, CameraRenderer, Color};
use drivestack_scene::dataset::Dataset;
use drivestack_scene::{Map, Pose2, Scene, Trajectory};
use drivestack_train::grpo::driving_scores;
use drivestack_train::observe::{observe, weather_of, ImageRoot, ObservationSpec};
use drivestack_train::planner::{CriticPlanner, PlanChoice, PlannerConfig};

use crate::commands::render::load_scene_and_map;

#[derive(Debug, Args)]
pub struct PlanArgs {
    /// A critic run (`drivestack train critic`) or one of its checkpoints.
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// The dataset.
    #[arg(long)]
    pub dataset: PathBuf,
    /// The scene token.
    #[arg(long)]
    pub scene: String,
    /// Candidates: the greedy plan and K − 1 sampled ones.
    #[arg(long, default_value_t = 4)]
    pub k: usize,
    #[command(flatten)]
    pub gate: crate::commands::train::GateArgs,
    /// Seed of the sampled candidates.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Also draw the scene with every candidate (coloured by true PDMS) and the driven plan (blue) into this PNG.
    #[arg(long)]
    pub picture: Option<PathBuf>,
}

fn trajectory(poses: &[[f64; 3]]) -> Trajectory {
    Trajectory::new(poses.iter().map(|p| Pose2::new(p[0], p[1], p[2])).collect(), 0.5)
}

/// One candidate of an explained plan.
pub struct CandidateRow {
    /// Its index among the decodable candidates.
    pub index: usize,
    /// `greedy` or `sampled`.
    pub source: &'static str,
    /// ŝ.
    pub predicted: f32,
    /// True PDMS and EPDMS (scored against the scene's future afterwards).
    pub pdms: f64,
    /// True EPDMS.
    pub epdms: f64,
    /// The poses.
    pub plan: Vec<[f64; 3]>,
}

/// One scene planned, with the truth beside each candidate.
pub struct Explained {
    /// The candidates.
    pub rows: Vec<CandidateRow>,
    /// The planner's choice.
    pub choice: PlanChoice,
    /// True PDMS of the driven plan.
    pub pdms: f64,
    /// True EPDMS of the driven plan.
    pub epdms: f64,
}

/// Plans `scene` with `planner` (sampling seed `seed`) and scores every candidate and the driven plan against the
/// scene's future; `None` when no candidate decodes.
pub fn explain(
    planner: &CriticPlanner,
    ds: &Dataset,
    scene: &Scene,
    map: &Map,
    seed: u64,
) -> Result<Option<Explained>> {
    let spec = ObservationSpec::of(&planner.actor.config, false);
    let weather = weather_of(ds.manifest().seed, &scene.log_name);
    let obs = observe(scene, map, &spec, weather, Some(ImageRoot(ds.dir())), &mut CameraRenderer::default())?;
    let Some(choice) = planner.plan(&obs, seed)? else { return Ok(None) };
    // The truth, for the reader only: the scene's future scores what the planner proposed.
    let cache = MetricCache::from_scene(scene, map)
        .and_then(|c| PreparedCache::new(&c))
        .with_context(|| format!("scene {}: building its metric cache", scene.token))?;
    let truth = |plan: &[[f64; 3]]| -> Result<(f64, f64)> {
        let s = driving_scores(&cache, plan, Some(V2Options::default()))?;
        Ok((s.pdms, s.epdms.unwrap_or(0.0)))
    };
    let mut rows = Vec::new();
    for (i, (plan, &predicted)) in choice.candidates.iter().zip(&choice.scores).enumerate() {
        let (pdms, epdms) = truth(plan)?;
        let source = if i == 0 && choice.greedy_decodes { "greedy" } else { "sampled" };
        rows.push(CandidateRow { index: i, source, predicted, pdms, epdms, plan: plan.clone() });
    }
    let (pdms, epdms) = truth(&choice.plan)?;
    Ok(Some(Explained { rows, choice, pdms, epdms }))
}

/// The scene with every candidate (coloured by true PDMS, labelled with ŝ and PDMS) and the driven plan (blue).
pub fn picture(ex: &Explained, scene: &Scene, map: &Map) -> image::RgbImage {
    let mut opts = BevPlotOptions::default();
    for r in &ex.rows {
        // Short enough for the legend: index, predicted score ŝ, true PDMS.
        let label = format!("{} s{:.2} p{:.2}", r.index, r.predicted, r.pdms);
        opts.trajectories.push((label, trajectory(&r.plan), score_color(r.pdms)));
    }
    let label = if ex.choice.refined { "refined plan" } else { "driven plan" };
    opts.trajectories.push((label.into(), trajectory(&ex.choice.plan), Color::rgb(40, 90, 230)));
    render_scene_bev(scene, map, &opts)
}

pub fn run(args: &PlanArgs) -> Result<ExitCode> {
    let ds = Dataset::open(&args.dataset)?;
    let (scene, map) = load_scene_and_map(&ds, &args.scene)?;
    let cfg = args.gate.apply(PlannerConfig { k: args.k, ..Default::default() });
    let planner = CriticPlanner::load(&args.checkpoint, cfg)?;
    let Some(ex) = explain(&planner, &ds, &scene, &map, args.seed)? else {
        bail!("scene {}: no candidate of the actor decodes", args.scene);
    };
    let (choice, pdms, epdms, refined) = (&ex.choice, ex.pdms, ex.epdms, ex.choice.refined);
    let rows: Vec<_> = ex.rows.iter().map(|r| (r.index, r.source, r.predicted, r.pdms, r.epdms, &r.plan)).collect();
    if args.json {
        let candidates: Vec<serde_json::Value> = rows
            .iter()
            .map(|(i, source, score, pdms, epdms, plan)| {
                serde_json::json!({"index": i, "source": source, "predicted": score, "pdms": pdms, "epdms": epdms,
                                   "poses": plan})
            })
            .collect();
        let v = serde_json::json!({
            "scene": args.scene, "candidates": candidates, "chosen": choice.choice.index(), "refined": refined,
            "delta_s": args.gate.delta_s, "plan": {"poses": choice.plan, "pdms": pdms, "epdms": epdms},
        });
        println!("{v}");
    } else {
        println!("scene {} ({} candidates, δ_s {})", args.scene, rows.len(), args.gate.delta_s);
        println!("{:>5}  {:<8} {:>9} {:>6} {:>6}", "cand", "source", "predicted", "PDMS", "EPDMS");
        for (i, source, score, p, e, _) in &rows {
            let mark = if *i == choice.choice.index() { " <- chosen" } else { "" };
            println!("{i:>5}  {source:<8} {score:>9.3} {p:>6.3} {e:>6.3}{mark}");
        }
        println!(
            "driven: candidate {}{}: PDMS {pdms:.3}, EPDMS {epdms:.3}",
            choice.choice.index(),
            if refined { ", refined" } else { "" }
        );
    }
    if let Some(out) = &args.picture {
        save_png(out, &picture(&ex, &scene, &map)).with_context(|| format!("writing {}", out.display()))?;
        if !args.json {
            println!("{}", out.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}
