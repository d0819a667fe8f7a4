//! Near-plane clipping in camera space (z forward): segments and convex or simple polygons are cut at
//! `z = near` so that nothing behind the camera is ever projected (a point behind it would land mirrored).

/// The point of segment `a`–`b` at depth `near` (the caller guarantees that the segment crosses it).
#[inline]
fn at_near(a: [f64; 3], b: [f64; 3], near: f64) -> [f64; 3] {
    let t = (near - a[2]) / (b[2] - a[2]);
    [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), near]
}

/// The part of segment `a`–`b` with `z ≥ near`, or `None` when there is none.
pub(crate) fn clip_segment(a: [f64; 3], b: [f64; 3], near: f64) -> Option<([f64; 3], [f64; 3])> {
    match (a[2] >= near, b[2] >= near) {
        (true, true) => Some((a, b)),
        (false, false) => None,
        (true, false) => Some((a, at_near(a, b, near))),
        (false, true) => Some((at_near(a, b, near), b)),
    }
}

/// Sutherland–Hodgman clipping of the closed ring `ring` to the half-space `z ≥ near`, into `out` (cleared).
/// A simple polygon stays one ring (possibly with edges along the near plane); a ring wholly behind the plane
/// leaves `out` empty.
pub(crate) fn clip_ring(ring: &[[f64; 3]], near: f64, out: &mut Vec<[f64; 3]>) {
    out.clear();
    let n = ring.len();
    if n == 0 {
        return;
    }
    if ring.iter().all(|p| p[2] >= near) {
        out.extend_from_slice(ring);
        return;
    }
    for i in 0..n {
        let (a, b) = (ring[i], ring[(i + 1) % n]);
        let (ia, ib) = (a[2] >= near, b[2] >= near);
        if ia {
            out.push(a);
        }
        if ia != ib {
            out.push(at_near(a, b, near));
        }
    }
    if out.len() < 3 {
        out.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_are_cut_at_the_near_plane() {
        assert_eq!(clip_segment([0.0, 0.0, -1.0], [0.0, 0.0, -2.0], 0.1), None);
        let (a, b) = clip_segment([2.0, 0.0, -1.0], [0.0, 0.0, 3.0], 1.0).unwrap();
        assert_eq!(b, [0.0, 0.0, 3.0]);
        assert!((a[0] - 1.0).abs() < 1e-12 && a[2] == 1.0, "{a:?}");
    }

    #[test]
    fn rings_keep_only_the_front_part() {
        // A unit square in the x–z plane straddling z = 0.5.
        let sq = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 1.0], [0.0, 0.0, 1.0]];
        let mut out = Vec::new();
        clip_ring(&sq, 0.5, &mut out);
        assert_eq!(out.len(), 4);
        assert!(out.iter().all(|p| p[2] >= 0.5));
        let area: f64 = (0..4).map(|i| out[i][0] * out[(i + 1) % 4][2] - out[(i + 1) % 4][0] * out[i][2]).sum();
        assert!((area.abs() / 2.0 - 0.5).abs() < 1e-12);
        clip_ring(&sq, 2.0, &mut out);
        assert!(out.is_empty());
    }
}
