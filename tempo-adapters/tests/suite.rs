//! TempoBench: determinism, success predicates, stage labels, T_bar and bad input.
#![cfg(feature = "mujoco")]

use tempo_adapters::suite::{
    self, ACTION_DIM, BenchEnv, DEMO_SEEDS, Perturbation, Setting, expert_episode, expert_episode_with,
};
use tempo_core::{Environment, Error};

#[test]
fn same_task_setting_and_seed_give_bit_identical_trajectories() {
    for def in suite::all() {
        for setting in [Setting::clean(), Setting::randomized()] {
            let mut a = BenchEnv::new(def.id, setting.clone()).unwrap();
            let mut b = BenchEnv::new(def.id, setting.clone()).unwrap();
            let ea = expert_episode(&mut a, 7, true).unwrap();
            let eb = expert_episode(&mut b, 7, true).unwrap();
            assert_eq!(ea, eb, "{} / {}", def.id, setting.name);
            assert_eq!(
                a.physics_state(),
                b.physics_state(),
                "{} / {}: final physics state",
                def.id,
                setting.name
            );
            // The same env replays the episode after other episodes ran.
            expert_episode(&mut a, 8, false).unwrap();
            assert_eq!(expert_episode(&mut a, 7, true).unwrap(), ea, "{} / {}: replay", def.id, setting.name);
        }
    }
}

#[test]
fn a_perturbed_episode_records_the_expert_corrections_of_the_states_it_reached() {
    let mut env = BenchEnv::new("push", Setting::clean()).unwrap();
    let plain = expert_episode(&mut env, 5, true).unwrap();
    let same = expert_episode_with(&mut env, 5, true, Perturbation::default(), |_| Ok(())).unwrap();
    assert_eq!(plain, same, "no perturbation is the plain expert");
    let sigma = Perturbation { sigma: 0.3, burst: 0 };
    let dart = expert_episode_with(&mut env, 5, true, sigma, |_| Ok(())).unwrap();
    assert_eq!(dart, expert_episode_with(&mut env, 5, true, sigma, |_| Ok(())).unwrap(), "seeded");
    assert_eq!(dart.states[..suite::STATE_DIM], plain.states[..suite::STATE_DIM], "same start");
    assert_ne!(dart.states, plain.states, "the noise moved the trajectory");
    // A fresh environment replays the perturbed episode frame by frame (the expert keeps a phase
    // of its own, so it is not asked twice per frame here).
    let mut frame = 0;
    let mut check = BenchEnv::new("push", Setting::clean()).unwrap();
    expert_episode_with(&mut check, 5, false, sigma, |env| {
        let s = &dart.states[frame * suite::STATE_DIM..(frame + 1) * suite::STATE_DIM];
        assert_eq!(env.observation().state, s, "frame {frame}");
        frame += 1;
        Ok(())
    })
    .unwrap();
    assert_eq!(frame, dart.steps);

    // A recovery demonstration: a burst of 6 noisy steps, then the clean expert, recorded from
    // there on; the perturbed steps before it are not in the recording.
    let burst = Perturbation { sigma: 0.3, burst: 6 };
    let rec = expert_episode_with(&mut env, 5, true, burst, |_| Ok(())).unwrap();
    assert!(rec.start >= 6 && rec.success, "{}", rec.start);
    assert_eq!(rec.states.len(), (rec.steps - rec.start) * suite::STATE_DIM);
    assert_eq!(rec.stages.len(), rec.steps - rec.start);
    let mut calls = 0;
    expert_episode_with(&mut env, 5, false, burst, |_| {
        calls += 1;
        Ok(())
    })
    .unwrap();
    assert_eq!(calls, rec.steps - rec.start, "before_step runs for recorded steps only");
}

#[test]
fn experts_succeed_and_doing_nothing_fails() {
    for def in suite::all() {
        for setting in [Setting::clean(), Setting::randomized()] {
            let mut env = BenchEnv::new(def.id, setting.clone()).unwrap();
            let ok = (0..5).filter(|&s| expert_episode(&mut env, s, false).unwrap().success).count();
            assert!(ok >= 4, "{} / {}: expert solved {ok} of 5", def.id, setting.name);
            env.reset(3).unwrap();
            let mut solved = false;
            for _ in 0..def.max_steps {
                let o = env.step(&[0.0, 0.0, 0.0, 0.0, 1.0]).unwrap();
                solved |= o.success;
                if o.done {
                    break;
                }
            }
            assert!(!solved, "{} / {}: holding still solved the task", def.id, setting.name);
        }
    }
}

#[test]
fn expert_episodes_pass_through_easy_and_hard_stages() {
    for def in suite::all() {
        let mut env = BenchEnv::new(def.id, Setting::clean()).unwrap();
        let ep = expert_episode(&mut env, 0, true).unwrap();
        assert!(ep.success, "{}", def.id);
        assert_eq!(ep.stages.len(), ep.steps);
        assert_eq!(ep.states.len(), ep.steps * suite::STATE_DIM);
        assert_eq!(ep.actions.len(), ep.steps * ACTION_DIM);
        let hard = ["align", "push", "press", "grasp", "pull", "place", "insert"];
        let easy = ["transport", "carry"];
        assert!(
            ep.stages.iter().any(|s| hard.contains(&s.as_str())),
            "{}: no hard stage in {:?}",
            def.id,
            ep.stages
        );
        assert!(
            ep.stages.iter().any(|s| easy.contains(&s.as_str())),
            "{}: no easy stage in {:?}",
            def.id,
            ep.stages
        );
        assert_eq!(ep.stages[0], "transport", "{}: episodes start in free space", def.id);
    }
}

#[test]
fn stored_t_bar_matches_the_experts() {
    for def in suite::all() {
        let mut env = BenchEnv::new(def.id, Setting::clean()).unwrap();
        assert_eq!(env.spec().task.t_bar, def.t_bar);
        let lengths: Vec<f32> = (DEMO_SEEDS.start..DEMO_SEEDS.start + 20)
            .map(|s| expert_episode(&mut env, s, false).unwrap())
            .filter(|e| e.success)
            .map(|e| e.steps as f32)
            .collect();
        let mean = lengths.iter().sum::<f32>() / lengths.len() as f32;
        assert!(
            (mean - def.t_bar).abs() <= 0.1 * def.t_bar,
            "{}: 20 demos average {mean}, stored {}",
            def.id,
            def.t_bar
        );
    }
}

#[test]
fn short_tasks_first_then_the_long_ones() {
    let kinds: Vec<bool> = suite::all().iter().map(|d| d.long).collect();
    assert_eq!(kinds, [false, false, false, false, true, true, true, true, true, true, true]);
}

/// The long-horizon tasks: a policy replanning every 24 steps calls its model at least 10 times.
const LONG_HORIZON: [&str; 3] = ["three_in_bin", "sort_three", "drawer_stow"];

#[test]
fn long_horizon_tasks_take_ten_chunks_of_24_steps_with_headroom() {
    for id in LONG_HORIZON {
        let def = suite::find(id).unwrap();
        assert!(def.long && def.t_bar >= 240.0, "{id}: T_bar {}", def.t_bar);
        let headroom = def.max_steps as f32 / def.t_bar;
        assert!((1.6..=1.8).contains(&headroom), "{id}: max_steps {} for T_bar {}", def.max_steps, def.t_bar);
    }
}

#[test]
fn three_object_tasks_fill_the_object_slots_by_progress() {
    // State layout: 5 arm values, slot A at 5..9, slot B at 9..13, goal at 13..16.
    let d = suite::STATE_DIM;
    for id in ["three_in_bin", "sort_three"] {
        let mut env = BenchEnv::new(id, Setting::clean()).unwrap();
        let ep = expert_episode(&mut env, 0, true).unwrap();
        assert!(ep.success, "{id}");
        let frames: Vec<&[f32]> = ep.states.chunks(d).collect();
        let (first, last) = (frames[0], frames[frames.len() - 1]);
        assert!(first[9..13].iter().any(|&v| v != 0.0), "{id}: slot B holds the second cube at first");
        assert!(last[9..13].iter().all(|&v| v == 0.0), "{id}: one cube left, slot B is empty: {last:?}");
        // Slot A moves on to the next cube twice, each time jumping to a cube lying on the table.
        let jumps = frames.windows(2).filter(|w| (w[1][5] - w[0][5]).abs() > 0.05).count();
        assert_eq!(jumps, 2, "{id}: slot A changed cubes {jumps} times");
        // The goal follows slot A's cube: it changes when slot A does (three distinct goals).
        let mut goals: Vec<[f32; 3]> = Vec::new();
        for f in &frames {
            let g = [f[13], f[14], f[15]];
            if goals.last() != Some(&g) {
                goals.push(g);
            }
        }
        assert_eq!(goals.len(), 3, "{id}: goals {goals:?}");
    }
    let mut env = BenchEnv::new("drawer_stow", Setting::clean()).unwrap();
    let ep = expert_episode(&mut env, 0, true).unwrap();
    assert!(ep.success);
    // Slot B: the handle, with the drawer's opening in its yaw value: shut, open, shut again.
    let opening: Vec<f32> = ep.states.chunks(d).map(|f| f[12]).collect();
    let max = opening.iter().cloned().fold(0.0, f32::max);
    assert!(opening[0] < 0.005 && max > 0.14 && *opening.last().unwrap() < 0.03, "{opening:?}");
    // Slot A is empty once both cubes are in the drawer.
    let last = &ep.states[(ep.steps - 1) * d..];
    assert!(last[5..9].iter().all(|&v| v == 0.0), "{last:?}");
    let stages: std::collections::BTreeSet<&str> = ep.stages.iter().map(|s| s.as_str()).collect();
    for s in ["transport", "grasp", "pull", "carry", "place", "push"] {
        assert!(stages.contains(s), "drawer_stow: no `{s}` in {stages:?}");
    }
}

#[test]
fn unknown_task_or_setting_lists_the_valid_names() {
    let err = BenchEnv::new("juggle", Setting::clean()).err().unwrap().to_string();
    assert!(
        err.contains("`juggle` is unknown") && err.contains("pick_place") && err.contains("two_in_bin"),
        "{err}"
    );
    let err = Setting::named("foggy").unwrap_err().to_string();
    assert!(err.contains("clean, randomized"), "{err}");
}

#[test]
fn bad_actions_are_typed_errors_that_end_the_episode() {
    let mut env = BenchEnv::new("pick_place", Setting::clean()).unwrap();
    env.reset(0).unwrap();
    let err = env.step(&[0.0; 4]).unwrap_err();
    assert!(matches!(err, Error::Shape { expected: 5, got: 4, .. }), "{err}");
    assert!(err.to_string().contains("ended as a failure"));
    assert!(env.step(&[0.0; 5]).is_err(), "the episode is over");
    env.reset(0).unwrap();
    let err = env.step(&[0.0, f32::NAN, 0.0, 0.0, 0.0]).unwrap_err();
    assert!(matches!(err, Error::NonFinite { index: 1, .. }), "{err}");
    assert!(env.step(&[0.0; 5]).is_err(), "the episode is over");
    env.reset(0).unwrap();
    assert!(env.step(&[0.0; 5]).is_ok(), "reset starts afresh");
}

#[test]
fn randomized_setting_changes_physics_and_clean_shares_the_model() {
    let mut clean = BenchEnv::new("stack", Setting::clean()).unwrap();
    let mut rand = BenchEnv::new("stack", Setting::randomized()).unwrap();
    clean.reset(1).unwrap();
    rand.reset(1).unwrap();
    assert_ne!(clean.observation().state, rand.observation().state);
    // Different seeds give different initial states.
    let s1 = rand.observation().state.clone();
    rand.reset(2).unwrap();
    assert_ne!(s1, rand.observation().state);
}

#[test]
fn resting_objects_sleep_until_touched_and_a_restore_is_the_same_whatever_slept() {
    let mut env = BenchEnv::new("stack", Setting::clean()).unwrap();
    env.reset(3).unwrap();
    // The arm holds still above the table: both cubes come to rest and fall asleep within a few
    // control steps, their contacts gone.
    let still = [0.0, 0.0, 0.0, 0.0, 1.0];
    env.step(&still).unwrap();
    assert!(env.take_step_stats().ncon >= 2, "both cubes touch the table at first");
    for _ in 0..6 {
        env.step(&still).unwrap();
    }
    assert_eq!(env.take_step_stats().ncon, 0, "the resting cubes sleep");
    // The expert then grasps, lifts and stacks the red cube: the fingers wake it.
    let ep = expert_episode(&mut env, 3, true).unwrap();
    assert!(ep.success, "the expert stacks with sleeping cubes");
    // Restoring a snapshot gives the same continuation whatever the environment did before.
    env.reset(4).unwrap();
    for _ in 0..20 {
        let a = env.expert_action();
        env.step(&a).unwrap();
    }
    let snap = env.snapshot();
    let run = |env: &mut BenchEnv| -> Vec<f64> {
        for _ in 0..40 {
            let a = env.expert_action();
            if env.step(&a).unwrap().done {
                break;
            }
        }
        env.physics_state()
    };
    let first = run(&mut env);
    env.restore(&snap).unwrap();
    let again = run(&mut env);
    assert_eq!(first.len(), again.len());
    env.restore(&snap).unwrap();
    assert_eq!(run(&mut env), again, "a restore does not depend on what slept before it");
}
