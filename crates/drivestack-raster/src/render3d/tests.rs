use super::*;
use crate::color::Color;
use drivestack_scene::{navsim_rig, Camera};
use image::RgbImage;

const RED: Color = Color::rgb(255, 0, 0);
const BLUE: Color = Color::rgb(0, 0, 255);
const GREEN: Color = Color::rgb(0, 255, 0);

fn front() -> Camera {
    navsim_rig().remove(0)
}

fn render(view: &CameraView, list: &DrawList, aa: bool) -> RgbImage {
    let mut img = RgbImage::new(view.width, view.height);
    Rasterizer::new(aa).render(list, &mut img, Color::BLACK);
    img
}

fn px(img: &RgbImage, x: u32, y: u32) -> [u8; 3] {
    img.get_pixel(x, y).0
}

fn count(img: &RgbImage, c: [u8; 3]) -> usize {
    img.pixels().filter(|p| p.0 == c).count()
}

#[test]
fn a_known_point_lands_on_the_expected_pixel() {
    // CAM_F0 at 1920 x 1120: f = 1545, principal point (960, 560), mounted at (1.7, 0, 1.52), tilted up 1.5°.
    let view = CameraView::new(&front(), 1920, 1120, [0.0; 3]);
    let (u, v, d) = view.project([21.7, 0.0, 1.52]).unwrap();
    let tilt = 1.5f64.to_radians();
    assert!((u - 960.0).abs() < 1e-6, "{u}");
    assert!((v - (560.0 + 1545.0 * tilt.tan())).abs() < 1e-6, "{v}");
    assert!((d - 20.0 * tilt.cos()).abs() < 1e-9, "{d}");
    // A point 3 m to the left at the same depth lands 1545 · 3 / d px left of the centre.
    let (u2, _, _) = view.project([21.7, 3.0, 1.52]).unwrap();
    assert!((u2 - (960.0 - 1545.0 * 3.0 / d)).abs() < 0.5, "{u2}");
    // Drawn: a 0.2 m square face there covers that pixel and nothing far from it.
    let mut list = DrawList::new();
    let sq = [[21.7, 0.1, 1.42], [21.7, -0.1, 1.42], [21.7, -0.1, 1.62], [21.7, 0.1, 1.62]];
    list.face(&view, &sq, RED, None);
    let img = render(&view, &list, false);
    assert_eq!(px(&img, 960, v as u32), [255, 0, 0]);
    let side = 1545.0 * 0.2 / d;
    let n = count(&img, [255, 0, 0]) as f64;
    assert!((n - side * side).abs() < 2.0 * side + 2.0, "{n} vs {}", side * side);
    assert_eq!(px(&img, 960 + side as u32 + 2, v as u32), [0, 0, 0]);
    // The virtual-camera offset moves the viewpoint: lifted, the same point appears higher in the image.
    let lifted = CameraView::new(&front(), 1920, 1120, [-2.0, 0.0, 0.8]);
    let (_, v3, d3) = lifted.project([21.7, 0.0, 1.52]).unwrap();
    assert!(v3 > v && (d3 - d - 2.0 * tilt.cos()).abs() < 0.05, "{v3} {d3}");
}

#[test]
fn boxes_behind_the_camera_are_clipped_never_mirrored() {
    let view = CameraView::new(&front(), 480, 280, [0.0; 3]);
    let mut list = DrawList::new();
    let colors = [RED; 6];
    // Wholly behind the camera: nothing.
    list.cuboid(&view, &Cuboid::on_ground(-6.0, 2.0, 0.0, 4.0, 2.0, 1.5), &colors, None);
    list.face(&view, &[[-3.0, 1.0, 0.0], [-3.0, -1.0, 0.0], [-3.0, -1.0, 3.0], [-3.0, 1.0, 3.0]], RED, None);
    list.ground_polygon(
        &view,
        &[[[-8.0, -3.0, 0.0], [-4.0, -3.0, 0.0], [-4.0, 3.0, 0.0], [-8.0, 3.0, 0.0]]],
        RED,
        None,
    );
    list.polyline(&view, &[[-2.0, -5.0, 0.0], [-9.0, 5.0, 0.0]], 4.0, RED, None);
    let img = render(&view, &list, false);
    assert_eq!(count(&img, [255, 0, 0]), 0, "something behind the camera was drawn");

    // A long box beside the ego, from behind the camera to 6 m ahead of it, on the left: only its front part
    // is drawn, all of it on the left half of the image (a mirrored projection would land on the right, upside
    // down).
    let mut list = DrawList::new();
    list.cuboid(&view, &Cuboid::on_ground(1.7, 3.0, 0.0, 12.0, 2.0, 1.6), &[BLUE; 6], None);
    let img = render(&view, &list, false);
    let blue: Vec<(u32, u32)> =
        img.enumerate_pixels().filter(|(_, _, p)| p.0 == [0, 0, 255]).map(|(x, y, _)| (x, y)).collect();
    assert!(blue.len() > 1000, "the visible part must be drawn: {}", blue.len());
    assert!(blue.iter().all(|&(x, _)| x < 240), "mirrored pixels on the right half");
    // Its top face is above the camera (1.6 m vs 1.52 m) only slightly: the box must reach the left edge.
    assert!(blue.iter().any(|&(x, _)| x == 0));

    // A ground polygon and a line from behind the camera to far ahead: drawn below the horizon only.
    let mut list = DrawList::new();
    list.ground_polygon(
        &view,
        &[[[-10.0, -1.0, 0.0], [60.0, -1.0, 0.0], [60.0, 1.0, 0.0], [-10.0, 1.0, 0.0]]],
        GREEN,
        None,
    );
    let img = render(&view, &list, false);
    let horizon = view.project([1.0e5, 0.0, 0.0]).unwrap().1;
    let green: Vec<(u32, u32)> =
        img.enumerate_pixels().filter(|(_, _, p)| p.0 == [0, 255, 0]).map(|(x, y, _)| (x, y)).collect();
    assert!(green.len() > 500);
    assert!(green.iter().all(|&(_, y)| y as f64 + 0.5 >= horizon), "ground above the horizon");
    assert_eq!(px(&img, 240, 279), [0, 255, 0], "the road under the camera reaches the bottom edge");
}

#[test]
fn a_near_box_occludes_a_far_one_whatever_the_order() {
    let view = CameraView::new(&front(), 480, 280, [0.0; 3]);
    let near = Cuboid::on_ground(12.0, 0.0, 0.0, 2.0, 2.0, 3.0);
    let far = Cuboid::on_ground(30.0, 0.0, 0.3, 4.0, 8.0, 6.0);
    let centre = view.project([12.0, 0.0, 1.5]).unwrap();
    let beside = view.project([28.0, 3.0, 1.5]).unwrap();
    for near_first in [true, false] {
        let mut list = DrawList::new();
        if near_first {
            list.cuboid(&view, &near, &[RED; 6], None);
            list.cuboid(&view, &far, &[BLUE; 6], None);
        } else {
            list.cuboid(&view, &far, &[BLUE; 6], None);
            list.cuboid(&view, &near, &[RED; 6], None);
        }
        for aa in [false, true] {
            let img = render(&view, &list, aa);
            assert_eq!(px(&img, centre.0 as u32, centre.1 as u32), [255, 0, 0], "near_first {near_first} aa {aa}");
            assert_eq!(px(&img, beside.0 as u32, beside.1 as u32), [0, 0, 255]);
        }
    }
}

#[test]
fn cuboid_faces_get_their_own_colours() {
    // A box ahead turned 45° to the left: from the camera its back (normal -45° back) and left (normal 135°)
    // faces point towards the camera, and the top too (the camera is above it); front, right and bottom are culled.
    let view = CameraView::new(&front(), 480, 280, [0.0; 3]);
    let b = Cuboid::on_ground(15.0, 0.0, std::f64::consts::FRAC_PI_4, 4.0, 4.0, 1.0);
    let colors = [
        Color::rgb(1, 0, 0),
        Color::rgb(2, 0, 0),
        Color::rgb(3, 0, 0),
        Color::rgb(4, 0, 0),
        Color::rgb(5, 0, 0),
        Color::rgb(6, 0, 0),
    ];
    let mut list = DrawList::new();
    list.cuboid(&view, &b, &colors, None);
    let img = render(&view, &list, false);
    let seen: std::collections::BTreeSet<u8> = img.pixels().filter(|p| p.0 != [0, 0, 0]).map(|p| p.0[0]).collect();
    assert_eq!(seen, [2, 3, 5].into_iter().collect(), "back, left and top");
}

#[test]
fn ground_polygons_keep_their_holes_and_lines_their_width() {
    let view = CameraView::new(&front(), 480, 280, [0.0; 3]);
    let ring = |x0: f64, x1: f64, y0: f64, y1: f64| vec![[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]];
    let mut list = DrawList::new();
    list.ground_polygon(&view, &[ring(8.0, 30.0, -6.0, 6.0), ring(14.0, 20.0, -2.0, 2.0)], GREEN, None);
    let img = render(&view, &list, false);
    let hole = view.project([17.0, 0.0, 0.0]).unwrap();
    let solid = view.project([25.0, 4.0, 0.0]).unwrap();
    assert_eq!(px(&img, hole.0 as u32, hole.1 as u32), [0, 0, 0]);
    assert_eq!(px(&img, solid.0 as u32, solid.1 as u32), [0, 255, 0]);

    // A line along the image's horizontal at 20 m: 7 px wide in every column it crosses.
    let mut list = DrawList::new();
    list.polyline(&view, &[[21.7, 2.0, 1.52], [21.7, -2.0, 1.52]], 7.0, RED, None);
    let img = render(&view, &list, false);
    let col = view.project([21.7, 0.0, 1.52]).unwrap().0 as u32;
    let n = (0..280).filter(|&y| px(&img, col, y) == [255, 0, 0]).count();
    assert_eq!(n, 7);
    // Anti-aliased, the same line has partly covered pixels at its edges, and the same total ink (±1 px).
    let img = render(&view, &list, true);
    let ink: f64 = (0..280).map(|y| px(&img, col, y)[0] as f64 / 255.0).sum();
    assert!((ink - 7.0).abs() < 1.0, "{ink}");
}

#[test]
fn depth_fade_darkens_with_distance_and_hides_beyond_the_limit() {
    let view = CameraView::new(&front(), 480, 280, [0.0; 3]);
    let fade = Some(Fade { max_depth: 120.0 });
    let mut list = DrawList::new();
    let wall = |x: f64, y: f64| [[x, y + 1.0, 0.0], [x, y - 1.0, 0.0], [x, y - 1.0, 2.0], [x, y + 1.0, 2.0]];
    list.face(&view, &wall(61.7, 0.0), Color::rgb(200, 100, 50), fade);
    list.face(&view, &wall(131.7, 5.0), Color::rgb(200, 100, 50), fade);
    let img = render(&view, &list, false);
    let p = view.project([61.7, 0.0, 1.0]).unwrap();
    let a = (120.0 - p.2) / 120.0;
    let got = px(&img, p.0 as u32, p.1 as u32);
    assert_eq!(got, [(200.0 * a).round() as u8, (100.0 * a).round() as u8, (50.0 * a).round() as u8]);
    let q = view.project([131.7, 5.0, 1.0]).unwrap();
    assert_eq!(px(&img, q.0 as u32, q.1 as u32), [0, 0, 0], "beyond 120 m nothing is drawn");
}

#[test]
fn band_rendering_is_deterministic_and_matches_a_single_pass() {
    // The same list rendered twice into reused buffers gives identical images (the z-buffer is reset).
    let view = CameraView::new(&front(), 300, 200, [0.0; 3]);
    let mut list = DrawList::new();
    for k in 0..20 {
        let x = 8.0 + 3.0 * k as f64;
        list.cuboid(
            &view,
            &Cuboid::on_ground(x, (k as f64 * 1.7).sin() * 5.0, k as f64, 4.0, 2.0, 1.6),
            &[RED, BLUE, GREEN, RED, BLUE, GREEN],
            None,
        );
    }
    let mut r = Rasterizer::new(false);
    let mut a = RgbImage::new(300, 200);
    let mut b = RgbImage::new(300, 200);
    r.render(&list, &mut a, Color::BLACK);
    r.render(&list, &mut b, Color::BLACK);
    assert_eq!(a, b);
    assert!(count(&a, [0, 0, 0]) < 300 * 200);
}
