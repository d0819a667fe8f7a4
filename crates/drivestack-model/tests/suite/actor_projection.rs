//! The BEV encoder's pillar projection uses drivestack_scene's camera model: a 3-D point 10 m ahead lands in the
//! front camera exactly where the rasterizer draws a small box at that point.

use drivestack_model::actor::bev::{BevConfig, PillarProjection};
use drivestack_model::actor::presets::preset;
use drivestack_raster::render3d::{CameraView, Cuboid, DrawList, Rasterizer};
use drivestack_raster::Color;
use drivestack_scene::{navsim_rig, CameraName};

#[test]
fn a_point_ten_metres_ahead_projects_where_the_rasterizer_draws_it() {
    let (w, h) = (320u32, 180u32);
    let front = navsim_rig().into_iter().find(|c| c.name == CameraName::F0).expect("front camera");
    let cam = front.resized(w, h);
    for target in [[10.0, 0.0, 1.0], [10.0, 1.5, 0.5], [10.0, -2.0, 2.0]] {
        // The rasterizer: a 10 cm cube centred on the point, white on black.
        let view = CameraView::new(&front, w, h, [0.0; 3]);
        let mut list = DrawList::new();
        let cube = Cuboid { center: target, yaw: 0.0, length: 0.1, width: 0.1, height: 0.1 };
        list.cuboid(&view, &cube, &[Color::WHITE; 6], None);
        let mut img = image::RgbImage::new(w, h);
        Rasterizer::new(false).render(&list, &mut img, Color::BLACK);
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
        for (x, y, p) in img.enumerate_pixels() {
            if p.0[0] > 128 {
                sx += x as f64 + 0.5;
                sy += y as f64 + 0.5;
                n += 1.0;
            }
        }
        assert!(n > 0.0, "the rasterizer drew the box at {target:?}");
        let (u_r, v_r) = (sx / n, sy / n);
        // The encoder's projection: one pillar with one anchor at the point.
        let proj = PillarProjection::new(std::slice::from_ref(&cam), &[vec![target]]);
        assert!(proj.visible[0]);
        let [u, v] = proj.uv[0];
        let (u_e, v_e) = (u as f64 * w as f64, v as f64 * h as f64);
        assert!(
            (u_e - u_r).abs() < 1.0 && (v_e - v_r).abs() < 1.0,
            "{target:?}: encoder ({u_e}, {v_e}) vs raster ({u_r}, {v_r})"
        );
    }
    // Straight ahead at the camera's height lands on the principal point's column.
    let p = PillarProjection::new(std::slice::from_ref(&cam), &[vec![[11.7, 0.0, 1.52]]]);
    assert!((p.uv[0][0] - 0.5).abs() < 1e-4);
    // Behind the front camera: not visible.
    let p = PillarProjection::new(std::slice::from_ref(&cam), &[vec![[-10.0, 0.0, 1.0]]]);
    assert!(!p.visible[0]);
}

#[test]
fn pillars_follow_bevformer_anchors_and_the_grid() {
    let cfg = preset("tiny").expect("tiny").config;
    let c: BevConfig = cfg.bev.clone();
    // z anchors: linspace(0.5, 7.5, 4) above the pillar bottom at -2 m.
    let z = c.anchor_heights();
    let want = [-1.5, 0.8333333, 3.1666667, 5.5];
    for (a, b) in z.iter().zip(want) {
        assert!((a - b).abs() < 1e-6, "{z:?}");
    }
    let pts = c.pillar_points();
    assert_eq!(pts.len(), 64);
    // Row 0 is the farthest ahead, column 0 the farthest left: cell (0, 0) centres at (28, 28) for 8 m cells.
    assert_eq!(pts[0][0][..2], [28.0, 28.0]);
    assert_eq!(pts[63][3][..2], [-28.0, -28.0]);
    // A pillar ahead is seen by the front camera, one behind by none of the L0 / F0 / R0 cameras.
    let rig = navsim_rig();
    let cams: Vec<_> = cfg
        .bev_cameras
        .iter()
        .map(|n| rig.iter().find(|r| r.name == *n).expect("camera").resized(c.image_size.0, c.image_size.1))
        .collect();
    let proj = PillarProjection::new(&cams, &pts);
    let hits = proj.hit_counts();
    let ahead = 3 * 8 + 3; // row 3 (x = +4 m), column 3 (y = +4 m)
    let behind = 7 * 8 + 4; // row 7 (x = -28 m)
    assert!(hits[ahead] >= 1, "{hits:?}");
    assert_eq!(hits[behind], 0, "{hits:?}");
}
