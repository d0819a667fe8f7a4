//! Spatial cross-attention samples only the (camera, query) pairs whose camera sees the pillar (BEVFormer's
//! rebatching): its output equals the dense form, which samples every pair and masks the unseen points, written
//! out here as the reference; a projection nobody sees adds only the output projection's bias.

use drivestack_model::actor::bench::synthetic_observation;
use drivestack_model::actor::bev::sampler::{bilinear_sample, grouped_maps};
use drivestack_model::actor::bev::sca::SpatialCrossAttention;
use drivestack_model::actor::bev::PillarProjection;
use drivestack_model::actor::init::Init;
use drivestack_model::actor::presets::preset;
use drivestack_model::burn::tensor::{activation, Tensor, TensorData};
use drivestack_model::cpu_device;

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32")
}

/// The dense form: every (camera, query) pair sampled, points of unseen anchors weighted zero.
fn dense(
    sca: &SpatialCrossAttention,
    query: Tensor<3>,
    residual: Tensor<3>,
    feats: &[Tensor<4>],
    proj: &PillarProjection,
) -> Tensor<3> {
    let device = query.device();
    let [b, q, c] = query.dims();
    let (nh, nl, np) = (sca.heads, sca.levels, sca.points);
    let dh = c / nh;
    let (ncam, na) = (proj.cameras, proj.anchors);
    let per_anchor = np / na;
    let offsets = sca.sampling_offsets.forward(query.clone()).reshape([b, 1, q, nh, nl, np, 2]);
    let weights = activation::softmax(sca.attention_weights.forward(query).reshape([b, q, nh, nl * np]), 3)
        .reshape([b, 1, q, nh, nl, np]);
    let point = |k: usize| {
        let (cq, p) = (k / np, k % np);
        cq * na + p / per_anchor
    };
    let vis: Vec<f32> = (0..ncam * q * np).map(|k| if proj.visible[point(k)] { 1.0 } else { 0.0 }).collect();
    let vis = Tensor::<5>::from_data(TensorData::new(vis, [1, ncam, q, 1, np]), &device);
    let maps = grouped_maps(b * ncam, q, nh, np, &device);
    let mut total: Option<Tensor<5>> = None;
    for (l, feat) in feats.iter().enumerate() {
        let [bc, _, hl, wl] = feat.dims();
        let value = sca.value_proj.forward(feat.clone().reshape([bc, c, hl * wl]).swap_dims(1, 2));
        let table = value.reshape([bc, hl * wl, nh, dh]).swap_dims(1, 2).reshape([bc * nh * hl * wl, dh]);
        let rx: Vec<f32> = (0..ncam * q * np).map(|k| proj.uv[point(k)][0] * wl as f32).collect();
        let ry: Vec<f32> = (0..ncam * q * np).map(|k| proj.uv[point(k)][1] * hl as f32).collect();
        let rx = Tensor::<5>::from_data(TensorData::new(rx, [1, ncam, q, 1, np]), &device);
        let ry = Tensor::<5>::from_data(TensorData::new(ry, [1, ncam, q, 1, np]), &device);
        let off = offsets.clone().narrow(4, l, 1).reshape([b, 1, q, nh, np, 2]);
        let n = b * ncam * q * nh * np;
        let x = (rx + off.clone().narrow(5, 0, 1).reshape([b, 1, q, nh, np])).reshape([n]);
        let y = (ry + off.narrow(5, 1, 1).reshape([b, 1, q, nh, np])).reshape([n]);
        let sampled = bilinear_sample(table, hl, wl, &maps, x, y).reshape([b, ncam, q, nh, np, dh]);
        let w = weights.clone().narrow(4, l, 1).reshape([b, 1, q, nh, np]) * vis.clone();
        let level = (sampled * w.unsqueeze_dim::<6>(5)).sum_dim(4).reshape([b, ncam, q, nh, dh]);
        total = Some(match total {
            Some(t) => t + level,
            None => level,
        });
    }
    let counts: Vec<f32> = proj.hit_counts().iter().map(|&n| 1.0 / n.max(1) as f32).collect();
    let inv = Tensor::<3>::from_data(TensorData::new(counts, [1, q, 1]), &device);
    let out = total.expect("levels").sum_dim(1).reshape([b, q, c]) * inv;
    residual + sca.output_proj.forward(out)
}

fn setup() -> (SpatialCrossAttention, PillarProjection, Tensor<3>, Tensor<3>, Vec<Tensor<4>>) {
    let p = preset("tiny").expect("tiny");
    let bev = &p.config.bev;
    let device = cpu_device();
    let obs = synthetic_observation(&p.config, 1, false);
    let proj = PillarProjection::new(&obs.bev_calibrations, &bev.pillar_points());
    let c = bev.dim();
    let levels = 2;
    let mut init = Init::new(17, &device);
    let sca = SpatialCrossAttention::new(&mut init, c, bev.heads, levels, bev.sca_points);
    let b = 2;
    let q = bev.bev_h * bev.bev_w;
    // Larger offsets than the fresh module's, so that points cross cell and image borders.
    let query = init.gaussian([b, q, c], 3.0);
    let residual = init.gaussian([b, q, c], 1.0);
    let feats = vec![init.gaussian([b * bev.cameras, c, 8, 16], 1.0), init.gaussian([b * bev.cameras, c, 4, 8], 1.0)];
    (sca, proj, query, residual, feats)
}

#[test]
fn sampling_only_the_seen_pairs_equals_the_dense_form() {
    let (sca, proj, query, residual, feats) = setup();
    let pairs = proj.visible_pairs();
    let all = proj.cameras * proj.queries;
    assert!(!pairs.is_empty() && pairs.len() < all, "{} of {all} pairs seen: the test needs some of each", pairs.len());
    let fast = host(sca.forward(query.clone(), residual.clone(), &feats, &proj));
    let reference = host(dense(&sca, query, residual, &feats, &proj));
    let d = fast.iter().zip(&reference).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
    assert!(d < 1e-4, "rebatched and dense spatial cross-attention differ by {d}");
    // Every pair listed is seen by at least one anchor, and every seen pair is listed.
    for cam in 0..proj.cameras {
        for qi in 0..proj.queries {
            let seen = (0..proj.anchors).any(|a| proj.visible[(cam * proj.queries + qi) * proj.anchors + a]);
            assert_eq!(seen, pairs.contains(&(cam, qi)), "camera {cam}, query {qi}");
        }
    }
}

#[test]
fn a_projection_nobody_sees_adds_only_the_output_bias() {
    let (sca, mut proj, query, residual, feats) = setup();
    proj.visible.iter_mut().for_each(|v| *v = false);
    assert!(proj.visible_pairs().is_empty());
    let out = host(sca.forward(query.clone(), residual.clone(), &feats, &proj));
    let reference = host(dense(&sca, query, residual, &feats, &proj));
    let d = out.iter().zip(&reference).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
    assert!(d < 1e-5, "differs from the dense form by {d}");
}
