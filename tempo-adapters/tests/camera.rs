//! Offscreen rendering of TempoBench (feature `renderer`, headless EGL).
#![cfg(feature = "renderer")]

use tempo_adapters::suite::camera::{Camera, RenderedEnv, SIZE};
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

#[test]
fn a_rendered_env_shows_the_camera_frame_of_every_step_and_stays_send() {
    fn send<T: Send>(_: &T) {}
    let mut bare = BenchEnv::new("push", Setting::randomized()).unwrap();
    let mut cam = Camera::new(&bare).unwrap();
    let mut rendered = RenderedEnv::new(BenchEnv::new("push", Setting::randomized()).unwrap()).unwrap();
    send(&rendered);
    for seed in [3, 4] {
        bare.reset(seed).unwrap();
        rendered.reset(seed).unwrap();
        for step in 0..5 {
            let (want, got) = (cam.capture(&mut bare).unwrap(), rendered.observation());
            assert_eq!(got.image.as_ref(), Some(&want), "seed {seed}, step {step}");
            assert_eq!(got.state, bare.observation().state);
            assert_eq!(got.step, step);
            let a = bare.expert_action();
            assert_eq!(bare.step(&a).unwrap(), rendered.step(&a).unwrap());
        }
    }
}
