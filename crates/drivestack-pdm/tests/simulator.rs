//! The simulator against the official states of every reference scenario (README §4 tolerances).

mod common;
use common::*;
use drivestack_pdm::interp::{history_states, pdm_reference_states, trajectory_reference};
use drivestack_pdm::simulator::simulate;
use drivestack_pdm::state::initial_state;
use drivestack_pdm::MetricCache;

const POSE_COLS: [usize; 6] = [0, 1, 2, 3, 4, 7];
const RATE_COLS: [usize; 5] = [5, 6, 8, 9, 10];
const ALL: [usize; 11] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10];

#[test]
fn reference_and_simulated_states_match_the_official_ones() {
    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    for name in scenario_names() {
        let cache = MetricCache::read(scenario_path(&name)).expect("scenario parses");
        let exp = expected(&name);
        let st = &exp["states"];
        let init = initial_state(&cache.ego);
        let model_ref = trajectory_reference(cache.t0_us, &init, &cache.trajectory);
        let pdm_ref = pdm_reference_states(cache.t0_us, &init, &cache.pdm_reference);
        let d_ref = max_diff(&model_ref, &states(&st["model_reference"]), &ALL).max(max_diff(
            &pdm_ref,
            &states(&st["pdm_reference"]),
            &ALL,
        ));
        assert!(d_ref <= 1e-9, "{name}: reference states differ by {d_ref}");
        let model_sim = simulate(&init, &model_ref).expect("finite");
        let pdm_sim = simulate(&init, &pdm_ref).expect("finite");
        let (em, ep) = (states(&st["model_simulated"]), states(&st["pdm_simulated"]));
        let d_pose = max_diff(&model_sim, &em, &POSE_COLS).max(max_diff(&pdm_sim, &ep, &POSE_COLS));
        let d_rate = max_diff(&model_sim, &em, &RATE_COLS).max(max_diff(&pdm_sim, &ep, &RATE_COLS));
        assert!(d_pose <= 1e-6, "{name}: simulated poses differ by {d_pose}");
        assert!(d_rate <= 1e-5, "{name}: simulated rates differ by {d_rate}");
        if let Some(h) = &cache.human_trajectory {
            let hr = trajectory_reference(cache.t0_us, &init, h);
            let hs = simulate(&init, &hr).expect("finite");
            let d = max_diff(&hs, &states(&st["human_simulated"]), &POSE_COLS);
            assert!(d <= 1e-6, "{name}: human simulated differs by {d}");
        }
        if let Some(hist) = &cache.ego_history {
            let h = history_states(cache.t0_us, hist);
            let d = max_diff(&h, &states(&st["history"]), &ALL);
            assert!(d <= 1e-9, "{name}: history differs by {d}");
        }
        if let Some(prev) = &cache.prev {
            let pi = initial_state(&prev.ego);
            let pr = trajectory_reference(prev.t0_us, &pi, &prev.trajectory);
            let ps = simulate(&pi, &pr).expect("finite");
            let d = max_diff(&ps, &states(&st["prev_model_simulated"]), &POSE_COLS);
            assert!(d <= 1e-6, "{name}: prev simulated differs by {d}");
        }
        worst = (worst.0.max(d_ref), worst.1.max(d_pose), worst.2.max(d_rate));
        eprintln!("{name}: ref {d_ref:.2e} pose {d_pose:.2e} rate {d_rate:.2e}");
    }
    eprintln!("worst: {worst:?}");
}
