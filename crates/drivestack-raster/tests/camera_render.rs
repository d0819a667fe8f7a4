//! Teacher and photo camera renders of the dense synthetic scene and of the hand-built test world.

use drivestack_raster::synthetic::dense_scene;
use drivestack_raster::{render_camera, render_cameras, save_png, CameraStyle, TeacherStyle};
use drivestack_scene::CameraName;

#[test]
#[ignore = "writes pictures and prints timings; run with --release --ignored --nocapture"]
fn pictures_and_timing() {
    let (scene, map) = dense_scene();
    let dir = std::env::var("DRIVESTACK_RENDER_DIR").unwrap_or_else(|_| "/tmp".into());
    let cams: Vec<_> =
        [CameraName::F0, CameraName::L0, CameraName::R0].iter().map(|&n| scene.camera(n).unwrap().clone()).collect();
    for (name, style) in [("teacher", CameraStyle::teacher()), ("photo", CameraStyle::photo())] {
        let t = std::time::Instant::now();
        let imgs = render_cameras(&scene, &map, &cams, &style, (1920, 1120), 3);
        println!("{name}: {:?}", t.elapsed());
        for (img, c) in imgs.iter().zip(&cams) {
            save_png(format!("{dir}/dense_{name}_{}.png", c.name), img).unwrap();
        }
    }
    let img = render_camera(
        &scene,
        &map,
        &cams[0],
        &CameraStyle::Teacher(TeacherStyle { antialias: true, ..Default::default() }),
        (960, 560),
        0,
    );
    save_png(format!("{dir}/dense_teacher_aa.png"), &img).unwrap();
    // The side-by-side pictures of the README: teacher and photo of the same scenes.
    let hand = test_scene();
    let hand_map = support::map();
    let mut cells = Vec::new();
    for (sc, mp, seed) in [(&scene, &map, 3u64), (&hand, &hand_map, 5)] {
        let f0 = sc.camera(CameraName::F0).unwrap();
        cells.push(render_camera(sc, mp, f0, &CameraStyle::teacher(), (480, 280), 0));
        cells.push(render_camera(sc, mp, f0, &CameraStyle::photo(), (480, 280), seed));
    }
    save_png(format!("{dir}/teacher_vs_photo.png"), &drivestack_raster::grid(&cells, 2, 4)).unwrap();
}

mod support;

use drivestack_raster::bev_raster::{BevRaster, BevRasterConfig};
use drivestack_raster::photo::TimeOfDay;
use drivestack_raster::render3d::CameraView;
use drivestack_raster::{attention_overlay, draw_trajectory_on_camera, Color, PhotoStyle, Weather};
use drivestack_scene::{navsim_rig, AgentKind, Camera, Point2, Scene};
use image::RgbImage;

fn cam(name: CameraName) -> Camera {
    navsim_rig().into_iter().find(|c| c.name == name).unwrap()
}

fn test_scene() -> Scene {
    let mut s = support::scene();
    s.cameras = navsim_rig();
    s
}

const SIZE: (u32, u32) = (480, 280);

fn pixel_at(img: &RgbImage, view: &CameraView, p: [f64; 3]) -> ([u8; 3], f64) {
    let (u, v, d) = view.project(p).expect("in front of the camera");
    (img.get_pixel(u as u32, v as u32).0, view.to_camera(p)[2].max(d.min(d)))
}

fn faded(c: [u8; 3], d: f64) -> [u8; 3] {
    let a = (120.0 - d) / 120.0;
    c.map(|v| (v as f64 * a).round() as u8)
}

#[test]
fn teacher_follows_raps_rules() {
    let (scene, map) = (test_scene(), support::map());
    let style = TeacherStyle::default();
    let f0 = cam(CameraName::F0);
    let img = render_camera(&scene, &map, &f0, &CameraStyle::Teacher(style.clone()), SIZE, 0);
    let view = CameraView::new(&f0, SIZE.0, SIZE.1, style.virtual_offset_m);
    assert_eq!(img.get_pixel(5, 5).0, [0, 0, 0], "black background");
    // The red light of the ego lane's connector: a red cube 8 m along it (road x 28 → ego x 28) at z = 5 m.
    let (c, d) = pixel_at(&img, &view, [28.0, 0.0, 5.0]);
    assert_eq!(c, faded([255, 0, 0], d + 0.0).map(|v| v), "red light {c:?} at depth {d}");
    // The green one of the left lane's straight connector.
    let (c, _) = pixel_at(&img, &view, [28.0, 3.5, 5.0]);
    assert!(c[1] > 150 && c[0] == 0 && c[2] == 0, "green light {c:?}");
    // The car ahead in the left lane shows its back face in RAP's back colour, faded at the face's depth.
    let back = [12.0 - 2.25, 3.5, 0.75];
    let (c, _) = pixel_at(&img, &view, back);
    assert_eq!(c, faded([76, 201, 240], view.to_camera(back)[2]), "back face");
    // Traffic cones are not drawn: removing the cone changes nothing.
    let mut no_cone = scene.clone();
    for f in &mut no_cone.frames {
        f.agents.retain(|a| a.kind != AgentKind::TrafficCone);
    }
    assert_eq!(render_camera(&no_cone, &map, &f0, &CameraStyle::Teacher(style.clone()), SIZE, 0), img);
    // ... but removing the car does.
    let mut no_car = scene.clone();
    for f in &mut no_car.frames {
        f.agents.retain(|a| a.kind != AgentKind::Vehicle);
    }
    assert_ne!(render_camera(&no_car, &map, &f0, &CameraStyle::Teacher(style.clone()), SIZE, 0), img);
    // The virtual camera offset is configurable: without it the light cube sits elsewhere in the image.
    let real = TeacherStyle { virtual_offset_m: [0.0; 3], ..style.clone() };
    let img_real = render_camera(&scene, &map, &f0, &CameraStyle::Teacher(real), SIZE, 0);
    let (u0, v0, _) = view.project([28.0, 0.0, 5.0]).unwrap();
    let (u1, v1, _) = CameraView::new(&f0, SIZE.0, SIZE.1, [0.0; 3]).project([28.0, 0.0, 5.0]).unwrap();
    assert!((v1 - v0).abs() > 3.0 || (u1 - u0).abs() > 3.0);
    assert_eq!(img_real.get_pixel(u1 as u32, v1 as u32).0[1..], [0, 0]);
    assert!(img_real.get_pixel(u1 as u32, v1 as u32).0[0] > 150);
    // Road boundaries (road edges) are dark red at RAP's width.
    assert!(img.pixels().any(|p| p.0[0] > 100 && p.0[1] < 45 && p.0[2] < 45 && p.0[0] != 0 && p.0[1] != 0));
}

#[test]
fn photo_carries_the_same_scene_in_another_domain() {
    let (scene, map) = (test_scene(), support::map());
    let f0 = cam(CameraName::F0);
    let teacher = render_camera(&scene, &map, &f0, &CameraStyle::teacher(), SIZE, 0);
    let photo = render_camera(&scene, &map, &f0, &CameraStyle::photo(), SIZE, 7);
    assert_eq!(photo, render_camera(&scene, &map, &f0, &CameraStyle::photo(), SIZE, 7), "same seed, same bytes");
    assert_ne!(photo, render_camera(&scene, &map, &f0, &CameraStyle::photo(), SIZE, 8), "another seed, another look");
    // Noon, clear: blue sky at the top, grey road under the ego, and the car differs from the road around it.
    let mut w = (0..).map(Weather::sample).find(|w| w.time_of_day == TimeOfDay::Noon).unwrap();
    w.fog_density = 0.0;
    w.glare = 0.0;
    w.exposure = 1.0;
    let style = CameraStyle::Photo(PhotoStyle { weather: Some(w), ..PhotoStyle::default() });
    let img = render_camera(&scene, &map, &f0, &style, SIZE, 1);
    // A daylight photo is far from the teacher render of the same scene.
    let diff: f64 = teacher.as_raw().iter().zip(img.as_raw()).map(|(a, b)| (*a as f64 - *b as f64).abs()).sum::<f64>()
        / teacher.as_raw().len() as f64;
    assert!(diff > 40.0, "photo too close to the teacher: {diff}");
    let sky = img.get_pixel(240, 3).0;
    assert!(sky[2] > sky[0] + 40, "sky {sky:?}");
    let view = CameraView::new(&f0, SIZE.0, SIZE.1, [0.0; 3]);
    let (road, _) = pixel_at(&img, &view, [9.0, 0.0, 0.0]);
    assert!(road.iter().all(|&v| (35..=120).contains(&v)) && road[0].abs_diff(road[2]) < 25, "asphalt {road:?}");
    // The red lamp of the ego lane's signal is lit: a saturated red pixel near its head.
    let (u, v, _) = view.project([27.8, 0.0, 5.32]).unwrap();
    let lit = (-2i32..=2).flat_map(|dy| (-2i32..=2).map(move |dx| (dx, dy))).any(|(dx, dy)| {
        let p = img.get_pixel((u as i32 + dx) as u32, (v as i32 + dy) as u32).0;
        p[0] > 180 && p[1] < 110 && p[2] < 110
    });
    assert!(lit, "no lit red lamp near ({u}, {v})");
    // Seeds give varied looks.
    let kinds: std::collections::BTreeSet<String> =
        (0..60).map(|s| format!("{:?}", Weather::sample(s).time_of_day)).collect();
    assert!(kinds.len() >= 4, "{kinds:?}");
}

#[test]
fn bev_raster_channels_hold_the_scene() {
    let (scene, map) = (test_scene(), support::map());
    let r = BevRaster::render(&scene, &map, &BevRasterConfig::default());
    assert_eq!((r.drivable_area.width, r.drivable_area.height), (256, 256));
    let at = |p: &drivestack_raster::bev_raster::Plane, x: f64, y: f64| {
        let q = r.config.pixel_of(Point2::new(x, y));
        p.get(q.x as u32, q.y as u32)
    };
    assert_eq!(at(&r.drivable_area, 0.0, 0.0), 1, "the ego stands on the road");
    assert_eq!(at(&r.drivable_area, 0.0, -12.0), 0, "beside the road");
    assert_eq!(at(&r.vehicles, 12.0, 3.5), 1);
    assert_eq!(at(&r.vehicles, 12.0, -3.5), 0);
    assert_eq!(at(&r.pedestrians, 16.75, 7.75), 1);
    assert_eq!(at(&r.red_lights, 30.0, 0.0), 1, "connector 100 is red");
    assert_eq!(at(&r.red_lights, 30.0, 3.5), 0, "connector 101 is green");
    assert_eq!(at(&r.lanes, 0.0, 0.0), 1, "the ego lane's centre line");
    assert!(r.crosswalks.count() > 0 && r.boundaries.count() > 0);
    assert_eq!(r.to_chw().len(), 7 * 256 * 256);
    let coarse = BevRaster::render(&scene, &map, &BevRasterConfig { half_range_m: 16.0, metres_per_pixel: 0.5 });
    assert_eq!(coarse.vehicles.width, 64);
    assert_eq!(coarse.vehicles.get(((16.0 - 3.5) / 0.5) as u32, ((16.0 - 12.0) / 0.5) as u32), 1);
}

#[test]
fn trajectories_and_attention_over_camera_images() {
    let scene = test_scene();
    let traj = scene.future_trajectory();
    let mut img = RgbImage::new(SIZE.0, SIZE.1);
    let n = draw_trajectory_on_camera(&mut img, &cam(CameraName::F0), &traj, Color::rgb(0, 255, 0), 3.0);
    assert!(n >= 6, "{n} poses visible");
    let view = CameraView::new(&cam(CameraName::F0), SIZE.0, SIZE.1, [0.0; 3]);
    let last = traj.poses.last().unwrap();
    let (u, v, _) = view.project([last.x, last.y, 0.0]).unwrap();
    assert_eq!(img.get_pixel(u as u32, v as u32).0, [0, 255, 0]);
    let horizon = view.project([1.0e5, 0.0, 0.0]).unwrap().1;
    assert!(img.enumerate_pixels().filter(|(_, _, p)| p.0[1] > 0).all(|(_, y, _)| y as f64 + 1.0 >= horizon));
    let mut back = RgbImage::new(SIZE.0, SIZE.1);
    assert_eq!(draw_trajectory_on_camera(&mut back, &cam(CameraName::B0), &traj, Color::WHITE, 3.0), 0);
    assert!(back.pixels().all(|p| p.0 == [0, 0, 0]), "a forward trajectory is invisible from the back camera");

    let base = RgbImage::from_pixel(120, 90, image::Rgb([128, 128, 128]));
    assert!(attention_overlay(&base, &[0.0; 11], 4, 3, 0.6).is_err());
    let mut w = vec![0.0f32; 12];
    w[0] = 5.0;
    let heat = attention_overlay(&base, &w, 4, 3, 0.6).unwrap();
    let (hot, cold) = (heat.get_pixel(5, 5).0, heat.get_pixel(115, 85).0);
    assert!(hot[0] > 150 && hot[2] < 100, "hot {hot:?}");
    assert!(cold[2] > cold[0], "cold {cold:?}");
}

/// Golden images: small renders compared with a tolerance (mean absolute difference ≤ 3 levels and at most 2 %
/// of the values off by more than 40). `DRIVESTACK_UPDATE_GOLDEN=1` rewrites them.
#[test]
fn golden_images() {
    let (scene, map) = (test_scene(), support::map());
    let f0 = cam(CameraName::F0);
    let teacher = render_camera(&scene, &map, &f0, &CameraStyle::teacher(), (192, 112), 0);
    // Without sensor noise, so that the checked-in file stays small.
    let quiet = Weather { noise_sigma: 0.0, ..Weather::sample(2) };
    let photo_style = CameraStyle::Photo(PhotoStyle { weather: Some(quiet), ..PhotoStyle::default() });
    let photo = render_camera(&scene, &map, &f0, &photo_style, (128, 75), 2);
    let bev =
        BevRaster::render(&scene, &map, &BevRasterConfig { half_range_m: 24.0, metres_per_pixel: 0.5 }).to_image();
    let (dense, dense_map) = dense_scene();
    let dense_teacher = render_camera(&dense, &dense_map, &f0, &CameraStyle::teacher(), (192, 112), 0);
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden");
    let update = std::env::var_os("DRIVESTACK_UPDATE_GOLDEN").is_some();
    for (name, img) in
        [("teacher_f0", &teacher), ("photo_f0", &photo), ("bev_raster", &bev), ("dense_teacher_f0", &dense_teacher)]
    {
        let path = dir.join(format!("{name}.png"));
        if update {
            std::fs::create_dir_all(&dir).unwrap();
            save_png(&path, img).unwrap();
            continue;
        }
        let want = image::open(&path)
            .unwrap_or_else(|e| panic!("{}: {e} (DRIVESTACK_UPDATE_GOLDEN=1 writes it)", path.display()))
            .to_rgb8();
        assert_eq!(want.dimensions(), img.dimensions(), "{name}");
        let diffs: Vec<u8> = want.as_raw().iter().zip(img.as_raw()).map(|(a, b)| a.abs_diff(*b)).collect();
        let mean = diffs.iter().map(|&d| d as f64).sum::<f64>() / diffs.len() as f64;
        let big = diffs.iter().filter(|&&d| d > 40).count() as f64 / diffs.len() as f64;
        assert!(mean <= 3.0 && big <= 0.02, "{name}: mean diff {mean:.2}, {:.2} % values off by > 40", big * 100.0);
    }
}
