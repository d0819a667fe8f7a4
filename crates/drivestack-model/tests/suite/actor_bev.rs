//! The BEV encoder: temporal alignment of the previous BEV by ego motion, the temporal self-attention reading
//! it, and gradients reaching the backbone through the sampled locations.

use drivestack_model::actor::bench::synthetic_observation;
use drivestack_model::actor::bev::{align_previous, BevGrid, PreviousBev};
use drivestack_model::actor::presets::preset;
use drivestack_model::actor::{Actor, BevMode};
use drivestack_model::burn::tensor::{Tensor, TensorData};
use drivestack_model::cpu_device;
use drivestack_scene::Pose2;

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32")
}

#[test]
fn the_previous_bev_moves_with_the_ego() {
    let device = cpu_device();
    let grid = BevGrid { h: 8, w: 8, range_x: 32.0, range_y: 32.0 };
    // A marker in cell (row 2, col 5): x = 12 m ahead, y = -12 m (right), in the previous ego frame.
    let mut prev = vec![0.0f32; 64];
    prev[2 * 8 + 5] = 1.0;
    let t = Tensor::<3>::from_data(TensorData::new(prev, [1, 64, 1]), &device);
    // The ego drove 8 m (one cell) forward: the marker is now 4 m ahead, one row closer to the ego.
    let moved = host(align_previous(t.clone(), &grid, Pose2::new(8.0, 0.0, 0.0)));
    assert!((moved[3 * 8 + 5] - 1.0).abs() < 1e-5, "{moved:?}");
    assert!((moved.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    // Standing still changes nothing.
    let same = host(align_previous(t.clone(), &grid, Pose2::new(0.0, 0.0, 0.0)));
    assert!((same[2 * 8 + 5] - 1.0).abs() < 1e-5);
    let turned = host(align_previous(t, &grid, Pose2::new(0.0, 0.0, std::f64::consts::FRAC_PI_2)));
    let at = turned.iter().position(|&x| (x - 1.0).abs() < 1e-4).expect("marker kept");
    // After a 90° left turn, current cell (x, y) is previous (−y, x): the marker at previous (12, −12) is now at
    // (−12, −12), behind-right.
    assert_eq!((at / 8, at % 8), (5, 5), "{turned:?}");
}

#[test]
fn the_temporal_attention_reads_the_previous_bev_and_gradients_reach_the_backbone() {
    let mut p = preset("tiny").expect("tiny");
    p.config.mode = BevMode::DeepStack;
    let device = cpu_device().autodiff();
    let actor = Actor::new(p.config.clone(), p.special, 4, &device).expect("actor");
    let obs = synthetic_observation(&p.config, 6, false);
    let first = actor.encode_bev(&obs).expect("bev").expect("some");
    let mut next = obs.clone();
    next.previous_bev = Some(PreviousBev { bev: first.clone().detach(), motion: Pose2::new(2.0, 0.0, 0.05) });
    let second = actor.encode_bev(&next).expect("bev").expect("some");
    let (a, b) = (host(first.clone()), host(second.clone()));
    let diff = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
    assert!(diff > 1e-3, "the previous BEV changes the current one ({diff})");
    // d(BEV)/d(stem weights) is non-zero: the spatial cross-attention's samples carry gradients to the images'
    // features; and the sampling-offset layer gets gradients through the sampled locations.
    let grads = (second * first.detach()).sum().backward();
    let enc = actor.bev.as_ref().expect("encoder");
    let g_stem = enc.backbone.stem.weight.grad(&grads).expect("stem grad");
    assert!(host(g_stem).iter().any(|x| x.abs() > 0.0));
    let g_off = enc.sca.sampling_offsets.weight.grad(&grads).expect("offset grad");
    assert!(host(g_off).iter().any(|x| x.abs() > 0.0));
    let g_tsa = enc.tsa.sampling_offsets.weight.grad(&grads).expect("tsa offset grad");
    assert!(host(g_tsa).iter().any(|x| x.abs() > 0.0));
}
