//! A model that reads camera images, evaluated on TempoBench: `tempo eval` renders each frame
//! (feature `renderer`, headless EGL) and the adapter feeds it to the model's CNN.
#![cfg(feature = "renderer")]

mod common;

use common::{ok, scratch_dir, tempo};

#[test]
fn the_image_model_runs_closed_loop_on_rendered_frames() {
    let tmp = scratch_dir("eval-images", "run");
    let dir = tmp.path();
    let run = |out: &std::path::Path| {
        ok(&tempo(&[
            "eval",
            "--backbone",
            "zoo/fastwam-img",
            "--runtime",
            "ort",
            "--scheme",
            "fixed:24",
            "--task",
            "press_button",
            "--setting",
            "randomized",
            "--episodes",
            "2",
            "--threads",
            "1",
            "--out",
            out.to_str().unwrap(),
        ]))
    };
    run(&dir.join("a"));
    run(&dir.join("b"));
    // Each episode without its timings.
    let (a, b) = (common::episodes(&dir.join("a")), common::episodes(&dir.join("b")));
    assert_eq!(a.len(), 2, "{a:?}");
    assert!(a.iter().all(|e| e["model"] == "fastwam-img" && e["calls"].as_u64().unwrap() >= 1), "{a:?}");
    // The same seeds give the same episodes: rendering and the CNN are deterministic.
    assert_eq!(a, b);
}
