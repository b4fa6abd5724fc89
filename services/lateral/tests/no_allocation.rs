//! The per-tick path allocates nothing: a counting global allocator around `update`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use wpg_common::config::LateralParams;
use wpg_common::msgs::{PreviewWindow, ZmpSegment};
use wpg_lateral::PreviewController;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; only counts calls on the current thread.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn update_does_not_allocate() {
    let params = LateralParams { horizon: 200, q_zmp: 1e5, r_jerk: 1.0, gravity: 9.8 };
    let mut c = PreviewController::new(&params, 0.01, 0.887, [0.0; 2]).unwrap();
    let windows: Vec<PreviewWindow> = (0..40u32)
        .map(|phase| {
            let first = 40 - phase;
            let segments =
                [(0.1, first), (-0.1, 40), (0.1, 40), (-0.1, 40), (0.1, 40), (-0.1, phase)]
                    .into_iter()
                    .map(|(zmp, ticks)| ZmpSegment { start: [0.0, -zmp], end: [0.14, zmp], ticks })
                    .collect();
            PreviewWindow { segments, compensation: Vec::new(), horizon: 200 }
        })
        .collect();
    let before = ALLOCATIONS.with(Cell::get);
    let mut y_sum = 0.0;
    for w in windows.iter().cycle().take(400) {
        y_sum += c.update(w).map(|s| s.pattern.com[1]).unwrap_or(f64::NAN);
    }
    let after = ALLOCATIONS.with(Cell::get);
    assert!(y_sum.is_finite());
    assert_eq!(after - before, 0, "update allocated {} times in 400 ticks", after - before);
    // The counter does count: building the dense path's input allocates.
    let samples = windows[0].samples();
    assert!(ALLOCATIONS.with(Cell::get) > after);
    assert!(c.update_dense(&samples).is_ok());
}
