//! Positions: the 3-D MRoPE position ids of a prompt (`get_rope_index`, spec §4), the interleaved MRoPE cos/sin
//! tables (spec §5), the vision tower's 2-D rotary tables and the bilinear resampling taps of its learned position
//! table (spec §2). All computed on the host in f32, as Hugging Face does.

use crate::config::{TextConfig, VisionConfig};
use crate::error::{ModelError, Result};

/// Token modality, as `mm_token_type_ids`: 0 text, 1 image, 2 video.
pub const TEXT: u8 = 0;
/// Image placeholder tokens.
pub const IMAGE: u8 = 1;
/// Video placeholder tokens.
pub const VIDEO: u8 = 2;

/// MRoPE position ids of a batch: `ids[axis][row][token]` with axis (t, h, w), and per-row `rope_deltas`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PositionIds {
    /// `[3][B][L]`.
    pub ids: Vec<Vec<Vec<i64>>>,
    /// `max(position) + 1 - L` per row.
    pub rope_deltas: Vec<i64>,
}

/// Computes MRoPE position ids (`get_rope_index`). `token_types[b][l]` is [`TEXT`] / [`IMAGE`] / [`VIDEO`];
/// `attention_mask[b][l]` is 1 for real tokens (padding gets position 0); `grids` are the `(t, h, w)` patch grids
/// of the images in prompt order, consumed across rows in order; `merge` is the spatial merge size.
/// Video placeholders are not implemented (partial): they are an error.
pub fn rope_index(
    token_types: &[Vec<u8>],
    attention_mask: Option<&[Vec<i64>]>,
    grids: &[[usize; 3]],
    merge: usize,
) -> Result<PositionIds> {
    let b = token_types.len();
    let mut ids = vec![vec![Vec::new(); b]; 3];
    let mut deltas = Vec::with_capacity(b);
    let mut next_grid = 0usize;
    for (row, types) in token_types.iter().enumerate() {
        let l = types.len();
        let mask: Vec<bool> = match attention_mask {
            Some(m) => {
                let r = m.get(row).ok_or_else(|| ModelError::Input("attention_mask has fewer rows".into()))?;
                if r.len() != l {
                    return Err(ModelError::Input(format!("attention_mask row {row} has length {}, not {l}", r.len())));
                }
                r.iter().map(|&x| x != 0).collect()
            }
            None => vec![true; l],
        };
        let real: Vec<usize> = (0..l).filter(|&i| mask[i]).collect();
        let mut pos = vec![[0i64; 3]; real.len()];
        let mut cur: i64 = 0;
        let mut k = 0usize;
        while k < real.len() {
            let ty = types[real[k]];
            match ty {
                TEXT => {
                    pos[k] = [cur; 3];
                    cur += 1;
                    k += 1;
                }
                IMAGE => {
                    let g = grids.get(next_grid).ok_or_else(|| {
                        ModelError::Input(format!("more image runs than image_grid_thw rows ({})", grids.len()))
                    })?;
                    next_grid += 1;
                    if g[1] % merge != 0 || g[2] % merge != 0 {
                        return Err(ModelError::Input(format!("grid {g:?} is not divisible by merge size {merge}")));
                    }
                    let (lt, lh, lw) = (g[0], g[1] / merge, g[2] / merge);
                    let n = lt * lh * lw;
                    if k + n > real.len() || (0..n).any(|j| types[real[k + j]] != IMAGE) {
                        return Err(ModelError::Input(format!(
                            "row {row}: image grid {g:?} needs {n} consecutive image tokens at position {}",
                            real[k]
                        )));
                    }
                    let mut mx = cur;
                    for ti in 0..lt {
                        for hi in 0..lh {
                            for wi in 0..lw {
                                let p = [ti as i64 + cur, hi as i64 + cur, wi as i64 + cur];
                                mx = mx.max(p[0]).max(p[1]).max(p[2]);
                                pos[k] = p;
                                k += 1;
                            }
                        }
                    }
                    cur = mx + 1;
                }
                VIDEO => return Err(ModelError::Input("video placeholders are not supported".into())),
                other => return Err(ModelError::Input(format!("unknown token type {other}"))),
            }
        }
        let mut full = vec![[0i64; 3]; l];
        for (j, &i) in real.iter().enumerate() {
            full[i] = pos[j];
        }
        let max = pos.iter().flat_map(|p| p.iter().copied()).max().unwrap_or(-1);
        deltas.push(max + 1 - l as i64);
        for (axis, out) in ids.iter_mut().enumerate() {
            out[row] = full.iter().map(|p| p[axis]).collect();
        }
    }
    if next_grid != grids.len() {
        return Err(ModelError::Input(format!(
            "image_grid_thw has {} rows but the prompt has {next_grid} image runs",
            grids.len()
        )));
    }
    Ok(PositionIds { ids, rope_deltas: deltas })
}

/// Text inverse frequencies `1 / theta^(2i/hd)` in f32 (as torch computes them).
pub fn text_inv_freq(c: &TextConfig) -> Vec<f32> {
    let hd = c.head_dim;
    (0..hd / 2).map(|i| 1.0f32 / (c.rope_theta as f32).powf((2 * i) as f32 / hd as f32)).collect()
}

/// Interleaved-MRoPE cos/sin for one token with positions `(t, h, w)`: `head_dim` values each
/// (the `head_dim/2` frequencies repeated twice). Frequency j takes h if `j%3==1 && j < 3*sec_h`,
/// w if `j%3==2 && j < 3*sec_w`, else t.
pub fn mrope_row(inv: &[f32], section: [usize; 3], pos: [i64; 3], cos: &mut Vec<f32>, sin: &mut Vec<f32>) {
    let half = inv.len();
    let angle = |j: usize| {
        let axis = if j % 3 == 1 && j < 3 * section[1] {
            1
        } else if j % 3 == 2 && j < 3 * section[2] {
            2
        } else {
            0
        };
        (pos[axis] as f32) * inv[j]
    };
    let start = cos.len();
    for j in 0..half {
        let a = angle(j);
        cos.push(a.cos());
        sin.push(a.sin());
    }
    cos.extend_from_within(start..start + half);
    sin.extend_from_within(start..start + half);
}

/// Interleaved-MRoPE tables for a batch: `(cos, sin)`, each `[B * L * head_dim]` row-major.
pub fn mrope_tables(c: &TextConfig, ids: &[Vec<Vec<i64>>]) -> (Vec<f32>, Vec<f32>) {
    let inv = text_inv_freq(c);
    let (mut cos, mut sin) = (Vec::new(), Vec::new());
    for ((t_row, h_row), w_row) in ids[0].iter().zip(&ids[1]).zip(&ids[2]) {
        for ((&t, &h), &w) in t_row.iter().zip(h_row).zip(w_row) {
            mrope_row(&inv, c.mrope_section, [t, h, w], &mut cos, &mut sin);
        }
    }
    (cos, sin)
}

/// `(row, col)` of each patch of the images, in merge-block order, repeated per temporal step.
pub fn vision_patch_coords(grids: &[[usize; 3]], merge: usize) -> Vec<[usize; 2]> {
    let mut out = Vec::new();
    for g in grids {
        let (t, h, w) = (g[0], g[1], g[2]);
        for _ in 0..t {
            for br in 0..h / merge {
                for bc in 0..w / merge {
                    for r in 0..merge {
                        for c in 0..merge {
                            out.push([br * merge + r, bc * merge + c]);
                        }
                    }
                }
            }
        }
    }
    out
}

/// Vision 2-D rotary tables `(cos, sin)`, each `[N * head_dim]`: columns `[row·inv ‖ col·inv]` repeated twice,
/// `inv = 1/theta^(arange(0, hd/2, 2)/(hd/2))`.
pub fn vision_rope_tables(c: &VisionConfig, coords: &[[usize; 2]]) -> (Vec<f32>, Vec<f32>) {
    let dim = c.head_dim() / 2;
    let inv: Vec<f32> =
        (0..dim / 2).map(|i| 1.0f32 / (c.rope_theta as f32).powf((2 * i) as f32 / dim as f32)).collect();
    let (mut cos, mut sin) = (Vec::new(), Vec::new());
    for &[r, col] in coords {
        let freqs: Vec<f32> = inv.iter().map(|&f| r as f32 * f).chain(inv.iter().map(|&f| col as f32 * f)).collect();
        for _ in 0..2 {
            cos.extend(freqs.iter().map(|a| a.cos()));
            sin.extend(freqs.iter().map(|a| a.sin()));
        }
    }
    (cos, sin)
}

/// Bilinear taps (align_corners=True) of the `S×S` learned position table for each patch, in merge-block order
/// and repeated per temporal step: `(indices, weights)`, each `[N][4]` ordered (f_h,f_w), (f_h,c_w), (c_h,f_w),
/// (c_h,c_w).
pub fn pos_embed_taps(c: &VisionConfig, grids: &[[usize; 3]]) -> (Vec<[usize; 4]>, Vec<[f32; 4]>) {
    let s = c.pos_side();
    let m = c.spatial_merge_size;
    let axis = |n: usize| -> Vec<(usize, usize, f32)> {
        let step = (s - 1) as f32 / (n.max(2) - 1) as f32;
        (0..n)
            .map(|i| {
                let src = if n == 1 { 0.0 } else { i as f32 * step };
                let f = src.floor();
                let fi = (f as usize).min(s - 1);
                (fi, (fi + 1).min(s - 1), src - f)
            })
            .collect()
    };
    let (mut idx, mut wts) = (Vec::new(), Vec::new());
    for g in grids {
        let (t, h, w) = (g[0], g[1], g[2]);
        let (ah, aw) = (axis(h), axis(w));
        let mut raster_i = Vec::with_capacity(h * w);
        let mut raster_w = Vec::with_capacity(h * w);
        for &(fh, ch, dh) in &ah {
            for &(fw, cw, dw) in &aw {
                raster_i.push([fh * s + fw, fh * s + cw, ch * s + fw, ch * s + cw]);
                raster_w.push([(1.0 - dh) * (1.0 - dw), (1.0 - dh) * dw, dh * (1.0 - dw), dh * dw]);
            }
        }
        for _ in 0..t {
            for br in 0..h / m {
                for bc in 0..w / m {
                    for r in 0..m {
                        for cc in 0..m {
                            let k = (br * m + r) * w + bc * m + cc;
                            idx.push(raster_i[k]);
                            wts.push(raster_w[k]);
                        }
                    }
                }
            }
        }
    }
    (idx, wts)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn oracle_example_positions() {
        // 4 text tokens + vision_start, a 1×10×12 image (30 tokens), vision_end and 11 more tokens: L = 47.
        let mut types = vec![TEXT; 5];
        types.extend(vec![IMAGE; 30]);
        types.extend(vec![TEXT; 12]);
        let p = rope_index(&[types], None, &[[1, 10, 12]], 2).expect("positions");
        assert_eq!(p.rope_deltas, vec![-24]);
        assert_eq!(p.ids[0][0][5], 5);
        assert_eq!(p.ids[1][0][5..35].iter().max(), Some(&9));
        assert_eq!(p.ids[2][0][5..35].iter().max(), Some(&10));
        assert_eq!((p.ids[1][0][11], p.ids[2][0][11]), (6, 5));
        assert_eq!(p.ids[0][0][35], 11);
        assert_eq!(p.ids[2][0][46], 22);
    }

    #[test]
    fn two_images_and_padding() {
        // [pad, text, img(1x2x2 -> 1 token), text, img(1x4x2 -> 2 tokens), text]
        let types = vec![TEXT, TEXT, IMAGE, TEXT, IMAGE, IMAGE, TEXT];
        let mask = vec![0, 1, 1, 1, 1, 1, 1];
        let p = rope_index(&[types], Some(&[mask]), &[[1, 2, 2], [1, 4, 2]], 2).expect("positions");
        assert_eq!(p.ids[0][0], vec![0, 0, 1, 2, 3, 3, 5]);
        assert_eq!(p.ids[1][0], vec![0, 0, 1, 2, 3, 4, 5]);
        assert_eq!(p.ids[2][0], vec![0, 0, 1, 2, 3, 3, 5]);
        assert_eq!(p.rope_deltas, vec![6 - 7]);
        let e = rope_index(&[vec![IMAGE; 3]], None, &[[1, 2, 2]], 2).unwrap_err();
        assert!(e.to_string().contains("more image runs than image_grid_thw rows (1)"), "{e}");
        let e = rope_index(&[vec![TEXT, IMAGE]], None, &[[1, 2, 2], [1, 2, 2]], 2).unwrap_err();
        assert!(e.to_string().contains("image_grid_thw has 2 rows but the prompt has 1"), "{e}");
    }

    #[test]
    fn interleaved_sections() {
        let c = crate::config::Qwen3VlConfig::preset("tiny").expect("tiny").text;
        let inv = text_inv_freq(&c);
        let (mut cos, mut sin) = (Vec::new(), Vec::new());
        mrope_row(&inv, c.mrope_section, [1, 2, 3], &mut cos, &mut sin);
        assert_eq!(cos.len(), 32);
        // j=1 -> h, j=2 -> w, j=3 -> t, j=15 -> t (>= 3*5), and the second half repeats the first.
        assert!((sin[1] - (2.0 * inv[1]).sin()).abs() < 1e-7);
        assert!((sin[2] - (3.0 * inv[2]).sin()).abs() < 1e-7);
        assert!((sin[3] - inv[3].sin()).abs() < 1e-7);
        assert!((sin[15] - inv[15].sin()).abs() < 1e-7);
        assert_eq!(cos[..16], cos[16..]);
    }
}
