use super::*;

const BG: Color = Color::rgb(255, 255, 255);
const INK: Color = Color::rgb(200, 0, 0);

fn square(x0: f64, y0: f64, x1: f64, y1: f64) -> Vec<Point2> {
    vec![Point2::new(x0, y0), Point2::new(x1, y0), Point2::new(x1, y1), Point2::new(x0, y1)]
}

fn px(c: &Canvas, x: u32, y: u32) -> [u8; 3] {
    c.image().get_pixel(x, y).0
}

#[test]
fn polygon_with_hole_leaves_the_hole_background() {
    let mut c = Canvas::new(40, 40, BG);
    let outer = square(5.0, 5.0, 35.0, 35.0);
    // The hole runs the same way as the exterior: even-odd must still cut it out.
    let hole = square(15.0, 15.0, 25.0, 25.0);
    c.fill_rings(&[outer, hole], FillRule::EvenOdd, INK);
    assert_eq!(px(&c, 20, 20), [255, 255, 255], "centre of the hole");
    assert_eq!(px(&c, 16, 16), [255, 255, 255], "inside the hole near its corner");
    assert_eq!(px(&c, 10, 10), [200, 0, 0], "ring body");
    assert_eq!(px(&c, 30, 20), [200, 0, 0], "ring body right of the hole");
    assert_eq!(px(&c, 2, 2), [255, 255, 255], "outside");
    // Pixel-aligned edges give exactly full or no coverage: count the ring's pixels.
    let inked = c.image().pixels().filter(|p| p.0 == [200, 0, 0]).count();
    assert_eq!(inked, 30 * 30 - 10 * 10);
}

#[test]
fn antialiased_edge_gets_fractional_coverage() {
    let mut c = Canvas::new(10, 10, Color::BLACK);
    // Right edge at x = 5.5: pixel 5 is half covered horizontally, on every sub-scanline.
    c.fill_polygon(&square(0.0, 0.0, 5.5, 10.0), Color::WHITE);
    assert_eq!(px(&c, 4, 3), [255, 255, 255]);
    assert_eq!(px(&c, 5, 3), [128, 128, 128]);
    assert_eq!(px(&c, 6, 3), [0, 0, 0]);
    // Bottom edge at y = 2.5: two of four sub-scanlines of row 2.
    let mut c = Canvas::new(10, 10, Color::BLACK);
    c.fill_polygon(&square(0.0, 0.0, 10.0, 2.5), Color::WHITE);
    assert_eq!(px(&c, 3, 2), [128, 128, 128]);
    assert_eq!(px(&c, 3, 3), [0, 0, 0]);
}

#[test]
fn without_antialiasing_pixel_centres_decide() {
    let mut c = Canvas::new(10, 10, Color::BLACK);
    c.set_antialias(false);
    c.fill_polygon(&square(0.0, 0.0, 5.6, 2.4), Color::WHITE);
    let colours: Vec<[u8; 3]> = c.image().pixels().map(|p| p.0).collect();
    assert!(colours.iter().all(|p| *p == [0, 0, 0] || *p == [255, 255, 255]), "binary coverage only");
    assert_eq!(px(&c, 5, 1), [255, 255, 255], "centre 5.5 < 5.6");
    assert_eq!(px(&c, 5, 2), [0, 0, 0], "centre y 2.5 > 2.4");
    assert_eq!(colours.iter().filter(|p| **p == [255, 255, 255]).count(), 6 * 2);
}

#[test]
fn alpha_blends_once_where_stroke_pieces_overlap() {
    let mut c = Canvas::new(40, 40, Color::BLACK);
    // An L-shaped polyline: the quad of each segment and the join disc overlap at the corner.
    let pts = [Point2::new(5.0, 20.5), Point2::new(20.5, 20.5), Point2::new(20.5, 5.0)];
    c.stroke_polyline(&pts, 5.0, Color::WHITE.with_alpha(0.5));
    assert_eq!(px(&c, 20, 20), [128, 128, 128], "corner blended once, not three times");
    assert_eq!(px(&c, 10, 20), [128, 128, 128]);
    assert_eq!(px(&c, 10, 10), [0, 0, 0]);
}

#[test]
fn thick_line_covers_its_width() {
    let mut c = Canvas::new(30, 30, Color::BLACK);
    c.stroke_polyline(&[Point2::new(2.0, 15.0), Point2::new(28.0, 15.0)], 4.0, Color::WHITE);
    for y in 13..17 {
        assert_eq!(px(&c, 15, y), [255, 255, 255], "row {y}");
    }
    assert_eq!(px(&c, 15, 12), [0, 0, 0]);
    assert_eq!(px(&c, 15, 17), [0, 0, 0]);
    assert_eq!(px(&c, 1, 15), [0, 0, 0], "butt end");
}

#[test]
fn dashes_have_gaps() {
    let line = [Point2::new(0.0, 5.0), Point2::new(7.0, 5.0), Point2::new(40.0, 5.0)];
    let pieces = dash_pieces(&line, 4.0, 6.0);
    // Dashes at [0,4), [10,14), [20,24), [30,34): four pieces; the first bends through no vertex.
    assert_eq!(pieces.len(), 4);
    assert_eq!(pieces[0], vec![Point2::new(0.0, 5.0), Point2::new(4.0, 5.0)]);
    assert_eq!(pieces[3], vec![Point2::new(30.0, 5.0), Point2::new(34.0, 5.0)]);
    let bend = dash_pieces(&[Point2::new(0.0, 0.0), Point2::new(3.0, 0.0), Point2::new(3.0, 3.0)], 5.0, 1.0);
    assert_eq!(bend[0], vec![Point2::new(0.0, 0.0), Point2::new(3.0, 0.0), Point2::new(3.0, 2.0)], "dash bends");

    let mut c = Canvas::new(40, 10, Color::BLACK);
    c.stroke_dashed(&line, 2.0, 4.0, 6.0, Color::WHITE);
    assert_eq!(px(&c, 2, 5), [255, 255, 255], "in the first dash");
    assert_eq!(px(&c, 7, 5), [0, 0, 0], "in the first gap");
    assert_eq!(px(&c, 12, 5), [255, 255, 255], "in the second dash");
}

#[test]
fn circle_area_and_outline() {
    let mut c = Canvas::new(60, 60, Color::BLACK);
    c.fill_circle(Point2::new(30.0, 30.0), 10.0, Color::WHITE);
    let total: f64 = c.image().pixels().map(|p| p.0[0] as f64 / 255.0).sum();
    let expected = std::f64::consts::PI * 100.0;
    assert!((total - expected).abs() / expected < 0.01, "area {total} vs {expected}");
    let mut c = Canvas::new(60, 60, Color::BLACK);
    c.stroke_circle(Point2::new(30.0, 30.0), 10.0, 2.0, Color::WHITE);
    assert_eq!(px(&c, 30, 30), [0, 0, 0], "centre of an outline stays empty");
    assert_eq!(px(&c, 39, 30), [255, 255, 255], "on the circle (ring 9 … 11 px from the centre)");
}

#[test]
fn arrow_has_a_head_wider_than_its_shaft() {
    let mut c = Canvas::new(60, 30, Color::BLACK);
    c.arrow(Point2::new(5.0, 15.0), Point2::new(55.0, 15.0), 2.0, 10.0, 12.0, Color::WHITE);
    assert_eq!(px(&c, 20, 15), [255, 255, 255], "shaft");
    assert_eq!(px(&c, 20, 11), [0, 0, 0], "beside the shaft");
    assert_eq!(px(&c, 46, 11), [255, 255, 255], "head base is wide");
    assert_eq!(px(&c, 56, 15), [0, 0, 0], "beyond the tip");
}

#[test]
fn shapes_off_the_canvas_and_degenerate_input_are_harmless() {
    let mut c = Canvas::new(20, 20, Color::BLACK);
    c.fill_polygon(&square(-1e6, -1e6, -1e5, -1e5), Color::WHITE);
    c.fill_polygon(&[Point2::new(f64::NAN, 0.0), Point2::new(1.0, 1.0), Point2::new(2.0, 0.0)], Color::WHITE);
    c.fill_polygon(&[Point2::new(1.0, 1.0), Point2::new(2.0, 2.0)], Color::WHITE);
    c.stroke_polyline(&[Point2::new(1e9, 1e9), Point2::new(2e9, 1e9)], 3.0, Color::WHITE);
    c.stroke_polyline(&[Point2::new(3.0, 3.0)], 3.0, Color::WHITE);
    c.fill_circle(Point2::new(-100.0, 5.0), 3.0, Color::WHITE);
    c.arrow(Point2::new(5.0, 5.0), Point2::new(5.0, 5.0), 1.0, 1.0, 1.0, Color::WHITE);
    assert!(c.image().pixels().all(|p| p.0 == [0, 0, 0]));
    // A huge polygon covering the canvas fills all of it.
    c.fill_polygon(&square(-1e6, -1e6, 1e6, 1e6), Color::WHITE);
    assert!(c.image().pixels().all(|p| p.0 == [255, 255, 255]));
}

#[test]
fn blit_copies_and_clips() {
    let src = RgbImage::from_fn(4, 3, |x, y| Rgb([x as u8, y as u8, 9]));
    let mut c = Canvas::new(5, 5, Color::BLACK);
    c.blit(&src, 3, -1);
    assert_eq!(px(&c, 3, 0), [0, 1, 9], "source (0, 1) lands at (3, 0)");
    assert_eq!(px(&c, 4, 1), [1, 2, 9]);
    assert_eq!(px(&c, 4, 2), [0, 0, 0], "below the clipped source");
    assert_eq!(px(&c, 2, 0), [0, 0, 0]);
    c.blit(&src, -10, 2);
    c.blit(&src, 0, 7);
    assert_eq!(c.image().pixels().filter(|p| p.0 != [0, 0, 0]).count(), 4);
}
