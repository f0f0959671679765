//! Offscreen rendering of TempoBench (feature `renderer`, headless EGL).
#![cfg(feature = "renderer")]

use tempo_adapters::suite::camera::{Camera, SIZE};
use tempo_adapters::suite::{BenchEnv, Setting};
use tempo_core::Environment;

#[test]
fn renders_a_64x64_rgb_frame_that_changes_with_the_scene() {
    let mut env = BenchEnv::new("pick_place", Setting::clean()).unwrap();
    let mut cam = Camera::new(&env).unwrap();
    env.reset(0).unwrap();
    let a = cam.capture(&mut env).unwrap();
    assert_eq!((a.width, a.height, a.channels, a.data.len()), (SIZE, SIZE, 3, SIZE * SIZE * 3));
    let distinct: std::collections::BTreeSet<_> = a.data.chunks(3).collect();
    assert!(distinct.len() > 10, "a real picture has many colours, got {}", distinct.len());
    assert_eq!(cam.capture(&mut env).unwrap(), a, "same state, same picture");
    for _ in 0..10 {
        let act = env.expert_action();
        env.step(&act).unwrap();
    }
    assert_ne!(cam.capture(&mut env).unwrap(), a, "the arm moved");
}

#[test]
fn randomized_setting_jitters_camera_and_colours() {
    let mut clean = BenchEnv::new("stack", Setting::clean()).unwrap();
    let mut rand = BenchEnv::new("stack", Setting::randomized()).unwrap();
    let mut cam_c = Camera::new(&clean).unwrap();
    let mut cam_r = Camera::new(&rand).unwrap();
    clean.reset(4).unwrap();
    rand.reset(4).unwrap();
    let (c, r) = (cam_c.capture(&mut clean).unwrap(), cam_r.capture(&mut rand).unwrap());
    assert_ne!(c, r);
}
