//! BEV plot tests on the hand-built world of `support`.

mod support;

use drivestack_raster::bev_plot::Swatch;
use drivestack_raster::{render_scene_bev, render_scene_bev_plot, BevLayout, BevPlotOptions, Color};
use drivestack_scene::{AgentKind, Point2, Pose2, Scene, Trajectory};
use image::RgbImage;
use support::{agent, map, scene};

fn at(img: &RgbImage, layout: &BevLayout, local: (f64, f64)) -> [u8; 3] {
    let (x, y) = layout.pixel_of(Point2::new(local.0, local.1)).expect("inside the view");
    img.get_pixel(x, y).0
}

fn rgb(c: Color) -> [u8; 3] {
    [c.r, c.g, c.b]
}

/// Pixels of exactly `c` in the view part of the image.
fn count_in_view(img: &RgbImage, layout: &BevLayout, c: Color) -> usize {
    let mut n = 0;
    for y in layout.header_height..layout.height {
        for x in 0..layout.view_width {
            if img.get_pixel(x, y).0 == rgb(c) {
                n += 1;
            }
        }
    }
    n
}

#[test]
fn image_has_the_layout_size_and_is_deterministic() {
    let opts = BevPlotOptions::default();
    let a = render_scene_bev(&scene(), &map(), &opts);
    let b = render_scene_bev(&scene(), &map(), &opts);
    let l = BevLayout::new(&opts);
    assert_eq!(a.dimensions(), (800 + 320, 800 + l.header_height));
    assert_eq!(a.dimensions(), (l.width, l.height));
    assert!(a == b, "same input, same pixels");
}

#[test]
fn known_agent_boxes_have_their_colour() {
    let opts = BevPlotOptions::default();
    let plot = render_scene_bev_plot(&scene(), &map(), &opts);
    let (img, l, st) = (&plot.image, &plot.layout, &opts.style);
    // The car sits at road (12, 1.75) = ego-local (12, 3.5), 4.5 × 2 m; sample its rear half, off the tick.
    assert_eq!(at(img, l, (11.0, 3.9)), rgb(st.vehicle));
    assert_eq!(at(img, l, (10.2, 3.0)), rgb(st.vehicle));
    // Just outside its side (width 2 m: local y 2.5 .. 4.5) the road shows.
    assert_ne!(at(img, l, (11.0, 4.8)), rgb(st.vehicle));
    // The pedestrian at road (16.75, 6) = local (16.75, 7.75); the cone at road (5, -3.1) = local (5, -1.35).
    assert_eq!(at(img, l, (16.75, 7.9)), rgb(st.pedestrian));
    assert_eq!(at(img, l, (5.0, -1.35)), rgb(st.static_object));
    assert_eq!(at(img, l, (-10.5, 3.5)), rgb(st.bicycle));
    // The car's area in pixels matches 4.5 × 2 m at 0.1 m/px, less its outline and heading tick.
    let n = count_in_view(img, l, st.vehicle);
    assert!((700..=900).contains(&n), "{n} vehicle pixels");
    for label in ["vehicle", "pedestrian", "bicycle", "static object"] {
        let e = plot.legend.iter().find(|e| e.label == label).unwrap_or_else(|| panic!("legend lacks {label}"));
        assert_eq!(e.swatch, Swatch::Box);
    }
}

#[test]
fn ego_is_centred_and_heads_up() {
    let opts = BevPlotOptions::default();
    let plot = render_scene_bev_plot(&scene(), &map(), &opts);
    let (img, l, st) = (&plot.image, &plot.layout, &opts.style);
    assert_eq!(l.pixel_of(Point2::new(0.0, 0.0)), Some((400, 400 + l.header_height)));
    // The footprint spans rear axle −1.127 … +4.049 m and ±1.1485 m: forward is up.
    assert_eq!(at(img, l, (1.0, 0.6)), rgb(st.ego));
    assert_eq!(at(img, l, (3.6, -0.8)), rgb(st.ego));
    assert_ne!(at(img, l, (-1.6, 0.6)), rgb(st.ego), "behind the rear bumper");
    assert_ne!(at(img, l, (1.0, 1.5)), rgb(st.ego), "beside the ego");
    let (x, y) = l.pixel_of(Point2::new(3.6, 0.0)).expect("in view");
    assert!(y < 400 + l.header_height && x == 400, "the front is above the rear axle");
    // Without trajectories over it, the footprint's pure-colour pixels are its area (5.176 × 2.297 m = 1189 px)
    // less the anti-aliased outline ring (about 2 × (52 + 23) px) and the heading tick (about 2 × 26 px).
    let bare = BevPlotOptions { ego_history: false, expert_future: false, ..BevPlotOptions::default() };
    let plot = render_scene_bev_plot(&scene(), &map(), &bare);
    let n = count_in_view(&plot.image, &plot.layout, st.ego);
    assert!((900..=1070).contains(&n), "{n} ego pixels for a 5.176 × 2.297 m footprint");
    assert!(!plot.legend.iter().any(|e| e.label == "expert future" || e.label == "ego history"));
}

#[test]
fn lights_draw_their_state_at_the_stop_line_end() {
    let opts = BevPlotOptions::default();
    let plot = render_scene_bev_plot(&scene(), &map(), &opts);
    let (img, l, st) = (&plot.image, &plot.layout, &opts.style);
    // Connector 100 (red) starts at road (20, −1.75) = local (20, 0); 101/102 (green) at local (20, 3.5).
    assert_eq!(at(img, l, (20.0, 0.8)), rgb(st.light_red));
    assert_eq!(at(img, l, (20.1, -0.6)), rgb(st.light_red));
    assert_eq!(at(img, l, (20.0, 4.3)), rgb(st.light_green));
    assert_ne!(at(img, l, (22.0, 0.8)), rgb(st.light_red), "the bar is short along the lane");
    let labels: Vec<&str> = plot.legend.iter().map(|e| e.label.as_str()).collect();
    assert!(labels.contains(&"red light") && labels.contains(&"green light"));
    assert!(!labels.contains(&"yellow light"), "no yellow light in this frame");

    // Turn the red light green: the red bar is gone.
    let mut s = scene();
    let cur = s.current_index();
    s.frames[cur].traffic_lights[0].state = drivestack_scene::LightState::Green;
    let img2 = render_scene_bev(&s, &map(), &opts);
    assert_eq!(at(&img2, l, (20.0, 0.8)), rgb(st.light_green));
}

#[test]
fn map_layers_show_their_colours() {
    let opts = BevPlotOptions::default();
    let plot = render_scene_bev_plot(&scene(), &map(), &opts);
    let (img, l, st) = (&plot.image, &plot.layout, &opts.style);
    // Road: ego lane away from lines.
    assert_eq!(at(img, l, (-3.0, 0.6)), rgb(st.drivable));
    // Intersection interior, walkway, carpark, background far off the road.
    assert_eq!(at(img, l, (30.0, -7.0)), rgb(st.intersection));
    assert_eq!(at(img, l, (-20.0, 13.9)), rgb(st.walkway));
    assert_eq!(at(img, l, (-25.0, -15.0)), rgb(st.carpark));
    assert_eq!(at(img, l, (-20.0, -30.0)), rgb(st.background));
    // Median at road y = 3.5 (local 5.25) is solid yellow; road edge at road −3.5 (local −1.75) is solid.
    for x in [-30.0, -21.3, -12.7, -5.0] {
        assert_eq!(at(img, l, (x, 5.25)), rgb(st.median), "median at x = {x}");
        assert_eq!(at(img, l, (x, -1.75)), rgb(st.road_edge), "road edge at x = {x}");
    }
    // The divider at road y = 7 (local 8.75) is dashed: white and not-white pixels along it.
    let along: Vec<[u8; 3]> = (0..200).map(|k| at(img, l, (-35.0 + 0.1 * k as f64, 8.75))).collect();
    let white = along.iter().filter(|p| **p == rgb(st.lane_divider)).count();
    assert!(white > 60 && white < 140, "{white} of 200 samples white: dashes with gaps");
    // Crosswalk at road x 15 … 18.5 across the road: stripes alternate along the walking direction (road y).
    let across: Vec<[u8; 3]> = (0..30).map(|k| at(img, l, (16.0, -1.0 + 0.1 * k as f64))).collect();
    assert!(across.contains(&rgb(st.crosswalk_stripe)) && across.contains(&rgb(st.drivable)), "{across:?}");
    // The stop line (road x 19.4 … 19.9) is drawn.
    assert_eq!(at(img, l, (19.5, 2.1)), rgb(st.stop_line), "between the two light bars");
    let labels: Vec<&str> = plot.legend.iter().map(|e| e.label.as_str()).collect();
    for label in [
        "walkway",
        "carpark",
        "drivable area",
        "intersection",
        "crosswalk",
        "stop line",
        "lane divider",
        "median",
        "road edge",
        "lane outline",
        "lane connector",
    ] {
        assert!(labels.contains(&label), "legend lacks {label}: {labels:?}");
    }
}

#[test]
fn history_future_and_extra_trajectories_are_drawn() {
    let mut opts = BevPlotOptions::default();
    let cand = Trajectory::new((1..=8).map(|i| Pose2::new(2.0 * i as f64, -0.25 * i as f64, 0.0)).collect(), 0.5);
    let colour = Color::rgb(10, 200, 200);
    opts.trajectories.push(("candidate 0.42".into(), cand, colour));
    let plot = render_scene_bev_plot(&scene(), &map(), &opts);
    let (img, l, st) = (&plot.image, &plot.layout, &opts.style);
    // History poses at local x = −6, −4, −2 (and 0): dots on the centre line behind the ego.
    assert_eq!(at(img, l, (-4.0, 0.0)), rgb(st.ego_history));
    assert_eq!(at(img, l, (-5.0, 0.0)), rgb(st.ego_history));
    // Expert future ends at local x = 16 (a dot there), beyond the ego box.
    assert_eq!(at(img, l, (16.0, 0.0)), rgb(st.expert_future));
    assert_eq!(at(img, l, (8.0, 0.0)), rgb(st.expert_future));
    // The candidate's last pose at (16, −2).
    assert_eq!(at(img, l, (16.0, -2.0)), rgb(colour));
    assert_eq!(at(img, l, (9.0, -1.125)), rgb(colour), "between poses on the line");
    let e = plot.legend.iter().find(|e| e.label == "candidate 0.42").expect("candidate in legend");
    assert_eq!((e.color, e.swatch), (colour, Swatch::Dots));
    // The legend panel shows the candidate's swatch colour.
    let in_panel = (l.view_width..l.width)
        .flat_map(|x| (l.header_height..l.height).map(move |y| (x, y)))
        .filter(|&(x, y)| img.get_pixel(x, y).0 == rgb(colour))
        .count();
    assert!(in_panel > 20, "{in_panel}");
}

#[test]
fn legend_and_header_hold_text() {
    let opts = BevPlotOptions::default();
    let plot = render_scene_bev_plot(&scene(), &map(), &opts);
    let (img, l, st) = (&plot.image, &plot.layout, &opts.style);
    let text_px = |x0: u32, x1: u32, y0: u32, y1: u32| {
        (x0..x1)
            .flat_map(|x| (y0..y1).map(move |y| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0 == rgb(st.text))
            .count()
    };
    let legend = text_px(l.view_width, l.width, l.header_height, l.height);
    // ~20 labels of ~10 characters at scale 2: thousands of text pixels.
    assert!(legend > 3000, "{legend} legend text pixels");
    let header = text_px(0, l.width, 0, l.header_height);
    assert!(header > 1500, "{header} header text pixels");
    // Every legend entry has a row: more entries, more text.
    assert!(plot.legend.len() >= 18, "{} entries", plot.legend.len());
    let lines = drivestack_raster::bev_plot::header_lines(&scene());
    assert_eq!(lines[0], "scene 0000000000000003  command: straight  speed: 4.0 m/s");
    assert_eq!(lines[1], "situations: red light, pedestrian crossing");
    // Without legend and header the image is the view alone.
    let bare = BevPlotOptions { legend: false, header: false, ..BevPlotOptions::default() };
    assert_eq!(render_scene_bev(&scene(), &map(), &bare).dimensions(), (800, 800));
}

#[test]
fn far_and_broken_objects_do_not_crash_or_show() {
    let mut s = scene();
    for f in &mut s.frames {
        f.agents = vec![
            agent("far", AgentKind::Pedestrian, 5000.0, 0.0, 0.0, 0.8, 0.8),
            agent("nan", AgentKind::Pedestrian, f64::NAN, 0.0, 0.0, 0.8, 0.8),
            agent("huge", AgentKind::Pedestrian, -3000.0, 2e6, 0.0, 1e-3, 1e-3),
        ];
        f.traffic_lights.push(drivestack_scene::TrafficLightStatus {
            lane_connector_id: 999_999,
            state: drivestack_scene::LightState::Yellow,
        });
    }
    let mut opts = BevPlotOptions::default();
    let wild = Trajectory::new(vec![Pose2::new(1e7, -1e7, 0.0), Pose2::new(f64::NAN, 1.0, 0.0)], 0.5);
    opts.trajectories.push(("wild".into(), wild, Color::rgb(1, 2, 3)));
    let plot = render_scene_bev_plot(&s, &map(), &opts);
    assert_eq!(plot.image.dimensions(), (plot.layout.width, plot.layout.height));
    assert_eq!(count_in_view(&plot.image, &plot.layout, opts.style.pedestrian), 0);
    assert!(!plot.legend.iter().any(|e| e.label == "pedestrian"), "culled agents are not in the legend");
    assert!(!plot.legend.iter().any(|e| e.label == "yellow light"), "unknown connector is skipped");

    // A scene without frames still renders the map and a header.
    let empty = Scene { frames: vec![], ..scene() };
    let img = render_scene_bev(&empty, &map(), &BevPlotOptions::default());
    assert_eq!(img.dimensions(), (plot.layout.width, plot.layout.height));
    // Tiny and odd options.
    let tiny = BevPlotOptions { metres_per_pixel: 0.0, text_scale: 0, legend_width_px: 3, ..BevPlotOptions::default() };
    let img = render_scene_bev(&scene(), &map(), &tiny);
    assert_eq!(img.width(), 803);
}

/// Timing and a picture to look at: `DRIVESTACK_BEV_PNG=out.png cargo test --release -p drivestack-raster --test
/// bev_plot -- --ignored --nocapture`.
#[test]
#[ignore]
fn render_timing_and_picture() {
    let (s, m) = (scene(), map());
    let mut opts = BevPlotOptions::default();
    let cand = Trajectory::new((1..=8).map(|i| Pose2::new(2.0 * i as f64, -0.25 * i as f64, 0.0)).collect(), 0.5);
    opts.trajectories.push(("candidate 0.42".into(), cand, drivestack_raster::score_color(0.42)));
    let img = render_scene_bev(&s, &m, &opts);
    let runs = 20;
    let t = std::time::Instant::now();
    for _ in 0..runs {
        std::hint::black_box(render_scene_bev(&s, &m, &opts));
    }
    println!("render_scene_bev (small scene): {:.2} ms per render", t.elapsed().as_secs_f64() * 1e3 / runs as f64);
    let (cs, cm) = support::city(4);
    let city_img = render_scene_bev(&cs, &cm, &opts);
    let t = std::time::Instant::now();
    for _ in 0..runs {
        std::hint::black_box(render_scene_bev(&cs, &cm, &opts));
    }
    println!(
        "render_scene_bev (city: {} lanes, {} boundaries, {} connectors, 80 agents): {:.2} ms per render",
        cm.layers.lanes.len(),
        cm.layers.boundaries.len(),
        cm.layers.lane_connectors.len(),
        t.elapsed().as_secs_f64() * 1e3 / runs as f64
    );
    if let Ok(path) = std::env::var("DRIVESTACK_BEV_PNG") {
        drivestack_raster::save_png(format!("{path}.city.png"), &city_img).expect("save city");
    }
    if let Ok(path) = std::env::var("DRIVESTACK_BEV_PNG") {
        drivestack_raster::save_png(&path, &img).expect("save");
        // A 3× crop around the ego and the stop line, to judge edges and text.
        let crop = image::imageops::crop_imm(&img, 250, 230, 250, 300).to_image();
        let zoom = image::imageops::resize(&crop, 750, 900, image::imageops::FilterType::Nearest);
        drivestack_raster::save_png(format!("{path}.crop.png"), &zoom).expect("save crop");
    }
}

#[test]
fn velocity_arrows_point_where_agents_go() {
    let mut s = scene();
    let cur = s.current_index();
    // The car (road (12, 1.75), local (12, 3.5)) drives 5 m/s along the road: its arrow ends 5 m ahead.
    let v = drivestack_scene::Point2::from_angle(support::WORLD.heading) * 5.0;
    s.frames[cur].agents[0].velocity = v;
    let opts = BevPlotOptions { velocity_arrows: true, ..BevPlotOptions::default() };
    let plot = render_scene_bev_plot(&s, &map(), &opts);
    let (img, l, st) = (&plot.image, &plot.layout, &opts.style);
    assert_eq!(at(img, l, (15.5, 3.5)), rgb(st.box_outline), "shaft beyond the box front (14.25)");
    assert_eq!(at(img, l, (16.7, 3.5)), rgb(st.box_outline), "head near the tip at 17");
    assert_ne!(at(img, l, (17.5, 3.5)), rgb(st.box_outline), "nothing past the tip");
    assert!(plot.legend.iter().any(|e| e.label == "velocity (1 s)"));
    let off = render_scene_bev_plot(&s, &map(), &BevPlotOptions::default());
    assert_ne!(at(&off.image, l, (15.5, 3.5)), rgb(st.box_outline), "off by default");
}
