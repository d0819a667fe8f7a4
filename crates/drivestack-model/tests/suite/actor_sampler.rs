//! The bilinear sampler: values at cell centres and between them, zero padding, and gradients (to the map and
//! to the locations) against central finite differences.

use drivestack_model::actor::bev::sampler::{bilinear_sample, grouped_maps, map_indices};
use drivestack_model::burn::tensor::{Tensor, TensorData};
use drivestack_model::cpu_device;

const H: usize = 3;
const W: usize = 4;
const C: usize = 2;

/// Two 3×4 maps with 2 channels: value = 10·map + row + 0.1·col (channel 0) and its negative (channel 1).
fn table() -> Vec<f32> {
    let mut t = Vec::new();
    for m in 0..2 {
        for r in 0..H {
            for c in 0..W {
                let v = 10.0 * m as f32 + r as f32 + 0.1 * c as f32;
                t.extend([v, -v]);
            }
        }
    }
    t
}

fn sample_host(table: &[f32], maps: &[usize], xs: &[f32], ys: &[f32]) -> Vec<f32> {
    let device = cpu_device();
    let t = Tensor::<2>::from_data(TensorData::new(table.to_vec(), [2 * H * W, C]), &device);
    let x = Tensor::<1>::from_data(TensorData::new(xs.to_vec(), [xs.len()]), &device);
    let y = Tensor::<1>::from_data(TensorData::new(ys.to_vec(), [ys.len()]), &device);
    bilinear_sample(t, H, W, &map_indices(maps, &device), x, y).into_data().try_to_vec::<f32>().expect("f32")
}

#[test]
fn samples_centres_midpoints_and_pads_with_zero() {
    let t = table();
    // Centre of cell (row 1, col 2) of map 1; halfway between columns 0 and 1 of row 0, map 0; fully outside.
    let out = sample_host(&t, &[1, 0, 0, 1], &[2.5, 1.0, -3.0, 0.25], &[1.5, 0.5, 1.5, 0.5]);
    assert!((out[0] - 11.2).abs() < 1e-5, "{out:?}");
    assert!((out[1] + 11.2).abs() < 1e-5);
    assert!((out[2] - 0.05).abs() < 1e-6, "{out:?}");
    assert_eq!(out[4], 0.0);
    // x = 0.25 is a quarter pixel left of cell 0's centre: 3/4 of cell 0 and 1/4 of the zero padding.
    assert!((out[6] - 0.75 * 10.0).abs() < 1e-5, "{out:?}");
}

#[test]
fn gradients_match_finite_differences() {
    let device = cpu_device().autodiff();
    let t0 = table();
    let maps = [0usize, 1, 1, 0, 1];
    let xs0 = [0.8f32, 2.3, 3.9, 1.37, 0.2];
    let ys0 = [0.7f32, 1.2, 2.6, 2.1, 0.9];
    // Loss = Σ_k Σ_c w[k, c] · sample[k, c] with fixed weights.
    let wts: Vec<f32> = (0..maps.len() * C).map(|i| 0.3 + 0.17 * i as f32).collect();
    let loss_host = |t: &[f32], xs: &[f32], ys: &[f32]| -> f64 {
        sample_host(t, &maps, xs, ys).iter().zip(&wts).map(|(a, b)| (*a as f64) * (*b as f64)).sum()
    };
    let t = Tensor::<2>::from_data(TensorData::new(t0.clone(), [2 * H * W, C]), &device).require_grad();
    let x = Tensor::<1>::from_data(TensorData::new(xs0.to_vec(), [5]), &device).require_grad();
    let y = Tensor::<1>::from_data(TensorData::new(ys0.to_vec(), [5]), &device).require_grad();
    let w = Tensor::<2>::from_data(TensorData::new(wts.clone(), [5, C]), &device);
    let out = bilinear_sample(t.clone(), H, W, &map_indices(&maps, &device), x.clone(), y.clone());
    let grads = (out * w).sum().backward();
    let gx = x.grad(&grads).expect("x grad").into_data().try_to_vec::<f32>().expect("f32");
    let gy = y.grad(&grads).expect("y grad").into_data().try_to_vec::<f32>().expect("f32");
    let gt = t.grad(&grads).expect("table grad").into_data().try_to_vec::<f32>().expect("f32");
    let eps = 1e-2f32;
    for k in 0..5 {
        let (mut xp, mut xm) = (xs0, xs0);
        xp[k] += eps;
        xm[k] -= eps;
        let fd = (loss_host(&t0, &xp, &ys0) - loss_host(&t0, &xm, &ys0)) / (2.0 * eps as f64);
        assert!((fd - gx[k] as f64).abs() < 2e-3 * (1.0 + fd.abs()), "dx[{k}]: fd {fd} vs {}", gx[k]);
        let (mut yp, mut ym) = (ys0, ys0);
        yp[k] += eps;
        ym[k] -= eps;
        let fd = (loss_host(&t0, &xs0, &yp) - loss_host(&t0, &xs0, &ym)) / (2.0 * eps as f64);
        assert!((fd - gy[k] as f64).abs() < 2e-3 * (1.0 + fd.abs()), "dy[{k}]: fd {fd} vs {}", gy[k]);
    }
    // The map gradient is linear: perturb a few entries.
    let mut nonzero = 0;
    for i in [0usize, 3, 9, 14, 27, 30, 41, 47] {
        let (mut tp, mut tm) = (t0.clone(), t0.clone());
        tp[i] += 0.5;
        tm[i] -= 0.5;
        let fd = loss_host(&tp, &xs0, &ys0) - loss_host(&tm, &xs0, &ys0);
        assert!((fd - gt[i] as f64).abs() < 1e-4, "dtable[{i}]: fd {fd} vs {}", gt[i]);
        nonzero += usize::from(gt[i].abs() > 1e-6);
    }
    assert!(nonzero >= 3, "the probed entries include sampled cells");
}

#[test]
fn grouped_maps_follow_the_attention_layouts() {
    let device = cpu_device();
    let ints = |t: drivestack_model::burn::tensor::Tensor<1, drivestack_model::burn::tensor::Int>| -> Vec<i64> {
        t.into_data().convert::<i64>().try_to_vec::<i64>().expect("i64")
    };
    // Spatial cross-attention: [B, cams, Q, heads, P] points, point (b, cam, q, h, p) reads (b * cams + cam) * heads + h.
    let (b, cams, q, nh, np) = (2usize, 3usize, 4usize, 2usize, 3usize);
    let mut expect = Vec::new();
    for bi in 0..b {
        for cam in 0..cams {
            for _ in 0..q {
                for h in 0..nh {
                    expect.extend(std::iter::repeat_n(((bi * cams + cam) * nh + h) as i64, np));
                }
            }
        }
    }
    assert_eq!(ints(grouped_maps(b * cams, q, nh, np, &device)), expect);
    // Temporal self-attention: [B, Q, queue, heads, P], point (b, q, t, h, p) reads (b * queue + t) * heads + h.
    let queue = 2;
    let mut expect = Vec::new();
    for bi in 0..b {
        for _ in 0..q {
            for t in 0..queue {
                for h in 0..nh {
                    expect.extend(std::iter::repeat_n(((bi * queue + t) * nh + h) as i64, np));
                }
            }
        }
    }
    assert_eq!(ints(grouped_maps(b, q, queue * nh, np, &device)), expect);
    // One map per sample.
    assert_eq!(ints(grouped_maps(2, 3, 1, 1, &device)), vec![0, 0, 0, 1, 1, 1]);
}
