//! The per-tick path of the default (nullspace) solver allocates nothing.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use common::Stepping;
use wpg_common::config::{IkConfig, IkSolver};
use wpg_common::msgs::IkStatus;
use wpg_model::test_support::shipped_robot;
use wpg_wbik::WholeBodyIk;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn nullspace_ticks_do_not_allocate() {
    let (config, model) = shipped_robot("humanoid28");
    let ik = IkConfig { solver: IkSolver::Nullspace, ..config.ik.clone() };
    let traj = Stepping::paper(model.gait_geometry(), 0.01);
    let references: Vec<_> = (1..=300).map(|t| traj.reference(t)).collect();
    let mut bad = references[0].clone();
    bad.com[0] = f64::NAN;
    let mut solver = WholeBodyIk::new(&model, &ik).unwrap();
    for r in &references[..20] {
        solver.solve(&model, r, 0.01);
    }
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let mut ok = 0;
    for r in &references[20..] {
        ok += usize::from(solver.solve(&model, r, 0.01).status == IkStatus::Ok);
    }
    // Holding (bad input) and recovering reuse the reason buffer.
    solver.solve(&model, &bad, 0.01);
    solver.solve(&model, &references[20], 0.01);
    let allocations = ALLOCATIONS.load(Ordering::Relaxed) - before;
    assert_eq!(ok, 280);
    assert_eq!(allocations, 0, "{allocations} allocations in 282 ticks");
}
