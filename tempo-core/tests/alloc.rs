//! The executor's per-step path allocates nothing once warmed up: a counting global allocator counts
//! every allocation made during a whole TempoWAM episode on the toy, except inside the model's
//! `infer` (a model returns fresh chunks; that is the model's cost, not the executor's).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use tempo_core::testing::{MockWam, ToyEnv, ToyTask};
use tempo_core::{
    ChunkOutput, Config, EpisodeReport, Executor, InferRequest, KappaTable, ModelSpec, Result,
    SharedDeltaBook, WorldActionModel,
};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn counting() -> bool {
    COUNTING.try_with(|c| c.get()).unwrap_or(false)
}

fn set_counting(on: bool) {
    let _ = COUNTING.try_with(|c| c.set(on));
}

// SAFETY: forwards to the system allocator; only counts.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if counting() {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if counting() {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Stops counting while the wrapped model runs.
struct Uncounted<M>(M);

impl<M: WorldActionModel> WorldActionModel for Uncounted<M> {
    fn spec(&self) -> &ModelSpec {
        self.0.spec()
    }
    fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
        let was = counting();
        set_counting(false);
        let out = self.0.infer(req);
        set_counting(was);
        out
    }
}

#[test]
fn a_warm_episode_allocates_nothing_outside_the_model() {
    let mut env = ToyEnv::new(ToyTask::Thread, "randomized");
    let scheme = Config::default()
        .tempo
        .build(env.oracle(), KappaTable::default(), SharedDeltaBook::in_memory())
        .expect("default config");
    let mut exec =
        Executor::builder(Uncounted(MockWam::for_env(&env))).scheme(scheme).build().expect("builds");
    let mut report = EpisodeReport::default();
    // Warm-up: the report's strings, the delta' book's entry for the task, lazy statics.
    exec.run_episode_into(&mut env, 1, &mut report).expect("warm-up");
    report.decisions.reserve(1024);
    report.chunks.reserve(1024);

    for seed in [2, 3, 4] {
        ALLOCS.store(0, Ordering::Relaxed);
        set_counting(true);
        let r = exec.run_episode_into(&mut env, seed, &mut report);
        set_counting(false);
        r.expect("episode runs");
        assert!(report.steps > 20 && !report.decisions.is_empty(), "a real episode ran");
        assert_eq!(
            ALLOCS.load(Ordering::Relaxed),
            0,
            "allocations during episode {seed} ({} steps)",
            report.steps
        );
    }
}

#[test]
fn the_counter_does_count() {
    ALLOCS.store(0, Ordering::Relaxed);
    set_counting(true);
    let v: Vec<u64> = Vec::with_capacity(16);
    set_counting(false);
    drop(v);
    assert_eq!(ALLOCS.load(Ordering::Relaxed), 1);
}
